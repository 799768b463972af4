"""
Searches over unit directions.

The fixed samples of the circle and the sphere, and a pattern search that refines their best
point: the maxima of the team-fit checks and of the ellipsoid distances.
"""

from __future__ import annotations

from collections.abc import Callable
import math

import numpy as np

CIRCLE_DIRECTIONS = 64
SPHERE_DIRECTIONS = 200


def unit_directions(n: int) -> np.ndarray:
    """
    Return the fixed unit directions: 64 on the circle, a 200-point Fibonacci sphere.

    Parameters
    ----------
    n : int
        The dimension, 2 or 3.

    Returns
    -------
    numpy.ndarray
        Unit vectors, shape (CIRCLE_DIRECTIONS, 2) or (SPHERE_DIRECTIONS, 3).

    Raises
    ------
    ValueError
        ``n`` is neither 2 nor 3 (not a package error).

    """
    if n == 2:
        angle = 2.0 * np.pi * np.arange(CIRCLE_DIRECTIONS) / CIRCLE_DIRECTIONS
        return np.stack([np.cos(angle), np.sin(angle)], axis=1)
    if n == 3:
        k = np.arange(SPHERE_DIRECTIONS) + 0.5
        z = 1.0 - 2.0 * k / SPHERE_DIRECTIONS
        phi = np.pi * (1.0 + math.sqrt(5.0)) * k
        rho = np.sqrt(1.0 - z * z)
        return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    raise ValueError(f'dimension must be 2 or 3, not {n}')


def normalise(d: np.ndarray) -> np.ndarray:
    """
    Scale the last axis to unit length (a zero vector becomes NaN, dropped later).

    Parameters
    ----------
    d : numpy.ndarray
        Vectors along the last axis, any shape (..., n).

    Returns
    -------
    numpy.ndarray
        d / |d| along the last axis, the shape of ``d`` (dimensionless).

    """
    with np.errstate(invalid='ignore', divide='ignore'):
        unit: np.ndarray = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return unit


def _tangent_basis(d: np.ndarray) -> np.ndarray:
    """Orthonormal bases of the tangent spaces at unit vectors d (T, n): shape (T, n−1, n)."""
    if d.shape[1] == 2:
        return np.stack([-d[:, 1], d[:, 0]], axis=1)[:, None, :]
    axis = np.where((np.abs(d[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = normalise(axis - np.sum(axis * d, axis=1, keepdims=True) * d)
    return np.stack([e1, np.cross(d, e1)], axis=1)


def maximise_on_sphere(f: Callable[[np.ndarray], np.ndarray], candidates: np.ndarray,
                       step: float, tolerance: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """
    Maximise f over unit d, for T problems at once.

    ``f`` maps directions (T, K, n) to values (T, K); ``candidates`` (T, K, n) are the
    starting sample (NaN rows are ignored). From the best candidate a pattern search on
    the sphere (steps of ``step`` radians along a tangent basis, halved when no
    neighbour is better) refines to ``tolerance``. Returns the maxima (T,) and the
    maximisers (T, n).

    Parameters
    ----------
    f : callable
        Directions (T, K, n) → values (T, K); NaN values count as −∞. Called with the
        candidates first, then with the 3ⁿ⁻¹ − 1 pattern neighbours of each maximiser.
    candidates : numpy.ndarray
        Starting unit directions, shape (T, K, n) (NaN rows are ignored).
    step : float
        The first pattern step [rad] (:func:`start_step`).
    tolerance : float, optional
        The step [rad] below which a problem's search stops (at most 400 rounds).

    Returns
    -------
    value : numpy.ndarray
        The maxima of f, shape (T,).
    d : numpy.ndarray
        The maximising unit directions, shape (T, n).

    """
    values = f(candidates)
    values = np.where(np.isnan(values), -np.inf, values)
    best = np.argmax(values, axis=1)
    rows = np.arange(candidates.shape[0])
    d = candidates[rows, best]
    value = values[rows, best]
    n = d.shape[1]
    grid = np.stack(np.meshgrid(*([[-1.0, 0.0, 1.0]] * (n - 1)), indexing='ij'),
                    axis=-1).reshape(-1, n - 1)
    grid = grid[np.any(grid != 0.0, axis=1)]
    delta = np.full(d.shape[0], float(step))
    for _ in range(400):
        active = delta > tolerance
        if not np.any(active):
            break
        basis = _tangent_basis(d)
        trial = normalise(d[:, None, :] + delta[:, None, None]
                          * np.einsum('pj,tjn->tpn', grid, basis))
        trial_values = f(trial)
        trial_values = np.where(np.isnan(trial_values), -np.inf, trial_values)
        j = np.argmax(trial_values, axis=1)
        better = active & (trial_values[rows, j] > value)
        d = np.where(better[:, None], trial[rows, j], d)
        value = np.where(better, trial_values[rows, j], value)
        delta = np.where(active & ~better, 0.5 * delta, delta)
    return value, d


def direction_candidates(n: int, extra: list[np.ndarray]) -> np.ndarray:
    """
    Return the fixed directions plus, per time, ± each extra direction (T, K_e, n).

    Parameters
    ----------
    n : int
        The dimension, 2 or 3.
    extra : list of numpy.ndarray
        Extra directions per time, each shape (T, J, n), not necessarily unit (a zero
        vector becomes a NaN row, ignored by :func:`maximise_on_sphere`).

    Returns
    -------
    numpy.ndarray
        Shape (T, K_e, n) with K_e = len(:func:`unit_directions`) + 2 Σ J: the fixed
        sample, then ``+e`` and ``−e`` normalised for each extra array.

    """
    fixed = unit_directions(n)
    T = extra[0].shape[0]
    parts = [np.broadcast_to(fixed, (T,) + fixed.shape)]
    for e in extra:
        e = normalise(e)
        parts += [e, -e]
    return np.concatenate(parts, axis=1)


def eigenvectors(S: np.ndarray) -> np.ndarray:
    """
    Eigenvectors of symmetric matrices (T, n, n) as rows: (T, n, n).

    Parameters
    ----------
    S : numpy.ndarray
        Matrices, shape (T, n, n); only the symmetric part is used.

    Returns
    -------
    numpy.ndarray
        Unit eigenvectors, shape (T, n, n): row j of each is the eigenvector of the
        j-th eigenvalue, ascending.

    """
    return np.swapaxes(np.linalg.eigh(0.5 * (S + np.swapaxes(S, 1, 2)))[1], 1, 2)


def start_step(n: int) -> float:
    """
    Angular spacing of the fixed direction sample, the first pattern-search step.

    Parameters
    ----------
    n : int
        The dimension, 2 or 3 (anything but 2 is taken as 3).

    Returns
    -------
    float
        2π / CIRCLE_DIRECTIONS in 2-D, √(4π / SPHERE_DIRECTIONS) in 3-D [rad].

    """
    if n == 2:
        return 2.0 * np.pi / CIRCLE_DIRECTIONS
    return math.sqrt(4.0 * np.pi / SPHERE_DIRECTIONS)
