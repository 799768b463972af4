"""
Independent checks of a constrained tube: every hard constraint on a dense grid.

The distances to the obstacles are computed here from scratch (the secular equation by
bisection, the separation of two ellipsoids as a conic program with clarabel), apart from
the package's own geometry.
"""

from __future__ import annotations

import math

import clarabel
import numpy as np
from scipy.optimize import brentq
from scipy.sparse import csc_matrix
from team_control.numerics.tube.constrained import ConstrainedTube
from team_control.numerics.tube.rates import required_speed


ROUND = 1e-9
"""Tolerance of the checks, relative to each bound (the NLP tightens every row by 1e-9)."""


def dense_times(horizon) -> np.ndarray:
    """Grid points and 4 equally spaced points inside every step."""
    grid = horizon.grid
    inside = grid[:-1, None] + np.diff(grid)[:, None] * (np.arange(1, 5) / 5.0)
    return np.unique(np.concatenate([grid, inside.ravel()]))


def distance_to_ellipsoid(z: np.ndarray, q: np.ndarray, Q: np.ndarray) -> float:
    """Distance from z outside E(q, Q) to it: φ(μ) = Σ e_i y_i²/(e_i + μ)² − 1 = 0 for μ > 0."""
    e, U = np.linalg.eigh(Q)
    y = U.T @ (z - q)
    if np.sum(y * y / e) <= 1.0:
        return 0.0

    def phi(mu: float) -> float:
        return float(np.sum(e * y * y / (e + mu) ** 2) - 1.0)

    mu = brentq(phi, 0.0, math.sqrt(e.max()) * np.linalg.norm(y) + 1.0, xtol=1e-15, rtol=1e-15)
    return float(np.linalg.norm(y - e * y / (e + mu)))


def ellipsoid_distance(q1, Q1, q2, Q2) -> float:
    """
    Distance between E(q1, Q1) and E(q2, Q2): min s, |x − y| ≤ s, x ∈ E1, y ∈ E2 (an SOCP).

    Variables z = (s, x, y); each cone row is slack = b − A z in a second-order cone.
    """
    n = len(q1)
    R1, R2 = (np.linalg.cholesky(np.linalg.inv(Q)) for Q in (Q1, Q2))
    size = 1 + 2 * n
    A = np.zeros((3 * (n + 1), size))
    b = np.zeros(3 * (n + 1))
    A[0, 0] = -1.0                                    # (s, x − y)
    A[1:n + 1, 1:n + 1] = -np.eye(n)
    A[1:n + 1, n + 1:] = np.eye(n)
    for k, (R, q, cols) in enumerate(((R1, q1, slice(1, n + 1)), (R2, q2, slice(n + 1, size)))):
        top = (k + 1) * (n + 1)
        b[top] = 1.0                                  # (1, Rᵀ(x − q))
        A[top + 1:top + n + 1, cols] = -R.T
        b[top + 1:top + n + 1] = -R.T @ np.asarray(q, dtype=float)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    cost = np.zeros(size)
    cost[0] = 1.0
    solver = clarabel.DefaultSolver(csc_matrix((size, size)), cost, csc_matrix(A), b,
                                    [clarabel.SecondOrderConeT(n + 1)] * 3, settings)
    solution = solver.solve()
    assert str(solution.status) in ('Solved', 'AlmostSolved'), solution.status
    return float(solution.x[0])


def check_tube(tube: ConstrainedTube, scenario) -> dict:
    """Check every hard constraint on the dense flight grid; return the worst margins."""
    spec, hz = scenario.ellipsoid, scenario.horizon
    b = spec.bounds
    t = dense_times(hz)
    q, Q = tube.evaluate(t)
    # rates of the interpolant from its own samples (consecutive samples share an interval)
    dt = np.diff(t)
    dq = np.diff(q, axis=0) / dt[:, None]
    dQ = np.diff(Q, axis=0) / dt[:, None, None]
    A, B, C, T = (np.asarray(X, dtype=float) for X in (spec.A, spec.B, spec.C, spec.T))
    margins = {}
    for end in (0, 1):
        qe, Qe = q[end:len(t) - 1 + end], Q[end:len(t) - 1 + end]
        v = np.linalg.solve(C, (dq - qe @ A.T).T).T
        V = np.linalg.solve(B, np.linalg.solve(B, (dQ - T @ Qe - Qe @ T.T)).transpose(0, 2, 1))
        if b.mu is not None:
            margins.setdefault('mu', []).append(b.mu ** 2 - np.einsum('ti,ti->t', v, v))
        if b.upsilon is not None:
            margins.setdefault('upsilon', []).append(b.upsilon ** 2 - np.sum(V * V, axis=(1, 2)))
    out = {key: float(np.min(value)) / (getattr(b, key) ** 2) for key, value in margins.items()}
    size = (np.trace(Q, axis1=1, axis2=2) if spec.volume_measure == 'trace'
            else np.sum(Q * Q, axis=(1, 2)))
    if b.lambda_plus is not None:
        out['lambda_plus'] = float(b.lambda_plus ** 2 - size.max()) / b.lambda_plus ** 2
    if b.lambda_minus is not None:
        out['lambda_minus'] = float(size.min() - b.lambda_minus ** 2) / b.lambda_minus ** 2
    out['min_eig'] = float(np.linalg.eigvalsh(Q)[:, 0].min() - spec.min_eig) / spec.min_eig
    if spec.terminal == 'hard':
        qN, QN = tube.evaluate(np.array([hz.theta]))
        gap = (np.sum((qN[0] - spec.target.center) ** 2)
               + np.sum((QN[0] - spec.target.shape) ** 2))
        out['target'] = float(spec.target.sigma ** 2 - gap) / spec.target.sigma ** 2
    for o in scenario.obstacles:
        c = o.center_at(hz.grid, hz.t0)
        qg, Qg = tube.evaluate(hz.grid)
        if o.kind == 'sphere':
            d = np.array([distance_to_ellipsoid(c[k], qg[k], Qg[k]) for k in range(len(c))])
            d = d - o.radius
        else:
            d = np.array([ellipsoid_distance(qg[k], Qg[k], c[k], o.shape) for k in range(len(c))])
        out[f'clear:{o.name}'] = float(np.min(d) - o.clearance)
    if spec.team is not None:
        reach = required_speed(tube, hz.grid)
        out['reach'] = (spec.team.max_speed - reach.required) / spec.team.max_speed
    return out


def assert_all_hold(margins: dict) -> None:
    bad = {key: value for key, value in margins.items() if value < -ROUND}
    assert not bad, f'violated: {bad} (all margins {margins})'


def member_obstacle_margin(trajectory, obstacle, t0: float) -> float:
    """
    Smallest level − 1 of the members in the obstacle over the whole flight, exact.

    On a step x(s) = x_k + s u_k and c(s) = c_k + s w, so z = S^(-1/2)(x − c) is affine in s
    and |z|² a quadratic: its minimum on [t_k, t_k+1] is at an end or at the vertex.
    """
    S = obstacle.matrix
    W = np.linalg.inv(np.linalg.cholesky(S))          # |W z|² = zᵀ S⁻¹ z
    t = trajectory.t
    worst = np.inf
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        c = obstacle.center_at(np.array([t[k]]), t0)[0]
        z0 = (trajectory.x[k] - c) @ W.T                 # (m, n)
        dz = (trajectory.u[k] - obstacle.velocity) @ W.T
        a = np.sum(dz * dz, axis=1)
        bb = 2 * np.sum(z0 * dz, axis=1)
        s = np.clip(np.where(a > 0, -bb / (2 * np.where(a > 0, a, 1)), 0.0), 0.0, h)
        value = np.sum((z0 + s[:, None] * dz) ** 2, axis=1)
        end = np.sum((z0 + h * dz) ** 2, axis=1)
        worst = min(worst, float(np.min(value)), float(np.min(end)),
                    float(np.min(np.sum(z0 * z0, axis=1))))
    return worst - 1.0
