"""What the safety layer reads of a plan: its scenario, its tube and its gains' grid."""

from __future__ import annotations

from typing import Protocol

from team_control.numerics.lq.gains import Gains
from team_control.numerics.tube.ellipsoid import Tube
from team_control.scenario import Scenario


class Planned(Protocol):
    """A plan as the filters and the team-fit checks see it (``numerics.plan.Plan`` is one)."""

    @property
    def scenario(self) -> Scenario:
        """Return the scenario planned."""

    @property
    def tube(self) -> Tube:
        """Return the tube E(q(t), Q(t)) [plan units]."""

    @property
    def gains(self) -> Gains:
        """Return the team's gains; ``gains.t`` (steps + 1,) is the control grid [plan time]."""
