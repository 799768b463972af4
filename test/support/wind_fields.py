"""Wind fields w(x, t) for the tests, named by entry point (``wind_fields:constant``)."""

from __future__ import annotations

import numpy as np

CONSTANT = 0.3
"""The x component of :func:`constant` (plan units per unit plan time)."""
PULL = 0.8
"""The rate c of :func:`pull`: w(x, t) = −c x."""
not_a_function = 42


def constant(x, t):
    """Return a uniform, steady wind [CONSTANT, 0(, 0)]."""
    out = np.zeros(len(x))
    out[0] = CONSTANT
    return out


def pull(x, t):
    """Return a wind that pulls every member towards the origin, w = −PULL x."""
    return -PULL * np.asarray(x, dtype=float)


def broken(x, t):
    """Return the wrong number of components."""
    return [1.0]


HEAD = -0.4
"""Each component of :func:`headwind`: against the Figure-1 team's way to its targets."""


def headwind(x, t):
    """Return a uniform, steady wind [HEAD, HEAD(, 0)] against the team's motion."""
    out = np.zeros(len(x))
    out[:2] = HEAD
    return out
