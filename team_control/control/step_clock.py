"""
The step clock: which control step a stamp belongs to, and which step is due now.

Step k of a flight is the ROS time S + τ_k, S the flight's start (/team/flight_start),
τ_k = time_scale · (t_k − t0) in nanoseconds (:class:`~team_control.contract.units.Units`).
Before the start nothing is commanded; after the horizon (step N and later) a realtime
controller hovers (zero velocity once per control period). All times are integer
nanoseconds of ROS time.
"""

from __future__ import annotations

from team_control.contract.units import Units

FALLBACK_AFTER = 0.5
"""Realtime: a step no pose has triggered is commanded this many periods after its stamp,
from the newest poses (a pose stamped in the step triggers it at once)."""


class StepClock:
    """One plan's steps on ROS time, and what has been commanded of them."""

    def __init__(self, units: Units) -> None:
        """Start a plan of ``units``: no flight start yet, nothing commanded."""
        self.units = units
        self.start_ns: int | None = None
        """The flight's start S (ROS time, ns) of the plan; None: not started."""
        self.last_step = -1
        """The last step commanded (−1: none)."""
        self.final_commanded = False
        """Whether step N − 1 was commanded (or the horizon is over)."""
        self.hover_step = -1
        """The last step after the horizon a hover command was sent for (−1: none)."""

    def restart(self) -> None:
        """Forget what was commanded: the steps begin again (a moved start)."""
        self.last_step, self.final_commanded, self.hover_step = -1, False, -1

    def stamp_ns(self, step: int) -> int:
        """Return the ROS time stamp (ns) of ``step``: S + τ_k (S = 0 before the start)."""
        return (self.start_ns or 0) + self.units.stamp_ns(step)

    def nearest_step(self, stamp_ns: int) -> int:
        """Lockstep: the step whose stamp is nearest to ``stamp_ns`` (started)."""
        assert self.start_ns is not None
        return self.units.step_of_ns(stamp_ns - self.start_ns)

    def step_holding(self, stamp_ns: int) -> int | None:
        """Realtime: the step whose interval [S + τ_k, S + τ_k+1) holds ``stamp_ns``, or None."""
        assert self.start_ns is not None
        step = self.units.step_in_ns(stamp_ns - self.start_ns)
        return step if 0 <= step < self.units.steps else None

    def running_step(self, now_ns: int) -> int:
        """Realtime: the step whose interval holds ``now_ns`` (0 before S; started)."""
        assert self.start_ns is not None
        return max(self.units.step_in_ns(now_ns - self.start_ns), 0)

    def due_step(self, now_ns: int) -> int:
        """Realtime: the step due at ``now_ns``: FALLBACK_AFTER periods past its stamp."""
        assert self.start_ns is not None
        return self.units.step_in_ns(now_ns - self.start_ns
                                     - int(FALLBACK_AFTER * self.units.period_ns))

    def period_of(self, now_ns: int) -> int:
        """Return the control period ``now_ns`` falls in, counted from S (from 0 unstarted)."""
        return int((now_ns - (self.start_ns or 0)) // self.units.period_ns)
