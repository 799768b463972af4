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

from team_control.numerics.core.quadrature import DEFAULT_ORDER, integrate_steps
from team_control.numerics.tube.ellipsoid import Tube
from team_control.numerics.world.dynamics import LinearModel
from team_control.scenario import Dynamics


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
    """
    Evaluate the tube terms of the running cost at times ``t``.

    Parameters
    ----------
    tube : Tube
        q(t), Q(t) [plan units].
    t : array_like, shape (T,)
        The times [plan time].

    Returns
    -------
    TubePoints
        t (T,), Qinv (T, n, n) (symmetrised), Qinv_q (T, n) and qQq (T,).

    """
    q, Q = tube.evaluate(np.asarray(t, dtype=float))
    Qinv = np.linalg.inv(Q)
    Qinv = 0.5 * (Qinv + np.swapaxes(Qinv, 1, 2))
    Qinv_q = np.einsum('tab,tb->ta', Qinv, q)
    return TubePoints(t=np.asarray(t, dtype=float), Qinv=Qinv, Qinv_q=Qinv_q,
                      qQq=np.einsum('ta,ta->t', q, Qinv_q))


def tube_moments(tube: Tube, grid: np.ndarray, order: int = DEFAULT_ORDER) -> TubeMoments:
    """
    Moments of Q⁻¹, Q⁻¹q and qᵀQ⁻¹q over every step of ``grid`` (see the module docstring).

    Qinv[k, j] = ∫ s^j Q⁻¹(t_k + s) ds (j = 0, 1, 2), Qinv_q[k, j] = ∫ s^j Q⁻¹q ds
    (j = 0, 1), qQq[k] = ∫ qᵀQ⁻¹q ds over s ∈ [0, h_k], by Gauss–Legendre split at the
    tube's breakpoints.

    Parameters
    ----------
    tube : Tube
        q(t), Q(t) [plan units].
    grid : ndarray, shape (steps + 1,)
        The control grid [plan time].
    order : int, optional
        Gauss–Legendre points per piece.

    Returns
    -------
    TubeMoments
        h (steps,), Qinv (steps, 3, n, n), Qinv_q (steps, 2, n), qQq (steps,).

    """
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


@dataclass(frozen=True)
class DynamicMoments:
    """
    Per-step weights of the exact sampled-data problem with member dynamics (docs/math.md §6).

    With u held on step k, x_i(t_k + s) = E_k(s) [x_i; u_i; 1] where
    E_k(s) = [φ(s), Γ(s), δ_k(s)] (numerics/world/dynamics.py), so every tube term of the stage
    cost is a quadratic form in (x_i, u_i, 1) weighted by

        gram[k] = ∫_0^h F(s)ᵀ Q⁻¹(t_k + s) F(s) ds,   F(s) = [φ(s), Γ(s), δ_k(s), q(t_k + s)],

    a (2n + 2) × (2n + 2) matrix: its blocks are ∫φᵀQ⁻¹φ, ∫φᵀQ⁻¹Γ, ∫ΓᵀQ⁻¹Γ, the drift's
    ∫φᵀQ⁻¹δ, ∫ΓᵀQ⁻¹δ, ∫δᵀQ⁻¹δ, the centre's ∫φᵀQ⁻¹q, ∫ΓᵀQ⁻¹q, ∫δᵀQ⁻¹q and ∫qᵀQ⁻¹q.
    (With A = 0, B = I, w0 = 0 they are the moments ∫ s^j Q⁻¹ of :class:`TubeMoments`.)
    ``phi``, ``gamma`` (steps, n, n) and ``drift`` (steps, n) are the step map
    x_{k+1} = φ x_k + Γ u_k + δ_k; ``coupling`` (steps, 2n, 2n) is
    ∫_0^h [φ, Γ]ᵀ[φ, Γ] ds, the weight of the Λ ⊗ I_n term (Van Loan).
    """

    h: np.ndarray
    gram: np.ndarray
    phi: np.ndarray
    gamma: np.ndarray
    drift: np.ndarray
    coupling: np.ndarray


def dynamic_moments(tube: Tube, grid: np.ndarray, dynamics: Dynamics,
                    order: int = DEFAULT_ORDER) -> DynamicMoments:
    """
    Weights of every step of ``grid`` for members x' = A x + B u + w0(t) (see the class).

    The tube terms by adaptive Gauss–Legendre (numerics/core/quadrature.py) split at the
    tube's breakpoints and w0's knots, with φ, Γ, δ at every node from one block
    exponential (exact to rounding, like :func:`tube_moments`).

    Parameters
    ----------
    tube : Tube
        q(t), Q(t) [plan units].
    grid : array_like, shape (steps + 1,)
        The control grid [plan time].
    dynamics : Dynamics
        The scenario's ``dynamics`` block: A, B (n × n) and the drift w0(t).
    order : int, optional
        Gauss–Legendre points per piece.

    Returns
    -------
    DynamicMoments
        h (steps,), gram (steps, 2n + 2, 2n + 2), phi and gamma (steps, n, n), drift
        (steps, n), coupling (steps, 2n, 2n).

    """
    model = LinearModel(dynamics)
    n = tube.dimension
    grid = np.asarray(grid, dtype=float)

    def integrand(t: np.ndarray, step: np.ndarray, s: np.ndarray) -> np.ndarray:
        q, Q = tube.evaluate(t)
        Qinv = np.linalg.inv(Q)
        Qinv = 0.5 * (Qinv + np.swapaxes(Qinv, 1, 2))
        phi, gam, delta = model.node_path(grid, t, step)
        F = np.concatenate([phi, gam, delta[:, :, None], q[:, :, None]], axis=2)
        values: np.ndarray = np.einsum('pai,pab,pbj->pij', F, Qinv, F).reshape(len(t), -1)
        return values

    breaks = np.union1d(tube.breakpoints, model.breakpoints())
    size = 2 * n + 2
    gram = integrate_steps(integrand, grid, breaks, order).reshape(-1, size, size)
    gram = 0.5 * (gram + np.swapaxes(gram, 1, 2))
    h = np.diff(grid)
    phi, gamma = model.step_maps(h)
    return DynamicMoments(h=h, gram=gram, phi=phi, gamma=gamma, drift=model.drifts(grid),
                          coupling=model.coupling_gram(h))
