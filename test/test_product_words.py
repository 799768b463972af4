"""
The product speaks of what, not of which ticket: no issue numbers in its files.

Every file of README.md, docs/, bench/, team_control/, test/ and config/ (Python, markdown,
YAML, XML) is read, and any mention of an issue number (``issue 12``, ``issues 9``, ``issue #3``,
any case) is a failure: a reader has no tracker, so a section, a docstring or a heading says
what it refers to instead.
"""

from __future__ import annotations

import pathlib
import re

import pytest

pytestmark = pytest.mark.static

ROOT = pathlib.Path(__file__).resolve().parents[1]
"""The repository (this file is test/<name>.py)."""

TREES = ('docs', 'bench', 'team_control', 'test', 'config')
"""The product's directories, read recursively (README.md besides)."""

SUFFIXES = ('.py', '.md', '.yaml', '.yml', '.xml')
"""The kinds of file read."""

ISSUE_NUMBER = re.compile(r'\bissues?\s*#?\s*\d+', re.IGNORECASE)
"""A mention of an issue number."""


def _product_files() -> list[pathlib.Path]:
    """Return README.md and every Python / markdown / YAML / XML file under :data:`TREES`."""
    files = [ROOT / 'README.md']
    for tree in TREES:
        files += sorted(p for p in (ROOT / tree).rglob('*')
                        if p.is_file() and p.suffix in SUFFIXES and '__pycache__' not in p.parts)
    return [p for p in files if p.exists()]


def test_the_product_files_are_found():
    """Check the walk reads the trees it names (an empty walk would pass anything)."""
    files = {p.relative_to(ROOT).as_posix() for p in _product_files()}
    for expected in ('README.md', 'bench/README.md', 'docs/safety.md', 'test/flight/test_fly.py',
                     'team_control/flight/fly.py'):
        assert expected in files, expected


def test_the_pattern_catches_issue_numbers():
    """Check the pattern against mentions that must and must not count."""
    for text in ('(issue 22, item 6)', 'Issue 9, fourth pass', 'issues 10 and 11', 'issue #3',
                 'ISSUE  12'):
        assert ISSUE_NUMBER.search(text), text
    for text in ('the issue of late poses', 'tissue 3', 'issued 4 commands'):
        assert not ISSUE_NUMBER.search(text), text


def test_no_product_file_mentions_an_issue_number():
    """Check no line of a product file names an issue by its number (file:line: text)."""
    this = pathlib.Path(__file__).resolve()
    bad = []
    for path in _product_files():
        if path.resolve() == this:
            continue
        for number, line in enumerate(path.read_text(encoding='utf-8').splitlines(), 1):
            if ISSUE_NUMBER.search(line):
                bad.append(f'{path.relative_to(ROOT)}:{number}: {line.strip()}')
    assert not bad, 'issue numbers in the product:\n' + '\n'.join(bad)
