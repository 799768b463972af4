"""ament_pep257 docstring check (the ROS 2 default set of rules)."""

from ament_pep257.main import main
import pytest

pytestmark = pytest.mark.static


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=['team_control', 'test', 'bench', 'setup.py'])
    assert rc == 0, 'Found code style errors / warnings'
