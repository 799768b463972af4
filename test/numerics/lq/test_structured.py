"""
The structured planner paths (docs/paper-notes.md §11) against independent expectations.

* every structured path (per_axis, modal, per_axis_modal, uniform) equals the dense exact
  recursion on the same scenario to 1e-10 relative: gains applied to random states (team
  and member commands), V at random states, flown trajectories;
* the structured sampled optimum converges at second order to an independent continuous
  solution (solve_ivp on each Laplacian mode's own continuous Riccati equation);
* a scenario without the structure (rotating axes, unequal β) takes the dense path and its
  gains are bit for bit those of solve_sampled;
* the plan file and the /<member>/gains message carry the structured form and rebuild it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from team_control.errors import ScenarioConflict, ScenarioError
from team_control.numerics.closed_loop import simulate_team
from team_control.numerics.evaluation.cost import team_cost
from team_control.numerics.lq.moments import tube_moments
from team_control.numerics.lq.problem import TeamLQ
from team_control.numerics.lq.sampled import solve_sampled
from team_control.numerics.plan import make_plan
from team_control.numerics.tube.build import build_tube
from team_control.scenario import (Horizon, Knot, Member, Scenario, uniform_kappa_matrix,
                                   WaypointTubeSpec)
from team_control.scenario_loader import scenario_from_text

N = 3
OMEGA = 0.1


def _rotation(axis, angle: float) -> np.ndarray:
    """Rodrigues rotation about ``axis``."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


SEMI = [[0.6, 0.25, 0.15], [0.8, 0.3, 0.2], [0.6, 0.4, 0.25]]
CENTRES = [[0.0, 0.0, 0.0], [1.2, 0.6, 0.3], [2.4, 1.8, 1.0]]


def scenario(m: int, fixed_axes: bool, equal_beta: bool, kappa_kind: str = 'random',
             steps: int = 100, path: str = 'auto', seed: int = 3) -> Scenario:
    """
    Build a 3-D team in a moving, stretching tube; W(t) ⪰ 0 by the scaling of bench/_scenarios.py.

    ``fixed_axes``: one tilted frame for every knot, else the frame turns knot to knot;
    ``kappa_kind``: random symmetric, or uniform (κ m = 0.5 β / λ_max(Q): the κ·m scaling).
    """
    rng = np.random.default_rng([seed, m])
    knots = []
    for t, c, semi, angle in zip((0.0, 0.5, 1.0), CENTRES, SEMI, (0.3, 1.0, 1.9)):
        R = _rotation([1.0, 0.4, 0.7], 0.8 if fixed_axes else angle)
        Q = R @ np.diag(np.square(semi)) @ R.T
        knots.append(Knot(t, np.array(c), 0.5 * (Q + Q.T)))
    betas = np.full(m, 4.5) if equal_beta else rng.uniform(3.0, 6.0, size=m)
    lam_Q = max(float(np.linalg.eigvalsh(k.shape)[-1]) for k in knots)
    if kappa_kind == 'uniform':
        kappa = np.full((m, m), 0.5 * betas.min() / lam_Q / m)
    elif kappa_kind == 'uniform_view':   # kappa: {uniform: ..}: the O(m) view of the same matrix
        kappa = uniform_kappa_matrix(m, 0.5 * betas.min() / lam_Q / m)
    else:
        kappa = rng.uniform(0.0, 1.0, size=(m, m))
        kappa = 0.5 * (kappa + kappa.T)
        np.fill_diagonal(kappa, 0.0)
        lam_L = float(np.linalg.eigvalsh(np.diag(kappa.sum(axis=1)) - kappa)[-1])
        kappa *= 0.5 * betas.min() / lam_Q / lam_L
    if kappa_kind != 'uniform_view':
        np.fill_diagonal(kappa, 0.0)
    starts = knots[0].center + rng.uniform(-0.1, 0.1, size=(m, N))
    targets = knots[-1].center + rng.uniform(-0.1, 0.1, size=(m, N))
    members = tuple(Member(f'uav{i + 1}', starts[i], targets[i], float(betas[i]))
                    for i in range(m))
    return Scenario(name='structured', dimension=N, horizon=Horizon(0.0, 1.0, steps),
                    omega=OMEGA, min_separation=0.0, members=members, kappa=kappa,
                    ellipsoid=WaypointTubeSpec(tuple(knots)), planner_path=path)


# (fixed axes, equal β, κ) → the path auto takes, and the paths that are exact for it
FAMILIES = {
    'axes': ((True, False, 'random'), 'per_axis', ('per_axis',)),
    'equal': ((False, True, 'random'), 'modal', ('modal',)),
    'both': ((True, True, 'random'), 'per_axis_modal', ('per_axis_modal', 'modal', 'per_axis')),
    'uniform': ((False, True, 'uniform'), 'uniform', ('uniform', 'modal')),
    'uniform_axes': ((True, True, 'uniform'), 'uniform', ('uniform', 'per_axis_modal')),
    'uniform_view': ((False, True, 'uniform_view'), 'uniform', ('uniform', 'modal')),
}
CASES = [(family, path) for family, (_, _, paths) in FAMILIES.items() for path in paths]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


@pytest.fixture(scope='module')
def dense_plans():
    """Plan every family densely at m = 7 and 40, keyed by (family, m)."""
    out = {}
    for family, (args, _, _) in FAMILIES.items():
        for m in (7, 40):
            out[family, m] = make_plan(scenario(m, *args, path='dense'))
    return out


@pytest.mark.parametrize('m', [7, 40])
@pytest.mark.parametrize('family,path', CASES)
def test_structured_path_equals_dense(dense_plans, family, path, m):
    """Gains on random states, V, and the flown trajectory agree with the dense path to 1e-10."""
    args = FAMILIES[family][0]
    dense = dense_plans[family, m]
    plan = make_plan(scenario(m, *args, path=path))
    assert plan.structure.path == path and plan.gains.path == path
    assert dense.structure.path == 'dense'
    g, d = plan.gains, dense.gains
    rng = np.random.default_rng(11)
    worst = 0.0
    for step in (0, 1, 37, g.steps - 1):
        X = rng.normal(size=m * N)
        worst = max(worst, _rel(g.team_command(step, X), d.team_command(step, X)))
        members = np.concatenate([g.member(i).command(step, X) for i in range(m)])
        worst = max(worst, _rel(members, d.team_command(step, X)))
    assert worst < 1e-10, worst
    for _ in range(3):
        X = rng.normal(size=m * N)
        assert abs(g.value(X) - d.value(X)) < 1e-10 * abs(d.value(X))
    assert abs(plan.predicted_cost - dense.predicted_cost) < 1e-10 * abs(dense.predicted_cost)
    sc = plan.scenario
    flown = simulate_team(g, sc.starts, sc.names).trajectory
    ref = simulate_team(d, sc.starts, sc.names).trajectory
    assert _rel(flown.x, ref.x) < 1e-10 and _rel(flown.u, ref.u) < 1e-10


@pytest.mark.parametrize('family', list(FAMILIES))
def test_auto_takes_the_structured_path_and_cost_equals_value(family):
    """Auto picks the cheapest exact path, says why, and the flown J equals V(t0, X0) to 1e-9."""
    args, expected, _ = FAMILIES[family]
    plan = make_plan(scenario(12, *args))
    assert plan.structure.path == expected
    line = plan.structure.line()
    assert line.startswith(f'planner path: {expected} (chosen: ')
    assert ('all β = 4.5' in line) == args[1]
    assert ('fixed principal axes' in line) == args[0]
    sc = plan.scenario
    trajectory = simulate_team(plan.gains, sc.starts, sc.names).trajectory
    J = team_cost(trajectory, plan.tube, sc.omega, sc.betas, sc.kappa, sc.targets).total
    assert abs(J - plan.predicted_cost) < 1e-9 * abs(plan.predicted_cost)


def test_unstructured_scenario_takes_the_dense_path_unchanged():
    """Rotating axes and unequal β: the dense path, bit for bit solve_sampled; no forcing."""
    sc = scenario(9, fixed_axes=False, equal_beta=False)
    plan = make_plan(sc)
    assert plan.structure.path == 'dense'
    assert 'β unequal' in plan.structure.reason and 'axes rotate' in plan.structure.reason
    grid = sc.horizon.grid
    moments = tube_moments(build_tube(sc.ellipsoid, sc.horizon), grid)
    today = solve_sampled(TeamLQ.from_scenario(sc), moments, grid)
    assert np.array_equal(plan.gains.K, today.K) and np.array_equal(plan.gains.k, today.k)
    assert np.array_equal(plan.gains.P0, today.P0) and plan.gains.r0 == today.r0
    for path in ('per_axis', 'modal', 'per_axis_modal', 'uniform'):
        with pytest.raises(ScenarioConflict, match=f'planner_path: {path} is not exact'):
            make_plan(dataclasses.replace(sc, planner_path=path))


# --------------------------------------------------------------------------- kappa: {uniform: ..}

def _uniform_file(kappa: object, steps: int = 60) -> str:
    """Return the Figure-1 team with all β equal and ``kappa`` as given, as scenario text."""
    import yaml

    from support.scenario_files import CONFIG

    data = yaml.safe_load((CONFIG / 'paper_fig1.yaml').read_text())
    data['horizon']['steps'] = steps
    for member in data['members']:
        member['beta'] = 5.87
    data['kappa'] = kappa
    return yaml.safe_dump(data, sort_keys=False)


def test_uniform_kappa_form_equals_the_same_kappa_as_a_matrix():
    """
    ``kappa: {uniform: 1.1}`` reads as the matrix with 1.1 off the diagonal, held in O(m).

    Its plan (the uniform path, which reads only κ and m) equals the plan of the matrix
    form forced dense (which reads every entry): commands on random states, member by
    member, V and the predicted cost to 1e-10 relative.
    """
    compact = scenario_from_text(_uniform_file({'uniform': 1.1}))
    matrix = scenario_from_text(_uniform_file([[0, 1.1, 1.1], [1.1, 0, 1.1], [1.1, 1.1, 0]]))
    np.testing.assert_array_equal(compact.kappa, matrix.kappa)
    assert compact.kappa_uniform == matrix.kappa_uniform == 1.1
    assert compact.kappa.base is not None and not compact.kappa.flags.writeable   # a view
    plan = make_plan(compact)
    dense = make_plan(dataclasses.replace(matrix, planner_path='dense'))
    assert plan.structure.path == 'uniform' and dense.structure.path == 'dense'
    rng = np.random.default_rng(4)
    for step in (0, 17, plan.gains.steps - 1):
        X = rng.normal(size=6)
        ref = dense.gains.team_command(step, X)
        assert _rel(plan.gains.team_command(step, X), ref) < 1e-10
        members = np.concatenate([plan.gains.member(i).command(step, X) for i in range(3)])
        assert _rel(members, ref) < 1e-10
        assert abs(plan.gains.value(X) - dense.gains.value(X)) < 1e-10 * abs(dense.gains.value(X))
    assert abs(plan.predicted_cost - dense.predicted_cost) < 1e-10 * abs(dense.predicted_cost)


@pytest.mark.parametrize('kappa,field,says', [
    ({'uniform': -0.5}, 'kappa.uniform', 'must be ≥ 0'),
    ({'uniform': 'much'}, 'kappa.uniform', 'expected a finite number'),
    ({'uniform': True}, 'kappa.uniform', 'the boolean true'),
    ({'unifrom': 1.0}, 'kappa.unifrom', "did you mean 'uniform'"),
    ({}, 'kappa.uniform', 'required key missing'),
    ({'uniform': 1.0, 'scale': 2}, 'kappa.scale', 'unknown key'),
])
def test_a_bad_uniform_kappa_is_one_line_naming_the_field(kappa, field, says):
    """Every bad ``kappa: {uniform: ..}`` is a ScenarioError of one line ``<field>: <what>``."""
    with pytest.raises(ScenarioError) as error:
        scenario_from_text(_uniform_file(kappa))
    text = str(error.value)
    assert text.startswith(f'{field}: ') and says in text and '\n' not in text


def test_a_large_uniform_team_never_allocates_an_m_by_m_kappa():
    """
    Plan m = 6 000 with the uniform view: far less memory than one m × m matrix.

    A dense κ or Laplacian would be 288 MB (a boolean m × m mask 36 MB); the uniform path
    reads κ and m only, and the plan id hashes the view by its value (tracemalloc sees
    numpy's allocations; the plan itself takes ~5–9 MB whatever m).
    """
    import tracemalloc

    m = 6000
    sc = scenario(m, fixed_axes=False, equal_beta=True, kappa_kind='uniform_view', steps=40)
    tracemalloc.start()
    try:
        plan = make_plan(sc)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert plan.structure.path == 'uniform'
    assert peak < m * m, peak   # bytes: 1/8 of one dense m × m float64 matrix


# --------------------------------------------------------------------------- convergence

def _continuous_value(sc: Scenario) -> float:
    """
    V(t0, X0) of the continuous problem, independently: one solve_ivp per Laplacian mode.

    Equal β: mode j of L_κ = U Λ Uᵀ has P' = P²/ω − (βQ⁻¹ − λ_j I), p' = Pp/ω − w_j,
    r' = |p|²/ω − c_j with w_j = −β(Uᵀ1)_j Q⁻¹q, P(θ) = I, p(θ) = −(UᵀM̄)_j, and
    c_j = 0 except for the sum c = mβ qᵀQ⁻¹q, integrated on its own. Q(t), q(t) are the
    knots' linear interpolation, each piece integrated separately (DOP853, rtol 1e-12).
    """
    m, n, beta, omega = sc.m, sc.dimension, float(sc.betas[0]), sc.omega
    k = 0.5 * (sc.kappa + sc.kappa.T)
    lam, U = np.linalg.eigh(np.diag(k.sum(axis=1)) - k)
    ones = U.sum(axis=0)
    Z0, ZT = U.T @ sc.starts, U.T @ sc.targets
    knots = sc.ellipsoid.knots
    kt = np.array([kn.t for kn in knots])

    def tube(t):
        a = np.clip(np.searchsorted(kt, t, side='right') - 1, 0, len(kt) - 2)
        f = (t - kt[a]) / (kt[a + 1] - kt[a])
        q = (1 - f) * knots[a].center + f * knots[a + 1].center
        Q = (1 - f) * knots[a].shape + f * knots[a + 1].shape
        return q, np.linalg.inv(Q)

    total = 0.0
    for j in range(m):
        def rhs(t, y, j=j):
            P, p = y[:n * n].reshape(n, n), y[n * n:n * n + n]
            q, Qi = tube(t)
            W = beta * Qi - lam[j] * np.eye(n)
            w = -beta * ones[j] * Qi @ q
            c = m * beta * q @ Qi @ q if j == 0 else 0.0
            return np.concatenate([(P @ P / omega - W).ravel(), P @ p / omega - w,
                                   [p @ p / omega - c]])
        y = np.concatenate([np.eye(n).ravel(), -ZT[j], [ZT[j] @ ZT[j]]])
        for a, b in zip(kt[::-1][:-1], kt[::-1][1:]):
            y = solve_ivp(rhs, (a, b), y, method='DOP853', rtol=1e-12, atol=1e-13).y[:, -1]
        P, p, r = y[:n * n].reshape(n, n), y[n * n:n * n + n], y[-1]
        total += Z0[j] @ P @ Z0[j] + 2 * p @ Z0[j] + r
    return float(total)


@pytest.mark.parametrize('family', ['both', 'uniform', 'equal'])
def test_structured_sampled_optimum_converges_at_second_order(family):
    """V_sd(h) − V_cont = O(h²): the gap shrinks ×4 per halving of h (ratios within 3.6–4.4)."""
    args, path, _ = FAMILIES[family]
    reference = _continuous_value(scenario(5, *args, steps=10))
    gaps = []
    for steps in (40, 80, 160):
        plan = make_plan(scenario(5, *args, steps=steps))
        assert plan.structure.path == path
        gaps.append(plan.predicted_cost - reference)
    ratios = [gaps[0] / gaps[1], gaps[1] / gaps[2]]
    print(family, 'gaps', gaps, 'ratios', ratios)
    assert all(3.6 < r < 4.4 for r in ratios), ratios
    assert abs(gaps[-1]) < 1e-3 * abs(reference)


# --------------------------------------------------------------------------- transport

@pytest.mark.parametrize('family', list(FAMILIES))
def test_plan_file_and_gains_message_carry_the_structured_form(family, tmp_path):
    """write_plan/read_gains and encode/decode_gains rebuild gains that act bit for bit alike."""
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray

    from team_control.records.plan_file import read_gains, write_plan
    from team_control.ros.plan_codec import decode_gains, encode_gains

    args = FAMILIES[family][0]
    m = 6
    plan = make_plan(scenario(m, *args))
    path = write_plan(plan, tmp_path / 'plan')
    with np.load(path) as data:
        assert str(data['path']) == plan.gains.path and 'K' not in data.files
        stored = sum(data[key].size for key in data.files if key.startswith('gains_'))
    assert stored < plan.gains.steps * (m * N) ** 2   # never the dense (mn)² per step
    back = read_gains(path)
    X = np.random.default_rng(5).normal(size=m * N)
    assert back.path == plan.gains.path and back.value(X) == plan.gains.value(X)
    assert np.array_equal(back.team_command(9, X), plan.gains.team_command(9, X))
    for i in (0, m - 1):
        msg = encode_gains(plan, i)
        got = decode_gains(deserialize_message(serialize_message(msg), Float64MultiArray))
        assert got.member == plan.scenario.names[i] and got.gains.index == i
        assert got.gains.n == N and got.gains.steps == plan.gains.steps
        assert np.array_equal(got.gains.t, plan.gains.t)
        for step in (0, 50, 99):
            assert np.array_equal(got.gains.command(step, X),
                                  plan.gains.member(i).command(step, X))


# --------------------------------------------------------------------------- flight

@pytest.mark.ros
@pytest.mark.parametrize('path', ['modal', 'uniform'])
def test_lockstep_flight_with_a_structured_plan_equals_simulate(tmp_path, path):
    """
    A lockstep flight (the harness) with modal / uniform gains equals the offline loop.

    The paper's Figure-1 team with all β equal (and, for uniform, one κ for every pair):
    every controller decodes its structured /<member>/gains and computes u_i from the
    modal coordinates (or the team mean) of the poses it has. Bit for bit against the
    offline loop computing each member's command from its own gains (``by_member``), as the
    controllers do; ``simulate`` computes the team command at once in the same coordinates
    (equal to the dense path to 1e-10: test_structured_path_equals_dense).
    """
    import yaml

    from support.scenario_files import scenario_copy
    from team_control.numerics.closed_loop import wire_of
    from team_control.scenario_loader import load_scenario
    from team_control.testing import team_flight

    copy = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=200, safety={'filter': 'none'})
    data = yaml.safe_load(copy.read_text())
    for member in data['members']:
        member['beta'] = 5.87
    if path == 'uniform':
        names = [member['name'] for member in data['members']]
        data['kappa'] = [[a, b, 1.1] for i, a in enumerate(names) for b in names[i + 1:]]
    data['planner_path'] = path
    copy.write_text(yaml.safe_dump(data, sort_keys=False))
    plan = make_plan(load_scenario(copy))
    sc = plan.scenario
    assert plan.structure.path == path == plan.gains.path
    run = simulate_team(plan.gains, sc.starts, sc.names, wire=wire_of(sc), by_member=True)
    with team_flight(copy) as flight:
        flown = flight.fly(timeout=60)
        assert all(type(c.core.plan.gains) is type(plan.gains.member(0))
                   for c in flight.controllers.values())
    assert flown.x.shape == run.trajectory.x.shape == (201, 3, 2)
    dx = float(np.max(np.abs(flown.x - run.trajectory.x)))
    print(f'{path}: max |Δx| flight vs the offline loop = {dx:.3g}')
    assert np.array_equal(flown.x, run.trajectory.x)
    assert np.array_equal(flown.u, run.trajectory.u)
