"""
How fast the tube's boundary moves: the speed a member needs to stay inside (eqs 12 and 14).

The reach R(t) = max over unit d of (−ḣ(d, t))⁺, ḣ the normal speed of the boundary of
E(q, Q) in direction d (support function h = qᵀd + √(dᵀQd)); on a control grid, the excess of
one step over the straight motion between its samples. The derivation is in
:mod:`team_control.numerics.safety.fit` (check 1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from team_control.numerics.geometry.sphere import (direction_candidates, eigenvectors,
                                                   maximise_on_sphere, start_step)
from team_control.numerics.tube.ellipsoid import Tube, WaypointTube
from team_control.scenario import OptimalTubeSpec

FD_STEP = 1e-5
FD_STEP_ONE_SIDED = 1e-6
"""Finite-difference steps (relative to the horizon) for tubes without known rates."""
ROUNDING = 1e-9
"""Relative tolerance of every comparison (so equalities pass despite rounding)."""
CHUNK = 256
"""Times per batch of the direction searches (memory ~ CHUNK × 220 directions)."""


def tube_rates(tube: Tube, t: np.ndarray, side: str = 'right') -> tuple[np.ndarray, np.ndarray]:
    """
    Return q'(t), shape (T, n), and Q'(t), shape (T, n, n).

    Waypoints: v = q', V = Q' of the segment (``side`` 'left' takes the segment ending
    at t, which differs at a knot). Mode optimal: q' = A q + C v, Q' = T Q + Q Tᵀ +
    B V Bᵀ. Any other tube: a central finite difference of ``evaluate`` (one-sided at
    the ends of the horizon and on the chosen ``side`` at its breakpoints).

    Parameters
    ----------
    tube : Tube
        q(t), Q(t) [plan units].
    t : array_like
        Times, a scalar or shape (T,) [plan time], in [t0, θ].
    side : str, optional
        ``'right'`` or ``'left'``: the one-sided rate taken at a knot / breakpoint.

    Returns
    -------
    q_dot : numpy.ndarray
        q'(t), shape (T, n) [plan units per unit plan time].
    Q_dot : numpy.ndarray
        Q'(t), shape (T, n, n) [plan units² per unit plan time].

    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if isinstance(tube, WaypointTube):
        return tube.controls(t if side == 'right' else np.nextafter(t, -np.inf))
    spec = getattr(tube, 'spec', None)
    if isinstance(spec, OptimalTubeSpec):
        q, Q = tube.evaluate(t)
        v, V = tube.controls(t)
        A, B, C, T = (np.asarray(X, dtype=float) for X in (spec.A, spec.B, spec.C, spec.T))
        return q @ A.T + v @ C.T, T @ Q + Q @ T.T + B @ V @ B.T
    span = tube.theta - tube.t0
    at_break = np.isin(t, np.asarray(tube.breakpoints, dtype=float))
    # one-sided three-point stencils at the ends and (on ``side``) at breakpoints
    forward = (t - FD_STEP * span < tube.t0) | (at_break & (side == 'right'))
    backward = ~forward & ((t + FD_STEP * span > tube.theta) | (at_break & (side == 'left')))
    central = ~forward & ~backward
    delta = np.where(central, FD_STEP, FD_STEP_ONE_SIDED) * span
    sign = np.where(backward, -1.0, 1.0)
    points = np.stack([t, t + sign * delta, np.where(central, t - delta, t + 2 * sign * delta)])
    weights = np.where(central, [[0.0], [0.5], [-0.5]], [[-1.5], [2.0], [-0.5]] * sign) / delta
    q, Q = tube.evaluate(points.ravel())
    q = q.reshape(3, t.size, -1)
    Q = Q.reshape((3, t.size) + Q.shape[1:])
    return (np.einsum('st,stn->tn', weights, q), np.einsum('st,stab->tab', weights, Q))


def _quad(d: np.ndarray, S: np.ndarray) -> np.ndarray:
    """dᵀ S d for directions (T, K, n) and matrices (T, n, n): (T, K)."""
    value: np.ndarray = np.sum((d @ S) * d, axis=-1)
    return value


def support_rate(q_dot: np.ndarray, Q: np.ndarray, Q_dot: np.ndarray,
                 d: np.ndarray) -> np.ndarray:
    """
    ḣ(d) = q'ᵀd + dᵀQ'd / (2√(dᵀQd)): the boundary's outward normal speed at normal d (T, K).

    Parameters
    ----------
    q_dot : numpy.ndarray
        q'(t), shape (T, n) [plan units per unit plan time].
    Q : numpy.ndarray
        Q(t), shape (T, n, n) [plan units²], positive definite.
    Q_dot : numpy.ndarray
        Q'(t), shape (T, n, n) [plan units² per unit plan time].
    d : numpy.ndarray
        Unit normals, K per time, shape (T, K, n).

    Returns
    -------
    numpy.ndarray
        ḣ(d), shape (T, K) [plan units per unit plan time]; > 0 where the boundary moves
        outwards.

    """
    rate: np.ndarray = (np.einsum('tn,tkn->tk', q_dot, d)
                        + _quad(d, Q_dot) / (2.0 * np.sqrt(_quad(d, Q))))
    return rate


def inward_speed(q_dot: np.ndarray, Q: np.ndarray,
                 Q_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    R = max over unit d of (−ḣ(d))⁺ at each of T times, and the worst normal d (T, n).

    Parameters
    ----------
    q_dot : numpy.ndarray
        q'(t), shape (T, n) [plan units per unit plan time].
    Q : numpy.ndarray
        Q(t), shape (T, n, n) [plan units²], positive definite.
    Q_dot : numpy.ndarray
        Q'(t), shape (T, n, n) [plan units² per unit plan time].

    Returns
    -------
    R : numpy.ndarray
        The fastest inward normal speed, ≥ 0, shape (T,) [plan units per unit plan time].
    d : numpy.ndarray
        The maximising unit normal, shape (T, n).

    """
    n = Q.shape[1]
    cand = direction_candidates(n, _rate_extras(q_dot, Q, Q_dot))
    value, d = maximise_on_sphere(lambda x: -support_rate(q_dot, Q, Q_dot, x), cand,
                                  start_step(n))
    return np.maximum(value, 0.0), d


def _rate_extras(q_dot: np.ndarray, Q: np.ndarray, Q_dot: np.ndarray) -> list[np.ndarray]:
    """Per-time extra candidate directions: eigenvectors of Q and Q', and q'."""
    return [eigenvectors(Q), eigenvectors(Q_dot), q_dot[:, None, :]]


def step_excess(q: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Excess of E_k over E_{k+1} for consecutive samples: e_k = max_d (h_k(d) − h_{k+1}(d))⁺.

    e_k = max over x ∈ E_k of dist(x, E_{k+1}): the distance a member anywhere in E_k
    may have to cover to be in E_{k+1}. Returns e (T − 1,) and the worst normals.

    Parameters
    ----------
    q : numpy.ndarray
        Centres at consecutive samples, shape (T, n) [plan units].
    Q : numpy.ndarray
        Shapes at the same samples, shape (T, n, n) [plan units²], positive definite.

    Returns
    -------
    e : numpy.ndarray
        The excess of each E_k over E_{k+1}, ≥ 0, shape (T − 1,) [plan units].
    d : numpy.ndarray
        The maximising unit normals, shape (T − 1, n).

    """
    q0, q1, Q0, Q1 = q[:-1], q[1:], Q[:-1], Q[1:]
    dq = q0 - q1
    dQ = Q0 - Q1

    def f(d: np.ndarray) -> np.ndarray:
        # √a − √b = (a − b) / (√a + √b): no cancellation when the step is small
        change: np.ndarray = (np.einsum('tn,tkn->tk', dq, d)
                              + _quad(d, dQ) / (np.sqrt(_quad(d, Q0)) + np.sqrt(_quad(d, Q1))))
        return change

    n = Q.shape[1]
    cand = direction_candidates(n, [eigenvectors(Q0), eigenvectors(dQ), dq[:, None, :]])
    value, d = maximise_on_sphere(f, cand, start_step(n))
    return np.maximum(value, 0.0), d


@dataclass(frozen=True)
class Reach:
    """
    The speed a member needs to stay inside the tube from anywhere (see the module docstring).

    ``required`` = max(``rate``, ``step``) at ``time``; ``rate`` = max R(t) over the grid
    and both sides of the breakpoints (at ``rate_time``, worst normal ``rate_normal``);
    ``step`` = max e_k / h_k (the step [t_k, t_k+1] starting at ``step_time``).
    """

    required: float
    time: float
    rate: float
    rate_time: float
    rate_normal: np.ndarray
    step: float
    step_time: float


def chunked(fn: Callable[..., tuple[np.ndarray, np.ndarray]], *arrays: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """
    Apply ``fn`` to CHUNK rows of ``arrays`` at a time (bounded memory); concatenate.

    Parameters
    ----------
    fn : callable
        Arrays of ≤ CHUNK rows each → a pair of arrays over those rows (e.g.
        :func:`inward_speed`).
    *arrays : numpy.ndarray
        The inputs, all with the same first axis (N, ...); at least one, N ≥ 1.

    Returns
    -------
    tuple of numpy.ndarray
        ``fn``'s two outputs over all N rows, concatenated along the first axis.

    """
    parts = [fn(*(a[lo:lo + CHUNK] for a in arrays)) for lo in range(0, len(arrays[0]), CHUNK)]
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))


def first_max(values: np.ndarray) -> int:
    """
    Index of the first value within rounding of the maximum (the earliest worst time).

    Parameters
    ----------
    values : numpy.ndarray
        Values, shape (N,), N ≥ 1, finite.

    Returns
    -------
    int
        The least i with values[i] ≥ max − ROUNDING · max(1, |max|).

    """
    top = float(np.max(values))
    return int(np.argmax(values >= top - ROUNDING * max(1.0, abs(top))))


def required_speed(tube: Tube, grid: np.ndarray) -> Reach:
    """
    Evaluate the reach check of ``tube`` on ``grid`` (the flight's control grid).

    The speed a member needs to stay inside E(q(t), Q(t)) from anywhere: the fastest inward
    normal speed R(t) of the tube's boundary, and the per-step excess e_k of E(t_k) over
    E(t_k+1) divided by h_k (see the module docstring).

    Parameters
    ----------
    tube : Tube
        q(t), Q(t) [plan units].
    grid : ndarray, shape (steps + 1,)
        The control grid [plan time].

    Returns
    -------
    Reach
        ``required`` = max(``rate``, ``step``) [plan units per unit plan time], and where.

    """
    grid = np.asarray(grid, dtype=float)
    q_grid, Q_grid = tube.evaluate(grid)
    Q = Q_grid
    q_dot, Q_dot = tube_rates(tube, grid, 'right')
    breaks = np.asarray(tube.breakpoints, dtype=float)
    breaks = breaks[(breaks > grid[0]) & (breaks <= grid[-1])]
    times = grid
    if breaks.size:
        _, Qb = tube.evaluate(breaks)
        qb_dot, Qb_dot = tube_rates(tube, breaks, 'left')
        times = np.concatenate([grid, breaks])
        Q = np.concatenate([Q, Qb])
        q_dot = np.concatenate([q_dot, qb_dot])
        Q_dot = np.concatenate([Q_dot, Qb_dot])
    rate, normal = chunked(inward_speed, q_dot, Q, Q_dot)
    order = np.argsort(times, kind='stable')
    i = int(order[first_max(rate[order])])
    if grid.size > 1:
        excess = np.concatenate([
            step_excess(q_grid[lo:lo + CHUNK + 1], Q_grid[lo:lo + CHUNK + 1])[0]
            for lo in range(0, grid.size - 1, CHUNK)])
        per_step = excess / np.diff(grid)
        k = first_max(per_step)
        step, step_time = float(per_step[k]), float(grid[k])
    else:
        step, step_time = 0.0, float(grid[0])
    rate_value, rate_time = float(rate[i]), float(times[i])
    if rate_value >= step:
        required, time = rate_value, rate_time
    else:
        required, time = step, step_time
    return Reach(required=required, time=time, rate=rate_value, rate_time=rate_time,
                 rate_normal=normal[i], step=step, step_time=step_time)
