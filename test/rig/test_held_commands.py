"""
How a vehicle holds its commands (rig/held_commands.py), the realtime simulator's rule.

A command is flown from the step it first flies for at most hold_steps steps, then zero
until the next; an older command than the one held is dropped; a step whose command is
not in is a missed deadline (the held one, or zero, is flown).
"""

from __future__ import annotations

import numpy as np
from team_control.rig.held_commands import HeldCommands


def u(value: float) -> np.ndarray:
    """Return a command (2,) of ``value`` on both axes."""
    return np.full(2, value)


def test_a_command_flies_at_most_hold_steps_then_zero_until_the_next():
    """hold_steps 3: a member that stops answering flies its last command 3 steps, then 0."""
    held = HeldCommands(2, 2, hold_steps=3)
    assert not held.answered()
    held.take(0, u(1.0), 0)
    assert not held.answered()
    held.take(1, u(2.0), 0)
    assert held.answered()
    held.begin()
    flown = []
    for step in range(6):
        if step < 2:        # member 1 answers steps 0 and 1 only; member 0 every step
            held.take(1, u(2.0 + step), step)
        held.take(0, u(1.0), step)
        U, missed, zeroed = held.fly(step)
        flown.append((U[2], missed, zeroed))
    # member 1: its step-1 command flies at steps 1, 2, 3 (3 steps), zero at 4 and 5
    assert [v for v, *_ in flown] == [2.0, 3.0, 3.0, 3.0, 0.0, 0.0]
    assert [missed for _, missed, _ in flown] == [[], [], [1], [1], [1], [1]]
    assert [zeroed for *_, zeroed in flown] == [0, 0, 0, 0, 1, 1]


def test_an_overtaken_command_is_dropped_and_a_new_one_restarts_the_hold():
    """An older step's command after a newer one is refused; a new one flies afresh."""
    held = HeldCommands(1, 2, hold_steps=1)
    assert held.take(0, u(1.0), 5) and held.is_new(0, 6) and not held.is_new(0, 5)
    assert not held.take(0, u(9.0), 4)
    held.begin()
    assert np.array_equal(held.fly(5)[0], u(1.0))
    assert np.array_equal(held.fly(6)[0], u(0.0))       # hold 1: zero the next step
    assert held.take(0, u(7.0), 7)
    U, missed, zeroed = held.fly(7)
    assert np.array_equal(U, u(7.0)) and missed == [] and zeroed == 0
    held.reset()
    assert not held.answered()
