"""
The containment and cohesion terms of the member cost J, summed over members first.

For the piecewise-linear paths x_i(t_k + s) = x_i(t_k) + s u_i[k] of the kinematic team
(numerics/evaluation/cost.py) both terms are quadratic in the members' positions, so on each step
they depend on the team only through a few n × n sums. That makes J O(steps·m·n²) plus
a quadrature whose integrand no longer has an m axis, with the same integrals (no
approximation; docs/paper-notes.md §11).

Containment. With y_i = x_i(t_k) − q(t_k) and δ(t) = q(t) − q(t_k) (small on a step),

    Σ_i β_i (x_i − q)ᵀQ⁻¹(x_i − q) = tr(Q⁻¹(t) M_k(s)),
    M_k(s) = S0 + s (S1 + S1ᵀ) + s² S2 − (b(s) δᵀ + δ b(s)ᵀ) + (Σβ) δ δᵀ,

S0 = Σ β y yᵀ, S1 = Σ β y uᵀ, S2 = Σ β u uᵀ, b(s) = Σ β (y + s u): integrated by the
same adaptive Gauss–Legendre rule as before (numerics/core/quadrature.py), split at the tube's
breakpoints. Centring on q(t_k) keeps the sums free of cancellation.

Cohesion. Σ_{i<j} κ_ij |x_i − x_j|² = tr(Xᵀ L_κ X) integrated exactly on each step; with
uniform κ (L_κ = κ(m I − 11ᵀ)) it is κ m Σ_i |x_i − x̄|², O(m n) with no m × m matrix.
"""

from __future__ import annotations

import numpy as np

from team_control.numerics.core.quadrature import integrate_steps
from team_control.numerics.tube.ellipsoid import Tube
from team_control.scenario import uniform_kappa_value


def containment_sum(x: np.ndarray, u: np.ndarray, grid: np.ndarray, tube: Tube,
                    betas: np.ndarray, order: int) -> float:
    """
    Return Σ_i β_i ∫ (x_i − q)ᵀQ⁻¹(x_i − q) dt; x (steps + 1, m, n), u (steps, m, n).

    Parameters
    ----------
    x : ndarray, shape (steps + 1, m, n)
        The members' positions on the grid [plan units].
    u : ndarray, shape (steps, m, n)
        The controls held on each step [plan units per plan time].
    grid : ndarray, shape (steps + 1,)
        The grid times [plan time].
    tube : Tube
        q(t), Q(t) [plan units].
    betas : array_like, shape (m,)
        β_i.
    order : int
        Gauss–Legendre points per piece of the quadrature.

    Returns
    -------
    float
        The containment term of J, Σ_i β_i ∫ level_i dt (a level is dimensionless, so the
        integral is in plan time times β).

    """
    beta = np.asarray(betas, dtype=float)
    q_start = tube.evaluate(grid[:-1])[0]                        # q(t_k), (steps, n)
    y = x[:-1] - q_start[:, None, :]
    S0 = np.einsum('i,kia,kib->kab', beta, y, y)
    S1 = np.einsum('i,kia,kib->kab', beta, y, u)
    S1 = S1 + np.swapaxes(S1, 1, 2)
    S2 = np.einsum('i,kia,kib->kab', beta, u, u)
    b0 = np.einsum('i,kia->ka', beta, y)
    b1 = np.einsum('i,kia->ka', beta, u)
    total = float(beta.sum())

    def integrand(t: np.ndarray, step: np.ndarray, s: np.ndarray) -> np.ndarray:
        q, Q = tube.evaluate(t)
        delta = q - q_start[step]
        b = b0[step] + s[:, None] * b1[step]
        cross = b[:, :, None] * delta[:, None, :]
        M = (S0[step] + s[:, None, None] * S1[step] + (s * s)[:, None, None] * S2[step]
             - cross - np.swapaxes(cross, 1, 2) + total * delta[:, :, None] * delta[:, None, :])
        level: np.ndarray = np.trace(np.linalg.solve(Q, M), axis1=1, axis2=2)
        return level

    return float(integrate_steps(integrand, grid, tube.breakpoints, order).sum())


def cohesion_sum(x: np.ndarray, u: np.ndarray, h: np.ndarray, kappa: np.ndarray) -> float:
    """
    Σ_k ∫_0^{h_k} Σ_{i<j} κ_ij |x_i(t_k + s) − x_j(t_k + s)|² ds on the piecewise-linear paths.

    Per step h xᵀLx + h² xᵀLu + h³/3 uᵀLu (L from (κ + κᵀ)/2 with zero diagonal), as one
    GEMM over the steps; with uniform κ the closed form κ m Σ|·− mean|², O(m n).

    Parameters
    ----------
    x : ndarray, shape (steps + 1, m, n)
        The members' positions on the grid [plan units]; the last row is not used.
    u : ndarray, shape (steps, m, n)
        The controls held on each step [plan units per plan time].
    h : ndarray, shape (steps,)
        The step lengths [plan time].
    kappa : ndarray, shape (m, m)
        κ_ij (symmetrised; the diagonal is ignored).

    Returns
    -------
    float
        The cohesion integral (≥ 0; J subtracts it) [κ · plan units² · plan time].

    """
    x0 = x[:-1]
    uniform = uniform_kappa_value(kappa)
    if uniform is not None:
        if uniform == 0 or x.shape[1] < 2:
            return 0.0
        m = x.shape[1]
        dx = x0 - x0.mean(axis=1, keepdims=True)
        du = u - u.mean(axis=1, keepdims=True)
        return float(uniform * m * (np.sum(h * np.einsum('kia,kia->k', dx, dx))
                                    + np.sum(h ** 2 * np.einsum('kia,kia->k', dx, du))
                                    + np.sum(h ** 3 / 3.0 * np.einsum('kia,kia->k', du, du))))
    k = 0.5 * (np.asarray(kappa, dtype=float) + np.asarray(kappa, dtype=float).T)
    np.fill_diagonal(k, 0.0)
    if not np.any(k):
        return 0.0
    L = np.diag(k.sum(axis=1)) - k
    steps, members, n = u.shape

    def apply(a: np.ndarray) -> np.ndarray:    # L @ a[k] for every k, as one GEMM
        flat = np.ascontiguousarray(a.transpose(1, 0, 2)).reshape(members, -1)
        product: np.ndarray = (L @ flat).reshape(members, steps, n).transpose(1, 0, 2)
        return product

    Lx, Lu = apply(x0), apply(u)
    return float(np.sum(h * np.einsum('kia,kia->k', x0, Lx))
                 + np.sum(h ** 2 * np.einsum('kia,kia->k', x0, Lu))
                 + np.sum(h ** 3 / 3.0 * np.einsum('kia,kia->k', u, Lu)))
