"""
Hot-path messages on the wire, (de)serialised with rosbags' CDR instead of rclpy objects.

Poses, team poses, commands and /clock go out and come in once per control step and
member. rclpy turns CDR into Python message objects slowly (a 16-pose PoseArray takes
~0.5 ms to deserialise here); rosbags' generated CDR code does the same in ~0.07 ms and
writes the CDR rclpy sends (equal but for alignment padding, which rosbags zeroes and
Fast CDR leaves as it finds it; test/test_wire.py). So the simulator and the controllers
publish these as serialised bytes (``Publisher.publish(bytes)``) and subscribe with
``raw=True``; the topics, types and QoS are unchanged and any ROS 2 node talks to them as
usual. The message objects here are rosbags dataclasses with the same field names as rclpy's.
"""

from __future__ import annotations

from collections.abc import Sequence
import struct
from typing import Any

import numpy as np
from rosbags.typesys import get_typestore, Stores
from rosbags.typesys.stores.ros2_jazzy import (
    builtin_interfaces__msg__Time as Time,
    geometry_msgs__msg__Point as Point,
    geometry_msgs__msg__Pose as Pose,
    geometry_msgs__msg__PoseArray as PoseArray,
    geometry_msgs__msg__PoseStamped as PoseStamped,
    geometry_msgs__msg__Quaternion as Quaternion,
    geometry_msgs__msg__Twist as Twist,
    geometry_msgs__msg__TwistStamped as TwistStamped,
    geometry_msgs__msg__Vector3 as Vector3,
    rosgraph_msgs__msg__Clock as Clock,
    std_msgs__msg__Header as Header,
)

__all__ = ['Clock', 'clock', 'decode', 'encode', 'Header', 'header_stamp_ns', 'Point', 'Pose',
           'pose', 'pose_array', 'pose_array_positions', 'pose_stamped', 'PoseArray',
           'PoseStamped', 'Quaternion', 'stamp', 'Time', 'Twist', 'twist_stamped',
           'TwistStamped', 'TYPESTORE', 'Vector', 'Vector3']

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
"""The ROS 2 Jazzy message definitions (the classes above are its types)."""

Vector = Sequence[float] | np.ndarray
"""Three coordinates, as a sequence or an array."""

_STAMP = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')

_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_ZERO = Vector3(x=0.0, y=0.0, z=0.0)


def encode(msg: Any) -> bytes:
    """Serialise a rosbags message object to CDR bytes (what rclpy would send)."""
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def decode(raw: bytes, msgtype: str) -> Any:
    """Deserialise CDR bytes of ``msgtype`` (e.g. 'geometry_msgs/msg/PoseArray')."""
    return TYPESTORE.deserialize_cdr(raw, msgtype)


def header_stamp_ns(raw: bytes) -> int:
    """Read the header stamp (ns) of a serialised stamped message: its first field."""
    if raw[1] not in (0, 1):
        raise ValueError(f'unsupported CDR encapsulation {raw[:2].hex()}')
    sec, nanosec = (_STAMP if raw[1] == 1 else _STAMP_BE).unpack_from(raw, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


def pose_array_positions(raw: bytes) -> tuple[int, str, np.ndarray]:
    """
    Read (stamp in ns, frame_id, positions (k, 3)) of a serialised PoseArray, with numpy.

    The controllers take one /team/poses per step; building k Pose objects only to read
    their positions is most of the cost of a step (~60 µs of ~240 µs at k = 16), so this
    reads the CDR layout directly: after the 4-byte encapsulation header, stamp (int32,
    uint32), frame_id (uint32 length including the NUL, then the bytes), the sequence
    length (uint32, 4-aligned), then k Poses of 7 float64 each (8-aligned).
    test/test_wire.py checks it against rclpy's serialiser for frame ids of every
    alignment and both byte orders.
    """
    stamp_ns = header_stamp_ns(raw)
    order = '<' if raw[1] == 1 else '>'
    length = int(np.frombuffer(raw, dtype=f'{order}u4', count=1, offset=12)[0])
    frame = bytes(raw[16:16 + length - 1]).decode()
    offset = (12 + length + 3) & ~3
    count = int(np.frombuffer(raw, dtype=f'{order}u4', count=1, offset=4 + offset)[0])
    offset = (offset + 4 + 7) & ~7
    values = (np.frombuffer(raw, dtype=f'{order}f8', count=7 * count, offset=4 + offset)
              if count else np.zeros(0))
    return stamp_ns, frame, values.reshape(count, 7)[:, :3]


def stamp(nanoseconds: int) -> Time:
    """builtin_interfaces/Time of integer nanoseconds."""
    return Time(sec=int(nanoseconds // 1_000_000_000), nanosec=int(nanoseconds % 1_000_000_000))


def pose(xyz: Vector) -> Pose:
    """Return a Pose at ``xyz`` metres with the identity orientation."""
    return Pose(position=Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                orientation=_IDENTITY)


def pose_stamped(nanoseconds: int, frame: str, xyz: Vector) -> PoseStamped:
    """Return a PoseStamped at ``xyz`` metres."""
    return PoseStamped(header=Header(stamp=stamp(nanoseconds), frame_id=frame), pose=pose(xyz))


def pose_array(nanoseconds: int, frame: str, rows: np.ndarray) -> PoseArray:
    """Return a PoseArray of positions ``rows`` (k, 3) metres."""
    return PoseArray(header=Header(stamp=stamp(nanoseconds), frame_id=frame),
                     poses=[pose(row) for row in rows])


def twist_stamped(time: Time, frame: str, velocity: Vector) -> TwistStamped:
    """Return a TwistStamped of linear ``velocity`` (m/s) and zero angular velocity."""
    linear = Vector3(x=float(velocity[0]), y=float(velocity[1]), z=float(velocity[2]))
    return TwistStamped(header=Header(stamp=time, frame_id=frame),
                        twist=Twist(linear=linear, angular=_ZERO))


def clock(nanoseconds: int) -> Clock:
    """Return a rosgraph_msgs/Clock at ``nanoseconds``."""
    return Clock(clock=stamp(nanoseconds))
