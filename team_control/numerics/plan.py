"""
A plan: the tube, the team's gains and the predicted optimal cost of one scenario.

This is what ``team-control plan`` prints, what ``simulate`` flies offline and what the
ellipsoid planner node publishes: one function, :func:`make_plan`, for all of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import hashlib
import json

from team_control.errors import ScenarioConflict
from team_control.numerics.core.plain import plain_form
from team_control.numerics.lq.backward import Progress
from team_control.numerics.lq.euler import solve_euler
from team_control.numerics.lq.gains import Gains
from team_control.numerics.lq.moments import dynamic_moments, tube_moments, tube_points
from team_control.numerics.lq.problem import TeamLQ
from team_control.numerics.lq.sampled import solve_sampled_dynamics
from team_control.numerics.lq.structured import detect_structure, solve_structured, Structure
from team_control.numerics.tube.build import build_tube
from team_control.numerics.tube.ellipsoid import Tube
from team_control.numerics.tube.report import tube_report, TubeReport
from team_control.numerics.world.dynamics import is_trivial
from team_control.scenario import Scenario


@dataclass(frozen=True)
class Plan:
    """
    Tube, gains and predicted cost V(t0, X0) of a scenario, tagged with a plan id.

    ``gains`` is a dense :class:`TeamGains` or structured gains (per-axis, modal,
    uniform; numerics/lq/structured.py), whichever path ``structure`` names.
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


def plan_id(scenario: Scenario, method: str) -> str:
    """
    Hash everything that determines the plan (scenario content and method) to a short digest.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario; its whole content (``plain_form``) enters the digest.
    method : str
        ``exact`` or ``euler``.

    Returns
    -------
    str
        The first 16 hex digits of the SHA-256 of the JSON of (scenario, method).

    """
    text = json.dumps({'scenario': plain_form(scenario), 'method': method}, sort_keys=True,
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
    uniform κ (:func:`~team_control.numerics.lq.structured.detect_structure`); every path is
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
