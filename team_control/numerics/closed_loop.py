"""
Offline closed loop of the kinematic team: x_i' = u_i with sampled feedback.

On step k every member holds u_i = −(K_k[i] X_k + k_k[i]) for h_k = t_k+1 − t_k, so
X_{k+1} = X_k + h_k U_k exactly (paper eq 8 with piecewise-constant controls). This
is what the kinematic simulator integrates too, step for step.
"""

from __future__ import annotations

import numpy as np

from team_control.numerics.gains import feedback, TeamGains
from team_control.numerics.trajectory import Trajectory


def integrate_step(X: np.ndarray, U: np.ndarray, h: float) -> np.ndarray:
    """Positions after holding controls U for h plan time units: X + h U."""
    return X + h * U


def simulate(gains: TeamGains, starts: np.ndarray, names: tuple[str, ...]) -> Trajectory:
    """Fly the team from ``starts`` (m, n) with ``gains``; returns the trajectory."""
    m, n = gains.m, gains.n
    x = np.empty((gains.steps + 1, m * n))
    u = np.empty((gains.steps, m * n))
    x[0] = np.ravel(starts)
    h = np.diff(gains.t)
    for step in range(gains.steps):
        u[step] = feedback(gains.K[step], gains.k[step], x[step])
        x[step + 1] = integrate_step(x[step], u[step], h[step])
    return Trajectory(t=gains.t.copy(), x=x.reshape(-1, m, n), u=u.reshape(-1, m, n),
                      names=tuple(names))
