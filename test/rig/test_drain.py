"""
The recorder's drain at close (rig/drain.py) on a fake clock, in milliseconds.

Stop DRAIN_IDLE after the last write, but never later than DRAIN_MAX; while a latched topic
with a publisher has not delivered, keep on up to DRAIN_LATCHED, say so once after
DRAIN_IDLE, and name it in a warning when closing without it.
"""

from __future__ import annotations

from team_control.rig.drain import Drain, DRAIN_IDLE, DRAIN_LATCHED, DRAIN_MAX


class Clock:
    """A clock that moves when told, in whole milliseconds; read in seconds."""

    def __init__(self) -> None:
        """Start at 0."""
        self.t_ms = 0

    def __call__(self) -> float:
        """Return the time [s]."""
        return self.t_ms / 1000

    @property
    def t(self) -> float:
        """Return the time [s]."""
        return self()

    def ms(self, ms: int) -> None:
        """Move on by ``ms`` milliseconds."""
        self.t_ms += ms


def test_drain_stops_idle_after_the_last_write():
    """Nothing arriving: stop DRAIN_IDLE after the last write, silently."""
    clock = Clock()
    rule = Drain(clock)
    last = rule.start
    clock.ms(round(DRAIN_IDLE * 1000) - 1)
    assert rule.check([], last) == (True, None, 'info')
    clock.ms(1)
    assert rule.check([], last) == (False, None, 'info')


def test_drain_never_runs_past_drain_max_while_messages_keep_coming():
    """Messages every 50 ms: stop at DRAIN_MAX all the same."""
    clock = Clock()
    rule = Drain(clock)
    while clock.t - rule.start < DRAIN_MAX - 0.001:
        clock.ms(50)
        going = rule.check([], clock.t - 0.001)[0]
        assert going == (clock.t - rule.start < DRAIN_MAX)
    clock.ms(50)
    assert rule.check([], clock.t)[0] is False


def test_drain_waits_for_a_latched_topic_up_to_drain_latched_and_says_so_once():
    """A latched topic with a publisher and no message: up to DRAIN_LATCHED, then a warning."""
    clock = Clock()
    rule = Drain(clock)
    last = rule.start
    lines = []
    while True:
        clock.ms(10)
        going, line, level = rule.check(['/team/tube'], last)
        if line is not None:
            lines.append((round(clock.t - rule.start, 3), level, line))
        if not going:
            break
    assert round(clock.t - rule.start, 3) == DRAIN_LATCHED
    assert lines == [(DRAIN_IDLE, 'info', 'waiting for the latched /team/tube'),
                     (DRAIN_LATCHED, 'warning', 'closing without /team/tube: not delivered '
                      'within 5 s')]
