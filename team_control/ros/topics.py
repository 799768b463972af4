"""
The one registry of topic names and QoS profiles (docs/interface.md §4), used by every node.

| topic                     | type                            | QoS                               |
|---------------------------|---------------------------------|-----------------------------------|
| /team/tube                | std_msgs/Float64MultiArray      | LATCHED                           |
| /<member>/gains           | std_msgs/Float64MultiArray      | LATCHED                           |
| /<member>/pose            | geometry_msgs/PoseStamped       | STATE; subscribed SENSOR_DATA     |
| /<member>/velocity        | geometry_msgs/TwistStamped      | STATE; subscribed SENSOR_DATA     |
| /<member>/cmd_vel         | geometry_msgs/TwistStamped      | STATE                             |
| /<member>/cmd_vel_nominal | geometry_msgs/TwistStamped      | STATE (steps the filter changed)  |
| /team/poses               | geometry_msgs/PoseArray         | STATE (simulator; all members)    |
| /clock                    | rosgraph_msgs/Clock             | CLOCK                             |
| /team/markers             | visualization_msgs/MarkerArray  | MARKERS                           |
| /diagnostics              | diagnostic_msgs/DiagnosticArray | DIAGNOSTICS                       |
| /team/flight_start        | std_msgs/Header                 | LATCHED                           |
| /team/stopped             | std_msgs/Header                 | LATCHED                           |
| /team/flight_status       | diagnostic_msgs/DiagnosticStatus| LATCHED (contract/flight_status)  |
| /team/start, /team/stop   | std_srvs/srv/Trigger (services) | services of the planner           |

Subscribers of /<member>/pose take it best effort by default (SENSOR_DATA: what UAV
drivers and mocap publish; a best-effort subscription also matches a reliable
publisher), or reliable (``pose_qos: reliable``: the package's own simulator, whose
lockstep must not lose a pose). Commands are published reliable, which both reliable
and best-effort subscribers (MAVROS setpoint plugins) match.

The layouts of the two Float64MultiArray plan messages are in
:mod:`team_control.ros.plan_codec`.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from team_control.contract.names import (CLOCK, cmd_topic, DIAGNOSTICS, FLIGHT_START,
                                         FLIGHT_STATUS, gains_topic, MARKERS, nominal_topic,
                                         pose_topic, START_SERVICE, STOP_SERVICE, STOPPED,
                                         TEAM_POSES, TUBE, velocity_topic, WORLD_FRAME)

__all__ = [
    # the names (contract/names.py) are part of the registry
    'CLOCK', 'cmd_topic', 'DIAGNOSTICS', 'FLIGHT_START', 'FLIGHT_STATUS', 'gains_topic',
    'MARKERS', 'nominal_topic', 'pose_topic', 'START_SERVICE', 'STOP_SERVICE', 'STOPPED',
    'TEAM_POSES', 'TUBE', 'velocity_topic', 'WORLD_FRAME',
    # the QoS profiles
    'CLOCK_QOS', 'DIAGNOSTICS_QOS', 'LATCHED', 'MARKERS_QOS', 'pose_qos', 'SENSOR_DATA',
    'STATE']


def _reliable(depth: int, durability: DurabilityPolicy) -> QoSProfile:
    """Return a reliable keep-last profile of ``depth`` with ``durability``."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


LATCHED = _reliable(1, DurabilityPolicy.TRANSIENT_LOCAL)
"""Plan and gains: a late subscriber still gets the last message (reliable, transient local, 1)."""

STATE = _reliable(100, DurabilityPolicy.VOLATILE)
"""Poses and commands: reliable, and deep enough (100 steps) that a reader that falls
behind for a moment (the recorder under load) loses nothing."""

CLOCK_QOS = _reliable(10, DurabilityPolicy.VOLATILE)
"""/clock from the simulator (rclpy's own best-effort /clock subscription accepts it)."""

MARKERS_QOS = _reliable(1, DurabilityPolicy.TRANSIENT_LOCAL)
"""Markers: latched so that RViz/Foxglove opened mid-flight draws the tube at once."""

DIAGNOSTICS_QOS = _reliable(10, DurabilityPolicy.VOLATILE)
"""/diagnostics, as diagnostic_updater publishes it."""

SENSOR_DATA = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
"""Poses as drivers publish them (rclpy's qos_profile_sensor_data): best effort, depth 10."""


def pose_qos(kind: str) -> QoSProfile:
    """Return the /<member>/pose subscription profile of ``kind`` ('sensor_data', 'reliable')."""
    return SENSOR_DATA if kind == 'sensor_data' else STATE
