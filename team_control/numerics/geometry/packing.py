"""How many γ-separated points an ellipsoid holds: the packing bound and a lattice placement."""

from __future__ import annotations

import functools
import math

import numpy as np

LATTICE_STRETCH = 1.0 + 1e-9


def _sphere_rule(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature nodes (K, n) and weights (K,) (summing to 1) for the mean over unit d."""
    if n == 2:
        angle = 2.0 * np.pi * np.arange(512) / 512
        return np.stack([np.cos(angle), np.sin(angle)], axis=1), np.full(512, 1.0 / 512)
    z, wz = np.polynomial.legendre.leggauss(48)
    phi = 2.0 * np.pi * np.arange(96) / 96
    rho = np.sqrt(1.0 - z * z)
    nodes = np.stack([np.outer(rho, np.cos(phi)), np.outer(rho, np.sin(phi)),
                      np.outer(z, np.ones_like(phi))], axis=-1).reshape(-1, 3)
    weights = np.outer(wz / 2.0, np.full(96, 1.0 / 96)).ravel()
    return nodes, weights


def semi_axes(Q: np.ndarray) -> np.ndarray:
    """
    Semi-axes a_l = √λ_l(Q), ascending, shape (T, n).

    Parameters
    ----------
    Q : array_like
        Shape matrices of E(q, Q), shape (..., n, n) (in practice (T, n, n)), in a length
        unit squared; only the symmetric part is used.

    Returns
    -------
    numpy.ndarray
        The semi-axes, ascending, shape (..., n), in that length unit; a negative
        eigenvalue (rounding) gives 0.

    """
    Q = np.asarray(Q, dtype=float)
    lam = np.linalg.eigvalsh(0.5 * (Q + np.swapaxes(Q, -1, -2)))
    axes: np.ndarray = np.sqrt(np.clip(lam, 0.0, None))
    return axes


def packing_capacity(Q: np.ndarray, gamma: float) -> np.ndarray:
    """
    Upper bound of how many points at mutual distance ≥ γ fit in E(q, Q), shape (T,).

    vol(E ⊕ (γ/2)B) / vol((γ/2)B) by Steiner's formula, and in 2-D also Oler's
    (2/√3) A/γ² + P/(2γ) + 1; the smaller (see the module docstring).

    Parameters
    ----------
    Q : array_like
        Shape matrices, shape (T, n, n) or (n, n), n = 2 or 3, in a length unit squared.
    gamma : float
        The least distance γ > 0 between points, in that length unit.

    Returns
    -------
    numpy.ndarray
        The bound (a real number, not rounded down), shape (T,) ((1,) for one Q).

    """
    a = semi_axes(np.asarray(Q, dtype=float).reshape((-1,) + np.shape(Q)[-2:]))
    n = a.shape[1]
    nodes, weights = _sphere_rule(n)
    r = 0.5 * float(gamma)
    out = np.empty(a.shape[0])
    for lo in range(0, a.shape[0], 64):
        chunk = a[lo:lo + 64]
        width = np.sqrt((nodes[None] ** 2 * chunk[:, None, :] ** 2).sum(axis=2)) @ weights
        if n == 2:
            area = np.pi * chunk[:, 0] * chunk[:, 1]
            perimeter = 2.0 * np.pi * width
            volume = (area + perimeter * r + np.pi * r * r) / (np.pi * r * r)
            oler = 2.0 / math.sqrt(3.0) * area / gamma ** 2 + perimeter / (2.0 * gamma) + 1.0
            out[lo:lo + 64] = np.minimum(volume, oler)
        else:
            prod = np.prod(chunk, axis=1)
            pair = np.stack([chunk[:, 1] * chunk[:, 2], chunk[:, 0] * chunk[:, 2],
                             chunk[:, 0] * chunk[:, 1]], axis=1)
            surface = 4.0 * np.pi * (np.sqrt((nodes[None] ** 2 * pair[:, None, :] ** 2)
                                             .sum(axis=2)) @ weights)
            mean_curvature = 4.0 * np.pi * width
            ball = 4.0 * np.pi / 3.0
            out[lo:lo + 64] = ((ball * prod + surface * r + mean_curvature * r * r
                                + ball * r ** 3) / (ball * r ** 3))
    return out


def _lattice_basis(n: int, gamma: float) -> np.ndarray:
    """Columns: generators of the hexagonal (2-D) / FCC (3-D) lattice, nearest spacing γ."""
    if n == 2:
        return gamma * np.array([[1.0, 0.5], [0.0, math.sqrt(3.0) / 2.0]])
    return gamma / math.sqrt(2.0) * np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0],
                                              [1.0, 1.0, 0.0]])


@functools.lru_cache(maxsize=2)
def _lattice_trials(n: int) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """(rotation, offset in lattice coordinates) pairs to try, deterministic."""
    if n == 2:
        offsets = [np.zeros(2), np.array([1.0, 1.0]) / 3.0, np.array([0.5, 0.0])]
        rotations = []
        for angle in (0.0, np.pi / 12, np.pi / 6, np.pi / 4):
            c, s = math.cos(angle), math.sin(angle)
            rotations.append(np.array([[c, -s], [s, c]]))
    else:
        offsets = [np.zeros(3), np.full(3, 0.5), np.full(3, 0.25)]
        rng = np.random.default_rng(20220607)
        rotations = [np.eye(3)]
        for _ in range(5):
            R, upper = np.linalg.qr(rng.standard_normal((3, 3)))
            R = R * np.sign(np.diag(upper))
            if np.linalg.det(R) < 0:
                R[:, 0] = -R[:, 0]
            rotations.append(R)
    return tuple((R, o) for R in rotations for o in offsets)


MAX_LATTICE_CANDIDATES = 4_000_000


def lattice_placement(Q: np.ndarray, gamma: float, m: int) -> np.ndarray:
    """
    Points of a lattice of spacing γ(1 + 1e-9) inside E(0, Q), world frame, shape (k, n).

    Tries the rotations and offsets of :func:`_lattice_trials` (first inside a shrunk
    copy s·E ⊂ E just big enough for about 3m points, then in E itself) and returns the
    first set with k ≥ m points, or the largest found (a trial that would need more
    than MAX_LATTICE_CANDIDATES candidate points is skipped). All pairwise distances
    are ≥ γ and every point satisfies pᵀQ⁻¹p ≤ 1.

    Parameters
    ----------
    Q : array_like
        The shape matrix of E(0, Q), shape (n, n), n = 2 or 3, in a length unit squared;
        only the symmetric part is used (a flat axis admits only 0 along it).
    gamma : float
        The least distance γ > 0 between points, in that length unit.
    m : int
        How many points are wanted.

    Returns
    -------
    numpy.ndarray
        The points relative to the centre, world frame, shape (k, n), in that length
        unit: k ≥ m when a trial holds m, else the largest set found (possibly (0, n)).

    """
    Q = 0.5 * (np.asarray(Q, dtype=float) + np.asarray(Q, dtype=float).T)
    lam, U = np.linalg.eigh(Q)
    lam = np.clip(lam, 0.0, None)
    a = np.sqrt(lam)
    n = Q.shape[0]
    basis = _lattice_basis(n, gamma * LATTICE_STRETCH)
    cell = abs(np.linalg.det(basis))
    volume = (np.pi if n == 2 else 4.0 * np.pi / 3.0) * float(np.prod(a))
    scales = [1.0]
    if volume > 0:
        s = 1.2 * ((3 * m + 20) * cell / volume) ** (1.0 / n)
        if s < 1.0:
            scales.insert(0, s)
    best = np.zeros((0, n))
    inv_lam = 1.0 / np.maximum(lam, np.finfo(float).tiny)  # a flat axis admits only 0
    for s in scales:
        for R, offset in _lattice_trials(n):
            G = R @ basis
            o = G @ offset
            G_inv = np.linalg.inv(G)
            reach = np.abs(G_inv) @ (s * a + np.abs(o))
            K = np.ceil(reach).astype(int) + 1
            if np.prod(2 * K + 1) > MAX_LATTICE_CANDIDATES:
                continue
            k = np.stack(np.meshgrid(*[np.arange(-j, j + 1) for j in K], indexing='ij'),
                         axis=-1).reshape(-1, n)
            y = k @ G.T + o
            with np.errstate(over='ignore'):
                level = np.sum(y * y * inv_lam, axis=1)
            inside = y[level <= s * s]
            if len(inside) > len(best):
                best = inside @ U.T
            if len(best) >= m:
                return best
    return best
