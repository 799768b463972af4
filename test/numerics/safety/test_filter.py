"""
The decentralised safety filter (numerics/safety/filter.py) against independent expectations.

- one filter step equals the optimum of the same convex problem written out from the
  module docstring, solved by scipy's SLSQP (a different algorithm) and certified by
  its KKT conditions, and holds every constraint (no tolerance against γ);
- an admissible LQ command passes unchanged; u = 0 keeps every pair half; a stopped
  member is still avoided (exact piecewise-linear distance);
- every non-optimal QP status is a counted failure with the fallback u = 0; infeasible
  containment is relaxed, and the relaxed command is the optimum of the relaxed problem;
- random feasible team flights (hypothesis) keep eqs 12–14 in the metrics' own measures;
- with every constraint slack the filtered flight is the LQ flight bit for bit and
  J = V(t0, X0).

Known failures (reported, not hidden): steps solved by the conic fallback (clarabel at
its default tolerances) end up to ~8e-5 off the optimum, more than the 1e-5 asked of a
step; see test_conic_fallback_is_the_same_optimum.
"""

from __future__ import annotations

import copy
import itertools
import math
from pathlib import Path
from types import SimpleNamespace

import clarabel
import daqp
from hypothesis import event, given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.stats import special_ortho_group

from team_control.numerics.closed_loop import simulate_plan, simulate_team, wire_of
from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.evaluation.cost import team_cost
from team_control.numerics.evaluation.metrics import closest_approach, containment
from team_control.numerics.lq.problem import laplacian
from team_control.numerics.plan import make_plan
from team_control.numerics.safety import filter as sf
from team_control.numerics.safety.filter import (CONTAINMENT_LEVEL, FilterSettings, SafetyFilter,
                                                 TeamSafety, TubeStep, whitening)
from team_control.numerics.tube.ellipsoid import knot_rows
from team_control.scenario_loader import scenario_from_dict
import yaml

CONFIG = Path(__file__).resolve().parents[3] / 'config'
ROOM = 1.0 + 1e-9
"""γ(1 + 1e-9): the separation the filter keeps (its documented SEPARATION_ROOM)."""
REAL_DAQP_SOLVE = daqp.solve


# --------------------------------------------------------------------------- the problem,
# written out from the module docstring (not from the filter's rows)

def pair_halves(X: np.ndarray, i: int, u: np.ndarray, h: float, gamma: float, rate: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Return (lhs, rhs) of member i's halves −2h d_ijᵀu ≤ α b_ij / 2 for every j ≠ i."""
    d = X[i] - np.delete(X, i, axis=0)
    b = np.sum(d * d, axis=1) - (gamma * ROOM) ** 2
    return -2.0 * h * (d @ u), 0.5 * rate * b


def levels(x: np.ndarray, u: np.ndarray, h: float, q: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Return (x + s u − q_e)ᵀQ_e⁻¹(x + s u − q_e) at s = h/2, h; ``q`` (2, n), ``Q`` (2, n, n)."""
    out = []
    for e, s in enumerate((0.5 * h, h)):
        z = x + s * u - q[e]
        out.append(z @ np.linalg.solve(Q[e], z))
    return np.array(out)


def step_problem(X: np.ndarray, i: int, target: np.ndarray, h: float, gamma: float,
                 rate: float, r: float, tube: tuple[np.ndarray, np.ndarray] | None,
                 relaxed: bool = False):
    """
    Member i's step problem written out from the module docstring, for :func:`reference`.

    min |u − target|² s.t. |u| ≤ r, every pair half (b from γ(1 + 1e-9)) and
    containment at both samples, level (x + s u − q)ᵀQ⁻¹(x + s u − q) ≤
    CONTAINMENT_LEVEL (the bound the filter documents). ``relaxed``: the relaxed problem,
    min Σ_e level_e(u) s.t. |u| ≤ r and the pair halves. Returns the objective and the
    constraints g(u) ≥ 0, each as (value, gradient, Hessian) functions, g scaled to a
    unit gradient on its boundary.
    """
    x = X[i]
    n = len(x)
    eye = np.eye(n)
    constraints = [(lambda u: (r * r - u @ u) / (2 * r), lambda u: -u / r,
                    lambda u: -eye / r)]
    for d in x - np.delete(X, i, axis=0):
        c = 0.5 * rate * (d @ d - (gamma * ROOM) ** 2)
        a = 2.0 * h * d
        scale = np.linalg.norm(a)
        constraints.append((lambda u, a=a, c=c, k=scale: (c + a @ u) / k,
                            lambda u, a=a, k=scale: a / k,
                            lambda u: np.zeros((n, n))))
    samples = []
    if tube is not None:
        q, Q = tube
        samples = [(q[e], np.linalg.inv(Q[e]), s) for e, s in enumerate((0.5 * h, h))]
    if relaxed:
        objective = (lambda u: sum((x + s * u - c) @ P @ (x + s * u - c) for c, P, s in samples),
                     lambda u: sum(2 * s * P @ (x + s * u - c) for c, P, s in samples),
                     lambda u: sum(2 * s * s * P for c, P, s in samples))
    else:
        objective = (lambda u: (u - target) @ (u - target), lambda u: 2.0 * (u - target),
                     lambda u: 2.0 * eye)
        for c, P, s in samples:
            k = 2.0 * s * np.sqrt(np.linalg.eigvalsh(P).max() * CONTAINMENT_LEVEL)
            constraints.append((
                lambda u, c=c, P=P, s=s, k=k: (CONTAINMENT_LEVEL
                                               - (x + s * u - c) @ P @ (x + s * u - c)) / k,
                lambda u, c=c, P=P, s=s, k=k: -2.0 * s * P @ (x + s * u - c) / k,
                lambda u, P=P, s=s, k=k: -2.0 * s * s * P / k))
    return objective, constraints


def kkt_point(objective, constraints, u0: np.ndarray, active: tuple[int, ...]):
    """
    Newton on the KKT system with the ``active`` constraints held as equalities.

    Returns (u, λ) if it converges to a point where every constraint holds, every λ ≥ 0
    and the KKT residual is at rounding level (for a convex problem: the optimum), else
    None.
    """
    n = len(u0)
    u, lam = u0.copy(), np.zeros(len(active))

    def residual(u, lam):
        grads = np.array([constraints[k][1](u) for k in active]).reshape(-1, n)
        values = np.array([constraints[k][0](u) for k in active])
        return np.concatenate([objective[1](u) - grads.T @ lam, values]), grads

    for _ in range(30):
        res, grads = residual(u, lam)
        H = objective[2](u) - sum(lam[a] * constraints[k][2](u) for a, k in enumerate(active))
        J = np.block([[H, -grads.T], [grads, np.zeros((len(active),) * 2)]])
        step = np.linalg.lstsq(J, -res, rcond=None)[0]
        u, lam = u + step[:n], lam + step[n:]
    res, _ = residual(u, lam)
    if np.abs(res).max() > 1e-11 * (1.0 + np.abs(objective[1](u)).max()):
        return None
    if np.any(lam < -1e-9 * (1.0 + np.abs(lam).max(initial=0.0))):
        return None
    if min(g[0](u) for g in constraints) < -1e-12:
        return None
    return u, lam


def reference(X: np.ndarray, i: int, target: np.ndarray, h: float, gamma: float, rate: float,
              r: float, tube: tuple[np.ndarray, np.ndarray] | None, relaxed: bool = False
              ) -> np.ndarray:
    """
    Solve member i's step problem (:func:`step_problem`) by SLSQP, then certify it.

    SLSQP finds the optimum to its tolerance; the constraints it leaves near-active are
    then tried as the active set of the KKT conditions, solved by Newton to rounding
    level. KKT is sufficient for this convex problem, so the returned u is the optimum
    itself, found independently of the filter's cutting planes and conic solver.
    """
    objective, constraints = step_problem(X, i, target, h, gamma, rate, r, tube, relaxed)
    n = X.shape[1]
    cons = [{'type': 'ineq', 'fun': g, 'jac': dg} for g, dg, _ in constraints]
    scale = max(1.0, abs(objective[0](np.zeros(n))))
    result = minimize(lambda u: objective[0](u) / scale, np.zeros(n),
                      jac=lambda u: objective[1](u) / scale, constraints=cons,
                      method='SLSQP', options={'ftol': 1e-15, 'maxiter': 2000})
    u0 = result.x
    values = np.array([g(u0) for g, _, _ in constraints])
    near = tuple(int(k) for k in np.flatnonzero(values < 1e-4 * max(1.0, r)))
    subsets = sorted((c for size in range(len(near) + 1)
                      for c in itertools.combinations(near, size)),
                     key=lambda c: -len(c) if len(c) <= n else len(c))
    for active in subsets:
        point = kkt_point(objective, constraints, u0, active)
        if point is not None:
            return point[0]
    raise AssertionError(f'no KKT point near the SLSQP answer ({result.message})')


def assert_pair_halves(X, i, u, h, gamma, rate):
    """
    Assert member i's halves of every pair hold for ``u``.

    Against γ itself with no tolerance; against the filter's γ(1 + 1e-9) up to the
    rounding of the dot product (8 ulp of its terms): the two ways of summing dᵀu may
    differ in the last bit where the filter leaves a row exactly active.
    """
    lhs, rhs = pair_halves(X, i, u, h, gamma, rate)
    d = X[i] - np.delete(X, i, axis=0)
    rounding = 8 * np.finfo(float).eps * (2.0 * h * np.abs(d) @ np.abs(u) + np.abs(rhs))
    assert np.all(lhs <= rhs + rounding), (lhs - rhs).max()
    b = np.sum(d * d, axis=1) - gamma ** 2
    assert np.all(lhs <= 0.5 * rate * b), (lhs - 0.5 * rate * b).max()


# --------------------------------------------------------------------------- random steps

def random_spd(rng: np.random.Generator, n: int, low: float, high: float) -> np.ndarray:
    """Return a random SPD matrix with semi-axes (√eigenvalues) in [low, high]."""
    R = special_ortho_group.rvs(n, random_state=rng) if n > 1 else np.eye(1)
    return R @ np.diag(rng.uniform(low, high, n) ** 2) @ R.T


def random_step(rng: np.random.Generator, n: int, with_tube: bool):
    """
    Draw one member-step: positions ≥ γ apart (several within reach), u_lq, a tube.

    The tube's samples contain x_i at level ≤ 0.9 (so u = 0 is feasible and the
    containment problem is too) and are about as large as one step's reach, so
    containment often binds.
    """
    m = int(rng.integers(2, 7))
    gamma = rng.uniform(0.05, 0.3)
    h = rng.uniform(0.02, 0.2)
    rate = rng.uniform(0.2, 1.0)
    speeds = rng.uniform(0.5, 3.0, m)
    i = int(rng.integers(m))
    reach = h * speeds[i]
    X = np.zeros((m, n))
    placed = [i]
    for j in (j for j in range(m) if j != i):
        while True:
            direction = rng.normal(size=n)
            direction /= np.linalg.norm(direction)
            near = rng.uniform() < 0.7
            dist = gamma * (1.0 + 1e-6) + (rng.uniform(0, 3 * reach) if near
                                           else rng.uniform(3 * reach, 10 * reach + gamma))
            candidate = X[i] + dist * direction
            if all(np.linalg.norm(candidate - X[p]) >= gamma * (1.0 + 1e-6) for p in placed):
                X[j] = candidate
                placed.append(j)
                break
    X += rng.normal(size=n)
    u_dir = rng.normal(size=n)
    if rng.uniform() < 0.5:
        others = [j for j in range(m) if j != i]
        u_dir = X[int(rng.choice(others))] - X[i] + 0.1 * gamma * rng.normal(size=n)
    u_lq = rng.uniform(0.1, 2.0) * speeds[i] * u_dir / np.linalg.norm(u_dir)
    tube = None
    if with_tube:
        Q = np.stack([random_spd(rng, n, 0.5 * reach + 0.01, 2.0 * reach + 0.05)
                      for _ in range(2)])
        q = np.empty((2, n))
        for e in range(2):
            z = rng.normal(size=n)
            z *= np.sqrt(rng.uniform(0.05, 0.9)) / np.linalg.norm(z)
            q[e] = X[i] - np.linalg.cholesky(Q[e]) @ z
        tube = (q, Q)
    return X, i, u_lq, h, gamma, rate, speeds, tube


def step_cases(n: int, with_tube: bool, count: int, seed: int):
    """Return ``count`` random member-steps of dimension n."""
    rng = np.random.default_rng(seed)
    return [random_step(rng, n, with_tube) for _ in range(count)]


OPTIMUM_TOL = 1e-5
"""|u − u*| allowed, times max(1, r): the cutting planes stop at a violation of 1e-10,
which leaves u about √1e-10 off the optimum along the boundary."""


def off_the_optimum(errors: list[tuple[float, int]], total: int) -> str:
    """Describe the steps whose u missed the optimum: how far, and which path solved them."""
    worst = max(errors)
    conic = sum(solves > sf.MAX_ROUNDS for _, solves in errors)
    return (f'{len(errors)} of {total} steps off the optimum by up to {worst[0]:.2e} '
            f'(tolerance {OPTIMUM_TOL:g}·max(1, r)); {conic} of them went to the conic '
            f'fallback (solves > MAX_ROUNDS = {sf.MAX_ROUNDS})')


@pytest.mark.parametrize('n', [2, 3])
@pytest.mark.parametrize('with_tube', [False, True])
def test_one_step_is_the_optimum_of_the_documented_problem(n, with_tube):
    """
    The filter's u is the optimum of the problem written out, and holds it exactly.

    FAILS at present on steps that go to the conic fallback (clarabel at its default
    tolerances): see test_conic_fallback_is_the_same_optimum.
    """
    binding = {'speed': 0, 'pair': 0, 'containment': 0}
    errors = []
    cases = step_cases(n, with_tube, 60, 1000 * n + with_tube)
    for X, i, u_lq, h, gamma, rate, speeds, tube in cases:
        settings_ = FilterSettings(gamma=gamma, rate=rate, max_speeds=speeds, deadlock='none')
        step = None if tube is None else TubeStep(tube[0], whitening(tube[1]))
        result = SafetyFilter(i, settings_).command(X, u_lq, h, step)
        assert not result.failed and not result.relaxed
        u, r = result.u, speeds[i]
        # every constraint, with no tolerance
        assert np.linalg.norm(u) <= r
        assert_pair_halves(X, i, u, h, gamma, rate)
        if tube is not None:
            assert np.all(levels(X[i], u, h, *tube) <= 1.0)
        assert result.active == (not np.array_equal(u, u_lq))
        expected = reference(X, i, u_lq, h, gamma, rate, r, tube)
        error = float(np.abs(u - expected).max())
        if error > OPTIMUM_TOL * max(1.0, r):
            errors.append((error, result.solves))
        # statistics: the draw makes each kind of constraint bind on some steps
        binding['speed'] += bool(np.linalg.norm(expected) > r * (1 - 1e-6))
        lhs, rhs = pair_halves(X, i, expected, h, gamma, rate)
        binding['pair'] += bool(np.any(lhs > rhs - 1e-6 * np.abs(rhs)))
        if tube is not None:
            binding['containment'] += bool(np.any(levels(X[i], expected, h, *tube) > 1 - 1e-6))
    assert binding['speed'] >= 3 and binding['pair'] >= 5, binding
    assert not with_tube or binding['containment'] >= 5, binding
    assert not errors, off_the_optimum(errors, len(cases))


@pytest.mark.parametrize('n', [2, 3])
@pytest.mark.parametrize('with_tube', [False, True])
def test_conic_fallback_is_the_same_optimum(n, with_tube):
    """
    The clarabel path (steps the cutting planes do not settle) solves the same problem.

    Clarabel alone (gap 1e-8) leaves u up to ~5e-5 off the optimum; the filter's polish
    (daqp on the supporting planes at clarabel's answer) brings it to the optimum.
    """
    errors = []
    cases = step_cases(n, with_tube, 30, 77 + n + 10 * with_tube)
    for X, i, u_lq, h, gamma, rate, speeds, tube in cases:
        member = SafetyFilter(i, FilterSettings(gamma, rate, speeds, deadlock='none'))
        A, b = member.pair_rows(X, h)
        step = None if tube is None else TubeStep(tube[0], whitening(tube[1]))
        u, status = member._conic(np.eye(n), -u_lq, A, b, X[i], h, step)
        assert status in ('Solved', 'AlmostSolved')
        u, _ = member._polish(np.eye(n), -u_lq, A, b, X[i], X[i].tolist(), h, step, u)
        assert u is not None
        expected = reference(X, i, u_lq, h, gamma, rate, speeds[i], tube)
        error = float(np.abs(u - expected).max())
        if error > OPTIMUM_TOL * max(1.0, speeds[i]):
            errors.append((error, sf.MAX_ROUNDS + 1))
    assert not errors, off_the_optimum(errors, len(cases))


def written_out_cones(A, b, r, x, h, samples, robust):
    """
    Return clarabel's (G, rhs, cones) of the conic fallback, written out with scipy.

    min ½|u|² + fᵀu s.t. A u ≤ b (nonnegative cone), |u| ≤ r, |W_e (x + s_e u − q_e)| ≤
    √level at every sample, and |c_j u| ≤ b_j − a_jᵀu for every robust row: each cone
    is b − G u ∈ K, G stacked row block by row block, as ``scipy.sparse`` converts it.
    """
    from scipy import sparse

    n = len(x)
    rows, rhs, cones = [], [], []
    if len(b):
        rows.append(A)
        rhs.append(b)
        cones.append(('NonnegativeConeT', len(b)))
    rows += [np.zeros((1, n)), -np.eye(n)]
    rhs += [np.array([r]), np.zeros(n)]
    cones.append(('SecondOrderConeT', n + 1))
    for s, q, W in zip(*samples):
        rows += [np.zeros((1, n)), -s * W]
        rhs += [np.array([np.sqrt(CONTAINMENT_LEVEL)]), W @ (x - q)]
        cones.append(('SecondOrderConeT', n + 1))
    for a_j, b_j, c_j in zip(*robust):
        rows += [a_j[None, :], -c_j * np.eye(n)]
        rhs += [np.array([b_j]), np.zeros(n)]
        cones.append(('SecondOrderConeT', n + 1))
    return sparse.csc_matrix(np.vstack(rows)), np.concatenate(rhs), cones


@pytest.mark.parametrize('n', [2, 3])
def test_conic_fallback_hands_clarabel_the_written_out_cones(monkeypatch, n):
    """
    The conic problem the filter builds is the one written out with scipy, entry for entry.

    Pair rows, the ball, the tube's samples (midpoint, end and a knot) and robust rows
    A u + c|u| ≤ b (as a lead-point or aged step has them): the matrix's data, row indices
    and column pointers, the right-hand side and the cones clarabel gets are equal, bit
    for bit (the polish after clarabel would hide a wrong cone in the answer).
    """
    seen = {}
    real = clarabel.DefaultSolver

    def capture(P, q, A, b, cones, settings):
        seen.update(P=P, q=q, A=A, b=b, cones=cones)
        return real(P, q, A, b, cones, settings)

    monkeypatch.setattr(clarabel, 'DefaultSolver', capture)
    rng = np.random.default_rng(404 + n)
    checked = 0
    for X, i, u_lq, h, gamma, rate, speeds, tube in step_cases(n, True, 12, 91 + n):
        member = SafetyFilter(i, FilterSettings(gamma, rate, speeds, deadlock='none'))
        A, b = member.pair_rows(X, h)
        q, Q = tube
        W = whitening(Q)
        step = TubeStep(q, W, np.array([0.3 * h]), q[:1] + 0.01, W[:1] * 1.1)
        k = int(rng.integers(1, 5))
        robust = (rng.normal(size=(k, n)) * h, rng.uniform(0.0, 1.0, k) * h,
                  rng.uniform(0.0, 0.5, k) * h)
        member._robust = robust
        member._conic(np.eye(n), -u_lq, A, b, X[i], h, step)
        G, rhs, cones = written_out_cones(A, b, float(speeds[i]), X[i], h, step.samples(h),
                                          robust)
        got = seen['A']
        assert got.shape == G.shape
        for name in ('data', 'indices', 'indptr'):
            assert np.array_equal(np.asarray(getattr(got, name)), getattr(G, name)), name
        assert np.array_equal(seen['b'], rhs)
        assert np.array_equal(seen['q'], -u_lq)
        assert [(type(c).__name__, c.dim) for c in seen['cones']] == cones
        checked += 1
    assert checked == 12


@pytest.mark.parametrize('n', [2, 3])
def test_robust_cuts_are_numpys_linearisation(n):
    """
    A violated robust row's cut is numpy's (A_j + c_j u/|u|)ᵀv ≤ b_j, bit for bit.

    The rows A u + c|u| ≤ b that ``u`` violates, in order, and each cut as
    ``A[j] + c[j] * (u / sqrt(u @ u))`` evaluates in numpy (the filter computes it on
    floats).
    """
    rng = np.random.default_rng(17 + n)
    cut_rows = 0
    for _ in range(200):
        k = int(rng.integers(1, 8))
        A = rng.normal(size=(k, n))
        b = rng.uniform(-0.5, 1.0, k)
        c = rng.uniform(0.0, 0.5, k)
        u = rng.normal(size=n) * rng.uniform(0.1, 3.0)
        member = SafetyFilter(0, FilterSettings(0.1, 1.0, np.ones(2), deadlock='none'))
        member._robust = (A, b, c)
        member._robust_lists = None
        member._robust_bound = None
        cuts = member._robust_cuts(u)
        speed = math.sqrt(float(u @ u))
        bound = b + sf.TOLERANCE * np.maximum(1.0, np.abs(b))
        bad = np.flatnonzero(A @ u + c * speed > bound)
        assert len(cuts) == len(bad)
        for (a, rhs), j in zip(cuts, bad):
            expected = A[j] + c[j] * (u / speed)
            assert np.array_equal(np.asarray(a, dtype=float), expected)
            assert rhs == b[j]
        cut_rows += len(cuts)
    assert cut_rows >= 100


def test_whitening_inverts_the_shape():
    """WᵀW = Q⁻¹ (batched), W lower triangular: the containment level of the docstring."""
    rng = np.random.default_rng(5)
    Q = np.stack([random_spd(rng, 3, 0.1, 2.0) for _ in range(4)]).reshape(2, 2, 3, 3)
    W = whitening(Q)
    np.testing.assert_allclose(np.swapaxes(W, -1, -2) @ W, np.linalg.inv(Q), rtol=1e-10,
                               atol=1e-10)
    assert np.all(np.triu(W, 1) == 0.0)


# --------------------------------------------------------------------------- basic properties

def test_admissible_command_is_returned_unchanged():
    """An LQ command that keeps (12)–(14) is returned as it is, with no solve."""
    rng = np.random.default_rng(11)
    hits = 0
    for n in (2, 3):
        for X, i, u_lq, h, gamma, rate, speeds, tube in step_cases(n, True, 80, 31 + n):
            u_lq = u_lq * rng.uniform(0.0, 0.2)
            q, Q = tube
            admissible = (np.linalg.norm(u_lq) <= speeds[i]
                          and np.all(np.less_equal(*pair_halves(X, i, u_lq, h, gamma, rate)))
                          and np.all(levels(X[i], u_lq, h, q, Q) <= CONTAINMENT_LEVEL))
            if not admissible:
                continue
            hits += 1
            result = SafetyFilter(i, FilterSettings(gamma, rate, speeds, 'right_hand')).command(
                X, u_lq, h, TubeStep(q, whitening(Q)))
            assert np.array_equal(result.u, u_lq)
            assert not result.active and not result.relaxed and not result.failed
            assert result.solves == 0
    assert hits >= 20


def test_zero_keeps_every_pair_half():
    """Zero command holds each pair half, also for pairs within the rounding room of γ."""
    rng = np.random.default_rng(3)
    for n in (2, 3):
        for X, i, _, h, gamma, rate, speeds, _ in step_cases(n, False, 50, 8 + n):
            # one neighbour exactly at γ(1 + 1e-12): inside SEPARATION_ROOM
            j = (i + 1) % len(X)
            direction = rng.normal(size=n)
            X = X.copy()
            X[j] = X[i] + gamma * (1 + 1e-12) * direction / np.linalg.norm(direction)
            if min(np.linalg.norm(X[j] - X[k]) for k in range(len(X)) if k != j) < gamma:
                continue
            A, b = SafetyFilter(i, FilterSettings(gamma, rate, speeds)).pair_rows(X, h)
            assert np.all(b >= 0.0)
            assert np.all(A @ np.zeros(n) <= b)


def fly_around_a_stopped_member(start: np.ndarray, goal: np.ndarray, deadlock: str,
                                steps: int = 400, h: float = 0.01, gamma: float = 0.2,
                                gain: float = 4.0) -> tuple[Trajectory, int]:
    """
    Fly member 0 with a proportional ('LQ-like') command towards ``goal``, member 1 stopped.

    Member 1 sits at the origin with u_1 = 0 on every step (killed controller); only
    member 0 filters. Returns the trajectory and the number of active steps.
    """
    n = len(start)
    settings_ = FilterSettings(gamma=gamma, rate=1.0, max_speeds=np.array([2.0, 2.0]),
                               deadlock=deadlock)
    member = SafetyFilter(0, settings_)
    x = np.zeros((steps + 1, 2, n))
    u = np.zeros((steps, 2, n))
    x[0, 0] = start
    active = 0
    for k in range(steps):
        u_lq = gain * (goal - x[k, 0])
        result = member.command(x[k], u_lq, h, None)
        active += result.active
        u[k, 0] = result.u
        x[k + 1] = x[k] + h * u[k]
    t = h * np.arange(steps + 1)
    return Trajectory(t=t, x=x, u=u, names=('uav1', 'uav2')), active


@pytest.mark.parametrize('deadlock', ['none', 'right_hand'])
@pytest.mark.parametrize('start,goal', [
    ([-1.0, 0.0], [1.0, 0.0]),
    ([-1.0, 1e-3], [1.0, -1e-3]),
    ([0.0, -0.9, 0.0], [0.0, 0.9, 0.0]),
    ([0.6, 0.6, 0.6], [-0.6, -0.6, -0.6]),
])
def test_stopped_member_is_still_avoided(start, goal, deadlock):
    """The command points straight through a member that never moves: distance stays ≥ γ."""
    trajectory, active = fly_around_a_stopped_member(np.array(start), np.array(goal), deadlock)
    assert active > 0
    assert np.all(trajectory.u[:, 1] == 0.0)
    distance, _, _ = closest_approach(trajectory)
    assert distance >= 0.2
    # the unfiltered command would have gone through: the straight path meets member 1
    a, b = np.array(start), np.array(goal)
    s = np.clip(-a @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    assert np.linalg.norm(a + s * (b - a)) < 0.2


def test_stopped_member_in_a_team_is_avoided():
    """Three filtered members head through a fourth that stopped; every pair stays ≥ γ."""
    gamma, h, steps = 0.15, 0.01, 300
    starts = np.array([[0.0, 0.0], [-1.0, 0.05], [1.0, -0.05], [0.02, 1.0]])
    goals = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, -1.0]])
    settings_ = FilterSettings(gamma, 1.0, np.full(4, 2.0), 'right_hand')
    members = [SafetyFilter(i, settings_) for i in range(4)]
    x = np.zeros((steps + 1, 4, 2))
    u = np.zeros((steps, 4, 2))
    x[0] = starts
    for k in range(steps):
        for i in (1, 2, 3):
            u[k, i] = members[i].command(x[k], 4.0 * (goals[i] - x[k, i]), h, None).u
        x[k + 1] = x[k] + h * u[k]
    trajectory = Trajectory(h * np.arange(steps + 1), x, u, ('a', 'b', 'c', 'd'))
    assert closest_approach(trajectory)[0] >= gamma
    assert np.all(np.linalg.norm(u, axis=-1) <= 2.0)


# --------------------------------------------------------------------------- QP status

def blocked_step(with_tube: bool):
    """Return a step whose LQ command is not admissible: too fast, at a neighbour."""
    X = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.5]])
    member = SafetyFilter(0, FilterSettings(0.2, 1.0, np.full(3, 1.0), 'none'))
    tube = None
    if with_tube:
        Q = np.stack([np.eye(2), np.eye(2)])
        tube = TubeStep(np.zeros((2, 2)), whitening(Q))
    return member, X, np.array([3.0, 0.1]), 0.1, tube


def fake_daqp(flags):
    """Return a daqp.solve that gives the exit ``flags`` in turn (then the real solver)."""
    flags = list(flags)

    def solve(H, f, A, b, *args, **kwargs):
        flag = flags.pop(0) if flags else None
        if flag is None:
            return REAL_DAQP_SOLVE(H, f, A, b, *args, **kwargs)
        return np.full(len(f), np.nan), np.nan, flag, {}

    return solve


@pytest.mark.parametrize('with_tube', [False, True])
@pytest.mark.parametrize('flag', [-2, -3, -4, -5, -6, 0])
def test_qp_failure_is_counted_and_stops(monkeypatch, flag, with_tube):
    """A daqp exit flag other than optimal or infeasible is a failure: u = 0, counted."""
    monkeypatch.setattr(sf.daqp, 'solve', fake_daqp([flag] * 100))
    member, X, u_lq, h, tube = blocked_step(with_tube)
    result = member.command(X, u_lq, h, tube)
    assert result.failed and result.active and not result.relaxed
    assert np.array_equal(result.u, np.zeros(2))
    assert_pair_halves(X, 0, result.u, h, 0.2, 1.0)


def test_infeasible_flag_without_tube_is_a_failure(monkeypatch):
    """Without containment the problem cannot be infeasible: flag −1 is a failure."""
    monkeypatch.setattr(sf.daqp, 'solve', fake_daqp([-1] * 100))
    member, X, u_lq, h, _ = blocked_step(False)
    result = member.command(X, u_lq, h, None)
    assert result.failed and not result.relaxed and np.array_equal(result.u, np.zeros(2))


def test_infeasible_flag_with_tube_relaxes_containment(monkeypatch):
    """Flag −1 with a tube relaxes containment (not a failure); u solves the relaxed problem."""
    monkeypatch.setattr(sf.daqp, 'solve', fake_daqp([-1]))
    member, X, u_lq, h, tube = blocked_step(True)
    result = member.command(X, u_lq, h, tube)
    assert result.relaxed and not result.failed and result.active
    assert np.linalg.norm(result.u) <= 1.0
    assert_pair_halves(X, 0, result.u, h, 0.2, 1.0)
    Q = np.linalg.inv(np.swapaxes(tube.whiten, 1, 2) @ tube.whiten)
    expected = reference(X, 0, u_lq, h, 0.2, 1.0, 1.0, (tube.centers, Q), relaxed=True)
    np.testing.assert_allclose(result.u, expected, rtol=0, atol=OPTIMUM_TOL)


class FakeClarabel:
    """Stands in for clarabel.DefaultSolver: every solve ends with ``status``."""

    status = clarabel.SolverStatus.MaxIterations

    def __init__(self, *args, **kwargs):
        """Accept the solver's arguments."""

    def solve(self):
        """Return a result with the set status and no usable point."""
        return SimpleNamespace(status=type(self).status, x=[np.nan] * 3)


def never_converging_daqp(H, f, A, b, *args, **kwargs):
    """Return the unconstrained minimiser as 'optimal': the cutting planes never settle."""
    return np.linalg.solve(H, -f), 0.0, 1, {}


@pytest.mark.parametrize('status', ['MaxIterations', 'NumericalError', 'InsufficientProgress',
                                    'MaxTime', 'Unsolved', 'DualInfeasible',
                                    'AlmostDualInfeasible', 'PrimalInfeasible'])
def test_conic_status_is_checked(monkeypatch, status):
    """Clarabel's status is never ignored: anything but solved is a failure (u = 0)."""
    monkeypatch.setattr(sf.daqp, 'solve', never_converging_daqp)
    monkeypatch.setattr(FakeClarabel, 'status', getattr(clarabel.SolverStatus, status))
    monkeypatch.setattr(clarabel, 'DefaultSolver', FakeClarabel)   # imported on use
    member, X, u_lq, h, _ = blocked_step(False)
    result = member.command(X, u_lq, h, None)
    assert result.failed and result.solves == sf.MAX_ROUNDS + 1
    assert np.array_equal(result.u, np.zeros(2))


def test_real_infeasible_containment_is_relaxed_to_the_closest_command():
    """
    A tube out of reach (no fakes): relaxed, and u is the relaxed problem's optimum.

    FAILS at present on the steps whose relaxed solve goes to the conic fallback (see
    test_conic_fallback_is_the_same_optimum); the cutting-plane ones agree to 1e-10.
    """
    errors, total = [], 0
    for n in (2, 3):
        rng = np.random.default_rng(40 + n)
        for _ in range(20):
            X, i, u_lq, h, gamma, rate, speeds, _ = random_step(rng, n, False)
            reach = h * speeds[i]
            Q = np.stack([random_spd(rng, n, 0.2 * reach, reach) for _ in range(2)])
            away = rng.normal(size=n)
            q = X[i] + (3.0 * reach) * away / np.linalg.norm(away) + 0.1 * reach * rng.normal(
                size=(2, n))
            member = SafetyFilter(i, FilterSettings(gamma, rate, speeds, 'none'))
            result = member.command(X, u_lq, h, TubeStep(q, whitening(Q)))
            assert result.relaxed and not result.failed
            assert np.linalg.norm(result.u) <= speeds[i]
            assert_pair_halves(X, i, result.u, h, gamma, rate)
            expected = reference(X, i, u_lq, h, gamma, rate, speeds[i], (q, Q), relaxed=True)
            error = float(np.abs(result.u - expected).max())
            total += 1
            if error > OPTIMUM_TOL * max(1.0, speeds[i]):
                errors.append((error, result.solves))
    assert not errors, off_the_optimum(errors, total)


# --------------------------------------------------------------------------- random flights

def lattice_starts(rng, m, n, gamma, shape, center, level):
    """Place m starts ≥ γ apart at level ≤ ``level`` of E(center, shape), from a lattice."""
    spacing = 1.05 * gamma
    extent = np.sqrt(np.linalg.eigvalsh(shape).max())
    k = np.arange(-int(extent / spacing) - 1, int(extent / spacing) + 2)
    grid = np.stack(np.meshgrid(*([k] * n)), axis=-1).reshape(-1, n) * spacing
    grid = grid + rng.uniform(-0.5, 0.5, n) * spacing
    inside = grid[np.einsum('ka,ab,kb->k', grid, np.linalg.inv(shape), grid) <= level]
    if len(inside) < m:
        return None
    return center + inside[rng.choice(len(inside), m, replace=False)]


def random_scenario(rng, n: int, m: int, crossing: bool, shrink: float, turn: bool):
    """
    Draw a feasible random scenario dict: a waypoint tube that moves, turns and shrinks.

    γ is set from the room the smallest tube leaves for m members; β from κ and the
    largest shape so that W(t) ⪰ 0 (no Riccati escape); max_speed with a reach margin
    over the tube's own motion.
    """
    axes = rng.uniform(0.4, 0.6, n)
    R = special_ortho_group.rvs(n, random_state=rng)
    Q0 = R @ np.diag(axes ** 2) @ R.T
    Q1 = shrink ** 2 * Q0
    # γ: the end tube (level 0.5) holds about 3 m lattice cells of side 1.05 γ
    volume = np.prod(shrink * axes * np.sqrt(0.5))
    volume *= np.pi if n == 2 else 4.0 * np.pi / 3.0
    gamma = (volume / (3.0 * m)) ** (1.0 / n) / 1.05
    starts = lattice_starts(rng, m, n, gamma, Q0, np.zeros(n), 0.6)
    if starts is None:
        return None
    move = rng.normal(size=n)
    move *= rng.uniform(0.5, 1.5) / np.linalg.norm(move)
    knots = [{'t': 0.0, 'center': [0.0] * n, 'shape': Q0.tolist()}]
    path = [np.zeros(n)]
    if turn:
        side = rng.normal(size=n)
        side -= (side @ move) / (move @ move) * move
        side *= rng.uniform(0.2, 0.5) / np.linalg.norm(side)
        mid = 0.5 * move + side
        knots.append({'t': 0.5, 'center': mid.tolist(),
                      'shape': (0.5 * (Q0 + Q1)).tolist()})
        path.append(mid)
    knots.append({'t': 1.0, 'center': move.tolist(), 'shape': Q1.tolist()})
    path.append(move)
    if crossing:
        targets = starts[rng.permutation(m)] + move
    else:
        targets = move - starts
    kappa = rng.uniform(0.0, 1.0, (m, m)) * rng.uniform(0.0, 0.5)
    kappa = np.triu(kappa, 1) + np.triu(kappa, 1).T
    lam_L = np.linalg.eigvalsh(laplacian(kappa)).max()
    lam_Q = max(np.linalg.eigvalsh(np.asarray(k['shape'])).max() for k in knots)
    betas = np.maximum(rng.uniform(0.5, 5.0, m), 1.01 * lam_L * lam_Q)
    segment = max(np.linalg.norm(b - a) * (len(path) - 1) for a, b in zip(path[:-1], path[1:]))
    boundary = (1.0 - shrink) * axes.max()
    spread = np.linalg.norm(targets - starts, axis=1).max()
    max_speed = rng.uniform(2.0, 4.0) * (segment + boundary) + spread
    members = [{'name': f'uav{i + 1}', 'start': starts[i].tolist(),
                'target': targets[i].tolist(), 'beta': float(betas[i])} for i in range(m)]
    if rng.uniform() < 0.3:
        members[0]['max_speed'] = float(1.5 * max_speed)
    return {
        'name': 'random_flight', 'dimension': n,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': int(rng.integers(100, 151))},
        'omega': float(rng.uniform(0.05, 0.5)), 'min_separation': float(gamma),
        'members': members, 'kappa': kappa.tolist(),
        'ellipsoid': {'mode': 'waypoints', 'knots': knots},
        'safety': {'filter': 'barrier', 'max_speed': float(max_speed),
                   'rate': float(rng.uniform(0.3, 1.0)),
                   'deadlock': str(rng.choice(['none', 'right_hand']))},
    }


def least_level(X: np.ndarray, i: int, h: float, gamma: float, rate: float, r: float,
                tube: TubeStep) -> float:
    """
    Return the smallest containment level member i can reach this step under (12), (13).

    min t s.t. level_e(u) ≤ t at both samples, |u| ≤ r and every pair half (SLSQP):
    containment is infeasible with (12)–(13) exactly when this exceeds the filter's
    bound CONTAINMENT_LEVEL.
    """
    n = X.shape[1]
    x = X[i]
    Q = np.linalg.inv(np.swapaxes(tube.whiten, 1, 2) @ tube.whiten)
    P = np.linalg.inv(Q)
    _, constraints = step_problem(X, i, np.zeros(n), h, gamma, rate, r, None)
    cons = [{'type': 'ineq', 'fun': lambda v, g=g: g(v[:n]),
             'jac': lambda v, dg=dg: np.append(dg(v[:n]), 0.0)} for g, dg, _ in constraints]
    for e, s in enumerate((0.5 * h, h)):
        c = tube.centers[e]
        cons.append({'type': 'ineq',
                     'fun': lambda v, e=e, s=s, c=c: v[n] - (x + s * v[:n] - c) @ P[e]
                     @ (x + s * v[:n] - c),
                     'jac': lambda v, e=e, s=s, c=c: np.append(
                         -2.0 * s * P[e] @ (x + s * v[:n] - c), 1.0)})
    start = np.append(np.zeros(n), 1.0 + levels(x, np.zeros(n), h, tube.centers, Q).max())
    result = minimize(lambda v: v[n], start, jac=lambda v: np.eye(n + 1)[n], constraints=cons,
                      method='SLSQP', options={'ftol': 1e-14, 'maxiter': 1000})
    return float(result.x[n])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.sampled_from([2, 3]), m=st.integers(2, 12), crossing=st.booleans(),
       shrink=st.sampled_from([1.0, 0.9, 0.8]), turn=st.booleans(),
       seed=st.integers(0, 2 ** 32 - 1))
def test_random_flights_keep_eqs_12_to_14(n, m, crossing, shrink, turn, seed):
    """Random feasible flights: separation (exact PL), speed, containment, failures counted."""
    rng = np.random.default_rng(seed)
    data = random_scenario(rng, n, m, crossing, shrink, turn)
    if data is None:
        event('no lattice placement')
        return
    scenario = scenario_from_dict(data)
    plan = make_plan(scenario)
    run = simulate_team(plan.gains, scenario.starts, scenario.names, TeamSafety.of_plan(plan))
    trajectory, log = run.trajectory, run.filter_log
    # (13) on the continuous piecewise-linear path
    assert closest_approach(trajectory)[0] >= scenario.min_separation
    # (12) for every member-step, each member's own radius
    assert np.all(np.linalg.norm(trajectory.u, axis=-1) <= scenario.max_speeds[None, :])
    # (14) at the grid times and step midpoints, on every member-step the filter did not
    # relax (the starts are inside by construction)
    # (and at every tube knot inside a step: metrics measures there too, docs/safety.md §3)
    times, level = containment(trajectory, plan.tube)
    t = trajectory.t
    step, knots, _, _ = knot_rows(t, plan.tube)
    # which samples are knots: containment sorts grid, midpoints, knots (stable) by time
    order = np.argsort(np.concatenate([t, 0.5 * (t[:-1] + t[1:]), knots]), kind='stable')
    on_grid = order < 2 * len(t) - 1
    grid_times, grid_level = times[on_grid], level[on_grid]
    assert np.allclose(grid_times[1::2], 0.5 * (t[:-1] + t[1:]))
    assert np.allclose(grid_times[::2], t)
    assert np.all(grid_level[0] <= 1.0)
    held = ~log.relaxed
    assert np.all(grid_level[1::2][held] <= 1.0), grid_level[1::2][held].max()
    assert np.all(grid_level[2::2][held] <= 1.0), grid_level[2::2][held].max()
    if len(knots):      # a knot's step: held unless that member's step was relaxed
        at_knot = level[~on_grid]
        kept = held[step[np.argsort(knots, kind='stable')]]
        assert np.all(at_knot[kept] <= 1.0 + 1e-9), at_knot[kept].max()
    counts = log.counts()
    assert counts.qp_failures == int(log.failed.sum())
    assert counts.qp_failures == 0
    event(f'relaxed member-steps: {"some" if counts.relaxed_steps else "none"}')
    if not counts.relaxed_steps:
        assert np.all(level <= 1.0)
    # containment is relaxed only where (12)–(13) leave no command that holds it
    safety = TeamSafety.of_plan(plan)
    h = np.diff(t)
    for k, i in zip(*np.nonzero(log.relaxed)):
        least = least_level(trajectory.x[k], i, h[k], scenario.min_separation,
                            scenario.safety.rate, scenario.max_speeds[i], safety.step(k))
        assert least > CONTAINMENT_LEVEL - 1e-9, (k, i, least)


# --------------------------------------------------------------------------- slack filter

def slack(data: dict) -> dict:
    """Return the scenario with every constraint slack: γ = 1e-6, max_speed 1e3."""
    data = copy.deepcopy(data)
    data['min_separation'] = 1e-6
    data['safety'] = {'filter': 'barrier', 'max_speed': 1e3, 'rate': 1.0,
                      'deadlock': 'right_hand'}
    return data


def pair_ratio(trajectory: Trajectory, rate: float, gamma: float) -> float:
    """Return max over member-steps and pairs of lhs / rhs of the pair halves (> 1: binds)."""
    x, u = trajectory.x[:-1], trajectory.u
    h = np.diff(trajectory.t)[:, None]
    worst = 0.0
    for i in range(trajectory.m):
        d = x[:, i:i + 1] - np.delete(x, i, axis=1)
        lhs = -2.0 * h * np.einsum('kja,ka->kj', d, u[:, i])
        rhs = 0.5 * rate * (np.einsum('kja,kja->kj', d, d) - (gamma * ROOM) ** 2)
        worst = max(worst, float(np.max(lhs / rhs)))
    return worst


def assert_bit_identical_and_optimal(data: dict) -> Trajectory:
    """
    Fly ``data`` with and without the filter: same flight bit for bit, J = V(t0, X0).

    Both fly the same plan's gains (``simulate_plan`` with ``filter: barrier``, and the
    plain ``simulate_team``); returns the LQ trajectory. On the dense path, where the
    filter's per-member rows and the team product are the same arithmetic (a structured
    path computes the team command in its own coordinates: equal to ~1e-15, not bits).
    """
    plan = make_plan(scenario_from_dict({**data, 'planner_path': 'dense'}))
    sc = plan.scenario
    assert sc.safety.enabled
    filtered = simulate_plan(plan)
    lq = simulate_team(plan.gains, sc.starts, sc.names, wire=wire_of(sc)).trajectory
    assert not filtered.filter_log.active.any()
    assert np.array_equal(filtered.trajectory.x, lq.x)
    assert np.array_equal(filtered.trajectory.u, lq.u)
    cost = team_cost(filtered.trajectory, plan.tube, sc.omega, sc.betas, sc.kappa, sc.targets)
    assert cost.total == pytest.approx(plan.predicted_cost, rel=1e-9)
    assert containment(lq, plan.tube)[1].max() < CONTAINMENT_LEVEL
    return lq


def paper_fig1() -> dict:
    """Return the shipped paper_fig1 scenario as a dict."""
    return yaml.safe_load((CONFIG / 'paper_fig1.yaml').read_text())


@pytest.mark.kernel
def test_fig1_filter_is_inert_until_the_lq_breaks_a_pair_half():
    """
    paper_fig1 (1000 steps), γ = 1e-6: the LQ flight is not slack for the pair halves.

    The members close in as a tight group (closest 8.7e-4 apart): a member's own
    approach speed exceeds α b / (4h |d|) although the pair's relative speed is small,
    so the decentralised half binds even for tiny γ. The filtered flight equals the LQ
    flight bit for bit up to the first step on which the LQ command breaks a half
    (computed here from the formula), and the filter acts on exactly that step.
    """
    data = slack(paper_fig1())
    # the dense path: the team product and the members' rows are the same arithmetic
    plan = make_plan(scenario_from_dict({**data, 'planner_path': 'dense'}))
    sc = plan.scenario
    lq = simulate_team(plan.gains, sc.starts, sc.names, wire=wire_of(sc)).trajectory
    filtered = simulate_plan(plan)
    h = np.diff(lq.t)
    first = next(k for k in range(lq.steps) for i in range(lq.m)
                 if np.any(np.greater(*pair_halves(lq.x[k], i, lq.u[k, i], h[k], 1e-6, 1.0))))
    assert 0 < first < lq.steps
    log = filtered.filter_log
    assert not log.active[:first].any() and log.active[first].any()
    assert np.array_equal(filtered.trajectory.x[:first + 1], lq.x[:first + 1])
    assert np.array_equal(filtered.trajectory.u[:first], lq.u[:first])
    assert closest_approach(filtered.trajectory)[0] >= 1e-6


@pytest.mark.kernel
def test_fig1_slack_flight_is_the_lq_flight():
    """
    paper_fig1 data on 25000 steps: every constraint slack, flights identical, J = V.

    The tube is the shipped one (the LQ flight stays at level ≤ 0.56); at 25000 steps
    the LQ flight uses at most 72 % of any pair half (the share scales with h).
    """
    data = slack(paper_fig1())
    data['horizon']['steps'] = 25000
    lq = assert_bit_identical_and_optimal(data)
    assert pair_ratio(lq, 1.0, 1e-6) < 0.75


@pytest.mark.kernel
def test_3d_slack_flight_is_the_lq_flight():
    """A 3-D team far apart in a wide moving tube: identical flights, J = V."""
    data = {
        'name': 'slack_3d', 'dimension': 3,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': 300},
        'omega': 0.2, 'min_separation': 0.1,
        'members': [
            {'name': 'uav1', 'start': [1.0, 0.0, 0.0], 'target': [2.0, 1.5, 1.0], 'beta': 1.0},
            {'name': 'uav2', 'start': [-1.0, 0.0, 0.0], 'target': [0.0, 0.5, 1.0], 'beta': 1.5},
            {'name': 'uav3', 'start': [0.0, 1.0, 0.5], 'target': [1.0, 2.0, 1.5], 'beta': 1.2},
            {'name': 'uav4', 'start': [0.0, -1.0, -0.5], 'target': [1.0, 0.0, 0.5],
             'beta': 0.8},
        ],
        'kappa': [['uav1', 'uav2', 0.05], ['uav3', 'uav4', 0.1]],
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': [0.0, 0.0, 0.0],
             'shape': [[9.0, 0, 0], [0, 9.0, 0], [0, 0, 9.0]]},
            {'t': 1.0, 'center': [1.0, 1.0, 1.0],
             'shape': [[8.0, 0, 0], [0, 9.0, 0], [0, 0, 10.0]]}]},
        'safety': {'filter': 'barrier', 'max_speed': 1.0, 'rate': 1.0},
    }
    lq = assert_bit_identical_and_optimal(slack(data))
    assert pair_ratio(lq, 1.0, 1e-6) < 0.5
