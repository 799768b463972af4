"""
A plan: the tube, the team's gains and the predicted optimal cost of one scenario.

This is what ``team-control plan`` prints, what ``simulate`` flies offline and what the
ellipsoid planner node publishes: one function, :func:`make_plan`, for all of them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import hashlib
import json

import numpy as np

from team_control.errors import BadInput
from team_control.numerics.euler import solve_euler
from team_control.numerics.gains import TeamGains
from team_control.numerics.moments import tube_moments, tube_points
from team_control.numerics.sampled import Progress, solve_sampled
from team_control.numerics.team_lq import TeamLQ
from team_control.numerics.tube import build_tube, Tube
from team_control.numerics.tube_report import tube_report, TubeReport
from team_control.scenario import Scenario


@dataclass(frozen=True)
class Plan:
    """Tube, gains and predicted cost V(t0, X0) of a scenario, tagged with a plan id."""

    scenario: Scenario
    tube: Tube
    lq: TeamLQ
    gains: TeamGains
    tube_report: TubeReport
    plan_id: str

    @property
    def method(self) -> str:
        """How the gains were computed (``exact`` or ``euler``)."""
        return self.gains.method

    @property
    def predicted_cost(self) -> float:
        """V(t0, X0): the optimal cost the value function predicts from the starts."""
        return self.gains.value(self.scenario.starts)


def _plain(value: object) -> object:
    """JSON-able form of scenario values (arrays to nested lists, exact float repr)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name != 'source'}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def plan_id(scenario: Scenario, method: str) -> str:
    """Hash everything that determines the plan (scenario content and method) to a short digest."""
    text = json.dumps({'scenario': _plain(scenario), 'method': method}, sort_keys=True,
                      default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def make_plan(scenario: Scenario, method: str | None = None,
              progress: Progress | None = None) -> Plan:
    """
    Compute the tube and the team gains of ``scenario``.

    Raises IllPosedError when the tube's or the team's Riccati solution escapes, and
    BadInput when the tube's shape Q(t) leaves the positive definite cone (the team cost
    weighs Q⁻¹(t): no gains exist for such a tube).
    """
    method = method or scenario.method
    grid = scenario.horizon.grid
    tube = build_tube(scenario.ellipsoid, scenario.horizon)
    report = tube_report(tube, scenario.ellipsoid, scenario.horizon, scenario.obstacles)
    shape = report['positive_definite']
    if not shape.ok:
        raise BadInput("ellipsoid: the tube's shape Q(t) is not positive definite at "
                       f't = {shape.time:.6g} (smallest eigenvalue {shape.value:.3g}); the '
                       'team cost needs Q(t) ≻ 0 on the whole horizon')
    lq = TeamLQ.from_scenario(scenario)
    if method == 'exact':
        gains = solve_sampled(lq, tube_moments(tube, grid), grid, progress)
    elif method == 'euler':
        gains = solve_euler(lq, tube_points(tube, grid), progress)
    else:
        raise ValueError(f'unknown method {method!r}')
    return Plan(scenario=scenario, tube=tube, lq=lq, gains=gains, tube_report=report,
                plan_id=plan_id(scenario, method))
