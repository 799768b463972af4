"""
The tube a scenario describes: waypoints, the optimal tube or the constrained tube.

The one entry point of the tube sub-package: :func:`build_tube` dispatches on the
``ellipsoid`` section's mode. The optimal tube (scipy) and the constrained tube (CasADi) are
imported when first built, so that the per-step nodes, which rebuild a waypoint tube, start
without either.
"""

from __future__ import annotations

from team_control.numerics.tube.ellipsoid import Tube, WaypointTube
from team_control.scenario import (ConstrainedTubeSpec, Horizon, OptimalTubeSpec, TubeSpec,
                                   WaypointTubeSpec)


def build_tube(spec: TubeSpec, horizon: Horizon) -> Tube:
    """
    Build the tube E(q(t), Q(t)) a scenario's ``ellipsoid`` section describes, on [t0, θ].

    Parameters
    ----------
    spec : TubeSpec
        The ``ellipsoid`` section: waypoints, the tube LQ (``mode: optimal``, paper eqs 2–7,
        15–16) or the constrained tube (``mode: constrained``).
    horizon : Horizon
        t0, θ and the control grid.

    Returns
    -------
    Tube
        ``evaluate(t)`` gives q (T, n) and Q (T, n, n) [plan units] at times t (T,).

    Raises
    ------
    IllPosedError
        The tube's own LQ problem (``mode: optimal``) has no solution on the horizon.
    TubeInfeasible, TubeBlocked
        IPOPT finds no constrained tube, or none exists (``mode: constrained``; both are
        :class:`~team_control.errors.NoSolution`).
    ScenarioConflict
        The constraints of mode constrained cannot be met from the start.

    """
    if isinstance(spec, WaypointTubeSpec):
        return WaypointTube(spec.knots, horizon.t0, horizon.theta)
    if isinstance(spec, OptimalTubeSpec):
        from team_control.numerics.tube.optimal import OptimalTube

        return OptimalTube(spec, horizon.t0, horizon.theta)
    if isinstance(spec, ConstrainedTubeSpec):
        from team_control.numerics.tube.constrained import constrained_tube

        return constrained_tube(spec, horizon)
    raise TypeError(f'unknown tube spec {type(spec).__name__}')
