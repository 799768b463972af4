"""Hot-path messages on the wire, (de)serialised with rosbags' CDR instead of rclpy objects.

Poses, team poses, commands and /clock go out and come in once per control step and
member. rclpy turns CDR into Python message objects slowly (a 16-pose PoseArray takes
~0.5 ms to deserialise here); rosbags' generated CDR code does the same in ~0.07 ms and
writes byte-identical CDR. So the simulator and the controllers publish these as
serialised bytes (``Publisher.publish(bytes)``) and subscribe with ``raw=True``; the
topics, types and QoS are unchanged and any ROS 2 node talks to them as usual. The
message objects here are rosbags dataclasses with the same field names as rclpy's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from rosbags.typesys import get_typestore, Stores

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types
Time = _T['builtin_interfaces/msg/Time']
Header = _T['std_msgs/msg/Header']
Point = _T['geometry_msgs/msg/Point']
Quaternion = _T['geometry_msgs/msg/Quaternion']
Pose = _T['geometry_msgs/msg/Pose']
PoseStamped = _T['geometry_msgs/msg/PoseStamped']
PoseArray = _T['geometry_msgs/msg/PoseArray']
Vector3 = _T['geometry_msgs/msg/Vector3']
Twist = _T['geometry_msgs/msg/Twist']
TwistStamped = _T['geometry_msgs/msg/TwistStamped']
Clock = _T['rosgraph_msgs/msg/Clock']

_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_ZERO = Vector3(x=0.0, y=0.0, z=0.0)


def encode(msg: object) -> bytes:
    """Serialise a rosbags message object to CDR bytes (what rclpy would send)."""
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def decode(raw: bytes, msgtype: str) -> object:
    """Deserialise CDR bytes of ``msgtype`` (e.g. 'geometry_msgs/msg/PoseArray')."""
    return TYPESTORE.deserialize_cdr(raw, msgtype)


def stamp(nanoseconds: int) -> Time:
    """builtin_interfaces/Time of integer nanoseconds."""
    return Time(sec=int(nanoseconds // 1_000_000_000), nanosec=int(nanoseconds % 1_000_000_000))


def pose(xyz: Sequence[float]) -> Pose:
    """A Pose at ``xyz`` metres with the identity orientation."""
    return Pose(position=Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                orientation=_IDENTITY)


def pose_stamped(nanoseconds: int, frame: str, xyz: Sequence[float]) -> PoseStamped:
    """A PoseStamped at ``xyz`` metres."""
    return PoseStamped(header=Header(stamp=stamp(nanoseconds), frame_id=frame), pose=pose(xyz))


def pose_array(nanoseconds: int, frame: str, rows: np.ndarray) -> PoseArray:
    """A PoseArray of positions ``rows`` (k, 3) metres."""
    return PoseArray(header=Header(stamp=stamp(nanoseconds), frame_id=frame),
                     poses=[pose(row) for row in rows])


def twist_stamped(time: Time, frame: str, velocity: Sequence[float]) -> TwistStamped:
    """A TwistStamped of linear ``velocity`` (m/s) and zero angular velocity."""
    linear = Vector3(x=float(velocity[0]), y=float(velocity[1]), z=float(velocity[2]))
    return TwistStamped(header=Header(stamp=time, frame_id=frame),
                        twist=Twist(linear=linear, angular=_ZERO))


def clock(nanoseconds: int) -> Clock:
    """A rosgraph_msgs/Clock at ``nanoseconds``."""
    return Clock(clock=stamp(nanoseconds))
