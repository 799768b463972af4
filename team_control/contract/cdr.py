"""
Hot-path messages on the wire, (de)serialised with rosbags' CDR instead of rclpy objects.

Poses, team poses, commands and /clock go out and come in once per control step and
member. rclpy turns CDR into Python message objects slowly (a 16-pose PoseArray takes
~0.5 ms to deserialise here); rosbags' generated CDR code does the same in ~0.07 ms and
writes the CDR rclpy sends (equal but for alignment padding, which rosbags zeroes and
Fast CDR leaves as it finds it; test/contract/test_cdr.py). So the simulator and the controllers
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

__all__ = ['Clock', 'clock', 'clock_bytes', 'CommandEncoder', 'decode', 'encode', 'Header',
           'header_stamp_ns', 'Point', 'Pose', 'pose', 'pose_array', 'pose_array_positions',
           'pose_stamped', 'PoseArray', 'PoseArrayEncoder', 'PoseStamped', 'Quaternion', 'stamp',
           'Time', 'Twist', 'twist_stamped', 'twist_stamped_linear', 'TwistStamped', 'TYPESTORE',
           'Vector', 'Vector3']

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
"""The ROS 2 Jazzy message definitions (the classes above are its types)."""

Vector = Sequence[float] | np.ndarray
"""Three coordinates, as a sequence or an array."""

_STAMP = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')
_U4 = struct.Struct('<I')
_U4_BE = struct.Struct('>I')
_LINEAR = struct.Struct('<3d')
_TWIST_TAIL = 48
"""A serialised TwistStamped ends with its Twist: linear then angular, 3 float64 each."""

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


def _template(msg: Any) -> bytes:
    """Return ``msg`` serialised as an encoder's template (little-endian CDR, checked)."""
    template = encode(msg)
    if template[1] != 1:
        raise ValueError('the template is not little-endian CDR')
    return template


def _stamped(template: bytes, nanoseconds: int) -> bytearray:
    """Return a copy of ``template`` with the Time at bytes 4–11 set to ``nanoseconds``."""
    buffer = bytearray(template)
    _STAMP.pack_into(buffer, 4, *divmod(nanoseconds, 1_000_000_000))
    return buffer


def _header(raw: bytes) -> tuple[int, str, str, int]:
    """
    Read a serialised stamped message's header: (stamp ns, byte order, frame_id, end).

    ``end`` is the offset after the frame_id, counted from the end of the 4-byte
    encapsulation (where CDR alignment counts from); the byte order is '<' or '>'.
    """
    stamp_ns = header_stamp_ns(raw)
    little = raw[1] == 1
    length = (_U4 if little else _U4_BE).unpack_from(raw, 12)[0]
    return stamp_ns, '<' if little else '>', bytes(raw[16:16 + length - 1]).decode(), 12 + length


def pose_array_positions(raw: bytes) -> tuple[int, str, np.ndarray]:
    """
    Read (stamp in ns, frame_id, positions (k, 3)) of a serialised PoseArray, with numpy.

    The controllers take one /team/poses per step; building k Pose objects only to read
    their positions is most of the cost of a step (~60 µs of ~240 µs at k = 16), so this
    reads the CDR layout directly: after the 4-byte encapsulation header, stamp (int32,
    uint32), frame_id (uint32 length including the NUL, then the bytes), the sequence
    length (uint32, 4-aligned), then k Poses of 7 float64 each (8-aligned).
    test/contract/test_cdr.py checks it against rclpy's serialiser for frame ids of every
    alignment and both byte orders.
    """
    stamp_ns, order, frame, end = _header(raw)
    offset = (end + 3) & ~3
    count = (_U4 if order == '<' else _U4_BE).unpack_from(raw, 4 + offset)[0]
    offset = (offset + 4 + 7) & ~7
    values = (np.frombuffer(raw, dtype=f'{order}f8', count=7 * count, offset=4 + offset)
              if count else np.zeros(0))
    return stamp_ns, frame, values.reshape(count, 7)[:, :3]


class CommandEncoder:
    """
    Serialised TwistStamped commands of one frame_id: rosbags' bytes, two fields patched.

    A controller sends one command per step and member; building rosbags objects and
    serialising them costs ~14 µs, most of a step's own work. The layout of a TwistStamped
    is fixed once its frame_id is: so rosbags serialises one template (little-endian CDR)
    and each command is the template with the stamp (bytes 4–11) and the linear velocity
    (the 48-byte Twist at the end: linear x, y, z, then the angular zeros) written in
    place. test/contract/test_cdr.py checks every frame-id length against rosbags and rclpy.
    """

    def __init__(self, frame: str) -> None:
        """Serialise the template of ``frame`` (stamp 0, zero velocity)."""
        template = _template(twist_stamped(Time(sec=0, nanosec=0), frame, (0.0, 0.0, 0.0)))
        self.frame = frame
        self.template = template
        self.linear_at = len(template) - _TWIST_TAIL

    def __call__(self, nanoseconds: int, velocity: Vector) -> bytes:
        """Return the CDR of a command stamped ``nanoseconds`` of ``velocity`` (m/s, 3)."""
        buffer = _stamped(self.template, nanoseconds)
        _LINEAR.pack_into(buffer, self.linear_at, float(velocity[0]), float(velocity[1]),
                          float(velocity[2]))
        return bytes(buffer)


class PoseArrayEncoder:
    """
    Serialised PoseArray messages of one frame_id and pose count: a template, patched.

    The simulator sends one /team/poses a step; rosbags builds and serialises k Pose
    objects for it (~40 µs at k = 16), and the controllers wait for it. With the frame and
    the count fixed the layout is: rosbags serialises one template (little-endian CDR),
    and each message is the template with the stamp (bytes 4–11) and the k poses (7
    float64 each, position then orientation xyzw, at the end) written in place.
    test/contract/test_cdr.py checks it against rosbags and rclpy for frame ids of every length.
    """

    def __init__(self, frame: str, count: int) -> None:
        """Serialise the template of ``count`` poses in ``frame`` (stamp 0, origin, identity)."""
        template = _template(pose_array(0, frame, np.zeros((count, 3))))
        self.frame = frame
        self.count = count
        self.template = template
        self.poses_at = len(template) - 56 * count

    def __call__(self, nanoseconds: int, rows: np.ndarray, orientations: np.ndarray) -> bytes:
        """Return the CDR of ``rows`` (k, 3) metres, ``orientations`` (k, 4) xyzw."""
        buffer = _stamped(self.template, nanoseconds)
        poses = np.frombuffer(buffer, dtype='<f8', count=7 * self.count,
                              offset=self.poses_at).reshape(self.count, 7)
        poses[:, :3] = rows
        poses[:, 3:] = orientations
        return bytes(buffer)


def clock_bytes(nanoseconds: int) -> bytes:
    """Return the CDR of a rosgraph_msgs/Clock at ``nanoseconds`` (little-endian)."""
    return bytes(_stamped(_CLOCK, nanoseconds))


def twist_stamped_linear(raw: bytes) -> tuple[int, str, np.ndarray]:
    """
    Read (stamp in ns, frame_id, linear velocity (3,)) of a serialised TwistStamped.

    The layout: encapsulation (4 bytes), stamp (int32, uint32), frame_id (uint32 length
    including the NUL, then the bytes), then the Twist (8-aligned: linear, angular).
    """
    stamp_ns, order, frame, end = _header(raw)
    offset = 4 + ((end + 7) & ~7)
    if len(raw) < offset + _TWIST_TAIL:
        raise ValueError(f'a TwistStamped of {len(raw)} bytes is too short')
    return stamp_ns, frame, np.frombuffer(raw, dtype=f'{order}f8', count=3, offset=offset)


def stamp(nanoseconds: int) -> Time:
    """builtin_interfaces/Time of integer nanoseconds."""
    return Time(sec=int(nanoseconds // 1_000_000_000), nanosec=int(nanoseconds % 1_000_000_000))


def pose(xyz: Vector, xyzw: Vector | None = None) -> Pose:
    """Return a Pose at ``xyz`` metres, orientation ``xyzw`` (quaternion; None: identity)."""
    orientation = (_IDENTITY if xyzw is None else
                   Quaternion(x=float(xyzw[0]), y=float(xyzw[1]), z=float(xyzw[2]),
                              w=float(xyzw[3])))
    return Pose(position=Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                orientation=orientation)


def pose_stamped(nanoseconds: int, frame: str, xyz: Vector,
                 xyzw: Vector | None = None) -> PoseStamped:
    """Return a PoseStamped at ``xyz`` metres (orientation ``xyzw``, None: identity)."""
    return PoseStamped(header=Header(stamp=stamp(nanoseconds), frame_id=frame),
                       pose=pose(xyz, xyzw))


def pose_array(nanoseconds: int, frame: str, rows: np.ndarray,
               orientations: np.ndarray | None = None) -> PoseArray:
    """Return a PoseArray of positions ``rows`` (k, 3) metres (``orientations`` (k, 4) xyzw)."""
    quats = [None] * len(rows) if orientations is None else list(orientations)
    return PoseArray(header=Header(stamp=stamp(nanoseconds), frame_id=frame),
                     poses=[pose(row, q) for row, q in zip(rows, quats)])


def twist_stamped(time: Time, frame: str, velocity: Vector) -> TwistStamped:
    """Return a TwistStamped of linear ``velocity`` (m/s) and zero angular velocity."""
    linear = Vector3(x=float(velocity[0]), y=float(velocity[1]), z=float(velocity[2]))
    return TwistStamped(header=Header(stamp=time, frame_id=frame),
                        twist=Twist(linear=linear, angular=_ZERO))


def clock(nanoseconds: int) -> Clock:
    """Return a rosgraph_msgs/Clock at ``nanoseconds``."""
    return Clock(clock=stamp(nanoseconds))


_CLOCK = _template(clock(0))
"""clock_bytes' template: a Clock is its Time, at bytes 4–11."""
