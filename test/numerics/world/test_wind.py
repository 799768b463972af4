"""
Case 1, unknown wind, on the kinematic backend (numerics/world/wind.py).

- a constant unknown wind matches an analytic drift: open loop (A = 0: x shifts by
  w·(t − t0); A ≠ 0: by γ(t − t0) w), and in closed loop, where the feedback reacts, the
  deviation from the windless flight follows e_{k+1} = (φ − Γ K_k) e_k + γ(h) w exactly;
- a field integrated by solve_ivp against the exact flow of the same linear field;
- seeded gusts: same seed ⇒ same gusts (whatever the evaluation order), different seeds
  differ, the gusts a member integrates do not depend on the control step, the held
  gusts are integrated exactly, and their statistics are the OU's;
- the same mean wind known to the LQ (dynamics.w0) against unknown (a field), on the same
  gusts: the LQ that knows it ends closer to the targets.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp
from scipy.linalg import expm
from support import reference as ref
from support import wind_fields
from team_control.numerics.closed_loop import simulate_plan
from team_control.numerics.evaluation.cost import team_cost
from team_control.numerics.plan import make_plan
from team_control.numerics.world.dynamics import LinearModel
from team_control.numerics.world.team_model import KinematicTeam, team_model
from team_control.numerics.world.wind import resolve_field, Wind, wind_of
from team_control.scenario import Dynamics, Gusts, WindSpec

CONSTANT_FIELD = 'support.wind_fields:constant'


def dynamics(A, B=None, w0=None):
    """Make a Dynamics block with a constant drift."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    return Dynamics(A=A, B=np.eye(n) if B is None else np.asarray(B, dtype=float),
                    w0_times=np.zeros(1),
                    w0_values=np.zeros((1, n)) if w0 is None else np.atleast_2d(w0))


def constant_wind(m, n):
    """Return the unknown steady wind [0.3, 0, ...] through the entry point."""
    return Wind(m, n, 0.0, field=resolve_field(CONSTANT_FIELD))


def gusts(seed=7, intensity=0.2, tau=0.1, rho=0.01):
    """Gust parameters."""
    return Gusts(intensity=intensity, correlation_time=tau, seed=seed, resolution=rho)


# --------------------------------------------------------------------------- constant wind

def test_constant_wind_open_loop_drift():
    """Open loop: A = 0 ⇒ x_wind − x = w (t − t0); A ≠ 0 ⇒ γ(t − t0) w, γ(s) = ∫_0^s e^{Aσ}dσ."""
    rng = np.random.default_rng(1)
    starts = rng.normal(size=(3, 2))
    w = np.array([wind_fields.CONSTANT, 0.0])
    A = np.array([[-0.4, 0.9], [-0.6, 0.2]])
    for A_case in (np.zeros((2, 2)), A):
        dyn = dynamics(A_case, B=[[1.0, 0.2], [0.0, 0.8]], w0=[0.1, -0.2])
        calm = KinematicTeam(starts, dynamics=dyn, t0=0.5)
        windy = KinematicTeam(starts, dynamics=dyn, wind=constant_wind(3, 2), t0=0.5)
        worst = 0.0
        for k in range(30):
            U = rng.normal(size=(3, 2))
            calm.step(U, 0.02)
            windy.step(U, 0.02)
            s = 0.02 * (k + 1)
            drift = quad_vec(lambda sig: expm(A_case * sig) @ w, 0.0, s, epsabs=1e-14)[0]
            if not np.any(A_case):
                assert np.allclose(drift, w * s, atol=1e-15)
            worst = max(worst, np.abs(windy.positions - calm.positions - drift).max())
        print(f'A = {A_case.tolist()}: max |shift − analytic drift| = {worst:.2e}')
        assert worst < 1e-9


def one_member(steps=200, A=((0.0, 0.0), (0.0, 0.0))):
    """One member of Figure 1 (uav3) in the paper's tube, soft problem."""
    sc = ref.scenario([[0.0, 0.0]], [[1.0, 1.0]], [5.85], [[0.0]],
                      [(0.0, [1 / 6, 1 / 6], 0.25 * np.eye(2)),
                       (1.0, [1.0, 1.0], 0.25 * np.eye(2))], steps=steps)
    return dataclasses.replace(sc, dynamics=dynamics(A, B=[[1.0, 0.3], [0.0, 1.0]],
                                                     w0=[0.05, 0.0]))


@pytest.mark.parametrize('A', [((0.0, 0.0), (0.0, 0.0)), ((0.3, -0.8), (0.8, -0.2))])
def test_constant_wind_closed_loop_deviation(A):
    """Closed loop: e_{k+1} = (φ − Γ K_k) e_k + γ(h) w, e_0 = 0 — the feedback's answer to w."""
    sc = one_member(A=A)
    plan = make_plan(sc)
    windy = dataclasses.replace(sc, wind=WindSpec(field=CONSTANT_FIELD))
    flown = simulate_plan(dataclasses.replace(plan, scenario=windy)).trajectory
    calm = simulate_plan(plan).trajectory
    model = LinearModel(sc.dynamics)
    K = plan.gains.dense().K
    w = np.array([wind_fields.CONSTANT, 0.0])
    e = np.zeros(2)
    worst = 0.0
    for k, h in enumerate(np.diff(sc.horizon.grid)):
        phi, gamma = model.step_map(h)
        e = (phi - gamma @ K[k]) @ e + model.flow(h)[1] @ w
        worst = max(worst, np.abs(flown.x[k + 1, 0] - calm.x[k + 1, 0] - e).max())
    print(f'A = {A}: terminal deviation {e}, max |flown − predicted| = {worst:.2e}')
    assert worst < 1e-9
    assert np.abs(e).max() > 1e-3          # the wind did move it


def test_field_by_solve_ivp_matches_exact_linear_flow():
    """w(x, t) = −c x (a field, integrated by solve_ivp) = the exact flow of A − c I."""
    rng = np.random.default_rng(4)
    A = np.array([[0.2, -0.5], [0.5, 0.1]])
    starts = rng.normal(size=(2, 2))
    windy = KinematicTeam(starts, dynamics=dynamics(A, w0=[0.2, 0.1]),
                          wind=Wind(2, 2, 0.0, field=resolve_field('support.wind_fields:pull')))
    exact = KinematicTeam(starts, dynamics=dynamics(A - wind_fields.PULL * np.eye(2),
                                                    w0=[0.2, 0.1]))
    for _ in range(25):
        U = rng.normal(size=(2, 2))
        windy.step(U, 0.04)
        exact.step(U, 0.04)
    gap = np.abs(windy.positions - exact.positions).max()
    print(f'field by solve_ivp vs exact flow: {gap:.2e}')
    assert gap < 1e-9


# --------------------------------------------------------------------------- gusts

def test_gusts_are_reproducible_and_seeded():
    """Same seed ⇒ same gusts in any evaluation order; another seed differs."""
    times = np.linspace(0.0, 30.0, 997)
    a = Wind(4, 3, 0.0, gusts=gusts(7))
    b = Wind(4, 3, 0.0, gusts=gusts(7))
    c = Wind(4, 3, 0.0, gusts=gusts(8))
    forward = np.array([a.gust(t) for t in times])
    backward = np.array([b.gust(t) for t in times[::-1]])[::-1]   # far end drawn first
    assert np.array_equal(forward, backward)
    other = np.array([c.gust(t) for t in times])
    assert np.abs(forward - other).max() > 0.1
    assert not np.array_equal(forward[:, 0], forward[:, 1])          # members differ
    assert np.array_equal(a(np.zeros((4, 3)), 1.234), b.gust(1.234))  # no field: gusts only


def test_gusts_do_not_depend_on_the_control_step_and_are_integrated_exactly():
    """x(0.6) under gusts: the same for h = 1e-3, 7.5e-3, 0.02; solve_ivp's of the held gusts."""
    A = np.array([[-0.3, 0.4], [-0.4, -0.1]])
    dyn = dynamics(A, w0=[0.1, 0.0])
    ends = []
    for steps in (600, 80, 30):
        model = KinematicTeam(np.zeros((2, 2)), dynamics=dyn, wind=Wind(2, 2, 0.0, gusts(3)))
        for _ in range(steps):
            model.step(np.full((2, 2), 0.5), 0.6 / steps)
        ends.append(model.positions.copy())
    spread = max(np.abs(e - ends[0]).max() for e in ends)
    wind = Wind(2, 2, 0.0, gusts(3))
    y = np.zeros(4)
    rho = 0.01
    for j in range(60):                      # the held gusts, one lattice piece at a time
        g = wind.gust((j + 0.5) * rho)

        def rhs(t, y, g=g):
            return (y.reshape(2, 2) @ A.T + 0.5 + np.array([0.1, 0.0]) + g).ravel()

        y = solve_ivp(rhs, (j * rho, (j + 1) * rho), y, method='DOP853', rtol=1e-13,
                      atol=1e-15).y[:, -1]
    gap = np.abs(ends[0] - y.reshape(2, 2)).max()
    print(f'gust flights at three step sizes differ by {spread:.2e}; vs solve_ivp {gap:.2e}')
    assert spread < 1e-12
    assert gap < 1e-11
    assert np.abs(ends[0] - KinematicTeam(np.zeros((2, 2)), dynamics=dyn).step(
        np.full((2, 2), 0.5), 0.6)).max() > 1e-3


def test_gust_statistics_are_the_ou_process():
    """Stationary std σ and lag-one correlation e^{−ρ/τ} (a long seeded lattice, loose bounds)."""
    g = Wind(8, 3, 0.0, gusts=gusts(11, intensity=0.2, tau=0.1, rho=0.01)).gusts
    values = np.array([g.at_index(j) for j in range(20000)])      # (J, 8, 3)
    std = values.std()
    lag = np.mean(values[1:] * values[:-1]) / np.mean(values * values)
    print(f'std {std:.4f} (σ = 0.2), lag-1 correlation {lag:.4f} (e^(-0.1) = {np.exp(-0.1):.4f})')
    assert std == pytest.approx(0.2, rel=0.03)
    assert lag == pytest.approx(np.exp(-0.1), abs=0.01)


def test_wind_of_a_scenario():
    """wind_of: None without a block or with zero-intensity gusts; the field by entry point."""
    sc = ref.paper_fig1(10)
    assert wind_of(sc) is None
    assert wind_of(dataclasses.replace(sc, wind=WindSpec(gusts=gusts(intensity=0.0)))) is None
    wind = wind_of(dataclasses.replace(sc, wind=WindSpec(gusts=gusts(), field=CONSTANT_FIELD)))
    assert wind is not None
    X = np.zeros((3, 2))
    assert np.allclose(wind(X, 0.25) - wind.gust(0.25), [[wind_fields.CONSTANT, 0.0]] * 3)
    model = team_model(sc.starts, 'kinematic', wind=wind, t0=0.0)
    assert model.t == 0.0 and model.orientations.shape == (3, 4)


# --------------------------------------------------------------------------- known vs unknown

def test_known_mean_wind_beats_unknown_on_the_same_gusts():
    """
    A head wind known to the LQ (dynamics.w0) vs the same wind unknown (a field), same gusts.

    The true cost of each flight is J on the real mean-wind model (the gusts are in
    neither). Calm, the known plan flies its optimum (J = V) and the unknown one pays for
    not knowing; on the same gusts, for every seed, the known plan keeps at least half of
    that advantage in cost and in mean terminal error. (The feedback rejects most of a
    steady wind, so the margins are a few per cent; V of the unknown case is what it
    predicts for a calm world.)
    """
    mean = np.full(2, wind_fields.HEAD)
    model = dynamics(np.zeros((2, 2)), w0=mean)

    def fly(sc):
        plan = make_plan(sc)
        trajectory = simulate_plan(plan).trajectory
        J = team_cost(trajectory, plan.tube, sc.omega, sc.betas, sc.kappa, sc.targets,
                      dynamics=model).total
        return plan.predicted_cost, J, np.linalg.norm(trajectory.x[-1] - sc.targets, axis=1)

    def cases(base, wind):
        known = dataclasses.replace(base, dynamics=model, wind=wind)
        unknown = dataclasses.replace(base, wind=dataclasses.replace(
            wind or WindSpec(), field='support.wind_fields:headwind'))
        return fly(known), fly(unknown)

    print('\n| gusts | mean wind | V(t0, X0) | true J | terminal error per member | mean |')
    calm = cases(ref.paper_fig1(500), None)
    (V_known, J_known, miss_known), (_, J_unknown, miss_unknown) = calm
    assert J_known == pytest.approx(V_known, rel=1e-9)
    cost_gain = J_unknown - J_known
    miss_gain = miss_unknown.mean() - miss_known.mean()
    assert cost_gain > 0 and miss_gain > 0
    for seed in (None, 7, 8, 9):
        rows = calm if seed is None else cases(ref.paper_fig1(500), WindSpec(gusts=gusts(seed)))
        for label, (V, J, miss) in zip(('known (w0)', 'unknown'), rows):
            print(f'| {seed or "none"} | {label} | {V:.4f} | {J:.4f} | '
                  f'{np.array2string(miss, precision=4)} | {miss.mean():.4f} |')
        (_, J_known, miss_known), (_, J_unknown, miss_unknown) = rows
        assert J_unknown - J_known > 0.5 * cost_gain
        assert miss_unknown.mean() - miss_known.mean() > 0.5 * miss_gain
