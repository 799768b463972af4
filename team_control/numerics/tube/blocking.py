r"""
Proofs that no constrained tube gets past the obstacles (checked before IPOPT).

Every tube of mode constrained has Q(t) ⪰ εI, so it contains the ball B(q(t), √ε), and
keeps ``clearance`` δ_i from each obstacle O_i: its centre stays out of O_i(t) ⊕ B(r_i),
r_i = δ_i + √ε, at every t. With A = 0 the centre moves at q' = C v, so
|q'| ≤ ‖C‖₂ μ (eq 5) and it travels at most D = ‖C‖₂ μ (θ − t0). It must end within σ of
m_f (eq 15). Hence every centre path lies in the *reach set*

    R = {x : |x − q0| + |x − m_f| ≤ D + σ}

(an ellipse or ellipsoid with foci q0 and m_f). Two checks, each a proof when it fires:

* **too far**: |m_f − q0| − σ > D: the target set cannot be reached at all (bound μ);
* **walled off**: the free set R \\ ∪ (O_i ⊕ B(r_i)) (static obstacles) has no connected
  component that holds q0 and meets B(m_f, σ). Decided on a grid (scipy.ndimage): a cell
  counts as blocked only when it lies wholly inside some O_i ⊕ B(r_i) (its centre at
  signed distance ≤ r_i − its half-diagonal from O_i, the exact point-to-ellipsoid
  distance of obstacles.py), and as outside R only when it lies wholly outside R; any
  continuous path crosses a chain of cells that touch at faces, edges or corners
  (8- / 26-connectivity), none of them blocked. So if the cells reachable from q0's cell
  miss every cell that meets B(m_f, σ), no path exists: the verdict can only be too
  lenient (a gap narrower than the needed width by less than ~2 cells is not caught).

The message names the obstacles that close the way (those whose blocked cells border
the cells reachable from q0), the widest gap between two of them and what the tube
needs (2 r), or the distance the centre can travel.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy import ndimage

from team_control.scenario import Obstacle

MAX_CELLS = {2: 250_000, 3: 1_000_000}
"""Grid size of the walled-off check (its resolution follows)."""


@dataclass(frozen=True)
class Blocked:
    """Why no tube exists: ``field`` (the culprit) and the one-line ``reason``."""

    field: str
    reason: str


def _norm2(C: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(C, dtype=float), 2))


def travel(mu: float | None, A: np.ndarray, C: np.ndarray, span: float) -> float | None:
    """
    Longest distance the centre can travel, ‖C‖₂ μ (θ − t0); None when unbounded or A ≠ 0.

    Parameters
    ----------
    mu : float or None
        μ of eq 5, ⟨v, v⟩ ≤ μ² [plan units per plan time]; None: no bound.
    A : ndarray, shape (n, n)
        The centre's drift matrix (q' = A q + C v).
    C : ndarray, shape (n, k)
        The centre's control matrix.
    span : float
        θ − t0 [plan time].

    Returns
    -------
    float or None
        D = ‖C‖₂ μ (θ − t0) [plan units].

    """
    if mu is None or np.any(A):
        return None
    return _norm2(C) * float(mu) * span


def too_far(q0: np.ndarray, m_f: np.ndarray, sigma: float, reach: float) -> Blocked | None:
    """
    Return why the target set is out of reach at all (module docstring), or None.

    Parameters
    ----------
    q0 : ndarray, shape (n,)
        The centre at t0 [plan units].
    m_f : ndarray, shape (n,)
        The target set's centre (eq 15) [plan units].
    sigma : float
        σ, the target set's radius [plan units].
    reach : float
        D, the longest centre travel (:func:`travel`) [plan units].

    Returns
    -------
    Blocked or None
        Field ``ellipsoid.bounds.mu`` and the distances, when |m_f − q0| − σ > D.

    """
    need = float(np.linalg.norm(m_f - q0)) - sigma
    if need > reach:
        return Blocked('ellipsoid.bounds.mu',
                       f'the centre must travel at least |target_center - center| - sigma = '
                       f'{need:.4g}, but with <v,v> <= mu^2 (eq 5) it travels at most '
                       f'|C| mu (theta - t0) = {reach:.4g}')
    return None


def _signed_distance(o: Obstacle, x: np.ndarray) -> np.ndarray:
    from team_control.numerics.geometry.ellipsoids import point_ellipsoid_distance

    if o.kind == 'sphere':
        assert o.radius is not None   # a sphere always has one (scenario validation)
        result: np.ndarray = np.linalg.norm(x - o.center[None], axis=1) - float(o.radius)
        return result
    return point_ellipsoid_distance(x, o.center[None], o.matrix)


def _within(o: Obstacle, x: np.ndarray, rho: float) -> np.ndarray:
    """
    Return which points x lie in O ⊕ B(ρ), by the exact signed distance ≤ ρ.

    For an ellipsoid E(c, S) (semi-axes a_min … a_max) the distance is computed only
    between two level sets: λE ⊂ E ⊕ B(ρ) for λ = 1 + ρ/a_max (a point λy, y ∈ E, is
    within (λ − 1)|y| ≤ ρ of y), and E ⊕ B(ρ) ⊂ (1 + ρ/a_min)E.
    """
    if o.kind == 'sphere' or rho <= 0:
        return _signed_distance(o, x) <= rho
    e = np.linalg.eigvalsh(o.matrix)
    d = x - o.center[None]
    level = np.einsum('ki,ij,kj->k', d, np.linalg.inv(o.matrix), d)
    out: np.ndarray = level <= (1 + rho / math.sqrt(e[-1])) ** 2
    unsure = ~out & (level <= (1 + rho / math.sqrt(e[0])) ** 2)
    if np.any(unsure):
        out[unsure] = _signed_distance(o, x[unsure]) <= rho
    return out


def walled_off(q0: np.ndarray, m_f: np.ndarray, sigma: float, reach: float,
               obstacles: tuple[Obstacle, ...], radius: float) -> Blocked | None:
    """
    Return why the static obstacles (grown by clearance + ``radius``) wall q0 off, or None.

    ``radius`` is √ε; see the module docstring for the grid argument.

    Parameters
    ----------
    q0 : ndarray, shape (n,)
        The centre at t0 [plan units]; n = 2 or 3.
    m_f : ndarray, shape (n,)
        The target set's centre (eq 15) [plan units].
    sigma : float
        σ, the target set's radius [plan units].
    reach : float
        D, the longest centre travel (:func:`travel`) [plan units].
    obstacles : tuple of Obstacle
        The scenario's obstacles; only those with zero velocity are used.
    radius : float
        √ε, the radius of the ball every tube contains [plan units].

    Returns
    -------
    Blocked or None
        The obstacle(s) that close every way (field ``obstacles[k] (name)``, or a list),
        with the widest gap and the width needed; None when a way may exist, when R is
        empty (D ≤ |m_f − q0|, see :func:`too_far`), or when q0's cell is blocked.

    """
    static = [(k, o) for k, o in enumerate(obstacles) if not np.any(o.velocity)]
    if not static:
        return None
    n = len(q0)
    D = reach + sigma
    focal = float(np.linalg.norm(m_f - q0))
    if D <= focal:
        return None
    mid = 0.5 * (q0 + m_f)
    major = 0.5 * D                                           # semi-axes of R
    minor = math.sqrt(max(major ** 2 - (0.5 * focal) ** 2, 0.0))
    e = (m_f - q0) / focal if focal > 0 else np.eye(n)[0]
    half = np.sqrt(major ** 2 * e ** 2 + minor ** 2 * (1 - e ** 2))   # R's bounding box
    lo, hi = mid - half, mid + half
    cells = MAX_CELLS[n]
    size = float(np.prod(hi - lo)) ** (1 / n) / cells ** (1 / n)
    shape = np.maximum(np.ceil((hi - lo) / size).astype(int), 1)
    axes = [lo[k] + (np.arange(shape[k]) + 0.5) * size for k in range(n)]
    X = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, n)
    half_diag = 0.5 * size * math.sqrt(n)
    # cell wholly outside R: its centre's focal sum exceeds D + 2·half-diagonal
    focal_sum = np.linalg.norm(X - q0, axis=1) + np.linalg.norm(X - m_f, axis=1)
    outside = focal_sum > D + 2 * half_diag
    blocked_by = np.full(len(X), -1)
    for k, o in static:
        r = o.clearance + radius
        near = ~outside & (blocked_by < 0)
        extent = math.sqrt(float(np.linalg.eigvalsh(o.matrix)[-1])) + r
        near &= np.all(np.abs(X - o.center[None]) <= extent + half_diag, axis=1)
        idx = np.nonzero(near)[0]
        if idx.size:
            blocked_by[idx[_within(o, X[idx], r - half_diag)]] = k
    free = (~outside & (blocked_by < 0)).reshape(tuple(shape))
    start = tuple(np.clip(((q0 - lo) / size).astype(int), 0, shape - 1))
    if not free[start]:
        return None    # q0's cell is blocked: the pre-checks of E(t0) say more
    labels, _ = ndimage.label(free, structure=np.ones((3,) * n, dtype=int))
    mine = labels == labels[start]
    target = (np.linalg.norm(X - m_f[None], axis=1) <= sigma + half_diag).reshape(tuple(shape))
    if np.any(mine & target):
        return None
    ring = ndimage.binary_dilation(mine, structure=np.ones((3,) * n, dtype=bool)) & ~mine
    owners = sorted({int(b) for b in blocked_by.reshape(tuple(shape))[ring] if b >= 0})
    if not owners:
        return None
    names = [obstacles[k].name for k in owners]
    need = [2 * (obstacles[k].clearance + radius) for k in owners]
    if len(owners) == 1:
        o = obstacles[owners[0]]
        return Blocked(f'obstacles[{owners[0]}] ({o.name})',
                       f'blocks every way from the start to the target set (static, at every '
                       f"t): around it grown by clearance {o.clearance:g} + the tube's smallest "
                       f'semi-axis {radius:.4g}, no path of length <= |C| mu (theta - t0) = '
                       f'{reach:.4g} (eq 5) exists')
    from team_control.numerics.geometry.ellipsoids import ellipsoid_separation

    best: tuple[float, int, int] | None = None
    for a in range(len(owners)):
        for b in range(a + 1, len(owners)):
            oa, ob = obstacles[owners[a]], obstacles[owners[b]]
            gap = float(ellipsoid_separation(oa.center[None], oa.matrix[None],
                                             ob.center[None], ob.matrix[None])[0])
            narrow = gap <= oa.clearance + ob.clearance + 2 * radius
            if narrow and (best is None or gap > best[0]):
                best = (gap, a, b)
    field = 'obstacles ' + ', '.join(f'[{k}] ({nm})' for k, nm in zip(owners, names))
    if best is None:
        return Blocked(field, f'close every way from the start to the target set (static, at '
                       f'every t) for a tube of smallest semi-axis {radius:.4g}')
    gap, a, b = best
    oa, ob = obstacles[owners[a]], obstacles[owners[b]]
    width = oa.clearance + ob.clearance + 2 * radius
    del need
    return Blocked(field, f'close every way (static, at every t): the widest gap, between '
                   f'{oa.name} and {ob.name}, is {gap:.4g} wide, but the tube needs clearance '
                   f'{oa.clearance:g} + {ob.clearance:g} + 2 x its smallest semi-axis '
                   f'{radius:.4g} = {width:.4g}')
