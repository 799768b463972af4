"""Stage moments of the tube terms over each control step (math-notes.md, "Sampled-data").

With U constant on a step, X(t_k + s) = X_k + s U_k, so the stage cost is a quadratic
form in (X_k, U_k) whose weights are the moments, for s ∈ [0, h_k],

    Qinv[k, j]   = ∫ s^j Q⁻¹(t_k + s) ds           j = 0, 1, 2   (n × n)
    Qinv_q[k, j] = ∫ s^j Q⁻¹(t_k + s) q(t_k + s) ds  j = 0, 1      (n)
    qQq[k]       = ∫ q(t_k + s)ᵀ Q⁻¹ q(t_k + s) ds                (scalar)

computed by Gauss–Legendre quadrature split at the tube's breakpoints (exact to
rounding on smooth pieces).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from team_control.numerics.quadrature import DEFAULT_ORDER, step_nodes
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
    nodes = step_nodes(grid, tube.breakpoints, order)
    pts = tube_points(tube, nodes.t)
    powers = nodes.s[:, None] ** np.arange(3)[None, :]
    Qinv = nodes.integrate(powers[:, :, None, None] * pts.Qinv[:, None])
    Qinv_q = nodes.integrate(powers[:, :2, None] * pts.Qinv_q[:, None])
    return TubeMoments(h=np.diff(grid), Qinv=Qinv, Qinv_q=Qinv_q, qQq=nodes.integrate(pts.qQq))
