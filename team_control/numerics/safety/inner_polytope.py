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

RING_ANGLES_2D = (10.0, 20.0, 35.0, 50.0, 65.0, 80.0, 100.0, 120.0, 145.0, 180.0)
"""Polar angles [deg] of the 2-D polygon's vertices (each ± about the pole; 180: one)."""
RINGS_3D = ((20.0, 5, 0.0), (50.0, 5, 36.0), (100.0, 5, 0.0))
"""The 3-D polytope's rings of vertices: (polar angle [deg], count, azimuth offset [deg]);
with the pole and its antipode."""


def sphere_points(n: int) -> np.ndarray:
    """
    Return the canonical polytope's vertices (k, n), all on the unit sphere, pole e_n first.

    Parameters
    ----------
    n : int
        The dimension, 2 or 3.

    Returns
    -------
    numpy.ndarray
        The vertices, shape (k, n), unit length (dimensionless): for n = 2 the pole and
        ± each of RING_ANGLES_2D (k = 20); for n = 3 the pole, the RINGS_3D rings and the
        antipode −e_3 (k = 17).

    Raises
    ------
    ValueError
        ``n`` is not 2 or 3.

    """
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
    hundred), without scipy (the controllers start without it;
    test/numerics/safety/test_inner_polytope.py checks the rows against scipy's hull).

    Parameters
    ----------
    n : int
        The dimension, 2 or 3 (else ValueError, from :func:`sphere_points`).

    Returns
    -------
    numpy.ndarray
        G, shape (k, n) with k the number of facets (20 for n = 2, 30 for n = 3),
        dimensionless; read-only and shared between calls (the cache).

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
    Return the rows of R P with R e_n = pole/|pole| (:func:`reflection`), (k, n).

    A zero (or non-finite) ``pole`` gives the canonical rows: the polytope is an inner
    approximation in every orientation, only its tight direction changes.

    Parameters
    ----------
    n : int
        The dimension, 2 or 3.
    pole : array_like
        The direction the polytope is to be tight along, shape (n,), any scale and units
        (only pole/|pole| is used).

    Returns
    -------
    numpy.ndarray
        G R, shape (k, n) as :func:`canonical_rows` (dimensionless); for a zero or
        non-finite ``pole`` the canonical rows themselves (read-only, shared).

    """
    G = canonical_rows(n)
    R = reflection(np.asarray(pole, dtype=float).tolist())
    if R is None:
        return G
    out: np.ndarray = G @ np.array(R)
    return out


def reflection(pole: list[float]) -> list[list[float]] | None:
    """
    Return an orthogonal, symmetric R with R e_n = d̂ = pole/|pole|, as lists.

    A Householder reflection chosen without cancellation: with t = +1 when d̂_n ≥ 0 (else
    −1), v = e_n + t d̂ (|v| ≥ 1) and R = −t (I − 2 v vᵀ/(vᵀv)). The rows of R P are then
    G R. None (R = I will do) for a zero or non-finite ``pole``.

    Parameters
    ----------
    pole : list of float
        The direction d̂ is taken from, length n (any n ≥ 1), any scale and units.

    Returns
    -------
    list of list of float or None
        R, n × n row by row (dimensionless, R = Rᵀ = R⁻¹), or None for a zero or non-finite
        ``pole``.

    """
    norm = math.sqrt(sum(a * a for a in pole))
    if not (norm > 0.0 and math.isfinite(norm)):
        return None
    t = 1.0 if pole[-1] >= 0.0 else -1.0
    v = [t * a / norm for a in pole]
    v[-1] += 1.0
    scale = 2.0 / sum(a * a for a in v)
    return [[-t * ((1.0 if a == b else 0.0) - scale * va * vb) for b, vb in enumerate(v)]
            for a, va in enumerate(v)]


def ball_rows(G: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return rows (A, b) with {u : A u ≤ b} = radius·P ⊆ {|u| ≤ radius} (I1).

    Parameters
    ----------
    G : numpy.ndarray
        The polytope's rows, shape (k, n) (:func:`canonical_rows` or :func:`oriented`).
    radius : float
        The ball's radius, in the units of u (the speed bound r_i of (12)
        [plan units / plan time] in the filter).

    Returns
    -------
    A : numpy.ndarray
        ``G`` itself (not a copy), shape (k, n).
    b : numpy.ndarray
        ``radius`` in every entry, shape (k,), in the units of u.

    """
    return G, np.full(len(G), float(radius))


def cone_rows(G: np.ndarray, a: np.ndarray, c: np.ndarray, b: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return rows (A, rhs) implying a_j u + c_j |u| ≤ b_j for every row j (c ≥ 0), by (I2).

    Row (j, k) is (a_j + c_j G_k) u ≤ b_j: then a_j u + c_j |u| ≤ a_j u + c_j φ(u) ≤ b_j.
    ``a`` (J, n), ``c`` and ``b`` (J,); returns (J·k, n) and (J·k,), row j's block first.

    Parameters
    ----------
    G : numpy.ndarray
        The polytope's rows, shape (k, n) (:func:`canonical_rows` or :func:`oriented`).
    a : array_like
        The cones' linear parts a_j, shape (J, n).
    c : array_like
        Their norm coefficients c_j ≥ 0, shape (J,), in the units of ``a``.
    b : array_like
        Their bounds b_j, shape (J,), in the units of a_j u.

    Returns
    -------
    A : numpy.ndarray
        The rows a_j + c_j G_k, shape (J·k, n): row j·k + k' is (j, k').
    rhs : numpy.ndarray
        b_j repeated k times each, shape (J·k,).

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

    Parameters
    ----------
    G : numpy.ndarray
        The polytope's rows, shape (k, p) (:func:`canonical_rows` or :func:`oriented`,
        p = n for the filter's containment).
    M : numpy.ndarray
        The ellipsoid's linear map, shape (p, n) (in the filter s W of (14), W from
        :func:`~team_control.numerics.safety.filter.whitening`, s [plan time]).
    z : numpy.ndarray
        Its offset, shape (p,), in the units of M u (in the filter W (x − q),
        dimensionless).
    radius : float
        ρ > 0, in the units of M u (the filter's containment rows, built the same way in
        :meth:`~team_control.numerics.safety.filter.SafetyFilter._inner`, use
        √CONTAINMENT_LEVEL less INNER_ROOM).

    Returns
    -------
    A : numpy.ndarray
        G M, shape (k, n).
    rhs : numpy.ndarray
        radius − G z, shape (k,).

    """
    return G @ M, radius - G @ z
