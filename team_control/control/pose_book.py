"""
The pose book: every member's positions (or velocities) by step, and the latest of each.

A lockstep controller commands step k from the positions stamped for step k, once every
member's is in (:meth:`PoseBook.complete`); a realtime one from the newest of every member
(:meth:`PoseBook.newest`), whose stamps say how old each is (:meth:`PoseBook.ages_s`).
"""

from __future__ import annotations

import numpy as np


class PoseBook:
    """
    Positions of the members (plan units): by step for the last few steps, and the latest.

    ``latest_stamps_ns`` holds the stamp (ROS time, ns) of each member's latest position,
    what its age is measured from.
    """

    def __init__(self, roster: tuple[str, ...], n: int, keep: int = 8) -> None:
        """Start empty for ``roster`` in R^n; keep the last ``keep`` steps."""
        self.roster = roster
        self.index = {name: i for i, name in enumerate(roster)}
        self.n = n
        self.keep = keep
        self.by_step: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.latest = np.zeros((len(roster), n))
        self.have_latest = np.zeros(len(roster), dtype=bool)
        self.latest_stamps_ns = np.zeros(len(roster), dtype=np.int64)

    def _slot(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m, n) and presence mask (m,) of ``step``, dropping steps too old."""
        slot = self.by_step.get(step)
        if slot is None:
            slot = self.by_step[step] = (np.zeros((len(self.roster), self.n)),
                                         np.zeros(len(self.roster), dtype=bool))
            if len(self.by_step) > self.keep:
                del self.by_step[min(self.by_step)]
        return slot

    def add(self, name: str, step: int | None, x: np.ndarray, stamp_ns: int) -> bool:
        """
        Store member ``name``'s position stamped ``stamp_ns`` (at ``step``, if not None).

        Returns False for a member not in the roster.
        """
        i = self.index.get(name)
        if i is None:
            return False
        if step is not None:
            positions, present = self._slot(step)
            positions[i], present[i] = x, True
        self.latest[i], self.have_latest[i], self.latest_stamps_ns[i] = x, True, stamp_ns
        return True

    def add_all(self, step: int | None, X: np.ndarray, stamp_ns: int) -> None:
        """Store every member's position (m, n) stamped ``stamp_ns`` (at ``step``)."""
        if step is not None:
            positions, present = self._slot(step)
            positions[:], present[:] = X, True
        self.latest[:], self.have_latest[:], self.latest_stamps_ns[:] = X, True, stamp_ns

    def complete(self, step: int) -> np.ndarray | None:
        """Return the stacked positions of ``step`` if every member's is in, else None."""
        slot = self.by_step.get(step)
        if slot is None or not slot[1].all():
            return None
        return slot[0].ravel()

    def newest(self) -> np.ndarray | None:
        """Return the stacked latest position of every member, or None while one is missing."""
        return self.latest.ravel() if self.have_latest.all() else None

    def ages_s(self, now_ns: int) -> np.ndarray:
        """Return how old each member's latest position is at ``now_ns`` [s] (≥ 0)."""
        return np.maximum(now_ns - self.latest_stamps_ns, 0) / 1e9
