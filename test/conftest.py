"""Shared fixtures of the test suite."""

from __future__ import annotations

from pathlib import Path

import pytest

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def shipped_scenario_files() -> list[Path]:
    """Every scenario shipped in config/ (ROS params files excluded)."""
    return sorted(p for p in CONFIG.glob('*.yaml') if not p.name.endswith('.params.yaml'))


@pytest.fixture(scope='session')
def shipped_plans():
    """Plans of every shipped scenario, computed once per session."""
    from team_control.numerics.plan import make_plan
    from team_control.scenario_loader import load_scenario

    return {path.stem: make_plan(load_scenario(path)) for path in shipped_scenario_files()}
