"""
Tubes: the waypoint tube, the optimal (Kurzhanski–Mesyats LQ) tube and the tube report.

Expectations are independent of the code under test: closed forms of the scalar
Euler–Lagrange equations, quadrature of the cost, re-integration of the matrix
dynamics (not the svec form), and perturbations of the optimal controls.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from team_control.errors import IllPosedError
from team_control.numerics.tube.build import build_tube
from team_control.numerics.tube.ellipsoid import WaypointTube
from team_control.numerics.tube.optimal import OptimalTube, smat, svec
from team_control.numerics.tube.report import sample_times, tube_report
from team_control.scenario import (Bounds, Horizon, Knot, OptimalTubeSpec, TargetSet, TubeWeights,
                                   WaypointTubeSpec)

RNG = np.random.default_rng(20220612)


def spd(n: int, low: float = 0.3) -> np.ndarray:
    """Return a random symmetric positive definite matrix with eigenvalues ≥ low."""
    X = RNG.normal(size=(n, n))
    return X @ X.T / n + low * np.eye(n)


def sym(n: int) -> np.ndarray:
    """Return a random symmetric matrix."""
    X = RNG.normal(size=(n, n))
    return 0.5 * (X + X.T)


def optimal_spec(n: int = 2, *, q0=None, Q0=None, m_f=None, M=None, sigma: float = 0.1,
                 A=None, B=None, C=None, T=None, alpha1: float = 1.0, alpha2: float = 1.0,
                 beta1: float = 0.0, beta2: float = 0.0, D_center=None, D_shape=None,
                 bounds: Bounds = Bounds()) -> OptimalTubeSpec:
    """Build an OptimalTubeSpec with defaults A = 0, B = C = I, T = 0, D = I."""
    eye, zero = np.eye(n), np.zeros((n, n))
    return OptimalTubeSpec(
        center=np.zeros(n) if q0 is None else np.asarray(q0, float),
        shape=0.25 * eye if Q0 is None else np.asarray(Q0, float),
        target=TargetSet(np.ones(n) if m_f is None else np.asarray(m_f, float),
                         0.5 * eye if M is None else np.asarray(M, float), sigma),
        A=zero if A is None else A, B=eye if B is None else B, C=eye if C is None else C,
        T=zero if T is None else T,
        weights=TubeWeights(alpha1, alpha2, beta1, beta2,
                            eye if D_center is None else D_center,
                            eye if D_shape is None else D_shape),
        bounds=bounds)


def scalar_optimum(tau: np.ndarray, x0: float, xf: float, alpha: float, c: float, d: float,
                   L: float) -> tuple[np.ndarray, np.ndarray]:
    """
    x(τ), x'(τ) minimising ∫_0^L α x'² + c x² dτ + d (x(L) − xf)², x(0) = x0.

    Euler–Lagrange α x'' = c x, transversality α x'(L) = −d (x(L) − xf):
    c > 0: x = x0 cosh kτ + b sinh kτ, k = √(c/α);  c = 0: x = x0 + b τ;
    c < 0: x = x0 cos wτ + b sin wτ, w = √(−c/α) (well-posed only).
    """
    if c > 0:
        k = np.sqrt(c / alpha)
        ch, sh = np.cosh(k * L), np.sinh(k * L)
        b = (d * (xf - x0 * ch) - alpha * k * x0 * sh) / (alpha * k * ch + d * sh)
        return (x0 * np.cosh(k * tau) + b * np.sinh(k * tau),
                k * (x0 * np.sinh(k * tau) + b * np.cosh(k * tau)))
    if c == 0:
        b = d * (xf - x0) / (alpha + d * L)
        return x0 + b * tau, b + 0 * tau
    w = np.sqrt(-c / alpha)
    co, si = np.cos(w * L), np.sin(w * L)
    b = (d * (xf - x0 * co) + alpha * w * x0 * si) / (alpha * w * co + d * si)
    return (x0 * np.cos(w * tau) + b * np.sin(w * tau),
            w * (-x0 * np.sin(w * tau) + b * np.cos(w * tau)))


def closed_form_shape(t: np.ndarray, spec: OptimalTubeSpec, t0: float, theta: float,
                      d_diag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Q(t), V(t) for T = 0, B = I, D_s = diag(d_diag), entry by entry.

    [E, D_s E] = Σ_ab d_b E_ab²: entry (a, b) has terminal weight (d_a + d_b)/2.
    """
    n = spec.shape.shape[0]
    w = spec.weights
    Q = np.zeros((len(t), n, n))
    V = np.zeros((len(t), n, n))
    for a in range(n):
        for b in range(a, n):
            x, dx = scalar_optimum(t - t0, spec.shape[a, b], spec.target.shape[a, b], w.alpha2,
                                   w.beta2 - w.beta1, 0.5 * (d_diag[a] + d_diag[b]), theta - t0)
            Q[:, a, b] = Q[:, b, a] = x
            V[:, a, b] = V[:, b, a] = dx
    return Q, V


def running_cost(tube: OptimalTube, t: float) -> float:
    """α1⟨v,v⟩ + α2[V,V] + (β2 − β1)[Q,Q] at t, from the tube's public methods."""
    w = tube.spec.weights
    v, V = tube.controls(np.array([t]))
    _, Q = tube.evaluate(np.array([t]))
    return (w.alpha1 * np.sum(v ** 2) + w.alpha2 * np.sum(V ** 2)
            + (w.beta2 - w.beta1) * np.sum(Q ** 2))


def terminal_cost(spec: OptimalTubeSpec, q: np.ndarray, Q: np.ndarray) -> float:
    """⟨q − m_f, D_c (q − m_f)⟩ + [Q − M, D_s (Q − M)] (paper eq 16), [X, Y] = tr(XᵀY)."""
    dq = q - spec.target.center
    dQ = Q - spec.target.shape
    return float(dq @ spec.weights.D_center @ dq + np.trace(dQ.T @ spec.weights.D_shape @ dQ))


# ---------------------------------------------------------------- waypoint tube

def waypoint_knots() -> tuple[Knot, ...]:
    """Three knots in 2-D; the middle one at t = 0.3."""
    return (Knot(0.0, np.array([0.0, 0.0]), np.diag([0.2, 0.25])),
            Knot(0.3, np.array([0.6, 0.0]), np.array([[0.5, 0.1], [0.1, 0.25]])),
            Knot(1.0, np.array([0.6, 1.4]), np.diag([0.5, 0.95])))


def test_waypoint_interpolates_knots_and_midpoints():
    knots = waypoint_knots()
    tube = WaypointTube(knots, 0.0, 1.0)
    q, Q = tube.evaluate(np.array([k.t for k in knots]))
    np.testing.assert_allclose(q, [k.center for k in knots], atol=1e-15)
    np.testing.assert_allclose(Q, [k.shape for k in knots], atol=1e-15)
    mid = np.array([0.15, 0.65])
    q, Q = tube.evaluate(mid)
    for j in range(2):
        np.testing.assert_allclose(q[j], 0.5 * (knots[j].center + knots[j + 1].center), atol=1e-15)
        np.testing.assert_allclose(Q[j], 0.5 * (knots[j].shape + knots[j + 1].shape), atol=1e-15)
    assert tube.dimension == 2


def test_waypoint_controls_are_finite_differences_and_breakpoints():
    knots = waypoint_knots()
    tube = WaypointTube(knots, 0.0, 1.0)
    np.testing.assert_array_equal(tube.breakpoints, [0.3])
    t = np.array([0.0, 0.1, 0.29, 0.3, 0.5, 0.99, 1.0])
    v, V = tube.controls(t)
    h = 1e-6
    inner = np.array([0.1, 0.5, 0.99])
    q_plus, Q_plus = tube.evaluate(inner + h)
    q_minus, Q_minus = tube.evaluate(inner - h)
    v_in, V_in = tube.controls(inner)
    np.testing.assert_allclose(v_in, (q_plus - q_minus) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(V_in, (Q_plus - Q_minus) / (2 * h), atol=1e-8)
    seg0 = ((knots[1].center - knots[0].center) / 0.3, (knots[1].shape - knots[0].shape) / 0.3)
    seg1 = ((knots[2].center - knots[1].center) / 0.7, (knots[2].shape - knots[1].shape) / 0.7)
    for j, segment in enumerate([seg0, seg0, seg0, seg1, seg1, seg1, seg1]):
        np.testing.assert_allclose(v[j], segment[0], atol=1e-14)
        np.testing.assert_allclose(V[j], segment[1], atol=1e-14)


def test_waypoint_breakpoints_exclude_knots_outside_the_horizon():
    knots = (Knot(-1.0, np.zeros(2), np.eye(2)), Knot(0.5, np.ones(2), np.eye(2)),
             Knot(2.0, np.zeros(2), np.eye(2)))
    tube = WaypointTube(knots, 0.0, 1.0)
    np.testing.assert_array_equal(tube.breakpoints, [0.5])
    with pytest.raises(ValueError):
        WaypointTube(knots[1:], 0.0, 1.0)


# ---------------------------------------------------------------- optimal tube

def test_svec_is_an_isometry():
    X, Y = sym(3), sym(3)
    assert svec(X) @ svec(Y) == pytest.approx(np.trace(X @ Y), rel=1e-14)
    np.testing.assert_allclose(smat(svec(X)), X, atol=1e-15)


def test_center_straight_line_closed_form():
    """A = 0, C = I, D_c = d I: v = d (m_f − q0)/(α1 + d (θ − t0)), q a straight line."""
    d, alpha1, t0, theta = 3.0, 0.7, 0.5, 2.0
    q0, m_f = np.array([0.1, -0.3, 0.2]), np.array([1.0, 2.0, -0.5])
    spec = optimal_spec(3, q0=q0, m_f=m_f, alpha1=alpha1, D_center=d * np.eye(3))
    tube = OptimalTube(spec, t0, theta)
    v_expected = d * (m_f - q0) / (alpha1 + d * (theta - t0))
    t = np.linspace(t0, theta, 41)
    q, _ = tube.evaluate(t)
    v, _ = tube.controls(t)
    np.testing.assert_allclose(v, np.broadcast_to(v_expected, v.shape), atol=1e-9)
    np.testing.assert_allclose(q, q0 + (t - t0)[:, None] * v_expected, atol=1e-9)
    cost = alpha1 * v_expected @ v_expected * (theta - t0) + d * np.sum(
        (q0 + (theta - t0) * v_expected - m_f) ** 2)
    assert tube.center_lq.cost == pytest.approx(cost, rel=1e-9)
    assert tube.dimension == 3 and tube.breakpoints.size == 0


@pytest.mark.parametrize('beta1, beta2', [(0.0, 4.0), (1.5, 1.5), (2.0, 0.0)])
def test_shape_closed_form(beta1, beta2):
    """T = 0, B = I, D_s = d I: each entry solves α2 Q'' = (β2 − β1) Q (cosh, line, cos)."""
    d, t0, theta = 2.5, 0.0, 1.0
    Q0 = np.array([[0.4, 0.1], [0.1, 0.3]])
    M = np.array([[0.9, -0.2], [-0.2, 0.6]])
    spec = optimal_spec(2, Q0=Q0, M=M, alpha2=0.8, beta1=beta1, beta2=beta2,
                        D_shape=d * np.eye(2))
    tube = OptimalTube(spec, t0, theta)
    t = np.linspace(t0, theta, 51)
    _, Q = tube.evaluate(t)
    _, V = tube.controls(t)
    Q_expected, V_expected = closed_form_shape(t, spec, t0, theta, np.array([d, d]))
    np.testing.assert_allclose(Q, Q_expected, atol=1e-8)
    np.testing.assert_allclose(V, V_expected, atol=1e-8)


def general_spec(n: int = 3, beta1: float = 0.5, beta2: float = 2.0, D_scale: float = 1.0,
                 T=None) -> OptimalTubeSpec:
    """Build a spec with every matrix generic (random, fixed seed)."""
    return optimal_spec(
        n, q0=RNG.normal(size=n), Q0=spd(n), m_f=RNG.normal(size=n), M=spd(n),
        A=0.5 * RNG.normal(size=(n, n)), B=np.eye(n) + 0.3 * RNG.normal(size=(n, n)),
        C=np.eye(n) + 0.3 * RNG.normal(size=(n, n)),
        T=0.5 * RNG.normal(size=(n, n)) if T is None else T,
        alpha1=0.6, alpha2=1.3, beta1=beta1, beta2=beta2,
        D_center=2.0 * spd(n), D_shape=D_scale * spd(n),
        bounds=Bounds(lambda_minus=0.2, lambda_plus=3.0))


def test_cost_equals_quadrature_of_the_returned_tube():
    t0, theta = 0.0, 1.5
    spec = general_spec()
    tube = OptimalTube(spec, t0, theta)
    running, _ = quad(lambda t: running_cost(tube, t), t0, theta, epsabs=1e-13,
                      epsrel=1e-13, limit=200)
    q, Q = tube.evaluate(np.array([theta]))
    psi = running + terminal_cost(spec, q[0], Q[0])
    assert tube.cost == pytest.approx(psi, rel=1e-8, abs=1e-10)
    constant = (theta - t0) * (0.5 * 3.0 ** 2 - 2.0 * 0.2 ** 2)
    assert tube.cost_with_constants == pytest.approx(psi + constant, rel=1e-8)


def test_cost_with_constants_needs_the_lambdas():
    tube = OptimalTube(optimal_spec(2, beta1=1.0, beta2=2.0), 0.0, 1.0)
    assert tube.constant_cost is None and tube.cost_with_constants is None
    tube = OptimalTube(optimal_spec(2), 0.0, 1.0)
    assert tube.constant_cost == 0.0 and tube.cost_with_constants == tube.cost


def reintegrate(spec: OptimalTubeSpec, t0: float, theta: float, control):
    """
    Integrate eqs 2–3 in matrix form with control(t) -> (v, V), and Ψ (running + terminal).

    Returns (q(θ), Q(θ), Ψ, dense solution of (q, vec Q)).
    """
    n = spec.center.shape[0]
    A, B, C, T = spec.A, spec.B, spec.C, spec.T
    w = spec.weights

    def rhs(t, y):
        q, Q = y[:n], y[n:n + n * n].reshape(n, n)
        v, V = control(t)
        dq = A @ q + C @ v
        dQ = T @ Q + Q @ T.T + B @ V @ B.T
        L = (w.alpha1 * v @ v + w.alpha2 * np.trace(V.T @ V)
             + (w.beta2 - w.beta1) * np.trace(Q.T @ Q))
        return np.concatenate([dq, dQ.ravel(), [L]])

    y0 = np.concatenate([spec.center, spec.shape.ravel(), [0.0]])
    sol = solve_ivp(rhs, (t0, theta), y0, method='DOP853', rtol=1e-12, atol=1e-13,
                    dense_output=True)
    q, Q = sol.y[:n, -1], sol.y[n:n + n * n, -1].reshape(n, n)
    return q, Q, sol.y[-1, -1] + terminal_cost(spec, q, Q), sol.sol


def test_rotation_matrix_dynamics_and_perturbations():
    """
    Check rotation-matrix dynamics and perturbations of the optimal tube.

    T skew (rotation), small D_s: the returned controls reproduce the tube through the
    matrix ODE, and a smooth perturbation ε(δv, δV) raises Ψ by exactly c ε² (LQ).
    """
    n, t0, theta = 3, 0.0, 2.0
    W = RNG.normal(size=(n, n))
    spec = general_spec(n, beta1=0.2, beta2=1.0, D_scale=0.05, T=W - W.T)
    tube = OptimalTube(spec, t0, theta)

    def optimal(t):
        v, V = tube.controls(np.array([t]))
        return v[0], V[0]

    q_end, Q_end, psi0, dense = reintegrate(spec, t0, theta, optimal)
    t = np.linspace(t0, theta, 31)
    q, Q = tube.evaluate(t)
    y = dense(t)
    np.testing.assert_allclose(q, y[:n].T, atol=1e-8)
    np.testing.assert_allclose(Q, y[n:n + n * n].T.reshape(-1, n, n), atol=1e-8)
    np.testing.assert_allclose(Q, Q.transpose(0, 2, 1), atol=1e-14)
    assert psi0 == pytest.approx(tube.cost, rel=1e-8)

    a, S1, S2 = RNG.normal(size=n), sym(n), sym(n)

    def perturbed(eps):
        def control(t):
            v, V = optimal(t)
            return (v + eps * np.sin(np.pi * t / theta + 0.3) * a,
                    V + eps * (np.cos(1.7 * t) * S1 + t ** 2 * S2))
        return reintegrate(spec, t0, theta, control)[2]

    h = 0.05
    up, down, twice = perturbed(h), perturbed(-h), perturbed(2 * h)
    assert up > psi0 and down > psi0
    gain = up - psi0
    assert abs(up - down) < 1e-6 * gain            # no first-order term: stationary
    assert (twice - psi0) / gain == pytest.approx(4.0, rel=1e-5)   # exactly quadratic


def test_escape_time_matches_the_scalar_riccati():
    """
    Check that the escape time matches the scalar Riccati equation.

    T = 0, B = I, β1 − β2 = c: −P' = −P²/α2 − c, P(θ) = d escapes at
    θ − s*, s* = (arctan(d/(α2 w)) + π/2)/w, w = √(c/α2).
    """
    alpha2, c, d, t0, theta = 1.0, 100.0, 1.0, 0.0, 1.0
    spec = optimal_spec(2, alpha2=alpha2, beta1=c, beta2=0.0, D_shape=d * np.eye(2))
    with pytest.raises(IllPosedError) as info:
        OptimalTube(spec, t0, theta)
    w = np.sqrt(c / alpha2)
    expected = theta - (np.arctan(d / (alpha2 * w)) + np.pi / 2) / w
    assert info.value.problem == 'tube'
    assert abs(info.value.escape_time - expected) < 0.01 * (theta - t0)
    assert info.value.escape_time == pytest.approx(expected, abs=1e-6)
    # the same β's on a horizon shorter than s* are well-posed
    OptimalTube(spec, theta - 0.9 * (theta - expected), theta)


def test_build_tube_dispatches_and_rejects_bad_weights():
    horizon = Horizon(0.0, 1.0, 10)
    assert isinstance(build_tube(optimal_spec(2), horizon), OptimalTube)
    assert isinstance(build_tube(WaypointTubeSpec(waypoint_knots()), horizon), WaypointTube)
    with pytest.raises(ValueError):
        OptimalTube(optimal_spec(2, alpha2=0.0), 0.0, 1.0)


# ---------------------------------------------------------------- tube report

def test_report_on_a_waypoint_tube_with_known_extremes():
    """Knots 0, 0.5, 1: |v|² = 4 then 1; [V,V] = 0.36 then 1.25; [Q,Q] from 0.1025 to 1.25."""
    knots = (Knot(0.0, np.array([0.0, 0.0]), np.diag([0.2, 0.25])),
             Knot(0.5, np.array([1.0, 0.0]), np.diag([0.5, 0.25])),
             Knot(1.0, np.array([1.0, 0.5]), np.diag([1.0, 0.5])))
    horizon = Horizon(0.0, 1.0, 10)
    target = TargetSet(np.array([1.1, 0.5]), np.diag([1.0, 0.6]), 0.2)
    first = WaypointTubeSpec(knots, target, Bounds(mu=2.5, upsilon=1.2, lambda_minus=0.3,
                                                   lambda_plus=1.1))
    tube = build_tube(first, horizon)
    report = tube_report(tube, first, horizon)
    pd, speed, rate = report['positive_definite'], report['center_speed'], report['shape_rate']
    upper, lower, hit = report['size_upper'], report['size_lower'], report['target']
    assert pd.ok and pd.value == pytest.approx(0.2) and pd.time == 0.0
    assert speed.value == pytest.approx(4.0) and speed.margin == pytest.approx(6.25 - 4.0)
    assert speed.time == 0.0
    assert rate.value == pytest.approx(1.25) and rate.time == 0.5
    assert rate.margin == pytest.approx(1.44 - 1.25)
    assert upper.value == pytest.approx(1.25) and upper.time == 1.0
    assert upper.margin == pytest.approx(1.21 - 1.25) and not upper.ok
    assert lower.value == pytest.approx(0.1025) and lower.time == 0.0
    assert lower.margin == pytest.approx(0.1025 - 0.09) and lower.ok
    assert hit.value == pytest.approx(0.01 + 0.01) and hit.margin == pytest.approx(0.04 - 0.02)
    assert hit.ok and hit.time == 1.0
    assert not report.ok                                  # [Q,Q] ≤ λ₊² fails at t = 1

    second = WaypointTubeSpec(knots, TargetSet(target.center, target.shape, 0.1),
                              Bounds(mu=1.5, upsilon=1.0, lambda_minus=0.33, lambda_plus=1.2))
    report = tube_report(tube, second, horizon)
    assert report['center_speed'].margin == pytest.approx(2.25 - 4.0)
    assert report['shape_rate'].margin == pytest.approx(1.0 - 1.25)
    assert report['size_lower'].margin == pytest.approx(0.1025 - 0.1089)
    assert report['size_upper'].ok
    assert report['target'].margin == pytest.approx(0.01 - 0.02)
    assert [c.ok for c in report.checks] == [True, False, False, True, False, False]


def test_report_not_given_and_output_formats():
    horizon = Horizon(0.0, 1.0, 10)
    spec = WaypointTubeSpec(waypoint_knots())
    report = tube_report(build_tube(spec, horizon), spec, horizon)
    assert [c.given for c in report.checks] == [True, False, False, False, False, False]
    assert report.ok
    lines = report.lines()
    assert len(lines) == 6 and lines[0].startswith('  Q(t) > 0 throughout      ok     min eig')
    assert all('not given' in line for line in lines[1:])
    data = json.loads(json.dumps(report.to_dict()))
    assert data['ok'] is True and data['checks']['target']['ok'] is None
    assert isinstance(data['checks']['positive_definite']['value'], float)
    assert data['samples'] == report.samples >= 2001


def test_sample_times_cover_grid_steps_and_breakpoints():
    horizon = Horizon(0.0, 1.0, 1000)
    tube = WaypointTube(waypoint_knots(), 0.0, 1.0)
    t = sample_times(tube, horizon)
    assert t.size == 5001 and t[0] == 0.0 and t[-1] == 1.0
    assert np.all(np.isin(horizon.grid, t)) and 0.3 in t
    assert np.all(np.diff(t) > 0)


def test_report_finds_a_non_positive_definite_knot():
    """
    Check that the report finds a non-positive-definite knot.

    Unit test of the detector only: the scenario loader rejects such a knot, and linear
    interpolation of positive definite knots is positive definite (λ_min is concave).
    """
    knots = (Knot(0.0, np.zeros(2), np.eye(2)),
             Knot(0.4, np.zeros(2), np.array([[1.0, 1.2], [1.2, 1.0]])),
             Knot(1.0, np.zeros(2), np.eye(2)))
    horizon = Horizon(0.0, 1.0, 5)
    spec = WaypointTubeSpec(knots)
    report = tube_report(build_tube(spec, horizon), spec, horizon)
    check = report['positive_definite']
    assert not check.ok and not report.ok
    assert check.value == pytest.approx(-0.2) and check.time == pytest.approx(0.4)
    assert 'FAIL' in report.lines()[0]


def test_optimal_tube_can_leave_the_positive_definite_cone():
    """
    An honest indefinite optimal tube: T = 0, B = I, D_s = diag(100, 1), β2 − β1 = 100.

    Entries (1,1), (1,2), (2,2) reach b(d) M_ab with b(d) ≈ d/(α2 k + d) and terminal
    weights 100, 50.5, 1; b is concave in d, so b(50.5)² > b(100) b(1) and Q(θ) ≈
    [[0.91, 0.42], [0.42, 0.09]] is indefinite although Q0 = I and M = [[1, .5], [.5, 1]]
    are positive definite.
    """
    t0, theta = 0.0, 1.0
    d = np.array([100.0, 1.0])
    spec = optimal_spec(2, Q0=np.eye(2), M=np.array([[1.0, 0.5], [0.5, 1.0]]), alpha2=1.0,
                        beta1=0.0, beta2=100.0, D_shape=np.diag(d))
    tube = OptimalTube(spec, t0, theta)
    horizon = Horizon(t0, theta, 100)
    t = sample_times(tube, horizon)
    Q_expected, _ = closed_form_shape(t, spec, t0, theta, d)
    eig = np.linalg.eigvalsh(Q_expected)[:, 0]
    report = tube_report(tube, spec, horizon)
    check = report['positive_definite']
    assert eig.min() < -0.05                              # the closed form is indefinite
    assert not check.ok
    assert check.value == pytest.approx(eig.min(), abs=1e-8)
    assert check.time == t[np.argmin(eig)] == theta


def test_report_on_the_optimal_straight_line():
    """A = 0, C = I, D_c = d I: ⟨v, v⟩ is constant, the terminal miss is known."""
    d, alpha1 = 4.0, 1.0
    q0, m_f = np.array([0.0, 0.0]), np.array([1.0, 1.0])
    v = d * (m_f - q0) / (alpha1 + d)
    horizon = Horizon(0.0, 1.0, 50)
    spec = optimal_spec(2, q0=q0, m_f=m_f, alpha1=alpha1, D_center=d * np.eye(2),
                        Q0=0.5 * np.eye(2), M=0.5 * np.eye(2), sigma=0.3,
                        bounds=Bounds(mu=np.sqrt(v @ v) * 1.01))
    report = tube_report(build_tube(spec, horizon), spec, horizon)
    speed, hit = report['center_speed'], report['target']
    assert speed.value == pytest.approx(v @ v, rel=1e-9)
    assert speed.margin == pytest.approx((1.01 ** 2 - 1) * (v @ v), rel=1e-6) and speed.ok
    miss = q0 + v - m_f
    assert hit.value == pytest.approx(miss @ miss, rel=1e-8)   # Q stays at M = Q0
    assert hit.margin == pytest.approx(0.09 - miss @ miss, rel=1e-7) and hit.ok


def test_make_plan_refuses_a_tube_that_leaves_the_positive_definite_cone():
    """The indefinite optimal tube above: make_plan fails at once, naming the field and t."""
    import dataclasses

    from support.reference import paper_fig1
    from team_control.errors import ScenarioConflict
    from team_control.numerics.plan import make_plan

    spec = optimal_spec(2, Q0=np.eye(2), M=np.array([[1.0, 0.5], [0.5, 1.0]]), alpha2=1.0,
                        beta1=0.0, beta2=100.0, D_shape=np.diag([100.0, 1.0]))
    scenario = dataclasses.replace(paper_fig1(100), ellipsoid=spec)
    for method in ('exact', 'euler'):   # refused before any quadrature near the pole
        with pytest.raises(ScenarioConflict,
                           match=r'^ellipsoid: .*not positive definite at t = 1 '):
            make_plan(scenario, method=method)
