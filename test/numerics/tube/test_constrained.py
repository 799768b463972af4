"""
Mode constrained: hard constraints, Case 2 obstacles, reports and failures.

Every constraint is checked on the returned tube densely on the flight grid (every
grid point and 4 points inside every step) by code of this file that does not use the
NLP's constraint functions: rates by differencing the tube's own ``evaluate``, the
distance from a point to an ellipsoid as the root of the secular equation (scipy's
brentq, to rounding), the distance between two ellipsoids as a second-order cone
program (Clarabel), and each member's distance to an obstacle exactly along every straight step
of the flight (the minimum of a quadratic).
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from support.tube_checks import (assert_all_hold, check_tube, distance_to_ellipsoid,
                                 ellipsoid_distance, member_obstacle_margin)
from team_control.errors import IllPosedError, NoSolution, TubeInfeasible
from team_control.numerics.closed_loop import simulate_plan
from team_control.numerics.geometry.ellipsoids import point_ellipsoid_distance
from team_control.numerics.plan import make_plan
from team_control.numerics.tube.build import build_tube
from team_control.numerics.tube.constrained import ConstrainedTube
from team_control.scenario import OptimalTubeSpec
from team_control.scenario_loader import load_scenario
import yaml

CONFIG = Path(__file__).resolve().parents[3] / 'config'


def variant(tmp_path: Path, source: str, steps: int, intervals: int, name: str,
            obstacles=None, ellipsoid: dict | None = None, safety: dict | None = None) -> Path:
    """Write a copy of config/``source`` with fewer steps and intervals (fast tests)."""
    data = yaml.safe_load((CONFIG / source).read_text())
    data['name'] = name
    data['horizon']['steps'] = steps
    data['ellipsoid']['intervals'] = intervals
    data['ellipsoid'].update(ellipsoid or {})
    if obstacles is not None:
        data['obstacles'] = obstacles
    if safety is not None:
        data['safety'] = safety
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# --------------------------------------------------------------------------- independent geometry


def test_independent_distance_agrees_with_obstacles_module():
    rng = np.random.default_rng(3)
    for n in (2, 3):
        for _ in range(20):
            G = rng.normal(size=(n, n))
            Q = G @ G.T + 0.05 * np.eye(n)
            q = rng.normal(size=n)
            z = q + 3 * rng.normal(size=n)
            mine = distance_to_ellipsoid(z, q, Q)
            theirs = float(point_ellipsoid_distance(z, q, Q)[0])
            assert theirs == pytest.approx(mine, abs=1e-9) or mine == 0.0 >= theirs
            if mine > 0:
                # a ball of radius 1e-6 around z: the distance is 1e-6 shorter
                tiny = ellipsoid_distance(q, Q, z, 1e-12 * np.eye(n))
                assert tiny == pytest.approx(mine - 1e-6, abs=1e-8)


# --------------------------------------------------------------------------- constraint checker


# --------------------------------------------------------------------------- fixtures

@pytest.fixture(scope='module')
def planned_2d(tmp_path_factory):
    path = variant(tmp_path_factory.mktemp('c2d'), 'obstacle_2d.yaml', 200, 25, 'c2d')
    plan = make_plan(load_scenario(path))
    return path, plan


@pytest.fixture(scope='module')
def planned_3d(tmp_path_factory):
    path = variant(tmp_path_factory.mktemp('c3d'), 'obstacle_3d.yaml', 200, 20, 'c3d')
    plan = make_plan(load_scenario(path))
    return path, plan


@pytest.fixture(scope='module')
def planned_3d_moving(tmp_path_factory):
    moving = [{'name': 'drone', 'kind': 'ellipsoid', 'center': [1.25, 1.6, 3.1],
               'shape': [[0.04, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.02]],
               'velocity': [0.0, -0.5, 0.0], 'clearance': 0.03}]
    path = variant(tmp_path_factory.mktemp('c3m'), 'obstacle_3d.yaml', 200, 20, 'c3m',
                   obstacles=moving)
    plan = make_plan(load_scenario(path))
    return path, plan


# --------------------------------------------------------------------------- tests

@pytest.mark.parametrize('which', ['planned_2d', 'planned_3d', 'planned_3d_moving'])
def test_every_hard_constraint_holds_on_the_flight_grid(which, request):
    _, plan = request.getfixturevalue(which)
    margins = check_tube(plan.tube, plan.scenario)
    assert_all_hold(margins)
    # the obstacles bind: the tube is against them, not far away
    clear = [value for key, value in margins.items() if key.startswith('clear:')]
    assert clear and min(clear) < 0.02
    assert {'mu', 'upsilon', 'lambda_plus', 'lambda_minus', 'min_eig', 'target',
            'reach'} <= set(margins)


@pytest.mark.parametrize('which', ['planned_2d', 'planned_3d', 'planned_3d_moving'])
def test_no_member_of_a_safe_flight_enters_an_obstacle(which, request):
    _, plan = request.getfixturevalue(which)
    scenario = plan.scenario
    assert scenario.safety.enabled
    run = simulate_plan(plan)
    counts = run.filter_log.counts()
    assert counts.qp_failures == 0
    for o in scenario.obstacles:
        assert member_obstacle_margin(run.trajectory, o, scenario.horizon.t0) > 0.0, o.name
    # containment (eq 14) at the grid: the members are inside the tube, which keeps clear
    q, Q = plan.tube.evaluate(run.trajectory.t)
    d = run.trajectory.x - q[:, None, :]
    level = np.einsum('tmi,tij,tmj->tm', d, np.linalg.inv(Q), d)
    assert counts.relaxed_steps == 0 and level.max() <= 1.0 + 1e-9


def test_moving_obstacle_is_static_and_moving_in_the_2d_scenario(planned_2d):
    kinds = {(o.kind, bool(np.any(o.velocity))) for o in planned_2d[1].scenario.obstacles}
    assert kinds == {('sphere', False), ('ellipsoid', True)}


def test_optimal_violates_a_bound_that_constrained_holds(tmp_path, capsys):
    # the optimal tube's shape rate is ~0.99 |M - Q0|_F = 0.224 > upsilon = 0.2 (eq 5);
    # reaching M_sigma needs >= 0.226 - sigma = 0.176, so the constrained tube exists
    path = variant(tmp_path, 'obstacle_2d.yaml', 200, 25, 'rate', obstacles=[],
                   ellipsoid={'target_shape': [[0.09, 0.0], [0.0, 0.09]],
                              'bounds': {'mu': 2.5, 'upsilon': 0.2, 'lambda_minus': 0.05,
                                         'lambda_plus': 0.5}},
                   safety={'filter': 'none'})
    scenario = load_scenario(path)
    spec = scenario.ellipsoid
    optimal_spec = OptimalTubeSpec(center=spec.center, shape=spec.shape, target=spec.target,
                                   A=spec.A, B=spec.B, C=spec.C, T=spec.T, weights=spec.weights,
                                   bounds=spec.bounds)
    optimal = build_tube(optimal_spec, scenario.horizon)
    _, V = optimal.controls(scenario.horizon.grid)
    worst = float(np.max(np.sum(V * V, axis=(1, 2))))
    assert worst > 0.2 ** 2 * 1.2
    tube = ConstrainedTube(spec, scenario.horizon.t0, scenario.horizon.theta,
                           scenario.horizon.steps)
    margins = check_tube(tube, scenario)
    assert_all_hold(margins)
    assert margins['upsilon'] < 1e-6            # the bound is active
    # the LQ optimum is the unconstrained minimum of the same Psi: the constraint costs
    price = tube.cost - optimal.cost
    transcribed = tube.transcribed_cost(optimal)  # Psi of the optimal tube on these nodes
    assert transcribed == pytest.approx(optimal.cost, rel=1e-3)
    assert 0.0 < price < 0.5 * optimal.cost
    shadow = tube.group('shape_rate').multiplier
    with capsys.disabled():
        print(f'\n[mode optimal vs constrained] Psi optimal {optimal.cost:.6g}, constrained '
              f'{tube.cost:.6g}, price {price:.4g} ({100 * price / optimal.cost:.2f} %); optimal '
              f'max [V,V] {worst:.4g} > upsilon^2 0.04; multiplier of the rate rows {shadow:.3g}')


def test_warm_start_of_a_nearby_scenario_is_faster(planned_2d, tmp_path):
    _, plan = planned_2d
    scenario = plan.scenario
    data = yaml.safe_load(planned_2d[0].read_text())
    data['obstacles'][0]['center'] = [0.38, 0.8]
    path = tmp_path / 'nearby.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    nearby = load_scenario(path)
    hz = scenario.horizon
    cold = ConstrainedTube(nearby.ellipsoid, hz.t0, hz.theta, hz.steps)
    warm = ConstrainedTube(nearby.ellipsoid, hz.t0, hz.theta, hz.steps, warm_start=plan.tube)
    assert warm.warm_started and not cold.warm_started
    assert warm.solution.iterations < cold.solution.iterations
    assert warm.cost == pytest.approx(cold.cost, rel=1e-5)
    assert_all_hold(check_tube(warm, nearby))


def test_progress_reports_every_iteration(planned_2d):
    _, plan = planned_2d
    seen = []
    hz = plan.scenario.horizon
    tube = ConstrainedTube(plan.scenario.ellipsoid, hz.t0, hz.theta, hz.steps,
                           progress=lambda k, f, _inf, s: seen.append((k, f, s)))
    assert [k for k, _, _ in seen] == list(range(1, len(seen) + 1))
    assert len(seen) >= tube.solution.iterations


def run_plan(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'team_control.cli', 'plan', str(path)],
                          capture_output=True, text=True, timeout=120)


def test_plan_prints_each_constraint_with_margin_time_and_activity(planned_2d):
    done = run_plan(planned_2d[0])
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert 'NLP constraints' in out
    nlp_lines = out[out.index('NLP constraints'):].splitlines()[1:]
    for label in ('<v,v> <= mu^2 (5)', '[V,V] <= upsilon^2 (5)', 'target set M_sigma (15)',
                  'reach: inward speed', 'clear of obstacle radar', 'clear of obstacle fighter'):
        line = next(line for line in nlp_lines if label in line)
        assert ' at t=' in line and ('ACTIVE' in line or 'inactive' in line)
    assert 'clear of radar (Case 2)  ok' in out
    assert out.count('ACTIVE') >= 2            # both obstacles bind


@pytest.mark.parametrize(('change', 'status', 'field'), [
    ({'ellipsoid': {'bounds': {'lambda_minus': 0.6, 'lambda_plus': 0.5}}}, 2,
     'ellipsoid.bounds.lambda_plus'),
    ({'obstacles': [{'name': 'hangar', 'kind': 'sphere', 'center': [1.0, 1.0], 'radius': 0.3,
                     'clearance': 0.0}]}, 2, 'obstacles[0] (hangar): covers the target set'),
    ({'ellipsoid': {'bounds': {'mu': 0.5}}}, 3, 'ellipsoid.bounds.mu'),
    ({'ellipsoid': {'bounds': {'upsilon': 0.01}, 'target_shape': [[0.1, 0.0], [0.0, 0.1]]}}, 3,
     'IPOPT'),
])
def test_infeasible_scenarios_give_one_clear_line(tmp_path, change, status, field):
    data = yaml.safe_load((CONFIG / 'obstacle_2d.yaml').read_text())
    data['horizon']['steps'] = 100
    data['ellipsoid']['intervals'] = 10
    for key, value in change.items():
        if key == 'ellipsoid':
            data['ellipsoid'].update(value)
        else:
            data[key] = value
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    done = run_plan(path)
    assert done.returncode == status, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in done.stderr, done.stderr
    assert field in lines[0]
    if status == 3 and field == 'IPOPT':
        # IPOPT's status and the constraint most likely infeasible ([V, V] <= 0.01^2 cannot
        # shrink Q from 0.25 I to within sigma of 0.1 I)
        assert 'most likely infeasible: ' in lines[0]
        assert ('[V,V] <= upsilon^2 (5)' in lines[0] or 'target set M_sigma (15)' in lines[0])
    elif status == 3:
        # proved before IPOPT: |target_center - center| - sigma = 1.13 > mu (theta - t0)
        assert 'no tube exists' in lines[0] and 'travels at most' in lines[0]


def test_tube_infeasible_is_a_no_solution_error_with_one_line():
    error = TubeInfeasible('Infeasible_Problem_Detected', 'target set M_sigma (15)', 0.3, 1.0,
                           12, 0.5)
    assert isinstance(error, NoSolution) and not isinstance(error, IllPosedError)
    assert '\n' not in str(error) and 'Infeasible_Problem_Detected' in str(error)
    assert 'most likely infeasible: target set M_sigma (15)' in str(error)


def test_min_eig_by_construction_and_team_fits(planned_3d):
    _, plan = planned_3d
    tube = plan.tube
    # Q_j = eps I + L_j L_j^T exactly at the nodes (no floor constraint row exists)
    names = {c.name for c in tube.summary}
    assert 'floor' not in names
    L = tube.node_L[1:]
    np.testing.assert_allclose(tube.node_Q[1:], tube.eps * np.eye(3) + L @ L.transpose(0, 2, 1),
                               rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(tube.node_Q)[:, 0].min() >= plan.scenario.ellipsoid.min_eig
    assert tube.eps >= tube.fit_radius ** 2
