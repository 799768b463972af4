"""mypy over the packages pyproject.toml names ([tool.mypy]; strict where it says so)."""

from pathlib import Path
import subprocess
import sys

import pytest

pytestmark = pytest.mark.static

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_finds_nothing():
    """``python -m mypy`` (the configuration of pyproject.toml) reports no error."""
    result = subprocess.run([sys.executable, '-m', 'mypy', '--no-error-summary'], cwd=ROOT,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
