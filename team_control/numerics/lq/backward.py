"""
The start and the step order of the planner's backward recursions (numpy only).

Every recursion of the planner (sampled.py: the exact sampled-data LQ, with and without
dynamics; euler.py: the paper's explicit Euler; structured.py: the block-diagonal
paths) runs from the terminal value at θ back to t0, step N − 1 down to 0, and reports
its progress a hundredth at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from team_control.numerics.lq.problem import TeamLQ

Progress = Callable[[int, int], None]
"""progress(done, total): called as steps are completed."""


def terminal_value(lq: TeamLQ) -> tuple[np.ndarray, np.ndarray, float]:
    """
    Return (P_N, p_N, r_N) = (I, −M̄, |M̄|²): V(θ, X) = |X − M̄|², the terminal cost.

    The corrected terminal condition (docs/paper-notes.md §1: k_i(θ) = −2m_i), where
    every backward recursion of the planner starts.

    Parameters
    ----------
    lq : TeamLQ
        The team problem; its targets M̄ (m, n) [plan units] are read.

    Returns
    -------
    P_N : ndarray, shape (mn, mn)
        The identity.
    p_N : ndarray, shape (mn,)
        −M̄ stacked member by member [plan units].
    r_N : float
        |M̄|² [plan units²].

    """
    p = -np.ravel(lq.target).astype(float)
    return np.eye(lq.m * lq.n), p, float(p @ p)


def backward_steps(steps: int, progress: Progress | None) -> Iterator[int]:
    """
    Yield the steps N − 1, …, 0 of a backward recursion; report each hundredth of them done.

    ``progress(done, steps)`` is called after the loop body of a step.

    Parameters
    ----------
    steps : int
        N, the number of control steps of the grid.
    progress : callable or None
        ``progress(done, N)``, called whenever done is a multiple of max(1, N // 100).

    Yields
    ------
    int
        The step index k, from N − 1 down to 0.

    """
    every = max(1, steps // 100)
    for step in range(steps - 1, -1, -1):
        yield step
        if progress is not None and (steps - step) % every == 0:
            progress(steps - step, steps)
