"""
Topic names and the frame of the team_control graph (docs/interface.md §4), without rclpy.

Part of the registry :mod:`team_control.ros.topics` (which adds the QoS profiles and
re-exports these); the bag reader uses them without importing rclpy.
"""

import re

TUBE = '/team/tube'
TEAM_POSES = '/team/poses'
MARKERS = '/team/markers'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
FLIGHT_START = '/team/flight_start'
"""std_msgs/Header, latched: stamp = the flight's start in ROS time, frame_id = plan id."""
FLIGHT_STATUS = '/team/flight_status'
"""diagnostic_msgs/DiagnosticStatus, latched: the simulator's state (contract/flight_status.py)."""
STOPPED = '/team/stopped'
"""std_msgs/Header, latched: stamp = when /team/stop was called, frame_id = plan id."""
START_SERVICE = '/team/start'
"""std_srvs/srv/Trigger (planner): fix the flight's start at now + ``start_lead``."""
STOP_SERVICE = '/team/stop'
"""std_srvs/srv/Trigger (planner): every controller commands zero velocity, for good."""
WORLD_FRAME = 'world'
"""The frame of every pose, command and marker."""
LINK_NODE = 'fly'
"""The name of ``team-control fly``'s own node (team_control/flight/link.py)."""

MODES = ('lockstep', 'realtime')
"""Simulator modes."""

RECORDED_MODES = (*MODES, 'external')
"""Modes a bag records: the simulator's, or ``external`` (real UAVs, no simulator)."""

POSE_SOURCES = ('members', 'team')
"""Where poses come from: every /<member>/pose, or /team/poses."""

MEMBER_NAME = re.compile(r'[a-z][a-z0-9_]*')
"""A member's name: a ROS name (it is the namespace of its topics)."""


RESERVED_MEMBER_NAMES = ('team',)
"""Names a member may not have (/team/... are the team's topics)."""


def is_member_name(name: object) -> bool:
    """Return whether ``name`` can name a member (as the scenario loader checks it)."""
    return (isinstance(name, str) and MEMBER_NAME.fullmatch(name) is not None
            and '__' not in name and not name.endswith('_')
            and name not in RESERVED_MEMBER_NAMES)


POSE_QOS = ('sensor_data', 'reliable')
"""How /<member>/pose is subscribed: best effort (as drivers publish), or reliable."""


def gains_topic(member: str) -> str:
    """/<member>/gains: that member's rows of the feedback gains (latched)."""
    return f'/{member}/gains'


def pose_topic(member: str) -> str:
    """/<member>/pose: geometry_msgs/PoseStamped in frame ``world``, metres."""
    return f'/{member}/pose'


def velocity_topic(member: str) -> str:
    """
    /<member>/velocity: geometry_msgs/TwistStamped, the vehicle's velocity [m/s; world].

    Stamped with the same measurement time as its pose (a driver's twist, or the
    simulator's). Read by the controllers only when some vehicle lags (a ``vehicle`` block):
    the lead point p = x + τ v needs it (docs/safety.md §6).
    """
    return f'/{member}/velocity'


def cmd_topic(member: str) -> str:
    """/<member>/cmd_vel: geometry_msgs/TwistStamped, m/s, in frame ``world``."""
    return f'/{member}/cmd_vel'


def nominal_topic(member: str) -> str:
    """
    /<member>/cmd_vel_nominal: the LQ command, on the steps where the safety filter changed it.

    geometry_msgs/TwistStamped, same stamp (the step) and units as /<member>/cmd_vel; sparse:
    a step without a message is a step on which the applied command was the LQ command.
    """
    return f'/{member}/cmd_vel_nominal'
