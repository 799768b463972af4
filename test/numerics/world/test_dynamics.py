"""
Case 3, exact: members x_i' = A x_i + B u_i + w0(t) (docs/math.md §6).

- a scalar closed form (x' = a x + b u + w, terminal cost only) for the continuous AND the
  sampled-data optimum, matched to 1e-9 (sampled: 1e-11), and the sampled one converging
  to the continuous one at second order;
- J (the cost of the flown trajectory, member by member) = V(t0, X0) to 1e-9 on random
  A, B, w0 with m = 3, n = 2 and 3;
- second-order convergence of the sampled optimum to an independent continuous solution
  (solve_ivp on the Riccati system with the affine terms, written from the paper's terms);
- the kinematic backend integrates the same model (against solve_ivp);
- A = 0, B = I, w0 = 0 through the new weights gives today's gains; a file without the
  block (or with a trivial one) takes today's code;
- the structured paths decline; every new field is validated (one line, exit 2).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from support import reference as ref
from team_control.errors import ScenarioConflict, ScenarioError
from team_control.numerics.closed_loop import simulate_plan, simulate_team
from team_control.numerics.evaluation.cost import team_cost
from team_control.numerics.lq.moments import dynamic_moments, tube_moments
from team_control.numerics.lq.problem import TeamLQ
from team_control.numerics.lq.sampled import solve_sampled, solve_sampled_dynamics
from team_control.numerics.lq.structured import detect_structure
from team_control.numerics.plan import make_plan
from team_control.numerics.tube.build import build_tube
from team_control.numerics.world.team_model import KinematicTeam, team_model
from team_control.scenario import Dynamics
from team_control.scenario_loader import load_scenario, scenario_from_dict

CONFIG = Path(__file__).resolve().parents[3] / 'config'


def dynamics(A, B, times, values):
    """Make a Dynamics block from arrays."""
    return Dynamics(A=np.asarray(A, dtype=float), B=np.asarray(B, dtype=float),
                    w0_times=np.asarray(times, dtype=float),
                    w0_values=np.atleast_2d(np.asarray(values, dtype=float)))


def flown_cost(plan):
    """J of the plan flown by the kinematic backend with its dynamics (no wind)."""
    sc = plan.scenario
    model = team_model(sc.starts, dynamics=sc.dynamics, t0=sc.horizon.t0)
    trajectory = simulate_team(plan.gains, sc.starts, sc.names, model=model).trajectory
    return team_cost(trajectory, plan.tube, sc.omega, sc.betas, sc.kappa, sc.targets,
                     order=10, dynamics=sc.dynamics).total, trajectory


# --------------------------------------------------------------------------- scalar closed form

A_DIAG = (0.8, -1.3)      # one unstable, one stable axis
B_DIAG = (1.0, 0.7)
W_KNOTS = (0.0, 0.3705, 1.0)          # the middle knot falls inside a control step
W_VALUES = ((0.4, -0.2), (-0.3, 0.5), (0.1, 0.1))
X0, TARGET, OMEGA = (0.2, -0.1), (0.9, 0.6), 0.1


def scalar_scenario(steps):
    """Make one member (n = 2, β = 0, κ = 0): two x' = a x + b u + w(t) with |x(θ) − m|²."""
    sc = ref.scenario([X0], [TARGET], [0.0], [[0.0]],
                      [(0.0, [0, 0], np.eye(2)), (1.0, [0, 0], np.eye(2))], steps=steps,
                      omega=OMEGA)
    return dataclasses.replace(sc, dynamics=dynamics(np.diag(A_DIAG), np.diag(B_DIAG), W_KNOTS,
                                                     W_VALUES))


def free_endpoint(axis):
    """z0 = e^{aT} x0 + ∫ e^{a(θ−τ)} w(τ) dτ: where the axis ends with u = 0 (by quad)."""
    a = A_DIAG[axis]
    w = [v[axis] for v in W_VALUES]
    drift = quad(lambda tau: np.exp(a * (1.0 - tau)) * np.interp(tau, W_KNOTS, w), 0.0, 1.0,
                 points=W_KNOTS[1:-1], epsabs=1e-14, epsrel=1e-13, limit=200)[0]
    return np.exp(a) * X0[axis] + drift


def continuous_closed_form():
    """
    V = Σ_axes ω (z0 − m)² / (ω + G), G = b² (e^{2aT} − 1)/(2a).

    The optimum reaches x(θ) = z0 + c with the least energy ω c²/G (u ∝ e^{a(θ−t)}), and
    minimising ω c²/G + (z0 + c − m)² over c gives the formula.
    """
    V = 0.0
    for axis, (a, b) in enumerate(zip(A_DIAG, B_DIAG)):
        G = b * b * np.expm1(2 * a) / (2 * a)
        V += OMEGA * (free_endpoint(axis) - TARGET[axis]) ** 2 / (OMEGA + G)
    return V


def sampled_closed_form(steps):
    """
    Return V with u held on N steps: G_s = Σ_k g_k²/h, g_k = b e^{a(θ−t_{k+1})} (e^{ah} − 1)/a.

    min ωhΣu_k² + (z0 + Σ g_k u_k − m)² = ω (z0 − m)² / (ω + Σ g_k²/h).
    """
    h = 1.0 / steps
    t_next = h * np.arange(1, steps + 1)
    V = 0.0
    for axis, (a, b) in enumerate(zip(A_DIAG, B_DIAG)):
        g = b * np.exp(a * (1.0 - t_next)) * np.expm1(a * h) / a
        V += OMEGA * (free_endpoint(axis) - TARGET[axis]) ** 2 / (OMEGA + g @ g / h)
    return V


def test_scalar_closed_form_continuous_and_sampled():
    """
    Check the planner's V against the sampled closed form (1e-11), O(h²) to the continuous one.

    The continuous reference (solve_ivp on the Riccati system) matches its closed form to 1e-9.
    """
    Vc = continuous_closed_form()
    sc = scalar_scenario(100)
    reference_value = continuous_value(sc, build_tube(sc.ellipsoid, sc.horizon))
    print(f'continuous: closed form {Vc:.15g}, solve_ivp Riccati {reference_value:.15g}')
    assert reference_value == pytest.approx(Vc, rel=1e-9, abs=1e-12)
    gaps = []
    for steps in (25, 50, 100, 200):
        s = scalar_scenario(steps)
        V = make_plan(s).predicted_cost
        Vs = sampled_closed_form(steps)
        print(f'N = {steps}: V {V:.15g}  sampled closed form {Vs:.15g}  (diff {V - Vs:.2e})  '
              f'gap to continuous {V - Vc:.3e}')
        assert V == pytest.approx(Vs, rel=1e-11, abs=1e-13)
        gaps.append(V - Vc)
    gaps = np.array(gaps)
    ratios = gaps[:-1] / gaps[1:]
    print('ratios', ratios)
    assert np.all(gaps > 0), 'held controls cannot beat the continuous optimum'
    assert np.all((ratios > 3.8) & (ratios < 4.2))


# --------------------------------------------------------------------------- continuous reference

def continuous_value(sc, tube):
    """
    V(t0, X0) of the continuous problem with x_i' = A x_i + B u_i + w0, by solve_ivp (DOP853).

    With Ā = I⊗A, S = (I⊗B)(I⊗B)ᵀ, w̄ = 1⊗w0 and W, w, c from the paper's terms
    (reference.running_weights):
    −P' = ĀᵀP + PĀ + W − P S P/ω,  −p' = Āᵀp + P w̄ + w − P S p/ω,  −r' = 2pᵀw̄ + c − pᵀS p/ω.
    """
    m, n = sc.m, sc.dimension
    N = m * n
    dyn = sc.dynamics
    Abar = np.kron(np.eye(m), dyn.A)
    Bbar = np.kron(np.eye(m), dyn.B)
    S = Bbar @ Bbar.T
    om = sc.omega

    def rhs(t, y):
        P = y[:N * N].reshape(N, N)
        p = y[N * N:N * N + N]
        W, w, c = (a[0] for a in ref.running_weights(sc, tube, t))
        wbar = np.tile([np.interp(t, dyn.w0_times, col) for col in dyn.w0_values.T], m)
        dP = -(Abar.T @ P + P @ Abar + W - P @ S @ P / om)
        dp = -(Abar.T @ p + P @ wbar + w - P @ S @ p / om)
        dr = -(2 * p @ wbar + c - p @ S @ p / om)
        return np.concatenate([dP.ravel(), dp, [dr]])

    M = sc.targets.ravel()
    y = np.concatenate([np.eye(N).ravel(), -M, [M @ M]])
    edges = np.unique(np.concatenate([[sc.horizon.theta, sc.horizon.t0], tube.breakpoints,
                                      dyn.w0_times]))
    edges = edges[(edges >= sc.horizon.t0) & (edges <= sc.horizon.theta)][::-1]
    for a, b in zip(edges[:-1], edges[1:]):
        sol = solve_ivp(rhs, (a, b), y, method='DOP853', rtol=1e-12, atol=1e-14)
        assert sol.success, sol.message
        y = sol.y[:, -1]
    P, p, r = y[:N * N].reshape(N, N), y[N * N:N * N + N], y[-1]
    X = sc.starts.ravel()
    return float(X @ P @ X + 2 * p @ X + r)


def random_scenario(seed, n, steps, m=3):
    """Make m members, a rotating and stretching 3-knot tube, random A, B, w0 (3 knots)."""
    rng = np.random.default_rng(seed)

    def spd():
        R = np.linalg.qr(rng.normal(size=(n, n)))[0]
        return R @ np.diag(rng.uniform(0.3, 0.8, n)) @ R.T

    knots = [(0.0, rng.uniform(-0.2, 0.2, n), spd()), (0.45, rng.uniform(0.2, 0.6, n), spd()),
             (1.0, rng.uniform(0.7, 1.1, n), spd())]
    starts = rng.uniform(-0.3, 0.3, (m, n))
    targets = rng.uniform(0.6, 1.2, (m, n))
    kappa = rng.uniform(0.0, 0.4, (m, m))
    kappa = np.triu(kappa, 1) + np.triu(kappa, 1).T
    sc = ref.scenario(starts, targets, rng.uniform(0.5, 3.0, m), kappa, knots, steps=steps)
    A = rng.normal(scale=0.7, size=(n, n))
    B = np.eye(n) + rng.normal(scale=0.3, size=(n, n))
    w0 = dynamics(A, B, [0.0, 0.5137, 1.0], rng.normal(scale=0.4, size=(3, n)))
    return dataclasses.replace(sc, dynamics=w0)


@pytest.mark.parametrize('n', [2, 3])
def test_cost_equals_value_random(n):
    """J on the flown trajectory (kinematic backend, model path) = V(t0, X0) to 1e-9."""
    worst = 0.0
    for seed in range(3):
        plan = make_plan(random_scenario(seed, n, steps=120))
        J, _ = flown_cost(plan)
        V = plan.predicted_cost
        worst = max(worst, abs(J - V) / max(1.0, abs(V)))
        assert J == pytest.approx(V, rel=1e-9, abs=1e-9), seed
    print(f'n = {n}: max |J − V| / max(1, |V|) = {worst:.2e}')


def test_second_order_convergence_to_continuous_solution():
    """V_N − V_c > 0 and shrinks 4× per halving of the step (independent solve_ivp reference)."""
    sc = random_scenario(11, 2, steps=50)
    tube = build_tube(sc.ellipsoid, sc.horizon)
    Vc = continuous_value(sc, tube)
    gaps = []
    for steps in (25, 50, 100, 200):
        s = dataclasses.replace(sc, horizon=dataclasses.replace(sc.horizon, steps=steps))
        gaps.append(make_plan(s).predicted_cost - Vc)
    gaps = np.array(gaps)
    ratios = gaps[:-1] / gaps[1:]
    print(f'V_c = {Vc:.12g}; gaps {gaps}; ratios {ratios}')
    assert np.all(gaps > 0)
    assert np.all((ratios > 3.7) & (ratios < 4.3))


def test_kinematic_backend_integrates_the_model():
    """The backend's exact step map (x_{k+1} = φ x_k + Γ u_k + δ_k) against solve_ivp, 1e-10."""
    sc = random_scenario(5, 3, steps=40)
    dyn = sc.dynamics
    rng = np.random.default_rng(2)
    model = KinematicTeam(sc.starts, dynamics=dyn, t0=0.0)
    x = sc.starts.copy()
    t = 0.0
    h = 1.0 / 40
    for _ in range(40):
        U = rng.normal(size=x.shape)

        def rhs(tau, y, U=U):
            w = np.array([np.interp(tau, dyn.w0_times, c) for c in dyn.w0_values.T])
            return (y.reshape(x.shape) @ dyn.A.T + U @ dyn.B.T + w).ravel()

        edges = np.unique(np.concatenate([[t, t + h], dyn.w0_times[(dyn.w0_times > t)
                                                                   & (dyn.w0_times < t + h)]]))
        y = x.ravel()
        for a, b in zip(edges[:-1], edges[1:]):
            y = solve_ivp(rhs, (a, b), y, method='DOP853', rtol=1e-13, atol=1e-14).y[:, -1]
        x = y.reshape(x.shape)
        model.step(U, h)
        t += h
        assert np.abs(model.positions - x).max() < 1e-10
    assert model.t == pytest.approx(1.0)
    assert model.orientations.shape == (3, 4) and np.all(model.orientations[:, 3] == 1.0)


# --------------------------------------------------------------------------- today's path

def test_trivial_dynamics_reproduce_todays_gains():
    """A = 0, B = I, w0 = 0 through the dynamic weights = solve_sampled; the planner dispatches."""
    sc = ref.paper_fig1(200)
    tube = build_tube(sc.ellipsoid, sc.horizon)
    grid = sc.horizon.grid
    lq = TeamLQ.from_scenario(sc)
    today = solve_sampled(lq, tube_moments(tube, grid), grid)
    trivial = dynamics(np.zeros((2, 2)), np.eye(2), [0.0], [[0.0, 0.0]])
    new = solve_sampled_dynamics(lq, dynamic_moments(tube, grid, trivial), grid)
    assert np.abs(new.K - today.K).max() < 1e-11
    assert np.abs(new.k - today.k).max() < 1e-11
    assert new.value(sc.starts) == pytest.approx(today.value(sc.starts), rel=1e-12)
    # a scenario with a trivial block takes today's code: the same gains bit for bit
    plain = make_plan(sc)
    block = make_plan(dataclasses.replace(sc, dynamics=trivial))
    assert np.array_equal(plain.gains.dense().K, block.gains.dense().K)
    assert plain.plan_id != block.plan_id


def test_structured_paths_decline_dynamics():
    """Dynamics plan dense (with the reason); a forced structured path is refused."""
    sc = dataclasses.replace(ref.paper_fig1(50), dynamics=dynamics(
        [[0, 0], [0, 0]], [[1, 0], [0, 1]], [0.0], [[0.3, 0.0]]))
    structure = detect_structure(sc, None, 'exact')
    assert structure.path == 'dense' and 'dynamics' in structure.reason
    with pytest.raises(ScenarioConflict, match='planner_path: modal'):
        detect_structure(sc, None, 'exact', 'modal')
    with pytest.raises(ScenarioConflict, match='euler'):
        make_plan(sc, method='euler')


def test_shipped_case3_scenario_plans_and_flies():
    """Plan config/case3_drift.yaml: without its gusts J = V to 1e-9; with them, it flies."""
    sc = load_scenario(CONFIG / 'case3_drift.yaml')
    assert sc.dynamics is not None and not sc.dynamics.trivial and sc.wind is not None
    plan = make_plan(sc)
    J, _ = flown_cost(plan)
    assert J == pytest.approx(plan.predicted_cost, rel=1e-9)
    windy = simulate_plan(plan).trajectory
    assert np.all(np.isfinite(windy.x))
    assert np.abs(windy.x[-1] - sc.targets).max() < 0.4


# --------------------------------------------------------------------------- validation

BASE = {
    'name': 'v', 'dimension': 2, 'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': 10},
    'omega': 0.1, 'min_separation': 0.0,
    'members': [{'name': 'a', 'start': [0.0, 0.0], 'target': [1.0, 1.0], 'beta': 1.0}],
    'kappa': [[0.0]],
    'ellipsoid': {'mode': 'waypoints', 'knots': [
        {'t': 0.0, 'center': [0.0, 0.0], 'shape': [[1.0, 0.0], [0.0, 1.0]]},
        {'t': 1.0, 'center': [1.0, 1.0], 'shape': [[1.0, 0.0], [0.0, 1.0]]}]},
}


@pytest.mark.parametrize(('extra', 'field', 'words'), [
    ({'dynamics': {'A': [[0, 0]]}}, 'dynamics.A', 'matrix'),
    ({'dynamics': {'A': [[0, 0], [0, '.nan']]}}, 'dynamics.A[1][1]', 'number'),
    ({'dynamics': {'A': [[80, 0], [0, 0]]}}, 'dynamics.A', 'grows'),
    ({'dynamics': {'B': [[1, 0, 0], [0, 1, 0]]}}, 'dynamics.B[0]', 'row of 2'),
    ({'dynamics': {'B': 1.0}}, 'dynamics.B', 'matrix'),
    ({'dynamics': {'w0': [0.3]}}, 'dynamics.w0', '2 numbers'),
    ({'dynamics': {'w0': {'knots': []}}}, 'dynamics.w0.knots', 'non-empty'),
    ({'dynamics': {'w0': {'knots': [{'t': 0.5, 'value': [0, 0]}, {'t': 0.5, 'value': [1, 1]}]}}},
     'dynamics.w0.knots[1].t', 'increase'),
    ({'dynamics': {'w0': {'knots': [{'t': 0.5}]}}}, 'dynamics.w0.knots[0].value', 'missing'),
    ({'dynamics': {'C': 1}}, 'dynamics.C', 'unknown key'),
    ({'dynamics': {'w0': [0.3, 0]}, 'safety': {'filter': 'barrier', 'max_speed': 3.0}},
     'safety.filter', 'dynamics'),
    ({'dynamics': {'w0': [0.3, 0]}, 'method': 'euler'}, 'method', 'euler'),
    ({'wind': {'gusts': {'intensity': -1, 'correlation_time': 0.1}}}, 'wind.gusts.intensity',
     '≥ 0'),
    ({'wind': {'gusts': {'intensity': 0.1, 'correlation_time': 0}}},
     'wind.gusts.correlation_time', '> 0'),
    ({'wind': {'gusts': {'intensity': 0.1, 'correlation_time': 0.1, 'seed': 1.5}}},
     'wind.gusts.seed', 'integer'),
    ({'wind': {'gusts': {'intensity': 0.1}}}, 'wind.gusts.correlation_time', 'missing'),
    ({'wind': {'field': 'no_such_module_xyz:f'}}, 'wind.field', 'cannot import'),
    ({'wind': {'field': 'support.wind_fields:nothing'}}, 'wind.field', 'no attribute'),
    ({'wind': {'field': 'support.wind_fields:not_a_function'}}, 'wind.field', 'not callable'),
    ({'wind': {'field': 'support.wind_fields:broken'}}, 'wind.field', '2 finite numbers'),
    ({'wind': {'field': 'not an entry point'}}, 'wind.field', 'entry point'),
    ({'wind': {'breeze': 1}}, 'wind.breeze', 'unknown key'),
])
def test_every_new_field_is_validated(extra, field, words):
    """One line naming the field."""
    with pytest.raises(ScenarioError) as error:
        scenario_from_dict({**BASE, **extra})
    assert error.value.field == field, str(error.value)
    assert words in str(error.value)
    assert '\n' not in str(error.value)


def test_singular_b_is_allowed():
    """R = ωI ≻ 0 keeps every stage matrix positive definite: a singular B is a legal problem."""
    sc = scenario_from_dict({**BASE, 'dynamics': {'B': [[1, 0], [0, 0]]}})
    plan = make_plan(sc)
    J, trajectory = flown_cost(plan)
    assert J == pytest.approx(plan.predicted_cost, rel=1e-9)
    assert np.all(trajectory.x[:, 0, 1] == 0.0)      # nothing moves y


def test_bad_field_exits_2_with_one_line(tmp_path):
    """team-control plan on a bad dynamics block: exit 2, one line naming the field."""
    import yaml

    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump({**BASE, 'dynamics': {'w0': [0.1, 0.2, 0.3]}}))
    done = subprocess.run([sys.executable, '-m', 'team_control.cli', 'plan', str(path)],
                          capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'dynamics.w0' in lines[0], done.stderr
