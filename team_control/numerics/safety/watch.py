"""
The safety watch: eqs 13 and 14 measured on a flown trajectory, exactly between samples.

One implementation for ``simulate``'s metrics (:mod:`team_control.numerics.evaluation.metrics`) and
the simulator node's running watch. On a step of length h with commands held, member i
moves on the segment x_i + s u_i, s ∈ [0, h], so the pair distance |d0 + s e| (d0 =
x_i − x_j, e = u_i − u_j) is smallest at s* = clamp(−d0·e / |e|², 0, h): exact, not
sampled. A large team evaluates only the pairs that can hold the minimum (a k-d tree of
the mid-step positions, within the bound plus h·max|u − ū|: a common motion moves no pair
apart), and a whole flight is searched with one bound for all steps
(:func:`closest_over_steps`, what metrics.json's closest approach uses). Containment
(x − q)ᵀQ⁻¹(x − q) is taken at the grid times, the step midpoints and the tube's knots
inside a step, where the safety filter holds it (docs/safety.md §3).

With member dynamics x' = A x + B u + w0(t) (a ``dynamics`` block) the members move on
the model's curved paths x(t_k + s) = φ(s) x_k + Γ(s) u_k + δ_k(s) (numerics/world/dynamics.py),
and the same two checks are made on them (docs/math.md §6.1): the midpoints
are the model's, and a pair's distance |φ(s) d0 + Γ(s) e| (the drift cancels) is
minimised by branch and bound on its chords, certified to :data:`CURVED_TOL`
(:func:`closest_on_curved_step`). Without dynamics nothing of this runs.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from team_control.numerics.tube.ellipsoid import knot_rows, Tube
from team_control.numerics.world.dynamics import flows, is_trivial, LinearModel
from team_control.scenario import Dynamics


PRUNE_ABOVE = 64
"""Teams larger than this look for the closest pair of a step among candidate pairs only
(results bit for bit those of every pair)."""


def _closest_of_pairs(X: np.ndarray, U: np.ndarray, h: float, i: np.ndarray, j: np.ndarray
                      ) -> tuple[float, int, int, float]:
    """Return (min distance, i, j, s*) over the pairs (i[p], j[p]) on one step."""
    d0 = X[i] - X[j]
    e = U[i] - U[j]
    ee = np.einsum('pa,pa->p', e, e)
    de = np.einsum('pa,pa->p', d0, e)
    with np.errstate(invalid='ignore', divide='ignore'):
        s = np.where(ee > 0, np.clip(-de / ee, 0.0, h), 0.0)
    closest = d0 + s[:, None] * e
    dist2 = np.einsum('pa,pa->p', closest, closest)
    p = int(np.argmin(dist2))
    return float(np.sqrt(dist2[p])), int(i[p]), int(j[p]), float(s[p])


def _spread(U: np.ndarray) -> float:
    """Return max_i |u_i − ū|, ū the mean command (0 for no members)."""
    if not len(U):
        return 0.0
    D = U - U.mean(axis=0)
    return float(np.sqrt(np.einsum('ia,ia->i', D, D).max()))


def _radius(bound: float, h: float, X: np.ndarray, U: np.ndarray, C: np.ndarray) -> float:
    """
    Return the mid-step search radius of the pairs that can come within ``bound`` on a step.

    With c = C_i − C_j (C = X + (h/2) U, the mid-step positions) and e = u_i − u_j, the pair
    is at c + σ e, |σ| ≤ h/2, so its distance is ≥ |c| − (h/2)|e| ≥ |c| − h·max_i |u_i − ū|
    for any common ū (a common motion changes no distance; ū = the mean command): a pair
    whose minimum is ≤ ``bound`` has |c| ≤ bound + h·max|u − ū|. The relative and absolute
    margins cover the rounding of C and of the distances (they only add candidates).
    """
    scale = float(np.abs(C).max()) + h * float(np.abs(U).max())
    return (bound + h * _spread(U)) * (1.0 + 1e-9) + 1e-12 * scale + 1e-300


def _ordered(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the pairs (P, 2) as (i, j) with i < j, in the order of np.triu_indices."""
    pairs = np.sort(pairs, axis=1)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return pairs[:, 0], pairs[:, 1]


def _nearest_bound(tree: object, X: np.ndarray, U: np.ndarray, h: float, C: np.ndarray
                   ) -> tuple[float, float]:
    """
    Return (upper, lower) bounds of the step's minimum from each member's mid-step neighbour.

    upper: the exact minimum over the pairs (i, nearest of i at mid-step), a distance some
    pair does reach; lower: the smallest mid-step distance minus h·max|u − ū| (any pair).
    """
    distance, index = tree.query(C, k=2)   # type: ignore[attr-defined]
    own = np.arange(len(C))
    nearest = index[:, 1]
    upper = _closest_of_pairs(X, U, h, np.minimum(own, nearest), np.maximum(own, nearest))[0]
    return upper, float(distance[:, 1].min()) - h * _spread(U)


def _candidate_pairs(X: np.ndarray, U: np.ndarray, h: float, bound: float | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the pairs that can come within ``bound`` on the step, in the order of np.triu_indices.

    ``bound`` None: the step's own upper bound (:func:`_nearest_bound`), so the candidates
    hold the step's minimum. Pairs from a k-d tree (scipy cKDTree) of the mid-step
    positions within :func:`_radius`.
    """
    from scipy.spatial import cKDTree

    C = X + (0.5 * h) * U
    tree = cKDTree(C)
    if bound is None:
        bound = _nearest_bound(tree, X, U, h, C)[0]
    pairs = tree.query_pairs(_radius(bound, h, X, U, C), output_type='ndarray')
    return _ordered(pairs)


def closest_on_step(X: np.ndarray, U: np.ndarray, h: float) -> tuple[float, int, int, float]:
    """
    Return the closest approach over every pair on one step, exactly (eq 13 on the step).

    |x_i − x_j + s (u_i − u_j)| is minimised in closed form over s ∈ [0, h] for each pair.
    With one member the distance is inf. Above PRUNE_ABOVE members only the candidate
    pairs of :func:`_candidate_pairs` are evaluated, with the same arithmetic in the same
    order: bitwise the same minimum and pair.

    Parameters
    ----------
    X : ndarray, shape (m, n)
        Positions at the start of the step [plan units].
    U : ndarray, shape (m, n)
        The commands held [plan units per unit plan time].
    h : float
        The step [plan time].

    Returns
    -------
    distance : float
        The minimum distance [plan units].
    i, j : int
        The pair.
    s : float
        Where in the step [plan time from its start].

    """
    m = len(X)
    if m < 2:
        return np.inf, 0, 0, 0.0
    i, j = _candidate_pairs(X, U, h) if m > PRUNE_ABOVE else _all_pairs(m)
    return _closest_of_pairs(X, U, h, i, j)


@functools.lru_cache(maxsize=8)
def _all_pairs(m: int) -> tuple[np.ndarray, np.ndarray]:
    """np.triu_indices(m, 1), made once per team size (the simulator asks at every step)."""
    i, j = np.triu_indices(m, 1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def pair_min(X: np.ndarray) -> tuple[float, int, int]:
    """
    Return (min distance, i, j) of the positions X (m, n) (inf with one member).

    Parameters
    ----------
    X : ndarray, shape (m, n)
        Positions [plan units].

    Returns
    -------
    distance : float
        The smallest pair distance [plan units] (inf, pair (0, 0), when m < 2).
    i, j : int
        The pair, i < j.

    """
    return closest_on_step(X, np.zeros_like(X), 0.0)[:3]


def _first_closest(found: dict[int, tuple[float, int, int, float]],
                   final: tuple[float, int, int] | tuple[float, int, int, float],
                   steps: int) -> tuple[float, int, int, int, float]:
    """
    Return (distance, i, j, step, s*) of the smallest of the steps' minima in ``found``.

    The first step wins a tie; the final positions (step ``steps``, s* = 0) only when
    strictly closer.
    """
    best = (np.inf, 0, 0, 0, 0.0)
    for k in sorted(found):
        distance, i, j, s = found[k]
        if distance < best[0]:
            best = (distance, i, j, k, s)
    return (final[0], final[1], final[2], steps, 0.0) if final[0] < best[0] else best


def closest_over_steps(x: np.ndarray, u: np.ndarray, t: np.ndarray,
                       model: LinearModel | None = None) -> tuple[float, int, int, int, float]:
    """
    Return (distance, i, j, step, s*) of the closest approach of a whole flight.

    x (steps + 1, m, n) at the grid times t, u (steps, m, n) held on each step; step =
    ``steps`` (s* = 0) when the final positions hold it. The same result, bit for bit, as
    :func:`closest_on_step` on every step in turn and :func:`pair_min` at the end, keeping
    the first strict minimum. Above PRUNE_ABOVE members the steps are searched together:
    every step's mid-step nearest neighbours give an upper bound B of the flight's minimum
    (a distance some pair reaches) and a lower bound of the step's own; steps are visited
    by increasing lower bound, stopping at the first above B, and a visited step looks
    only at the pairs that can come within B (:func:`_radius`), B shrinking as it goes.

    ``model``: the members' dynamics (None: x' = u, the segments above); with one, every
    step is searched on the model's paths (:func:`closest_on_curved_step`).

    Parameters
    ----------
    x : ndarray, shape (steps + 1, m, n)
        Positions at the grid times [plan units].
    u : ndarray, shape (steps, m, n)
        The commands held on each step [plan units per unit plan time].
    t : ndarray, shape (steps + 1,)
        The grid [plan time].
    model : LinearModel or None
        The members' dynamics (None: straight segments x' = u).

    Returns
    -------
    distance : float
        The flight's minimum pair distance [plan units] (inf when m < 2).
    i, j : int
        The pair, i < j.
    step : int
        The step that holds it (``steps``: the final positions).
    s : float
        Where in the step [plan time from its start] (0 at the final positions).

    """
    steps, m = len(u), x.shape[1]
    h = np.diff(np.asarray(t, dtype=float))
    if m < 2:
        return np.inf, 0, 0, 0, 0.0
    if model is not None:
        return _closest_over_curved_steps(x, u, h, model)
    if m <= PRUNE_ABOVE:
        best = (np.inf, 0, 0, 0, 0.0)
        for k in range(steps):
            distance, i, j, s = closest_on_step(x[k], u[k], float(h[k]))
            if distance < best[0]:
                best = (distance, i, j, k, s)
        distance, i, j = pair_min(x[-1])
        return (distance, i, j, steps, 0.0) if distance < best[0] else best
    from scipy.spatial import cKDTree

    final = closest_on_step(x[-1], np.zeros_like(x[-1]), 0.0)
    bound = final[0]
    lower = np.empty(steps)
    for k in range(steps):
        C = x[k] + (0.5 * h[k]) * u[k]
        upper, lower[k] = _nearest_bound(cKDTree(C), x[k], u[k], float(h[k]), C)
        bound = min(bound, upper)
    found: dict[int, tuple[float, int, int, float]] = {}
    for k in np.argsort(lower, kind='stable'):
        k = int(k)
        hk = float(h[k])
        C = x[k] + (0.5 * hk) * u[k]
        if lower[k] > _radius(bound, 0.0, x[k], u[k], C):
            break
        pairs = cKDTree(C).query_pairs(_radius(bound, hk, x[k], u[k], C), output_type='ndarray')
        if len(pairs):
            found[k] = _closest_of_pairs(x[k], u[k], hk, *_ordered(pairs))
            bound = min(bound, found[k][0])
    return _first_closest(found, final, steps)


# -- members with dynamics: curved paths between samples (docs/math.md §6.1) ----

CURVED_TOL = 1e-13
"""The curved closest approach is within CURVED_TOL · max(1, |x|) of the true minimum."""
CURVED_LEVELS = 60
"""Bisections of a step at most (the tolerance is reached after about a dozen)."""


def _relative_path(model: LinearModel, s: np.ndarray, d0: np.ndarray, e: np.ndarray
                   ) -> np.ndarray:
    """Return d(s_r) = φ(s_r) d0_r + Γ(s_r) e_r for each row r: s (R,), d0 and e (R, n)."""
    unique, index = np.unique(s, return_inverse=True)
    phi, gam, _ = flows(model.A, unique)
    out: np.ndarray = (np.einsum('rab,rb->ra', phi[index], d0)
                       + np.einsum('rab,rb->ra', (gam @ model.B)[index], e))
    return out


def _curvature(model: LinearModel, h: float) -> float:
    """Return ρ = e^{‖A‖₂ h} ≥ max_{0 ≤ s ≤ h} ‖φ(s)‖₂ (with a margin for rounding)."""
    return math.exp(float(np.linalg.norm(model.A, 2)) * h * (1.0 + 1e-12)) * (1.0 + 1e-12)


def _curved_of_pairs(X: np.ndarray, U: np.ndarray, h: float, i: np.ndarray, j: np.ndarray,
                     model: LinearModel, bound: float = np.inf
                     ) -> tuple[float, int, int, float] | None:
    """
    Return (min distance, i, j, s*) over the pairs (i[p], j[p]) on one step of the model.

    The pair's relative path d(s) = φ(s) d0 + Γ(s) e (d0 = x_i − x_j, e = u_i − u_j) has
    d' = φ(s) v, d'' = φ(s) A v with v = A d0 + B e, so on an interval of length Δ it is
    within ε = Δ²/8 · ρ|A v| of its chord (ρ of :func:`_curvature`): the chord's exact
    minimum c gives c − ε ≤ min |d| ≤ c + ε. Branch and bound: intervals whose lower
    bound exceeds the best upper bound (or ``bound``, a distance reached elsewhere) are
    dropped, the others halved until ε ≤ tol (:data:`CURVED_TOL`), where the path itself
    is evaluated at the chord's minimiser. The result is a distance the pair does reach,
    within 2 tol of the step's minimum; None when no pair comes within ``bound``.
    """
    if not len(i):
        return None
    phi, gamma = model.step_map(h)
    V = X @ model.A.T + U @ model.B.T                # d'(0) of each member's path
    end = X @ phi.T + U @ gamma.T                    # x(t_k + h) without the drift
    d0, e = X[i] - X[j], U[i] - U[j]
    AV = V @ model.A.T
    curvature = _curvature(model, h) * np.sqrt(np.einsum('pa,pa->p', AV[i] - AV[j],
                                                         AV[i] - AV[j]))
    scale = max(1.0, float(np.abs(X).max()), float(np.abs(end).max()))
    tol, rounding = CURVED_TOL * scale, 8.0 * np.finfo(float).eps * scale
    rows = np.arange(len(i))
    a, b = np.zeros(len(i)), np.full(len(i), float(h))
    da, db = d0, end[i] - end[j]
    upper = float(bound)
    best: tuple[float, int, float] | None = None
    for level in range(CURVED_LEVELS + 1):
        w = db - da
        ww = np.einsum('ra,ra->r', w, w)
        with np.errstate(invalid='ignore', divide='ignore'):
            f = np.where(ww > 0, np.clip(-np.einsum('ra,ra->r', da, w) / ww, 0.0, 1.0), 0.0)
        near = da + f[:, None] * w
        c = np.sqrt(np.einsum('ra,ra->r', near, near))
        eps = 0.125 * (b - a) ** 2 * curvature[rows] + rounding
        upper = min(upper, float((c + eps).min()))
        keep = c - eps <= upper
        done = keep & ((eps <= tol) | (level == CURVED_LEVELS))
        if np.any(done):
            s = a[done] + f[done] * (b[done] - a[done])
            r = rows[done]
            reached = _relative_path(model, s, d0[r], e[r])
            distance = np.sqrt(np.einsum('ra,ra->r', reached, reached))
            q = int(np.argmin(distance))
            if best is None or distance[q] < best[0]:
                best = (float(distance[q]), int(r[q]), float(s[q]))
                upper = min(upper, best[0])
        split = keep & ~done
        if not np.any(split):
            break
        rows, a, b, da, db = rows[split], a[split], b[split], da[split], db[split]
        mid = 0.5 * (a + b)
        dm = _relative_path(model, mid, d0[rows], e[rows])
        rows = np.concatenate([rows, rows])
        a, b = np.concatenate([a, mid]), np.concatenate([mid, b])
        da, db = np.concatenate([da, dm]), np.concatenate([dm, db])
    if best is None:
        return None
    distance, p, s_best = best
    return distance, int(i[p]), int(j[p]), s_best


def _curved_candidates(X: np.ndarray, U: np.ndarray, h: float, model: LinearModel,
                       bound: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the pairs that can come within ``bound`` on a step of the model (a large team).

    Each member's chord runs from x_k to its model end at the velocity W = (end − x_k)/h;
    a pair is within ε_max = h²/4 · ρ · max_i |A v_i − mean| of its chord
    (:func:`_curved_of_pairs`), so the straight-segment search of :func:`_radius` on the
    chords, with ``bound`` + ε_max, holds every pair whose path comes within ``bound``.
    ``bound`` inf: the exact minimum over the mid-chord nearest neighbours (a distance
    reached) serves.
    """
    from scipy.spatial import cKDTree

    phi, gamma = model.step_map(h)
    W = (X @ phi.T + U @ gamma.T - X) / h
    C = X + (0.5 * h) * W
    AV = (X @ model.A.T + U @ model.B.T) @ model.A.T
    slack = 0.25 * h * h * _curvature(model, h) * _spread(AV)
    tree = cKDTree(C)
    if not np.isfinite(bound):
        index = tree.query(C, k=2)[1]
        own, nearest = np.arange(len(C)), index[:, 1]
        got = _curved_of_pairs(X, U, h, np.minimum(own, nearest), np.maximum(own, nearest),
                               model)
        bound = got[0] if got is not None else bound
    pairs = tree.query_pairs(_radius(bound + slack, h, X, W, C), output_type='ndarray')
    return _ordered(pairs)


def closest_on_curved_step(X: np.ndarray, U: np.ndarray, h: float, model: LinearModel,
                           bound: float = np.inf) -> tuple[float, int, int, float]:
    """
    Return (min distance, i, j, s*) over every pair on one step of the model's paths.

    X, U (m, n) at t_k, held for h; the path x(t_k + s) = φ(s) x_k + Γ(s) u_k + δ_k(s)
    (the drift cancels between members). Within 2 · CURVED_TOL · max(1, |x|) of the exact
    minimum and a distance some pair reaches (:func:`_curved_of_pairs`). ``bound``: a
    distance already reached elsewhere; pairs that cannot beat it are skipped, and the
    answer is (inf, 0, 0, 0.0) when none does. Above PRUNE_ABOVE members only candidate
    pairs are evaluated (:func:`_curved_candidates`).

    Parameters
    ----------
    X : ndarray, shape (m, n)
        Positions at t_k [plan units].
    U : ndarray, shape (m, n)
        The commands held [plan units per unit plan time].
    h : float
        The step [plan time].
    model : LinearModel
        The members' dynamics x' = A x + B u + w0(t).
    bound : float
        A distance already reached elsewhere [plan units] (inf: none).

    Returns
    -------
    distance : float
        The minimum pair distance on the step [plan units] (inf when m < 2 or no pair
        beats ``bound``).
    i, j : int
        The pair, i < j.
    s : float
        Where in the step [plan time from its start].

    """
    m = len(X)
    if m < 2:
        return np.inf, 0, 0, 0.0
    if m > PRUNE_ABOVE:
        i, j = _curved_candidates(X, U, h, model, bound)
    else:
        i, j = np.triu_indices(m, 1)
    got = _curved_of_pairs(X, U, h, i, j, model, bound)
    return got if got is not None else (np.inf, 0, 0, 0.0)


SCREEN_ROWS = 1 << 16
"""Step-pairs screened at once by :func:`_curved_screen` (bounds the memory it takes)."""


def _curved_screen(x: np.ndarray, u: np.ndarray, h: np.ndarray, model: LinearModel
                   ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (lower, upper) bounds of every step's minimum from the whole-step chords.

    The first level of :func:`_curved_of_pairs` for all steps and pairs together (in
    chunks of about SCREEN_ROWS step-pairs): c − ε and c + ε, minimised over the pairs.
    """
    steps, m = u.shape[:2]
    i, j = np.triu_indices(m, 1)
    phi, gamma = model.step_maps(h)
    ends = np.einsum('kab,kib->kia', phi, x[:-1]) + np.einsum('kab,kib->kia', gamma, u)
    AV = (x[:-1] @ model.A.T + u @ model.B.T) @ model.A.T
    norm = float(np.linalg.norm(model.A, 2)) * (1.0 + 1e-12)
    rho = np.exp(norm * h) * (1.0 + 1e-12)
    lower, upper = np.empty(steps), np.empty(steps)
    chunk = max(1, SCREEN_ROWS // max(1, len(i)))
    for first in range(0, steps, chunk):
        k = slice(first, min(steps, first + chunk))
        da = x[k][:, i] - x[k][:, j]
        w = (ends[k][:, i] - ends[k][:, j]) - da
        ww = np.einsum('kpa,kpa->kp', w, w)
        with np.errstate(invalid='ignore', divide='ignore'):
            f = np.where(ww > 0, np.clip(-np.einsum('kpa,kpa->kp', da, w) / ww, 0.0, 1.0), 0.0)
        near = da + f[..., None] * w
        c = np.sqrt(np.einsum('kpa,kpa->kp', near, near))
        dv = AV[k][:, i] - AV[k][:, j]
        scale = np.maximum(1.0, np.maximum(np.abs(x[k]).max(axis=(1, 2)),
                                           np.abs(ends[k]).max(axis=(1, 2))))
        eps = ((0.125 * h[k] ** 2 * rho[k])[:, None] * np.sqrt(np.einsum('kpa,kpa->kp', dv, dv))
               + (8.0 * np.finfo(float).eps * scale)[:, None])
        lower[k], upper[k] = (c - eps).min(axis=1), (c + eps).min(axis=1)
    return lower, upper


def _closest_over_curved_steps(x: np.ndarray, u: np.ndarray, h: np.ndarray,
                               model: LinearModel) -> tuple[float, int, int, int, float]:
    """
    :func:`closest_over_steps` on the model's paths, keeping the first strict minimum.

    Up to PRUNE_ABOVE members every step is screened at once (:func:`_curved_screen`)
    and only the steps whose lower bound is within the best upper bound are searched, by
    increasing lower bound; larger teams are searched step by step, the best distance so
    far the bound of the next step's candidates.
    """
    steps, m = u.shape[:2]
    final = pair_min(x[-1])
    bound = final[0]
    found: dict[int, tuple[float, int, int, float]] = {}
    if m <= PRUNE_ABOVE:
        lower, upper = _curved_screen(x, u, h, model)
        bound = min(bound, float(upper.min(initial=np.inf)))
        for k in np.argsort(lower, kind='stable'):
            k = int(k)
            if lower[k] > bound:
                break
            found[k] = closest_on_curved_step(x[k], u[k], float(h[k]), model, bound)
            bound = min(bound, found[k][0])
    else:
        for k in range(steps):
            found[k] = closest_on_curved_step(x[k], u[k], float(h[k]), model, bound)
            bound = min(bound, found[k][0])
    return _first_closest(found, final, steps)


def path_points(model: LinearModel, grid: np.ndarray, x: np.ndarray, u: np.ndarray,
                steps: np.ndarray, t: np.ndarray) -> np.ndarray:
    """
    Return the members on the model's path at times t inside ``steps`` of ``grid``: (P, m, n).

    x, u (P, m, n): the positions at the start of each step and the controls held on it;
    x(t) = φ(s) x + Γ(s) u + δ_k(s), s = t − t_k (:meth:`LinearModel.node_path`, exact
    across w0's knots). The watch's and the metrics' mid-step containment points.

    Parameters
    ----------
    model : LinearModel
        The members' dynamics.
    grid : ndarray, shape (steps + 1,)
        The control grid t_0 … t_N [plan time].
    x : ndarray, shape (P, m, n)
        Positions at the start of each point's step [plan units].
    u : ndarray, shape (P, m, n)
        The commands held on it [plan units per unit plan time].
    steps : ndarray of int, shape (P,)
        The step k of each point.
    t : ndarray, shape (P,)
        The times t_k + s, inside their steps and not straddling a knot of w0 [plan time].

    Returns
    -------
    ndarray, shape (P, m, n)
        x(t) of every member [plan units].

    """
    phi, gam, delta = model.node_path(grid, t, steps)
    out: np.ndarray = (np.einsum('pab,pib->pia', phi, x) + np.einsum('pab,pib->pia', gam, u)
                       + delta[:, None, :])
    return out


def model_of(dynamics: Dynamics | None) -> LinearModel | None:
    """
    Return the members' model for the watch (None without dynamics: straight segments).

    Parameters
    ----------
    dynamics : Dynamics or None
        The scenario's ``dynamics`` block (A, B, w0).

    Returns
    -------
    LinearModel or None
        Its flow; None when ``dynamics`` is None or trivial (x' = u).

    """
    if dynamics is None or is_trivial(dynamics):
        return None
    return LinearModel(dynamics)


def levels(X: np.ndarray, q: np.ndarray, Q_inv: np.ndarray) -> np.ndarray:
    """
    Return the containment level (x_i − q)ᵀQ⁻¹(x_i − q) of every member (eq 14: ≤ 1 inside).

    Parameters
    ----------
    X : ndarray, shape (..., m, n)
        Positions [plan units].
    q : ndarray, shape (..., n)
        The tube's centre [plan units].
    Q_inv : ndarray, shape (..., n, n)
        The inverse of the tube's shape Q [1 / plan units²].

    Returns
    -------
    ndarray, shape (..., m)
        The levels (dimensionless).

    """
    d = X - q[..., None, :]
    level: np.ndarray = np.einsum('...ia,...ab,...ib->...i', d, Q_inv, d)
    return level


class SafetyWatch:
    """The running minimum separation and maximum containment level of a flight."""

    def __init__(self, q: np.ndarray, Q_inv: np.ndarray, dynamics: Dynamics | None = None,
                 grid: np.ndarray | None = None,
                 knots: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
                 ) -> None:
        """
        Watch against the tube sampled at t_0, t_0 + h/2, t_1, …, t_N (2N + 1 rows).

        ``q`` (2N + 1, n) and ``Q_inv`` (2N + 1, n, n). ``dynamics``: the members' model
        (the scenario's block; None or trivial: x' = u); with one, ``grid`` (t_0 … t_N) is
        needed, and a step is watched on the model's path (:meth:`step`). ``knots``: the
        tube at its knots inside steps, (step (K,), time (K,), q (K, n), Q⁻¹ (K, n, n))
        (from :func:`~team_control.numerics.safety.filter.knot_rows`; None: none); a knot
        of step k is watched at x_k + (t_knot − t_k) u_k (with dynamics: on the model's
        path), which needs ``grid``.
        """
        self.q, self.Q_inv = q, Q_inv
        self.knots = knots if knots is not None and len(knots[0]) else None
        if self.knots is not None and grid is None:
            raise ValueError('SafetyWatch with knots needs the grid t_0 … t_N')
        self.model = model_of(dynamics)
        if self.model is not None and grid is None:
            raise ValueError('SafetyWatch with dynamics needs the grid t_0 … t_N')
        self.grid = np.asarray(grid, dtype=float) if grid is not None else None
        self.min_distance = np.inf
        self.closest: tuple[int, int, int, float] = (0, 0, 0, 0.0)
        """(step, i, j, s*) where the minimum distance is."""
        self.max_containment = 0.0

    @classmethod
    def of_tube(cls, tube: Tube, grid: np.ndarray, dynamics: Dynamics | None = None
                ) -> SafetyWatch:
        """
        Return the watch of a flight on ``grid`` in ``tube``: the rows of :meth:`__init__`.

        The tube at t_0, t_0 + h/2, t_1, …, t_N and at its knots inside steps
        (:func:`~team_control.numerics.tube.ellipsoid.knot_rows`): where the filter holds (14).
        """
        grid = np.asarray(grid, dtype=float)
        rows = np.empty(2 * len(grid) - 1)
        rows[0::2], rows[1::2] = grid, 0.5 * (grid[:-1] + grid[1:])
        q, Q = tube.evaluate(rows)
        step, when, q_knot, Q_knot = knot_rows(grid, tube)
        return cls(q, np.linalg.inv(Q), dynamics, grid,
                   (step, when, q_knot, np.linalg.inv(Q_knot)))

    def start(self, X: np.ndarray) -> None:
        """Take the positions at t_0."""
        self._at(0, X)
        self._pairs(0, X, np.zeros_like(X), 0.0)

    def step(self, k: int, X: np.ndarray, U: np.ndarray, h: float) -> None:
        """
        Take step k: positions X at t_k (m, n), commands U held for h.

        With dynamics the pairs are searched on the model's paths, and containment is
        taken at X (t_k), at the model's midpoint and, on the last step, at its end (the
        grid rows of later steps are their own X: under unknown wind the flown positions).
        """
        if self.knots is not None:
            self._knots(k, X, U)
        if self.model is not None:
            self._curved_step(k, X, U, h, self.model)
            return
        self._pairs(k, X, U, h)
        self._at(2 * k + 1, X + 0.5 * h * U)
        self._at(2 * k + 2, X + h * U)

    def _knots(self, k: int, X: np.ndarray, U: np.ndarray) -> None:
        """Take the levels at the tube's knots inside step k (on the members' path)."""
        assert self.knots is not None and self.grid is not None
        step, when, q, Q_inv = self.knots
        a, b = np.searchsorted(step, [k, k + 1])
        if a == b:
            return
        s = when[a:b] - self.grid[k]
        if self.model is None:
            points = X[None] + s[:, None, None] * U[None]
        else:
            count = int(b - a)
            points = path_points(self.model, self.grid, np.repeat(X[None], count, axis=0),
                                 np.repeat(U[None], count, axis=0), np.full(count, k),
                                 when[a:b])
        self.max_containment = max(self.max_containment,
                                   float(levels(points, q[a:b], Q_inv[a:b]).max()))

    def _curved_step(self, k: int, X: np.ndarray, U: np.ndarray, h: float,
                     model: LinearModel) -> None:
        assert self.grid is not None
        distance, i, j, s = closest_on_curved_step(X, U, h, model, self.min_distance)
        if distance < self.min_distance:
            self.min_distance = distance
            self.closest = (k, i, j, s)
        start, end = float(self.grid[k]), float(self.grid[k + 1])
        last = 2 * k + 2 == len(self.q) - 1
        count = 2 if last else 1
        points = path_points(model, self.grid, np.repeat(X[None], count, axis=0),
                             np.repeat(U[None], count, axis=0), np.full(count, k),
                             np.array([0.5 * (start + end), end])[:count])
        self._at(2 * k, X)
        self._at(2 * k + 1, points[0])
        if last:
            self._at(2 * k + 2, points[1])

    def _pairs(self, k: int, X: np.ndarray, U: np.ndarray, h: float) -> None:
        distance, i, j, s = closest_on_step(X, U, h)
        if distance < self.min_distance:
            self.min_distance = distance
            self.closest = (k, i, j, s)

    def _at(self, row: int, X: np.ndarray) -> None:
        self.max_containment = max(self.max_containment,
                                   float(levels(X, self.q[row], self.Q_inv[row]).max()))
