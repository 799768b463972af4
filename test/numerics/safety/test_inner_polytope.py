"""
The inner polytopes of the vehicle-aware filter (docs/safety.md §4.1).

Properties checked against the exact sets, independently of the filter: every point of the
oriented polytope lies in the unit ball (I1), its gauge bounds the norm (I2), and the rows
built from it imply the exact cone and ellipsoid rows. Then the filter: its answers meet
the exact rows, never beat the exact optimum (the inner set is smaller), and take one QP
on most steps. A planted outer polytope is caught by the same property check.
"""

from __future__ import annotations

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from scipy import sparse
from scipy.spatial import ConvexHull

from team_control.numerics.safety import inner_polytope as ip
from team_control.numerics.safety.filter import FilterSettings, SafetyFilter, TubeStep

finite = st.floats(-10.0, 10.0, allow_nan=False)


def outside_points(G: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """
    Return the boundary points w/φ(w) of {G w ≤ 1} along ``directions`` that leave the ball.

    Along every direction w the polytope reaches exactly w/φ(w), φ(w) = max_k G_k w (0 is
    interior); the polytope lies in the unit ball iff none of them is farther than 1.
    """
    phi = (directions @ G.T).max(axis=1)
    points = directions / phi[:, None]
    return points[np.linalg.norm(points, axis=1) > 1.0 + 1e-12]


def directions(n: int, seed: int, count: int = 4000) -> np.ndarray:
    """Return ``count`` random unit directions of R^n."""
    w = np.random.default_rng(seed).normal(size=(count, n))
    return w / np.linalg.norm(w, axis=1)[:, None]


@pytest.mark.parametrize('n', [2, 3])
@given(pole=st.lists(finite, min_size=3, max_size=3), seed=st.integers(0, 2**31))
@settings(max_examples=60, deadline=None)
def test_the_oriented_polytope_lies_inside_the_ball_and_is_tight_at_its_pole(n, pole, seed):
    d = np.array(pole[:n])
    G = ip.oriented(n, d)
    assert not len(outside_points(G, directions(n, seed)))
    # its vertices: the sphere points, reflected; every one on the sphere, inside the rows
    R = ip.reflection(list(d))
    vertices = ip.sphere_points(n) @ (np.eye(n) if R is None else np.array(R))
    assert np.all(vertices @ G.T <= 1.0 + 1e-12)
    norm = np.linalg.norm(d)
    if norm > 1e-6:
        assert (G @ (d / norm)).max() == pytest.approx(1.0, abs=1e-12)   # φ(d̂) = |d̂|


@pytest.mark.parametrize('n', [2, 3])
def test_the_rows_are_the_facets_of_scipys_hull(n):
    equations = ConvexHull(ip.sphere_points(n)).equations
    hull = equations[:, :n] / (-equations[:, n:])
    G = ip.canonical_rows(n)
    assert len(G) == len(hull) == (20 if n == 2 else 30)
    for row in hull:
        assert np.min(np.abs(G - row).max(axis=1)) < 1e-9


@pytest.mark.parametrize('n', [2, 3])
def test_a_planted_outer_polytope_is_caught(n):
    """The property check is not vacuous: a polytope 2 % too big leaves the ball."""
    G = ip.oriented(n, np.ones(n)) / 1.02
    assert len(outside_points(G, directions(n, 0))) > 0
    # and the circumscribed one (facets tangent to the sphere) too
    G = ip.canonical_rows(n)
    tangent = G / np.linalg.norm(G, axis=1)[:, None]
    assert len(outside_points(tangent, directions(n, 0))) > 0


@pytest.mark.parametrize('n', [2, 3])
@given(seed=st.integers(0, 2**31))
@settings(max_examples=60, deadline=None)
def test_inner_cone_rows_imply_the_exact_cone(n, seed):
    rng = np.random.default_rng(seed)
    J = 3
    a = rng.normal(size=(J, n))
    c = rng.uniform(0.0, 2.0, size=J)
    G = ip.oriented(n, rng.normal(size=n))
    for u in rng.normal(size=(50, n)) * rng.uniform(0.01, 5.0):
        # the smallest b with which u meets every inner row of each cone
        rows, _ = ip.cone_rows(G, a, c, np.zeros(J))
        b = (rows @ u).reshape(J, -1).max(axis=1)
        rows, rhs = ip.cone_rows(G, a, c, b)
        assert np.all(rows @ u <= rhs + 1e-12)
        assert np.all(a @ u + c * np.linalg.norm(u) <= b + 1e-9 * (1 + np.abs(b)))


@pytest.mark.parametrize('n', [2, 3])
@given(seed=st.integers(0, 2**31))
@settings(max_examples=60, deadline=None)
def test_inner_ellipsoid_rows_imply_the_exact_ellipsoid(n, seed):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    z = rng.normal(size=n)
    G = ip.oriented(n, rng.normal(size=n))
    for u in rng.normal(size=(50, n)):
        radius = float((G @ (M @ u + z)).max())       # u just meets the inner rows
        rows, rhs = ip.ellipsoid_rows(G, M, z, radius)
        assert np.all(rows @ u <= rhs + 1e-12)
        assert np.linalg.norm(M @ u + z) <= radius * (1 + 1e-9) + 1e-12


def lead_instance(rng: np.random.Generator, n: int, m: int = 5):
    """Return a random lead-point step: filter, P, u_lq, h, tube, need, delta, own reach."""
    h, r, gamma = 0.01, 1.0, 0.1
    need = np.full(m, gamma)
    delta = rng.uniform(0.0, 0.02, size=m)
    P = np.zeros((m, n))
    for j in range(1, m):       # neighbours just outside Γ + δ of member 0, a few far
        direction = rng.normal(size=n)
        direction /= np.linalg.norm(direction)
        P[j] = direction * (gamma + delta[j] + rng.uniform(0.0, 0.03))
    Q = rng.normal(size=(n, n))
    Q = Q @ Q.T + 0.05 * np.eye(n)
    Q *= rng.uniform(0.3, 3.0) * (h * r) ** 2 / np.linalg.eigvalsh(Q).min()
    L = np.linalg.cholesky(Q)
    W = np.linalg.inv(L)
    centre = L @ (rng.normal(size=n) * 0.3 / np.sqrt(n))  # member 0 inside the tube
    tube = TubeStep(np.stack([centre, centre + rng.normal(size=n) * 0.2 * h * r]),
                    np.stack([W, W]))
    u_lq = rng.normal(size=n) * rng.uniform(0.5, 3.0) * r
    flt = SafetyFilter(0, FilterSettings(gamma=gamma, rate=1.0, max_speeds=np.full(m, r),
                                         deadlock='right_hand'))
    return flt, P, u_lq, h, tube, need, delta, r * h


def exact_rows_hold(flt, P, u, h, tube, need, delta, own_reach, relaxed):
    """Check the answer on the exact sets: the ball, every lead row, containment."""
    A, b, c = flt.lead_rows(P, h, need, delta, own_reach, 0.0)
    speed = np.linalg.norm(u)
    assert speed <= flt.r
    assert np.all(A @ u + c * speed <= b + 1e-12 * (np.abs(b) + 1e-3))
    if not relaxed:
        assert max(flt._containment(P[0], u, h, tube)) <= 1.0


def target(u_lq: np.ndarray) -> np.ndarray:
    """Return the right-hand rule's aim of an inadmissible LQ command."""
    turned = u_lq.copy()
    turned[0], turned[1] = u_lq[0] + 0.5 * u_lq[1], u_lq[1] - 0.5 * u_lq[0]
    return turned


def exact_optimum(flt, P, aim, h, tube, need, delta, own_reach) -> np.ndarray | None:
    """
    Return min |u − aim|² on the exact sets, as a second-order cone program (clarabel).

    Formulated here, independently of the filter: the ball (r, u), each lead row
    (b_j − a_j u, c_j u) and each containment sample (1, W (x + s u − q)) in a
    second-order cone. None unless clarabel says solved.
    """
    import clarabel

    A, b, c = flt.lead_rows(P, h, need, delta, own_reach, 0.0)
    n, x = len(aim), P[0]
    s, centres, whiten = tube.samples(h)
    blocks, rhs = [], []
    blocks.append(np.vstack([np.zeros((1, n)), -np.eye(n)]))
    rhs.append(np.concatenate([[flt.r], np.zeros(n)]))
    for a_j, b_j, c_j in zip(A, b, c):
        blocks.append(np.vstack([a_j[None, :], -c_j * np.eye(n)]))
        rhs.append(np.concatenate([[b_j], np.zeros(n)]))
    for s_e, q_e, W_e in zip(s, centres, whiten):
        blocks.append(np.vstack([np.zeros((1, n)), -s_e * W_e]))
        rhs.append(np.concatenate([[1.0], W_e @ (x - q_e)]))
    cones = [clarabel.SecondOrderConeT(n + 1) for _ in blocks]
    opts = clarabel.DefaultSettings()
    opts.verbose = False
    opts.tol_gap_abs = opts.tol_gap_rel = opts.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(sparse.csc_matrix(2.0 * np.eye(n)), -2.0 * aim,
                                    sparse.csc_matrix(np.vstack(blocks)), np.concatenate(rhs),
                                    cones, opts)
    result = solver.solve()
    if str(result.status) != 'Solved':
        return None
    return np.array(result.x)


@pytest.mark.parametrize('n', [2, 3])
def test_the_filter_answer_meets_the_exact_rows_and_never_beats_the_exact_optimum(
        n, monkeypatch):
    monkeypatch.setattr(SafetyFilter, 'inner', True)      # off by default (docs/safety.md §4.1)
    rng = np.random.default_rng(7 + n)
    one, active, compared, price = 0, 0, 0, []
    for _ in range(300):
        flt, P, u_lq, h, tube, need, delta, reach = lead_instance(rng, n)
        inner = flt.lead_command(P, u_lq, h, tube, need, delta, reach)
        assert not inner.failed
        exact_rows_hold(flt, P, inner.u, h, tube, need, delta, reach, inner.relaxed)
        if not inner.active:
            continue
        active += 1
        one += inner.solves == 1
        aim = target(u_lq)
        best = exact_optimum(flt, P, aim, h, tube, need, delta, reach)
        if inner.relaxed:
            assert best is None      # containment given up only where it cannot be held
            continue
        if best is None:
            continue
        compared += 1
        cost_inner = float(np.sum((inner.u - aim) ** 2))
        cost_best = float(np.sum((best - aim) ** 2))
        # the inner set is inside the exact one: its optimum cannot be better
        assert cost_inner >= cost_best - 1e-7 * (1.0 + cost_best)
        price.append(np.sqrt(cost_inner) - np.sqrt(cost_best))
    assert active > 100 and compared > 100
    assert one >= 0.8 * active          # one QP on most steps
    assert np.median(price) < 0.02      # and a small price in |u − aim| (r = 1)
