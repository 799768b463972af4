"""Scenario files for the ROS tests: shipped scenarios with other steps; their offline flight."""

from __future__ import annotations

from pathlib import Path

from team_control.numerics.closed_loop import ClosedLoop, simulate_plan
from team_control.numerics.plan import make_plan, Plan
from team_control.numerics.trajectory import Trajectory
from team_control.scenario_loader import load_scenario
import yaml

CONFIG = Path(__file__).resolve().parents[1] / 'config'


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
