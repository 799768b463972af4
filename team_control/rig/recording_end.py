"""
When a flight recording is over, and which steps it lacks: the recorder's rules without ROS.

The recorder node (ros/recorder_node.py) applies them; the bag keeps what is missing
(custom data ``team_control.missing``), which ``report`` and metrics.json show.

**End** (``stop_at_end``): the recording is over once the final poses of every member
(stamped S + τ_N, within half a control period) are in and then every controller's final
/diagnostics status (``final: True``, sent right after it commanded step N − 1: the filter's
totals), or FINAL_STATUS_WAIT seconds after the final poses without them (said once).

**Missing steps** (at close): every per-step topic should hold one message per step
0 … N (a /<member>/cmd_vel 0 … N − 1); the stamps seen map to steps relative to the start S.
A recording that ends before the final poses checks up to the last step any topic holds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
import time

from team_control.contract.units import Units

FINAL_STATUS_WAIT = 2.0
"""Seconds the recorder waits after the final poses for the controllers' final statuses."""


class RecordingEnd:
    """The end of one flight's recording (see the module docstring); times in seconds."""

    def __init__(self, units: Units, members: Iterable[str], stop_at_end: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        """Wait for the final poses and statuses of ``members``; ``clock`` in seconds."""
        self.units = units
        self.stop_at_end = stop_at_end
        self.clock = clock
        self.start_ns = 0
        """The flight start S (ROS time, ns; /team/flight_start), 0 until it is recorded."""
        self.final_stamp_ns = units.stamp_ns(units.steps)
        self.half_period_ns = 0.5 * units.period_ns
        self.waiting_final = set(members)
        """Members whose final pose is not recorded yet."""
        self.waiting_status = set(self.waiting_final)
        """Members whose controller's final status is not recorded yet."""
        self.final_poses_at: float | None = None
        """When the last final pose came (``clock``), None before."""
        self.finished = False

    def poses(self, members: Iterable[str], stamp_ns: int) -> str | None:
        """
        Note poses of ``members`` stamped ``stamp_ns``; return a line to log, or None.

        The final poses of every member (``stop_at_end``) start the wait for the statuses.
        """
        if not self.waiting_final.intersection(members):
            return None
        if abs(stamp_ns - self.start_ns - self.final_stamp_ns) >= self.half_period_ns:
            return None
        self.waiting_final.difference_update(members)
        if self.waiting_final or not self.stop_at_end:
            return None
        self.final_poses_at = self.clock()
        return 'final poses of every member recorded'

    def final_status(self, member: str) -> None:
        """Note the final status of ``member``'s controller."""
        self.waiting_status.discard(member)

    def check(self) -> tuple[bool, str | None, str]:
        """
        Return (finished, a line to log or None, its level) now.

        Finished once the statuses are in after the final poses, or FINAL_STATUS_WAIT after
        them without.
        """
        if self.finished or self.final_poses_at is None:
            return self.finished, None, 'info'
        if not self.waiting_status:
            self.finished = True
            return True, 'final diagnostics of every controller recorded', 'info'
        if self.clock() - self.final_poses_at > FINAL_STATUS_WAIT:
            self.finished = True
            return True, (f'no final diagnostics from the controller of '
                          f'{", ".join(sorted(self.waiting_status))} within '
                          f'{FINAL_STATUS_WAIT:g} s of the final poses: closing without them'
                          ), 'warning'
        return False, None, 'info'

    def missing_steps(self, steps_seen: dict[str, set[int]]) -> dict[str, list[list[int]]]:
        """Return, per checked topic, the runs [first, last] of steps it lacks (stamps seen)."""
        if not steps_seen:
            return {}
        units = self.units
        by_topic = {topic: {units.step_of_ns(stamp - self.start_ns) for stamp in stamps}
                    for topic, stamps in steps_seen.items()}
        last = units.steps if not self.waiting_final else max(
            (max(steps) for steps in by_topic.values() if steps), default=-1)
        out = {}
        for topic, steps in by_topic.items():
            top = min(last, units.steps - 1) if topic.endswith('/cmd_vel') else last
            gone = sorted(set(range(top + 1)) - steps)
            if gone:
                runs: list[list[int]] = []
                for k in gone:
                    if runs and runs[-1][1] == k - 1:
                        runs[-1][1] = k
                    else:
                        runs.append([k, k])
                out[topic] = runs
        return out
