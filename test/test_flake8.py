"""ament_flake8 on the package (the ROS 2 style check every ament_python package runs)."""

from ament_flake8.main import main_with_errors
import pytest

pytestmark = pytest.mark.static


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=['team_control', 'test', 'bench', 'setup.py'])
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
