"""
The exact projection of a point onto a ball cut by a few half-spaces, in 2-D and 3-D.

The kinematic safety filter's QP without its containment rows (docs/safety.md §2)::

    minimise |u − t|²   subject to   |u| ≤ r   (12),   a_jᵀu ≤ b_j, j = 1..k   (13)

is a projection onto a convex set, so its KKT point is its unique optimum. That point
lies on some face: the rows of a set S active (|S| ≤ n), the sphere active or not.
:func:`project` tries the faces in order of size and returns the first whose point is
feasible with non-negative multipliers:

- rows S, sphere inactive: u = t − A_Sᵀλ, λ = G⁻¹(A_S t − b_S), G = A_S A_Sᵀ;
- rows S and the sphere (|S| < n): with c = A_Sᵀ G⁻¹ b_S the point of the plane
  A_S u = b_S nearest 0 and d = P t the aim's part along the plane (P = I − A_SᵀG⁻¹A_S),
  u = c + ρ d/|d|, ρ = √(r² − |c|²); the sphere's multiplier μ = |d|/ρ − 1 and the rows'
  λ = −G⁻¹A_S((1 + μ)u − t) (stationarity (1 + μ)u − t + A_Sᵀλ = 0).

Every step is a closed formula on Python floats (a dozen to a few dozen operations on
2–3 numbers), where the cutting planes pay a QP solver's call and two checks per round.
Near-singular faces (parallel rows, a coincident pair) are skipped; when no face passes
(more than MAX_ROWS rows, or rounding defeats every test) the answer is None and the
caller solves the QP as before. The tolerances only choose the face: the caller still
scales the answer exactly into (12)–(13) and checks containment.
"""

from __future__ import annotations

from itertools import combinations
import math

MAX_ROWS = 6
"""More rows than this: no closed form (the faces grow as C(k, n)); the caller's QP."""
TIGHTEN = 1e-14
"""The faces are solved on the rows b_j − 1e-14 (|a_j| r + |b_j|): far above the rounding
of aᵀu (~1e-16 of its terms), far below the filter's SEPARATION_ROOM (1e-9)."""
_INSIDE = 1e-15
"""An answer meets a row when a_jᵀu ≤ b_j − 1e-15 (|a_j||u| + |b_j|) on floats (inside
the tightened row by rounding alone; a face whose rounding is worse is not taken)."""
_MULTIPLIER = 1e-12
"""A face's multipliers count as non-negative down to −1e-12 of the problem's size."""
_SINGULAR = 1e-12
"""A face whose Gram determinant is below 1e-12 of its diagonal's product is skipped."""


def _dot(a: list[float], b: list[float]) -> float:
    """Return aᵀb of two vectors of 2–3 floats."""
    if len(a) == 3:
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    return a[0] * b[0] + a[1] * b[1]


def _solve(G: list[list[float]], v: list[float]) -> list[float] | None:
    """Return G⁻¹v for a symmetric positive semi-definite 1×1–3×3 G (None: near-singular)."""
    k = len(v)
    if k == 1:
        g = G[0][0]
        return [v[0] / g] if g > 0.0 else None
    if k == 2:
        (a, b), (_, d) = G
        det = a * d - b * b
        if not det > _SINGULAR * a * d:
            return None
        return [(d * v[0] - b * v[1]) / det, (a * v[1] - b * v[0]) / det]
    (a, b, c), (_, d, e), (_, _, f) = G
    co0, co1, co2 = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * co0 + b * co1 + c * co2
    if not det > _SINGULAR * a * d * f:
        return None
    co4, co5, co8 = a * f - c * c, b * c - a * e, a * d - b * b
    v0, v1, v2 = v
    return [(co0 * v0 + co1 * v1 + co2 * v2) / det,
            (co1 * v0 + co4 * v1 + co5 * v2) / det,
            (co2 * v0 + co5 * v1 + co8 * v2) / det]


def _feasible(u: list[float], rows: list[list[float]], rhs: list[float], norms: list[float],
              r2: float) -> bool:
    """
    Return whether u meets the ball (to 1e-12) and every row strictly.

    Each row by _INSIDE of its terms (``norms`` the rows' |a_j|), far above the difference
    between this sum and numpy's A @ u (a few 1e-16 of the terms), so numpy finds no row
    above its bound.
    """
    u2 = _dot(u, u)
    if not u2 <= r2 * (1.0 + 1e-12):
        return False
    size = math.sqrt(u2)
    for a, b, na in zip(rows, rhs, norms):
        if not _dot(a, u) <= b - _INSIDE * (na * size + abs(b)):
            return False
    return True


def project(t: list[float], rows: list[list[float]], rhs: list[float], r: float
            ) -> list[float] | None:
    """
    Return argmin |u − t|² over |u| ≤ r and rows·u ≤ rhs (n = 2, 3), or None.

    ``rows`` (k, n) and ``rhs`` (k,) as lists, k ≤ MAX_ROWS; None when there are more
    rows, the dimension is not 2 or 3, or no face passes its tests (near-degenerate:
    the caller's QP decides). The faces are tried from the likeliest: the ball's own
    projection, then single rows (those it violates first), then pairs and triples; the
    first that passes is the optimum (a KKT point of a strictly convex problem).

    Parameters
    ----------
    t : list of float
        The aim, length n (2 or 3); in the safety filter the member's target command
        [plan units / plan time].
    rows : list of list of float
        The rows a_j of (13), (k, n), k ≤ MAX_ROWS (k = 0 allowed); in the filter the pair
        rows −2h d_ijᵀ [plan units · plan time].
    rhs : list of float
        Their bounds b_j, (k,), in the units of a_jᵀt (in the filter α b_ij / 2
        [plan units²]).
    r : float
        The ball's radius (12), in the units of ``t`` (the speed bound r_i
        [plan units / plan time]); not positive: None.

    Returns
    -------
    list of float or None
        The optimum u, length n, in the units of ``t``: inside the ball to 1e-12 of r² and
        strictly inside every row by rounding (each row is solved tightened by TIGHTEN).
        None when there is no closed form (n not 2 or 3, k > MAX_ROWS, r ≤ 0) or no face
        passes its tests; the caller then solves the QP.

    """
    n = len(t)
    k = len(rows)
    if not 2 <= n <= 3 or k > MAX_ROWS or not r > 0.0:
        return None
    r2 = r * r
    norms2 = [_dot(a, a) for a in rows]
    norms = [math.sqrt(g) for g in norms2]
    # every row tightened by TIGHTEN of its terms: the answer lands inside the rows it
    # touches, not a rounding above them (a row with b = 0 that the answer were above by
    # rounding would make the caller's exact scaling shrink it to 0)
    tight = [b - TIGHTEN * (na * r + abs(b)) for na, b in zip(norms, rhs)]
    size = math.sqrt(_dot(t, t))
    shrink = 1.0 if size <= r else r / size
    at = [_dot(a, t) for a in rows]
    violated = [j for j in range(k) if not at[j] * shrink <= tight[j]]
    if not violated:
        # S = ∅: the ball's own projection p = t·min(1, r/|t|)
        u = t if shrink == 1.0 else [a * shrink for a in t]
        if _feasible(u, rows, rhs, norms, r2):
            return u
    scale = _MULTIPLIER * (size + r)
    for j in violated:      # the likeliest faces first: one violated row (and the sphere)
        w = _one_row(t, rows[j], tight[j], norms2[j], at[j], r2, scale)
        if w is not None and _feasible(w, rows, rhs, norms, r2):
            return w
    order = violated + [j for j in range(k) if j not in violated]
    for m in range(1, min(n, k) + 1):
        for S in (combinations(order, m) if m > 1 else ((j,) for j in order[len(violated):])):
            w = _face(t, S, rows, tight, at, norms2, r2, scale, m == n)
            if w is not None and _feasible(w, rows, rhs, norms, r2):
                return w
    return None


def _one_row(t: list[float], a: list[float], b: float, g: float, at: float, r2: float,
             scale: float) -> list[float] | None:
    """
    Return the KKT point of the face of one row aᵀu = b (g = |a|², at = aᵀt), or None.

    :func:`_face` for |S| = 1, unrolled: u = t − λa, λ = (aᵀt − b)/g; if that leaves the
    ball, the row and the sphere: u = c + ρ d/|d| with c = (b/g) a, d = u − c.
    """
    if not g > 0.0:
        return None
    la = (at - b) / g
    if len(t) == 3:
        t0, t1, t2 = t
        a0, a1, a2 = a
        u0, u1, u2 = t0 - la * a0, t1 - la * a1, t2 - la * a2
        if not u0 * u0 + u1 * u1 + u2 * u2 > r2:
            return [u0, u1, u2] if la * math.sqrt(g) >= -scale else None
        y = b / g
        c0, c1, c2 = y * a0, y * a1, y * a2
        d0, d1, d2 = u0 - c0, u1 - c1, u2 - c2
        rho2 = r2 - (c0 * c0 + c1 * c1 + c2 * c2)
        dd = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if not (rho2 > 0.0 and dd > 0.0):
            return None
        rho = math.sqrt(rho2)
        f = rho / dd
        w0, w1, w2 = c0 + f * d0, c1 + f * d1, c2 + f * d2
        mu = dd / rho - 1.0
        g0, g1, g2 = (1.0 + mu) * w0 - t0, (1.0 + mu) * w1 - t1, (1.0 + mu) * w2 - t2
        lam = -(a0 * g0 + a1 * g1 + a2 * g2) / g
        if mu >= -_MULTIPLIER and lam * math.sqrt(g) >= -scale:
            return [w0, w1, w2]
        return None
    t0, t1 = t
    a0, a1 = a
    u0, u1 = t0 - la * a0, t1 - la * a1
    if not u0 * u0 + u1 * u1 > r2:
        return [u0, u1] if la * math.sqrt(g) >= -scale else None
    y = b / g
    c0, c1 = y * a0, y * a1
    d0, d1 = u0 - c0, u1 - c1
    rho2 = r2 - (c0 * c0 + c1 * c1)
    dd = math.sqrt(d0 * d0 + d1 * d1)
    if not (rho2 > 0.0 and dd > 0.0):
        return None
    rho = math.sqrt(rho2)
    f = rho / dd
    w0, w1 = c0 + f * d0, c1 + f * d1
    mu = dd / rho - 1.0
    g0, g1 = (1.0 + mu) * w0 - t0, (1.0 + mu) * w1 - t1
    lam = -(a0 * g0 + a1 * g1) / g
    if mu >= -_MULTIPLIER and lam * math.sqrt(g) >= -scale:
        return [w0, w1]
    return None


def _face(t: list[float], S: tuple[int, ...], rows: list[list[float]], rhs: list[float],
          at: list[float], norms2: list[float], r2: float, scale: float, vertex: bool
          ) -> list[float] | None:
    """
    Return the KKT point of face S (its rows active; the sphere too if needed), or None.

    None when the face is near-singular or a multiplier is negative; the point is not yet
    checked against the other rows.
    """
    if len(S) == 1:
        j = S[0]
        g = norms2[j]
        if not g > 0.0:
            return None
        a, b = rows[j], rhs[j]
        la = (at[j] - b) / g
        u = [ta - la * aa for ta, aa in zip(t, a)]
        if not _dot(u, u) > r2:
            return u if la * math.sqrt(g) >= -scale else None
        # the row and the sphere: c = (b/|a|²) a, d = u − c
        y = b / g
        c = [y * aa for aa in a]
        A = [a]
        G = [[g]]
        lam_y = [y]
    else:
        A = [rows[j] for j in S]
        G = [[_dot(p, q) for q in A] for p in A]
        lam = _solve(G, [at[j] - rhs[j] for j in S])
        if lam is None:
            return None
        u = list(t)
        for p, la in zip(A, lam):
            u = [ua - la * pa for ua, pa in zip(u, p)]
        if not _dot(u, u) > r2 or vertex:
            if all(la * math.sqrt(norms2[j]) >= -scale for la, j in zip(lam, S)):
                return u
            return None
        solved = _solve(G, [rhs[j] for j in S])
        assert solved is not None       # the same G was solved above
        lam_y = solved
        c = [0.0] * len(t)
        for p, ya in zip(A, lam_y):
            c = [ca + ya * pa for ca, pa in zip(c, p)]
    d = [ua - ca for ua, ca in zip(u, c)]
    rho2 = r2 - _dot(c, c)
    dd = math.sqrt(_dot(d, d))
    if not (rho2 > 0.0 and dd > 0.0):
        return None
    rho = math.sqrt(rho2)
    w = [ca + (rho / dd) * da for ca, da in zip(c, d)]
    mu = dd / rho - 1.0
    g1 = [(1.0 + mu) * wa - ta for wa, ta in zip(w, t)]
    lam = _solve(G, [-_dot(p, g1) for p in A])
    if lam is None or not mu >= -_MULTIPLIER:
        return None
    if all(la * math.sqrt(norms2[j]) >= -scale for la, j in zip(lam, S)):
        return w
    return None
