"""The safety watch (numerics/safety/watch.py): exact per-step closest approach, pruned or not."""

import numpy as np
import pytest
from team_control.numerics.safety import watch


def brute(X: np.ndarray, U: np.ndarray, h: float) -> float:
    """Return the smallest pair distance over the step, pair by pair in plain Python."""
    best = np.inf
    for i in range(len(X)):
        for j in range(i + 1, len(X)):
            d0, e = X[i] - X[j], U[i] - U[j]
            s = 0.0 if not e @ e else min(max(-(d0 @ e) / (e @ e), 0.0), h)
            best = min(best, float(np.linalg.norm(d0 + s * e)))
    return best


@pytest.mark.parametrize('seed', range(6))
def test_the_pruned_search_of_a_large_team_equals_every_pair(seed):
    """
    Above PRUNE_ABOVE members only candidate pairs are evaluated: same minimum, same pair.

    Fast members converging (the step's minimum is not the pair closest at s = 0), so a
    candidate radius without the 2h·max|u| term would miss the minimum.
    """
    rng = np.random.default_rng(seed)
    m, h = watch.PRUNE_ABOVE + 16, 0.05
    X = rng.uniform(-1.0, 1.0, (m, 3))
    U = rng.normal(size=(m, 3))
    i, j = rng.choice(m, 2, replace=False)
    U[i], U[j] = (X[j] - X[i]) / h * 0.5, (X[i] - X[j]) / h * 0.5   # meet mid-step
    got = watch.closest_on_step(X, U, h)
    every = watch._closest_of_pairs(X, U, h, *np.triu_indices(m, 1))
    assert got == every
    assert got[0] == pytest.approx(brute(X, U, h), abs=1e-12)
    assert got[0] < 1e-9 and {got[1], got[2]} == {min(i, j), max(i, j)}


def every_step(x: np.ndarray, u: np.ndarray, t: np.ndarray) -> tuple:
    """Return the closest approach of a flight the plain way: every pair on every step."""
    m = x.shape[1]
    i, j = np.triu_indices(m, 1)
    best = (np.inf, 0, 0, 0, 0.0)
    for k in range(len(u)):
        distance, a, b, s = watch._closest_of_pairs(x[k], u[k], float(t[k + 1] - t[k]), i, j)
        if distance < best[0]:
            best = (distance, a, b, k, s)
    distance, a, b, _ = watch._closest_of_pairs(x[-1], np.zeros_like(x[-1]), 0.0, i, j)
    return (distance, a, b, len(u), 0.0) if distance < best[0] else best


def flight(seed: int, m: int, steps: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return a random flight of ``m`` members, x_{k+1} = x_k + h u_k, with one fast crossing pair.

    The team drifts together (a common velocity, so the motion bound rests on the spread
    of the commands); one pair crosses at a quarter of a step, far apart at every sample
    and at mid-step, so only the 2h·max|u − ū| term finds it.
    """
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 1.0, steps + 1))
    h = np.diff(t)
    u = rng.normal(scale=0.3, size=(steps, m, 3)) + rng.normal(size=3) * 5.0
    x = np.empty((steps + 1, m, 3))
    x[0] = rng.uniform(-1.0, 1.0, (m, 3))
    k = int(rng.integers(steps))
    for step in range(steps):
        if step == k:   # members a, b meet at s = h/4: x_b = x_a − (h/4) v, u_b = u_a + v
            a, b = rng.choice(m, 2, replace=False)
            v = rng.normal(size=3)
            v *= 2.0 / (h[k] * np.linalg.norm(v))     # 1/2 apart at s = 0 and at mid-step
            x[k, b] = x[k, a] - 0.25 * h[k] * v
            u[k, b] = u[k, a] + v
        x[step + 1] = x[step] + h[step] * u[step]
    return x, u, t


@pytest.mark.parametrize('seed', range(8))
@pytest.mark.parametrize('m', [watch.PRUNE_ABOVE + 16, 12])
def test_the_flight_search_equals_every_pair_on_every_step(seed, m):
    """closest_over_steps (steps searched together, pruned) equals the plain all-pairs loop."""
    x, u, t = flight(seed, m)
    got = watch.closest_over_steps(x, u, t)
    assert got == every_step(x, u, t)
    assert got[0] < 1e-9   # the crossing pair


def test_the_flight_search_keeps_the_first_of_equal_minima():
    """A team at rest: every step and the end have the same minimum; the first step holds it."""
    rng = np.random.default_rng(0)
    m, steps = watch.PRUNE_ABOVE + 6, 12
    x = np.repeat(rng.uniform(-1.0, 1.0, (1, m, 3)), steps + 1, axis=0)
    u = np.zeros((steps, m, 3))
    t = np.linspace(0.0, 1.0, steps + 1)
    got = watch.closest_over_steps(x, u, t)
    assert got == every_step(x, u, t) and got[3] == 0
