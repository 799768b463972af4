"""
What the safety filters did: one counter, streamed by a controller and by ``simulate``.

A filter call answers u_i (what is applied) for the LQ command ū_i (docs/safety.md §1):
it is *active* when u_i ≠ ū_i, *relaxed* when containment (eq 14) was given up because it
could not be held with eqs 12–13, *failed* when the QP gave no usable solution and the
fallback u_i = 0 was used. :class:`FilterTally` counts one member's calls as they come
(a controller's /diagnostics counters, a ``simulate`` member's); :class:`FilterLog` keeps
every member-step of a run besides (arrays (steps, m), for the bag and the figures) and
counts through one tally per member; :class:`FilterCounts` are the totals metrics.json
reports (docs/interface.md §3), the same from either.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

SOLVE_WINDOW = 1000
"""Filter calls over which a tally keeps the solve times (median, p99, max)."""


class Verdict(Protocol):
    """What a filter call answered (:class:`FilterResult` is one)."""

    @property
    def u(self) -> np.ndarray:
        """Return the command applied (n,)."""

    @property
    def active(self) -> bool:
        """Return whether it differs from the LQ command."""

    @property
    def relaxed(self) -> bool:
        """Return whether containment was given up."""

    @property
    def failed(self) -> bool:
        """Return whether the QP gave no solution (u = 0)."""


@dataclass(frozen=True)
class FilterResult:
    """
    One member's filtered command and what the filter did.

    ``u`` (n,) is the command to apply; ``active`` whether it differs from the LQ
    command; ``relaxed`` whether containment was given up on this step (it could not be
    held with eqs 12–13); ``failed`` whether the QP gave no usable solution and the
    fallback u = 0 was used; ``solves`` the number of QP calls.
    """

    u: np.ndarray
    active: bool
    relaxed: bool = False
    failed: bool = False
    solves: int = 0


@dataclass(frozen=True)
class FilterCounts:
    """Totals over a run's member-steps (metrics.json, docs/interface.md §3)."""

    active_steps: int = 0
    max_deviation: float = 0.0
    relaxed_steps: int = 0
    qp_failures: int = 0

    def __add__(self, other: FilterCounts) -> FilterCounts:
        """Combine the counts of two sets of members (a flight's controllers)."""
        return FilterCounts(self.active_steps + other.active_steps,
                            max(self.max_deviation, other.max_deviation),
                            self.relaxed_steps + other.relaxed_steps,
                            self.qp_failures + other.qp_failures)


@dataclass
class FilterTally:
    """
    One member's filter calls, counted as they come (steps in increasing order).

    ``max_deviation`` is max |u − ū| [plan units / plan time]; ``max_margin`` the largest
    pose age [plan time] a call allowed for; ``solve_us`` the last SOLVE_WINDOW calls'
    times [µs]; ``runs`` the steps on which the filter changed the command, as [first,
    last] runs. ``exceptions`` (a solver that raised or answered non-finite: counted as a
    failure too), ``late_holds`` and ``max_hold`` [plan time] (realtime: commands not
    replaced within the vehicle's command_timeout, and the longest gap between two) are
    set by the controller that saw them.
    """

    active: int = 0
    relaxed: int = 0
    failures: int = 0
    exceptions: int = 0
    max_deviation: float = 0.0
    max_margin: float = 0.0
    late_holds: int = 0
    max_hold: float = 0.0
    solve_us: deque[float] = field(default_factory=lambda: deque(maxlen=SOLVE_WINDOW))
    runs: list[list[int]] = field(default_factory=list)

    def record(self, step: int, result: Verdict, u_lq: np.ndarray, seconds: float,
               margin: float = 0.0) -> float:
        """Count one call of ``step`` that took ``seconds``; return its |u − ū|."""
        # an inactive result is u_lq itself: |u − u_lq| = 0 exactly
        deviation = float(np.linalg.norm(result.u - u_lq)) if result.active else 0.0
        self.active += bool(result.active)
        self.relaxed += bool(result.relaxed)
        self.failures += bool(result.failed)
        self.max_deviation = max(self.max_deviation, deviation)
        self.max_margin = max(self.max_margin, margin)
        self.solve_us.append(seconds * 1e6)
        if result.active:
            if self.runs and self.runs[-1][1] == step - 1:
                self.runs[-1][1] = step
            elif not self.runs or self.runs[-1][1] < step:
                self.runs.append([step, step])
        return deviation

    def counts(self) -> FilterCounts:
        """Return the totals metrics.json reports."""
        return FilterCounts(self.active, self.max_deviation, self.relaxed, self.failures)

    def solve_times(self) -> tuple[float, float, float] | None:
        """Return the median, p99 and max of the window's solve times [µs] (None: empty)."""
        if not self.solve_us:
            return None
        window = np.array(self.solve_us)
        return (float(np.median(window)), float(np.percentile(window, 99)),
                float(window.max()))


@dataclass
class FilterLog:
    """
    What the filters did on every member-step of a run, arrays (steps, m).

    ``deviation`` is |u_i − u_i^LQ|; ``solve_s`` the filter's wall time per call [s];
    ``tallies`` each member's :class:`FilterTally`, which the totals come from.
    """

    active: np.ndarray
    relaxed: np.ndarray
    failed: np.ndarray
    deviation: np.ndarray
    solve_s: np.ndarray
    tallies: list[FilterTally] = field(default_factory=list)

    @classmethod
    def empty(cls, steps: int, m: int) -> FilterLog:
        """Return a log of ``steps`` × ``m`` member-steps where nothing happened yet."""
        return cls(active=np.zeros((steps, m), dtype=bool),
                   relaxed=np.zeros((steps, m), dtype=bool),
                   failed=np.zeros((steps, m), dtype=bool),
                   deviation=np.zeros((steps, m)), solve_s=np.zeros((steps, m)),
                   tallies=[FilterTally() for _ in range(m)])

    def record(self, step: int, i: int, result: Verdict, u_lq: np.ndarray,
               seconds: float) -> None:
        """Note member ``i``'s filter result on ``step`` (once per member-step)."""
        self.active[step, i] = result.active
        self.relaxed[step, i] = result.relaxed
        self.failed[step, i] = result.failed
        self.deviation[step, i] = self.tallies[i].record(step, result, u_lq, seconds)
        self.solve_s[step, i] = seconds

    def counts(self) -> FilterCounts:
        """Return the totals metrics.json reports (the members' tallies summed)."""
        return sum((tally.counts() for tally in self.tallies), FilterCounts())
