"""
A plan: the tube, the team's gains and the predicted optimal cost of one scenario.

This is what ``team-control plan`` prints, what ``simulate`` flies offline and what the
ellipsoid planner node publishes: one function, :func:`make_plan`, for all of them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
import hashlib
import json

import numpy as np

from team_control.errors import ScenarioConflict
from team_control.numerics.backward import Progress
from team_control.numerics.dynamics import is_trivial
from team_control.numerics.euler import solve_euler
from team_control.numerics.gains import Gains
from team_control.numerics.moments import dynamic_moments, tube_moments, tube_points
from team_control.numerics.sampled import solve_sampled_dynamics
from team_control.numerics.structured import detect_structure, solve_structured, Structure
from team_control.numerics.team_lq import TeamLQ
from team_control.numerics.tube import build_tube, Tube
from team_control.numerics.tube_report import tube_report, TubeReport
from team_control.scenario import Scenario, uniform_kappa_value


@dataclass(frozen=True)
class Plan:
    """
    Tube, gains and predicted cost V(t0, X0) of a scenario, tagged with a plan id.

    ``gains`` is a dense :class:`TeamGains` or structured gains (per-axis, modal,
    uniform; numerics/structured.py), whichever path ``structure`` names.
    """

    scenario: Scenario
    tube: Tube
    gains: Gains
    tube_report: TubeReport
    plan_id: str
    structure: Structure | None = None

    @cached_property
    def lq(self) -> TeamLQ:
        """Return the team LQ of the scenario (built on demand: L_κ is m × m)."""
        return TeamLQ.from_scenario(self.scenario)

    @property
    def method(self) -> str:
        """How the gains were computed (``exact`` or ``euler``)."""
        return self.gains.method

    @property
    def predicted_cost(self) -> float:
        """V(t0, X0): the optimal cost the value function predicts from the starts."""
        return self.gains.value(self.scenario.starts)


LARGE_ARRAY = 100_000
"""Arrays with more elements than this (a large team's κ) are hashed by their bytes."""


def _plain(value: object) -> object:
    """
    JSON-able form of scenario values (arrays to nested lists, exact float repr).

    Large arrays become the SHA-256 of their float64 bytes (κ at m = 10 000 has 10⁸
    entries), a large uniform κ held in O(m) (``kappa: {uniform: ..}``) its shape and
    value; ``planner_path: auto`` and absent ``dynamics`` / ``wind`` blocks are left out,
    so the ids of plans from files without them are unchanged.
    """
    if isinstance(value, np.ndarray):
        uniform = uniform_kappa_value(value, dense=False) if value.size > LARGE_ARRAY else None
        if uniform is not None:   # kappa: {uniform: ..} held in O(m): its value, not 10⁸ bytes
            return {'shape': list(value.shape), 'uniform': uniform}
        if value.size > LARGE_ARRAY:
            data = np.ascontiguousarray(value, dtype=np.float64)
            return {'shape': list(value.shape), 'sha256': hashlib.sha256(data.data).hexdigest()}
        return value.tolist()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name != 'source'
                and not (f.name == 'planner_path' and getattr(value, f.name) == 'auto')
                and not (f.name in ('dynamics', 'wind') and getattr(value, f.name) is None)}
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
    Compute the tube and the team gains of ``scenario``: the plan every flight flies.

    The team gains are the exact sampled-data optimum (docs/math.md §3): on each step the
    control U_k = −(K_k X_k + k_k) is held, and the predicted optimal cost is
    V(t0, X0) = X0ᵀP0 X0 + 2 p0ᵀX0 + r0. They take the cheapest exact path the team's
    structure allows (or the scenario's ``planner_path``): dense, per-axis, modal, both,
    uniform κ (:func:`~team_control.numerics.structured.detect_structure`); every path is
    the same optimum.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario (:func:`team_control.scenario_loader.load_scenario`), plan units.
    method : str, optional
        ``exact`` (the sampled-data optimum) or ``euler`` (the paper's explicit Euler, x' = u
        only); None takes the scenario's ``method``.
    progress : callable, optional
        ``progress(done, total)`` called as the backward recursion advances.

    Returns
    -------
    Plan
        The scenario, its tube q(t), Q(t), the gains on the grid t (steps + 1 times), the
        tube report and a plan id; ``plan.predicted_cost`` is V(t0, X0) [plan units].

    Raises
    ------
    IllPosedError
        The tube's or the team's Riccati solution escapes (a conjugate point).
    ScenarioConflict
        A forced planner path the structure does not allow, ``euler`` with dynamics, or a
        tube shape Q(t) that leaves the positive definite cone (the team cost weighs
        Q⁻¹(t): no gains exist for such a tube).
    TubeInfeasible, TubeBlocked
        ``mode: constrained`` finds no tube, or proves that none exists.

    """
    method = method or scenario.method
    grid = scenario.horizon.grid
    tube = build_tube(scenario.ellipsoid, scenario.horizon)
    report = tube_report(tube, scenario.ellipsoid, scenario.horizon, scenario.obstacles)
    shape = report['positive_definite']
    if not shape.ok:
        raise ScenarioConflict(
            "ellipsoid: the tube's shape Q(t) is not positive definite at "
            f't = {shape.time:.6g} (smallest eigenvalue {shape.value:.3g}); the '
            'team cost needs Q(t) ≻ 0 on the whole horizon')
    dynamics = scenario.dynamics
    gains: Gains
    if method == 'exact' and not is_trivial(dynamics):
        assert dynamics is not None
        # Case 3 (docs/math.md §6): the dense exact recursion with the step map and weights
        # of x' = A x + B u + w0
        structure = detect_structure(scenario, None, method, scenario.planner_path)
        gains = solve_sampled_dynamics(TeamLQ.from_scenario(scenario),
                                       dynamic_moments(tube, grid, dynamics), grid, progress)
    elif method == 'exact':
        moments = tube_moments(tube, grid)
        structure = detect_structure(scenario, moments, method, scenario.planner_path)
        gains = solve_structured(structure, scenario, moments, grid, progress)
    elif method == 'euler' and not is_trivial(dynamics):
        raise ScenarioConflict("method: euler does not model dynamics (it integrates x' = u); use "
                               'method exact with a dynamics block')
    elif method == 'euler':
        structure = detect_structure(scenario, None, method, scenario.planner_path)
        gains = solve_euler(TeamLQ.from_scenario(scenario), tube_points(tube, grid), progress)
    else:
        raise ValueError(f'unknown method {method!r}')
    return Plan(scenario=scenario, tube=tube, gains=gains, tube_report=report,
                plan_id=plan_id(scenario, method), structure=structure)
