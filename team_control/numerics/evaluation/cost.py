"""
The member cost J (paper eq 17, corrected in docs/interface.md §1) of a trajectory.

    J = ∫ ω Σ|u_i|² + Σ β_i (x_i − q)ᵀQ⁻¹(x_i − q) − Σ_{i<j} κ_ij |x_i − x_j|² dt
        + Σ |x_i(θ) − m_i|²

evaluated member by member on the piecewise-linear trajectory
x_i(t_k + s) = x_i(t_k) + s u_i[k]. This is written from the paper's terms, not from
the stacked W of the planner, so J = V(t0, X0) is an independent check of the gains.
The control and cohesion terms are polynomials in s and integrated in closed form;
the containment term by adaptive Gauss–Legendre split at the tube's breakpoints. Both
are summed over the members before integrating (numerics/evaluation/cost_sums.py: n × n sums per
step, so J at m = 1 000 costs no m-sized quadrature).

With member dynamics (``dynamics``, paper Case 3) the path between samples is the
model's, x_i(t_k + s) = φ(s) x_i(t_k) + Γ(s) u_i[k] + δ_k(s) (numerics/world/dynamics.py): the
containment term is integrated on it the same way (split at w0's knots too), and the
cohesion term is Σ_k tr(C(h_k) Z_kᵀ L Z_k) with Z_k = [x(t_k), u_k] (m × 2n) and
C(h) = ∫_0^h [φ, Γ]ᵀ[φ, Γ] ds from Van Loan's block exponential (the drift cancels in
x_i − x_j). This is exact for a flight of the model. Under unknown wind the sampled
states carry the wind's effect, but between samples J still follows the model's path
from each x(t_k): the controllers' view, and what a bag of sampled poses allows.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from team_control.numerics.core.quadrature import DEFAULT_ORDER, integrate_steps
from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.evaluation.cost_sums import cohesion_sum, containment_sum
from team_control.numerics.tube.ellipsoid import Tube
from team_control.numerics.world.dynamics import is_trivial, LinearModel
from team_control.scenario import Dynamics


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
              kappa: np.ndarray, targets: np.ndarray, order: int = DEFAULT_ORDER,
              dynamics: Dynamics | None = None) -> CostTerms:
    """
    J of ``trajectory`` against ``tube`` (paper eq 17, corrected: see the module docstring).

    J = ∫ ω Σ|u_i|² + Σ β_i (x_i − q)ᵀQ⁻¹(x_i − q) − Σ_{i<j} κ_ij |x_i − x_j|² dt
    + Σ |x_i(θ) − m_i|², term by term on the flown paths.

    Parameters
    ----------
    trajectory : Trajectory
        x (steps + 1, m, n), u (steps, m, n) [plan units].
    tube : Tube
        q(t), Q(t).
    omega : float
        ω, the control weight.
    betas : ndarray, shape (m,)
        β_i, the containment weights.
    kappa : ndarray, shape (m, m)
        κ_ij, the cohesion weights (symmetric, zero diagonal).
    targets : ndarray, shape (m, n)
        m_i, the targets [plan units].
    order : int, optional
        Gauss–Legendre points per piece of the containment term.
    dynamics : Dynamics, optional
        The members' model (None: x' = u between samples).

    Returns
    -------
    CostTerms
        control, containment, cohesion and terminal terms; ``total`` is J [plan units].

    """
    if not is_trivial(dynamics):
        assert dynamics is not None
        return _dynamic_cost(trajectory, tube, omega, betas, kappa, targets, order,
                             LinearModel(dynamics))
    x, u = trajectory.x, trajectory.u
    h = np.diff(trajectory.t)

    control = omega * float(np.sum(h[:, None] * np.einsum('kin,kin->ki', u, u)))

    # both summed over the members first: a few n × n sums per step (evaluation/cost_sums.py)
    containment = containment_sum(x, u, trajectory.t, tube, betas, order)
    cohesion = cohesion_sum(x, u, h, kappa)

    miss = x[-1] - targets
    terminal = float(np.sum(miss * miss))
    return CostTerms(control=control, containment=containment, cohesion=cohesion,
                     terminal=terminal)


def _dynamic_cost(trajectory: Trajectory, tube: Tube, omega: float, betas: np.ndarray,
                  kappa: np.ndarray, targets: np.ndarray, order: int,
                  model: LinearModel) -> CostTerms:
    """J on the model's path x_i(t_k + s) = φ(s) x_i + Γ(s) u_i + δ_k(s) (module docstring)."""
    x, u, grid = trajectory.x, trajectory.u, trajectory.t
    h = np.diff(grid)
    control = omega * float(np.sum(h[:, None] * np.einsum('kin,kin->ki', u, u)))

    def containment_integrand(t: np.ndarray, step: np.ndarray, s: np.ndarray) -> np.ndarray:
        q, Q = tube.evaluate(t)
        phi, gam, delta = model.node_path(grid, t, step)
        xs = (np.einsum('pab,pib->pia', phi, x[step]) + np.einsum('pab,pib->pia', gam, u[step])
              + delta[:, None, :])
        d = xs - q[:, None, :]
        solved = np.linalg.solve(Q, np.swapaxes(d, 1, 2))
        level: np.ndarray = np.einsum('jia,jai->ji', d, solved)
        return level

    breaks = np.union1d(tube.breakpoints, model.breakpoints())
    per_member = integrate_steps(containment_integrand, grid, breaks, order).sum(axis=0)
    containment = float(np.asarray(betas, dtype=float) @ per_member)

    k = 0.5 * (np.asarray(kappa, dtype=float) + np.asarray(kappa, dtype=float).T)
    np.fill_diagonal(k, 0.0)
    L = np.diag(k.sum(axis=1)) - k
    cohesion = 0.0
    if np.any(k):
        Z = np.concatenate([x[:-1], u], axis=2)             # (steps, m, 2n)
        LZ = np.einsum('ij,kja->kia', L, Z)
        C = model.coupling_gram(h)                          # (steps, 2n, 2n)
        cohesion = float(np.einsum('kia,kib,kab->', Z, LZ, C))

    miss = x[-1] - targets
    terminal = float(np.sum(miss * miss))
    return CostTerms(control=control, containment=containment, cohesion=cohesion,
                     terminal=terminal)
