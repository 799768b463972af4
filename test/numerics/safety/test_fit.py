"""
Team fit: whether the team can be a team motion in its tube (Definition 1, eqs 12–14).

Expectations are independent of the code under test: closed forms (a translating,
shrinking, growing circle; the Steiner and Oler bounds of a circle and a ball by hand;
scipy's elliptic integrals for the perimeter and surface area of ellipses and
ellipsoids), the boundary velocity of a rigidly rotating ellipse sampled on the
boundary, and a brute-force check of every placement the lattice returns.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
import re
import subprocess
import sys

import numpy as np
import pytest
from scipy.special import ellipe, elliprg

from team_control.errors import ScenarioConflict
from team_control.numerics.geometry import packing
from team_control.numerics.safety import fit as tf
from team_control.numerics.tube import rates
from team_control.numerics.tube.build import build_tube
from team_control.numerics.tube.ellipsoid import WaypointTube
from team_control.scenario import Horizon, Knot, Safety
from team_control.scenario_loader import load_scenario

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / 'config'
GRID = Horizon(0.0, 1.0, 200).grid


class FunctionTube:
    """A tube given by closed-form q(t), Q(t) (no rates: team_fit must differentiate)."""

    def __init__(self, q, Q, dimension: int, t0: float = 0.0, theta: float = 1.0) -> None:
        self.q, self.Q = q, Q
        self.dimension, self.t0, self.theta = dimension, t0, theta
        self.breakpoints = np.zeros(0)

    def evaluate(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return (np.array([self.q(s) for s in t]), np.array([self.Q(s) for s in t]))

    def controls(self, t):  # pragma: no cover - never used by team_fit for such a tube
        raise AssertionError('team_fit must not take controls() of an unknown tube as rates')


def waypoints(*knots) -> WaypointTube:
    """Waypoint tube on [0, 1] from (t, centre, shape) triples."""
    return WaypointTube([Knot(t, np.asarray(c, float), np.asarray(S, float))
                         for t, c, S in knots], 0.0, 1.0)


# --------------------------------------------------------------------------- reach

@pytest.mark.parametrize('v', [(3.0, 4.0), (1.0, 2.0, 2.0)])
def test_translating_ball_needs_the_centre_speed(v):
    v = np.asarray(v)
    n = v.size
    tube = waypoints((0.0, np.zeros(n), 0.25 * np.eye(n)), (1.0, v, 0.25 * np.eye(n)))
    reach = rates.required_speed(tube, GRID)
    speed = float(np.linalg.norm(v))
    assert reach.rate == pytest.approx(speed, rel=1e-12)
    assert reach.step == pytest.approx(speed, rel=1e-12)
    assert reach.required == pytest.approx(speed, rel=1e-12)
    # the worst boundary point is at the back: its outward normal is −v/|v|
    np.testing.assert_allclose(reach.rate_normal, -v / speed, atol=1e-6)
    assert reach.time == 0.0  # constant speed: the earliest worst time is reported


def test_shrinking_circle_needs_minus_r_dot():
    """r(t) = 1 − 0.5 t: ḣ = r' = −0.5 everywhere, so R = 0.5 (finite-difference rates)."""
    tube = FunctionTube(lambda t: np.array([0.2, -0.1]),
                        lambda t: (1.0 - 0.5 * t) ** 2 * np.eye(2), 2)
    reach = rates.required_speed(tube, GRID)
    assert reach.rate == pytest.approx(0.5, rel=1e-8)
    assert reach.step == pytest.approx(0.5, rel=1e-12)
    q_dot, Q_dot = rates.tube_rates(tube, GRID)
    np.testing.assert_allclose(q_dot, 0.0, atol=1e-9)
    np.testing.assert_allclose(Q_dot[:, 0, 0], -(1.0 - 0.5 * GRID), rtol=1e-8, atol=1e-9)


def test_shrinking_waypoint_circle_is_fastest_at_the_end():
    """Q = (1 − 0.75 t) I: r = √(1 − 0.75 t), −r' = 0.375 / r, largest (0.75) at t = 1."""
    tube = waypoints((0.0, [0, 0], np.eye(2)), (1.0, [0, 0], 0.25 * np.eye(2)))
    reach = rates.required_speed(tube, GRID)
    assert reach.required == pytest.approx(0.75, rel=1e-12) and reach.time == 1.0
    r = np.sqrt(1.0 - 0.75 * GRID)
    assert reach.step == pytest.approx(np.max(-np.diff(r) / np.diff(GRID)), rel=1e-12)


def test_growing_circle_needs_no_speed_and_translation_minus_growth():
    """ḣ = v·d + r': R = (|v| − r')⁺. A growing circle needs none (max |ḣ| would say r')."""
    grow = FunctionTube(lambda t: np.zeros(2), lambda t: (0.5 + t) ** 2 * np.eye(2), 2)
    assert rates.required_speed(grow, GRID).required == pytest.approx(0.0, abs=1e-9)
    both = FunctionTube(lambda t: np.array([2.0 * t, 0.0]),
                        lambda t: (0.5 + 0.5 * t) ** 2 * np.eye(2), 2)
    reach = rates.required_speed(both, GRID)
    assert reach.required == pytest.approx(1.5, rel=1e-8)
    np.testing.assert_allclose(reach.rate_normal, [-1.0, 0.0], atol=1e-6)


def test_rotating_ellipse_matches_the_boundary_velocity():
    """Rigid rotation at ω about the centre: the boundary point x moves at ω J (x − q)."""
    a, b, omega = 0.9, 0.3, 1.7
    q0 = np.array([0.4, -0.2])

    def rot(t):
        c, s = math.cos(omega * t), math.sin(omega * t)
        return np.array([[c, -s], [s, c]])

    tube = FunctionTube(lambda t: q0, lambda t: rot(t) @ np.diag([a * a, b * b]) @ rot(t).T, 2)
    s = np.linspace(0.0, 2.0 * np.pi, 200001)
    x = np.stack([a * np.cos(s), b * np.sin(s)], axis=1)        # body frame, any t
    normal = np.stack([np.cos(s) / a, np.sin(s) / b], axis=1)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    velocity = omega * np.stack([-x[:, 1], x[:, 0]], axis=1)
    expected = np.max(-np.sum(velocity * normal, axis=1))
    reach = rates.required_speed(tube, GRID)
    assert reach.rate == pytest.approx(expected, rel=1e-7)
    assert reach.step == pytest.approx(expected, rel=1e-3)  # O(h) chord of the rotation


def test_rates_of_the_shipped_tubes_match_finite_differences():
    """Waypoints: v = q', V = Q' (left/right at knots); optimal: the eqs 2–3 dynamics."""
    for name in ('swarm3d', 'swarm3d_optimal'):
        sc = load_scenario(CONFIG / f'{name}.yaml')
        tube = build_tube(sc.ellipsoid, sc.horizon)
        t = np.array([0.13, 0.77, 1.31, 1.9])
        q_dot, Q_dot = rates.tube_rates(tube, t)
        h = 1e-6
        (q1, Q1), (q0, Q0) = tube.evaluate(t + h), tube.evaluate(t - h)
        np.testing.assert_allclose(q_dot, (q1 - q0) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(Q_dot, (Q1 - Q0) / (2 * h), atol=1e-7)
    knot = np.array([1.5])  # swarm3d: a knot, the segments on both sides differ
    tube = build_tube(load_scenario(CONFIG / 'swarm3d.yaml').ellipsoid, Horizon(0.0, 2.0, 10))
    left, right = rates.tube_rates(tube, knot, 'left'), rates.tube_rates(tube, knot, 'right')
    (qa, Qa), (qb, Qb), (qc, Qc) = (tube.evaluate(np.array([s])) for s in (1.0, 1.5, 2.0))
    np.testing.assert_allclose(left[1], (Qb - Qa) / 0.5, atol=1e-12)
    np.testing.assert_allclose(right[1], (Qc - Qb) / 0.5, atol=1e-12)


def test_sphere_search_finds_the_maximum_of_a_dense_sample():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(4, 3, 3))
    Q = X @ np.swapaxes(X, 1, 2) / 3 + 0.2 * np.eye(3)
    Y = rng.normal(size=(4, 3, 3))
    Q_dot = Y + np.swapaxes(Y, 1, 2)
    q_dot = rng.normal(size=(4, 3))
    value, _ = rates.inward_speed(q_dot, Q, Q_dot)
    d = rng.normal(size=(400000, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    dense = np.max(-rates.support_rate(q_dot, Q, Q_dot, np.broadcast_to(d, (4,) + d.shape)),
                   axis=1)
    assert np.all(value >= dense - 1e-12)
    np.testing.assert_allclose(value, dense, rtol=1e-3)


# --------------------------------------------------------------------------- packing

def test_packing_bound_of_a_circle_and_a_ball_by_hand():
    # circle radius 0.5, gamma 0.1 (r = 0.05): volume (0.55 / 0.05)^2 = 121;
    # Oler (2/√3)·π·0.25/0.01 + π/(2·0.1) + 1 = 90.690 + 15.708 + 1 = 107.398
    oler = 2 / math.sqrt(3) * math.pi * 0.25 / 0.01 + math.pi * 1.0 / 0.2 + 1
    cap = packing.packing_capacity(0.25 * np.eye(2)[None], 0.1)[0]
    assert cap == pytest.approx(oler, rel=1e-12) and cap == pytest.approx(107.398, abs=1e-3)
    # ball radius 0.5, gamma 0.1: (0.55 / 0.05)^3 = 1331 (the notes' formula: equal for a ball)
    capacity = packing.packing_capacity(0.25 * np.eye(3)[None], 0.1)[0]
    assert capacity == pytest.approx(1331, rel=1e-12)


def test_packing_bound_of_an_ellipse_and_an_ellipsoid_by_elliptic_integrals():
    a, b, r = 0.9, 0.3, 0.05
    P = 4 * a * ellipe(1 - (b / a) ** 2)
    A = math.pi * a * b
    expected = min((A + P * r + math.pi * r * r) / (math.pi * r * r),
                   2 / math.sqrt(3) * A / (2 * r) ** 2 + P / (4 * r) + 1)
    R = np.array([[0.6, -0.8], [0.8, 0.6]])
    Q2 = R @ np.diag([a * a, b * b]) @ R.T
    assert packing.packing_capacity(Q2[None], 2 * r)[0] == pytest.approx(expected, rel=1e-10)
    s = np.array([0.3, 0.5, 0.9])
    V = 4 * math.pi / 3 * s.prod()
    S = 4 * math.pi * s.prod() * elliprg(*(1 / s ** 2))
    M = 4 * math.pi * elliprg(*(s ** 2))
    expected = (V + S * r + M * r * r + 4 * math.pi / 3 * r ** 3) / (4 * math.pi / 3 * r ** 3)
    capacity = packing.packing_capacity(np.diag(s ** 2)[None], 2 * r)[0]
    assert capacity == pytest.approx(expected, rel=1e-10)


def _check_placement(points: np.ndarray, Q: np.ndarray, gamma: float) -> None:
    level = np.einsum('in,in->i', points, np.linalg.solve(Q, points.T).T)
    assert np.all(level <= 1.0 + 1e-12)
    dist = np.linalg.norm(points[:, None] - points[None], axis=2)
    dist[np.diag_indices(len(points))] = np.inf
    assert dist.min() >= gamma


@pytest.mark.parametrize('n', [2, 3])
def test_lattice_places_the_team_when_room_is_ample(n):
    rng = np.random.default_rng(n)
    X = rng.normal(size=(n, n))
    Q = 0.04 * (X @ X.T / n + 0.5 * np.eye(n))
    gamma = 0.05
    points = packing.lattice_placement(Q, gamma, 12)
    assert len(points) >= 12
    _check_placement(points, Q, gamma)
    everything = packing.lattice_placement(Q, gamma, 10 ** 9)  # as many as the lattice gives
    _check_placement(everything, Q, gamma)
    assert len(everything) <= packing.packing_capacity(Q[None], gamma)[0]


def test_no_lattice_beats_the_necessary_bound():
    """The best lattice count never exceeds the capacity (tight-ish for thin ellipses)."""
    for n in (2, 3):
        for ratio in (1.0, 0.5, 0.2, 0.05):
            for gamma in (1.5, 0.7, 0.3, 0.15):
                a = np.array([1.0] + [ratio] * (n - 1))
                Q = np.diag(a ** 2)
                count = len(packing.lattice_placement(Q, gamma, 10 ** 9))
                assert count <= packing.packing_capacity(Q[None], gamma)[0] + 1e-9


def fig1(**changes):
    """config/paper_fig1.yaml as a Scenario (with the safety block), with ``changes``."""
    sc = load_scenario(CONFIG / 'paper_fig1.yaml')
    if not sc.safety.declared:  # before the shipped file had its safety block
        sc = dataclasses.replace(sc, safety=Safety(filter='barrier', max_speed=3.0, declared=True))
    return dataclasses.replace(sc, **changes)


def fit_of(sc):
    return tf.team_fit(sc, build_tube(sc.ellipsoid, sc.horizon))


def test_crowded_tube_fails_the_necessary_bound_and_midway_is_unknown():
    # paper_fig1's tube (radius 0.5) has room for at most 107.4 members at gamma 0.1
    sc = fig1(min_separation=0.1)
    members = sc.members
    more = tuple(dataclasses.replace(members[0], name=f'uav{k + 1}',
                                     start=np.array([1.0 + k, 1.0]))
                 for k in range(108))
    crowded = dataclasses.replace(sc, members=more, kappa=np.zeros((108, 108)))
    fit = fit_of(crowded)
    check = fit['packing_necessary']
    assert check.ok is False and check.level == 'error'
    assert check.value == pytest.approx(107.398, abs=1e-3) and check.limit == 108
    assert check.message.startswith('min_separation: 108 members at mutual distance 0.1 ')
    assert 'at t = 0' in check.message and '107.4' in check.message
    # 100 members: the bound allows it, the lattices find fewer: unknown, a warning
    some = dataclasses.replace(crowded, members=more[:100], kappa=np.zeros((100, 100)))
    fit = fit_of(some)
    assert fit['packing_necessary'].ok is True
    assert fit['packing_sufficient'].ok is None
    assert fit['packing_sufficient'].level == 'warning'
    assert 'unknown' in fit['packing_sufficient'].detail


# --------------------------------------------------------------------------- team_fit

def test_paper_fig1_fits():
    fit = fit_of(fig1())
    assert fit.ok and not fit.errors and not fit.warnings
    assert [c.name for c in fit.checks] == ['reach', 'packing_necessary', 'packing_sufficient',
                                            'starts_apart', 'starts_inside']
    assert fit['reach'].value == pytest.approx(5 / 6 * math.sqrt(2), rel=1e-12)
    assert fit['reach'].limit == 3.0
    lines = fit.lines()
    assert lines[0] == 'team motion (Definition 1, eqs 12-14), safety filter barrier:'
    assert len(lines) == 6 and all(' ok ' in line for line in lines[1:])
    fit.raise_errors()
    assert fit.to_dict()['checks']['reach']['level'] == 'ok'


def test_reach_error_names_the_field_the_time_and_the_numbers():
    sc = fig1()
    fit = fit_of(dataclasses.replace(sc, safety=dataclasses.replace(sc.safety, max_speed=1.0)))
    check = fit['reach']
    assert check.level == 'error' and check.field == 'safety.max_speed'
    assert check.message.startswith("safety.max_speed: the tube's boundary moves inward at "
                                    '1.179 at t = 0, faster than max_speed 1 of uav1')
    with pytest.raises(ScenarioConflict, match=r'^safety\.max_speed: '):
        fit.raise_errors()
    # a member's own max_speed: that member and its field
    members = list(sc.members)
    members[1] = dataclasses.replace(members[1], max_speed=0.5)
    check = fit_of(dataclasses.replace(sc, members=tuple(members)))['reach']
    assert check.level == 'error' and check.field == 'members[1].max_speed'
    assert 'faster than max_speed 0.5 of uav2:' in check.message


def test_filter_none_makes_everything_a_warning():
    sc = fig1()
    soft = dataclasses.replace(sc, safety=dataclasses.replace(sc.safety, filter='none',
                                                              max_speed=1.0))
    fit = fit_of(soft)
    assert not fit.errors and fit['reach'].level == 'warning'
    fit.raise_errors()
    assert fit.lines()[0].startswith('team motion (Definition 1, eqs 12-14), safety filter '
                                     'none: nothing enforced')
    assert 'WARN' in fit.lines()[1]


def test_no_safety_block_is_one_warning_line():
    fit = fit_of(fig1(safety=Safety()))
    assert fit.lines() == ['safety: no safety block: filter none, nothing is guaranteed '
                           '(eqs 12-14 only measured)']
    assert not fit.errors


def test_starts_too_close_and_outside():
    sc = fig1()
    members = list(sc.members)
    members[2] = dataclasses.replace(members[2], start=np.array([0.0, 0.47]))
    fit = fit_of(dataclasses.replace(sc, members=tuple(members)))
    check = fit['starts_apart']
    assert check.level == 'error' and check.field == 'members[2].start'
    assert check.value == pytest.approx(0.03)
    assert check.message.startswith('members[2].start: uav3 starts 0.03 from uav1 at t = 0, '
                                    'closer than min_separation 0.05')
    fig2 = load_scenario(CONFIG / 'paper_fig2.yaml')
    check = fit_of(fig2)['starts_inside']
    assert check.ok is False and check.level == 'warning'
    assert 'uav1 (level 7.222), uav2 (level 13.56)' in check.detail and 'uav3' not in check.detail


# --------------------------------------------------------------------------- the CLI

def plan(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'team_control.cli', 'plan', str(path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)


def fig1_text(safety: str | None) -> str:
    """paper_fig1.yaml with its safety block replaced (None: removed)."""
    text = (CONFIG / 'paper_fig1.yaml').read_text()
    text = re.sub(r'^safety:.*?(?=^\S)', '', text, flags=re.S | re.M)
    return text if safety is None else text + f'safety: {safety}\n'


def test_cli_starts_too_close_exit_2_one_line(tmp_path):
    path = tmp_path / 'close.yaml'
    path.write_text(fig1_text('{filter: barrier, max_speed: 3.0}').replace(
        '{name: uav3, start: [0.0, 0.0]', '{name: uav3, start: [0.0, 0.47]'))
    result = plan(path)
    assert result.returncode == 2, result.stderr
    assert result.stdout == ''
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f'team-control: error: {path}: members[2].start: uav3 starts '
                               '0.03 from uav1 at t = 0, closer than min_separation 0.05')


def test_cli_reach_error(tmp_path):
    path = tmp_path / 'slow.yaml'
    path.write_text(fig1_text('{filter: barrier, max_speed: 1.0}'))
    result = plan(path)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "safety.max_speed: the tube's boundary moves inward at 1.179 at t = 0" in result.stderr


def test_cli_no_safety_block_and_shipped_fig1(tmp_path):
    path = tmp_path / 'soft.yaml'
    path.write_text(fig1_text(None))
    result = plan(path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines().count(tf.NO_SAFETY_LINE) == 1
    assert 'team motion' not in result.stdout
    path = tmp_path / 'fig1.yaml'
    path.write_text(fig1_text('{filter: barrier, max_speed: 3.0}'))
    result = plan(path)
    assert result.returncode == 0, result.stderr
    out = result.stdout.splitlines()
    start = out.index('team motion (Definition 1, eqs 12-14), safety filter barrier:')
    assert [line.split()[0] for line in out[start + 1:start + 6]] == [
        'reach', 'packing,', 'packing,', 'starts', 'starts']
    assert all(' ok ' in line for line in out[start + 1:start + 6])
    assert 'required speed 1.179 <= max_speed 3' in result.stdout
