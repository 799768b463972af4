"""
The plan a controller holds, and what goes with it: taken whole, dropped whole.

A new plan (another plan id) replaces the gains, the roster, the grid, the step clock and
the pose books together, so nothing of one plan is ever used with another.
"""

from __future__ import annotations

from dataclasses import dataclass

from team_control.contract.plan_messages import GainsMessage
from team_control.contract.units import Units
from team_control.control.pose_book import PoseBook
from team_control.control.step_clock import StepClock
from team_control.numerics.evaluation.stall import StallWatch


@dataclass
class HeldPlan:
    """One plan's gains, units, step clock and pose books (positions and velocities)."""

    plan: GainsMessage
    units: Units
    clock: StepClock
    book: PoseBook
    velocity_book: PoseBook
    stall: StallWatch | None
    """This member's stall (numerics/evaluation/stall.py) on its own positions, as they come."""

    @classmethod
    def of(cls, plan: GainsMessage) -> HeldPlan:
        """Return ``plan`` with a fresh clock and empty books."""
        n = plan.gains.n
        info = plan.info
        units = Units.of(info, n)
        stall = (None if plan.target is None or info.gamma is None or info.max_speeds is None
                 else StallWatch(plan.target, info.max_speeds[plan.gains.index], info.gamma))
        return cls(plan, units, StepClock(units), PoseBook(info.members, n),
                   PoseBook(info.members, n), stall)

    @property
    def index(self) -> int:
        """Return this member's index i in the roster."""
        return int(self.plan.gains.index)

    @property
    def plan_id(self) -> str:
        """Return the plan's id."""
        return self.plan.info.plan_id

    def restart(self) -> None:
        """Empty the books and restart the clock (a moved start: the steps begin again)."""
        roster, n = self.book.roster, self.units.n
        self.clock.restart()
        self.book = PoseBook(roster, n)
        self.velocity_book = PoseBook(roster, n)
