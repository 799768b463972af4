"""
Stalls: a member that stands still far from its target (a jam; docs/interface.md §3).

A member stalls on the interval between two samples (t_a, x_a), (t_b, x_b) of its path when

    |x_b − x_a| / (t_b − t_a) < STALL_SPEED · r_i      (it moves slower than 2 % of max_speed)
    |x_a − m_i| > STALL_DISTANCE · γ and |x_b − m_i| > STALL_DISTANCE · γ   (far from its target)

and ``stall_time`` is, per member, the longest run of consecutive stalled intervals, in plan
time. Without a speed limit (r_i = ∞) the share is of the member's fastest speed on the run
(offline) or so far (a controller). The same :class:`StallWatch` serves metrics.json (the
run's samples) and each controller's /diagnostics (its own positions, as they come), so
both say the same of the same path.
"""

from __future__ import annotations

import math

import numpy as np

STALL_SPEED = 0.02
"""Share of max_speed below which a member counts as standing still."""

STALL_DISTANCE = 2.0
"""Multiple of γ beyond which a member counts as far from its target."""


class StallWatch:
    """
    One member's stall, fed its path sample by sample (plan units, plan time).

    ``current`` the length of the stall going on (0: none), ``longest`` the longest so far.
    """

    def __init__(self, target: np.ndarray, max_speed: float, gamma: float) -> None:
        """Watch a member aiming at ``target`` (n,) with speed limit ``max_speed`` (may be inf)."""
        self.target = np.asarray(target, dtype=float)
        self.max_speed = float(max_speed)
        self.far = STALL_DISTANCE * float(gamma)
        self.current = 0.0
        self.longest = 0.0
        self.fastest = 0.0
        self._last: tuple[float, np.ndarray] | None = None

    def note(self, t: float, x: np.ndarray) -> None:
        """Take the member's position ``x`` (n,) at plan time ``t`` (after the last one)."""
        x = np.asarray(x, dtype=float)
        last, self._last = self._last, (float(t), x)
        if last is None or t <= last[0]:
            return
        speed = float(np.linalg.norm(x - last[1])) / (t - last[0])
        self.fastest = max(self.fastest, speed)
        limit = self.max_speed if math.isfinite(self.max_speed) else self.fastest
        far = (float(np.linalg.norm(last[1] - self.target)) > self.far
               and float(np.linalg.norm(x - self.target)) > self.far)
        if far and speed < STALL_SPEED * limit:
            self.current += t - last[0]
            self.longest = max(self.longest, self.current)
        else:
            self.current = 0.0


def stall_times(t: np.ndarray, x: np.ndarray, targets: np.ndarray, max_speeds: np.ndarray,
                gamma: float) -> np.ndarray:
    """
    Return every member's ``stall_time``: the longest stand-still far from its target.

    A stand-still is a run of samples over which |x_b − x_a| / (t_b − t_a) < STALL_SPEED · r_i
    (see the module docstring). Without a speed limit the share is of the member's fastest
    speed over the whole run (the run is known in full here).

    Parameters
    ----------
    t : ndarray, shape (T,)
        Sample times [plan time].
    x : ndarray, shape (T, m, n)
        The members' positions at them [plan units].
    targets : ndarray, shape (m, n)
        m_i [plan units].
    max_speeds : ndarray, shape (m,)
        r_i [plan units per unit plan time] (inf: no limit).
    gamma : float
        γ [plan units]: a member within STALL_DISTANCE · γ of its target is not stalled.

    Returns
    -------
    ndarray, shape (m,)
        The longest stall of each member [plan time].

    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    out = np.zeros(x.shape[1])
    for i in range(x.shape[1]):
        r = float(max_speeds[i])
        if not math.isfinite(r):
            steps = np.linalg.norm(np.diff(x[:, i], axis=0), axis=1) / np.diff(t)
            r = float(steps.max(initial=0.0))
        watch = StallWatch(targets[i], r, gamma)
        for k in range(len(t)):
            watch.note(float(t[k]), x[k, i])
        out[i] = watch.longest
    return out
