"""
The member cost J (paper eq 17, corrected in docs/interface.md §1) of a trajectory.

    J = ∫ ω Σ|u_i|² + Σ β_i (x_i − q)ᵀQ⁻¹(x_i − q) − Σ_{i<j} κ_ij |x_i − x_j|² dt
        + Σ |x_i(θ) − m_i|²

evaluated member by member on the piecewise-linear trajectory
x_i(t_k + s) = x_i(t_k) + s u_i[k]. This is written from the paper's terms, not from
the stacked W of the planner, so J = V(t0, X0) is an independent check of the gains.
The control and cohesion terms are polynomials in s and integrated in closed form;
the containment term by adaptive Gauss–Legendre split at the tube's breakpoints.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from team_control.numerics.quadrature import DEFAULT_ORDER, integrate_steps
from team_control.numerics.trajectory import Trajectory
from team_control.numerics.tube import Tube


@dataclass(frozen=True)
class CostTerms:
    """The four terms of J and their sum."""

    control: float
    containment: float
    cohesion: float
    terminal: float

    @property
    def total(self) -> float:
        """J = control + containment − cohesion + terminal."""
        return self.control + self.containment - self.cohesion + self.terminal

    def to_dict(self) -> dict[str, float]:
        """Plain dict of the terms and the total."""
        return {**asdict(self), 'total': self.total}


def team_cost(trajectory: Trajectory, tube: Tube, omega: float, betas: np.ndarray,
              kappa: np.ndarray, targets: np.ndarray, order: int = DEFAULT_ORDER) -> CostTerms:
    """J of ``trajectory`` against ``tube`` (plan units)."""
    x, u = trajectory.x, trajectory.u
    h = np.diff(trajectory.t)

    control = omega * float(np.sum(h[:, None] * np.einsum('kin,kin->ki', u, u)))

    def containment_integrand(t: np.ndarray, step: np.ndarray, s: np.ndarray) -> np.ndarray:
        q, Q = tube.evaluate(t)
        d = x[step] + s[:, None, None] * u[step] - q[:, None, :]
        solved = np.linalg.solve(Q, np.swapaxes(d, 1, 2))
        level: np.ndarray = np.einsum('jia,jai->ji', d, solved)
        return level

    per_member = integrate_steps(containment_integrand, trajectory.t, tube.breakpoints,
                                 order).sum(axis=0)
    containment = float(np.asarray(betas, dtype=float) @ per_member)

    # Σ_{i<j} k_ij |d_ij(s)|² = tr(X(s)ᵀ L X(s)) with X(s) = x_k + s u_k on each step,
    # integrated exactly: h x_kᵀLx_k + h² x_kᵀLu_k + h³/3 u_kᵀLu_k (L from k = (κ + κᵀ)/2)
    k = 0.5 * (np.asarray(kappa, dtype=float) + np.asarray(kappa, dtype=float).T)
    np.fill_diagonal(k, 0.0)
    L = np.diag(k.sum(axis=1)) - k
    cohesion = 0.0
    if np.any(k):
        x0 = x[:-1]
        steps, members, n = u.shape

        def apply(a: np.ndarray) -> np.ndarray:    # L @ a[k] for every k, as one GEMM
            flat = np.ascontiguousarray(a.transpose(1, 0, 2)).reshape(members, -1)
            product: np.ndarray = (L @ flat).reshape(members, steps, n).transpose(1, 0, 2)
            return product

        Lx, Lu = apply(x0), apply(u)
        cohesion = float(np.sum(h * np.einsum('kia,kia->k', x0, Lx))
                         + np.sum(h ** 2 * np.einsum('kia,kia->k', x0, Lu))
                         + np.sum(h ** 3 / 3.0 * np.einsum('kia,kia->k', u, Lu)))

    miss = x[-1] - targets
    terminal = float(np.sum(miss * miss))
    return CostTerms(control=control, containment=containment, cohesion=cohesion,
                     terminal=terminal)
