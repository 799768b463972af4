"""README "Layout": the package tree as the README lists it."""

from __future__ import annotations

from pathlib import Path
import re

DEEPEST = 12
"""Entries are indented at most this much; deeper lines continue a description."""


def layout_block(readme: Path) -> str:
    """Return the code block of README's "## Layout" section."""
    text = readme.read_text()
    block = text[text.index('## Layout'):]
    block = block[block.index('```') + 3:]
    return block[:block.index('```')]


def listed_modules(readme: Path) -> tuple[set[str], list[str]]:
    """
    Return (the module paths README lists below team_control/, its folders in order).

    Entries are indented two spaces per folder level; a folder ends with ``/``; a line
    may name several ``*.py`` files before its two-space-separated description.
    """
    listed: set[str] = set()
    folders: list[str] = []
    stack: list[tuple[int, str]] = []
    for line in layout_block(readme).splitlines():
        if not line.strip() or not line.startswith('  '):
            continue                                 # team_control/ itself, the other roots
        indent = len(line) - len(line.lstrip())
        entry = line.strip().split('  ')[0]
        if indent > DEEPEST or not re.match(r'[\w./, ]+$', entry):
            continue                                 # a description's continuation line
        while stack and stack[-1][0] >= indent:
            stack.pop()
        prefix = ''.join(folder for _, folder in stack)
        if entry.endswith('/'):
            stack.append((indent, entry))
            folders.append(prefix + entry)
        else:
            listed |= {prefix + name for name in re.findall(r'\w+\.py', entry)}
    return listed, folders
