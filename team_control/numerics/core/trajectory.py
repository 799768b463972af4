"""Flown or simulated team trajectories and sampled tubes (plan units)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """
    Members' states on the plan grid and the piecewise-constant controls between.

    ``x[k, i]`` is x_i(t_k), shape (steps + 1, m, n); ``u[k, i]`` is the control u_i
    applied on [t_k, t_k+1), shape (steps, m, n). Between grid points the state is
    x_i(t_k + s) = x_i(t_k) + s·u_i[k] (paper eq 8 with x' = u).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    names: tuple[str, ...]

    @property
    def steps(self) -> int:
        """Return the number of control steps."""
        return len(self.t) - 1

    @property
    def m(self) -> int:
        """Return the number of members."""
        return int(self.x.shape[1])

    @property
    def n(self) -> int:
        """Space dimension."""
        return int(self.x.shape[2])


@dataclass(frozen=True)
class TubeSamples:
    """The tube q(t_j), Q(t_j) at sample times (what a plan message carries)."""

    t: np.ndarray
    q: np.ndarray
    Q: np.ndarray


@dataclass(frozen=True)
class RunRecord:
    """Everything the figures and the report need of one run or flight."""

    name: str
    trajectory: Trajectory
    tube: TubeSamples
    targets: np.ndarray
    min_separation: float
    filter_active: np.ndarray | None = None
    """Member-steps on which the safety filter changed the LQ command, bool (steps, m);
    None when the run had no filter (or the record does not say)."""
    path: Callable[[np.ndarray], np.ndarray] | None = None
    """The members' positions at any plan times (T,) → (T, m, n), where the run knows its
    continuous path beyond the trajectory's straight segments x_k + s u_k (a vehicle
    flight's TRUE paths, a ``dynamics`` model's curves); None: those segments."""
    closest: tuple[float, int, int, float] | None = None
    """The exact closest approach (distance, i, j, t) on ``path`` (metrics.json's
    ``min_pairwise_distance``, pair and time); None: found on the straight segments."""
    source: str = ''
    """What the distances are measured on, in words (Figure 4 says it; '': the straight
    segments of a simulated run, exact)."""
