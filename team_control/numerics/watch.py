"""
The safety watch: eqs 13 and 14 measured on a flown trajectory, exactly between samples.

One implementation for ``simulate``'s metrics (:mod:`team_control.numerics.metrics`) and
the simulator node's running watch. On a step of length h with commands held, member i
moves on the segment x_i + s u_i, s ∈ [0, h], so the pair distance |d0 + s e| (d0 =
x_i − x_j, e = u_i − u_j) is smallest at s* = clamp(−d0·e / |e|², 0, h): exact, not
sampled. Containment (x − q)ᵀQ⁻¹(x − q) is taken at the grid times and the step
midpoints, where the safety filter holds it (docs/safety.md §3).
"""

from __future__ import annotations

import numpy as np


PRUNE_ABOVE = 64
"""Teams larger than this look for the closest pair of a step among candidate pairs only."""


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


def _candidate_pairs(X: np.ndarray, U: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the pairs that can hold the step's minimum, in the order of np.triu_indices.

    On the step |d0 + s e| ≥ |d0| − h(|u_i| + |u_j|), and the step's minimum is at most
    B = the closest pair at s = 0; so only pairs with |d0| ≤ B + 2h max|u| can hold it.
    They come from a k-d tree (scipy cKDTree).
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(X)
    nearest = float(tree.query(X, k=2)[0][:, 1].min())
    speed = float(np.sqrt(np.einsum('ia,ia->i', U, U)).max()) if len(U) else 0.0
    radius = (nearest + 2.0 * h * speed) * (1.0 + 1e-9) + 1e-300
    pairs = np.sort(tree.query_pairs(radius, output_type='ndarray'), axis=1)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return pairs[:, 0], pairs[:, 1]


def closest_on_step(X: np.ndarray, U: np.ndarray, h: float) -> tuple[float, int, int, float]:
    """
    Return (min distance, i, j, s*) over every pair on one step: X, U (m, n), held for h.

    With one member the distance is inf. Above PRUNE_ABOVE members only the candidate
    pairs of :func:`_candidate_pairs` are evaluated, with the same arithmetic in the same
    order: bitwise the same minimum and pair.
    """
    m = len(X)
    if m < 2:
        return np.inf, 0, 0, 0.0
    i, j = _candidate_pairs(X, U, h) if m > PRUNE_ABOVE else np.triu_indices(m, 1)
    return _closest_of_pairs(X, U, h, i, j)


def pair_min(X: np.ndarray) -> tuple[float, int, int]:
    """Return (min distance, i, j) of the positions X (m, n) (inf with one member)."""
    return closest_on_step(X, np.zeros_like(X), 0.0)[:3]


def levels(X: np.ndarray, q: np.ndarray, Q_inv: np.ndarray) -> np.ndarray:
    """Return (x_i − q)ᵀQ⁻¹(x_i − q) per member; X (..., m, n), q (..., n), Q⁻¹ (..., n, n)."""
    d = X - q[..., None, :]
    level: np.ndarray = np.einsum('...ia,...ab,...ib->...i', d, Q_inv, d)
    return level


class SafetyWatch:
    """The running minimum separation and maximum containment level of a flight."""

    def __init__(self, q: np.ndarray, Q_inv: np.ndarray) -> None:
        """
        Watch against the tube sampled at t_0, t_0 + h/2, t_1, …, t_N (2N + 1 rows).

        ``q`` (2N + 1, n) and ``Q_inv`` (2N + 1, n, n).
        """
        self.q, self.Q_inv = q, Q_inv
        self.min_distance = np.inf
        self.closest: tuple[int, int, int, float] = (0, 0, 0, 0.0)
        """(step, i, j, s*) where the minimum distance is."""
        self.max_containment = 0.0

    def start(self, X: np.ndarray) -> None:
        """Take the positions at t_0."""
        self._at(0, X)
        self._pairs(0, X, np.zeros_like(X), 0.0)

    def step(self, k: int, X: np.ndarray, U: np.ndarray, h: float) -> None:
        """Take step k: positions X at t_k (m, n), commands U held for h."""
        self._pairs(k, X, U, h)
        self._at(2 * k + 1, X + 0.5 * h * U)
        self._at(2 * k + 2, X + h * U)

    def _pairs(self, k: int, X: np.ndarray, U: np.ndarray, h: float) -> None:
        distance, i, j, s = closest_on_step(X, U, h)
        if distance < self.min_distance:
            self.min_distance = distance
            self.closest = (k, i, j, s)

    def _at(self, row: int, X: np.ndarray) -> None:
        self.max_containment = max(self.max_containment,
                                   float(levels(X, self.q[row], self.Q_inv[row]).max()))
