"""
The simulator's settings (its node's fixed parameters, checked) and the hold they give.

The node reads them from its ROS parameters (ros/parameters.py, the table of
contract/node_parameters.py); the core (rig/simulator_core.py) only reads them.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

LATE_TICK = 1.5
"""Realtime: a tick more than this many control periods after the previous one is late
(rcl skips missed periods, so an absolute schedule would count every tick after one slip)."""

PUBLISHED_KEPT = 64
"""Steps whose publication instant is kept (the pose → command latency of their answers)."""


def hold_steps(mode: str, command_timeout: float, period: float) -> int:
    """
    Return the whole steps a command is flown at most: floor(T / h), at least one.

    Parameters
    ----------
    mode : str
        'lockstep' or 'realtime' (only realtime holds commands).
    command_timeout : float
        T [s of flight time], the vehicle's ``command_timeout``.
    period : float
        h [s of flight time], one control period.

    Returns
    -------
    int
        floor(T / h) (to rounding), at least 1.

    Raises
    ------
    ValueError
        In realtime, a T below one control period (or not a number).

    """
    if mode == 'realtime' and not command_timeout >= period * (1.0 - 1e-9):
        raise ValueError(f'parameter command_timeout must be at least one control period '
                         f'({period:g} s) in realtime, got {command_timeout!r}')
    return max(int(math.floor(command_timeout / period + 1e-9)), 1)


@dataclass(frozen=True)
class SimulatorSettings:
    """The ``kinematic_simulator`` parameters the core reads (seconds)."""

    mode: str = 'lockstep'
    hold_steps: int = 1
    """Realtime: the whole steps a command is flown at most (:func:`hold_steps`)."""
    start_time: float = 0.0
    """Lockstep: the flight start S on /clock [s]."""
    start_lead: float = 1.0
    """Realtime: S is this many seconds after the controllers are there."""

    @property
    def realtime(self) -> bool:
        """Return whether the flight runs on wall time."""
        return self.mode == 'realtime'
