"""
Polyhedral inner approximations of a ball, for the vehicle-aware filter (docs/safety.md §4.1).

The canonical polytope is the convex hull of a few points ON the unit sphere of R^n
(n = 2, 3), dense around a pole e (a vertex) and coarse far from it. As a convex hull of
points of the ball it lies inside the ball:

    P = {w : G w ≤ 1}  ⊆  {w : |w| ≤ 1},                                   (I1)

and since 0 is interior to P, the polytope's gauge φ(w) = max_k G_k w is a polyhedral
norm bound,

    |w| ≤ φ(w)  for every w,   with equality along the pole (φ(e) = 1 = |e|).   (I2)

(I2 follows from (I1): w/φ(w) ∈ P ⊆ ball, so |w|/φ(w) ≤ 1.) An orthogonal map R keeps
both: R P = {w : G Rᵀ w ≤ 1} is inside the ball with its pole at R e. :func:`oriented`
turns the pole to a given direction with a Householder reflection.

These are the three inner approximations the filter uses, each a set of linear rows
whose solutions satisfy the exact (second-order cone) row:

- the ball |u| ≤ r:                        G_R u ≤ r                       (from I1)
- a cone row a u + c|u| ≤ b (c ≥ 0):       (a + c G_R,k) u ≤ b for every k  (from I2)
- an ellipsoid |M u + z| ≤ ρ:             G_R,k (M u + z) ≤ ρ for every k  (I1 at w = (Mu + z)/ρ)

where G_R are the rows of the oriented polytope.
"""

from __future__ import annotations

from itertools import combinations
import math

import numpy as np

RING_ANGLES_2D = (20.0, 45.0, 80.0, 130.0, 180.0)
"""Polar angles [deg] of the 2-D polygon's vertices (each ± about the pole; 180: one)."""
RINGS_3D = ((20.0, 5, 0.0), (50.0, 5, 36.0), (100.0, 5, 0.0))
"""The 3-D polytope's rings of vertices: (polar angle [deg], count, azimuth offset [deg]);
with the pole and its antipode."""


def sphere_points(n: int) -> np.ndarray:
    """Return the canonical polytope's vertices (k, n), all on the unit sphere, pole e_n first."""
    if n == 2:
        angles = [0.0]
        for a in RING_ANGLES_2D:
            angles += [a] if a == 180.0 else [a, -a]
        rad = np.radians(angles)
        return np.stack([np.sin(rad), np.cos(rad)], axis=1)
    if n == 3:
        points = [(0.0, 0.0, 1.0)]
        for polar, count, offset in RINGS_3D:
            p = math.radians(polar)
            for k in range(count):
                az = math.radians(offset + 360.0 * k / count)
                points.append((math.sin(p) * math.cos(az), math.sin(p) * math.sin(az),
                               math.cos(p)))
        points.append((0.0, 0.0, -1.0))
        return np.array(points)
    raise ValueError(f'dimension: {n} is not 2 or 3')


_ROWS: dict[int, np.ndarray] = {}


def canonical_rows(n: int) -> np.ndarray:
    """
    Return G (k, n) with P = {w : G w ≤ 1} the hull of :func:`sphere_points` (cached).

    A facet is the plane νᵀw = o through n of the vertices with every vertex on its side
    (o > 0: the origin is interior), G_k = ν/o; found by trying every n-tuple (a few
    hundred), without scipy (the controllers start without it; test/test_inner_polytope.py
    checks the rows against scipy's hull).
    """
    G = _ROWS.get(n)
    if G is None:
        G = _ROWS[n] = _hull_rows(sphere_points(n))
    return G


def _hull_rows(V: np.ndarray) -> np.ndarray:
    """Return the facets ν/o of the hull of points V (k, n), n = 2, 3, origin interior."""
    n = V.shape[1]
    T = V[np.array(list(combinations(range(len(V)), n)))]        # (tuples, n, n)
    if n == 2:
        normal = np.stack([T[:, 1, 1] - T[:, 0, 1], T[:, 0, 0] - T[:, 1, 0]], axis=1)
    else:
        normal = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    size = np.linalg.norm(normal, axis=1)
    keep = size > 1e-9
    normal = normal[keep] / size[keep, None]
    offset = np.einsum('ta,ta->t', normal, T[keep, 0])
    normal = normal * np.sign(offset)[:, None]
    offset = np.abs(offset)
    # a facet: no vertex beyond its plane, and not through the origin
    facet = (offset > 1e-9) & np.all(V @ normal.T <= offset + 1e-9, axis=0)
    rows = normal[facet] / offset[facet, None]
    _, first = np.unique(np.round(rows, 9), axis=0, return_index=True)
    G: np.ndarray = rows[np.sort(first)]
    G.flags.writeable = False
    return G


def oriented(n: int, pole: np.ndarray) -> np.ndarray:
    """
    Return the rows of R P with R e_n = pole/|pole| (a Householder reflection), (k, n).

    A zero (or non-finite) ``pole`` gives the canonical rows: the polytope is an inner
    approximation in every orientation, only its tight direction changes.
    """
    G = canonical_rows(n)
    d = np.asarray(pole, dtype=float)
    norm = math.sqrt(float(d @ d))
    if not (norm > 0.0 and math.isfinite(norm)):
        return G
    v = -d / norm
    v[-1] += 1.0                     # v = e_n − d̂; R = I − 2 v vᵀ/(vᵀv) maps e_n to d̂
    vv = float(v @ v)
    if vv < 1e-24:
        return G
    # rows of G Rᵀ = G R (R symmetric): G − (2/vv) (G v) vᵀ
    out: np.ndarray = G - np.outer(G @ v, v * (2.0 / vv))
    return out


def oriented_many(n: int, poles: np.ndarray) -> np.ndarray:
    """
    Return :func:`oriented` for every row of ``poles`` (p, n) at once: (p, k, n).

    The same reflections in a few array operations (the filter orients one polytope for
    the ball and its cones, and one per containment sample, on every step).
    """
    G = canonical_rows(n)
    D = np.asarray(poles, dtype=float)
    norms = np.sqrt(np.einsum('pa,pa->p', D, D))
    good = (norms > 0.0) & np.isfinite(norms)
    V = np.where(good[:, None], -D / np.where(good, norms, 1.0)[:, None], 0.0)
    V[:, -1] += 1.0
    vv = np.einsum('pa,pa->p', V, V)
    scale = np.where(good & (vv >= 1e-24), 2.0 / np.maximum(vv, 1e-24), 0.0)
    out: np.ndarray = G[None, :, :] - (V @ G.T * scale[:, None])[:, :, None] * V[:, None, :]
    return out


def reflection(pole: list[float]) -> list[list[float]] | None:
    """
    Return R = I − 2 v vᵀ/(vᵀv), v = e_n − d̂ (d̂ = pole/|pole|), as lists: R e_n = d̂.

    R is symmetric and orthogonal, so the rows of R P are G R. None when R = I will do:
    a zero or non-finite ``pole`` (the polytope is inner in every orientation, only its
    tight direction changes) or d̂ = e_n.
    """
    norm = math.sqrt(sum(a * a for a in pole))
    if not (norm > 0.0 and math.isfinite(norm)):
        return None
    v = [-a / norm for a in pole]
    v[-1] += 1.0
    vv = sum(a * a for a in v)
    if vv < 1e-24:
        return None
    scale = 2.0 / vv
    return [[(1.0 if a == b else 0.0) - scale * va * vb for b, vb in enumerate(v)]
            for a, va in enumerate(v)]


def ball_rows(G: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Return rows (A, b) with {u : A u ≤ b} = radius·P ⊆ {|u| ≤ radius} (I1)."""
    return G, np.full(len(G), float(radius))


def cone_rows(G: np.ndarray, a: np.ndarray, c: np.ndarray, b: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return rows (A, rhs) implying a_j u + c_j |u| ≤ b_j for every row j (c ≥ 0), by (I2).

    Row (j, k) is (a_j + c_j G_k) u ≤ b_j: then a_j u + c_j |u| ≤ a_j u + c_j φ(u) ≤ b_j.
    ``a`` (J, n), ``c`` and ``b`` (J,); returns (J·k, n) and (J·k,), row j's block first.
    """
    a, c, b = np.asarray(a, dtype=float), np.asarray(c, dtype=float), np.asarray(b, dtype=float)
    k, n = G.shape
    rows = a[:, None, :] + c[:, None, None] * G[None, :, :]
    return rows.reshape(-1, n), np.repeat(b, k)


def ellipsoid_rows(G: np.ndarray, M: np.ndarray, z: np.ndarray, radius: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return rows (A, rhs) implying |M u + z| ≤ radius: G (M u + z) ≤ radius, by (I1).

    That is (G M) u ≤ radius − G z; ``G`` is oriented in the ellipsoid's own (whitened)
    coordinates w = (M u + z)/radius.
    """
    return G @ M, radius - G @ z
