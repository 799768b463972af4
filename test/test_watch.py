"""The safety watch (numerics/watch.py): exact per-step closest approach, pruned or not."""

import numpy as np
import pytest
from team_control.numerics import watch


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
