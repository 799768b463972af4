"""
Hot-path CDR (team_control.contract.cdr) against rclpy's own serialiser.

The simulator and the controllers publish and read poses as CDR bytes made by rosbags
and, for /team/poses, read by a numpy layout reader. Here both are checked against an
independent implementation: rclpy.serialization (the rmw's CDR) on rclpy message objects.
"""

from __future__ import annotations

from geometry_msgs.msg import Pose as RosPose
from geometry_msgs.msg import PoseArray as RosPoseArray
from geometry_msgs.msg import PoseStamped as RosPoseStamped
from geometry_msgs.msg import TwistStamped as RosTwistStamped
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from team_control.contract import cdr


def ros_pose_array(stamp_ns: int, frame: str, rows: np.ndarray) -> RosPoseArray:
    """Build an rclpy PoseArray with arbitrary orientations (they must be skipped)."""
    msg = RosPoseArray()
    msg.header.stamp.sec = stamp_ns // 1_000_000_000
    msg.header.stamp.nanosec = stamp_ns % 1_000_000_000
    msg.header.frame_id = frame
    for x, y, z in rows:
        pose = RosPose()
        pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
        pose.orientation.x, pose.orientation.y = 0.6, -0.8
        pose.orientation.z, pose.orientation.w = 1e300, -7.5
        msg.poses.append(pose)
    return msg


@pytest.mark.parametrize('count', [0, 1, 3, 16])
@pytest.mark.parametrize('frame', ['', 'w', 'wo', 'wor', 'worl', 'world', 'world1',
                                   'world12', 'world123', 'map/äbc'])
def test_pose_array_positions_reads_rclpy_cdr(frame, count):
    """Every frame-id length (every padding case) and team size: exact positions, stamp."""
    rng = np.random.default_rng(len(frame) * 17 + count)
    rows = rng.normal(scale=100.0, size=(count, 3))
    stamp_ns = -3_000_000_000 + 123_456_789 if count % 2 else 98_765_432_123
    raw = serialize_message(ros_pose_array(stamp_ns, frame, rows))
    got_stamp, got_frame, positions = cdr.pose_array_positions(raw)
    assert got_stamp == stamp_ns
    assert got_frame == frame
    assert positions.shape == (count, 3)
    assert np.array_equal(positions, rows)


@pytest.mark.parametrize('frame', ['', 'abc', 'world', 'world123'])
def test_pose_array_positions_reads_big_endian_cdr(frame):
    """CDR in big-endian (encapsulation 00 00), written by rosbags, reads the same."""
    rows = np.arange(12, dtype=float).reshape(4, 3) - 5.5
    msg = cdr.pose_array(1_500_000_000, frame, rows)
    raw = bytes(cdr.TYPESTORE.serialize_cdr(msg, msg.__msgtype__, little_endian=False))
    assert raw[:2] == b'\x00\x00'
    stamp_ns, got_frame, positions = cdr.pose_array_positions(raw)
    assert (stamp_ns, got_frame) == (1_500_000_000, frame)
    assert np.array_equal(positions, rows)


def same_cdr(ours: bytes, theirs: bytes) -> bool:
    """Tell whether two CDR payloads are equal except in alignment padding."""
    if len(ours) != len(theirs):
        return False
    # Fast CDR leaves padding bytes uninitialised; rosbags writes zeros there
    return all(a == b or a == 0 for a, b in zip(ours, theirs))


def test_rosbags_cdr_is_the_cdr_rclpy_sends():
    """The bytes the nodes publish are what rclpy itself sends, and each side reads the other."""
    xyz = [1.25, -2.5, 1e-3]
    stamp_ns = 7_000_000_123
    ros = RosPoseStamped()
    ros.header.stamp.sec, ros.header.stamp.nanosec = 7, 123
    ros.header.frame_id = 'world'
    ros.pose.position.x, ros.pose.position.y, ros.pose.position.z = xyz
    ros.pose.orientation.w = 1.0
    ours = cdr.encode(cdr.pose_stamped(stamp_ns, 'world', xyz))
    assert same_cdr(ours, serialize_message(ros))
    assert deserialize_message(ours, RosPoseStamped) == ros
    back = cdr.decode(serialize_message(ros), 'geometry_msgs/msg/PoseStamped')
    assert [back.pose.position.x, back.pose.position.y, back.pose.position.z] == xyz

    twist = RosTwistStamped()
    twist.header.stamp.sec, twist.header.stamp.nanosec = 7, 123
    twist.header.frame_id = 'world'
    twist.twist.linear.x, twist.twist.linear.y, twist.twist.linear.z = xyz
    ours = cdr.encode(cdr.twist_stamped(cdr.stamp(stamp_ns), 'world', xyz))
    assert same_cdr(ours, serialize_message(twist))
    assert deserialize_message(ours, RosTwistStamped) == twist

    rows = np.array([[0.5, 1.5, 2.5], [-1.0, 0.0, 3.0]])
    raw = cdr.encode(cdr.pose_array(stamp_ns, 'world', rows))
    back = deserialize_message(raw, RosPoseArray)
    assert [(p.position.x, p.position.y, p.position.z) for p in back.poses] == \
        [tuple(r) for r in rows]
    assert back.poses[0].orientation.w == 1.0


def test_pose_array_positions_rejects_unknown_encapsulation():
    """A payload that is not plain CDR (e.g. XCDR2, encapsulation 00 07) is refused."""
    raw = bytearray(serialize_message(ros_pose_array(0, 'world', np.zeros((1, 3)))))
    raw[1] = 7
    with pytest.raises(ValueError, match='encapsulation'):
        cdr.pose_array_positions(bytes(raw))


def ros_twist(stamp_ns: int, frame: str, linear: np.ndarray) -> RosTwistStamped:
    """Build an rclpy TwistStamped with a zero angular velocity."""
    msg = RosTwistStamped()
    msg.header.stamp.sec = stamp_ns // 1_000_000_000
    msg.header.stamp.nanosec = stamp_ns % 1_000_000_000
    msg.header.frame_id = frame
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = map(float, linear)
    return msg


FRAMES = ['', 'w', 'wo', 'wor', 'worl', 'world', 'world1', 'world12', 'world123', 'map/äbc']


@pytest.mark.parametrize('frame', FRAMES)
def test_command_encoder_writes_what_rclpy_and_rosbags_write(frame):
    """Every frame-id length (every padding case), stamps of both signs: the same bytes."""
    encoder = cdr.CommandEncoder(frame)
    rng = np.random.default_rng(len(frame))
    for stamp_ns in (0, 7_000_000_123, -3_000_000_000 + 5, 2 ** 40 + 17):
        linear = rng.normal(scale=10.0, size=3)
        ours = encoder(stamp_ns, linear)
        assert ours == cdr.encode(cdr.twist_stamped(cdr.stamp(stamp_ns), frame, linear))
        theirs = serialize_message(ros_twist(stamp_ns, frame, linear))
        assert same_cdr(ours, theirs)
        assert deserialize_message(ours, RosTwistStamped) == ros_twist(stamp_ns, frame, linear)
        # the reader, on rclpy's bytes
        got_stamp, got_frame, got = cdr.twist_stamped_linear(theirs)
        assert (got_stamp, got_frame) == (stamp_ns, frame)
        assert np.array_equal(got, linear)


@pytest.mark.parametrize('frame', ['', 'abc', 'world', 'world123'])
def test_twist_stamped_linear_reads_big_endian_and_refuses_short(frame):
    """Big-endian CDR (written by rosbags) reads the same; a truncated payload is refused."""
    msg = cdr.twist_stamped(cdr.stamp(1_500_000_000), frame, (0.5, -1.5, 2.5))
    raw = bytes(cdr.TYPESTORE.serialize_cdr(msg, msg.__msgtype__, little_endian=False))
    assert raw[:2] == b'\x00\x00'
    stamp_ns, got_frame, linear = cdr.twist_stamped_linear(raw)
    assert (stamp_ns, got_frame) == (1_500_000_000, frame)
    assert linear.tolist() == [0.5, -1.5, 2.5]
    with pytest.raises(ValueError, match='too short'):
        cdr.twist_stamped_linear(raw[:-8])


def ros_poses(stamp_ns: int, frame: str, rows: np.ndarray, quats: np.ndarray) -> RosPoseArray:
    """Build an rclpy PoseArray of positions ``rows`` and orientations ``quats`` (xyzw)."""
    msg = ros_pose_array(stamp_ns, frame, rows)
    for pose, (x, y, z, w) in zip(msg.poses, quats):
        pose.orientation.x, pose.orientation.y = float(x), float(y)
        pose.orientation.z, pose.orientation.w = float(z), float(w)
    return msg


@pytest.mark.parametrize('count', [0, 1, 3, 16])
@pytest.mark.parametrize('frame', FRAMES)
def test_pose_array_encoder_writes_what_rclpy_and_rosbags_write(frame, count):
    """Every frame-id length and team size, stamps of both signs: the same bytes and values."""
    encoder = cdr.PoseArrayEncoder(frame, count)
    rng = np.random.default_rng(len(frame) * 31 + count)
    for stamp_ns in (0, 7_000_000_123, -3_000_000_000 + 5, 2 ** 40 + 17):
        rows = rng.normal(scale=50.0, size=(count, 3))
        quats = rng.normal(size=(count, 4))
        ours = encoder(stamp_ns, rows, quats)
        assert ours == cdr.encode(cdr.pose_array(stamp_ns, frame, rows, quats))
        theirs = serialize_message(ros_poses(stamp_ns, frame, rows, quats))
        assert same_cdr(ours, theirs)
        assert deserialize_message(ours, RosPoseArray) == ros_poses(stamp_ns, frame, rows, quats)
        assert encoder(stamp_ns, rows, quats) == ours      # the template is not changed
        got_stamp, got_frame, positions = cdr.pose_array_positions(ours)
        assert (got_stamp, got_frame) == (stamp_ns, frame)
        assert np.array_equal(positions, rows)


def test_clock_bytes_are_what_rclpy_and_rosbags_write():
    """/clock from clock_bytes: rosbags' bytes, and rclpy reads back the same time."""
    from rosgraph_msgs.msg import Clock as RosClock

    for stamp_ns in (0, 1, 999_999_999, 7_000_000_123, -3_000_000_000 + 5, 2 ** 40 + 17):
        ours = cdr.clock_bytes(stamp_ns)
        assert ours == cdr.encode(cdr.clock(stamp_ns))
        msg = RosClock()
        msg.clock.sec, msg.clock.nanosec = stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000
        assert same_cdr(ours, serialize_message(msg))
        assert deserialize_message(ours, RosClock) == msg
