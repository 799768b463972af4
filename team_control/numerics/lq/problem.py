"""
The team's LQ problem in the stacked state (docs/interface.md §1, paper eqs 17–18).

With X = [x_1; …; x_m] ∈ R^{mn} and X' = U the member cost is

    J = ∫ ω|U|² + XᵀW(t)X + 2w(t)ᵀX + c(t) dt + |X(θ) − M̄|²,

    W(t) = diag(β) ⊗ Q⁻¹(t) − Λ ⊗ I_n,
    w(t) = −γ ⊗ Q⁻¹(t) q(t),
    c(t) = c_w · q(t)ᵀQ⁻¹(t) q(t).

For the team, Λ = L_κ (the κ-weighted graph Laplacian, so that XᵀΛ⊗I X =
Σ_{i<j} κ_ij |x_i − x_j|²), γ = β and c_w = Σ β_i: the running cost is
Σ β_i (x_i − q)ᵀQ⁻¹(x_i − q) − Σ_{i<j} κ_ij |x_i − x_j|² + ω Σ |u_i|².
The general Λ, γ, c_w let the same solver run one mode of a diagonalised problem
(docs/math.md §4, "Structure").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from team_control.scenario import Scenario


def laplacian(kappa: np.ndarray) -> np.ndarray:
    """
    Return the κ-weighted graph Laplacian L = diag(k·1) − k with k = (κ + κᵀ)/2, zero diagonal.

    The paper's cohesion term ½Σ_{i<j}(κ_ij + κ_ji)|x_i − x_j|² (eq 17) equals XᵀL⊗I X.

    Parameters
    ----------
    kappa : array_like, shape (m, m)
        The cohesion weights κ_ij (need not be symmetric; the diagonal is ignored).

    Returns
    -------
    ndarray, shape (m, m)
        L, symmetric with zero row sums.

    """
    k = 0.5 * (np.asarray(kappa, dtype=float) + np.asarray(kappa, dtype=float).T)
    np.fill_diagonal(k, 0.0)
    L: np.ndarray = np.diag(k.sum(axis=1)) - k
    return L


@dataclass(frozen=True)
class TeamLQ:
    """Structured coefficients of the team LQ (see the module docstring)."""

    omega: float
    beta: np.ndarray
    coupling: np.ndarray
    pull: np.ndarray
    constant_weight: float
    target: np.ndarray

    @property
    def m(self) -> int:
        """Return the number of members (blocks)."""
        return len(self.beta)

    @property
    def n(self) -> int:
        """Space dimension."""
        return int(self.target.shape[1])

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> TeamLQ:
        """Build the team problem of a scenario: Λ = L_κ, γ = β, c_w = Σβ, M̄ = targets."""
        beta = scenario.betas
        return cls(omega=float(scenario.omega), beta=beta, coupling=laplacian(scenario.kappa),
                   pull=beta.copy(), constant_weight=float(beta.sum()),
                   target=scenario.targets)
