"""
The safety filter's fast paths against straightforward references (docs/safety.md §2).

numerics/geometry/ball_projection.py's closed-form projection onto the ball and the pair rows is
held against an exhaustive reference (every face of every size, the feasible point of
least objective, in numpy) to 1e-12 and against clarabel's conic solution (no worse, and as
close as strong convexity demands); the
filter's containment and ball cuts on floats against the numpy expressions they replace
(same rows to 1e-12); and the filter with the projection against the filter with the
cutting planes alone on random steps: the same answer to 1e-9, every constraint held.
"""

from __future__ import annotations

from itertools import combinations
import math

import clarabel
from hypothesis import assume, given, settings, strategies as st
import numpy as np
import pytest
from scipy import sparse

from team_control.numerics.geometry import ball_projection as bp
from team_control.numerics.safety import filter as sf
from team_control.numerics.safety.filter import FilterSettings, SafetyFilter, TubeStep


def reference_projection(t: np.ndarray, A: np.ndarray, b: np.ndarray, r: float
                         ) -> np.ndarray | None:
    """
    Return argmin |u − t|² over |u| ≤ r, A u ≤ b: every face's point, the best feasible one.

    A face is a set S of rows held with equality, with or without the sphere; its point is
    the nearest to t on that affine set (or on its circle). None: nothing feasible.
    """
    n = len(t)
    best, best_obj = None, math.inf
    for m in range(0, min(n, len(b)) + 1):
        for S in combinations(range(len(b)), m):
            AS, bS = A[list(S)], b[list(S)]
            if m:
                G = AS @ AS.T
                if np.linalg.cond(G) > 1e8:
                    continue
                Ginv = np.linalg.inv(G)
                c = AS.T @ Ginv @ bS
                P = np.eye(n) - AS.T @ Ginv @ AS
            else:
                c, P = np.zeros(n), np.eye(n)
            d = P @ t
            points = [c + d]
            rho2 = r * r - c @ c
            if rho2 > 0 and np.linalg.norm(d) > 0 and m < n:
                points.append(c + math.sqrt(rho2) * d / np.linalg.norm(d))
            for u in points:
                ok = (u @ u <= r * r * (1 + 1e-12)
                      and np.all(A @ u <= b + 1e-12 * (np.linalg.norm(A, axis=1) * r + abs(b))))
                obj = float((u - t) @ (u - t))
                if ok and obj < best_obj:
                    best, best_obj = u, obj
    return best


def conic_projection(t: np.ndarray, A: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Return the same projection by clarabel: the ball a second-order cone, the rows linear."""
    n, k = len(t), len(b)
    G = np.vstack([A, np.zeros((1, n)), -np.eye(n)])
    h = np.concatenate([b, [r], np.zeros(n)])
    cones = ([clarabel.NonnegativeConeT(k)] if k else []) + [clarabel.SecondOrderConeT(n + 1)]
    options = clarabel.DefaultSettings()
    options.verbose = False
    options.tol_gap_abs = options.tol_gap_rel = options.tol_feas = 1e-12
    solver = clarabel.DefaultSolver(sparse.csc_matrix(np.eye(n)), -t, sparse.csc_matrix(G), h,
                                    cones, options)
    result = solver.solve()
    assert str(result.status) in ('Solved', 'AlmostSolved')
    return np.array(result.x)


@st.composite
def instances(draw, rows_max: int = bp.MAX_ROWS):
    """Draw a random projection: aim t, 0..rows_max unit-scale rows, radius r."""
    n = draw(st.sampled_from([2, 3]))
    seed = draw(st.integers(0, 2**32 - 1))
    k = draw(st.integers(0, rows_max))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k, n)) * rng.uniform(0.5, 2.0, size=(k, 1))
    b = rng.uniform(-0.3, 1.0, size=k)
    r = float(rng.uniform(0.5, 2.0))
    t = rng.normal(size=n) * rng.uniform(0.2, 3.0)
    return t, A, b, r


@given(instances())
@settings(max_examples=400, deadline=None)
def test_the_closed_form_projection_is_the_exhaustive_reference_to_1e_12(case):
    t, A, b, r = case
    u = bp.project(t.tolist(), A.tolist(), b.tolist(), r)
    ref = reference_projection(t, A, b, r)
    if u is None:
        return      # near-degenerate: the filter's QP decides (counted below)
    assert ref is not None, 'the projection answered an infeasible problem'
    u = np.array(u)
    assert u @ u <= r * r * (1 + 1e-12)
    assert np.all(A @ u <= b)     # the rows it touches met from inside, not a rounding above
    assert np.abs(u - ref).max() <= 1e-12 * (np.abs(t).max() + r)


@given(instances())
@settings(max_examples=150, deadline=None)
def test_the_closed_form_projection_is_clarabels_optimum(case):
    t, A, b, r = case
    u = bp.project(t.tolist(), A.tolist(), b.tolist(), r)
    if u is None or reference_projection(t, A, b, r) is None:
        return
    u, conic = np.array(u), conic_projection(t, A, b, r)
    # the optimum u* of |u − t|² (strongly convex, modulus 2) has |v − u*|² ≤ f(v) − f(u*)
    # for every feasible v: clarabel's point (feasible to its tolerance) must obey that
    gap = (conic - t) @ (conic - t) - (u - t) @ (u - t)
    assert gap >= -1e-9
    assert (u - conic) @ (u - conic) <= gap + 1e-9


def test_the_projection_answers_nearly_every_random_instance():
    # None only on near-degenerate faces: the filter's cutting planes then decide
    rng = np.random.default_rng(7)
    answered = feasible = 0
    for _ in range(2000):
        n, k = int(rng.integers(2, 4)), int(rng.integers(0, bp.MAX_ROWS + 1))
        A, b = rng.normal(size=(k, n)), rng.uniform(-0.3, 1.0, size=k)
        t, r = rng.normal(size=n) * 2, float(rng.uniform(0.5, 2))
        if reference_projection(t, A, b, r) is None:
            continue
        feasible += 1
        answered += bp.project(t.tolist(), A.tolist(), b.tolist(), r) is not None
    assert answered >= 0.99 * feasible


def test_a_row_through_the_origin_is_met_from_inside():
    # a pair at exactly γ (b = 0) whose row the answer slides along: rounding above it
    # would make the filter's exact scaling shrink the command to 0
    a = np.array([[3.86e-5, -9.22e-5], [-7.53e-5, -6.59e-5]])
    b = np.array([0.0, 1.1e-6])
    t = np.array([1.2, 1.0])
    u = np.array(bp.project(t.tolist(), a.tolist(), b.tolist(), 1.6))
    assert np.all(a @ u <= b)
    assert np.linalg.norm(u) > 0.1


def numpy_cut(x, u, s, W, q):
    """Return the containment cut of the plain numpy expression (its e ≥ 2 path)."""
    z = W @ (x + s * u - q)
    z_hat = z / math.sqrt(float(z @ z))
    wz = W.T @ z_hat
    return s * wz, float(sf._SQRT_LEVEL - wz @ (x - q))


@pytest.mark.parametrize('n', [2, 3])
@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=200, deadline=None)
def test_the_float_cuts_are_the_numpy_expressions(n, seed):
    rng = np.random.default_rng(seed)
    L = np.tril(rng.normal(size=(2, n, n))) + 3 * np.eye(n)
    whiten = np.linalg.inv(L)
    centers = rng.normal(size=(2, n))
    tube = TubeStep(centers, whiten)
    x, u, h = rng.normal(size=n), rng.normal(size=n) * 3, float(rng.uniform(0.01, 0.5))
    for e, s in enumerate((0.5 * h, h)):
        a, c = SafetyFilter._containment_cut(x, u, h, tube, e, x.tolist(), u.tolist())
        a_ref, c_ref = numpy_cut(x, u, s, whiten[e], centers[e])
        scale = 1e-12 * (1 + np.abs(a_ref).max())
        assert np.abs(np.array(a) - a_ref).max() <= scale
        assert abs(c - c_ref) <= 1e-12 * (1 + abs(c_ref) + np.abs(a_ref).sum() * np.abs(x).max())
    cut, r = sf._ball_cut(u, u.tolist(), 2.0)
    assert r == 2.0
    assert np.abs(np.array(cut) - u / np.linalg.norm(u)).max() <= 1e-15
    assert sf._dot_self(u, u.tolist(), sf._square(u.tolist())) == pytest.approx(
        float(u @ u), rel=1e-15)


def random_step(seed: int):
    """Return a random step of a jammed team: members near γ, aims beyond the ball."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 4))
    m = int(rng.integers(2, 7))
    gamma = 0.1
    X = np.zeros((m, n))
    for j in range(1, m):
        for _ in range(100):    # next to a member, every pair at least γ apart
            w = rng.normal(size=n)
            X[j] = X[int(rng.integers(0, j))] + w / np.linalg.norm(w) * gamma * \
                rng.uniform(1.0005, 1.3)
            if np.linalg.norm(X[:j] - X[j], axis=1).min() >= 1.001 * gamma:
                break
    settings_ = FilterSettings(gamma=gamma, rate=1.0, max_speeds=np.full(m, 1.5),
                               deadlock=str(rng.choice(['none', 'right_hand', 'roundabout'])))
    i = int(rng.integers(0, m))
    u_lq = rng.normal(size=n) * 3
    h = 0.01
    centre = X.mean(axis=0)
    whiten = np.broadcast_to(np.eye(n) / 2.0, (2, n, n)).copy()
    tube = TubeStep(np.stack([centre, centre]), whiten)
    return settings_, i, X, u_lq, h, tube


@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=300, deadline=None)
def test_the_filter_with_the_projection_is_the_filter_with_the_planes_alone(seed):
    settings_, i, X, u_lq, h, tube = random_step(seed)
    d = np.linalg.norm(X[:, None] - X[None], axis=2) + np.eye(len(X))
    assume(d.min() >= settings_.gamma * 1.001)     # every pair apart: u = 0 is feasible
    fast = SafetyFilter(i, settings_)
    planes = SafetyFilter(i, settings_)
    planes.project = False
    got, want = fast.command(X, u_lq, h, tube), planes.command(X, u_lq, h, tube)
    assert not got.failed and not want.failed
    u = got.u
    assert np.linalg.norm(u) <= fast.r
    A, b = fast.pair_rows(X, h)
    assert np.all(A @ u <= b)
    if got.relaxed or want.relaxed or settings_.deadlock == 'roundabout':
        return      # (the roundabout's further aims depend on the first answer's rounding)
    aim = u_lq if settings_.deadlock == 'none' else np.array(
        [u_lq[0] + sf.RIGHT_HAND_GAIN * u_lq[1], u_lq[1] - sf.RIGHT_HAND_GAIN * u_lq[0],
         *u_lq[2:]])
    if not want.active:
        assert not got.active and np.array_equal(got.u, want.u)
    elif want.solves <= sf.MAX_ROUNDS:
        assert np.abs(u - want.u).max() <= 1e-9
    else:   # the planes needed the conic solver (~1e-8): the projection is no worse
        assert (u - aim) @ (u - aim) <= (want.u - aim) @ (want.u - aim) + 1e-9
