"""
The tube frame: the smooth common motion a tracked team's filter works relative to.

docs/safety.md §6 ("The tube frame"). A quadrotor brakes and accelerates within its tilt,
so a reference that may stop at once (q' = u, u = 0 the fallback) leaves it τ|v| behind
at cruise, and braking from r within the tilt needs r ≤ aτ: ρ ≥ r²/a, and a tube that
moves faster than aτ (swarm3d: 2.17 m/s against 1.29 m/s in 3-D) cannot be flown. But
the tube's motion is known before the flight. Every member therefore splits its command
as u = f_k + ũ, with f_k the **frame velocity** of step k — the same for every member,
computed here from the tube's centres on the control grid — and the filter bounds only
the relative part |ũ| ≤ r (its rows are those of §6 in the frame moving at f, which is
a translation of the whole team over each step: distances are unchanged, the tube's
samples move by −s f_k). The fallback ũ = 0 moves the reference with the frame, and
the vehicle follows the frame's velocity because it is smooth: it is the centres'
grid velocity c_k' = (c_k+1 − c_k)/(t_k+1 − t_k), preceded by rest (the team starts at
rest) and averaged over a centred window of W steps (numpy's ``convolve``),
W the fewest that keep each jump J of c' within the frame's acceleration A:
W = ⌈J_max / (A h)⌉ (odd), widened while the frame's acceleration is still above A (a
window's total variation can exceed its largest jump). The frame's own acceleration
|f_k+1 − f_k| / h is then what
the tracker feeds forward (numerics/safety/lead_team.py ``lead_tick``); ``plan`` refuses a
tube whose frame accelerates faster than A (numerics/safety/fit.py).

Plan units throughout (lengths / length_scale, times / time_scale).
"""

from __future__ import annotations

from dataclasses import replace
import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from team_control.numerics.safety.filter import TubeStep
    from team_control.numerics.tube.ellipsoid import Tube


def frame_velocities(t: np.ndarray, centres: np.ndarray, acceleration: float) -> np.ndarray:
    """
    Return the frame velocities f_k (steps + 1, n) of a grid ``t`` (steps + 1,) and centres.

    ``centres`` (steps + 1, n) the tube's centres at ``t``; ``acceleration`` A [plan units
    per unit plan time²] the largest the frame should have (≤ 0 or inf: no frame, zeros).
    Row k < steps is step k's; the last row repeats step steps − 1's (the feed-forward of
    the last step is zero). Deterministic: the same floats in ``simulate`` and in every
    controller (they have the same grid and centres).

    Parameters
    ----------
    t : ndarray, shape (steps + 1,)
        The control grid [plan time].
    centres : ndarray, shape (steps + 1, n)
        The tube's centres c_k at ``t`` [plan units].
    acceleration : float
        A, the frame's largest acceleration [plan units per unit plan time²]; ≤ 0 or inf:
        no frame.

    Returns
    -------
    ndarray, shape (steps + 1, n)
        f_k [plan units per unit plan time]: the centred W-step mean of the grid velocity
        c_k', from rest; all zeros with no frame or fewer than one step.

    """
    t = np.asarray(t, dtype=float)
    c = np.asarray(centres, dtype=float)
    n = c.shape[1]
    steps = len(t) - 1
    if not (0.0 < acceleration < math.inf) or steps < 1:
        return np.zeros((steps + 1, n))
    raw = np.diff(c, axis=0) / np.diff(t)[:, None]
    h = float(t[-1] - t[0]) / steps
    jumps = np.linalg.norm(np.diff(np.concatenate([np.zeros((1, n)), raw]), axis=0), axis=1)
    width = max(int(math.ceil(float(jumps.max()) / (acceleration * h))), 1)
    for _ in range(8):
        width += 1 - width % 2                  # odd: centred on its step
        out: np.ndarray = np.concatenate([_box(raw, width), raw[-1:] * 0.0])
        out[-1] = out[-2]
        # the window's total variation can exceed its largest jump: widen until within A
        found = frame_acceleration(t, out)
        if found <= acceleration:
            break
        width = int(math.ceil(width * found / acceleration)) + 1
    return out


def _box(raw: np.ndarray, width: int) -> np.ndarray:
    """
    Return the centred mean of ``raw`` (S, n) over ``width`` (odd) rows, from rest.

    Rows before the first are 0 (the team starts at rest), rows after the last repeat it;
    numpy's ``convolve`` per axis (the controllers import no scipy).
    """
    half = width // 2
    padded = np.concatenate([np.zeros((half, raw.shape[1])), raw,
                             np.repeat(raw[-1:], half, axis=0)])
    kernel = np.full(width, 1.0 / width)
    return np.stack([np.convolve(padded[:, j], kernel, mode='valid')
                     for j in range(raw.shape[1])], axis=1)


def grid_frame(tube: Tube, t: np.ndarray, acceleration: float) -> np.ndarray:
    """
    Return :func:`frame_velocities` of ``tube``'s centres on the grid ``t``.

    Parameters
    ----------
    tube : Tube
        The tube; its centres q(t) are evaluated at ``t``.
    t : ndarray, shape (steps + 1,)
        The control grid [plan time].
    acceleration : float
        A [plan units per unit plan time²] (≤ 0 or inf: no frame, zeros).

    Returns
    -------
    ndarray, shape (steps + 1, n)
        f_k [plan units per unit plan time], as :func:`frame_velocities`.

    """
    t = np.asarray(t, dtype=float)
    return frame_velocities(t, tube.evaluate(t)[0], acceleration)


def frame_acceleration(t: np.ndarray, f: np.ndarray) -> float:
    """
    Return max_k |f_k+1 − f_k| / (t_k+1 − t_k) [plan units per unit plan time²].

    Parameters
    ----------
    t : ndarray, shape (steps + 1,)
        The control grid [plan time]; only its first len(f) entries are used.
    f : ndarray, shape (K, n), K ≤ steps + 1
        Frame velocities [plan units per unit plan time] at ``t[:K]``.

    Returns
    -------
    float
        The largest acceleration between consecutive rows [plan units per unit plan
        time²]; 0 with fewer than two rows.

    """
    t = np.asarray(t, dtype=float)
    if len(f) < 2:
        return 0.0
    return float(np.max(np.linalg.norm(np.diff(f, axis=0), axis=1) / np.diff(t)[:len(f) - 1]))


def shifted(tube: TubeStep | None, f: np.ndarray, h: float) -> TubeStep | None:
    """
    Return step samples seen from the frame moving at ``f`` (n,): each centre minus s f.

    The filter holds |W_e (p + s_e ũ − c_e)|² ≤ 1 at its offsets s_e (h/2, h, the knots
    inside the step; ``TubeStep.samples``); with c_e − s_e f that is p + s_e (f + ũ) in
    the tube itself, for the command u = f + ũ.

    Parameters
    ----------
    tube : TubeStep or None
        The step's samples: ``centers`` (2, n) at s = h/2, h and ``knot_centers`` (k, n)
        at ``knot_offsets`` (k,) [plan units, plan time]; None: no tube.
    f : ndarray, shape (n,)
        The frame velocity of the step [plan units per unit plan time].
    h : float
        The step [plan time].

    Returns
    -------
    TubeStep or None
        A copy with every centre c_e − s_e f (``whiten`` unchanged); ``tube`` itself when
        it is None or f = 0.

    """
    if tube is None or not np.any(f):
        return tube
    f = np.asarray(f, dtype=float)
    centres = tube.centers - np.array([0.5 * h, h])[:, None] * f[None, :]
    knots = (None if tube.knot_offsets is None or tube.knot_centers is None
             else tube.knot_centers - tube.knot_offsets[:, None] * f[None, :])
    fresh: TubeStep = replace(tube, centers=centres, knot_centers=knots)
    fresh.__dict__.pop('_cached_floats', None)
    return fresh


class FramedTube:
    """
    A tube seen from the frame: centre c(t) − F(t), F' = f_k on step k, F(t0) = c(t0).

    What the reach check of a tracked team holds the relative speed limit to
    (numerics/safety/fit.py): the tube's boundary moving inward relative to the frame.
    Its rates are finite differences (no ``controls``), like ``ShrunkTube``'s.
    """

    def __init__(self, tube: Tube, t: np.ndarray, f: np.ndarray) -> None:
        """Wrap ``tube`` with the frame ``f`` (steps + 1, n) of grid ``t``."""
        self.tube = tube
        self.dimension = tube.dimension
        self.t0 = tube.t0
        self.theta = tube.theta
        self.breakpoints = tube.breakpoints
        self.t = np.asarray(t, dtype=float)
        self.f = np.asarray(f, dtype=float)
        origin = tube.evaluate(self.t[:1])[0][0]
        steps = np.diff(self.t)[:, None] * self.f[:-1]
        self.F = np.concatenate([origin[None], origin + np.cumsum(steps, axis=0)])

    def position(self, t: np.ndarray) -> np.ndarray:
        """Return F(t) (T, n): piecewise linear, F' = f_k on [t_k, t_k+1]."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.t, t, side='right') - 1, 0, len(self.t) - 2)
        out: np.ndarray = self.F[k] + (t - self.t[k])[:, None] * self.f[k]
        return out

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre c(t) − F(t) (T, n) and shape Q(t) (T, n, n)."""
        q, Q = self.tube.evaluate(t)
        return q - self.position(np.atleast_1d(t)), Q
