"""Gauss–Legendre quadrature on every control step, split at the tube's breakpoints.

The exact sampled-data problem needs integrals over each step [t_k, t_k+1] of smooth
functions of the tube (math-notes.md, "Sampled-data"). A ``p``-point Gauss–Legendre
rule is exact for polynomials of degree 2p − 1 and converges geometrically for
analytic integrands, so on each smooth piece it is exact to rounding; a step that
contains a tube breakpoint (a waypoint knot) is integrated piece by piece.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_ORDER = 6
"""Gauss–Legendre points per smooth piece of a step."""


@dataclass(frozen=True)
class StepNodes:
    """Quadrature nodes of every step, flattened.

    Node ``j`` lies in step ``step[j]`` at plan time ``t[j]``, a distance
    ``s[j] = t[j] − t_step`` after the start of its step, with weight ``w[j]``:
    ∫_{t_k}^{t_k+1} f(t) dt ≈ Σ_{j: step[j] = k} w[j] f(t[j]).
    """

    t: np.ndarray
    s: np.ndarray
    w: np.ndarray
    step: np.ndarray
    steps: int

    def integrate(self, values: np.ndarray) -> np.ndarray:
        """Per-step integrals of ``values`` (first axis = nodes); shape (steps, ...)."""
        out = np.zeros((self.steps,) + values.shape[1:])
        np.add.at(out, self.step, self.w.reshape((-1,) + (1,) * (values.ndim - 1)) * values)
        return out


def step_nodes(grid: np.ndarray, breakpoints: np.ndarray = np.empty(0),
               order: int = DEFAULT_ORDER) -> StepNodes:
    """Gauss–Legendre nodes on each step of ``grid``, splitting steps at ``breakpoints``."""
    grid = np.asarray(grid, dtype=float)
    inner = np.asarray(breakpoints, dtype=float)
    inner = inner[(inner > grid[0]) & (inner < grid[-1])]
    edges = np.union1d(grid, inner)
    a, b = edges[:-1], edges[1:]
    piece_step = np.searchsorted(grid, a, side='right') - 1
    xi, wi = np.polynomial.legendre.leggauss(order)
    half = 0.5 * (b - a)
    t = (0.5 * (a + b))[:, None] + half[:, None] * xi[None, :]
    w = half[:, None] * wi[None, :]
    step = np.repeat(piece_step, order)
    t = t.ravel()
    return StepNodes(t=t, s=t - grid[step], w=w.ravel(), step=step, steps=len(grid) - 1)
