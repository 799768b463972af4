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
    """
    c = obstacle.center_at(t, t0)
    if obstacle.kind == 'sphere':
        assert obstacle.radius is not None  # a sphere always has one (scenario validation)
        separation: np.ndarray = point_ellipsoid_distance(c, q, Q) - float(obstacle.radius)
        return separation
    return ellipsoid_separation(q, Q, c, obstacle.matrix)


def tube_clearance(tube: Tube, obstacles: tuple[Obstacle, ...], t: np.ndarray,
                   t0: float) -> np.ndarray:
    """Clearance margins separation − clearance, shape (len(obstacles), T), of ``tube`` at t."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    q, Q = tube.evaluate(t)
    return np.array([obstacle_separation(o, q, Q, t, t0) - o.clearance for o in obstacles]
                    ).reshape(len(obstacles), len(t))
