"""The adaptive Gauss–Legendre quadrature (team_control.numerics.core.quadrature) on hard cases."""

from __future__ import annotations

import numpy as np
import pytest
from team_control.numerics.core.quadrature import integrate_steps


def test_polynomials_and_a_pole_nearby_are_exact():
    """Degree ≤ 11 in one pass; 1/(t − c) with c just off the grid to 1e-12 relative."""
    grid = np.linspace(0.0, 1.0, 11)
    got = integrate_steps(lambda t, step, s: 3.0 * t ** 2 - t ** 11, grid)
    exact = np.diff(grid ** 3 - grid ** 12 / 12.0)
    assert np.allclose(got, exact, rtol=1e-14, atol=0.0)
    c = 1.0 + 1e-4
    got = integrate_steps(lambda t, step, s: 1.0 / (c - t), grid)
    exact = -np.diff(np.log(c - grid))
    assert np.max(np.abs(got / exact - 1.0)) <= 1e-12


def test_steps_that_are_rounding_noise_relative_to_themselves_settle():
    """
    A step whose integrand is noise relative to itself settles at once, still exact.

    On steps 5–9 f = 1e-10 t plus noise of 1e-20 (what cancellation leaves in a sum whose
    terms nearly cancel, as in the containment of a team collapsed onto the tube's
    centre): a purely relative test never accepts a piece there, and halving them 30
    times would take 5·2³⁰ pieces. Judged against the largest piece's integral (steps
    0–4: f = t²) they are exact to 1e-16 absolute, the other steps to 1e-14 relative.
    """
    grid = np.linspace(0.0, 1.0, 11)
    rng = np.random.default_rng(7)

    def f(t, step, s):
        return np.where(step < 5, t * t, 1e-10 * t + 1e-20 * rng.normal(size=len(t)))

    got = integrate_steps(f, grid)
    exact = np.where(np.arange(10) < 5, np.diff(grid ** 3 / 3.0), 1e-10 * np.diff(grid ** 2) / 2)
    assert np.allclose(got[:5], exact[:5], rtol=1e-14, atol=0.0)
    assert np.max(np.abs(got[5:] - exact[5:])) <= 1e-16


def test_an_integrand_that_never_settles_is_refused_without_exhausting_memory():
    """
    Random values (no rule ever agrees): ArithmeticError after ~10⁶ pieces, not 10·2³⁰.

    And a pole inside a step (a diverging integral): ArithmeticError too.
    """
    grid = np.linspace(0.0, 1.0, 11)
    rng = np.random.default_rng(3)
    with pytest.raises(ArithmeticError, match='did not converge'):
        integrate_steps(lambda t, step, s: rng.normal(size=len(t)), grid)
    with pytest.raises(ArithmeticError, match='did not converge'):
        integrate_steps(lambda t, step, s: 1.0 / (t - 0.55) ** 2, grid)
