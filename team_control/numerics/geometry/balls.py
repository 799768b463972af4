"""
Commands scaled into balls: the largest s ∈ [0, 1] with |s u − c| ≤ r, one or many at once.

Scaling towards 0 keeps every convex constraint that holds at 0 and at u, which is why the
vehicle-aware filter and the tracked quadrotors use it for their velocity-step balls
(docs/safety.md §6).
"""

from __future__ import annotations

import math

import numpy as np


def into_balls(U: np.ndarray, centres: np.ndarray, radius: float | np.ndarray) -> np.ndarray:
    """
    Return :func:`into_ball` of each row of ``U`` (m, n) with ``centres`` (m, n), at once.

    Parameters
    ----------
    U : array_like
        Commands, one a row, shape (m, n), any velocity units (the same for all three
        arguments).
    centres : array_like
        The ball centres, shape (m, n).
    radius : float or array_like
        The ball radii, a scalar or shape (m,), ≥ 0.

    Returns
    -------
    numpy.ndarray
        s_i · U[i] with the largest s_i ∈ [0, 1] such that |s_i U[i] − centres[i]| ≤
        radius_i (if none, the s_i of the closest point of [0, U[i]]), shape (m, n); a row
        already inside its ball, or zero, is unchanged.

    """
    U = np.asarray(U, dtype=float)
    C = np.asarray(centres, dtype=float)
    R = np.broadcast_to(np.asarray(radius, dtype=float), (U.shape[0],))
    d = U - C
    outside = np.einsum('mn,mn->m', d, d) > R * R
    uu = np.einsum('mn,mn->m', U, U)
    uc = np.einsum('mn,mn->m', U, C)
    cc = np.einsum('mn,mn->m', C, C)
    disc = uc * uc - uu * (cc - R * R)
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide='ignore', invalid='ignore'):
        hit = np.clip((uc + root) / uu, 0.0, 1.0)
        miss = np.clip(uc / uu, 0.0, 1.0)
    s = np.where((disc < 0.0) | (uc + root < 0.0), miss, hit)
    s = np.where(outside & (uu > 0.0), s, 1.0)
    scaled: np.ndarray = s[:, None] * U
    return scaled


def into_ball(u: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """
    Return s·u with the largest s ∈ [0, 1] such that |s u − centre| ≤ radius.

    If no s does (|centre| > radius), the s of the point of the segment [0, u] closest to
    the ball. Scaling towards 0 keeps every convex constraint that holds at 0 and at u
    (the filter's rows and speed limit): a tracked vehicle's command is kept within the
    velocity step β it follows unsaturated, v_cmd − v = s u − (v − k (q − p)).

    Parameters
    ----------
    u : numpy.ndarray
        The command, shape (n,), any velocity units (the same for all three arguments).
    centre : numpy.ndarray
        The ball centre, shape (n,).
    radius : float
        The ball radius, ≥ 0.

    Returns
    -------
    numpy.ndarray
        s · u, shape (n,); ``u`` itself when it is already in the ball or zero.

    """
    d = u - centre
    if float(d @ d) <= radius * radius:
        return u
    uu, uc, cc = float(u @ u), float(u @ centre), float(centre @ centre)
    if uu == 0.0:
        return u
    disc = uc * uc - uu * (cc - radius * radius)
    if disc < 0.0 or (uc + math.sqrt(disc)) < 0.0:
        s = min(max(uc / uu, 0.0), 1.0)     # the line misses the ball: its closest point
    else:
        s = min(max((uc + math.sqrt(disc)) / uu, 0.0), 1.0)
    scaled: np.ndarray = s * u
    return scaled
