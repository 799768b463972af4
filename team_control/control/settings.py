"""
A controller's settings (its node's parameters, checked) and its fixed constants.

The node reads them from its ROS parameters (ros/parameters.py, the table of
contract/node_parameters.py); the core (control/core.py) only reads them.
"""

from __future__ import annotations

from dataclasses import dataclass

from team_control.contract.names import WORLD_FRAME
from team_control.contract.node_parameters import DEFAULT_COMMAND_TIMEOUT

TICKS_PER_PERIOD = 4
"""Realtime: the controller's timer runs this many times per control period."""

EARLY_POSES = 64
"""Poses kept from before the flight start message, replayed when it comes (poses and the
start travel on different topics, so the first poses may overtake it)."""

OWN_HISTORY = 64
"""Own commands kept (effect instant, command) for the lead point's prediction (§6)."""

STALL_WARN_STEPS = 10
"""/diagnostics WARNs while this member has stalled (numerics/evaluation/stall.py) this many
control periods in a row: it stands still far from its target (a jam)."""

NOT_BAD = ('before_plan', 'before_tube', 'before_start', 'other_plan_start')
"""Dropped poses that are no fault of the sender: they came before the plan was complete."""


@dataclass(frozen=True)
class ControllerSettings:
    """One member's controller settings (the ``uav_controller`` parameters; seconds)."""

    member: str
    lockstep: bool = False
    pose_source: str = 'members'
    pose_qos: str = 'sensor_data'
    frame: str = WORLD_FRAME
    lost_timeout: float = 0.5
    hover_before_start: bool = False
    pose_age_bound: float = 0.0
    command_timeout: float = DEFAULT_COMMAND_TIMEOUT
    publish_nominal: bool = False
