"""
The tube: the moving virtual ellipsoid E(q(t), Q(t)) of paper eqs 1–4.

A tube is anything that gives q(t), Q(t) and the ellipsoid's own controls v(t), V(t)
(paper eqs 2–3: q' = A q + C v, Q' = T Q + Q Tᵀ + B V Bᵀ) at arbitrary plan times.
``breakpoints`` lists the times inside (t0, θ) where the tube is not smooth, so that
quadrature can split there (Gauss–Legendre is only exact to rounding on smooth pieces).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from team_control.scenario import Knot


class Tube(Protocol):
    """The interface every tube implements (plan units)."""

    dimension: int
    t0: float
    theta: float
    breakpoints: np.ndarray

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre q(t), shape (T, n), and shape matrix Q(t), shape (T, n, n)."""

    def controls(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the ellipsoid's controls v(t), shape (T, n), and V(t), shape (T, n, n)."""


class WaypointTube:
    """
    ``mode: waypoints``: q and Q linear in t between knots.

    With linear pieces the ellipsoid's controls (defaults A = 0, B = C = I, T = 0)
    are v = q', V = Q', piecewise constant; at a knot the right derivative is used.
    """

    def __init__(self, knots: tuple[Knot, ...] | list[Knot], t0: float, theta: float) -> None:
        """Build from knots whose times are increasing and cover [t0, θ]."""
        self.knot_t = np.array([k.t for k in knots], dtype=float)
        self.knot_q = np.array([k.center for k in knots], dtype=float)
        self.knot_Q = np.array([k.shape for k in knots], dtype=float)
        if self.knot_t[0] > t0 or self.knot_t[-1] < theta:
            raise ValueError('knots must cover the horizon [t0, theta]')
        self.dimension = self.knot_q.shape[1]
        self.t0 = float(t0)
        self.theta = float(theta)
        inner = (self.knot_t > t0) & (self.knot_t < theta)
        self.breakpoints = self.knot_t[inner]

    def _segment(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment index j (t in [t_j, t_j+1)) and the fraction along it."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if len(self.knot_t) == 1:
            return np.zeros(t.shape, dtype=int), np.zeros(t.shape)
        j = np.clip(np.searchsorted(self.knot_t, t, side='right') - 1, 0, len(self.knot_t) - 2)
        span = self.knot_t[j + 1] - self.knot_t[j]
        return j, (t - self.knot_t[j]) / span

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """q(t), Q(t) by linear interpolation between knots."""
        j, a = self._segment(t)
        if len(self.knot_t) == 1:
            return self.knot_q[j].copy(), self.knot_Q[j].copy()
        q = self.knot_q[j] + a[:, None] * (self.knot_q[j + 1] - self.knot_q[j])
        Q = self.knot_Q[j] + a[:, None, None] * (self.knot_Q[j + 1] - self.knot_Q[j])
        return q, Q

    def controls(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return v = q', V = Q' on the segment holding t (right derivative at a knot)."""
        j, _ = self._segment(t)
        if len(self.knot_t) == 1:
            return np.zeros_like(self.knot_q[j]), np.zeros_like(self.knot_Q[j])
        span = (self.knot_t[j + 1] - self.knot_t[j])
        v = (self.knot_q[j + 1] - self.knot_q[j]) / span[:, None]
        V = (self.knot_Q[j + 1] - self.knot_Q[j]) / span[:, None, None]
        return v, V


def knots_inside(starts: np.ndarray, mids: np.ndarray, ends: np.ndarray, knots: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (step (K,), index (K,)) of every knot strictly inside a step, sorted by step.

    Step k is (``starts[k]``, ``ends[k]``) with midpoint ``mids[k]`` (starts increasing);
    ``knots`` the tube's breakpoints (:attr:`Tube.breakpoints`). A knot on a step's start,
    end or midpoint is left out: it is sampled already. ``index`` is into ``knots``.

    Parameters
    ----------
    starts : array_like
        The steps' start times, increasing, shape (S,) [plan time].
    mids : array_like
        The steps' midpoints, shape (S,) [plan time].
    ends : array_like
        The steps' end times, shape (S,) [plan time].
    knots : array_like
        The tube's breakpoints, shape (B,) [plan time].

    Returns
    -------
    step : numpy.ndarray
        The step of each knot strictly inside one, int, shape (K,) (a knot counts once
        for each step it is strictly inside: twice only where a step's end overlaps the
        next start by rounding).
    index : numpy.ndarray
        Its index into ``knots``, int, shape (K,); sorted by step, then knot time.

    """
    starts, mids, ends = (np.asarray(a, dtype=float) for a in (starts, mids, ends))
    knots = np.asarray(knots, dtype=float)
    if not len(knots) or not len(starts):
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    last = np.searchsorted(starts, knots, side='right') - 1     # the last start ≤ knot
    steps, index = [], []
    for k in (last - 1, last):      # a step's end may overlap the next start by rounding
        ok = (k >= 0) & (k < len(starts))
        kk = np.where(ok, k, 0)
        ok &= (starts[kk] < knots) & (knots < ends[kk]) & (knots != mids[kk])
        steps.append(kk[ok])
        index.append(np.flatnonzero(ok))
    step, where = np.concatenate(steps), np.concatenate(index)
    order = np.lexsort((knots[where], step))
    return step[order], where[order]


def knot_rows(t: np.ndarray, tube: Tube) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray]:
    """
    Return the tube at every knot inside a step of grid ``t``: (step, time, q, Q).

    step (K,), time (K,) the knot times t_knot (:func:`knots_inside` of the tube's
    breakpoints), q (K, n), Q (K, n, n) the tube there. What /team/tube carries beside
    the grid and the midpoints, and
    :func:`~team_control.numerics.safety.filter.tube_steps` samples.

    Parameters
    ----------
    t : array_like
        The control grid, shape (steps + 1,) [plan time].
    tube : Tube
        q(t), Q(t) [plan units]; its ``breakpoints`` are the knots.

    Returns
    -------
    step : numpy.ndarray
        The step each knot lies strictly inside, int, shape (K,).
    time : numpy.ndarray
        The knot times, shape (K,) [plan time].
    q : numpy.ndarray
        The tube's centre there, shape (K, n) [plan units].
    Q : numpy.ndarray
        The tube's shape there, shape (K, n, n) [plan units²].

    """
    t = np.asarray(t, dtype=float)
    breaks = np.asarray(tube.breakpoints, dtype=float)
    step, index = knots_inside(t[:-1], 0.5 * (t[:-1] + t[1:]), t[1:], breaks)
    when = breaks[index]
    n = tube.dimension
    if not len(when):
        return step, when, np.zeros((0, n)), np.zeros((0, n, n))
    q, Q = tube.evaluate(when)
    return step, when, q, Q
