"""
The team's motion under held commands: the backends of the simulator and of ``simulate``.

A backend is a :class:`TeamModel`: it holds the members' positions and, given each
member's command held over a step, advances them — the Crazyswarm2 sim-backend pattern.
The offline loop (:mod:`team_control.numerics.closed_loop`) and the simulator node step
the same integrator, so a lockstep flight equals ``simulate`` to rounding.

``kinematic`` is the paper's member model x_i' = u_i (Section 3): over a step of length h
with u_i held, x_i(t_k + h) = x_i(t_k) + h u_i exactly.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


def integrate_step(X: np.ndarray, U: np.ndarray, h: float) -> np.ndarray:
    """Return the positions after holding controls U for h plan time units: X + h U (exact)."""
    return X + h * U


class TeamModel(Protocol):
    """A simulator backend: every member's position [plan units; world], stepped by commands."""

    positions: np.ndarray
    """(m, n) positions at the current step [plan units; world frame]."""

    def step(self, commands: np.ndarray, dt: float) -> np.ndarray:
        """Hold ``commands`` (m, n) [plan units per unit plan time] for ``dt`` [plan time]."""


class KinematicTeam:
    """x_i' = u_i, integrated exactly over each held step."""

    def __init__(self, starts: np.ndarray) -> None:
        """Start at ``starts`` (m, n) [plan units]."""
        self.positions = np.array(starts, dtype=float)

    def step(self, commands: np.ndarray, dt: float) -> np.ndarray:
        """Advance by X + dt U; return the new positions (m, n)."""
        shape = self.positions.shape
        self.positions = integrate_step(self.positions.ravel(), np.ravel(commands),
                                        float(dt)).reshape(shape)
        return self.positions


BACKENDS = {'kinematic': KinematicTeam}
"""The backends by name (``flight.backend``)."""


def team_model(starts: np.ndarray, backend: str = 'kinematic') -> TeamModel:
    """Return the backend ``backend`` started at ``starts`` (m, n)."""
    try:
        return BACKENDS[backend](starts)
    except KeyError:
        raise ValueError(f'unknown team model backend {backend!r}; known: '
                         f'{", ".join(BACKENDS)}') from None
