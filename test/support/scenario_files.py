"""Scenario files for the ROS tests: shipped scenarios with other steps; their offline flight."""

from __future__ import annotations

from pathlib import Path

from team_control.numerics.closed_loop import ClosedLoop, simulate_plan
from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.plan import make_plan, Plan
from team_control.scenario_loader import load_scenario
import yaml

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def scenario_copy(directory: Path, source: str | Path, steps: int | None = None,
                  safety: dict | None = None, **flight: object) -> Path:
    """
    Write ``directory``/<stem>_copy.yaml: config/``source`` with other steps or flight scales.

    ``source`` is a path or the name of a file in config/; ``safety`` replaces the
    scenario's ``safety`` block (e.g. ``{'filter': 'none'}``); ``flight`` updates the
    scenario's ``flight`` section (e.g. ``time_scale=4.0``).
    """
    source = CONFIG / source if isinstance(source, str) else Path(source)
    data = yaml.safe_load(source.read_text())
    if steps is not None:
        data['horizon']['steps'] = steps
    if safety is not None:
        data['safety'] = dict(safety)
    if flight:
        data['flight'].update(flight)
    path = Path(directory) / f'{source.stem}_copy.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def offline(path: Path) -> tuple[Trajectory, Plan]:
    """Return the offline closed loop of a scenario file (what `simulate` flies) and its plan."""
    run, plan = offline_run(path)
    return run.trajectory, plan


def offline_run(path: Path) -> tuple[ClosedLoop, Plan]:
    """Return ``simulate``'s closed loop of a scenario file (with its filter log) and its plan."""
    plan = make_plan(load_scenario(path))
    return simulate_plan(plan), plan


KNOT = 0.5025
"""The reviewer's knot off the control grid: inside step 50 of h = 0.01."""


def knot_off_grid(safety_filter: str = 'barrier', narrow: float = 0.085, steps: int = 100,
                  vehicle: dict | None = None, reach: float = 2.0) -> dict:
    """
    Return the reviewer's case as a scenario mapping: a waypoint knot at t = 0.5025, h = 0.01.

    The tube moves along x with semi-axes 0.5 and 0.5; at the knot its y semi-axis narrows to
    √``narrow`` (0.29 for 0.085) and widens back after, a kink between grid points t = 0.50
    and 0.51. The two members' targets lie far outside in ±y (at ±``reach``; β 0.1: the LQ
    barely pulls them in), so the filter holds them against the tube's wall.
    """
    data = {
        'name': 'knot_off_grid', 'dimension': 2,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': steps},
        'omega': 0.1, 'min_separation': 0.05,
        'members': [{'name': 'uav1', 'start': [0.0, 0.3], 'target': [1.0, reach], 'beta': 0.1},
                    {'name': 'uav2', 'start': [0.0, -0.3], 'target': [1.0, -reach], 'beta': 0.1}],
        'kappa': [],
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': [0.0, 0.0], 'shape': [[0.25, 0.0], [0.0, 0.25]]},
            {'t': KNOT, 'center': [KNOT, 0.0], 'shape': [[0.25, 0.0], [0.0, narrow]]},
            {'t': 1.0, 'center': [1.0, 0.0], 'shape': [[0.25, 0.0], [0.0, 0.25]]}]},
        'safety': {'filter': safety_filter, 'max_speed': 3.0},
        'flight': {'time_scale': 10.0, 'length_scale': 10.0, 'altitude': 50.0},
    }
    if vehicle is not None:
        data['vehicle'] = vehicle
    return data


def write_scenario(directory: Path, data: dict) -> Path:
    """Write a scenario mapping to ``directory``/<name>.yaml and return the path."""
    path = Path(directory) / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path
