"""
A plan as a controller holds it: the decoded /team/tube and /<member>/gains.

What :mod:`team_control.ros.plan_codec` decodes the two messages into (its module
docstring gives their layouts); plain data, so the controller's core
(:mod:`team_control.control`) holds a plan without rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from team_control.contract.plan_info import PlanInfo
from team_control.errors import PlanMessageError
from team_control.numerics.lq.gains import MemberGains

if TYPE_CHECKING:
    from team_control.numerics.lq.structured import AxisMember, ModalMember, UniformMember
    from team_control.numerics.safety.filter import TubeSteps

SAMPLES = 'sample:grid,mid,knot'
"""dims[1] label of /team/tube: grid times and step midpoints interleaved (2N + 1 rows),
then the knots inside steps (K rows)."""
MID_ONLY = 'sample:grid,mid'
"""dims[1] label of a /team/tube without its knot rows (2N + 1 rows; no longer sent)."""
GRID_ONLY = 'sample'
"""dims[1] label of a /team/tube with the grid times only (N + 1 rows; no longer sent)."""


@dataclass(frozen=True)
class TubeMessage:
    """
    A decoded /team/tube: plan info, the grid samples, the step midpoints and the knots.

    ``t`` (N+1,), ``q`` (N+1, n), ``Q`` (N+1, n, n) at the grid times; ``t_mid`` (N,),
    ``q_mid`` (N, n), ``Q_mid`` (N, n, n) at the step midpoints (None in a grid-only
    message); ``t_knot`` (K,), ``q_knot`` (K, n), ``Q_knot`` (K, n, n) at the tube's knots
    inside steps (None in a message of an older layout, which does not say).
    """

    info: PlanInfo
    t: np.ndarray
    q: np.ndarray
    Q: np.ndarray
    t_mid: np.ndarray | None = None
    q_mid: np.ndarray | None = None
    Q_mid: np.ndarray | None = None
    t_knot: np.ndarray | None = None
    q_knot: np.ndarray | None = None
    Q_knot: np.ndarray | None = None

    def filter_steps(self) -> TubeSteps:
        """
        Return the safety filter's samples of every step (midpoint, end, knots inside).

        Exactly what :func:`~team_control.numerics.safety.filter.tube_steps` gives for the
        plan (``simulate``), from the same floats by the same functions: step k's TubeStep
        is ``filter_steps().step(k)``. Raises PlanMessageError without midpoints or knot
        rows (an older layout), for a knot row that is not inside a step, or when a Q is
        not positive definite.
        """
        from team_control.numerics.safety.filter import steps_of_samples
        from team_control.numerics.tube.ellipsoid import knots_inside

        if self.q_mid is None or self.t_mid is None or self.Q_mid is None:
            raise PlanMessageError('tube message has no step midpoints (grid-only layout): '
                                   'the safety filter cannot check containment')
        if self.t_knot is None or self.q_knot is None or self.Q_knot is None:
            raise PlanMessageError(f'tube message has no knot rows (layout {MID_ONLY!r}): '
                                   'the safety filter cannot check containment at knots '
                                   'inside a step')
        start = self.t[:-1]
        step, index = knots_inside(start, self.t_mid, self.t[1:], self.t_knot)
        if len(index) != len(self.t_knot) or np.any(index != np.arange(len(index))):
            raise PlanMessageError('tube message has knot rows that are not inside a step '
                                   'in time order')
        try:
            return steps_of_samples(self.q_mid, self.Q_mid, self.q[1:], self.Q[1:], step,
                                    self.t_knot - start[step], self.q_knot, self.Q_knot)
        except np.linalg.LinAlgError:
            raise PlanMessageError('tube message holds a shape Q that is not positive '
                                   'definite') from None


@dataclass(frozen=True)
class GainsMessage:
    """A decoded /<member>/gains: plan info, the member, and its MemberGains."""

    info: PlanInfo
    member: str
    gains: MemberGains | AxisMember | ModalMember | UniformMember
    """A MemberGains (dense rows) or a structured member (AxisMember, ModalMember,
    UniformMember): each has index, n, t, steps and command(step, X)."""
    target: np.ndarray | None = None
    """The member's target m_i (n,) [plan units] (the label's ``target=``; None: not given)."""
