"""Scenario files for the ROS tests: shipped scenarios with other steps; their offline flight."""

from __future__ import annotations

from pathlib import Path

from team_control.numerics.closed_loop import simulate
from team_control.numerics.plan import make_plan, Plan
from team_control.numerics.trajectory import Trajectory
from team_control.scenario_loader import load_scenario
import yaml

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def scenario_copy(directory: Path, source: str | Path, steps: int | None = None,
                  **flight: object) -> Path:
    """
    Write ``directory``/<stem>_copy.yaml: config/``source`` with other steps or flight scales.

    ``source`` is a path or the name of a file in config/; ``flight`` updates the
    scenario's ``flight`` section (e.g. ``time_scale=4.0``).
    """
    source = CONFIG / source if isinstance(source, str) else Path(source)
    data = yaml.safe_load(source.read_text())
    if steps is not None:
        data['horizon']['steps'] = steps
    if flight:
        data['flight'].update(flight)
    path = Path(directory) / f'{source.stem}_copy.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def offline(path: Path) -> tuple[Trajectory, Plan]:
    """Return the offline closed loop of a scenario file (what `simulate` flies) and its plan."""
    scenario = load_scenario(path)
    plan = make_plan(scenario)
    return simulate(plan.gains, scenario.starts, scenario.names), plan
