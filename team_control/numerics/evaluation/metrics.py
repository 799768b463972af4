"""
metrics.json of a run or flight (docs/interface.md §3), in plan units.

The same function serves ``simulate`` (offline trajectory) and ``fly`` (trajectory read
back from the bag), so both files have the same keys.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.evaluation.cost import team_cost
from team_control.numerics.evaluation.stall import stall_times
from team_control.numerics.safety.filter_log import FilterCounts
from team_control.numerics.safety.watch import closest_over_steps, levels, model_of, path_points
from team_control.numerics.tube.ellipsoid import knot_rows, Tube
from team_control.scenario import Dynamics, Scenario


def closest_approach(trajectory: Trajectory, dynamics: Dynamics | None = None
                     ) -> tuple[float, tuple[int, int], float]:
    """
    Minimum over time and pairs of |x_i − x_j| on the members' paths (eq 13 measured).

    On the piecewise-linear paths x_i(t_k + s) = x_i(t_k) + s u_i[k], exact on every step
    (:func:`team_control.numerics.safety.watch.closest_over_steps`: the watch the simulator node
    keeps, step by step, searched over all steps at once). With ``dynamics`` (non-trivial)
    on the model's curved paths instead, certified to
    :data:`team_control.numerics.safety.watch.CURVED_TOL` (docs/math.md §6.1).

    Parameters
    ----------
    trajectory : Trajectory
        x (steps + 1, m, n), u (steps, m, n) [plan units].
    dynamics : Dynamics, optional
        The members' model x' = Ax + Bu + w0 (None or trivial: x' = u).

    Returns
    -------
    distance : float
        The closest approach [plan units].
    pair : tuple of int
        The members (i, j), i < j.
    time : float
        When [plan time].

    """
    t = trajectory.t
    distance, i, j, step, s = closest_over_steps(trajectory.x, trajectory.u, t,
                                                 model_of(dynamics))
    if not np.isfinite(distance):
        return distance, (0, 0), float(t[0])
    return distance, (i, j), float(t[step] + s) if step < len(t) - 1 else float(t[-1])


PositionsAt = Callable[[np.ndarray], np.ndarray]
"""The members' true positions at given plan times: times (T,) → x (T, m, n)."""


def containment(trajectory: Trajectory, tube: Tube, dynamics: Dynamics | None = None,
                path: PositionsAt | None = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the containment levels (x_i − q)ᵀQ⁻¹(x_i − q) of every member (eq 14 measured).

    Sampled at the grid times, the step midpoints and the knots: the tube's breakpoints
    strictly inside a step (a waypoint knot off the grid,
    :func:`~team_control.numerics.safety.filter.knot_rows`), where q and Q kink and the
    level can peak between the other samples (docs/safety.md §3). Between grid points the
    member is where the flight puts it: x_k + s u_k with the held command (x' = u). The grid
    samples are the trajectory's own x_k. A level ≤ 1 is inside.

    Parameters
    ----------
    trajectory : Trajectory
        x (steps + 1, m, n), u (steps, m, n) [plan units].
    tube : Tube
        q(t), Q(t).
    dynamics : Dynamics, optional
        Non-trivial: the members between samples on the model's path (watch.path_points).
    path : callable, optional
        ``path(times)`` the members' true positions (T, m, n) at those times (a vehicle
        flight, :meth:`~team_control.numerics.vehicle_loop.VehicleRun.positions_at`).

    Returns
    -------
    times : ndarray, shape (T,)
        The sample times [plan time], sorted.
    levels : ndarray, shape (T, m)
        Each member's level at each time (dimensionless).

    """
    t = trajectory.t
    mid = 0.5 * (t[:-1] + t[1:])
    step, when, _, _ = knot_rows(t, tube)
    times = np.concatenate([t, mid, when])
    model = model_of(dynamics)
    x_k, u_k = trajectory.x[step], trajectory.u[step]
    if path is not None:
        middle, knots = path(mid), path(when)
    elif model is None:
        middle = trajectory.x[:-1] + 0.5 * np.diff(t)[:, None, None] * trajectory.u
        knots = x_k + (when - t[step])[:, None, None] * u_k
    else:
        middle = path_points(model, t, trajectory.x[:-1], trajectory.u,
                             np.arange(trajectory.steps), mid)
        knots = path_points(model, t, x_k, u_k, step, when) if len(when) else x_k
    x = np.concatenate([trajectory.x, middle, knots])
    order = np.argsort(times, kind='stable')
    times, x = times[order], x[order]
    q, Q = tube.evaluate(times)
    return times, levels(x, q, np.linalg.inv(Q))


def entry_times(levels: np.ndarray, times: np.ndarray) -> list[float | None]:
    """
    Per member, the first time from which it stays inside the tube (level ≤ 1) to the end.

    ``levels`` (T, m) and ``times`` (T,) as :func:`containment` returns them; 0-based
    ``times[0]`` for a member inside throughout, None for one that never settles inside.

    Parameters
    ----------
    levels : ndarray, shape (T, m)
        The members' levels (x_i − q)ᵀQ⁻¹(x_i − q) at ``times`` (≤ 1: inside).
    times : ndarray, shape (T,)
        Sorted times [plan time].

    Returns
    -------
    list of float or None
        One entry per member (m) [plan time].

    """
    out: list[float | None] = []
    for column in levels.T:
        outside = np.flatnonzero(column > 1.0)
        if not len(outside):
            out.append(float(times[0]))
        elif outside[-1] + 1 < len(times):
            out.append(float(times[outside[-1] + 1]))
        else:
            out.append(None)
    return out


def run_metrics(trajectory: Trajectory, tube: Tube, scenario: Scenario, predicted_cost: float,
                method: str, plan_id: str | None = None,
                filter_counts: FilterCounts | None = None,
                cost_inexact: str | None = None, path: PositionsAt | None = None
                ) -> dict[str, Any]:
    """
    Compute the metrics.json dictionary of one run (docs/interface.md §3, plus a few extra keys).

    J is :func:`~team_control.numerics.evaluation.cost.team_cost` on the flown trajectory (paper
    eq 17 as corrected in docs/interface.md §1), ``cost_gap`` = J − V(t0, X0); separation
    and containment are measured by :func:`closest_approach` and :func:`containment`.

    Parameters
    ----------
    trajectory : Trajectory
        x (steps + 1, m, n), u (steps, m, n) [plan units].
    tube : Tube
        The plan's tube.
    scenario : Scenario
        The scenario flown.
    predicted_cost : float
        V(t0, X0) of the plan [plan units].
    method : str
        How the gains were computed (``exact`` or ``euler``).
    plan_id : str, optional
        The plan's id.
    filter_counts : FilterCounts, optional
        What the members' safety filters did (None: no filter ran, all 0).
    cost_inexact : str, optional
        Why J is not the cost of the controls the members applied (a flight whose controls
        could not be recovered exactly; None: it is), written as ``closed_loop_cost_exact``
        and ``closed_loop_cost_inexact_reason``.
    path : callable, optional
        The members' true positions between grid points, where containment is measured (a
        vehicle flight; None: the trajectory's segments), as in :func:`containment`.

    Returns
    -------
    dict
        The keys of docs/interface.md, "metrics.json", in plan units.

    """
    cost = team_cost(trajectory, tube, scenario.omega, scenario.betas, scenario.kappa,
                     scenario.targets, dynamics=scenario.dynamics)
    terminal = trajectory.x[-1]
    distance, pair, t_close = closest_approach(trajectory, scenario.dynamics)
    times, levels = containment(trajectory, tube, scenario.dynamics, path)
    worst_t, worst_i = np.unravel_index(np.argmax(levels), levels.shape)
    max_containment = float(levels[worst_t, worst_i])
    names = trajectory.names
    counts = filter_counts or FilterCounts()
    speeds = np.linalg.norm(trajectory.u, axis=-1)
    entered = entry_times(levels, times)
    return {
        'scenario': scenario.name,
        'plan_id': plan_id,
        'predicted_cost': float(predicted_cost),
        'closed_loop_cost': cost.total,
        'cost_gap': cost.total - float(predicted_cost),
        'closed_loop_cost_exact': cost_inexact is None,
        'closed_loop_cost_inexact_reason': cost_inexact,
        'cost_terms': cost.to_dict(),
        'terminal_positions': terminal.tolist(),
        'terminal_error': np.linalg.norm(terminal - scenario.targets, axis=1).tolist(),
        'min_pairwise_distance': distance,
        'min_pairwise_pair': [names[pair[0]], names[pair[1]]],
        'min_pairwise_time': t_close,
        'max_containment': max_containment,
        'max_containment_member': names[int(worst_i)],
        'max_containment_time': float(times[worst_t]),
        'separation_ok': bool(distance >= scenario.min_separation),
        'contained_ok': bool(max_containment <= 1.0),
        'min_separation': float(scenario.min_separation),
        'members': list(names),
        'steps': int(trajectory.steps),
        'dt': float(scenario.horizon.dt),
        'method': method,
        'safety_filter': scenario.safety.filter,
        'filter_active_steps': counts.active_steps,
        'max_filter_deviation': counts.max_deviation,
        'max_speed_used': float(speeds.max(initial=0.0)),
        'containment_relaxed_steps': counts.relaxed_steps,
        'qp_failures': counts.qp_failures,
        'max_speed': [float(r) if np.isfinite(r) else None for r in scenario.max_speeds],
        'speed_ok': bool(np.all(speeds <= scenario.max_speeds[None, :])),
        'tube_entry_time': dict(zip(names, entered)),
        'stall_time': stall_times(trajectory.t, trajectory.x, scenario.targets,
                                  scenario.max_speeds, float(scenario.min_separation)).tolist(),
        'tube_entry_time_start': float(times[0]),
    }
