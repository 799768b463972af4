"""
The closing line of scripts/test: the counts of its pytest runs added up.

    python test/support/junit_summary.py RUN.xml [RUN.xml ...]

Each argument is the ``--junitxml`` report of one run; a missing report (a run that did
not get as far as writing it) counts as one failure. Prints one line per run, then
``total: N passed, N failed`` (skips and errors after it when there are any).
"""

from __future__ import annotations

from pathlib import Path
import sys
import xml.etree.ElementTree as ElementTree


def counts(path: Path) -> dict[str, int]:
    """Return passed, failed, errors and skipped of one junit report."""
    if not path.is_file():
        return {'passed': 0, 'failed': 1, 'errors': 0, 'skipped': 0}
    root = ElementTree.parse(path).getroot()
    suites = [root] if root.tag == 'testsuite' else list(root.iter('testsuite'))
    out = {'passed': 0, 'failed': 0, 'errors': 0, 'skipped': 0}
    for suite in suites:
        tests, failures = int(suite.get('tests', 0)), int(suite.get('failures', 0))
        errors, skipped = int(suite.get('errors', 0)), int(suite.get('skipped', 0))
        out['passed'] += tests - failures - errors - skipped
        out['failed'] += failures
        out['errors'] += errors
        out['skipped'] += skipped
    return out


def line(total: dict[str, int]) -> str:
    """Return 'N passed, N failed' (with skipped and errors when not zero)."""
    text = f"{total['passed']} passed, {total['failed']} failed"
    for key in ('skipped', 'errors'):
        if total[key]:
            text += f', {total[key]} {key}'
    return text


def main(paths: list[str]) -> int:
    """Print each run's counts and the total; return 0 when nothing failed."""
    total = {'passed': 0, 'failed': 0, 'errors': 0, 'skipped': 0}
    for path in map(Path, paths):
        run = counts(path)
        print(f'  {path.stem}: {line(run)}')
        for key, value in run.items():
            total[key] += value
    print(f'total: {line(total)}')
    return 1 if total['failed'] or total['errors'] else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
