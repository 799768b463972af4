"""
The user guide builds as a site (MkDocs, mkdocs.yml) with no warning, from every page of docs/.

``scripts/docs`` (the README's command) runs the same build into site/. A broken link, a
link to a heading that does not exist, or a page of docs/ left out of the navigation is
a warning, and ``--strict`` makes it an error: the test checks that too, on a copy with a
broken link planted.
"""

from __future__ import annotations

from pathlib import Path
import shutil
import subprocess
import sys

import pytest
import yaml

pytestmark = pytest.mark.static

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / 'docs'


def _build(config: Path, site: Path) -> subprocess.CompletedProcess[str]:
    """Run ``mkdocs build --strict`` of ``config`` into ``site``."""
    return subprocess.run([sys.executable, '-m', 'mkdocs', 'build', '--strict', '--clean',
                           '--config-file', str(config), '--site-dir', str(site)],
                          capture_output=True, text=True, timeout=300, cwd=config.parent)


def _nav_pages(nav: list[object]) -> list[str]:
    """Return every page file named in a MkDocs ``nav`` (nested sections included)."""
    pages: list[str] = []
    for item in nav:
        value = next(iter(item.values())) if isinstance(item, dict) else item
        pages += _nav_pages(value) if isinstance(value, list) else [str(value)]
    return pages


def test_every_page_of_docs_is_in_the_navigation():
    """Check mkdocs.yml's nav names every markdown file of docs/ once, and nothing else."""
    config = yaml.safe_load((ROOT / 'mkdocs.yml').read_text())
    pages = _nav_pages(config['nav'])
    files = sorted(p.relative_to(DOCS).as_posix() for p in DOCS.rglob('*.md'))
    assert sorted(pages) == files
    assert len(pages) == len(set(pages)) >= 10


def test_the_site_builds_without_a_warning(tmp_path):
    """Check ``mkdocs build --strict`` succeeds and says no WARNING; every page is built."""
    done = _build(ROOT / 'mkdocs.yml', tmp_path / 'site')
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert 'WARNING' not in output, output
    for page in DOCS.rglob('*.md'):
        name = page.relative_to(DOCS).with_suffix('')
        built = tmp_path / 'site' / ('index.html' if name.as_posix() == 'index'
                                     else f'{name.as_posix()}/index.html')
        assert built.is_file(), built
    assert (tmp_path / 'site' / 'images' / 'paper_fig1_states.png').is_file()


def test_a_broken_link_fails_the_build(tmp_path):
    """Check the strict build is sensitive: a link to a missing page fails it, naming it."""
    copy = tmp_path / 'repo'
    shutil.copytree(DOCS, copy / 'docs')
    shutil.copy(ROOT / 'mkdocs.yml', copy / 'mkdocs.yml')
    page = copy / 'docs' / 'guarantees.md'
    page.write_text(page.read_text() + '\nSee [the missing page](no-such-page.md).\n')
    done = _build(copy / 'mkdocs.yml', tmp_path / 'site')
    assert done.returncode != 0
    assert 'no-such-page.md' in done.stdout + done.stderr
