"""
Public numerics functions say what goes in and out (numpydoc Parameters and Returns).

Each public module-level function of team_control/numerics (a name without a leading
underscore) documents every parameter it takes under ``Parameters`` and what it returns
under ``Returns`` (when it returns something), so a reader gets shapes and units without
reading the body. Read from the source (ast), not imported.
"""

from __future__ import annotations

import ast
from pathlib import Path
import re

import pytest
import team_control

NUMERICS = Path(team_control.__file__).parent / 'numerics'


def _documented(doc: str, section: str) -> str | None:
    """Return the text of numpydoc section ``section`` of ``doc`` (None: there is none)."""
    found = re.search(rf'^{section}\n-+\n(.*?)(?=^\w[\w ]*\n-+\n|\Z)', doc, re.M | re.S)
    return None if found is None else found.group(1)


def _returns_something(node: ast.FunctionDef) -> bool:
    """Return whether the function is annotated to return something other than None."""
    return node.returns is not None and not (isinstance(node.returns, ast.Constant)
                                             and node.returns.value is None)


def _parameters(node: ast.FunctionDef) -> list[str]:
    args = node.args
    names = [a.arg for a in args.posonlyargs + args.args + args.kwonlyargs]
    names += [a.arg for a in (args.vararg, args.kwarg) if a is not None]
    return [n for n in names if n not in ('self', 'cls')]


def undocumented(path: Path, root: Path = NUMERICS) -> list[str]:
    """Return what the public functions of ``path`` leave out: 'module.function: what'."""
    out = []
    for node in ast.parse(path.read_text()).body:
        if not isinstance(node, ast.FunctionDef) or node.name.startswith('_'):
            continue
        doc = ast.get_docstring(node) or ''
        where = f'{path.relative_to(root.parent)}::{node.name}'
        params = _parameters(node)
        section = _documented(doc, 'Parameters')
        if params and section is None:
            out.append(f'{where}: no Parameters section')
        elif params:
            listed = set(re.findall(r'^\*{0,2}(\w+)(?:, \*{0,2}\w+)*\s*:', section, re.M))
            listed |= {n for line in re.findall(r'^([\w*, ]+)\s*:', section, re.M)
                       for n in re.findall(r'\w+', line)}
            missing = [p for p in params if p not in listed]
            if missing:
                out.append(f'{where}: Parameters leaves out {", ".join(missing)}')
        if _returns_something(node) and _documented(doc, 'Returns') is None \
                and _documented(doc, 'Yields') is None:
            out.append(f'{where}: no Returns section')
    return out


def test_every_public_numerics_function_documents_what_goes_in_and_out():
    """Every public module-level function of numerics has Parameters and Returns."""
    missing = [line for path in sorted(NUMERICS.rglob('*.py')) for line in undocumented(path)]
    assert missing == [], f'{len(missing)} gaps:\n' + '\n'.join(missing)


@pytest.mark.parametrize('doc, gaps', [
    ('Add.\n\nParameters\n----------\nx : float\n    [m].\n\nReturns\n-------\nfloat\n', []),
    ('Add.\n\nParameters\n----------\nx : float\n    [m].\n', ['no Returns section']),
    ('Add.\n\nReturns\n-------\nfloat\n', ['no Parameters section']),
    ('Add.\n\nParameters\n----------\nz : float\n\nReturns\n-------\nfloat\n',
     ['Parameters leaves out x']),
])
def test_the_check_sees_a_missing_section(tmp_path, doc, gaps):
    """A planted function: documented, without Returns, without Parameters, a name left out."""
    (tmp_path / 'numerics').mkdir()
    path = tmp_path / 'numerics' / 'planted.py'
    path.write_text(f'def add(x: float) -> float:\n    """{doc}"""\n    return x\n')
    found = undocumented(path, tmp_path / 'numerics')
    assert [g.split(': ', 1)[1] for g in found] == gaps
