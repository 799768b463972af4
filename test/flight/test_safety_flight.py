"""
The safety filter in flight, and the pose-age bound of realtime flights.

The controllers' SafetyFilter against ``simulate``'s:

* Lockstep ``fly`` (every node its own process, or the controllers composed; a bag) with
  the filter equals ``simulate_plan`` bit for bit in 3-D, on any BLAS kernel; the filter
  counts read back from the bag equal simulate's.
* A controller whose solver raises, fails or answers NaN commands zero velocity, counts
  the failure on /diagnostics and logs it once; the flight goes on.
* Realtime: the filter keeps γ; a controller killed mid-flight (its UAV stopped by the
  simulator's command timeout) is avoided by the others, which would otherwise fly
  through it.
* The pose-age bound (pure numerics): positions off by up to r_j·a each, margin a.
  A plain inflation γ → γ + (r_i + r_j)·a of the pair rows would not keep the true
  distances ≥ γ (the two counterexamples below, found against it: POSE_AGE); the
  filter's robust rows (SafetyFilter.robust_rows) do, on random and on those worst
  cases, and so does an independent bisection on the same rows (robust_scale).

Flights use copies of the shipped scenarios with 200 steps (support/scenario_files.py), so
each takes a few seconds. Networking: the session's localhost-only domain (conftest.py).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import time

import numpy as np
import pytest
from support.flights import (cli, killed_member_steps, read_pids, start_cli, stop_bound_steps,
                             stop_process, wait_for_line)
from support.scenario_files import offline_run, scenario_copy
from team_control.numerics.closed_loop import simulate_plan, wire_of
from team_control.numerics.evaluation.metrics import run_metrics
from team_control.numerics.plan import make_plan
from team_control.numerics.safety import filter as safety_filter
from team_control.numerics.safety.filter import FilterSettings, SafetyFilter
from team_control.scenario_loader import load_scenario
import yaml

SAFETY = {'filter': 'barrier', 'max_speed': 3.0}
STEPS = 200

SAME_ARITHMETIC = (
    'a lockstep flight with the filter must equal simulate bit for bit: both compute the '
    'command of every member from the same positions (read back from metres: Wire.seen), with '
    'the same member rows and the same filter, and move by the same commands (read back from '
    'm/s: Wire.applied). A gap means one side computes differently. Causes of gaps seen before: '
    '(1) simulate took row i of the team product K_k X (OpenBLAS: last-bit differences); '
    '(2) positions round-tripped through metres on the flight side only: 1-ulp differences, '
    'which the filter (not smooth: an active set) turned into 1e-9 command differences that '
    'crossed a 1e-9 tolerance under OpenBLAS Haswell kernels but not SkylakeX ones.')

POSE_AGE = (   # why the filter uses robust rows, not an inflated gamma
    'the inflation gamma -> gamma + (r_i + r_j) a of the pair rows does not hold (13) for '
    'positions off by up to r_j a: the direction of d_ij is off by up to delta / |d_ij|, '
    'delta = (r_i + r_j) a, so a member moving across its own view of d_ij truly approaches '
    'faster than its row allows, by up to delta |u_i| / |d_ij|; and between gamma and '
    'gamma + delta the rows (b = 0) only forbid approaching in the view. Robust rows hold '
    'it: see test_robust_pair_rows_keep_gamma_for_aged_positions')


def safety_copy(directory: Path, source: str, steps: int = STEPS, **flight: object) -> Path:
    """Write a copy of config/``source`` with ``steps`` and SAFETY (filter on, max speed 3)."""
    return scenario_copy(directory, source, steps=steps, safety=SAFETY, **flight)


# -- the pose-age bound (numerics only) ----------------------------------------------------

GAMMA, H, SPEED = 0.05, 0.005, 3.0


def closest(d: np.ndarray, delta: np.ndarray, h: float) -> float:
    """Return min over s in [0, h] of |d + s delta| (a pair's exact distance over a held step)."""
    dd = float(delta @ delta)
    s = 0.0 if dd == 0.0 else float(np.clip(-(d @ delta) / dd, 0.0, h))
    return float(np.linalg.norm(d + s * delta))


def true_min_distance(X: np.ndarray, U: np.ndarray, h: float) -> float:
    """Return the smallest true distance of any pair over the step (positions X, commands U)."""
    m = len(X)
    return min(closest(X[i] - X[j], U[i] - U[j], h) for i in range(m) for j in range(i + 1, m))


def random_case(rng: np.random.Generator, m: int, n: int, a: float
                ) -> tuple[np.ndarray, list[np.ndarray]] | None:
    """
    Return true positions (all pairs ≥ γ, some near) and each member's view, off by ≤ r·a.

    None when no placement is found.
    """
    spread = (GAMMA + 3 * H * SPEED + 2 * SPEED * a) * 0.8
    for _ in range(1000):
        X = rng.uniform(-1.0, 1.0, (m, n)) * spread
        d = np.linalg.norm(X[:, None] - X[None], axis=-1)[np.triu_indices(m, 1)]
        if d.min() >= GAMMA:
            break
    else:
        return None
    views = []
    for _ in range(m):
        E = rng.normal(size=(m, n))
        E *= SPEED * a * rng.choice([1.0, rng.uniform()], size=(m, 1)) / np.linalg.norm(
            E, axis=1, keepdims=True)
        views.append(X + E)
    return X, views


def aimed_command(rng: np.random.Generator, X: np.ndarray, i: int) -> np.ndarray:
    """Return an LQ-like command of member i, twice its speed limit: at a neighbour or anywhere."""
    j = int(rng.integers(len(X)))
    u = X[j] - X[i] if j != i else rng.normal(size=X.shape[1])
    return 2.0 * SPEED * u / np.linalg.norm(u)


def test_exact_positions_keep_gamma_over_the_step():
    """Exact positions (a = 0, lockstep): every true distance stays ≥ γ over the step."""
    rng = np.random.default_rng(3)
    worst = np.inf
    for case in range(600):
        m, n = 2 + case % 3, 2 + case % 2
        X, _ = random_case(rng, m, n, 0.0)
        settings = FilterSettings(GAMMA, 1.0, np.full(m, SPEED))
        U = np.array([SafetyFilter(i, settings).command(X, aimed_command(rng, X, i), H, None).u
                      for i in range(m)])
        worst = min(worst, true_min_distance(X, U, H))
    print(f'a = 0: worst true distance {worst / GAMMA:.12f} γ over 600 cases')
    assert worst >= GAMMA * (1 - 1e-12)


def test_pose_age_margin_keeps_gamma_for_perturbed_positions():
    """
    Positions off by up to r_j·a in each member's view, margin = a: true distances stay ≥ γ.

    2-4 members in 2-D, a = h/4 and a = h, 2000 random cases each. With the plain
    inflation of γ (before the robust rows) 11 of the 4000 cases came closer than γ (the
    worst to 0.935 γ), see POSE_AGE.
    """
    rng = np.random.default_rng(1)
    violations, worst = 0, np.inf
    for a in (H / 4, H):
        for case in range(2000):
            m = 2 + case % 3
            X, views = random_case(rng, m, 2, a)
            settings = FilterSettings(GAMMA, 1.0, np.full(m, SPEED), deadlock='none')
            U = np.array([SafetyFilter(i, settings).command(views[i], aimed_command(rng, X, i),
                                                            H, None, margin=a).u
                          for i in range(m)])
            d = true_min_distance(X, U, H)
            violations += d < GAMMA * (1 - 1e-12)
            worst = min(worst, d)
    print(f'{violations} of 4000 cases below γ; worst {worst / GAMMA:.4f} γ')
    assert violations == 0


def counterexample(kind: str) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], str,
                                       float]:
    """
    Return (true X, views, LQ commands, deadlock rule, a) of a documented counterexample.

    ``band``: a = h (the realtime default); member 1 stopped at true distance γ; both
    views (one snapshot) see it √(γ² + (2ra)²) away, rotated: member 0's row only forbids
    approaching in that view, it turns right (the deadlock rule) and truly comes to
    0.884 γ. ``views``: a = h/4; true distance γ + 2ra; each member's view sees
    0.0641 > γ + 2ra, tilted by ±30° of perturbation; both slide the same way across
    their views and truly approach each other, to 0.9906 γ.
    """
    if kind == 'band':
        a = H
        ra = SPEED * a
        X = np.array([[0.0, 0.0], [GAMMA, 0.0]])
        view = X + np.array([[0.0, -ra], [0.0, ra]])
        return X, [view, view], [np.array([6.0, 0.0]), np.zeros(2)], 'right_hand', a
    a = H / 4
    ra = SPEED * a
    X = np.array([[0.0, 0.0], [GAMMA + 2 * ra, 0.0]])
    t = np.radians(30.0)
    e0, e1 = ra * np.array([-np.cos(t), np.sin(t)]), ra * np.array([np.cos(t), -np.sin(t)])
    views = [X + np.array([e0, e1]), X + np.array([[e0[0], -e0[1]], [e1[0], -e1[1]]])]
    u = [6.0 * np.array([np.cos(np.radians(d)), np.sin(np.radians(d))]) for d in (60.0, 120.0)]
    return X, views, u, 'none', a


@pytest.mark.parametrize('kind', ['band', 'views'])
def test_pose_age_margin_on_the_worst_cases(kind):
    """The two counterexamples of :func:`counterexample` (against an inflated γ) keep γ."""
    X, views, u_lq, rule, a = counterexample(kind)
    settings = FilterSettings(GAMMA, 1.0, np.full(2, SPEED), deadlock=rule)
    U = np.array([SafetyFilter(i, settings).command(views[i], u_lq[i], H, None, margin=a).u
                  for i in range(2)])
    for view in views:      # every position within r·a of the truth
        assert np.all(np.linalg.norm(view - X, axis=1) <= SPEED * a * (1 + 1e-12))
    d = true_min_distance(X, U, H)
    print(f'{kind}: true distance {d / GAMMA:.4f} γ (views see '
          f'{[round(float(np.linalg.norm(v[0] - v[1])), 5) for v in views]})')
    assert d >= GAMMA * (1 - 1e-12)


def robust_scale(view: np.ndarray, i: int, target: np.ndarray, a: float, rate: float = 1.0
                 ) -> np.ndarray:
    """
    Scale ``target`` into the robust rows of member i (bisection on λ ∈ [0, 1]).

    The robust half-row of pair ij, with d̂ = x̂_i − x̂_j in i's view, δ = (r_i + r_j)·a
    and b_low = max(|d̂| − δ, 0)² − γ² (≤ the true b_ij):

        d̂ᵀu − δ|u| ≥ −α·max(b_low, 0) / (4h),   and |u| ≤ r_i.

    It holds dᵀu ≥ d̂ᵀu − δ|u| for the true d, so the two halves sum to the exact rows
    of docs/safety.md §2 for the true positions; it is convex and contains u = 0.
    """
    m = len(view)

    def ok(u: np.ndarray) -> bool:
        if np.linalg.norm(u) > SPEED:
            return False
        for j in range(m):
            if j == i:
                continue
            d = view[i] - view[j]
            delta = 2 * SPEED * a
            low = max(np.linalg.norm(d) - delta, 0.0) ** 2 - GAMMA ** 2
            if d @ u - delta * np.linalg.norm(u) < -rate * max(low, 0.0) / (4 * H):
                return False
        return True

    lo, hi = 0.0, 1.0
    if ok(target):
        return target
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid * target) else (lo, mid)
    return lo * target


def test_robust_pair_rows_keep_gamma_for_aged_positions():
    """
    The robust rows of :func:`robust_scale` keep every true distance ≥ γ (2-D and 3-D).

    On random cases (commands at the boundary of the robust set, every view off by up to
    r·a) and on the two counterexamples of the filter's inflation.
    """
    rng = np.random.default_rng(2)
    worst = np.inf
    for a in (H / 4, H, 3 * H):
        for case in range(400):
            m, n = 2 + case % 3, 2 + case % 2
            X, views = random_case(rng, m, n, a)
            U = np.array([robust_scale(views[i], i, aimed_command(rng, X, i), a)
                          for i in range(m)])
            worst = min(worst, true_min_distance(X, U, H))
    for kind in ('band', 'views'):
        X, views, u_lq, _, a = counterexample(kind)
        U = np.array([robust_scale(views[i], i, u_lq[i], a) for i in range(2)])
        worst = min(worst, true_min_distance(X, U, H))
    print(f'robust rows: worst true distance {worst / GAMMA:.12f} γ')
    assert worst >= GAMMA * (1 - 1e-12)


def test_filter_with_one_age_per_member_keeps_gamma():
    """
    ``margin`` as one age per member (a lost member's grows): true distances stay ≥ γ.

    Each member's view of member j is off by up to r·a_j (a_j its own age); member i's
    filter gets the ages array. With equal ages it answers as with the one scalar age.
    """
    rng = np.random.default_rng(5)
    worst = np.inf
    for case in range(300):
        m, n = 2 + case % 3, 2 + case % 2
        ages = rng.choice([0.0, H / 2, H, 4 * H], size=m)
        X, _ = random_case(rng, m, n, float(ages.max()))
        settings = FilterSettings(GAMMA, 1.0, np.full(m, SPEED))
        U = []
        for i in range(m):
            if case % 2:    # random errors within r·a_j
                E = rng.normal(size=(m, n))
                E *= (SPEED * ages * rng.uniform(size=m))[:, None] / np.linalg.norm(
                    E, axis=1, keepdims=True)
            else:           # the worst: every other member looks r·a_j farther away than it is
                away = X - X[i]
                away[i] = X[i] - X[(i + 1) % m]
                E = SPEED * ages[:, None] * away / np.linalg.norm(away, axis=1, keepdims=True)
            view = X + E
            result = SafetyFilter(i, settings).command(view, aimed_command(rng, X, i), H, None,
                                                       ages)
            U.append(result.u)
            u_lq = aimed_command(rng, X, i)
            scalar = SafetyFilter(i, settings).command(view, u_lq, H, None, H)
            equal = SafetyFilter(i, settings).command(view, u_lq, H, None, np.full(m, H))
            assert np.array_equal(scalar.u, equal.u)
        worst = min(worst, true_min_distance(X, np.array(U), H))
    print(f'per-member ages: worst true distance {worst / GAMMA:.12f} γ')
    assert worst >= GAMMA * (1 - 1e-12)


@pytest.mark.ros
@pytest.mark.parametrize('lockstep', [False, True], ids=['realtime', 'lockstep'])
def test_a_controller_gives_its_filter_each_members_pose_age(context, tmp_path, lockstep):
    """
    The margin a controller's filter gets is the poses' age in plan time (module docstring).

    Realtime: the lead-point filter (docs/safety.md §6) with one age per member, each
    member's actual age at the command (pose_age_bound 0): a member whose latest pose is
    0.3 s old gets ≥ 0.3 s (over time_scale), the fresh ones a quarter of a period (their
    age, more if a slow machine made it larger); each row's δ_ij = r_j (a_j + H) holds the
    hold H besides: the vehicle's command_timeout (the default 0.1 s; the own reach r_i H
    says which H the rows took), while the rows' rate keeps h. Lockstep: pose_age_bound,
    one for all (0 here). The poses go in as CDR through the node's own callback; the
    filter's answer is not looked at.
    """
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray, Header
    from team_control.contract import cdr
    from team_control.ros import topics
    from team_control.ros.controller_node import UavController
    from team_control.ros.plan_codec import encode_gains, encode_tube

    plan = make_plan(load_scenario(safety_copy(tmp_path, 'paper_fig1.yaml', steps=400)))
    names = plan.scenario.names
    node = UavController(namespace=f'/{names[0]}', context=context, parameter_overrides=[
        Parameter('member', value=names[0]), Parameter('lockstep', value=lockstep),
        Parameter('pose_source', value='members')])
    try:
        for msg, callback in ((encode_gains(plan, 0), node.on_gains),
                              (encode_tube(plan), node.on_tube)):
            callback(deserialize_message(serialize_message(msg), Float64MultiArray))
        assert node.core.ready and node.core.seat.safety is not None
        period_ns, scale = node.core.units.period_ns, node.core.units.time_scale
        step = 100
        start_ns = node.now_ns() - step * period_ns - period_ns // 4
        start = Header(frame_id=plan.plan_id)
        start.stamp.sec, start.stamp.nanosec = divmod(start_ns, 10**9)
        node.on_flight_start(start)
        margins, deltas = [], []
        command, lead_command = node.core.seat.safety.command, node.core.seat.safety.lead_command

        def spy(X, u_lq, h, tube, margin):
            margins.append(np.array(margin, dtype=float))
            return command(X, u_lq, h, tube, margin)

        def lead_spy(P, u_lq, h, tube, need, delta, own_reach, push=0.0):
            deltas.append((np.array(delta, dtype=float), h, own_reach))
            return lead_command(P, u_lq, h, tube, need, delta, own_reach, push)

        node.core.seat.safety.command, node.core.seat.safety.lead_command = spy, lead_spy
        old = len(names) - 1        # not the node's own member
        stale_ns = 0 if lockstep else int(0.3e9)    # lockstep: one complete step
        X0 = plan.scenario.starts
        before_ns = node.now_ns()
        for i in (old, *[j for j in range(len(names)) if j != old]):
            stamp_ns = start_ns + node.core.units.stamp_ns(step) - (stale_ns if i == old else 0)
            node.on_pose(names[i], cdr.encode(cdr.pose_stamped(
                stamp_ns, topics.WORLD_FRAME, node.core.units.metres(X0[i]))))
        after_ns = node.now_ns()
    finally:
        node.destroy_node()
    if lockstep:
        assert margins and all(margin.shape == () and margin == 0.0 for margin in margins)
        return
    assert not margins and len(deltas) == 1
    delta, rate_h, own_reach = deltas[0]
    r = plan.scenario.max_speeds
    assert rate_h == plan.scenario.horizon.dt
    hold = own_reach / r[0]         # H, from the own reach r_i H
    assert hold == pytest.approx(0.1 / scale, rel=1e-12)     # command_timeout's default
    margin = (delta / r - hold) * scale     # a_j back to seconds of flight time
    assert margin.shape == (len(names),)
    fresh_ns = start_ns + node.core.units.stamp_ns(step)
    fresh = np.delete(margin, old)      # a quarter of a period old (more if slow)
    assert np.all(fresh >= (before_ns - fresh_ns) / 1e9 - 1e-9)
    assert np.all(fresh <= (after_ns - fresh_ns) / 1e9 + 1e-9)
    stale = fresh_ns - stale_ns
    assert (before_ns - stale) / 1e9 - 1e-9 <= margin[old] <= (after_ns - stale) / 1e9 + 1e-9
    assert margin[old] >= 0.3


@pytest.mark.ros
def test_a_realtime_controller_of_lagging_vehicles_floors_ages_and_watches_its_vehicle(
        context, tmp_path):
    """
    Vehicles that lag: the age floor, the velocities, the tracking watch.

    A plan whose vehicles lag (τ 0.2 s) with poses up to 20 ms late, and a controller
    given ``pose_age_bound`` 5 ms: the bound is raised to the declared 20 ms (per member
    floor 0.02 s / time_scale). Without every member's /<member>/velocity it does not
    command; with them its filter gets the lead points p_j = x_j + τ_j v_j (its own moved
    by nothing: no command in flight yet), and /diagnostics shows its tracking error τ|v|
    against the bound τ r, WARN once a velocity leaves it (the vehicle is not behaving as
    declared).
    """
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray, Header
    from team_control.contract import cdr
    from team_control.ros import topics
    from team_control.ros.controller_node import UavController
    from team_control.ros.plan_codec import encode_gains, encode_tube

    path = safety_copy(tmp_path, 'paper_fig1.yaml', steps=400)
    data = yaml.safe_load(path.read_text())
    data['vehicle'] = {'velocity_time_constant': 0.2, 'pose_latency': 0.02}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    plan = make_plan(load_scenario(path))
    sc = plan.scenario
    names = sc.names
    node = UavController(namespace=f'/{names[0]}', context=context, parameter_overrides=[
        Parameter('member', value=names[0]), Parameter('lockstep', value=False),
        Parameter('pose_source', value='members'), Parameter('pose_age_bound', value=0.005)])
    try:
        for msg, callback in ((encode_gains(plan, 0), node.on_gains),
                              (encode_tube(plan), node.on_tube)):
            callback(deserialize_message(serialize_message(msg), Float64MultiArray))
        scale = node.core.units.time_scale
        assert node.core.ready and node.core.seat.lead is not None and node.core.needs_velocity
        assert np.array_equal(node.core.seat.age_floor, np.full(len(names), 0.02 / scale))
        tau = 0.2 / scale
        bound = tau * float(sc.max_speeds[0])
        assert node.core.seat.tracking.bound == bound and node.core.seat.tracking.tau == tau
        seen = []
        lead_command = node.core.seat.safety.lead_command

        def spy(P, u_lq, h, tube, need, delta, own_reach, push=0.0):
            seen.append(np.array(P))
            return lead_command(P, u_lq, h, tube, need, delta, own_reach, push)

        node.core.seat.safety.lead_command = spy
        step = 100
        period_ns = node.core.units.period_ns
        start_ns = node.now_ns() - step * period_ns - period_ns // 4
        start = Header(frame_id=plan.plan_id)
        start.stamp.sec, start.stamp.nanosec = divmod(start_ns, 10**9)
        node.on_flight_start(start)
        stamp_ns = start_ns + node.core.units.stamp_ns(step)
        X0 = sc.starts
        V = np.array([[0.5, 0.0], [0.0, -1.0], [1.0, 1.0]])        # plan units / plan time
        for i, name in enumerate(names):
            node.on_pose(name, cdr.encode(cdr.pose_stamped(stamp_ns, topics.WORLD_FRAME,
                                                           node.core.units.metres(X0[i]))))
        assert not seen and node.core.commands == 0         # no velocities yet: no command
        for i, name in enumerate(names):
            node.on_velocity(name, cdr.encode(cdr.twist_stamped(
                cdr.stamp(stamp_ns), topics.WORLD_FRAME, node.core.units.velocity(V[i]))))
        node.core.command(step)
        assert len(seen) == 1 and node.core.commands == 1
        assert np.allclose(seen[0], X0 + tau * V, rtol=0, atol=1e-12)
        node.publish_diagnostics()
        tracking = node.core.seat.tracking
        assert tracking.outside == 0 and tracking.max_error == pytest.approx(tau * 0.5)
        fast = np.array([1.2 * float(sc.max_speeds[0]), 0.0])   # beyond r: not as declared
        node.on_velocity(names[0], cdr.encode(cdr.twist_stamped(
            cdr.stamp(stamp_ns + node.core.units.period_ns), topics.WORLD_FRAME,
            node.core.units.velocity(fast))))
        node.core.command(step + 1)
        assert node.core.seat.tracking.outside == 1
        assert tracking.values()['vehicle.tracking_error'] == pytest.approx(tau * fast[0])
        # standing still far from its target for 13 control periods (from the pose of step
        # 100 to that of step 113): a stall, WARN
        period = node.core.units.period_ns
        for k in range(2, 14):
            for i, name in enumerate(names):
                node.on_pose(name, cdr.encode(cdr.pose_stamped(
                    stamp_ns + k * period, topics.WORLD_FRAME, node.core.units.metres(X0[i]))))
            node.core.command(step + k)
        assert node.core.stall is not None
        assert node.core.stall.current == pytest.approx(13 * sc.horizon.dt)
        assert node.core.stall.longest == node.core.stall.current
    finally:
        node.destroy_node()


# -- lockstep flights equal simulate -----------------------------------------------------------


@pytest.mark.ros
@pytest.mark.kernel
@pytest.mark.parametrize('deployment', ['separate', 'composed'])
def test_lockstep_fly_with_the_filter_equals_simulate(installed, tmp_path, deployment):
    """
    ``fly`` (lockstep) with the filter equals ``simulate_plan``, in both deployments.

    ``separate``: every node its own process; ``composed`` (``--compose``): the controller
    nodes in one process (each still its own subscriptions, filter and publisher).

    The filter is active on many member-steps (not vacuous); the bag's filter counts
    (the controllers' final /diagnostics) and the steps with /<member>/cmd_vel_nominal
    equal simulate's filter log. The trajectories are bit-identical (SAME_ARITHMETIC).

    In 3-D (swarm3d, 8 members), where the filter binds on most steps; the 2-D filter through
    processes is test/flight/test_fly.py's paper_fig1 (its shipped filter), and in process
    test/ros/test_nodes.py.
    """
    from team_control.records.bag import read_flight

    source = 'swarm3d.yaml'
    scenario = safety_copy(tmp_path, source)
    run, plan = offline_run(scenario)
    log = run.filter_log
    out = tmp_path / 'fly'
    start = time.monotonic()
    flown = cli(['fly', scenario, '-o', out, '--no-figures']
                + (['--compose'] if deployment == 'composed' else []), installed.env())
    print(flown.stdout, f'fly took {time.monotonic() - start:.1f} s')
    assert flown.returncode == 0, flown.stdout[-3000:] + flown.stderr[-3000:]
    bag = read_flight(out / 'bag')
    assert bag.complete, bag.problem
    metrics = json.loads((out / 'metrics.json').read_text())
    expected = run_metrics(run.trajectory, plan.tube, plan.scenario, plan.predicted_cost,
                           plan.method, plan.plan_id, log.counts())
    assert metrics['safety_filter'] == expected['safety_filter'] == 'barrier'
    assert log.active.sum() > 50 and log.active.any(axis=0).all()   # every member filtered
    for key in ('filter_active_steps', 'containment_relaxed_steps', 'qp_failures'):
        assert metrics[key] == expected[key], key
    assert np.array_equal(bag.filter_active, log.active)
    assert set(bag.controllers) == set(plan.scenario.names)
    assert all(status['final'] == 'True' for status in bag.controllers.values())
    assert metrics['separation_ok'] and metrics['min_pairwise_distance'] >= 0.05
    assert 'filter_solve_us' in metrics['flight']
    assert metrics['flight']['controllers'] == deployment
    pids = json.loads((out / 'logs' / 'pids.json').read_text())['processes']
    controllers = sorted(name for name in pids if 'controller' in name)
    assert controllers == (['uav_controllers'] if deployment == 'composed' else
                           [f'controller_{name}' for name in plan.scenario.names])
    # the same arithmetic by construction (numerics/core/wire.py): simulate reads its positions
    # back from metres and its commands back from m/s, as the nodes do, so the flight is
    # bit-identical to it whatever the CPU and BLAS kernel (SAME_ARITHMETIC)
    seen = wire_of(plan.scenario).seen(run.trajectory.x)
    dx = float(np.max(np.abs(bag.trajectory.x - seen)))
    print(f'{source}: max |Δx| bag vs simulate = {dx:.3g}; filter active on '
          f'{metrics["filter_active_steps"]} member-steps; max |u − u_LQ| '
          f'{metrics["max_filter_deviation"]:.6g} vs {expected["max_filter_deviation"]:.6g}')
    assert np.array_equal(bag.trajectory.x, seen), SAME_ARITHMETIC
    assert metrics['max_filter_deviation'] == expected['max_filter_deviation']


def catch_up_swap(directory: Path, steps: int = STEPS, rule: str = 'catch_up') -> Path:
    """
    Write the antipodal swap of 6 (ring radius 0.4, γ 0.1, a stationary disc) under ``rule``.

    The review's swap of test/numerics/safety/test_liveness.py on ``steps`` steps:
    ``catch_up`` takes every member to its target, where the LQ ends 0.14 short; ``on_time``
    (the default) flies the LQ where no member is late and ends as the LQ does.
    """
    a = 2.0 * np.pi * np.arange(6) / 6
    ring = 0.4 * np.stack([np.cos(a), np.sin(a)], axis=1)
    path = directory / f'{rule}_swap.yaml'
    path.write_text(yaml.safe_dump({
        'name': 'catch_up_swap', 'dimension': 2,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': steps}, 'omega': 0.1,
        'min_separation': 0.1,
        'members': [{'name': f'uav{i + 1}', 'start': ring[i].tolist(),
                     'target': (-ring[i]).tolist(), 'beta': 1.0} for i in range(6)],
        'kappa': [],
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': [0.0, 0.0], 'shape': [[0.36, 0.0], [0.0, 0.36]]},
            {'t': 1.0, 'center': [0.0, 0.0], 'shape': [[0.36, 0.0], [0.0, 0.36]]}]},
        'safety': {'filter': 'barrier', 'max_speed': 3.0, 'rate': 1.0, 'deadlock': rule},
        'flight': {'time_scale': 4.0, 'length_scale': 10.0, 'altitude': 50.0}},
        sort_keys=False))
    return path


@pytest.mark.ros
def test_lockstep_fly_with_the_catch_up_equals_simulate(installed, tmp_path):
    """
    ``deadlock: catch_up`` in the controllers: a lockstep flight is ``simulate`` bit for bit.

    Each controller takes its target from its gains label and blends its aim as
    ``simulate``'s TeamSafety does (numerics/safety/catch_up.py, the same operations): the bag's
    trajectory equals simulate's, and both end at the targets (the LQ 0.14 short).
    """
    scenario = catch_up_swap(tmp_path)
    run, plan = offline_run(scenario)
    targets = plan.scenario.targets
    assert np.linalg.norm(run.trajectory.x[-1] - targets, axis=1).max() < 1e-9
    metrics = fly_lockstep_as(run, plan, scenario, installed, tmp_path)
    assert max(metrics['terminal_error']) < 1e-6 and metrics['separation_ok']


def fly_lockstep_as(run, plan, scenario: Path, installed, tmp_path: Path) -> dict:
    """Fly ``scenario`` in lockstep, check its bag is simulate's ``run`` bit for bit: metrics."""
    from team_control.records.bag import read_flight

    out = tmp_path / 'fly'
    flown = cli(['fly', scenario, '-o', out, '--no-figures'], installed.env())
    assert flown.returncode == 0, flown.stdout[-3000:] + flown.stderr[-3000:]
    bag = read_flight(out / 'bag')
    assert bag.complete, bag.problem
    seen = wire_of(plan.scenario).seen(run.trajectory.x)
    assert np.array_equal(bag.trajectory.x, seen), SAME_ARITHMETIC
    assert np.array_equal(bag.filter_active, run.filter_log.active)
    return json.loads((out / 'metrics.json').read_text())


def lq_error_of(scenario: Path, directory: Path) -> float:
    """Return the LQ's max terminal error: ``scenario`` flown by simulate with ``filter: none``."""
    data = yaml.safe_load(scenario.read_text())
    data['safety']['filter'] = 'none'
    lq_path = directory / 'lq.yaml'
    lq_path.write_text(yaml.safe_dump(data, sort_keys=False))
    lq, plan = offline_run(lq_path)
    return float(np.linalg.norm(lq.trajectory.x[-1] - plan.scenario.targets, axis=1).max())


@pytest.mark.ros
def test_lockstep_fly_on_time_equals_simulate(installed, tmp_path):
    """
    ``deadlock: on_time`` (the default) in the controllers: a lockstep flight is ``simulate``.

    Each controller flies its own LQ shadow from its first step (numerics/safety/catch_up.py, its
    gains rows and the positions it holds, the same operations as simulate's TeamSafety):
    the bag's trajectory equals simulate's bit for bit, and it arrives (≤ the LQ's + 0.05).
    """
    scenario = catch_up_swap(tmp_path, rule='on_time')
    run, plan = offline_run(scenario)
    metrics = fly_lockstep_as(run, plan, scenario, installed, tmp_path)
    assert max(metrics['terminal_error']) <= lq_error_of(scenario, tmp_path) + 0.05
    assert metrics['separation_ok']


@pytest.mark.ros
@pytest.mark.realtime
def test_realtime_flight_on_time_keeps_gamma(installed, tmp_path):
    """
    The swap of 6 in real time under ``on_time`` (lead-point rows, aged poses): γ kept.

    The realtime controllers solve the lead-point filter with the gated catch-up's aim
    (each flies its own LQ shadow from its first step). Its arrival is printed, not
    asserted: at a load average of 5–11 on two cores it ended 0.148, 0.003 and 0.94 from
    the targets in three runs (the last standing still for 0.70 of the horizon), at 17–20
    0.60 and 0.23, ``catch_up`` 0.61 in the same minutes (LQ 0.14). With aged poses
    the lead-point rows are cones A u + c|u| ≤ b whose c terms grow with the ages, and a
    ring pressed together at Γ can have no admissible motion but u = 0 (docs/safety.md
    §1.3, where it still can freeze).
    """
    scenario = catch_up_swap(tmp_path, rule='on_time')
    out = tmp_path / 'fly'
    flown = cli(['fly', scenario, '-o', out, '--realtime', '--no-figures'], installed.env())
    assert flown.returncode == 0, flown.stdout[-3000:] + flown.stderr[-3000:]
    metrics = json.loads((out / 'metrics.json').read_text())
    lq_error = lq_error_of(scenario, tmp_path)
    print(f'realtime on_time: max terminal error {max(metrics["terminal_error"]):.4f} '
          f'(LQ {lq_error:.4f}), min distance {metrics["min_pairwise_distance"]:.6g}, '
          f'longest stall {max(metrics["stall_time"]):.3f}')
    assert metrics['complete'] is True and metrics['mode'] == 'realtime'
    assert metrics['min_pairwise_distance'] >= 0.1 and metrics['separation_ok']


# -- a failing QP --------------------------------------------------------------------------


def status_listener(flight, statuses: dict[str, dict[str, str]]):
    """Return a node that keeps each controller's last /diagnostics status values."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from team_control.ros import topics

    node = Node('status_listener', context=flight.context)

    def take(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(': controller'):
                statuses[status.hardware_id] = {kv.key: kv.value for kv in status.values}

    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, take, topics.DIAGNOSTICS_QOS)
    return node


LOGGED = {'raises': 'the safety filter raised RuntimeError: daqp exploded',
          'fails': 'the safety QP gave no solution',
          'nan': 'the safety QP gave no solution'}   # the filter itself refuses a NaN


@pytest.mark.ros
@pytest.mark.parametrize('mode', ['raises', 'fails', 'nan'])
def test_a_failed_qp_never_crashes_a_controller(tmp_path, monkeypatch, capfd, mode):
    """
    The QP solver (daqp, in-process) raises, reports a failure, or answers NaN.

    Every controller keeps commanding (zero velocity on those steps), counts the
    failures in its /diagnostics status, and logs the failure once; the flight completes.
    A reported failure is the filter's own fallback: the flight then equals ``simulate``
    with the same solver.
    """
    from team_control.testing import team_flight

    path = safety_copy(tmp_path, 'paper_fig1.yaml', steps=100)

    def solve(H, f, A, b, *rest, **settings):
        if mode == 'raises':
            raise RuntimeError('daqp exploded (test)')
        n = len(f)
        if mode == 'fails':
            return np.zeros(n), 0.0, -5, {}
        return np.full(n, np.nan), 0.0, 1, {}

    monkeypatch.setattr(safety_filter.daqp, 'solve', solve)
    statuses: dict[str, dict[str, str]] = {}
    with team_flight(path) as flight:
        flight.add(status_listener(flight, statuses))
        flown = flight.fly(timeout=60)
        names = tuple(flight.controllers)
        assert flight.spin_until(lambda: all(statuses.get(name, {}).get('final') == 'True'
                                             for name in names), timeout=10)
        failures = {name: c.core.stats.failures for name, c in flight.controllers.items()}
        commands = {name: c.core.commands for name, c in flight.controllers.items()}
    assert sum(failures.values()) > 0 and all(c == 100 for c in commands.values())
    for name in names:
        assert int(statuses[name]['filter.qp_failures']) == failures[name]
        assert int(statuses[name]['commands']) == 100
    zero = int(np.sum(np.all(flown.u == 0.0, axis=2)))
    assert zero >= sum(failures.values())
    err = capfd.readouterr().err
    for name in names:
        if failures[name]:
            lines = [line for line in err.splitlines()
                     if f'[{name}.uav_controller]' in line and LOGGED[mode] in line]
            assert len(lines) == 1, (name, lines)
    if mode == 'fails':
        run = simulate_plan(make_plan(load_scenario(path)))
        assert np.abs(flown.x - run.trajectory.x).max() <= 1e-9
        assert run.filter_log.counts().qp_failures == sum(failures.values())


# -- realtime ----------------------------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.realtime
def test_realtime_flight_with_the_filter_keeps_gamma(installed, tmp_path):
    """paper_fig1 (200 steps of 20 ms) in real time: every pair stays ≥ γ, from the bag."""
    scenario = safety_copy(tmp_path, 'paper_fig1.yaml', time_scale=4.0)
    out = tmp_path / 'fly'
    flown = cli(['fly', scenario, '-o', out, '--realtime', '--no-figures'], installed.env())
    print(flown.stdout)
    assert flown.returncode == 0, flown.stdout[-3000:] + flown.stderr[-3000:]
    metrics = json.loads((out / 'metrics.json').read_text())
    print(f'realtime: min distance {metrics["min_pairwise_distance"]:.6g} (γ 0.05), filter '
          f'active on {metrics["filter_active_steps"]} member-steps, missed deadlines '
          f'{metrics["flight"]["missed_deadlines"]}')
    assert metrics['complete'] is True and metrics['mode'] == 'realtime'
    assert metrics['filter_active_steps'] > 0 and metrics['qp_failures'] == 0
    assert metrics['min_pairwise_distance'] >= 0.05 and metrics['separation_ok']
    # step 0 is flown with the members' step-0 answers (they come before S, which is what
    # starts the ticks), not with zero velocity as commands older than command_timeout
    from team_control.records.bag import read_flight

    x = read_flight(out / 'bag').trajectory.x
    assert np.all(np.linalg.norm(x[1] - x[0], axis=1) > 0), x[:2]


def on_path_scenario(directory: Path) -> Path:
    """
    Three members, no coupling (κ = 0, β = 0), a static tube holding them all.

    uav1 flies (0, 0) → (1, 0) and uav3 (0.45, −0.5) → (0.45, 0.5); uav2 drifts slowly
    along uav1's line, (0.4, 0) → (0.6, 0): wherever it stops, uav1's LQ path (a straight
    line, independent of the others) goes through it and uav3's passes within 0.05.
    """
    path = directory / 'on_path.yaml'
    eye = [[1.0, 0.0], [0.0, 1.0]]
    path.write_text(yaml.safe_dump({
        'name': 'on_path', 'dimension': 2,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': STEPS}, 'omega': 0.1,
        'min_separation': 0.05,
        'members': [{'name': 'uav1', 'start': [0.0, 0.0], 'target': [1.0, 0.0], 'beta': 0.0},
                    {'name': 'uav2', 'start': [0.4, 0.0], 'target': [0.6, 0.0], 'beta': 0.0},
                    {'name': 'uav3', 'start': [0.45, -0.5], 'target': [0.45, 0.5],
                     'beta': 0.0}],
        'kappa': [[0.0] * 3] * 3,
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': [0.5, 0.0], 'shape': eye},
            {'t': 1.0, 'center': [0.5, 0.0], 'shape': eye}]},
        'safety': SAFETY,
        'flight': {'time_scale': 4.0, 'length_scale': 10.0, 'altitude': 50.0}},
        sort_keys=False))
    return path


@pytest.mark.ros
@pytest.mark.realtime
def test_realtime_killed_controller_is_avoided_by_the_others(installed, tmp_path):
    """
    SIGKILL uav2's controller after step 20 of 200 (real time): the simulator stops uav2.

    uav1 and uav3 keep γ from it to the end (from the bag), although their LQ paths go
    through (or within γ of) where it stopped: without the filter they would not.
    """
    from team_control.records.bag import read_flight

    scenario = on_path_scenario(tmp_path)
    out = tmp_path / 'fly'
    fly = start_cli(['fly', scenario, '-o', out, '--realtime', '--no-figures'],
                    installed.env(), tmp_path / 'fly.log')
    try:
        pids = read_pids(out)
        wait_for_line(out / 'logs' / 'kinematic_simulator.log', 'step 20/200', 60.0, fly)
        os.killpg(pids['processes']['controller_uav2'], signal.SIGKILL)
        status = fly.wait(120)
    finally:
        stop_process(fly)
    text = (tmp_path / 'fly.log').read_text()
    print(text)
    assert status == 0, text
    assert 'controller_uav2 exited' in text
    flight = read_flight(out / 'bag')
    assert flight.complete, flight.problem
    x = flight.trajectory.x
    # uav2 stopped for good within command_timeout (fly's 3 periods) of its last command, in
    # steps from the bag's stamps, and while uav1 was still short of where it stopped
    period_ns = 20_000_000      # time_scale 4 × dt 1/200
    commanded, stopped_at = killed_member_steps(out / 'bag', 'uav2', flight.scenario.names,
                                                flight.start_ns, period_ns)
    print(f'uav2: last command for step {commanded}, stopped at step {stopped_at}')
    # 'step 20/200' is logged when step 20's poses are out: the kill may come before uav2
    # answers them (seen in CI: last command for step 19), not before it answered step 19's
    assert 19 <= commanded
    assert commanded + 1 <= stopped_at <= commanded + stop_bound_steps(0.1, period_ns)
    stop = x[-1, 1]
    assert x[stopped_at, 0, 0] < stop[0] - 0.05, (x[stopped_at, 0], stop)
    # unfiltered (the LQ alone), uav1 and uav3 would come within γ of where uav2 stopped
    lq, _ = offline_run(scenario_copy(tmp_path, scenario, safety={'filter': 'none'}))
    lq_path = lq.trajectory.x
    for i in (0, 2):
        unfiltered = min(closest(lq_path[k, i] - stop, lq_path[k + 1, i] - lq_path[k, i], 1.0)
                         for k in range(STEPS))
        kept = min(closest(x[k, i] - x[k, 1], (x[k + 1, i] - x[k, i]) - (x[k + 1, 1] - x[k, 1]),
                           1.0) for k in range(STEPS))
        print(f'{flight.scenario.names[i]}: unfiltered {unfiltered:.4g} from the stopped uav2, '
              f'flown {kept:.6g} (γ 0.05)')
        assert unfiltered < 0.05
        assert kept >= 0.05
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['min_pairwise_distance'] >= 0.05 and metrics['separation_ok']
    assert metrics['flight']['zero_commands'] > 0
    assert 'uav2' not in flight.controllers or flight.controllers['uav2']['final'] == 'False'


@pytest.mark.ros
def test_a_controller_says_once_at_every_severity(tmp_path, capfd):
    """
    say_once at warning, then error, then info from one controller never raises.

    rclpy keys a logger call's context on its source line and raises "Logger severity
    cannot be changed between calls" when one line logs at two severities; a controller
    whose QP first failed (warning) and then raised (error) used to die of it.
    """
    from team_control.testing import team_flight

    path = safety_copy(tmp_path, 'paper_fig1.yaml', steps=20)
    with team_flight(path, start=False) as flight:
        controller = flight.start_controller('uav1')
        for level in ('warning', 'error', 'info', 'error'):
            controller.core.say_once(f'test:{level}:{len(controller.core.said)}', level,
                                     f'said at {level}')
    err = capfd.readouterr().err
    assert sum('said at' in line for line in err.splitlines()) == 4
