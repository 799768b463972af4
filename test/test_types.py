"""
mypy strict over the whole package (pyproject.toml [tool.mypy]), in the suite (``-m static``).

The configuration itself is checked: strict, every file of team_control/, no module let
off; and every ``# type: ignore`` in the package names its error code.
"""

from pathlib import Path
import re
import subprocess
import sys
import tomllib

import pytest

pytestmark = pytest.mark.static

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_finds_nothing():
    """``python -m mypy`` (the configuration of pyproject.toml) reports no error."""
    result = subprocess.run([sys.executable, '-m', 'mypy', '--no-error-summary'], cwd=ROOT,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]


def test_the_configuration_is_strict_over_the_whole_package():
    """Check [tool.mypy] checks all of team_control/ strictly, with no override."""
    config = tomllib.loads((ROOT / 'pyproject.toml').read_text())['tool']['mypy']
    assert config['files'] == ['team_control']
    assert config['strict'] is True
    assert 'overrides' not in config        # no module checked leniently or ignored
    for key in ('ignore_errors', 'follow_imports', 'exclude', 'disable_error_code'):
        assert key not in config, key


def test_every_ignore_names_its_error_code():
    """Check each ``# type: ignore`` of team_control/ is targeted (``[code]``), never blanket."""
    blanket = []
    for path in sorted((ROOT / 'team_control').rglob('*.py')):
        for number, line in enumerate(path.read_text().splitlines(), 1):
            for match in re.finditer(r'type:\s*ignore(\[[\w,-]+\])?', line):
                if match.group(1) is None:
                    blanket.append(f'{path.relative_to(ROOT)}:{number}: {line.strip()}')
    assert blanket == []
