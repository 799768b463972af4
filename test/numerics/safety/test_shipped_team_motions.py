"""
The shipped scenarios fly as team motions (paper Definition 1: eqs 12–14 at every instant).

Each run is ``simulate_plan`` of the file as shipped, so the filter is the one every
controller runs. Separation is checked on the exact piecewise-linear paths, speed on
every step, containment at every grid time and step midpoint (the metrics.json grid).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from team_control.numerics.closed_loop import simulate_plan, simulate_team
from team_control.numerics.evaluation.metrics import closest_approach, containment, run_metrics
from team_control.numerics.plan import make_plan
from team_control.scenario_loader import load_scenario

CONFIG = Path(__file__).resolve().parents[3] / 'config'
PAPER = ('paper_fig1', 'paper_fig2', 'paper_fig3')


@pytest.fixture(scope='module')
def runs():
    """Plan and fly each paper scenario and the crowded swap once, with the filter."""
    out = {}
    for name in PAPER + ('crowded_swap',):
        plan = make_plan(load_scenario(CONFIG / f'{name}.yaml'))
        out[name] = (plan, simulate_plan(plan))
    return out


@pytest.mark.parametrize('name', PAPER)
def test_paper_scenarios_ship_with_the_filter_on(name):
    sc = load_scenario(CONFIG / f'{name}.yaml')
    assert sc.safety.declared and sc.safety.enabled
    assert np.all(np.isfinite(sc.max_speeds))


@pytest.mark.parametrize('name', PAPER)
def test_paper_scenario_keeps_gamma_on_the_continuous_paths(runs, name):
    plan, run = runs[name]
    distance, pair, t = closest_approach(run.trajectory)
    assert distance >= plan.scenario.min_separation, (pair, t)
    # ... where the unfiltered LQ does not (so the check can fail)
    lq = simulate_team(plan.gains, plan.scenario.starts, plan.scenario.names).trajectory
    assert closest_approach(lq)[0] < plan.scenario.min_separation


@pytest.mark.parametrize('name', PAPER)
def test_paper_scenario_stays_in_every_members_P_i(runs, name):
    plan, run = runs[name]
    speeds = np.linalg.norm(run.trajectory.u, axis=-1)
    assert np.all(speeds <= plan.scenario.max_speeds[None, :])
    lq = simulate_team(plan.gains, plan.scenario.starts, plan.scenario.names).trajectory
    assert np.linalg.norm(lq.u, axis=-1).max() > plan.scenario.max_speeds.max()


@pytest.mark.parametrize('name', PAPER)
def test_paper_scenario_is_contained_once_inside(runs, name):
    """Max containment ≤ 1 at grid times and midpoints, from the time each member is in."""
    plan, run = runs[name]
    times, levels = containment(run.trajectory, plan.tube)
    starts_inside = levels[0] <= 1.0
    metrics = run_metrics(run.trajectory, plan.tube, plan.scenario, plan.predicted_cost,
                          plan.method, filter_counts=run.filter_log.counts())
    for i, name_i in enumerate(plan.scenario.names):
        entry = metrics['tube_entry_time'][name_i]
        assert entry is not None
        if starts_inside[i]:
            assert entry == times[0]
            assert levels[:, i].max() <= 1.0
        else:
            # Figure 2: the member starts outside; the filter relaxes (14) until it is in
            assert levels[times >= entry, i].max() <= 1.0
            print(f'{name}: {name_i} starts at level {levels[0, i]:.3g}, inside from '
                  f't = {entry:.4g}')
    if starts_inside.all():
        assert metrics['containment_relaxed_steps'] == 0
    else:
        assert metrics['containment_relaxed_steps'] > 0
    assert metrics['qp_failures'] == 0


def test_figure2_members_enter_the_tube(runs):
    plan, run = runs['paper_fig2']
    metrics = run_metrics(run.trajectory, plan.tube, plan.scenario, plan.predicted_cost,
                          plan.method, filter_counts=run.filter_log.counts())
    late = {n: t for n, t in metrics['tube_entry_time'].items() if t > 0.0}
    assert late, 'paper_fig2 starts members outside the tube'
    assert all(t < 0.5 for t in late.values()), late


def test_soft_paper_run_stays_reproducible():
    """``filter: none`` flies the paper's soft problem: J = V, and (13) is broken as before."""
    plan = make_plan(load_scenario(CONFIG / 'paper_fig1_soft.yaml'))
    run = simulate_plan(plan)
    assert run.filter_log is None
    metrics = run_metrics(run.trajectory, plan.tube, plan.scenario, plan.predicted_cost,
                          plan.method)
    assert abs(metrics['cost_gap']) <= 1e-9 * abs(plan.predicted_cost)
    assert metrics['min_pairwise_distance'] == pytest.approx(1.75e-4, rel=0.05)
    assert metrics['safety_filter'] == 'none' and metrics['filter_active_steps'] == 0


def test_filter_cost_is_reported_against_V(runs):
    """The filter pays for safety: J above V(t0, X0), terminal error close to the LQ's."""
    plan, run = runs['paper_fig1']
    metrics = run_metrics(run.trajectory, plan.tube, plan.scenario, plan.predicted_cost,
                          plan.method, filter_counts=run.filter_log.counts())
    assert metrics['closed_loop_cost'] > plan.predicted_cost
    lq = simulate_team(plan.gains, plan.scenario.starts, plan.scenario.names).trajectory
    lq_error = np.linalg.norm(lq.x[-1] - plan.scenario.targets, axis=1)
    print(f"paper_fig1: J = {metrics['closed_loop_cost']:.6g}, V = {plan.predicted_cost:.6g}, "
          f"terminal error {np.round(metrics['terminal_error'], 4)} (LQ {np.round(lq_error, 4)})")
    assert max(metrics['terminal_error']) <= max(lq_error) + 0.02


def _swap(runs, rule):
    plan, _ = runs['crowded_swap']
    sc = dataclasses.replace(plan.scenario,
                             safety=dataclasses.replace(plan.scenario.safety, deadlock=rule))
    run = simulate_plan(dataclasses.replace(plan, scenario=sc))
    return plan, run, run_metrics(run.trajectory, plan.tube, sc, plan.predicted_cost,
                                  plan.method, filter_counts=run.filter_log.counts())


def test_crowded_swap_arrives_with_the_right_hand_rule(runs):
    """The filter's goal: terminal error within 0.05 of the unfiltered LQ's, containment held."""
    plan, run, metrics = _swap(runs, 'right_hand')
    lq = simulate_team(plan.gains, plan.scenario.starts, plan.scenario.names).trajectory
    lq_error = np.linalg.norm(lq.x[-1] - plan.scenario.targets, axis=1)
    error = np.array(metrics['terminal_error'])
    print(f'crowded_swap right_hand: terminal error max {error.max():.4f} mean {error.mean():.4f}'
          f' (LQ max {lq_error.max():.4f} mean {lq_error.mean():.4f}), '
          f"containment relaxed {metrics['containment_relaxed_steps']}")
    assert closest_approach(lq)[0] < plan.scenario.min_separation     # the LQ collides
    assert metrics['separation_ok'] and metrics['speed_ok']
    assert error.max() <= lq_error.max() + 0.05
    assert metrics['containment_relaxed_steps'] == 0 and metrics['contained_ok']


def test_crowded_swap_jams_without_a_deadlock_rule(runs):
    """The same filter without the rule keeps every constraint but does not arrive."""
    plan, _, with_rule = _swap(runs, 'right_hand')
    _, _, metrics = _swap(runs, 'none')
    error = np.array(metrics['terminal_error'])
    print(f'crowded_swap none: terminal error max {error.max():.4f} mean {error.mean():.4f}')
    assert metrics['separation_ok'] and metrics['speed_ok']
    assert error.max() > max(with_rule['terminal_error']) + 0.3
