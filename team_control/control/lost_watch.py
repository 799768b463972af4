"""
The lost-member watch (realtime): a member whose newest pose is too old is lost.

Member j is lost at ROS time t when its newest pose is older than ``lost_timeout``
(t − stamp_j > lost_timeout), or when it has sent none and the flight started more than
``lost_timeout`` ago. Its own controller then commands zero velocity; the others keep γ
from its last known position inflated by r_j times its age (the ages the filter gets grow).
"""

from __future__ import annotations

import numpy as np

from team_control.control.pose_book import PoseBook


class LostWatch:
    """Which members of one plan are lost, looked at once per control period."""

    def __init__(self, m: int, lost_timeout_s: float, period_ns: int) -> None:
        """Watch ``m`` members against ``lost_timeout_s`` [s], every ``period_ns``."""
        self.lost = np.zeros(m, dtype=bool)
        self.timeout_s = float(lost_timeout_s)
        self.period_ns = int(period_ns)
        self.checked_ns = -(1 << 62)

    def due(self, now_ns: int) -> bool:
        """Return whether a control period has passed since the last look (and note it)."""
        if now_ns - self.checked_ns < self.period_ns:
            return False
        self.checked_ns = now_ns
        return True

    def update(self, book: PoseBook, now_ns: int, start_ns: int
               ) -> list[tuple[int, bool, float]]:
        """
        Mark the lost members at ``now_ns``; return the changes (member, lost now, age [s]).

        ``start_ns`` is the flight's start S: a member with no pose yet is lost
        ``lost_timeout`` after it.
        """
        ages = book.ages_s(now_ns)
        lost = book.have_latest & (ages > self.timeout_s)
        lost |= ~book.have_latest & (now_ns - start_ns > self.timeout_s * 1e9)
        changes = [(int(i), bool(lost[i]), float(ages[i]))
                   for i in np.flatnonzero(lost != self.lost)]
        self.lost = lost
        return changes
