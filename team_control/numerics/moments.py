"""
Stage moments of the tube terms over each control step (docs/math.md §3, "Sampled-data").

With U constant on a step, X(t_k + s) = X_k + s U_k, so the stage cost is a quadratic
form in (X_k, U_k) whose weights are the moments, for s ∈ [0, h_k],

    Qinv[k, j]   = ∫ s^j Q⁻¹(t_k + s) ds           j = 0, 1, 2   (n × n)
    Qinv_q[k, j] = ∫ s^j Q⁻¹(t_k + s) q(t_k + s) ds  j = 0, 1      (n)
    qQq[k]       = ∫ q(t_k + s)ᵀ Q⁻¹ q(t_k + s) ds                (scalar)

computed by adaptive Gauss–Legendre quadrature split at the tube's breakpoints (exact
to rounding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from team_control.numerics.quadrature import DEFAULT_ORDER, integrate_steps
from team_control.numerics.tube import Tube


@dataclass(frozen=True)
class TubeMoments:
    """Per-step moments of the tube terms (see the module docstring)."""

    h: np.ndarray
    Qinv: np.ndarray
    Qinv_q: np.ndarray
    qQq: np.ndarray


@dataclass(frozen=True)
class TubePoints:
    """The tube terms at given times: Q⁻¹(t), Q⁻¹(t) q(t), q(t)ᵀQ⁻¹(t)q(t)."""

    t: np.ndarray
    Qinv: np.ndarray
    Qinv_q: np.ndarray
    qQq: np.ndarray


def tube_points(tube: Tube, t: np.ndarray) -> TubePoints:
    """Evaluate the tube terms of the running cost at times ``t``."""
    q, Q = tube.evaluate(np.asarray(t, dtype=float))
    Qinv = np.linalg.inv(Q)
    Qinv = 0.5 * (Qinv + np.swapaxes(Qinv, 1, 2))
    Qinv_q = np.einsum('tab,tb->ta', Qinv, q)
    return TubePoints(t=np.asarray(t, dtype=float), Qinv=Qinv, Qinv_q=Qinv_q,
                      qQq=np.einsum('ta,ta->t', q, Qinv_q))


def tube_moments(tube: Tube, grid: np.ndarray, order: int = DEFAULT_ORDER) -> TubeMoments:
    """Moments of Q⁻¹, Q⁻¹q and qᵀQ⁻¹q over every step of ``grid``."""
    n = tube.dimension

    def integrand(t: np.ndarray, step: np.ndarray, s: np.ndarray) -> np.ndarray:
        pts = tube_points(tube, t)
        powers = s[:, None] ** np.arange(3)[None, :]
        return np.concatenate([(powers[:, :, None, None] * pts.Qinv[:, None]).reshape(len(t), -1),
                               (powers[:, :2, None] * pts.Qinv_q[:, None]).reshape(len(t), -1),
                               pts.qQq[:, None]], axis=1)

    flat = integrate_steps(integrand, grid, tube.breakpoints, order)
    k = 3 * n * n
    return TubeMoments(h=np.diff(grid), Qinv=flat[:, :k].reshape(-1, 3, n, n),
                       Qinv_q=flat[:, k:k + 2 * n].reshape(-1, 2, n), qQq=flat[:, -1])
