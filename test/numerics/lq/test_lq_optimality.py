"""The team gains against independent expectations (the core numerics)."""

from __future__ import annotations

from hypothesis import assume, given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

from support import reference as ref
from team_control.errors import IllPosedError
from team_control.numerics.closed_loop import simulate, simulate_team
from team_control.numerics.evaluation.cost import team_cost
from team_control.numerics.lq.euler import solve_euler
from team_control.numerics.lq.moments import tube_moments, tube_points
from team_control.numerics.lq.problem import laplacian, TeamLQ
from team_control.numerics.lq.sampled import solve_sampled
from team_control.numerics.tube.ellipsoid import WaypointTube
from team_control.numerics.world.team_model import team_model


def tube_of(sc):
    """Build the waypoint tube of a test scenario."""
    return WaypointTube(sc.ellipsoid.knots, sc.horizon.t0, sc.horizon.theta)


def exact_gains(sc, tube=None):
    """Exact sampled-data gains of a scenario."""
    tube = tube or tube_of(sc)
    grid = sc.horizon.grid
    return solve_sampled(TeamLQ.from_scenario(sc), tube_moments(tube, grid), grid)


def closed_loop_cost(sc, gains, tube, order=10):
    """J on the simulated trajectory, by the member-wise evaluator at a higher order."""
    dynamics = getattr(sc, 'dynamics', None)
    if dynamics is not None:    # Case 3 (config/case3_drift.yaml): the model's exact flow
        model = team_model(sc.starts, dynamics=dynamics, t0=sc.horizon.t0)
        traj = simulate_team(gains, sc.starts, sc.names, model=model).trajectory
    else:
        traj = simulate(gains, sc.starts, sc.names)
    return team_cost(traj, tube, sc.omega, sc.betas, sc.kappa, sc.targets, order=order,
                     dynamics=dynamics).total


def rotation(angle, n):
    """Rotation by ``angle`` in the x-y plane of R^n."""
    R = np.eye(n)
    c, s = np.cos(angle), np.sin(angle)
    R[:2, :2] = [[c, -s], [s, c]]
    return R


# --------------------------------------------------------------------------------------
# J = V(t0, X0)

@st.composite
def random_scenarios(draw):
    """Well-posed random scenarios: m 2–8, n 2–3, unequal β, moving, turning tubes, t0 ≠ 0."""
    m = draw(st.integers(2, 8))
    n = draw(st.integers(2, 3))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    t0 = float(rng.uniform(-2, 2))
    theta = t0 + float(rng.uniform(0.5, 2.0))
    steps = int(rng.integers(20, 120))
    betas = rng.uniform(1.0, 8.0, m)
    knot_count = int(rng.integers(2, 5))
    # knot times not aligned with the grid; the first before t0, the last after θ
    times = np.sort(rng.uniform(t0, theta, knot_count - 2))
    times = np.concatenate([[t0 - 0.1], times, [theta + 0.05]])
    knots = []
    for k, t in enumerate(times):
        axes = np.diag(rng.uniform(0.2, 1.5, n))
        R = rotation(0.8 * k + rng.uniform(-0.3, 0.3), n)
        knots.append((t, rng.uniform(-2, 2, n), R @ axes @ R.T))
    q_max = max(np.linalg.eigvalsh(S).max() for _, _, S in knots)
    kappa = rng.uniform(0, 1, (m, m))
    kappa = np.triu(kappa, 1)
    kappa = kappa + kappa.T
    # scale κ up to 1.5× the W ⪰ 0 bound, so some W are indefinite (still mostly well-posed)
    bound = betas.min() / q_max / np.linalg.eigvalsh(laplacian(kappa)).max()
    kappa *= bound * float(rng.uniform(0.0, 1.5))
    starts = rng.uniform(-2, 2, (m, n))
    targets = rng.uniform(-2, 2, (m, n))
    return ref.scenario(starts, targets, betas, kappa, knots, t0=t0, theta=theta, steps=steps,
                        omega=float(rng.uniform(0.05, 1.0)))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_scenarios())
def test_closed_loop_cost_equals_value_random(sc):
    """For random well-posed scenarios the flown cost is the predicted V(t0, X0) (rel 1e-9)."""
    tube = tube_of(sc)
    try:
        gains = exact_gains(sc, tube)
    except IllPosedError:
        assume(False)
    V = gains.value(sc.starts)
    J = closed_loop_cost(sc, gains, tube)
    assert J == pytest.approx(V, rel=1e-9, abs=1e-12)


def test_closed_loop_cost_equals_value_shipped(shipped_plans):
    """Every shipped scenario: J (member-wise, order-10 quadrature) = V(t0, X0) to 1e-9."""
    for name, plan in shipped_plans.items():
        sc = plan.scenario
        J = closed_loop_cost(sc, plan.gains, plan.tube)
        assert J == pytest.approx(plan.predicted_cost, rel=1e-9), name


# --------------------------------------------------------------------------------------
# convergence to the continuous optimum (independent Riccati integration and BVP)

def test_second_order_convergence_to_continuous_optimum():
    """V_h − V_c shrinks ≈ 4× per halving of dt; below 1e-4 relative at 1 000 steps (Fig 1)."""
    sc = ref.paper_fig1()
    tube = tube_of(sc)
    Vc = ref.continuous_value(sc, tube)
    gaps = []
    for steps in (50, 100, 200, 400):
        s = ref.paper_fig1(steps)
        gaps.append(exact_gains(s, tube).value(s.starts) - Vc)
    ratios = np.array(gaps[:-1]) / np.array(gaps[1:])
    print('gaps', gaps, 'ratios', ratios)
    assert np.all(gaps > np.zeros(4)), 'the sampled-data optimum cannot beat the continuous one'
    assert np.all((ratios > 3.8) & (ratios < 4.2))
    gap_1000 = (exact_gains(sc, tube).value(sc.starts) - Vc) / Vc
    print('relative gap at 1000 steps', gap_1000)
    assert 0 < gap_1000 < 1e-4


def test_continuous_reference_agrees_with_hamiltonian_bvp():
    """The two independent continuous references agree (Riccati vs two-point BVP)."""
    sc = ref.paper_fig1()
    tube = tube_of(sc)
    assert ref.hamiltonian_bvp_cost(sc, tube) == pytest.approx(ref.continuous_value(sc, tube),
                                                               rel=1e-8)


def test_gains_tend_to_continuous_feedback_at_first_order():
    """K_k → P(t_k)/ω and k_k → p(t_k)/ω with an error halving with dt."""
    base = ref.scenario([[0, 0.5], [0.5, 0], [0, 0]], [[0.75, 0.75], [1.25, 1.25], [1, 1]],
                        [5.87, 5.88, 5.85], [[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]],
                        [(0.0, [0, 0], np.diag([0.3, 0.2])),
                         (1.0, [1, 1],
                          rotation(1.0, 2) @ np.diag([0.5, 0.2]) @ rotation(1.0, 2).T)])
    tube = tube_of(base)
    P_of = ref.continuous_riccati(base, tube)
    errors = []
    for steps in (100, 200, 400):
        sc = ref.scenario(base.starts, base.targets, base.betas, base.kappa,
                          [(k.t, k.center, k.shape) for k in base.ellipsoid.knots], steps=steps)
        g = exact_gains(sc, tube)
        eK = ek = 0.0
        for step, t in enumerate(sc.horizon.grid[:-1]):
            P, p, _ = P_of(t)
            eK = max(eK, np.abs(g.K[step] - P / sc.omega).max() / np.abs(P / sc.omega).max())
            ek = max(ek, np.abs(g.k[step] - p / sc.omega).max() / np.abs(p / sc.omega).max())
        errors.append((eK, ek))
    errors = np.array(errors)
    ratios = errors[:-1] / errors[1:]
    print('errors', errors, 'ratios', ratios)
    assert np.all((ratios > 1.8) & (ratios < 2.2))


# --------------------------------------------------------------------------------------
# structure: equal β, constant Q

def equal_beta_scenario(steps=200):
    """Equal β, constant rotated Q, unequal κ (m = 4, n = 2)."""
    S = rotation(0.4, 2) @ np.diag([0.6, 0.25]) @ rotation(0.4, 2).T
    kappa = np.array([[0, 0.3, 0.1, 0.4], [0.3, 0, 0.2, 0], [0.1, 0.2, 0, 0.5], [0.4, 0, 0.5, 0]])
    return ref.scenario([[0, 0.5], [0.5, 0], [0, 0], [0.3, 0.3]],
                        [[1, 1.2], [1.2, 1], [1, 1], [0.8, 0.9]], [3.0] * 4, kappa,
                        [(0.0, [0.2, 0.2], S), (1.0, [1, 1], S)], steps=steps, omega=0.2)


def test_equal_beta_gains_match_laplacian_modes():
    """
    Check that the equal-β team gains match the Laplacian modes.

    Diagonalising L_κ gives m independent n × n problems; the same recursion on each
    reproduces the team gains to 1e-10.
    """
    from team_control.numerics.lq.problem import TeamLQ as LQ

    sc = equal_beta_scenario()
    tube = tube_of(sc)
    grid = sc.horizon.grid
    moments = tube_moments(tube, grid)
    full = solve_sampled(LQ.from_scenario(sc), moments, grid)
    lam, U = np.linalg.eigh(laplacian(sc.kappa))
    n, m, beta = sc.dimension, sc.m, sc.betas[0]
    T = np.kron(U, np.eye(n))                     # X = T Z, Z = modal coordinates
    ones = U.T @ np.ones(m)                       # how much of q each mode is pulled to
    modal_target = (U.T @ sc.targets)             # Z target, (m, n)
    K = np.zeros_like(full.K)
    k = np.zeros_like(full.k)
    for j in range(m):
        mode = LQ(omega=sc.omega, beta=np.array([beta]), coupling=np.array([[lam[j]]]),
                  pull=np.array([beta * ones[j]]), constant_weight=beta * ones[j] ** 2,
                  target=modal_target[j:j + 1])
        g = solve_sampled(mode, moments, grid)
        K[:, j * n:(j + 1) * n, j * n:(j + 1) * n] = g.K
        k[:, j * n:(j + 1) * n] = g.k
    K_team = np.einsum('ab,kbc,dc->kad', T, K, T)
    k_team = k @ T.T
    assert np.abs(K_team - full.K).max() < 1e-10 * np.abs(full.K).max()
    assert np.abs(k_team - full.k).max() < 1e-10 * np.abs(full.k).max()


def closed_form_P(s, w, omega):
    """Scalar Riccati dP/ds = w − P²/ω, P(0) = 1 (docs/math.md §2), for w > 0."""
    a, b = np.sqrt(w / omega), np.sqrt(omega * w)
    th = np.tanh(a * s)
    return b * (1 + b * th) / (b + th)


def test_equal_beta_constant_Q_gains_match_closed_form_to_second_order():
    """
    Equal β, constant Q: the modes are scalar, P(s) has the closed form of docs/math.md §2.

    One sampled step of a scalar mode with weight w is exactly
    K = (P_{k+1} + w h/2) / (ω + h P_{k+1} + w h²/3) (stage moments of a constant w), so
    K_k computed from the closed-form P(θ − t_{k+1}) must match the planner's gains to
    O(dt²), and V(t0, ·) must match the closed form to O(dt²): gaps shrink 4× per halving.
    """
    gaps_K, gaps_P = [], []
    for steps in (200, 400, 800):
        sc = equal_beta_scenario(steps)
        g = exact_gains(sc)
        lam, U = np.linalg.eigh(laplacian(sc.kappa))
        q, Q = tube_of(sc).evaluate(np.array([0.0]))
        mu, V = np.linalg.eigh(np.linalg.inv(Q[0]))
        T = np.kron(U, V)
        w = (sc.betas[0] * mu[None, :] - lam[:, None]).ravel()   # mode weights, order of T
        assert np.all(w > 0)
        h, om = sc.horizon.dt, sc.omega
        gap = 0.0
        for step, t in enumerate(sc.horizon.grid[:-1]):
            P_next = closed_form_P(sc.horizon.theta - (t + h), w, om)
            K_mode = (P_next + w * h / 2) / (om + h * P_next + w * h ** 2 / 3)
            gap = max(gap, np.abs(g.K[step] - T @ np.diag(K_mode) @ T.T).max())
        gaps_K.append(gap)
        P0 = T @ np.diag(closed_form_P(sc.horizon.theta - sc.horizon.t0, w, om)) @ T.T
        gaps_P.append(np.abs(g.P0 - P0).max())
    for gaps in (gaps_K, gaps_P):
        ratios = np.array(gaps[:-1]) / np.array(gaps[1:])
        print('gaps', gaps, 'ratios', ratios)
        assert np.all((ratios > 3.7) & (ratios < 4.3))
    assert gaps_K[-1] < 1e-4 * np.abs(g.K).max()


# --------------------------------------------------------------------------------------
# ill-posedness

def conjugate_point_scenario(steps=1000):
    """
    Return a conjugate-point scenario and its (w, ω).

    m = 2, equal β, constant Q = ρI; the difference mode has w = β/ρ − 2κ < 0.
    """
    rho, beta, kappa, omega = 0.25, 1.0, 6.0, 0.1
    return ref.scenario([[0, 0], [0.1, 0]], [[1, 1], [1.1, 1]], [beta, beta],
                        [[0, kappa], [kappa, 0]],
                        [(0.0, [0, 0], rho * np.eye(2)), (1.0, [1, 1], rho * np.eye(2))],
                        steps=steps, omega=omega), (beta / rho - 2 * kappa, omega)


def analytic_escape_time(w, omega, theta=1.0):
    """θ − s*, s* = (π/2 + arctan(1/√(ω|w|)))/√(|w|/ω) (docs/math.md §2)."""
    s = (np.pi / 2 + np.arctan(1 / np.sqrt(omega * abs(w)))) / np.sqrt(abs(w) / omega)
    return theta - s


def euler_mode_escape_time(w, omega, t):
    """
    Where the paper's explicit Euler on the difference mode alone stops: the scalar p.

    p(θ) = 1, p_k = p_{k+1} + h (w − p_{k+1}²/ω), declared escaped at t_{k+1} once
    1 + (h/ω) p_{k+1} ≤ 0 (the step's own stability condition); None if it never does.
    """
    p = 1.0
    for step in range(len(t) - 2, -1, -1):
        h = t[step + 1] - t[step]
        if 1.0 + (h / omega) * p <= 0.0:
            return float(t[step + 1])
        p += h * (w - p * p / omega)
    return None


@pytest.mark.parametrize('solver', ['exact', 'euler'])
def test_conjugate_point_rejected_with_analytic_escape_time(solver):
    """
    A scenario with a known conjugate point is rejected at the right control step.

    Exact: within one control step h of the analytic θ − s*. Euler (first order in h, its
    escape 3 steps from the analytic one at h = 1e-3): at the step where the same scheme
    run on the scalar difference mode escapes, and within O(h) of the analytic one.
    """
    sc, (w, omega) = conjugate_point_scenario()
    t_star = analytic_escape_time(w, omega)
    assert 0 < t_star < 1
    h = (sc.horizon.theta - sc.horizon.t0) / sc.horizon.steps
    tube = tube_of(sc)
    grid = sc.horizon.grid
    with pytest.raises(IllPosedError) as info:
        if solver == 'exact':
            solve_sampled(TeamLQ.from_scenario(sc), tube_moments(tube, grid), grid)
        else:
            solve_euler(TeamLQ.from_scenario(sc), tube_points(tube, grid))
    escape = info.value.escape_time
    mode = euler_mode_escape_time(w, omega, grid)
    print(solver, 'escape', escape, 'analytic', t_star, 'scalar Euler', mode, 'h', h)
    if solver == 'exact':
        assert abs(escape - t_star) <= h
    else:
        assert mode is not None and abs(escape - mode) <= h / 2     # the same step
        assert abs(escape - t_star) <= 10 * h


# --------------------------------------------------------------------------------------
# the DP step itself

def test_control_minimises_stage_cost_plus_value():
    """U_k minimises stage cost + V_{k+1}: perturbing it raises the sum, quadratically."""
    sc = ref.scenario([[0, 0.5], [0.5, 0], [0, 0]], [[0.75, 0.75], [1.25, 1.25], [1, 1]],
                      [5.87, 5.88, 5.85], [[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]],
                      [(0.0, [0, 0], np.diag([0.3, 0.2])),
                       (1.0, [1, 1], rotation(1.0, 2) @ np.diag([0.5, 0.2]) @ rotation(1.0, 2).T)],
                      steps=50)
    tube = tube_of(sc)
    grid = sc.horizon.grid
    lq = TeamLQ.from_scenario(sc)
    moments = tube_moments(tube, grid)
    gains = solve_sampled(lq, moments, grid)
    rng = np.random.default_rng(3)
    for step in (0, 17, 49):
        tail = solve_sampled(lq, type(moments)(*(a[step + 1:] for a in
                                                 (moments.h, moments.Qinv, moments.Qinv_q,
                                                  moments.qQq))), grid[step + 1:]) \
            if step < 49 else None
        X = rng.uniform(-1, 1, sc.m * sc.dimension)
        U_star = -(gains.K[step] @ X + gains.k[step])
        h = grid[step + 1] - grid[step]

        def total(U):
            """Stage cost over [t_k, t_k+1] (member-wise evaluator) + V_{k+1}(X + hU)."""
            from team_control.numerics.core.trajectory import Trajectory
            one = Trajectory(t=grid[step:step + 2],
                             x=np.stack([X, X + h * U]).reshape(2, sc.m, -1),
                             u=U.reshape(1, sc.m, -1), names=sc.names)
            stage = team_cost(one, tube, sc.omega, sc.betas, sc.kappa, sc.targets, order=10)
            running = stage.total - stage.terminal
            if tail is None:
                return running + stage.terminal
            return running + tail.value(X + h * U)

        f0 = total(U_star)
        for _ in range(3):
            d = rng.normal(size=U_star.shape)
            rises = [total(U_star + eps * d) - f0 for eps in (1e-2, 2e-2)]
            assert rises[0] > 0 and rises[1] > 0
            assert rises[1] / rises[0] == pytest.approx(4.0, rel=1e-4)


# --------------------------------------------------------------------------------------
# the paper's Euler

def test_paper_euler_at_100_steps_versus_exact():
    """Prints why exact: Euler's predicted V is not the cost its own closed loop incurs."""
    sc = ref.paper_fig1(100)
    tube = tube_of(sc)
    lq = TeamLQ.from_scenario(sc)
    grid = sc.horizon.grid
    euler = solve_euler(lq, tube_points(tube, grid))
    exact = solve_sampled(lq, tube_moments(tube, grid), grid)
    V_e, J_e = euler.value(sc.starts), closed_loop_cost(sc, euler, tube)
    V_x, J_x = exact.value(sc.starts), closed_loop_cost(sc, exact, tube)
    print(f'\nFigure 1 data, 100 steps:\n'
          f'  euler: predicted V = {V_e:.9f}, closed-loop J = {J_e:.9f}, '
          f'V off by {(V_e - J_e) / J_e:+.2%}\n'
          f'  exact: predicted V = {V_x:.9f}, closed-loop J = {J_x:.9f}, '
          f'V off by {(V_x - J_x) / J_x:+.1e}\n'
          f'  euler closed loop costs {(J_e - J_x) / J_x:+.3%} more than the exact optimum')
    assert J_x == pytest.approx(V_x, rel=1e-9)
    assert J_e > J_x                       # the exact gains are optimal among step controls
    assert abs(V_e - J_e) / J_e > 0.01     # Euler's V formula is off by percent
