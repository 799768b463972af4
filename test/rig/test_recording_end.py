"""
The recorder's end and missing-step rules (rig/recording_end.py) on a fake clock.

Units: 10 steps of 0.1 plan time at time_scale 2: a period of 200 ms, the final poses
stamped S + 2 s. The recording ends once every member's final pose is in and then every
controller's final status, or FINAL_STATUS_WAIT s after the final poses without them; at
close each per-step topic lacks the steps 0 … N (cmd_vel: 0 … N − 1) it holds no stamp of.
"""

from __future__ import annotations

from team_control.contract.units import Units
from team_control.rig.recording_end import FINAL_STATUS_WAIT, RecordingEnd

UNITS = Units(t0=0.0, dt=0.1, steps=10, time_scale=2.0, length_scale=1.0, altitude=1.0, n=2)
S = 5_000_000_000
"""The flight start (ns)."""
PERIOD = 200_000_000


class Clock:
    """A monotonic clock that moves when told (seconds)."""

    def __init__(self) -> None:
        """Start at 100 s."""
        self.t = 100.0

    def __call__(self) -> float:
        """Return the time."""
        return self.t


def end_of(stop_at_end: bool = True) -> tuple[RecordingEnd, Clock]:
    """Return the end rule of members a, b, c started at S, and its clock."""
    clock = Clock()
    end = RecordingEnd(UNITS, ('a', 'b', 'c'), stop_at_end, clock)
    end.start_ns = S
    return end, clock


FINAL = S + 10 * PERIOD


def test_the_end_comes_after_every_final_pose_and_then_every_final_status():
    """Final poses (within half a period of S + τ_N) of all, then the statuses: finished."""
    end, clock = end_of()
    assert end.poses(('a', 'b', 'c'), FINAL - PERIOD) is None      # step N − 1: not final
    assert end.poses(('a',), FINAL + PERIOD // 2) is None            # half a period off
    assert end.waiting_final == {'a', 'b', 'c'}
    assert end.poses(('a', 'b'), FINAL + PERIOD // 2 - 1) is None    # inside: a, b in
    assert end.waiting_final == {'c'}
    assert end.check() == (False, None, 'info') and end.final_poses_at is None
    assert end.poses(('c',), FINAL) == 'final poses of every member recorded'
    for member in ('a', 'b'):
        end.final_status(member)
        assert end.check()[0] is False
    clock.t += FINAL_STATUS_WAIT / 2
    end.final_status('c')
    assert end.check() == (True, 'final diagnostics of every controller recorded', 'info')
    assert end.check() == (True, None, 'info')       # said once


def test_without_the_statuses_the_end_comes_final_status_wait_after_the_final_poses():
    """A controller whose final status never comes: closed FINAL_STATUS_WAIT later, named."""
    end, clock = end_of()
    end.poses(('a', 'b', 'c'), FINAL)
    end.final_status('b')
    clock.t += FINAL_STATUS_WAIT
    assert end.check()[0] is False                  # not more than the wait yet
    clock.t += 1e-3
    finished, line, level = end.check()
    assert finished and level == 'warning' and line is not None
    assert 'of a, c within 2 s' in line


def test_without_stop_at_end_the_recording_never_ends_by_itself():
    """stop_at_end false: the final poses and statuses do not end it."""
    end, clock = end_of(stop_at_end=False)
    assert end.poses(('a', 'b', 'c'), FINAL) is None
    for member in 'abc':
        end.final_status(member)
    clock.t += 10 * FINAL_STATUS_WAIT
    assert end.check() == (False, None, 'info')


def test_missing_steps_are_runs_per_topic_up_to_n_and_cmd_vel_to_n_minus_1():
    """Steps without a stamp, as [first, last] runs; before the end, up to the last seen."""
    end, _ = end_of()
    stamps = {k: S + k * PERIOD for k in range(11)}
    seen = {'/team/poses': {stamps[k] for k in range(11) if k not in (3, 4, 7)},
            '/a/cmd_vel': {stamps[k] for k in range(10) if k != 0},
            '/b/cmd_vel': {stamps[k] for k in range(10)}}
    # before the final poses: up to the last step any topic holds (10)
    assert end.missing_steps(seen) == {'/team/poses': [[3, 4], [7, 7]], '/a/cmd_vel': [[0, 0]]}
    end.poses(('a', 'b', 'c'), FINAL)
    seen['/team/poses'].discard(stamps[10])
    assert end.missing_steps(seen) == {'/team/poses': [[3, 4], [7, 7], [10, 10]],
                                       '/a/cmd_vel': [[0, 0]]}
    assert end.missing_steps({}) == {}
