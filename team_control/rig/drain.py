"""
How long the recorder keeps writing after it was told to stop: the drain rule without ROS.

Keep writing until nothing has arrived for DRAIN_IDLE seconds, for at most DRAIN_MAX; but
while a latched topic with a publisher has not delivered its message (the bag would lack
the plan it was flown with), up to DRAIN_LATCHED, saying so once after DRAIN_IDLE; a
latched topic still missing then is named in a warning.
"""

from __future__ import annotations

from collections.abc import Callable
import time

DRAIN_IDLE = 0.2
"""When stopping, keep writing until nothing has arrived for this long (seconds) ..."""

DRAIN_MAX = 2.0
"""... but for no longer than this (seconds) ..."""

DRAIN_LATCHED = 5.0
"""... unless a latched topic with a publisher has not delivered yet: then up to this."""


class Drain:
    """One drain from now on ``clock`` (seconds; see the module docstring)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        """Start draining now."""
        self.clock = clock
        self.start = clock()
        self.said = False

    def check(self, missing: list[str], last_write: float) -> tuple[bool, str | None, str]:
        """
        Return (keep draining, a line to log or None, its level) now.

        ``missing``: the latched topics with a publisher and no message yet; ``last_write``:
        when the last message was written (``clock``).
        """
        now = self.clock()
        waited = now - self.start
        if (missing and waited < DRAIN_LATCHED) or (
                now - last_write < DRAIN_IDLE and waited < DRAIN_MAX):
            if missing and not self.said and waited >= DRAIN_IDLE:
                self.said = True
                return True, f'waiting for the latched {", ".join(missing)}', 'info'
            return True, None, 'info'
        if missing:
            return False, (f'closing without {", ".join(missing)}: not delivered within '
                           f'{DRAIN_LATCHED:g} s'), 'warning'
        return False, None, 'info'
