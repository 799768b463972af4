"""
The tube frame of a tracked team (numerics/safety/tube_frame.py, docs/safety.md §6).

- a translating tube's frame ramps up from rest within A and is then its velocity; a
  jump of the centre's velocity (a waypoint knot) is spread linearly over the window,
  within A, and the frame's position stays within (|c'(t0)| + J) w / 8 of the centre
  (the box's own bound for each jump, the start from rest one of them: w the window's
  length);
- the shifted samples hold p + s (f + ũ) in the tube itself, for every offset;
- ``lead_tick`` in the frame: a zero frame is bit for bit the tick without one; with a
  frame the filter's command keeps containment of the absolute motion (planted: the
  samples left unshifted let the member out), |u − f| ≤ r and |u| ≤ top (eq 12), and
  the tracker feeds the frame's acceleration forward.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from team_control.numerics.safety import lead_team
from team_control.numerics.safety.filter import SafetyFilter, TubeStep
from team_control.numerics.safety.lead_team import lead_tick, LeadTeam
from team_control.numerics.safety.tube_frame import (frame_acceleration, frame_velocities,
                                                     FramedTube, shifted)
from team_control.numerics.safety.vehicle_bound import MemberBound
from team_control.numerics.tube.ellipsoid import WaypointTube
from team_control.scenario import Knot


def test_a_translating_tube_frame_ramps_from_rest_within_a_then_is_its_velocity():
    """c(t) = c0 + v t: f_0 ≈ v/2 (a centred window from rest), |f'| ≤ A, f = v after."""
    h, v, A = 0.01, np.array([1.2, -0.5]), 4.0
    t = np.arange(301) * h
    f = frame_velocities(t, np.array([0.3, 0.1]) + t[:, None] * v, A)
    speed = float(np.linalg.norm(v))
    width = math.ceil(speed / (A * h))
    width += 1 - width % 2
    assert frame_acceleration(t, f) <= A
    assert np.allclose(f[0], v * (width // 2 + 1) / width)
    assert np.allclose(f[width:], v, atol=1e-12)


def test_a_knot_jump_is_spread_over_the_window_and_the_frame_stays_near_the_centre():
    """A waypoint tube whose velocity jumps by J at a knot: f ramps within A, |F − c| ≤ J w/8."""
    I2 = np.eye(2) * 0.25
    tube = WaypointTube((Knot(0.0, np.zeros(2), I2), Knot(1.0, np.array([1.0, 0.0]), I2),
                         Knot(2.0, np.array([1.0, 2.0]), I2)), 0.0, 2.0)
    h, A = 0.005, 10.0
    t = np.arange(401) * h
    f = frame_velocities(t, tube.evaluate(t)[0], A)
    J = math.hypot(1.0, 2.0)                      # (1, 0) → (0, 2)
    assert frame_acceleration(t, f) <= A
    k = int(round(1.0 / h))
    width = math.ceil(J / (A * h))
    width += 1 - width % 2
    assert np.allclose(f[k - width // 2 - 1], [1.0, 0.0]) and np.allclose(
        f[k + width // 2 + 1], [0.0, 2.0])
    framed = FramedTube(tube, t, f)
    offset = np.linalg.norm(framed.evaluate(t)[0], axis=1)
    # the start from rest (a jump of |c'(t0)| = 1 seen from before t0) leaves the frame
    # behind by 1·w/8 for good; the knot adds at most J w/8 about it
    w = width * h
    # on the grid, h Σ_k (m − k)/W over the first m = (W − 1)/2 steps = h (W² − 1)/(8 W)
    assert offset[t < 0.8].max() == pytest.approx(h * (width ** 2 - 1) / (8 * width), rel=1e-9)
    assert offset.max() <= (1.0 + J) * w / 8.0 + 1e-9
    assert offset[-1] == pytest.approx(abs(1.0 - J) * w / 8.0, abs=(1.0 + J) * w / 8.0)


def test_shifted_samples_hold_the_absolute_motion():
    """|W (p + s ũ − (c − s f))| = |W (p + s (f + ũ) − c)| at every offset of the step."""
    rng = np.random.default_rng(4)
    W = np.stack([np.eye(3) * 2.0, np.diag([1.0, 3.0, 2.0])])
    step = TubeStep(rng.normal(size=(2, 3)), W, np.array([0.004]), rng.normal(size=(1, 3)),
                    np.eye(3)[None] * 1.5)
    f, p, u, h = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), 0.01
    moved = shifted(step, f, h)
    s, c, Ws = step.samples(h)
    s2, c2, W2 = moved.samples(h)
    assert np.array_equal(s, s2) and np.array_equal(Ws, W2)
    for e in range(len(s)):
        relative = Ws[e] @ (p + s[e] * u - c2[e])
        absolute = Ws[e] @ (p + s[e] * (f + u) - c[e])
        assert np.allclose(relative, absolute, rtol=0, atol=1e-12)


def frame_team(frame: float, speed: float = 2.0, top: float = 5.0) -> LeadTeam:
    """Return two untracked members' constants, flying in a frame of acceleration ``frame``."""
    b = MemberBound(tau=0.0, speed=speed, disturbance=0.0, pose_age=0.0, latency=0.0,
                    hold_time=0.1, lag=0.0, frame=frame, top=top)
    return LeadTeam.of((b, b), 0.05, 0.1)


class Constant:
    """An LQ stand-in that always asks for the same command."""

    def __init__(self, u: np.ndarray) -> None:
        self.u = u

    def command(self, k: int, P: np.ndarray) -> np.ndarray:
        return self.u.copy()


CIRCLE = TubeStep(np.zeros((2, 2)), np.stack([np.eye(2), np.eye(2)]))
"""A still unit circle: the member at (0.9, 0) may move right by at most 0.1 in h = 0.1."""


def tick(lead: LeadTeam, f: np.ndarray | None, u_lq: np.ndarray):
    """Return member 0's tick at (0.9, 0) (the other far away) with the frame ``f``."""
    X = np.array([[0.9, 0.0], [-5.0, 5.0]])
    safety = SafetyFilter(0, lead.settings(0.05, 1.0, 'none'))
    return lead_tick(lead, 0, Constant(u_lq), safety, 0, X, np.zeros((2, 2)), CIRCLE, None, f,
                     f)


@pytest.mark.parametrize('planted', [False, True])
def test_in_the_frame_the_filter_keeps_the_absolute_motion_inside(planted, monkeypatch):
    """
    With f = (1, 0) and the LQ asking for u = (1.5, 0), the filter holds u_x ≤ 1.

    Planted: the samples left unshifted hold 0.9 + h ũ_x ≤ 1 instead, and the member
    (u = f + ũ) leaves the circle.
    """
    if planted:
        monkeypatch.setattr(lead_team, 'shifted', lambda tube, f, h: tube)
    lead = frame_team(1.0)
    out = tick(lead, np.array([1.0, 0.0]), np.array([1.5, 0.0]))
    level = max(float(np.sum((np.array([0.9, 0.0]) + s * out.u) ** 2)) for s in (0.05, 0.1))
    if planted:
        assert level > 1.0 + 1e-3, level
    else:
        assert level <= 1.0 + 1e-9, level
        assert np.linalg.norm(out.u - np.array([1.0, 0.0])) <= 2.0 + 1e-12   # |ũ| ≤ r


def test_a_zero_frame_is_the_tick_without_one_and_eq_12_holds_in_a_fast_frame():
    """A zero frame gives the same floats as no frame; in a frame at 4.5, |u| ≤ 5 (eq 12)."""
    lead = frame_team(1.0)
    u_lq = np.array([-0.3, 0.2])
    a, b = tick(lead, None, u_lq), tick(lead, np.zeros(2), u_lq)
    assert np.array_equal(a.u, b.u) and np.array_equal(a.command, b.command)
    fast = tick(lead, np.array([0.0, 4.5]), np.array([0.0, 6.5]))
    assert np.linalg.norm(fast.u) <= 5.0 + 1e-12
    assert np.linalg.norm(fast.u) == pytest.approx(5.0)      # scaled onto |u| = top


def test_the_tracker_feeds_the_frames_acceleration_forward():
    """Tracked: command = u + k (q − p) + τ (f_k+1 − f_k)/h, p = x + τ (v − f_k)."""
    b = MemberBound(tau=0.2, speed=1.0, disturbance=0.0, pose_age=0.0, latency=0.0,
                    hold_time=0.1, lag=0.05, measured=True, stray=0.02, gain=5.0, ball=10.0,
                    frame=1.0, top=5.0)
    lead = LeadTeam.of((b, b), 0.05, 0.1)
    X = np.array([[0.0, 0.0], [-5.0, 5.0]])
    V = np.array([[0.8, 0.1], [0.0, 0.0]])
    f, ahead, q = np.array([0.7, 0.0]), np.array([0.75, 0.02]), np.array([0.05, 0.0])
    out = lead_tick(lead, 0, Constant(np.array([0.9, 0.0])), None, 0, X, V, None, q, f, ahead)
    p = X[0] + 0.2 * (V[0] - f)
    pull = 5.0 * (q - p)
    assert np.allclose(out.command, out.u + pull + 0.2 * (ahead - f) / 0.1)
    assert np.allclose(out.u, [0.9, 0.0])                     # inside the ball: unscaled
    assert np.allclose(out.reference, q + 0.1 * out.u)
