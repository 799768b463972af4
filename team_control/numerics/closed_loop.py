"""
Offline closed loop of the team with sampled feedback.

On step k every member holds u_i = −(K_k[i] X_k + k_k[i]) for h_k = t_k+1 − t_k, so
X_{k+1} = X_k + h_k U_k exactly (paper eq 8 with piecewise-constant controls); with a
``dynamics`` block or ``wind`` the team model of numerics/world/team_model.py moves the team
(x' = A x + B u + w0 (+ w), exact step map), as the simulator node does. The gains
may be dense (:class:`TeamGains`) or structured (numerics/lq/structured.py): both give
``team_command(step, X)`` and ``member(i).command(step, X)``; structured gains are applied
in their per-axis / modal coordinates, never as a dense (mn)² matrix. This
is what the kinematic simulator integrates too, step for step. With a safety filter
(``safety.filter: barrier``) each member's LQ command goes through its own
:class:`~team_control.numerics.safety.filter.SafetyFilter` first, from the same X_k,
exactly as every ``uav_controller`` does. ``simulate_plan`` also applies what a flight's
messages do (numerics/core/wire.py): the members see their positions as read back from poses in
metres and the team moves by the commands as read back from cmd_vel, so a lockstep flight
and ``simulate`` are the same arithmetic and their trajectories are bit-identical. With
vehicles that are not kinematic (a ``vehicle`` block, docs/safety.md §6) ``simulate_plan``
flies them instead on their true continuous paths, asynchronously and late
(numerics/vehicle_loop.py). With ``flight.backend: mujoco`` the members are quadrotors
whose vehicle is derived from ``flight.quadrotor``: ``simulate_plan`` flies them with the
lead-point filter and each member's reference tracker (numerics/quadrotor_loop.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from team_control.errors import ScenarioConflict
from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.core.wire import Wire
from team_control.numerics.lq.gains import Gains, TeamGains
from team_control.numerics.quadrotor_loop import QuadrotorRun, simulate_quadrotors
from team_control.numerics.safety.filter import TeamSafety
from team_control.numerics.safety.filter_log import FilterLog
from team_control.numerics.vehicle_loop import simulate_vehicles, VehicleRun
from team_control.numerics.world.dynamics import is_trivial
from team_control.numerics.world.team_model import integrate_step, team_model, TeamModel
from team_control.numerics.world.wind import wind_of

if TYPE_CHECKING:
    from team_control.numerics.plan import Plan
    from team_control.scenario import Scenario


@dataclass(frozen=True)
class ClosedLoop:
    """A simulated run: the trajectory and, with a safety filter, what the filter did."""

    trajectory: Trajectory
    filter_log: FilterLog | None = None
    vehicles: VehicleRun | None = None
    """With vehicles that are not kinematic: their true continuous paths (else None)."""
    quadrotors: QuadrotorRun | None = None
    """With ``flight.backend: mujoco``: the quadrotors' states at every physics step."""


def simulate_team(gains: Gains, starts: np.ndarray, names: tuple[str, ...],
                  safety: TeamSafety | None = None, margin: float = 0.0,
                  model: TeamModel | None = None, wire: Wire | None = None,
                  by_member: bool | None = None) -> ClosedLoop:
    """
    Fly the team from ``starts`` with ``gains`` (and ``safety``'s filters, if given).

    Each step holds U_k = −(K_k X_k + k_k) for h_k (X_{k+1} = X_k + h_k U_k for x' = u),
    or the filtered command of each member (docs/safety.md §2).

    Parameters
    ----------
    gains : Gains
        Dense or structured team gains on the grid t (steps + 1 times).
    starts : ndarray, shape (m, n)
        The members' positions at t0 [plan units].
    names : tuple of str
        The members' names (m).
    safety : TeamSafety, optional
        The members' safety filters (None: the plain LQ).
    margin : float, optional
        The pose age [plan time] the filters allow for; 0 (exact positions) is
        ``simulate`` and lockstep; a realtime controller allows for one control period.
    model : TeamModel, optional
        The backend that moves the team (None: x' = u, X + h U exactly).
    wire : Wire, optional
        The flight's round trips through metres (None: none). With one, the members
        compute from ``wire.seen(X_k)`` and the team moves by ``wire.applied(U_k)``, which
        is what ``trajectory.u`` holds; ``trajectory.x`` holds the true positions.
    by_member : bool, optional
        Compute the LQ command member by member, from each member's own gains, as the
        controllers do (True), or as one team command (False). None: by member for dense
        gains and with a filter; structured gains without a filter as one team command in
        their own coordinates (O(m) a step, not O(m²); equal to the members' to ~1e-15, not
        bits).

    Returns
    -------
    ClosedLoop
        The trajectory (x (steps + 1, m, n), u (steps, m, n) [plan units]) and, with
        filters, what they did.

    """
    m, n = gains.m, gains.n
    x = np.empty((gains.steps + 1, m * n))
    u = np.empty((gains.steps, m * n))
    x[0] = np.ravel(starts)
    h = np.diff(gains.t)
    log = FilterLog.empty(gains.steps, m) if safety is not None else None
    members = [gains.member(i) for i in range(m)]
    # each member from its own rows, as its controller computes it (bit for bit: the team
    # product can differ in the last bit, and the filter is not smooth)
    if by_member is None:
        by_member = safety is not None or isinstance(gains, TeamGains)
    for step in range(gains.steps):
        X = x[step] if wire is None else wire.seen(x[step])
        if by_member:
            command = np.concatenate([member.command(step, X) for member in members])
        else:
            command = gains.team_command(step, X)
        if safety is not None:
            command = safety.team_command(step, X, command, h[step], log, margin).ravel()
        u[step] = command if wire is None else wire.applied(command)
        if model is None:
            x[step + 1] = integrate_step(x[step], u[step], h[step])
        else:
            x[step + 1] = model.step(u[step].reshape(m, n), float(h[step])).ravel()
    trajectory = Trajectory(t=gains.t.copy(), x=x.reshape(-1, m, n), u=u.reshape(-1, m, n),
                            names=tuple(names))
    return ClosedLoop(trajectory=trajectory, filter_log=log)


def simulate_plan(plan: Plan, margin: float = 0.0) -> ClosedLoop:
    """
    Fly a plan offline as its scenario says (what ``team-control simulate`` runs).

    With every member's filter if ``safety.filter`` is ``barrier`` (eqs 12–14), else the
    plain LQ U_k = −(K_k X_k + k_k); the team moved by ``flight.backend``; positions and
    commands through the flight's round trips (``wire``), as in a lockstep flight.

    Parameters
    ----------
    plan : Plan
        The plan (:func:`~team_control.numerics.plan.make_plan`).
    margin : float, optional
        The pose age [plan time] the filters allow for; 0 (exact positions) is lockstep.

    Returns
    -------
    ClosedLoop
        ``trajectory`` (x (steps + 1, m, n), u (steps, m, n) [plan units]), the filters'
        log, and the true continuous paths of vehicles or quadrotors where the scenario
        has them.

    """
    sc = plan.scenario
    if sc.flight.backend == 'mujoco':
        quadrotors = simulate_quadrotors(plan, filtered=sc.safety.enabled, wind=wind_of(sc))
        return ClosedLoop(trajectory=quadrotors.trajectory, filter_log=quadrotors.filter_log,
                          quadrotors=quadrotors)
    if not sc.kinematic_vehicles:
        if not is_trivial(sc.dynamics) or sc.wind:
            raise ScenarioConflict('vehicle: simulate flies a vehicle block with flight.backend '
                                   'kinematic only without dynamics or wind blocks (with mujoco, '
                                   'wind too)')
        run = simulate_vehicles(plan, filtered=sc.safety.enabled)
        return ClosedLoop(trajectory=run.trajectory, filter_log=run.filter_log, vehicles=run)
    safety = TeamSafety.of_plan(plan) if sc.safety.enabled else None
    wind = wind_of(sc)
    plain = sc.flight.backend == 'kinematic' and is_trivial(sc.dynamics) and wind is None
    model = (None if plain else     # None: X + h U, bit for bit as without the blocks
             team_model(sc.starts, sc.flight.backend, dynamics=sc.dynamics, wind=wind,
                        t0=sc.horizon.t0, **sc.flight.backend_options(sc.horizon.t0)))
    return simulate_team(plan.gains, sc.starts, sc.names, safety, margin, model,
                         wire_of(sc))


def wire_of(scenario: Scenario) -> Wire:
    """
    Return the round trips of a scenario's flight scales (``flight.length_scale``, ...).

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario; only its ``flight`` section is read.

    Returns
    -------
    Wire
        ``length_scale`` [m per plan unit] and ``time_scale`` [s per unit of plan time].

    """
    return Wire(scenario.flight.length_scale, scenario.flight.time_scale)


def simulate(gains: Gains, starts: np.ndarray, names: tuple[str, ...],
             safety: TeamSafety | None = None) -> Trajectory:
    """
    Fly the team from ``starts`` with ``gains``: :func:`simulate_team`'s trajectory alone.

    Parameters
    ----------
    gains : Gains
        Team gains on the grid t (steps + 1 times).
    starts : ndarray, shape (m, n)
        The members' positions at t0 [plan units].
    names : tuple of str
        The members' names (m).
    safety : TeamSafety, optional
        The members' safety filters (None: the plain LQ).

    Returns
    -------
    Trajectory
        x (steps + 1, m, n) and u (steps, m, n) [plan units].

    """
    return simulate_team(gains, starts, names, safety).trajectory
