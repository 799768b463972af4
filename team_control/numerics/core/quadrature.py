"""
Adaptive Gauss–Legendre quadrature over every control step.

The exact sampled-data problem needs integrals over each step [t_k, t_k+1] of smooth
functions of the tube (docs/math.md §3, "Sampled-data"). A p-point Gauss–Legendre rule
converges geometrically for analytic integrands, at a rate set by the distance of the
nearest complex singularity: Q⁻¹(t) has poles where Q(t) would become singular, and
a waypoint tube whose shape changes a lot between close knots has such poles near the
real axis. So a step is first split at the tube's breakpoints (knots, where the
integrand is not smooth), then every piece is halved until the rule on the piece and
the rule on its two halves agree to ``rtol`` of the larger of the piece's integral and
FLOOR times the largest first-level piece's — exact to rounding everywhere. The floor
matters where an integrand is nothing but rounding noise relative to itself (a sum with
cancellation, e.g. the cohesion Σκ|x_i − x_j|² of members 1e-8 apart): a purely relative
test never accepts it, and halving every piece to ``max_depth`` levels would take 2³⁰ of
them; its pieces change no sum of these integrals beyond rounding.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

DEFAULT_ORDER = 6
"""Gauss–Legendre points per piece."""

DEFAULT_RTOL = 1e-12
"""Accept a piece when whole-piece and two-halves rules agree to this, relatively.

Not smaller: a node's position is rounded to ε·|t|, which for a steep integrand on a
short piece far from t = 0 limits any rule to about ε·|t|·|f'/f| ~ 1e-13."""

FLOOR = 1e-3
"""Pieces are judged relative to at least FLOOR × the largest first-level piece's integral."""

MAX_PIECES = 100_000
"""More pieces than this (and than 64 per first-level piece) left unsettled: give up."""

Integrand = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""f(t, step, s) → values with first axis over the points: plan time t, the step each
point lies in, and s = t − t_step."""


def _rule(a: np.ndarray, b: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (P, order) and weights (P, order) of the Gauss–Legendre rule on [a, b]."""
    xi, wi = np.polynomial.legendre.leggauss(order)
    half = 0.5 * (b - a)
    return (0.5 * (a + b))[:, None] + half[:, None] * xi, half[:, None] * wi


def integrate_steps(f: Integrand, grid: np.ndarray, breakpoints: np.ndarray = np.empty(0),
                    order: int = DEFAULT_ORDER, rtol: float = DEFAULT_RTOL,
                    max_depth: int = 30) -> np.ndarray:
    """
    ∫_{t_k}^{t_k+1} f dt for every step k of ``grid``; shape (steps, *value shape).

    Parameters
    ----------
    f : Integrand
        ``f(t, step, s)`` with t (P,) plan times, step (P,) int the step each point lies
        in and s = t − t_step (P,) [plan time]; returns values (P, *value shape).
    grid : array_like
        The control grid t_0 < … < t_steps, shape (steps + 1,) [plan time].
    breakpoints : array_like, optional
        Times where f is not smooth (the tube's knots), shape (B,) [plan time]; those
        outside (t_0, t_steps) are ignored. Every step is first split at them.
    order : int, optional
        Gauss–Legendre points per piece.
    rtol : float, optional
        A piece is accepted when its whole-piece and two-halves rules agree to ``rtol``
        of the larger of its integral and FLOOR × the largest first-level piece's.
    max_depth : int, optional
        Most halvings of a piece.

    Returns
    -------
    numpy.ndarray
        The integral over each step, shape (steps, *value shape), the units of f × plan
        time.

    Raises
    ------
    ArithmeticError
        Pieces left unsettled after ``max_depth`` halvings, or more of them than
        max(MAX_PIECES, 64 × first-level pieces) (not a package error).

    """
    grid = np.asarray(grid, dtype=float)
    inner = np.asarray(breakpoints, dtype=float)
    inner = inner[(inner > grid[0]) & (inner < grid[-1])]
    edges = np.union1d(grid, inner)
    a, b = edges[:-1], edges[1:]
    budget = max(MAX_PIECES, 64 * len(a))
    step = np.searchsorted(grid, a, side='right') - 1
    out = None
    floor = None
    for _ in range(max_depth):
        mid = 0.5 * (a + b)
        nodes, weights = _rule(np.concatenate([a, a, mid]), np.concatenate([b, mid, b]), order)
        pieces = len(a)
        owner = np.tile(step, 3)
        values = f(nodes.ravel(), np.repeat(owner, order), (nodes - grid[owner][:, None]).ravel())
        values = values.reshape((3 * pieces, order) + values.shape[1:])
        sums = np.einsum('po,po...->p...', weights, values)
        whole, halves = sums[:pieces], sums[pieces:2 * pieces] + sums[2 * pieces:]
        if out is None:
            out = np.zeros((len(grid) - 1,) + whole.shape[1:])
        flat_err = np.abs(whole - halves).reshape(pieces, -1).max(axis=1)
        flat_size = np.abs(halves).reshape(pieces, -1).max(axis=1)
        if floor is None:
            floor = FLOOR * float(flat_size.max(initial=0.0))
        done = flat_err <= rtol * np.maximum(flat_size, floor)
        np.add.at(out, step[done], halves[done])
        if done.all():
            return out
        a, b, step = a[~done], b[~done], step[~done]
        if 2 * len(a) > budget:     # never settling: say so instead of halving on
            break
        a, b, step = (np.concatenate([a, 0.5 * (a + b)]), np.concatenate([0.5 * (a + b), b]),
                      np.concatenate([step, step]))
    raise ArithmeticError(f'quadrature did not converge on {len(a)} pieces '
                          f'(first at t = {a[0]:.6g})')
