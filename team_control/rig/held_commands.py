"""
How a vehicle holds the commands it gets: the realtime simulator's rule, the rows' assumption.

Each member's newest command (by the step it answers) is flown from the control step it
first flies, for at most ``hold_steps`` steps (its ``command_timeout`` in whole control
periods, at least one); then zero velocity until the next command (the braking the safety
rows of docs/safety.md §6 assume). A command older than the one held (overtaken on the
way) is dropped. A step whose own command is not in is a missed deadline: the last
command is flown (or zero, once it has flown its hold).
"""

from __future__ import annotations

import numpy as np


class HeldCommands:
    """Each member's held command (u, steps flown, step it answers); None: none yet."""

    def __init__(self, m: int, n: int, hold_steps: int) -> None:
        """Hold nothing yet for ``m`` members in R^n; fly each at most ``hold_steps``."""
        self.n = n
        self.hold_steps = hold_steps
        self.held: list[tuple[np.ndarray, int, int] | None] = [None] * m

    def reset(self) -> None:
        """Forget every command (a moved start)."""
        self.held = [None] * len(self.held)

    def is_new(self, i: int, step: int) -> bool:
        """Return whether a command of member ``i`` for ``step`` is newer than its held one."""
        held = self.held[i]
        return held is None or held[2] < step

    def take(self, i: int, u: np.ndarray, step: int) -> bool:
        """Hold member ``i``'s command u for ``step``; False: older than the held one."""
        held = self.held[i]
        if held is not None and held[2] > step:
            return False    # an older command overtaken by a newer one
        self.held[i] = (u, 0, step)
        return True

    def answered(self, step: int = 0) -> bool:
        """Return whether every member has a command for ``step`` or later."""
        return all(held is not None and held[2] >= step for held in self.held)

    def begin(self) -> None:
        """Start the flight now: the commands held have flown no step yet."""
        self.held = [None if held is None else (held[0], 0, held[2]) for held in self.held]

    def fly(self, step: int) -> tuple[np.ndarray, list[int], int]:
        """
        Return (U (m n,), members that missed ``step``'s deadline, commands zeroed) of a step.

        Every member must hold a command (the ticks start once each answered step 0).
        """
        parts, missed, zeroed = [], [], 0
        for i, held in enumerate(self.held):
            assert held is not None
            u, flown, answers = held
            if answers < step:
                missed.append(i)
            if flown >= self.hold_steps:
                zeroed += 1
                parts.append(np.zeros(self.n))
            else:
                self.held[i] = (u, flown + 1, answers)
                parts.append(u)
        return np.concatenate(parts), missed, zeroed
