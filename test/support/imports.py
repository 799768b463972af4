"""
The package's import graph, read from its source (ast), and what is wrong with it.

Every import statement counts: at module level, inside functions and under
``if TYPE_CHECKING:``. ``from team_control.a import b`` is an arrow to ``a.b`` when
``b`` is a module, else to ``a``; an arrow to a package's ``__init__`` is no arrow (the
package's own modules are what it imports).
"""

from __future__ import annotations

import ast
from pathlib import Path


def module_files(root: Path) -> dict[str, Path]:
    """Return the modules under ``root`` (a package folder): dotted name below its parent: file."""
    out = {}
    for path in sorted(root.rglob('*.py')):
        parts = path.relative_to(root.parent).with_suffix('').parts
        out['.'.join(p for p in parts if p != '__init__')] = path
    return out


def _statements(path: Path) -> list[ast.Import | ast.ImportFrom]:
    return [node for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, (ast.Import, ast.ImportFrom))]


def import_edges(root: Path) -> dict[str, set[str]]:
    """Return every module under ``root`` → the modules under ``root`` it imports."""
    files = module_files(root)
    prefix = f'team_control.{root.name}'
    edges: dict[str, set[str]] = {}
    for name, path in files.items():
        out = set()
        for node in _statements(path):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif node.module and node.level == 0:
                targets = [node.module] + [f'{node.module}.{a.name}' for a in node.names]
            else:
                targets = []
            for target in targets:
                if target != prefix and not target.startswith(prefix + '.'):
                    continue
                target = target[len('team_control.'):]
                while target and target not in files:
                    target = target.rpartition('.')[0]
                if target and target != name and files[target].name != '__init__.py':
                    out.add(target)
        edges[name] = out
    return edges


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Return the import circles: strongly connected components of two or more modules."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:          # Tarjan; the graph has ~150 nodes, recursion is fine
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def upward(edges: dict[str, set[str]], layers: list[str]) -> list[str]:
    """
    Return the arrows that run up: to a later sub-package of ``layers``, or to the top.

    A module's layer is its sub-package's position in ``layers`` (``numerics.tube.report``
    → ``tube``); a module directly in the root package is above every layer.
    """
    def layer(module: str) -> int:
        parts = module.split('.')
        return layers.index(parts[1]) if len(parts) > 2 else len(layers)

    return sorted(f'{a} -> {b}' for a, targets in edges.items() for b in targets
                  if layer(b) > layer(a))


def private_imports(root: Path) -> list[str]:
    """Return every ``from team_control.x import _name`` (a private name of another module)."""
    found = []
    for name, path in module_files(root).items():
        for node in _statements(path):
            if isinstance(node, ast.ImportFrom) and (node.module or '').startswith('team_control'):
                found += [f'{name} imports {node.module}.{alias.name}' for alias in node.names
                          if alias.name.startswith('_') and not alias.name.startswith('__')]
    return found
