"""
Distances between the tube and the paper's Case 2 obstacles (numpy only).

* :func:`obstacle_separation` — the signed separation of the tube's ellipsoids from one
  obstacle: a sphere's centre by the exact point-to-ellipsoid distance less its radius, an
  ellipsoid by the separation of two ellipsoids (:mod:`team_control.numerics.geometry.ellipsoids`).
* :func:`tube_clearance` — the clearance margin of a tube from each obstacle at given
  times: separation minus the obstacle's ``clearance``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from team_control.numerics.geometry.ellipsoids import (ellipsoid_separation,
                                                       point_ellipsoid_distance)
from team_control.scenario import Obstacle

if TYPE_CHECKING:
    from team_control.numerics.tube.ellipsoid import Tube


def obstacle_separation(obstacle: Obstacle, q: np.ndarray, Q: np.ndarray, t: np.ndarray,
                        t0: float) -> np.ndarray:
    """
    Signed separation of the tube's ellipsoids E(q(t), Q(t)) from ``obstacle`` at times t.

    A sphere: the signed point-to-ellipsoid distance of its centre minus its radius.

    Parameters
    ----------
    obstacle : Obstacle
        A sphere (disc in 2-D) or an ellipsoid, its centre moving as
        center + velocity·(t − t0) [plan units].
    q : numpy.ndarray
        The tube's centres at ``t``, shape (T, n) [plan units].
    Q : numpy.ndarray
        The tube's shapes at ``t``, shape (T, n, n) [plan units²].
    t : numpy.ndarray
        The times, shape (T,) [plan time].
    t0 : float
        The plan time of the obstacle's ``center`` [plan time].

    Returns
    -------
    numpy.ndarray
        The signed separation, shape (T,) [plan units]: the distance between the ellipsoid
        and the obstacle when apart, negative when they overlap.

    """
    c = obstacle.center_at(t, t0)
    if obstacle.kind == 'sphere':
        assert obstacle.radius is not None  # a sphere always has one (scenario validation)
        separation: np.ndarray = point_ellipsoid_distance(c, q, Q) - float(obstacle.radius)
        return separation
    return ellipsoid_separation(q, Q, c, obstacle.matrix)


def tube_clearance(tube: Tube, obstacles: tuple[Obstacle, ...], t: np.ndarray,
                   t0: float) -> np.ndarray:
    """
    Clearance margins separation − clearance, shape (len(obstacles), T), of ``tube`` at t.

    Parameters
    ----------
    tube : Tube
        q(t), Q(t) [plan units].
    obstacles : tuple of Obstacle
        The obstacles (possibly none).
    t : array_like
        The times, a scalar or shape (T,) [plan time].
    t0 : float
        The plan time of the obstacles' ``center`` [plan time].

    Returns
    -------
    numpy.ndarray
        :func:`obstacle_separation` − ``clearance`` per obstacle, shape
        (len(obstacles), T) [plan units]; ≥ 0 where the tube keeps its clearance.

    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    q, Q = tube.evaluate(t)
    return np.array([obstacle_separation(o, q, Q, t, t0) - o.clearance for o in obstacles]
                    ).reshape(len(obstacles), len(t))
