"""
Distances between ellipsoids, exact to rounding (numpy only).

Nothing is sampled in space:

Everything is exact to rounding, nothing is sampled in space:

* :func:`point_ellipsoid_distance` — the signed Euclidean distance from points z to
  the ellipsoids E(q, Q) = {x : (x − q)ᵀQ⁻¹(x − q) ≤ 1} (negative inside: minus the
  distance to the boundary). The nearest boundary point is x = Q (Q + μI)⁻¹ (z − q) + q
  for the Lagrange multiplier μ, the root of the secular equation

      φ(μ) = Σ_i e_i y_i² / (e_i + μ)² − 1 = 0,     y = Uᵀ(z − q), Q = U diag(e) Uᵀ,

  φ is decreasing and convex on (−e_min, ∞), so the root is unique there: μ > 0 for
  a point outside, μ ∈ (−e_min, 0) inside. It is found by Newton's method from the
  safe side (monotone, no overshoot) with a bisection safeguard, to rounding; then
  |x − z| = |μ| |(diag(e) + μI)⁻¹ y|. The "hard case" (y has no component along the
  eigenvector of e_min and φ(−e_min) ≤ 0, e.g. the centre itself) is solved in
  closed form.
* :func:`ellipsoid_separation` — the signed distance between two ellipsoids, the
  largest over unit d of dᵀ(q₂ − q₁) − √(dᵀQ₁d) − √(dᵀQ₂d) (minus the support
  functions of E₁ in d and of E₂ in −d): the distance when they are apart (the
  function is concave and positively homogeneous, so a local maximum with a positive
  value is the global one), minus the penetration depth when they overlap.
  Maximised with the pattern search on the sphere of :mod:`team_control.numerics.geometry.sphere`
  (to 1e-7 rad; the value is stationary there, so it is found to ~1e-14 relative).
  :func:`ellipsoid_separation_bounds` also returns an upper bound from the two support
  points of the best direction, so the test can see the gap.
"""

from __future__ import annotations

import numpy as np

from team_control.numerics.geometry.sphere import (direction_candidates, eigenvectors,
                                                   maximise_on_sphere, start_step)

NEWTON_ITERATIONS = 200
"""Cap on the safeguarded Newton iterations of the secular equation (typically < 30)."""


def _eig(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Q = np.asarray(Q, dtype=float)
    return np.linalg.eigh(0.5 * (Q + np.swapaxes(Q, -1, -2)))


def point_ellipsoid_distance(z: np.ndarray, q: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """
    Signed distance from points z to E(q, Q) (see the module docstring), shape (T,).

    ``z`` and ``q`` have shape (T, n) (or (n,)), ``Q`` (T, n, n) (or (n, n)); broadcast.

    Parameters
    ----------
    z : array_like
        The points, shape (T, n) or (n,), any length unit (the same for ``q``; ``Q`` in its
        square).
    q : array_like
        The ellipsoid centres, shape (T, n) or (n,).
    Q : array_like
        The shape matrices, symmetric positive definite, shape (T, n, n) or (n, n); only
        the symmetric part is used.

    Returns
    -------
    numpy.ndarray
        The signed Euclidean distance from z to the boundary of E(q, Q), shape (T,) with T
        the largest of the three leading sizes, in the unit of z: > 0 outside, < 0 inside
        (minus the distance to the boundary), 0 on it.

    """
    z = np.atleast_2d(np.asarray(z, dtype=float))
    q = np.atleast_2d(np.asarray(q, dtype=float))
    Q = np.asarray(Q, dtype=float)
    if Q.ndim == 2:
        Q = Q[None]
    T = max(z.shape[0], q.shape[0], Q.shape[0])
    z, q = np.broadcast_to(z, (T, z.shape[1])), np.broadcast_to(q, (T, q.shape[1]))
    Q = np.broadcast_to(Q, (T,) + Q.shape[1:])
    e, U = _eig(Q)
    y = np.einsum('tji,tj->ti', U, z - q)
    level = np.sum(y * y / e, axis=1)
    out = np.zeros(T)
    outside = level > 1.0
    inside = level < 1.0
    if np.any(outside):
        out[outside] = _outside(y[outside], e[outside])
    if np.any(inside):
        out[inside] = -_inside(y[inside], e[inside])
    return out


def _phi(mu: np.ndarray, y: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """φ(μ) and φ'(μ) of the secular equation, per row."""
    r = e + mu[:, None]
    a = e * y * y / (r * r)
    return np.sum(a, axis=1) - 1.0, -2.0 * np.sum(a / r, axis=1)


def _newton(y: np.ndarray, e: np.ndarray, lo: np.ndarray, hi: np.ndarray,
            mu: np.ndarray) -> np.ndarray:
    """Root of φ in [lo, hi] from ``mu`` on its left (φ(mu) > 0), safeguarded Newton."""
    for _ in range(NEWTON_ITERATIONS):
        f, df = _phi(mu, y, e)
        lo = np.where(f > 0, mu, lo)
        hi = np.where(f < 0, mu, hi)
        with np.errstate(divide='ignore', invalid='ignore'):
            step = mu - f / df
        bad = ~np.isfinite(step) | (step <= lo) | (step >= hi)
        new = np.where(bad, 0.5 * (lo + hi), step)
        scale = np.maximum(np.abs(mu), e[:, 0])
        done = (new == mu) | (f == 0) | (np.abs(new - mu) <= 4e-16 * scale)
        mu = new
        if np.all(done):
            break
    return mu


def _left_start(y: np.ndarray, e: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """
    Return a point left of the root: max_i (√e_i |y_i| − e_i), where term i of φ alone is 1.

    Every such μ_i > −e_min has φ(μ_i) ≥ 0; ``lo`` (also left of the root) otherwise.
    """
    mu_i = np.sqrt(e) * np.abs(y) - e
    mu_i = np.where(mu_i > -e[:, :1], mu_i, -np.inf)
    start: np.ndarray = np.maximum(lo, np.max(mu_i, axis=1))
    return start


def _outside(y: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Distance from outside points y (principal frame) to the ellipsoid diag(e)."""
    hi = np.sqrt(e[:, -1]) * np.linalg.norm(y, axis=1)
    lo = np.zeros(len(y))
    mu = _newton(y, e, lo, hi, _left_start(y, e, lo))
    distance: np.ndarray = mu * np.linalg.norm(y / (e + mu[:, None]), axis=1)
    return distance


def _inside(y: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Distance from inside points y to the boundary of the ellipsoid diag(e) (≥ 0)."""
    e_min = e[:, :1]
    group = e <= e_min * (1.0 + 1e-12)
    # hard case: no weight on the smallest axis and φ(−e_min) ≤ 0 (the root is at −e_min)
    with np.errstate(divide='ignore', invalid='ignore'):
        rest = np.where(group, 0.0, e * y * y / (e - e_min) ** 2)
    on_axis = np.all(np.where(group, y == 0.0, True), axis=1)
    hard = on_axis & (np.sum(rest, axis=1) <= 1.0)
    out = np.empty(len(y))
    if np.any(hard):
        yh, eh, gh = y[hard], e[hard], group[hard]
        em = eh[:, :1]
        with np.errstate(divide='ignore', invalid='ignore'):
            x = np.where(gh, 0.0, eh * yh / (eh - em))
        used = np.sum(np.where(gh, 0.0, x * x / eh), axis=1)
        x_min = np.sqrt(np.clip(em[:, 0] * (1.0 - used), 0.0, None))
        d2 = np.sum(np.where(gh, 0.0, (x - yh) ** 2), axis=1) + x_min ** 2
        out[hard] = np.sqrt(d2)
    soft = ~hard
    if np.any(soft):
        ys, es = y[soft], e[soft]
        lo = -es[:, 0] * (1.0 - 1e-15)
        # φ > 0 left of the root, φ(0) < 0: Newton from the left is monotone
        mu = _newton(ys, es, lo.copy(), np.zeros(len(ys)), _left_start(ys, es, lo))
        out[soft] = -mu * np.linalg.norm(ys / (es + mu[:, None]), axis=1)
    return out


def support(q: np.ndarray, Q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """
    Support function h(d) = qᵀd + √(dᵀQd) of E(q, Q); q (T, n), Q (T, n, n), d (T, K, n).

    Parameters
    ----------
    q : numpy.ndarray
        The centres, shape (T, n), any length unit.
    Q : numpy.ndarray
        The shape matrices, symmetric positive semidefinite, shape (T, n, n).
    d : numpy.ndarray
        K directions per time, shape (T, K, n); not normalised here (h is positively
        homogeneous in d).

    Returns
    -------
    numpy.ndarray
        h(d), shape (T, K): the unit of q times that of d.

    """
    h: np.ndarray = np.einsum('tn,tkn->tk', q, d) + np.sqrt(np.sum((d @ Q) * d, axis=-1))
    return h


def ellipsoid_separation_bounds(q1: np.ndarray, Q1: np.ndarray, q2: np.ndarray,
                                Q2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Signed separation of E(q1, Q1) and E(q2, Q2) (T each): (value, upper bound when apart).

    ``value`` = max over unit d of dᵀ(q2 − q1) − √(dᵀQ1d) − √(dᵀQ2d) (see the module
    docstring; every d gives a lower bound of the distance). The upper bound is the
    distance between the support points of E1 in d* and of E2 in −d* (≥ the distance);
    for overlapping ellipsoids it is meaningless and set to ``value``.

    Parameters
    ----------
    q1, q2 : array_like
        The centres, shape (T, n) or (n,), any length unit (one for all four arguments;
        Q in its square).
    Q1, Q2 : array_like
        The shape matrices, symmetric positive definite, shape (T, n, n) or (n, n);
        broadcast over T with the centres.

    Returns
    -------
    value : numpy.ndarray
        The signed separation, shape (T,): the distance when apart, minus the penetration
        depth when they overlap (to ~1e-14 relative).
    upper : numpy.ndarray
        An upper bound of the distance, shape (T,): |x2 − x1| of the support points in d*;
        equal to ``value`` where ``value`` ≤ 0.

    """
    q1, q2 = np.atleast_2d(q1).astype(float), np.atleast_2d(q2).astype(float)
    Q1 = np.asarray(Q1, dtype=float).reshape(-1, q1.shape[1], q1.shape[1])
    Q2 = np.asarray(Q2, dtype=float).reshape(-1, q1.shape[1], q1.shape[1])
    T = max(len(q1), len(q2), len(Q1), len(Q2))
    n = q1.shape[1]
    q1, q2 = np.broadcast_to(q1, (T, n)), np.broadcast_to(q2, (T, n))
    Q1, Q2 = np.broadcast_to(Q1, (T, n, n)), np.broadcast_to(Q2, (T, n, n))
    gap = q2 - q1

    def f(d: np.ndarray) -> np.ndarray:
        lower: np.ndarray = (np.einsum('tn,tkn->tk', gap, d)
                             - np.sqrt(np.sum((d @ Q1) * d, axis=-1))
                             - np.sqrt(np.sum((d @ Q2) * d, axis=-1)))
        return lower

    metric = np.linalg.solve(Q1 + Q2, gap[:, :, None])[:, :, 0]
    cand = direction_candidates(n, [eigenvectors(Q1), eigenvectors(Q2), gap[:, None, :],
                                    metric[:, None, :]])
    value, d = maximise_on_sphere(f, cand, start_step(n), tolerance=1e-9)
    # support points: x1 = q1 + Q1 d / √(dᵀQ1d) (E1 towards d), x2 = q2 − Q2 d / √(dᵀQ2d)
    Q1d = np.einsum('tab,tb->ta', Q1, d)
    Q2d = np.einsum('tab,tb->ta', Q2, d)
    x1 = q1 + Q1d / np.sqrt(np.sum(Q1d * d, axis=1))[:, None]
    x2 = q2 - Q2d / np.sqrt(np.sum(Q2d * d, axis=1))[:, None]
    upper = np.where(value > 0, np.linalg.norm(x2 - x1, axis=1), value)
    return value, upper


def ellipsoid_separation(q1: np.ndarray, Q1: np.ndarray, q2: np.ndarray,
                         Q2: np.ndarray) -> np.ndarray:
    """
    Signed separation of E(q1, Q1) and E(q2, Q2) (see the module docstring), shape (T,).

    Parameters
    ----------
    q1, q2 : array_like
        The centres, shape (T, n) or (n,), any length unit (one for all four arguments).
    Q1, Q2 : array_like
        The shape matrices, symmetric positive definite, shape (T, n, n) or (n, n).

    Returns
    -------
    numpy.ndarray
        The distance between the ellipsoids when apart, minus the penetration depth when
        they overlap, shape (T,), in the unit of q
        (:func:`ellipsoid_separation_bounds`'s ``value``).

    """
    return ellipsoid_separation_bounds(q1, Q1, q2, Q2)[0]
