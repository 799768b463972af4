"""
Teams that arrive: symmetric swaps in a stationary tube, and the rule that frees them.

The reviewer's swaps (γ = 0.1, a stationary disc / ball of radius 0.6, max_speed 3): with
``deadlock: right_hand`` (the default rule before the roundabout) and ``none`` every member
stops with two neighbours at exactly γ and never moves again. With ``roundabout``
(numerics/safety/deadlock.py, docs/safety.md §1.1) and ``on_time`` (the default: the roundabout
and the catch-up of numerics/safety/catch_up.py gated on the member's own delay, §1.3) each swap
arrives: max terminal error at most
the LQ's + 0.05, the LQ being the same scenario flown with ``filter: none`` (computed here),
γ kept on the exact closest approach of the piecewise-linear paths (computed here, and
metrics.json's), no containment relaxed, no QP failure.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from team_control.numerics.closed_loop import simulate_plan
from team_control.numerics.evaluation.metrics import run_metrics
from team_control.numerics.plan import make_plan
from team_control.numerics.safety import catch_up, deadlock
from team_control.numerics.safety.filter import FilterSettings, SafetyFilter
from team_control.scenario import DEADLOCK_RULES
from team_control.scenario_loader import scenario_from_dict

GAMMA = 0.1
RADIUS = 0.6
MAX_SPEED = 3.0
SLACK = 0.05
"""Arrival: max terminal error ≤ the LQ's + SLACK."""


def _ring(m: int, rho: float = 0.4) -> np.ndarray:
    a = 2.0 * math.pi * np.arange(m) / m
    return rho * np.stack([np.cos(a), np.sin(a)], axis=1)


_OCTAHEDRON = 0.4 * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1],
                              [0, 0, -1]], dtype=float)
_SQUARE = np.array([[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]])
_CROSS = np.array([[-0.4, 0.0], [0.4, 0.0], [0.0, -0.25], [0.0, 0.25]])

SWAPS = {
    # name: (starts, targets); every member aims at the point opposite the centre
    'antipodal_4': (_ring(4), -_ring(4)),
    'antipodal_6': (_ring(6), -_ring(6)),
    'antipodal_8': (_ring(8), -_ring(8)),
    'diagonal_2x2': (_SQUARE, -_SQUARE),              # each corner to the opposite one
    'cross_4': (_CROSS, -_CROSS),                     # two pairs on the axes, arms 0.4 and 0.25
    'octahedron_3d': (_OCTAHEDRON, -_OCTAHEDRON),     # six members on the axes
}


def swap_data(name: str, deadlock_rule: str = 'roundabout', safety_filter: str = 'barrier'
              ) -> dict:
    """Return swap ``name`` as a scenario mapping: the stationary tube of the review."""
    starts, targets = SWAPS[name]
    n = starts.shape[1]
    shape = (RADIUS ** 2 * np.eye(n)).tolist()
    return {
        'name': name, 'dimension': n,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': 500},
        'omega': 0.1, 'min_separation': GAMMA,
        'members': [{'name': f'uav{i + 1}', 'start': s.tolist(), 'target': t.tolist(),
                     'beta': 1.0} for i, (s, t) in enumerate(zip(starts, targets))],
        'kappa': [],
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': [0.0] * n, 'shape': shape},
            {'t': 1.0, 'center': [0.0] * n, 'shape': shape}]},
        'safety': {'filter': safety_filter, 'max_speed': MAX_SPEED, 'rate': 1.0,
                   'deadlock': deadlock_rule},
        'flight': {'time_scale': 10.0, 'length_scale': 10.0, 'altitude': 50.0},
    }


def exact_closest(x: np.ndarray) -> float:
    """
    Return the closest approach of any pair on the piecewise-linear paths x (T, m, n).

    Between samples each member moves on a straight segment, so a pair's difference is
    d(s) = d_k + s Δ_k, s ∈ [0, 1], whose minimum norm is at s* = clip(−d_kᵀΔ_k / |Δ_k|², 0, 1).
    """
    best = math.inf
    m = x.shape[1]
    for i in range(m):
        for j in range(i + 1, m):
            d = x[:, i] - x[:, j]
            d0, step = d[:-1], d[1:] - d[:-1]
            dd = (step * step).sum(axis=1)
            s = np.clip(-(d0 * step).sum(axis=1) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
            closest = d0 + s[:, None] * step
            best = min(best, float(np.sqrt((closest * closest).sum(axis=1)).min()))
    return best


@pytest.fixture(scope='module')
def plans():
    """One plan per swap (the gains do not depend on the filter or its rule)."""
    return {name: make_plan(scenario_from_dict(swap_data(name))) for name in SWAPS}


def flown(plan, **safety):
    """Return (closed loop, scenario) of ``plan`` with its safety block changed."""
    sc = plan.scenario
    sc = dataclasses.replace(sc, safety=dataclasses.replace(sc.safety, **safety))
    return simulate_plan(dataclasses.replace(plan, scenario=sc)), sc


def lq_error(plan) -> float:
    """Return the LQ's max terminal error: the same scenario with ``filter: none``."""
    run, sc = flown(plan, filter='none')
    assert run.filter_log is None
    return float(np.linalg.norm(run.trajectory.x[-1] - sc.targets, axis=1).max())


def max_error(run, sc) -> float:
    """Return the max terminal error |x_i(θ) − m_i| of a run."""
    return float(np.linalg.norm(run.trajectory.x[-1] - sc.targets, axis=1).max())


@pytest.mark.parametrize('rule', ['on_time', 'roundabout'])
@pytest.mark.parametrize('name', list(SWAPS))
def test_symmetric_swaps_arrive_in_a_stationary_tube(plans, name, rule):
    """Each swap arrives (≤ LQ + 0.05), γ kept exactly, nothing relaxed, no QP failure."""
    plan = plans[name]
    run, sc = flown(plan, deadlock=rule)
    x = run.trajectory.x
    error, reference = max_error(run, sc), lq_error(plan)
    closest = exact_closest(x)
    metrics = run_metrics(run.trajectory, plan.tube, sc, plan.predicted_cost, plan.method,
                          filter_counts=run.filter_log.counts())
    print(f'{name} {rule}: max terminal error {error:.4f} (LQ {reference:.4f}), '
          f'closest {closest:.6f}, '
          f"relaxed {metrics['containment_relaxed_steps']}, "
          f"stall {max(metrics['stall_time']):.3f}")
    assert error <= reference + SLACK
    assert closest >= GAMMA
    assert metrics['min_pairwise_distance'] == pytest.approx(closest, abs=1e-12)
    assert metrics['containment_relaxed_steps'] == 0 and metrics['qp_failures'] == 0
    # inside the disc at every sample, hence on every segment (the disc is convex)
    assert np.all(np.linalg.norm(x, axis=2) <= RADIUS)
    assert np.all(np.linalg.norm(run.trajectory.u, axis=2) <= MAX_SPEED)


@pytest.mark.parametrize('rule', ['right_hand', 'none'])
@pytest.mark.parametrize('name', list(SWAPS))
def test_without_the_roundabout_the_swaps_freeze(plans, name, rule):
    """The same swaps under the rules from before the roundabout: they stop for good, far off."""
    plan = plans[name]
    run, sc = flown(plan, deadlock=rule)
    metrics = run_metrics(run.trajectory, plan.tube, sc, plan.predicted_cost, plan.method,
                          filter_counts=run.filter_log.counts())
    error = max_error(run, sc)
    print(f'{name} {rule}: max terminal error {error:.4f}, '
          f"stall {max(metrics['stall_time']):.3f}")
    assert error > lq_error(plan) + SLACK
    assert max(metrics['stall_time']) > 0.5          # half the horizon standing still
    assert exact_closest(run.trajectory.x) >= GAMMA  # safe, only not arriving


def never_when_frozen(original):
    """Planted bug: the rule keeps its aims, but never for a member whose first solve is 0."""
    def rule(aim, u_lq, u, A, b, c, r):
        if deadlock.frozen(u, r):
            return []
        return original(aim, u_lq, u, A, b, c, r)
    return rule


@pytest.mark.parametrize('rule', ['on_time', 'roundabout'])
@pytest.mark.parametrize('name', list(SWAPS))
def test_the_roundabout_without_its_circulation_freezes(plans, name, rule, monkeypatch):
    """
    Planted bug: the rule keeps its aim but never engages the circulation.

    ``roundabout`` keeps its right-hand aim; ``on_time`` its catch-up aim as well (the late
    members' straight command to the target, through the jam): neither frees the jam.
    """
    import team_control.numerics.safety.filter as safety_filter

    monkeypatch.setattr(safety_filter, 'circulation_aims', lambda *args: [])
    plan = plans[name]
    run, sc = flown(plan, deadlock=rule)
    error = max_error(run, sc)
    print(f'{name} {rule} planted (never engaged): max terminal error {error:.4f}')
    assert error > lq_error(plan) + SLACK


@pytest.mark.parametrize('rule', ['on_time', 'roundabout'])
@pytest.mark.parametrize('name', ['antipodal_6', 'antipodal_8'])
def test_the_part_that_frees_a_frozen_member_is_needed(plans, name, rule, monkeypatch):
    """
    Planted bug: the circulation engaged only while the member still moves (|u*| ≥ FROZEN r).

    The swaps of 4 avoid the jam before anyone is frozen; those of 6 and 8 reach it and stay.
    """
    import team_control.numerics.safety.filter as safety_filter

    monkeypatch.setattr(safety_filter, 'circulation_aims',
                        never_when_frozen(deadlock.circulation_aims))
    plan = plans[name]
    run, sc = flown(plan, deadlock=rule)
    error = max_error(run, sc)
    print(f'{name} {rule} planted (not when frozen): max terminal error {error:.4f}')
    assert error > lq_error(plan) + SLACK


# ------------------------------------------------------------------ the frozen step itself

def jam_of_four() -> np.ndarray:
    """Return a square of side γ(1 + 1e-9) centred at 0: the antipodal 4-swap's frozen state."""
    half = 0.5 * GAMMA * (1.0 + 1e-9)
    return np.array([[half, half], [-half, half], [-half, -half], [half, -half]])


def test_right_hand_is_optimal_at_zero_in_the_jam_and_the_roundabout_moves():
    """
    The KKT check of the review: at the jam, u = 0 solves the right-hand QP; roundabout moves.

    Member 0 of the square aims at the opposite corner (ū = −3 x_0/|x_0|). Its rows active
    at u = 0 are those of its two neighbours (b ≈ 0), with normals n_j; u = 0 is optimal for
    min |u − a|² under them iff a ∈ cone{n_j} (KKT: a = Σ λ_j n_j, λ ≥ 0).
    """
    X = jam_of_four()
    h = 0.002
    u_lq = -MAX_SPEED * X[0] / np.linalg.norm(X[0])
    settings = FilterSettings(GAMMA, 1.0, np.full(4, MAX_SPEED), 'right_hand')
    member = SafetyFilter(0, settings)
    A, b = member.pair_rows(X, h)
    aim = u_lq + 0.5 * np.array([u_lq[1], -u_lq[0]])
    near = np.abs(b) < 1e-9
    normals = A[near] / np.linalg.norm(A[near], axis=1)[:, None]
    lam = np.linalg.lstsq(normals.T, aim, rcond=None)[0]
    assert near.sum() == 2 and np.all(lam > 0) and np.allclose(normals.T @ lam, aim)
    frozen = member.command(X, u_lq, h, None)
    assert frozen.active and np.linalg.norm(frozen.u) < 1e-5
    moving = SafetyFilter(0, dataclasses.replace(settings, deadlock='roundabout'))
    result = moving.command(X, u_lq, h, None)
    assert np.linalg.norm(result.u) > 0.5 * MAX_SPEED
    assert np.all(A @ result.u <= b + 1e-15) and np.linalg.norm(result.u) <= MAX_SPEED


def test_three_neighbours_whose_turned_sum_is_blocked_still_move():
    """
    Three neighbours at 0°, 100°, 160°: Σ R n_j lies in their cone; the cone's edge frees it.

    R(n_1 + n_2 + n_3) points at 4.9°, inside cone{n_j} (their sector is 0°–160°), so the
    circulation solve leaves the member at u = 0; the edge e (n at 0° turned clockwise,
    −90°) is in C = {u : n_jᵀu ≤ 0} and the third solve moves along it.
    """
    h = 0.002
    angles = np.radians([0.0, 100.0, 160.0])
    ring = GAMMA * (1.0 + 1e-9) * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    X = np.concatenate([[[0.0, 0.0]], ring])
    total = sum(deadlock.tangent(d / np.linalg.norm(d)) for d in ring)
    lam = np.linalg.lstsq((ring / GAMMA).T[:, :2], total, rcond=None)[0]
    assert np.all(lam > 0)           # the sum lies in cone{n_1, n_2} ⊂ cone{n_j}
    u_lq = np.array([0.3, 2.0])      # into the cone of the neighbours
    settings = FilterSettings(GAMMA, 1.0, np.full(4, MAX_SPEED), 'roundabout')
    result = SafetyFilter(0, settings).command(X, u_lq, h, None)
    assert np.linalg.norm(result.u) > 0.5 * MAX_SPEED
    assert np.degrees(math.atan2(result.u[1], result.u[0])) == pytest.approx(-90.0, abs=1.0)
    frozen = SafetyFilter(0, dataclasses.replace(settings, deadlock='right_hand')).command(
        X, u_lq, h, None)
    assert np.linalg.norm(frozen.u) < 1e-5


def slides() -> list[tuple[np.ndarray, np.ndarray]]:
    """
    Return 64 members each with one neighbour at γ, its LQ command 80° off the neighbour.

    The neighbour in direction θ (θ over the circle), ū = 1.5 (cos(θ + 80°), sin(θ + 80°)):
    the right-hand aim a is 53° off the neighbour, its projection onto the contact's plane
    keeps 64 % of it (loss 0.36 < LOSS_START, no circulation), a slide along the neighbour
    at |a| sin 53° ≈ 0.9.
    """
    out = []
    for theta in np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False):
        n = np.array([math.cos(theta), math.sin(theta)])
        X = np.array([[0.0, 0.0], GAMMA * (1.0 + 1e-9) * n])
        out.append((X, 1.5 * np.array([math.cos(theta + math.radians(80.0)),
                                       math.sin(theta + math.radians(80.0))])))
    return out


def slide_speeds(rule: str = 'roundabout') -> np.ndarray:
    """Return |u| of every member of :func:`slides`, its rows checked (A u ≤ b exactly)."""
    speeds = []
    for X, u_lq in slides():
        member = SafetyFilter(0, FilterSettings(GAMMA, 1.0, np.full(2, MAX_SPEED), rule))
        A, b = member.pair_rows(X, 0.002)
        assert np.all(np.abs(b) < 1e-15)
        result = member.command(X, u_lq, 0.002, None)
        assert result.active and np.all(A @ result.u <= b)
        speeds.append(float(np.linalg.norm(result.u)))
    return np.array(speeds)


def test_a_member_slides_along_a_neighbour_at_gamma():
    """
    A slide along a contact (b = 0) keeps its speed: the rounding into it is removed.

    The QP's answer lies on the contact's plane to rounding, A u ≈ ±1e-20; the final
    scaling λ = min b_j / A_j u would make every positive one λ = 0 (the member stops,
    as with ``right_hand``, below). deadlock.off_contacts takes the normal part out.
    """
    speeds = slide_speeds()
    assert np.all(speeds > 0.8), speeds.min()
    stopped = slide_speeds('right_hand') < 1e-9
    assert 0 < stopped.sum() < len(stopped)     # the rounding stops some of them before


def test_without_off_contacts_slides_stop(monkeypatch):
    """Planted bug: deadlock.off_contacts does nothing: some slides are scaled to 0."""
    import team_control.numerics.safety.filter as safety_filter

    monkeypatch.setattr(safety_filter, 'off_contacts', lambda u, A, b: u)
    assert np.any(slide_speeds() < 1e-9)


def test_without_the_edge_three_neighbours_stay_frozen(monkeypatch):
    """Planted bug: only the circulation solve (no edge of the cone): the member stays at 0."""
    import team_control.numerics.safety.filter as safety_filter

    original = deadlock.circulation_aims
    monkeypatch.setattr(safety_filter, 'circulation_aims', lambda *args: original(*args)[:1])
    angles = np.radians([0.0, 100.0, 160.0])
    ring = GAMMA * (1.0 + 1e-9) * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    X = np.concatenate([[[0.0, 0.0]], ring])
    settings = FilterSettings(GAMMA, 1.0, np.full(4, MAX_SPEED), 'roundabout')
    result = SafetyFilter(0, settings).command(X, np.array([0.3, 2.0]), 0.002, None)
    assert np.linalg.norm(result.u) < 1e-5


@pytest.mark.parametrize('seed', range(40))
def test_the_edge_lies_in_the_cone(seed):
    """Random neighbour sets: in 2-D within a closed half-plane, in 3-D in an open half-space."""
    rng = np.random.default_rng(seed)
    n = 2 if seed % 2 else 3
    k = int(rng.integers(1, 7))
    axis = rng.normal(size=n)
    axis /= np.linalg.norm(axis)
    directions = []
    while len(directions) < k:
        d = rng.normal(size=n)
        d /= np.linalg.norm(d)
        if d @ axis > 0.05:          # all on one side of a plane through 0
            directions.append(d)
    N = np.array(directions)
    e = deadlock.edge(N)
    assert e is not None and np.linalg.norm(e) == pytest.approx(1.0)
    if n == 2 or np.all(N @ e <= 1e-12):
        assert np.all(N @ e <= 1e-12)      # e ∈ C: moving along e approaches no neighbour
    else:
        # the retreat: not in the polar cone, so the projection onto C is not 0
        lam = np.linalg.lstsq(N.T, e, rcond=None)[0]
        assert not (np.all(lam >= 0) and np.allclose(N.T @ lam, e))


def test_the_circulation_turns_a_pair_about_its_centre():
    """Two members at γ: their circulation directions are opposite (a turn about the midpoint)."""
    for n in (2, 3):
        d = np.zeros(n)
        d[0] = 1.0
        t_i, t_j = deadlock.tangent(d), deadlock.tangent(-d)
        assert np.allclose(t_i, -t_j) and abs(t_i @ d) < 1e-15
    up = np.array([0.0, 0.0, 1.0])       # a vertical pair turns about x instead
    assert np.allclose(deadlock.tangent(up), [0.0, 1.0, 0.0])


def test_on_time_is_the_default_and_the_rules_are_listed():
    """A safety block without ``deadlock`` gets ``on_time``; every rule stays selectable."""
    data = swap_data('antipodal_4')
    del data['safety']['deadlock']
    assert scenario_from_dict(data).safety.deadlock == 'on_time'
    assert DEADLOCK_RULES == ('on_time', 'roundabout', 'catch_up', 'right_hand', 'none')
    assert FilterSettings(GAMMA, 1.0, np.ones(2)).deadlock == 'on_time'
    data['safety']['deadlock'] = 'catch_up'
    assert scenario_from_dict(data).safety.deadlock == 'catch_up'


# ------------------------------------------------------------------ catch_up: late members

def noisy_ring(m: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the antipodal swap of ``m`` with every start moved by U(−0.001, 0.001)² noise."""
    rng = np.random.default_rng(seed)
    return _ring(m) + rng.uniform(-1e-3, 1e-3, (m, 2)), -_ring(m)


LATE = {'noisy_ring_8_1': noisy_ring(8, 1), 'noisy_ring_8_2': noisy_ring(8, 2),
        'noisy_ring_12_1': noisy_ring(12, 1)}
"""Rings that noise has broken: the roundabout frees every member, but some end late."""


def late_plan(name: str):
    """Return the plan of a :data:`LATE` swap (the tube, γ and speeds of :func:`swap_data`)."""
    SWAPS[name] = LATE[name]
    try:
        return make_plan(scenario_from_dict(swap_data(name)))
    finally:
        del SWAPS[name]


def check_safe(run, plan, sc) -> None:
    """γ kept on the exact closest approach, no containment relaxed, no QP failure, |u| ≤ r."""
    x = run.trajectory.x
    metrics = run_metrics(run.trajectory, plan.tube, sc, plan.predicted_cost, plan.method,
                          filter_counts=run.filter_log.counts())
    assert exact_closest(x) >= GAMMA
    assert metrics['containment_relaxed_steps'] == 0 and metrics['qp_failures'] == 0
    assert np.all(np.linalg.norm(x, axis=2) <= RADIUS)
    assert np.all(np.linalg.norm(run.trajectory.u, axis=2) <= MAX_SPEED)


@pytest.mark.parametrize('name', list(SWAPS))
def test_catch_up_reaches_the_targets_of_the_swaps(plans, name):
    """
    The must-show swaps under ``catch_up``: every member ends at its target, safely.

    Once the ring has turned, each member's last stretch is free, and the direct command
    d_i = (m_i − x_i)/(θ − t_k), the whole aim from the middle of the horizon on and held
    to θ, puts it at m_i exactly (numerics/safety/catch_up.py):
    the max terminal error is ~0 where the LQ (and the roundabout) ends 0.12–0.15 short.
    """
    plan = plans[name]
    run, sc = flown(plan, deadlock='catch_up')
    error = max_error(run, sc)
    before, _ = flown(plan, deadlock='roundabout')
    print(f'{name} catch_up: max terminal error {error:.2e} (roundabout '
          f'{max_error(before, sc):.4f}, LQ {lq_error(plan):.4f})')
    assert error < 1e-6
    assert error <= max_error(before, sc)
    check_safe(run, plan, sc)


@pytest.mark.parametrize('rule', ['on_time', 'catch_up'])
@pytest.mark.parametrize('name', list(LATE))
def test_a_late_member_catches_up(name, rule):
    """
    Broken rings: the roundabout ends 0.07–0.15 behind the LQ; ``catch_up`` arrives.

    The members are freed, but the crowd in the middle holds some until late, and the LQ law
    takes back only Φ(θ, t) of a delay at t (0.46 of it at t = 0.9). The catch-up aims
    at arriving on time whatever the delay: they arrive, γ kept exactly.
    """
    plan = late_plan(name)
    reference = lq_error(plan)
    late, sc = flown(plan, deadlock='roundabout')
    run, _ = flown(plan, deadlock=rule)
    print(f'{name}: {rule} {max_error(run, sc):.4f}, roundabout {max_error(late, sc):.4f}, '
          f'LQ {reference:.4f}')
    assert max_error(late, sc) > reference + SLACK
    assert max_error(run, sc) <= reference + SLACK
    check_safe(run, plan, sc)


def test_without_the_catch_up_the_late_member_stays_late(monkeypatch):
    """Planted bug: the catch-up's weight is 0 (its aim is ū_i): the broken ring ends late."""
    monkeypatch.setattr(catch_up, 'weight', lambda remaining, span: 0.0)
    plan = late_plan('noisy_ring_8_1')
    run, sc = flown(plan, deadlock='catch_up')
    assert max_error(run, sc) > lq_error(plan) + SLACK


def test_the_catch_up_aim():
    """
    The aim: ū_i itself where w = 0, the blend, then the direct command.

    θ = 1 on 500 steps, s = θ − t_k: w = 0 for s ≥ S_START (at t_0 when S_START = 1),
    (S_START − s)/(S_START − S_FULL) between, 1 for s ≤ S_FULL; at the last step the aim
    (m − x)/h takes the member to m in one held step.
    """
    t = np.linspace(0.0, 1.0, 501)
    one = catch_up.CatchUp(np.array([1.0, 2.0]), t)
    x, u_lq = np.array([0.5, 0.5]), np.array([0.3, -0.1])
    before = max(0, int(round(500 * (1.0 - catch_up.S_START))) - 1)   # s ≥ S_START
    assert one.aim(0, x, u_lq) is u_lq and one.aim(before, x, u_lq) is u_lq
    middle = 0.5 * (catch_up.S_START + catch_up.S_FULL)
    k = int(round(500 * (1.0 - middle)))
    s = 1.0 - t[k]
    w = (catch_up.S_START - s) / (catch_up.S_START - catch_up.S_FULL)
    assert w == pytest.approx(0.5, abs=0.01)
    assert np.allclose(one.aim(k, x, u_lq), (1 - w) * u_lq + w * (one.target - x) / s)
    k = int(round(500 * (1.0 - catch_up.S_FULL))) + 1
    assert np.allclose(one.aim(k, x, u_lq), (one.target - x) / (1.0 - t[k]))
    last = one.aim(499, x, u_lq)
    assert np.allclose(x + (t[500] - t[499]) * last, one.target)
    assert catch_up.catch_up_of('roundabout', one.target, t) is None
    assert catch_up.catch_ups('catch_up', np.eye(2), t)[1].target.tolist() == [0.0, 1.0]


def test_an_answer_that_is_the_aim_counts_as_the_filters():
    """A member alone takes the aim itself; it is not ū_i, so the result is marked active."""
    t = np.linspace(0.0, 1.0, 501)
    one = catch_up.CatchUp(np.array([0.05, 0.0]), t)     # 1.25 < r at step 480
    member = SafetyFilter(0, FilterSettings(GAMMA, 1.0, np.full(1, MAX_SPEED), 'catch_up'))
    X, u_lq = np.zeros((1, 2)), np.array([0.1, 0.0])
    early = one.command(0, X[0], u_lq, lambda aim: member.command(X, aim, 0.002, None))
    assert not early.active and np.array_equal(early.u, u_lq)
    late = one.command(480, X[0], u_lq, lambda aim: member.command(X, aim, 0.002, None))
    assert late.active and np.allclose(late.u, (one.target - X[0]) / (1.0 - t[480]))


# ------------------------------------------------------ on_time: the catch-up of late members

def test_without_the_gate_on_time_is_the_roundabout_and_ends_late(monkeypatch):
    """Planted bug: ``on_time``'s gate g always 0 (no member is ever late): the ring ends late."""
    monkeypatch.setattr(catch_up.CatchUp, 'late', lambda self, k, x, team: 0.0)
    plan = late_plan('noisy_ring_8_1')
    run, sc = flown(plan, deadlock='on_time')
    before, _ = flown(plan, deadlock='roundabout')
    assert np.array_equal(run.trajectory.x, before.trajectory.x)
    assert max_error(run, sc) > lq_error(plan) + SLACK


def test_the_shadow_is_the_lq_path(plans):
    """
    ``on_time``'s shadow x̂_i, flown from the start by the member's own rows, is its LQ path.

    Independent of the shadow's loop: the closed loop of ``simulate`` with ``filter: none``
    (the team law U = −(K X + k) on the whole stacked state); κ = 0 here, so member i's rows
    do not read the others and the shadow is exact.
    """
    plan = plans['antipodal_8']
    lq, sc = flown(plan, filter='none')
    x = lq.trajectory.x
    for i in range(len(sc.targets)):
        one = catch_up.catch_up_of('on_time', sc.targets[i], plan.gains.t,
                                   plan.gains.member(i), GAMMA)
        assert one is not None
        shadow = np.array([one.nominal(k, x[0, i], x[0]) for k in range(len(x))])
        assert np.allclose(shadow, x[:, i], rtol=0.0, atol=1e-12)
        assert one.late(0, x[0, i], x[0]) == 0.0


def test_the_gate_of_a_late_member():
    """The gate: g = 0 up to LATE_START γ behind the shadow, 1 from LATE_FULL γ, linear between."""
    plan = make_plan(scenario_from_dict(swap_data('antipodal_4')))
    sc = plan.scenario
    one = catch_up.catch_up_of('on_time', sc.targets[0], plan.gains.t, plan.gains.member(0),
                               GAMMA)
    assert one is not None and catch_up.catch_up_of('catch_up', sc.targets[0],
                                                    plan.gains.t).gains is None
    X = np.asarray(sc.starts, dtype=float)
    k = 300
    at = one.nominal(k, X[0], X).copy()
    side = np.array([0.6, 0.8])
    mid = 0.5 * (catch_up.LATE_START + catch_up.LATE_FULL)
    for behind, g in ((0.0, 0.0), (0.99 * catch_up.LATE_START, 0.0), (mid, 0.5),
                      (catch_up.LATE_FULL, 1.0), (3.0, 1.0)):
        assert one.late(k, at + behind * GAMMA * side, X) == pytest.approx(g, abs=1e-9)
    u_lq = np.array([0.3, -0.1])
    assert one.aim(k, at, u_lq, X) is u_lq          # on its shadow: the LQ command itself
    s = 1.0 - plan.gains.t[k]
    x = at + catch_up.LATE_FULL * GAMMA * side
    assert np.allclose(one.aim(k, x, u_lq, X), (sc.targets[0] - x) / s)  # w = g = 1 here
    one.restart()
    assert not one.shadow


def test_a_member_alone_flies_the_lq_under_on_time():
    """
    An unblocked member flies ū_i exactly under ``on_time`` (J = J_LQ); ``catch_up`` does not.

    One member of the swap of 4, alone in the disc: no pair rows, the LQ inside the tube and
    the speed ball, so its shadow is where it is on every step (g = 0, the aim is ū_i).
    """
    data = swap_data('antipodal_4')
    data['members'] = data['members'][:1]
    plan = make_plan(scenario_from_dict(data))
    lq, sc = flown(plan, filter='none')
    run, _ = flown(plan, deadlock='on_time')
    eager, _ = flown(plan, deadlock='catch_up')
    assert np.array_equal(run.trajectory.x, lq.trajectory.x)
    assert not np.any(run.filter_log.active)
    assert max_error(eager, sc) < 1e-9 < max_error(run, sc)      # catch_up leaves the LQ
