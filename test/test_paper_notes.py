"""Where the implementation departs from the paper, shown (docs/paper-notes.md)."""

from __future__ import annotations

import numpy as np
import pytest

from support import reference as ref
from team_control.numerics.closed_loop import simulate
from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.evaluation.cost import team_cost
from team_control.numerics.evaluation.metrics import closest_approach
from team_control.numerics.lq.moments import tube_moments
from team_control.numerics.lq.problem import TeamLQ
from team_control.numerics.lq.sampled import solve_sampled
from team_control.numerics.tube.ellipsoid import WaypointTube


def tube_of(sc):
    """Build the waypoint tube of a test scenario."""
    return WaypointTube(sc.ellipsoid.knots, sc.horizon.t0, sc.horizon.theta)


def blocks(P, n, i, j):
    """Return the (i, j) n × n block of a stacked matrix."""
    return P[i * n:(i + 1) * n, j * n:(j + 1) * n]


def rotating_scenario():
    """Unequal β and a Q that keeps rotating: the blocks of P do not commute."""
    def rotated(t):
        c, s = np.cos(2.5 * t), np.sin(2.5 * t)
        R = np.array([[c, -s], [s, c]])
        return R @ np.diag([0.6, 0.15]) @ R.T

    return ref.scenario([[0, 0.5], [0.5, 0], [0, 0]], [[0.75, 0.75], [1.25, 1.25], [1, 1]],
                        [2.0, 5.0, 8.0], [[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]],
                        [(t, [t, t], rotated(t)) for t in np.linspace(0, 1, 6)], steps=200,
                        omega=0.5)


# 1. k_i(θ) = 2β_i m_i is wrong; it must be −2 m_i -----------------------------------------

def test_terminal_condition_of_k_is_minus_two_m():
    """
    Check that the terminal condition of k is k_i(θ) = −2m_i.

    V(θ, X) = |X − M̄|² forces p(θ) = −M̄, i.e. k_i(θ) = 2p_i(θ) = −2m_i (with the paper's
    own r(θ) = Σ|m_i|²). Flying the printed k_i(θ) = 2β_i m_i costs ~50× the optimum.
    """
    rng = np.random.default_rng(0)
    M = rng.normal(size=6)
    X = rng.normal(size=6)
    r_theta = M @ M                                       # the paper's r(θ)
    assert X @ X + 2 * (-M) @ X + r_theta == pytest.approx((X - M) @ (X - M))
    beta_M = np.repeat([5.87, 5.88, 5.85], 2) * M         # printed: p(θ) = k(θ)/2 = β_i m_i
    assert abs(X @ X + 2 * beta_M @ X + r_theta - (X - M) @ (X - M)) > 1.0

    sc = ref.paper_fig1(1000)
    tube = tube_of(sc)
    grid = sc.horizon.grid
    moments = tube_moments(tube, grid)
    lq = TeamLQ.from_scenario(sc)
    right = solve_sampled(lq, moments, grid)

    def flown(target):
        """Return the true cost J of the gains whose terminal condition is p(θ) = −target."""
        variant = TeamLQ(omega=lq.omega, beta=lq.beta, coupling=lq.coupling, pull=lq.pull,
                         constant_weight=lq.constant_weight, target=target)
        traj = simulate(solve_sampled(variant, moments, grid), sc.starts, sc.names)
        return team_cost(traj, tube, sc.omega, sc.betas, sc.kappa, sc.targets).total

    J_right = flown(sc.targets)
    # printed literally, k_i(θ) = +2β_i m_i, i.e. p(θ) = +β_i m_i: a "target" of −β_i m_i
    J_literal = flown(-(sc.betas[:, None] * sc.targets))
    # with the sign lost in print restored, k_i(θ) = −2β_i m_i: members head for β_i m_i
    J_signed = flown(sc.betas[:, None] * sc.targets)
    print(f'\nFigure 1 data: optimal J = {J_right:.6f}; k_i(θ) = −2β_i m_i gives J = '
          f'{J_signed:.3f} ({J_signed / J_right:.0f}× the optimum); k_i(θ) = +2β_i m_i as printed '
          f'gives J = {J_literal:.3f} ({J_literal / J_right:.0f}×)')
    assert J_right == pytest.approx(right.value(sc.starts), rel=1e-9)
    assert J_signed / J_right > 30
    assert J_literal / J_right > 30


# 2. eq 30 as printed is wrong; eqs 28, 29, 31 hold with signs restored ----------------------

def riccati_blocks_and_rates(sc, t, dt=1e-5):
    """
    Return the Riccati blocks at t and their time derivatives.

    s_ii = P_ii, s_ij = 2P_ij, k_i = 2p_i from the independent continuous Riccati, and
    their time derivatives by central differences of that solution.
    """
    at = ref.continuous_riccati(sc, tube_of(sc))
    (P, p, r), (Pa, pa, ra), (Pb, pb, rb) = at(t), at(t + dt), at(t - dt)
    return (P, p, r), ((Pa - Pb) / (2 * dt), (pa - pb) / (2 * dt), (ra - rb) / (2 * dt))


def test_eq30_as_printed_is_not_the_riccati_block_equation():
    """
    Check that eq 30 as printed is not the Riccati block equation.

    Corrected eq 30: ṡ_ij = (1/4ω)(4(s_ii s_ij + s_ij s_jj) + 2Σ_{l∉{i,j}} s_il s_lj)
    − (κ_ij + κ_ji)I holds on the Riccati solution; the printed 4 s_ii (s_ij + s_ji) form
    does not (unequal β, rotating Q), and is not even symmetric in i, j.
    """
    sc = rotating_scenario()
    n, m, om = sc.dimension, sc.m, sc.omega
    (P, _, _), (Pdot, _, _) = riccati_blocks_and_rates(sc, 0.9)
    s = lambda i, j: (1 if i == j else 2) * blocks(P, n, i, j)  # noqa: E731
    sdot = lambda i, j: 2 * blocks(Pdot, n, i, j)  # noqa: E731
    for i in range(m):
        for j in range(m):
            if i == j:
                continue
            others = [ell for ell in range(m) if ell not in (i, j)]
            kap = (sc.kappa[i, j] + sc.kappa[j, i]) * np.eye(n)
            corrected = (4 * (s(i, i) @ s(i, j) + s(i, j) @ s(j, j))
                         + 2 * sum(s(i, ell) @ s(ell, j) for ell in others)) / (4 * om) - kap
            printed = (4 * s(i, i) @ (s(i, j) + s(j, i))
                       + 2 * sum(s(i, ell) @ s(j, ell) for ell in others)) / (4 * om) - kap
            assert np.abs(sdot(i, j) - corrected).max() < 1e-6 * np.abs(sdot(i, j)).max()
            assert np.abs(sdot(i, j) - printed).max() > 0.05 * np.abs(sdot(i, j)).max()
    # printed right-hand side for (i, j) versus (j, i): not transposes of each other
    i, j, ell = 0, 1, 2
    E_ij = 4 * s(i, i) @ (s(i, j) + s(j, i)) + 2 * s(i, ell) @ s(j, ell)
    E_ji = 4 * s(j, j) @ (s(j, i) + s(i, j)) + 2 * s(j, ell) @ s(i, ell)
    assert np.abs(E_ij - E_ji.T).max() > 1e-2 * np.abs(E_ij).max()


def test_eqs_28_29_31_hold_with_signs_restored():
    """
    Check that paper eqs 28, 29 and 31 hold with the signs restored.

    On the Figure-1 data (isotropic Q, so the blocks commute) paper eqs 28, 29 and 31,
    with the signs lost in print restored, are satisfied by the Riccati solution.
    """
    sc = ref.paper_fig1(1000)
    n, m, om = sc.dimension, sc.m, sc.omega
    t = 0.9
    (P, p, r), (Pdot, pdot, rdot) = riccati_blocks_and_rates(sc, t)
    q, Q = tube_of(sc).evaluate(np.array([t]))
    q, Qinv = q[0], np.linalg.inv(Q[0])
    s = lambda i, j: (1 if i == j else 2) * blocks(P, n, i, j)  # noqa: E731
    k = lambda i: 2 * p[i * n:(i + 1) * n]  # noqa: E731
    for i in range(m):
        B = [j for j in range(m) if j != i]
        beta = sc.betas[i]
        eq28 = (Pdot[i * n:(i + 1) * n, i * n:(i + 1) * n]
                - (4 * s(i, i) @ s(i, i) + sum(s(i, j) @ s(j, i) for j in B)) / (4 * om)
                + beta * Qinv - 0.5 * sum(sc.kappa[i, j] + sc.kappa[j, i] for j in B) * np.eye(n))
        eq29 = (2 * pdot[i * n:(i + 1) * n]
                - (4 * s(i, i) @ k(i) + sum((s(i, j) + s(j, i)) @ k(j) for j in B)) / (4 * om)
                - 2 * beta * Qinv @ q)
        assert np.abs(eq28).max() < 1e-6 * np.abs(Pdot).max()
        assert np.abs(eq29).max() < 1e-6 * np.abs(pdot).max()
    eq31 = rdot - sum(k(i) @ k(i) for i in range(m)) / (4 * om) + sum(
        sc.betas[i] * q @ Qinv @ q for i in range(m))
    assert abs(eq31) < 1e-6 * abs(rdot)


# 3. s_ij = s_ji only when the blocks commute ------------------------------------------------

def test_off_diagonal_blocks_are_not_symmetric_for_a_rotating_tube():
    """
    Check that the off-diagonal blocks are not symmetric for a rotating tube.

    With unequal β and a rotating Q the blocks P_ij are not symmetric (s_ij ≠ s_ji):
    the full P must be kept. With isotropic Q (Figure 1) they are.
    """
    for sc, symmetric in ((rotating_scenario(), False), (ref.paper_fig1(200), True)):
        gains = solve_sampled(TeamLQ.from_scenario(sc), tube_moments(tube_of(sc), sc.horizon.grid),
                              sc.horizon.grid)
        P, n = gains.P0, sc.dimension
        assert np.abs(P - P.T).max() < 1e-12 * np.abs(P).max()
        asym = max(np.abs(blocks(P, n, i, j) - blocks(P, n, i, j).T).max()
                   / np.abs(blocks(P, n, i, j)).max()
                   for i in range(sc.m) for j in range(sc.m) if i != j)
        print('max |P_ij − P_ijᵀ| / |P_ij| =', asym)
        assert (asym < 1e-12) if symmetric else (asym > 1e-2)


# 5. "decentralised" = full-state feedback computed locally ---------------------------------

def test_each_member_needs_every_members_position():
    """u_i depends on every x_j: member i's gain rows couple to all members."""
    sc = ref.paper_fig1(100)
    gains = solve_sampled(TeamLQ.from_scenario(sc), tube_moments(tube_of(sc), sc.horizon.grid),
                          sc.horizon.grid)
    n = sc.dimension
    for i in range(sc.m):
        Ki = gains.member(i).K[0]
        for j in range(sc.m):
            assert np.abs(Ki[:, j * n:(j + 1) * n]).max() > 1e-3


# 6. Appendix C assumes convexity; the LQ optimum holds without it ------------------------

def test_optimal_without_convexity():
    """
    Check that the gains are optimal without convexity.

    W(t) indefinite (the −κ term dominates) but no conjugate point: the gains are still
    optimal — J = V, and any perturbation of the control sequence raises J.
    """
    rho = 0.25
    sc = ref.scenario([[0, 0.1], [0.1, 0], [0, 0]], [[1, 1], [1.1, 1.1], [0.9, 1]],
                      [1.0, 1.2, 1.1],
                      [[0, 1.6, 1.6], [1.6, 0, 1.6], [1.6, 1.6, 0]],
                      [(0.0, [0, 0], rho * np.eye(2)), (1.0, [1, 1], rho * np.eye(2))],
                      steps=100, omega=0.1)
    tube = tube_of(sc)
    lq = TeamLQ.from_scenario(sc)
    W_min = min(np.linalg.eigvalsh(ref.running_weights(sc, tube, t)[0][0]).min()
                for t in (0.0, 0.5, 1.0))
    assert W_min < 0, 'the test needs an indefinite W'
    gains = solve_sampled(lq, tube_moments(tube, sc.horizon.grid), sc.horizon.grid)
    best = simulate(gains, sc.starts, sc.names)

    def J(u):
        h = np.diff(best.t)[:, None, None]
        x = np.concatenate([best.x[:1], best.x[0] + np.cumsum(h * u, axis=0)])
        return team_cost(Trajectory(best.t, x, u, best.names), tube, sc.omega, sc.betas,
                         sc.kappa, sc.targets, order=10).total

    J0 = J(best.u)
    assert J0 == pytest.approx(gains.value(sc.starts), rel=1e-9)
    rng = np.random.default_rng(1)
    for _ in range(5):
        d = rng.normal(size=best.u.shape)
        assert J(best.u + 1e-2 * d) > J0


# 7. the β term is no collision guarantee ----------------------------------------------------

def test_soft_terms_do_not_keep_members_apart_on_figure1_data():
    """On the Figure-1 data members 1 and 3 pass within ~2e-4 of each other: far below γ."""
    sc = ref.paper_fig1(1000)
    gains = solve_sampled(TeamLQ.from_scenario(sc), tube_moments(tube_of(sc), sc.horizon.grid),
                          sc.horizon.grid)
    distance, pair, t = closest_approach(simulate(gains, sc.starts, sc.names))
    print(f'closest approach {distance:.3g} between members {pair} at t = {t:.3f}')
    assert pair == (0, 2)
    assert 1e-4 < distance < 5e-4 < sc.min_separation
