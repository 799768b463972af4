"""
What a flight's messages do to positions and commands: plan units → SI → plan units.

A pose carries x · length_scale metres and a command u · (length_scale / time_scale)
m/s (docs/interface.md §4); the receiver divides back. In floating point neither round
trip is the identity: x · 10 / 10 differs from x in the last bit for about one value in
ten, and the safety filter is not smooth (an active set), so a last-bit difference in a
position can become a 1e-9 difference in a command, which a BLAS kernel can move either
way. These functions are the only place the conversions are written: the nodes use them
(contract/units.py) and so does the offline closed loop (numerics/closed_loop.py, through
:class:`Wire`). Lockstep ``fly`` and ``simulate`` are then the same arithmetic, operation
for operation, and their trajectories are bit-identical on any CPU and BLAS kernel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def to_metres(x: np.ndarray, length_scale: float) -> np.ndarray:
    """
    Return positions x [plan units] in metres: length_scale · x (any shape).

    Parameters
    ----------
    x : array_like
        Positions [plan units], any shape.
    length_scale : float
        [m per plan unit].

    Returns
    -------
    numpy.ndarray
        length_scale · x [m], float, the shape of ``x``.

    """
    return length_scale * np.asarray(x, dtype=float)


def from_metres(metres: np.ndarray, length_scale: float) -> np.ndarray:
    """
    Return positions in metres as plan units: metres / length_scale (any shape).

    Parameters
    ----------
    metres : array_like
        Positions [m], any shape.
    length_scale : float
        [m per plan unit].

    Returns
    -------
    numpy.ndarray
        metres / length_scale [plan units], float, the shape of ``metres``.

    """
    return np.asarray(metres, dtype=float) / length_scale


def to_speed(u: np.ndarray, length_scale: float, time_scale: float) -> np.ndarray:
    """
    Return controls u [plan units per unit plan time] in m/s: u · (L / T).

    Parameters
    ----------
    u : array_like
        Controls [plan units / plan time], any shape.
    length_scale : float
        L [m per plan unit].
    time_scale : float
        T [s of flight per unit of plan time].

    Returns
    -------
    numpy.ndarray
        u · (L / T) [m/s], float, the shape of ``u``.

    """
    return np.asarray(u, dtype=float) * (length_scale / time_scale)


def from_speed(v: np.ndarray, length_scale: float, time_scale: float) -> np.ndarray:
    """
    Return velocities v [m/s] as plan controls: v · (T / L).

    Parameters
    ----------
    v : array_like
        Velocities [m/s], any shape.
    length_scale : float
        L [m per plan unit].
    time_scale : float
        T [s of flight per unit of plan time].

    Returns
    -------
    numpy.ndarray
        v · (T / L) [plan units / plan time], float, the shape of ``v``.

    """
    return np.asarray(v, dtype=float) * (time_scale / length_scale)


@dataclass(frozen=True)
class Wire:
    """The round trips of one flight's scales: what a receiver gets of what was sent."""

    length_scale: float
    """[m per plan unit]"""
    time_scale: float
    """[s of flight per unit of plan time]"""

    def seen(self, x: np.ndarray) -> np.ndarray:
        """Return positions x [plan units] as a controller reads them back from a pose."""
        return from_metres(to_metres(x, self.length_scale), self.length_scale)

    def applied(self, u: np.ndarray) -> np.ndarray:
        """Return controls u [plan units] as the simulator reads them back from cmd_vel."""
        return from_speed(to_speed(u, self.length_scale, self.time_scale),
                          self.length_scale, self.time_scale)
