"""stall_time (docs/interface.md §3): the longest stand-still, far off."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support.scenario_files import scenario_copy
from team_control.numerics.closed_loop import simulate_plan
from team_control.numerics.evaluation.metrics import run_metrics
from team_control.numerics.evaluation.stall import (STALL_DISTANCE, STALL_SPEED, stall_times,
                                                    StallWatch)
from team_control.numerics.plan import make_plan
from team_control.scenario_loader import load_scenario

GAMMA = 0.1
R = 2.0


def path(speeds: list[float], h: float = 0.01,
         start: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Return (t, x) of a 2-D member moving along x towards the target 0 at ``speeds``."""
    t = h * np.arange(len(speeds) + 1)
    x = start - np.concatenate([[0.0], np.cumsum(np.array(speeds) * h)])
    return t, np.stack([x, np.zeros_like(x)], axis=1)[:, None, :]


def test_a_stand_still_far_from_the_target_is_its_length():
    """30 steps at 1 % of r (slower than 2 %), between 20 steps at full speed: 0.30."""
    speeds = [R] * 20 + [0.01 * R] * 30 + [R] * 10
    t, x = path(speeds)
    assert stall_times(t, x, np.zeros((1, 2)), np.array([R]), GAMMA)[0] == pytest.approx(0.30)


def test_slow_but_not_slow_enough_is_no_stall():
    """3 % of r is moving (the threshold is 2 %)."""
    t, x = path([R] * 10 + [0.03 * R] * 40)
    assert STALL_SPEED == 0.02
    assert stall_times(t, x, np.zeros((1, 2)), np.array([R]), GAMMA)[0] == 0.0


def test_still_near_the_target_is_arrival_not_a_stall():
    """Standing within 2γ of the target (it arrived) does not count; just beyond does."""
    near = STALL_DISTANCE * GAMMA * 0.99
    t, x = path([0.0] * 20, start=near)
    assert stall_times(t, x, np.zeros((1, 2)), np.array([R]), GAMMA)[0] == 0.0
    t, x = path([0.0] * 20, start=STALL_DISTANCE * GAMMA * 1.01)
    assert stall_times(t, x, np.zeros((1, 2)), np.array([R]), GAMMA)[0] == pytest.approx(0.20)


def test_the_longest_run_counts_and_the_stream_says_the_same():
    """Two stalls of 10 and 25 steps: 0.25; a StallWatch fed sample by sample agrees."""
    speeds = [0.0] * 10 + [R] * 5 + [0.0] * 25 + [R] * 5
    t, x = path(speeds, start=3.0)
    got = stall_times(t, x, np.zeros((1, 2)), np.array([R]), GAMMA)[0]
    assert got == pytest.approx(0.25)
    watch = StallWatch(np.zeros(2), R, GAMMA)
    for k in range(len(t)):
        watch.note(float(t[k]), x[k, 0])
    assert watch.longest == got and watch.current == 0.0


def test_without_a_speed_limit_the_share_is_of_the_fastest_speed():
    """Without a speed limit (r = ∞): 2 % of the member's fastest speed on the run (R)."""
    t, x = path([R] * 10 + [0.01 * R] * 20)
    got = stall_times(t, x, np.zeros((1, 2)), np.array([np.inf]), GAMMA)[0]
    assert got == pytest.approx(0.20)


def test_metrics_have_a_stall_time_per_member(tmp_path):
    """metrics.json of a run: stall_time, one per member, the numerics' value."""
    sc = load_scenario(scenario_copy(tmp_path, 'paper_fig1.yaml', steps=200))   # max_speed 3
    plan = make_plan(sc)
    run = simulate_plan(plan)
    metrics = run_metrics(run.trajectory, plan.tube, sc, plan.predicted_cost, plan.method)
    assert len(metrics['stall_time']) == sc.m
    expected = stall_times(run.trajectory.t, run.trajectory.x, sc.targets, sc.max_speeds,
                           float(sc.min_separation))
    assert metrics['stall_time'] == expected.tolist()
    # a member frozen in place from the start (the LQ's path replaced): the whole horizon
    frozen = dataclasses.replace(run.trajectory, x=np.repeat(run.trajectory.x[:1],
                                                             len(run.trajectory.t), axis=0))
    stalled = run_metrics(frozen, plan.tube, sc, plan.predicted_cost, plan.method)
    far = np.linalg.norm(sc.starts - sc.targets, axis=1) > STALL_DISTANCE * sc.min_separation
    assert np.allclose(np.array(stalled['stall_time'])[far], sc.horizon.theta - sc.horizon.t0)
