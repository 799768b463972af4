"""
The repository documents itself: every citation points into docs/ and lands on a heading.

Docstrings, comments, configs and the README cite the documents in docs/ as
``docs/<file>.md §N`` (a numbered heading ``## N. …`` or ``### N.M …`` of that file)
or by a heading's name, ``docs/<file>.md, "Name"`` (optionally with the §N too). The
notes the project started from lived outside the repository; a citation of them (by
their old names, without ``docs/``) is an error, since a user who clones the repository
has no such file.
"""

from __future__ import annotations

from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / 'docs'

SKIP_DIRS = frozenset({'.git', '.venv', 'install', 'build', 'log', 'runs', 'site', '__pycache__',
                       '.hypothesis', '.pytest_cache', '.mypy_cache'})
"""Not part of the repository's text: environments, build products, caches, flight output."""
MAX_BYTES = 2_000_000

# The old names, spelt in pieces so that this file does not cite them itself.
_OLD = '|'.join((r'interfaces(?:\.md)?\s*`?\s*§', r'interfaces\.md', 'math' + r'-notes',
                 'safety' + r'-notes', r'\.\./' + 'shared/'))
OLD_CITATION = re.compile(rf'(?<![\w/.-])(?:{_OLD})')
"""A citation of the notes outside the repository (by their old names, without docs/)."""

SECTION = r'§(\d+(?:\.\d+)*)'
CITATION = re.compile(rf'docs/([\w.-]+\.md)`?(?:\s+{SECTION}(?:\s*[–-]\s*{SECTION})?)?'
                      r'(?:,\s*(["\'])([^"\'\n]+)\4)?')
"""docs/<file>.md, then optionally §N (or a range §N–§M), then optionally , "Name"."""
LINK = re.compile(r'\]\(([^)#\s]+\.md)(?:#[^)]*)?\)')
"""A relative markdown link to a .md file."""


def _text_files() -> list[Path]:
    """Return every text file of the repository (skipping SKIP_DIRS, binaries, big files)."""
    files = []
    stack = [ROOT]
    while stack:
        folder = stack.pop()
        for path in sorted(folder.iterdir()):
            if path.is_dir():
                if path.name not in SKIP_DIRS and not path.name.endswith('.egg-info'):
                    stack.append(path)
            elif (path.is_file() and path.name not in SKIP_DIRS   # .git of a worktree
                  and path.stat().st_size <= MAX_BYTES):
                files.append(path)
    return files


def _read(path: Path) -> str | None:
    """Return the text of ``path``, or None for a file that is not UTF-8 text."""
    try:
        text = path.read_text(encoding='utf-8')
    except (UnicodeDecodeError, OSError):
        return None
    return None if '\0' in text else text


def _lines() -> list[tuple[str, int, str]]:
    """Return (relative path, line number, line) of every line of every text file."""
    out = []
    for path in _text_files():
        text = _read(path)
        if text is None:
            continue
        rel = path.relative_to(ROOT).as_posix()
        out += [(rel, number, line) for number, line in enumerate(text.splitlines(), 1)]
    return out


LINES = _lines()


def _headings(name: str) -> list[str]:
    """Return the markdown headings of docs/<name>, without the leading #s."""
    text = (DOCS / name).read_text(encoding='utf-8')
    return [line.lstrip('#').strip() for line in text.splitlines()
            if re.match(r'#{1,6}\s', line)]


def _section_heading(headings: list[str], section: str) -> str | None:
    """Return the heading numbered ``section`` (``2`` matches ``2. …``, ``2.1`` ``2.1 …``)."""
    pattern = re.compile(rf'{re.escape(section)}\.?(\s|$)')
    for heading in headings:
        if pattern.match(heading):
            return heading
    return None


def _citations() -> list[tuple[str, str, str | None, str | None]]:
    """Return (where, file, section, name) of every docs/<file>.md citation (ranges: both)."""
    found = []
    for rel, number, line in LINES:
        for match in CITATION.finditer(line):
            where = f'{rel}:{number}: {match.group(0)}'
            file, first, last, name = match.group(1, 2, 3, 5)
            found.append((where, file, first, name))
            if last is not None:
                found.append((where, file, last, None))
    return found


CITATIONS = _citations()


def test_the_scan_sees_the_repository():
    """Check the scan reads the code, the tests, the configs and the docs."""
    seen = {rel for rel, _, _ in LINES}
    for rel in ('README.md', 'team_control/cli.py', 'test/test_docs.py',
                'config/paper_fig1.yaml', 'docs/interface.md', 'docs/math.md',
                'docs/safety.md'):
        assert rel in seen
    assert not any(rel.split('/')[0] in SKIP_DIRS for rel in seen)
    assert len(CITATIONS) > 50


def test_the_pattern_knows_the_old_names():
    """Check the old names are found, and the docs/ names are not taken for them."""
    old = ['see interface' + 's.md §2', '(interface' + 's §4)', '`interface' + 's.md` §1',
           'math' + '-notes.md, "Structure"', 'math' + "-notes 'Structure'",
           'safety' + '-notes §2', '(../' + 'shared/safety' + '-notes.md)']
    for text in old:
        assert OLD_CITATION.search(text), text
    for text in ('docs/interface.md §2', 'docs/math.md §3', 'docs/safety.md §2',
                 'ROS 2 interfaces', 'interface packages'):
        assert not OLD_CITATION.search(text), text


def test_nothing_cites_the_notes_outside_the_repository():
    """Fail on any citation of interfaces/math/safety notes that does not go to docs/."""
    bad = [f'{rel}:{number}: {line.strip()}' for rel, number, line in LINES
           if OLD_CITATION.search(line)]
    assert not bad, 'cite docs/interface.md, docs/math.md or docs/safety.md instead:\n' + \
        '\n'.join(bad)


@pytest.mark.parametrize('name', ['interface.md', 'math.md', 'safety.md'])
def test_the_documents_exist_and_are_cited(name):
    """Check each of the three documents exists, has numbered sections and is cited."""
    assert (DOCS / name).is_file()
    assert _section_heading(_headings(name), '1') is not None
    assert any(file == name for _, file, _, _ in CITATIONS)


def test_interface_keeps_the_section_numbers():
    """Check docs/interface.md keeps §1 problem, §2 scenario, §2.1, §3 CLI, §4 ROS, §5 net."""
    headings = _headings('interface.md')
    for section, word in (('1', 'problem'), ('2', 'scenario'), ('2.1', 'optional'),
                          ('3', 'command line'), ('4', 'ros'), ('5', 'network')):
        heading = _section_heading(headings, section)
        assert heading is not None and word in heading.lower(), (section, heading)


def test_every_docs_citation_lands_on_a_heading():
    """Check every docs/<file>.md §N or "Name" citation names a file and a heading of it."""
    bad = []
    for where, file, section, name in CITATIONS:
        if not (DOCS / file).is_file():
            bad.append(f'{where}: no file docs/{file}')
            continue
        headings = _headings(file)
        heading = None
        if section is not None:
            heading = _section_heading(headings, section)
            if heading is None:
                bad.append(f'{where}: docs/{file} has no heading §{section}')
                continue
        if name is not None:
            among = [heading] if heading is not None else headings
            if not any(name.lower() in h.lower() for h in among):
                bad.append(f'{where}: no heading of docs/{file}'
                           f'{" §" + section if section else ""} contains {name!r}')
    assert not bad, '\n'.join(bad)


def test_markdown_links_between_the_documents_resolve():
    """Check every relative .md link of README.md and docs/*.md points to a file."""
    bad = []
    for rel, number, line in LINES:
        if not (rel == 'README.md' or rel.startswith('docs/')) or not rel.endswith('.md'):
            continue
        for match in LINK.finditer(line):
            target = match.group(1)
            if '://' in target:
                continue
            if not ((ROOT / rel).parent / target).is_file():
                bad.append(f'{rel}:{number}: {target}')
    assert not bad, '\n'.join(bad)


SOURCE_PATH = re.compile(r'(?<![\w/.-])((?:team_control|numerics|contract|control|ros|records|'
                         r'flight|sweep|test|bench|scripts)/[\w/]+\.py)\b')
"""A path to a Python file of the repository, as the text names it (from its root, from
team_control/, or a test's from test/)."""


def test_every_python_file_the_text_names_exists():
    """
    README "Layout", docs/interface.md, the guide, docstrings and comments name real files.

    A path is looked up from the repository's root, from team_control/ (``numerics/...``)
    and from test/ (``support/...``): after a module moves, a stale path fails here.
    """
    stale = []
    for where, number, line in LINES:
        if where == 'test/test_docs.py':
            continue                                    # the planted paths below
        for path in SOURCE_PATH.findall(line):
            bases = (ROOT, ROOT / 'team_control', ROOT / 'test')
            if not any((base / path).is_file() for base in bases):
                stale.append(f'{where}:{number}: {path}')
    assert stale == []


def test_the_path_check_sees_a_stale_path():
    """The pattern finds the paths of a line, and a moved module's old path is not a file."""
    line = 'the filter (numerics/safety_filter.py) and test/test_gains.py, see numerics/plan.py'
    found = SOURCE_PATH.findall(line)
    assert found == ['numerics/safety_filter.py', 'test/test_gains.py', 'numerics/plan.py']
    assert [p for p in found if (ROOT / 'team_control' / p).is_file()
            or (ROOT / p).is_file()] == ['numerics/plan.py']
