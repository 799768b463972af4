"""
Mode constrained around obstacles that stand on the path (numerics/tube/detour.py, blocking.py).

* The first example of the problem report: a 2-D team of 3 from the origin to (4, 0), a
  sphere of radius 0.5 at (2, 0): it plans, and the tube passes test_tube_constrained's
  independent checks (secular-equation clearance by brentq, bounds 5-7, Q >= min_eig I,
  on the dense flight grid); the straight-line start would not do (planted: the test
  that the guess goes around fails when the guess is the straight line again).
* A seeded subset of bench/_obstacle_family.py's 50 feasible placements (one of each
  kind and dimension; bench/obstacles.py runs all 50): each plans, passes the same
  checks, and its ``simulate`` keeps every member out of every obstacle exactly along
  every step (the quadratic's minimum on each step, test_tube_constrained).
* Every infeasible placement of the family: exit 2 or 3 (in process: ScenarioConflict or a
  NoSolution), one line naming the blocking obstacle, in under 10 s, IPOPT never run.
* A non-converged but feasible iterate is kept (IPOPT's success statuses removed by
  monkeypatch: the converged iterate is then only "not converged", and must be accepted
  by the grid check and said so).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
from support.tube_checks import assert_all_hold, check_tube, member_obstacle_margin
from team_control.errors import NoSolution, ScenarioConflict, TubeBlocked
from team_control.numerics.closed_loop import simulate_plan
from team_control.numerics.plan import make_plan
from team_control.numerics.tube import constrained as tc
from team_control.numerics.tube import detour
from team_control.scenario_loader import load_scenario
import yaml

_FAMILY = importlib.util.spec_from_file_location(
    'obstacle_family', Path(__file__).resolve().parents[3] / 'bench' / '_obstacle_family.py')
assert _FAMILY is not None and _FAMILY.loader is not None
family = importlib.util.module_from_spec(_FAMILY)
_FAMILY.loader.exec_module(family)

SUBSET = ['2d-on_line-0', '2d-near_line-1', '2d-walls-0', '2d-moving-2',
          '3d-on_line-5', '3d-near_line-2', '3d-walls-1', '3d-moving-0']
"""One placement of each kind and dimension (the full 50: bench/obstacles.py)."""


def write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / f'{data["name"]}.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def reported_example(steps: int = 100, intervals: int = 25) -> dict:
    data = family.base(2, steps, intervals, mu=8.0)
    data['name'] = 'on_the_line'
    data['obstacles'] = [{'name': 'radar', 'kind': 'sphere', 'center': [2.0, 0.0],
                          'radius': 0.5, 'clearance': 0.05}]
    return data


def clear_of_grown(path: np.ndarray, t: np.ndarray, obstacles, radius: float) -> float:
    """Smallest margin |x(t) − c(t)| − (R + clearance + radius) along the path, 50 points a leg."""
    s = np.linspace(0.0, 1.0, 50)[:-1]
    x = np.concatenate([(path[:-1, None] + s[None, :, None] * np.diff(path, axis=0)[:, None]
                         ).reshape(-1, path.shape[1]), path[-1:]])
    tt = np.concatenate([(t[:-1, None] + s[None] * np.diff(t)[:, None]).ravel(), t[-1:]])
    worst = math.inf
    for o in obstacles:
        c = o.center[None] + tt[:, None] * o.velocity[None]
        worst = min(worst, float(np.min(np.linalg.norm(x - c, axis=1) - o.radius
                                        - o.clearance - radius)))
    return worst


@pytest.fixture(scope='module')
def example(tmp_path_factory):
    path = write(tmp_path_factory.mktemp('example'), reported_example())
    return make_plan(load_scenario(path))


def test_the_reported_example_plans_and_holds_every_constraint(example):
    assert_all_hold(check_tube(example.tube, example.scenario))
    assert 'way around' in example.tube.start_label


def test_the_initial_guess_goes_around(example):
    tube = example.tube
    sc = example.scenario
    assert tube.ways, 'no way around was found'
    radius = math.sqrt(tube.eps)
    for path in tube.ways:
        # collision-free for the centre: every obstacle grown by clearance + sqrt(eps)
        assert clear_of_grown(path, tube.node_t - tube.t0, sc.obstacles, radius) > 0
        # ... hence not the straight line through the sphere
        assert np.max(np.abs(path[:, 1])) > 0.5
    # both sides of the sphere (two homotopy classes), each solved
    sides = {float(np.sign(path[np.argmax(np.abs(path[:, 1])), 1])) for path in tube.ways}
    assert sides == {-1.0, 1.0}
    # on the line, the two ways are mirror images (the same length): one is solved
    lengths = [np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)) for w in tube.ways]
    assert lengths[1] == pytest.approx(lengths[0], rel=1e-6)
    assert sum(a.label.startswith('way around') for a in tube.attempts) == 1


def test_both_ways_are_solved_and_the_cheaper_kept(tmp_path):
    data = reported_example()
    data['name'] = 'off_the_line'
    data['obstacles'][0]['center'] = [2.0, 0.1]
    tube = make_plan(load_scenario(write(tmp_path, data))).tube
    ways = [a for a in tube.attempts if a.label.startswith('way around')]
    assert len(ways) == 2 and all(a.verdict == 'converged' for a in ways)
    assert tube.cost == min(a.cost for a in ways)
    # the short way (below the sphere, away from its offset) is the cheaper one
    assert ways[0].cost < ways[1].cost and tube.start_label == ways[0].label
    assert np.min(tube.node_q[:, 1]) < -0.4


def test_an_lq_tube_clear_of_the_obstacles_is_solved_first_and_alone(tmp_path, monkeypatch):
    """
    An obstacle well off the LQ tube's centre: that tube is the start, and no way is solved.

    Independent check: the ways around, solved when the LQ start is not offered, find no
    cheaper tube (the LQ's way is one of theirs), and the kept tube holds every constraint.
    """
    data = reported_example()
    data['name'] = 'off_the_way'
    data['obstacles'][0].update(center=[2.0, 1.0], radius=0.3)
    path = write(tmp_path, data)
    plan = make_plan(load_scenario(path))
    tube = plan.tube
    assert tube.start_label == tc.LQ_CLEAR
    assert [a.label for a in tube.attempts] == [tc.LQ_CLEAR]
    assert_all_hold(check_tube(tube, plan.scenario))
    monkeypatch.setattr(tc, 'path_clear', lambda *args, **kwargs: False)
    monkeypatch.setattr(tc, '_TUBES', {})       # planned afresh, not from the process' cache
    around = make_plan(load_scenario(path)).tube
    assert around.start_label.startswith('way around')
    assert around.cost >= tube.cost - 1e-6 * abs(tube.cost)


def test_a_moving_obstacle_is_passed_by_timing():
    obstacles = family.placement('moving', 2, np.random.default_rng(5))
    data = family.base(2)
    data['obstacles'] = obstacles
    sc = load_scenario_dict(data)
    o = sc.obstacles
    node_t = np.linspace(0.0, 1.0, 26)
    ways = detour.centre_guesses(np.zeros(2), np.array([4.0, 0.0]), o, 0.0316, node_t, 5.7, 0.0)
    assert ways
    assert clear_of_grown(ways[0], node_t, o, 0.0316) > 0


def load_scenario_dict(data: dict):
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return load_scenario(write(Path(tmp), data))


@pytest.mark.parametrize('label', SUBSET)
def test_feasible_placements_plan_hold_and_fly_clear(label, tmp_path):
    data = dict(family.feasible())[label]
    plan = make_plan(load_scenario(write(tmp_path, data)))
    assert_all_hold(check_tube(plan.tube, plan.scenario))
    run = simulate_plan(plan)
    for o in plan.scenario.obstacles:
        assert member_obstacle_margin(run.trajectory, o, plan.scenario.horizon.t0) > 0.0, o.name


@pytest.mark.parametrize('label', [case[0] for case in family.infeasible()])
def test_infeasible_placements_name_the_obstacle_fast(label, tmp_path, monkeypatch):
    _, data, name = next(case for case in family.infeasible() if case[0] == label)
    path = write(tmp_path, data)

    def no_ipopt(*args, **kwargs):
        raise AssertionError('IPOPT ran on a scenario proved infeasible')

    monkeypatch.setattr(tc.ConstrainedTube, '_solve', no_ipopt)
    started = time.perf_counter()
    with pytest.raises((ScenarioConflict, NoSolution)) as caught:
        make_plan(load_scenario(path))
    assert time.perf_counter() - started < 10.0
    text = str(caught.value)
    assert '\n' not in text and name in text
    if isinstance(caught.value, TubeBlocked):
        assert 'no tube exists' in text


def test_the_command_line_says_it_in_one_line_with_exit_3(tmp_path):
    _, data, name = next(case for case in family.infeasible() if case[0] == '2d-wall-gap-0.1')
    done = subprocess.run([sys.executable, '-m', 'team_control.cli', 'plan',
                           str(write(tmp_path, data))], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 3, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and 'gap' in lines[0], done.stderr


def test_a_feasible_iterate_that_did_not_converge_is_kept(tmp_path, monkeypatch):
    monkeypatch.setattr(tc, 'ACCEPTED', ())
    data = reported_example(steps=100, intervals=20)
    data['name'] = 'not_converged'
    tube = make_plan(load_scenario(write(tmp_path, data))).tube
    assert all(a.verdict.startswith('accepted') for a in tube.attempts if a.cost == tube.cost)
    assert any('did not converge' in line and 'accepted' in line for line in tube.notes)
