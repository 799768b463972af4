"""
Team feedback gains and each member's share of them.

The team control on step k is U_k = −(K_k X_k + k_k) (docs/interface.md §1), held
constant on [t_k, t_k+1). Member i applies u_i = −(K_k[i] X_k + k_k[i]) with its own
n rows of K_k and k_k and the positions of every member: full-state feedback computed
locally (docs/paper-notes.md, "Decentralised").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


def feedback(K: np.ndarray, k: np.ndarray, X: np.ndarray) -> np.ndarray:
    """
    Return the control −(K X + k) for stacked positions X (the one place the law is written).

    Parameters
    ----------
    K : ndarray, shape (r, mn)
        Gain rows (a member's n rows, or the team's mn) of one step.
    k : ndarray, shape (r,)
        The feedforward of those rows.
    X : ndarray, shape (mn,)
        The team's stacked positions [plan units].

    Returns
    -------
    ndarray, shape (r,)
        U = −(K X + k) [plan units per unit plan time].

    """
    control: np.ndarray = -(K @ X + k)
    return control


class MemberCommand(Protocol):
    """A member's share of team gains, dense or structured: what its controller applies."""

    @property
    def index(self) -> int:
        """Return the member's index in the team."""

    @property
    def t(self) -> np.ndarray:
        """Return the grid (steps + 1 times)."""

    @property
    def steps(self) -> int:
        """Return the number of control steps."""

    @property
    def n(self) -> int:
        """Return the space dimension."""

    def command(self, step: int, X: np.ndarray) -> np.ndarray:
        """u_i on step ``step`` from the stacked positions X (mn,), plan units."""


class Gains(Protocol):
    """
    Team gains: :class:`TeamGains` or the structured gains of numerics/lq/structured.py.

    What plans, ``simulate`` and the safety filters use of either.
    """

    @property
    def t(self) -> np.ndarray:
        """Return the grid (steps + 1 times)."""

    @property
    def m(self) -> int:
        """Return the number of members."""

    @property
    def n(self) -> int:
        """Return the space dimension."""

    @property
    def method(self) -> str:
        """Return how the gains were computed (``exact`` or ``euler``)."""

    @property
    def path(self) -> str:
        """Return the planner path."""

    @property
    def steps(self) -> int:
        """Return the number of control steps."""

    @property
    def r0(self) -> float:
        """Return r0 of the value function at t0."""

    def team_command(self, step: int, X: np.ndarray) -> np.ndarray:
        """Return the team control U_k = −(K_k X + k_k) (mn,) from stacked positions X."""

    def member(self, i: int) -> MemberCommand:
        """Return member i's share of the gains."""

    def value(self, X: np.ndarray) -> float:
        """V(t0, X) for stacked (or (m, n)) positions X."""

    def dense(self) -> TeamGains:
        """Return the dense gains."""

    def rows(self, i: int) -> slice:
        """Rows of member i in the stacked state."""


@dataclass(frozen=True)
class MemberGains:
    """Member ``index``'s rows of the team gains: K of shape (steps, n, mn), k (steps, n)."""

    index: int
    t: np.ndarray
    K: np.ndarray
    k: np.ndarray

    @property
    def steps(self) -> int:
        """Return the number of control steps."""
        return len(self.t) - 1

    @property
    def n(self) -> int:
        """Space dimension: the rows of the member's gain blocks."""
        return int(self.K.shape[1])

    def command(self, step: int, X: np.ndarray) -> np.ndarray:
        """u_i on step ``step`` from the stacked positions X (mn,), plan units."""
        return feedback(self.K[step], self.k[step], np.ravel(X))


@dataclass(frozen=True)
class TeamGains:
    """
    Gains on the grid ``t`` (steps + 1 times) and the value function at t0.

    V(t0, X) = XᵀP0 X + 2 p0ᵀX + r0 is the predicted optimal cost.
    """

    t: np.ndarray
    m: int
    n: int
    K: np.ndarray
    k: np.ndarray
    P0: np.ndarray
    p0: np.ndarray
    r0: float
    method: str

    @property
    def steps(self) -> int:
        """Return the number of control steps."""
        return len(self.t) - 1

    @property
    def path(self) -> str:
        """Return the planner path: always ``dense`` (the others: numerics/lq/structured.py)."""
        return 'dense'

    def team_command(self, step: int, X: np.ndarray) -> np.ndarray:
        """Return the team control U_k = −(K_k X + k_k) (mn,) from stacked positions X."""
        return feedback(self.K[step], self.k[step], np.ravel(X))

    def dense(self) -> TeamGains:
        """Return itself (the structured gains materialise their dense form here)."""
        return self

    def value(self, X: np.ndarray) -> float:
        """V(t0, X) for stacked (or (m, n)) positions X."""
        X = np.ravel(X)
        return float(X @ self.P0 @ X + 2.0 * self.p0 @ X + self.r0)

    def rows(self, i: int) -> slice:
        """Rows of member i in the stacked state."""
        return slice(i * self.n, (i + 1) * self.n)

    def member(self, i: int) -> MemberGains:
        """Member i's rows of K_k and k_k for every step (views, no copy)."""
        rows = self.rows(i)
        return MemberGains(index=i, t=self.t, K=self.K[:, rows, :], k=self.k[:, rows])
