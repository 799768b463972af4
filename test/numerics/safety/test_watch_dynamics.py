"""
The safety watch on curved paths (members x' = A x + B u + w0, docs/math.md §6.1).

The reference is brute force, independent of numerics/world/dynamics.py: each pair's relative
path from scipy's expm of the augmented system [[A, B e], [0, 0]] on a fine grid of the
step, then finer grids around the best sample (nested sub-sampling); the members' own
paths (with the drift) from solve_ivp. A, B, w0 are random, with ‖A‖h up to about
two, so the paths curve far off the chords between samples.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.evaluation.metrics import closest_approach, containment
from team_control.numerics.safety import watch
from team_control.numerics.tube.build import build_tube
from team_control.numerics.world.dynamics import LinearModel
from team_control.scenario import Dynamics
from team_control.scenario_loader import load_scenario

CONFIG = Path(__file__).resolve().parents[3] / 'config'
FINE = 2001
"""Samples of a step in the brute force (before refining the best)."""
COARSE = 201
"""Samples of each nested refinement grid."""


def random_dynamics(rng: np.random.Generator, n: int, size: float = 2.0) -> Dynamics:
    """Return random A, B and a w0 piecewise linear with knots (inside the steps)."""
    times = np.array([0.0, 0.37, 0.81])
    return Dynamics(A=rng.normal(scale=size, size=(n, n)), B=rng.normal(size=(n, n)),
                    w0_times=times, w0_values=rng.normal(size=(len(times), n)))


def transitions(A: np.ndarray, B: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Return expm([[A, B], [0, 0]] s) for each s: [d; e] ↦ [d(s); e] of d' = A d + B e."""
    n = len(A)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:] = A, B
    E: np.ndarray = expm(s[:, None, None] * M[None])
    return E[:, :n]


def relative_path(A: np.ndarray, B: np.ndarray, d0: np.ndarray, e: np.ndarray,
                  s: np.ndarray) -> np.ndarray:
    """Return d(s), d' = A d + B e, d(0) = d0, by expm of the augmented system: (S, n)."""
    out: np.ndarray = transitions(A, B, s) @ np.concatenate([d0, e])
    return out


def brute_step(A: np.ndarray, B: np.ndarray, X: np.ndarray, U: np.ndarray, h: float
               ) -> tuple[float, int, int, float, float]:
    """
    Return (refined min, i, j, s, sampled min) over every pair, by brute force.

    FINE samples of the step for every pair; the pairs whose sampled minimum is within
    0.05 of the best are refined by four nested grids of COARSE samples spanning the two
    spacings around their best sample (spacing h/2000, then /100 each time).
    """
    s = np.linspace(0.0, h, FINE)
    E = transitions(A, B, s)
    i, j = np.triu_indices(len(X), 1)
    z = np.concatenate([X[i] - X[j], U[i] - U[j]], axis=1)         # (P, 2n)
    distance = np.linalg.norm(np.einsum('sab,pb->psa', E, z), axis=2)
    sampled = float(distance.min())
    best = (np.inf, 0, 0, 0.0)
    for p in np.flatnonzero(distance.min(axis=1) <= sampled + 0.05):
        grid, q = s, int(np.argmin(distance[p]))
        for _ in range(4):
            grid = np.linspace(grid[max(q - 1, 0)], grid[min(q + 1, len(grid) - 1)], COARSE)
            value = np.linalg.norm(transitions(A, B, grid) @ z[p], axis=1)
            q = int(np.argmin(value))
        if value[q] < best[0]:
            best = (float(value[q]), int(i[p]), int(j[p]), float(grid[q]))
    return (*best, sampled)


def crossing(rng: np.random.Generator, model: LinearModel, m: int, n: int, h: float
             ) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Return X, U with members a, b meeting (1e-7 apart) at s = 0.3 h, far apart elsewhere."""
    X = rng.uniform(-1.0, 1.0, (m, n))
    U = rng.normal(scale=2.0, size=(m, n))
    a, b = (int(v) for v in rng.choice(m, 2, replace=False))
    s0 = 0.3 * h
    phi, gamma = model.step_map(s0)
    U[b] = U[a] + rng.normal(size=n) * 4.0 / h
    # x_b(s0) = x_a(s0) + 1e-7 offset (the drift is common to both and cancels)
    X[b] = np.linalg.solve(phi, phi @ X[a] + gamma @ (U[a] - U[b]) + 1e-7 * rng.normal(size=n))
    return X, U, min(a, b), max(a, b)


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('n', [2, 3])
def test_curved_step_equals_brute_force(seed, n):
    """One step, random A, B, w0: the watch's minimum is the true one to 1e-12, same pair."""
    rng = np.random.default_rng(100 * n + seed)
    model = LinearModel(random_dynamics(rng, n))
    h = 0.5
    worst_chord = worst = 0.0
    for case in range(3):
        if case == 0:
            X, U, *_ = crossing(rng, model, 6, n, h)
        else:
            X, U = rng.uniform(-1.0, 1.0, (6, n)), rng.normal(size=(6, n))
        distance, i, j, s = watch.closest_on_curved_step(X, U, h, model)
        ref, ri, rj, rs, sampled = brute_step(model.A, model.B, X, U, h)
        assert distance <= sampled + 1e-13          # never above a distance that is reached
        assert distance == pytest.approx(ref, abs=1e-12)
        worst = max(worst, abs(distance - ref))
        assert (i, j) == (ri, rj)
        assert 0.0 <= s <= h
        # s* is where the pair is that close (evaluated independently)
        at = np.linalg.norm(relative_path(model.A, model.B, X[i] - X[j], U[i] - U[j],
                                          np.array([s]))[0])
        assert at == pytest.approx(distance, abs=1e-13)
        # the chords between the model's samples: what the straight-segment watch gives
        phi, gamma = model.step_map(h)
        chords = (X @ phi.T + U @ gamma.T - X) / h
        worst_chord = max(worst_chord, abs(watch.closest_on_step(X, chords, h)[0] - ref))
    print(f'n = {n}, seed {seed}: |watch − brute force| ≤ {worst:.2g}; straight chords off '
          f'by up to {worst_chord:.3g}')


def curved_flight(rng: np.random.Generator, m: int, n: int, steps: int, model: LinearModel
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int, int]]:
    """Return a flight x, u, t of the model (uneven steps), one pair crossing on one step."""
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 1.0, steps - 1)), [1.0]])
    h = np.diff(t)
    x = np.empty((steps + 1, m, n))
    u = rng.normal(size=(steps, m, n))
    x[0] = rng.uniform(-1.0, 1.0, (m, n))
    k = int(rng.integers(steps))
    pair = (0, 0, k)
    for step in range(steps):
        if step == k:
            x[k], u[k], a, b = crossing(rng, model, m, n, float(h[k]))
            pair = (a, b, k)
        phi, gamma = model.step_map(float(h[step]))
        x[step + 1] = (x[step] @ phi.T + u[step] @ gamma.T
                       + model.drift(float(t[step]), float(t[step + 1]))[None, :])
    return x, u, t, pair


@pytest.mark.parametrize('seed', range(4))
@pytest.mark.parametrize('m', [5, watch.PRUNE_ABOVE + 8])
def test_curved_flight_search_equals_every_step(seed, m):
    """
    closest_over_steps with the model equals every pair on every step, searched one by one.

    Small teams are screened over all steps at once; large ones pruned per step by the
    chord bound; either must find the pair that crosses between samples.
    """
    rng = np.random.default_rng(seed)
    n = 3
    model = LinearModel(random_dynamics(rng, n, size=1.0))
    x, u, t, (a, b, k) = curved_flight(rng, m, n, 12, model)
    got = watch.closest_over_steps(x, u, t, model)
    i, j = np.triu_indices(m, 1)
    every = (np.inf, 0, 0, 0, 0.0)
    for step in range(len(u)):
        one = watch._curved_of_pairs(x[step], u[step], float(t[step + 1] - t[step]), i, j,
                                     model)
        if one is not None and one[0] < every[0]:
            every = (one[0], one[1], one[2], step, one[3])
    assert got[1:4] == every[1:4] == (a, b, k)
    assert got[0] == pytest.approx(every[0], abs=1e-13)
    assert got[0] < 1e-6
    if m <= 8:   # brute force on the crossing step
        ref = brute_step(model.A, model.B, x[k], u[k], float(t[k + 1] - t[k]))
        assert got[0] == pytest.approx(ref[0], abs=1e-12)


def test_curved_containment_and_the_running_watch():
    """
    Containment's midpoints are on the model's path; the running watch equals the metrics.

    The midpoints against solve_ivp with the drift (1e-10); the simulator's watch, fed
    step by step, against the metrics of the whole flight.
    """
    rng = np.random.default_rng(7)
    m, n, steps = 4, 2, 30
    dynamics = random_dynamics(rng, n, size=1.5)
    model = LinearModel(dynamics)
    x, u, t, _ = curved_flight(rng, m, n, steps, model)
    trajectory = Trajectory(t=t, x=x, u=u, names=tuple(f'm{i}' for i in range(m)))
    sc = load_scenario(CONFIG / 'case3_drift.yaml')      # its tube, on [0, 1]
    tube = build_tube(sc.ellipsoid, sc.horizon)
    times, level = containment(trajectory, tube, dynamics)
    mid = 0.5 * (t[:-1] + t[1:])
    q, Q = tube.evaluate(mid)
    for k in range(steps):
        def rhs(_, y, k=k):
            w0 = np.array([np.interp(_, dynamics.w0_times, c) for c in dynamics.w0_values.T])
            return (y.reshape(m, n) @ model.A.T + u[k] @ model.B.T + w0).ravel()

        sol = solve_ivp(rhs, (t[k], mid[k]), x[k].ravel(), method='DOP853', rtol=1e-12,
                        atol=1e-14)
        d = sol.y[:, -1].reshape(m, n) - q[k]
        expected = np.einsum('ia,ab,ib->i', d, np.linalg.inv(Q[k]), d)
        row = int(np.flatnonzero(times == mid[k])[0])
        assert level[row] == pytest.approx(expected, rel=1e-10, abs=1e-12)
    straight = containment(trajectory, tube)[1]
    assert np.abs(straight - level).max() > 1e-3       # the segments are not the path

    rows = np.empty(2 * steps + 1)
    rows[0::2], rows[1::2] = t, mid
    wq, wQ = tube.evaluate(rows)
    running = watch.SafetyWatch(wq, np.linalg.inv(wQ), dynamics, t)
    running.start(x[0])
    for k in range(steps):
        running.step(k, x[k], u[k], float(t[k + 1] - t[k]))
    distance, pair, when = closest_approach(trajectory, dynamics)
    assert running.min_distance == pytest.approx(distance, abs=1e-13)
    k, i, j, s = running.closest
    assert (i, j) == pair and t[k] + s == pytest.approx(when, abs=1e-12)
    assert running.max_containment == pytest.approx(level.max(), rel=1e-12)
    for k in range(steps):          # and step by step: rows t_k, the midpoint (and t_N)
        one = watch.SafetyWatch(wq, np.linalg.inv(wQ), dynamics, t)
        one.step(k, x[k], u[k], float(t[k + 1] - t[k]))
        at = np.isin(times, [t[k], mid[k]] + ([t[-1]] if k == steps - 1 else []))
        assert one.max_containment == pytest.approx(level[at].max(), rel=1e-12)


def test_watch_without_dynamics_is_the_straight_one():
    """Trivial dynamics (A = 0, B = I, w0 = 0) or none: the segment watch, bit for bit."""
    rng = np.random.default_rng(3)
    n = 2
    trivial = Dynamics(A=np.zeros((n, n)), B=np.eye(n), w0_times=np.zeros(1),
                       w0_values=np.zeros((1, n)))
    assert watch.model_of(trivial) is None and watch.model_of(None) is None
    q, Q_inv = np.zeros((5, n)), np.tile(np.eye(n), (5, 1, 1))
    X, U = rng.normal(size=(4, n)), rng.normal(size=(4, n))
    plain, same = watch.SafetyWatch(q, Q_inv), watch.SafetyWatch(q, Q_inv, trivial)
    for w in (plain, same):
        w.start(X)
        w.step(0, X, U, 0.5)
    assert (plain.min_distance, plain.closest, plain.max_containment) == (
        same.min_distance, same.closest, same.max_containment)
    with pytest.raises(ValueError, match='grid'):
        watch.SafetyWatch(q, Q_inv, random_dynamics(rng, n))
