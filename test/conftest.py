"""
Shared fixtures of the test suite, and the networking rule for every ROS test.

Networking rule (docs/interface.md §5): every process that starts a ROS node in the tests
runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID reserved for this
test session (domain_coordinator: a free id from 1 to 100, held until the session ends).
Both are set here, before any test runs, so subprocesses inherit them.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
import sys

from hypothesis import settings
import pytest
from support.flights import build_install, Install
from team_control.flight.environment import free_domain

settings.register_profile('fixed', derandomize=True, print_blob=True)
settings.register_profile('explore', derandomize=False, print_blob=True)
settings.load_profile(os.environ.get('TEAM_CONTROL_HYPOTHESIS', 'fixed'))
"""
The property tests draw the same examples on every run and machine (``fixed``: hypothesis
derives them from each test's name), so the suite's verdict does not depend on luck; a
developer explores new examples with ``--hypothesis-profile explore`` (or
TEAM_CONTROL_HYPOTHESIS=explore), and a failure found there prints its reproduction blob.
"""

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
_session = contextlib.ExitStack()


def pytest_configure(config: pytest.Config) -> None:
    """Apply the networking rule and reserve this session's ROS domain id."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(_session.enter_context(free_domain()))
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for prefix in (str(ROOT / 'install' / 'team_control'), sys.prefix):
        if prefix not in prefixes and Path(prefix).is_dir():
            prefixes.append(prefix)
    os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """
    Mark every test that starts ROS 2 nodes as ``ros`` and ``flight`` (pytest.ini).

    Those marked ``ros`` by their module, and those that take a node fixture (``context``,
    a private rclpy Context; ``installed``, the executables). A ``realtime`` test (a flight
    on the wall clock, marked by hand) is a ``flight`` too.
    """
    for item in items:
        nodes = {'context', 'installed'} & set(getattr(item, 'fixturenames', ()))
        if nodes and item.get_closest_marker('ros') is None:
            item.add_marker(pytest.mark.ros)
        if item.get_closest_marker('ros') is not None or item.get_closest_marker('realtime'):
            item.add_marker(pytest.mark.flight)


def pytest_unconfigure(config: pytest.Config) -> None:
    """Release the reserved domain id."""
    _session.close()


def pytest_report_header(config: pytest.Config) -> str:
    """Say which ROS domain the session uses."""
    return (f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")


@pytest.fixture
def context():
    """Yield a private rclpy Context, initialised under the networking rule."""
    import rclpy
    from rclpy.context import Context
    from team_control.testing import apply_networking_rule

    ctx = Context()
    rclpy.init(context=ctx, domain_id=apply_networking_rule())
    yield ctx
    ctx.try_shutdown()


@pytest.fixture(scope='session')
def ros_domain() -> int:
    """Return the session's ROS domain id (reserved in pytest_configure, localhost only)."""
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    return int(os.environ['ROS_DOMAIN_ID'])


def shipped_scenario_files() -> list[Path]:
    """Return every scenario shipped in config/ (ROS params files excluded)."""
    return sorted(p for p in CONFIG.glob('*.yaml') if not p.name.endswith('.params.yaml'))


@pytest.fixture(scope='session')
def shipped_plans():
    """Plan every shipped scenario once per session."""
    from team_control.numerics.plan import make_plan
    from team_control.scenario_loader import load_scenario

    return {path.stem: make_plan(load_scenario(path)) for path in shipped_scenario_files()}


@pytest.fixture(scope='session')
def installed(tmp_path_factory) -> Install:
    """
    Build the package with colcon (symlink install) once per session, in a temp workspace.

    With TEAM_CONTROL_TEST_INSTALL set (the prefix of a colcon install of this checkout,
    e.g. install/team_control: scripts/test's second-kernel run) that install is used.
    """
    given = os.environ.get('TEAM_CONTROL_TEST_INSTALL')
    if given:
        prefix = Path(given).resolve()
        assert (prefix / 'lib' / 'team_control').is_dir(), f'{prefix} is no colcon install'
        return Install(prefix.parents[1], prefix, 0.0)
    return build_install(tmp_path_factory.mktemp('colcon_ws'))
