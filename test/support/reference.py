"""
Independent references for the tests: written from the paper's terms, not from the package.

Nothing here calls the package's recursion or its stacked weights; the tests compare
the package against these.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from team_control.scenario import (Horizon, Knot, Member, Scenario, WaypointTubeSpec)


def scenario(starts, targets, betas, kappa, knots, *, t0=0.0, theta=1.0, steps=100, omega=0.1,
             name='test', min_separation=0.0) -> Scenario:
    """Build a Scenario directly from arrays (no YAML)."""
    starts = np.asarray(starts, dtype=float)
    targets = np.asarray(targets, dtype=float)
    members = tuple(Member(f'uav{i + 1}', starts[i], targets[i], float(betas[i]))
                    for i in range(len(starts)))
    knots = tuple(Knot(float(t), np.asarray(c, dtype=float), np.asarray(S, dtype=float))
                  for t, c, S in knots)
    return Scenario(name=name, dimension=starts.shape[1], horizon=Horizon(t0, theta, steps),
                    omega=omega, min_separation=min_separation, members=members,
                    kappa=np.asarray(kappa, dtype=float), ellipsoid=WaypointTubeSpec(knots))


def paper_fig1(steps=1000) -> Scenario:
    """Return the Figure-1 data of paper Section 5 with the tube of config/paper_fig1.yaml."""
    shape = 0.25 * np.eye(2)
    return scenario([[0, 0.5], [0.5, 0], [0, 0]], [[0.75, 0.75], [1.25, 1.25], [1, 1]],
                    [5.87, 5.88, 5.85],
                    [[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]],
                    [(0.0, [1 / 6, 1 / 6], shape), (1.0, [1.0, 1.0], shape)], steps=steps,
                    name='paper_fig1', min_separation=0.05)


def running_weights(sc: Scenario, tube, t):
    """
    W(t), w(t), c(t) at times ``t`` (T,), assembled member by member from paper eq 17.

    Σβ_i (x_i − q)ᵀQ⁻¹(x_i − q) − ½Σ_{i<j}(κ_ij + κ_ji)|x_i − x_j|² = XᵀWX + 2wᵀX + c.
    Shapes (T, mn, mn), (T, mn), (T,).
    """
    n, m = sc.dimension, sc.m
    q, Q = tube.evaluate(np.atleast_1d(np.asarray(t, dtype=float)))
    Qinv = np.linalg.inv(Q)
    Qq = np.einsum('tab,tb->ta', Qinv, q)
    W = np.zeros((len(q), m * n, m * n))
    w = np.zeros((len(q), m * n))
    c = np.zeros(len(q))
    blk = [slice(i * n, (i + 1) * n) for i in range(m)]
    for i, member in enumerate(sc.members):
        W[:, blk[i], blk[i]] += member.beta * Qinv
        w[:, blk[i]] -= member.beta * Qq
        c += member.beta * np.einsum('ta,ta->t', q, Qq)
    for i in range(m):
        for j in range(i + 1, m):
            k = 0.5 * (sc.kappa[i, j] + sc.kappa[j, i]) * np.eye(n)
            W[:, blk[i], blk[i]] -= k
            W[:, blk[j], blk[j]] -= k
            W[:, blk[i], blk[j]] += k
            W[:, blk[j], blk[i]] += k
    return W, w, c


def continuous_riccati(sc: Scenario, tube, rtol=1e-12, atol=1e-13):
    """
    High-accuracy continuous Riccati (docs/interface.md §1) by DOP853, backward from θ.

    −P' = W − P²/ω, −p' = w − Pp/ω, −r' = c − |p|²/ω; P(θ) = I, p(θ) = −M̄, r(θ) = |M̄|².
    Returns a function t ↦ (P, p, r). Knot times are integrated across separately.
    """
    N = sc.m * sc.dimension
    om = sc.omega

    def rhs(t, y):
        P = y[:N * N].reshape(N, N)
        p = y[N * N:N * N + N]
        W, w, c = (a[0] for a in running_weights(sc, tube, t))
        return np.concatenate([(P @ P / om - W).ravel(), P @ p / om - w, [p @ p / om - c]])

    M = sc.targets.ravel()
    y = np.concatenate([np.eye(N).ravel(), -M, [M @ M]])
    edges = np.unique(np.concatenate([[sc.horizon.theta], tube.breakpoints,
                                      [sc.horizon.t0]]))[::-1]
    pieces = []
    for a, b in zip(edges[:-1], edges[1:]):
        sol = solve_ivp(rhs, (a, b), y, method='DOP853', rtol=rtol, atol=atol, dense_output=True)
        assert sol.success, sol.message
        pieces.append((b, a, sol.sol))
        y = sol.y[:, -1]

    def at(t):
        for lo, hi, f in pieces:
            if lo <= t <= hi:
                y = f(t)
                return y[:N * N].reshape(N, N), y[N * N:N * N + N], y[-1]
        raise ValueError(t)

    return at


def continuous_value(sc: Scenario, tube) -> float:
    """V(t0, X0) of the continuous-time problem by the independent Riccati integration."""
    P, p, r = continuous_riccati(sc, tube)(sc.horizon.t0)
    X = sc.starts.ravel()
    return float(X @ P @ X + 2 * p @ X + r)


def hamiltonian_bvp_cost(sc: Scenario, tube, tol=1e-9, nodes=200) -> float:
    """
    Continuous optimal cost from the Hamiltonian two-point BVP (scipy solve_bvp).

    H = ω|U|² + XᵀWX + 2wᵀX + c + λᵀU ⇒ U = −λ/(2ω), λ' = −2(WX + w),
    X(t0) = X0, λ(θ) = 2(X(θ) − M̄). The cost is integrated along the solution with
    an extra state z' = ω|U|² + XᵀWX + 2wᵀX + c.
    """
    from scipy.integrate import solve_bvp

    N = sc.m * sc.dimension
    om = sc.omega
    X0 = sc.starts.ravel()
    M = sc.targets.ravel()

    def rhs(t, y):
        X, lam = y[:N], y[N:2 * N]
        W, w, c = running_weights(sc, tube, t)
        U = -lam / (2 * om)
        WX = np.einsum('tab,bt->at', W, X)
        running = (om * np.sum(U * U, axis=0) + np.sum(X * WX, axis=0)
                   + 2 * np.sum(w.T * X, axis=0) + c)
        return np.concatenate([U, -2 * (WX + w.T), running[None, :]])

    def bc(ya, yb):
        return np.concatenate([ya[:N] - X0, yb[N:2 * N] - 2 * (yb[:N] - M), [ya[2 * N]]])

    t = np.linspace(sc.horizon.t0, sc.horizon.theta, nodes)
    y = np.zeros((2 * N + 1, nodes))
    y[:N] = X0[:, None] + (M - X0)[:, None] * (t - t[0])[None, :] / (t[-1] - t[0])
    sol = solve_bvp(rhs, bc, t, y, tol=tol, max_nodes=100000)
    assert sol.success, sol.message
    XT = sol.y[:N, -1]
    return float(sol.y[2 * N, -1] + (XT - M) @ (XT - M))
