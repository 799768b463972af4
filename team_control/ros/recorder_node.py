r"""
Executable ``flight_recorder``: records a flight into a rosbag2 bag (MCAP, version 9).

    ros2 run team_control flight_recorder --ros-args \\
        -p scenario:=config/paper_fig1.yaml -p output:=runs/fig1/bag

Subscribes to every topic of the flight (docs/interface.md §4, for the members named in
the scenario) with ``raw=True`` and writes the serialized CDR bytes exactly as they
came off the wire, stamped with the node's clock at reception (wall time, as
``ros2 bag record`` does without ``--use-sim-time``):

    /team/tube, /<member>/gains     std_msgs/msg/Float64MultiArray   latched
    /team/flight_start              std_msgs/msg/Header              latched (the start S)
    /team/stopped                   std_msgs/msg/Header              latched (a stop)
    /team/flight_status             diagnostic_msgs/msg/DiagnosticStatus latched (simulator)
    /<member>/pose                  geometry_msgs/msg/PoseStamped
    /<member>/cmd_vel               geometry_msgs/msg/TwistStamped
    /<member>/cmd_vel_nominal       geometry_msgs/msg/TwistStamped   (steps the filter changed)
    /team/poses                     geometry_msgs/msg/PoseArray
    /clock                          rosgraph_msgs/msg/Clock
    /team/markers                   visualization_msgs/msg/MarkerArray
    /diagnostics                    diagnostic_msgs/msg/DiagnosticArray

**Nothing lost silently.** The recorder says on /diagnostics (status ``flight_recorder:
recorder``, value ``matched``) once every topic a flight must have has a matched
publisher: the plan (/team/tube, every /<member>/gains), every /<member>/cmd_vel, the
poses (/team/poses or every /<member>/pose) and /clock (not in ``mode: external``); the
simulator starts step 0 only after that (``wait_for_subscribers``), and ``fly --external``
calls /team/start only after it. At close it checks
which steps each per-step topic holds (by stamp, relative to the flight start): in
lockstep every /<member>/cmd_vel for steps 0 … N − 1 and the poses for 0 … N; in
realtime the poses (a command may be missed by design; the simulator counts it). What
is missing is logged and written into the bag's custom data (``team_control.missing``,
JSON {topic: [[first, last], …]}), which ``report`` and metrics.json show.

A topic appears in the bag on its first message, with the QoS its publishers offer
(``offered_qos_profiles``). The bag's custom data holds the scenario file's text
(``team_control.scenario``), the simulator mode (``team_control.mode``) and the
package version (``team_control.version``); :mod:`team_control.records.bag` reads it back.

The /<member>/pose subscriptions are reliable (``pose_qos: reliable``, the default: the
package's simulator, nothing lost) or best effort (``sensor_data``: real UAV drivers
publish so, and a reliable subscription would not match them).

With ``stop_at_end`` (default) the recorder closes the bag and exits with status 0
once the pose of the final step (stamped S + τ_N, S from /team/flight_start) of every
member is in and every member's controller
has sent its final /diagnostics status (``final: True``, sent right after it commanded
the final step: the filter's totals), or FINAL_STATUS_WAIT = 2 s after the final poses
for a controller that never does (killed, or not a team_control controller); then it
drains until nothing more has arrived for DRAIN_IDLE = 0.2 s (so the simulator's last
/diagnostics gets in too) and every latched topic that has a publisher has its message
(a late joiner may get the plan only at the publisher's next heartbeat, up to
DRAIN_LATCHED = 5 s). SIGINT
(Ctrl-C) and SIGTERM (handled by the common main, :mod:`team_control.ros.node_main`)
stop it the same way, exit status 0: it stops waiting, writes
what is still queued in its subscriptions (everything the middleware has acknowledged
to a publisher), closes the bag (MCAP summary and metadata.yaml) and only then shuts
ROS down. A bad parameter (no or unreadable scenario, existing output) is one error
line and exit status 2.

The rules without ROS are in rig/, tested on a fake clock (test/rig/): which topics must
be matched, are checked by step and end the recording (rig/recording_topics.py), when it
is over and which steps it lacks (rig/recording_end.py), and the drain (rig/drain.py).
"""

from __future__ import annotations

import json
from pathlib import Path
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.subscription import Subscription
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, Header
from team_control import __version__
from team_control.contract.bag_keys import (CUSTOM_MISSING, CUSTOM_MODE, CUSTOM_SCENARIO,
                                            CUSTOM_VERSION)
from team_control.contract.cdr import decode, header_stamp_ns, TYPESTORE
from team_control.contract.names import RECORDED_MODES
from team_control.contract.node_parameters import RECORDER
from team_control.contract.units import Units
from team_control.errors import ScenarioError
from team_control.rig.drain import Drain, DRAIN_IDLE
from team_control.rig.recording_end import RecordingEnd
from team_control.rig.recording_topics import RecordingTopics
from team_control.ros import topics
from team_control.ros.node_main import NodeExit, run
from team_control.ros.parameters import declare
from team_control.ros.typed_node import TypedNode
from team_control.scenario import Scenario
from team_control.scenario_loader import read_scenario_text, scenario_from_text
from visualization_msgs.msg import MarkerArray

RECORD_DEPTH = 1000
"""History depth of the recorder's subscriptions: a backlog it may fall behind by."""

SPIN_PERIOD = 0.1
"""Seconds the executor waits at most, so a signal is acted on within this time."""


def type_name(msg_type: type) -> str:
    """ROS 2 type name of a generated message class, e.g. ``geometry_msgs/msg/PoseStamped``."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


def bag_qos(profile: QoSProfile) -> Qos:
    """Convert an rclpy QoS profile to rosbags' Qos (unknown policies map to UNKNOWN)."""
    def enum(kind: Any, policy: Any) -> Any:
        return kind.__members__.get(policy.name, kind.UNKNOWN)

    def duration(value: Any) -> QosTime:
        sec, nsec = divmod(int(value.nanoseconds), 1_000_000_000)
        return QosTime(sec, nsec)

    return Qos(history=enum(QosHistory, profile.history), depth=int(profile.depth),
               reliability=enum(QosReliability, profile.reliability),
               durability=enum(QosDurability, profile.durability),
               deadline=duration(profile.deadline), lifespan=duration(profile.lifespan),
               liveliness=enum(QosLiveliness, profile.liveliness),
               liveliness_lease_duration=duration(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def recorded_topics(scenario: Scenario, poses: str = 'members',
                    pose_qos: str = 'reliable') -> list[tuple[str, type, QoSProfile]]:
    """
    Return (topic, message class, registry QoS) of everything a flight of ``scenario`` uses.

    ``poses='team'`` leaves out the m /<member>/pose topics: /team/poses holds the same
    positions in one message per step.
    """
    out: list[tuple[str, type, QoSProfile]] = [(topics.TUBE, Float64MultiArray, topics.LATCHED),
                                               (topics.FLIGHT_START, Header, topics.LATCHED),
                                               (topics.STOPPED, Header, topics.LATCHED)]
    out += [(topics.gains_topic(name), Float64MultiArray, topics.LATCHED)
            for name in scenario.names]
    if poses == 'members':
        qos = topics.pose_qos(pose_qos)
        out += [(topics.pose_topic(name), PoseStamped, qos) for name in scenario.names]
    if scenario.lead_points:     # the velocities, as the controllers read them
        qos = topics.pose_qos(pose_qos)
        out += [(topics.velocity_topic(name), TwistStamped, qos) for name in scenario.names]
    out += [(topics.cmd_topic(name), TwistStamped, topics.STATE) for name in scenario.names]
    out += [(topics.nominal_topic(name), TwistStamped, topics.STATE) for name in scenario.names]
    out += [(topics.TEAM_POSES, PoseArray, topics.STATE),
            (topics.CLOCK, Clock, topics.CLOCK_QOS),
            (topics.FLIGHT_STATUS, DiagnosticStatus, topics.LATCHED),
            (topics.MARKERS, MarkerArray, topics.MARKERS_QOS),
            (topics.DIAGNOSTICS, DiagnosticArray, topics.DIAGNOSTICS_QOS)]
    return out


def recording_qos(profile: QoSProfile) -> QoSProfile:
    """Return the registry profile (same reliability and durability) with a deeper history."""
    return QoSProfile(history=profile.history, depth=max(profile.depth, RECORD_DEPTH),
                      reliability=profile.reliability, durability=profile.durability)


class FlightRecorder(TypedNode):
    """Writes every message of a flight, as serialized, into a rosbag2 MCAP bag."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare the parameters, open the bag and subscribe to the flight's topics."""
        super().__init__('flight_recorder', **kwargs)
        params = declare(self, RECORDER)
        self.spin_batch = float(params['batch_period'])
        path = str(params['scenario'])
        output = str(params['output'])
        mode = self.get_parameter('mode').value
        try:
            source, text = read_scenario_text(path)     # the text goes into the bag
        except ScenarioError as error:
            raise NodeExit(2, f'{path}: cannot read the scenario: {error}') from None
        try:
            scenario = scenario_from_text(text, source=source)
        except ScenarioError as error:
            raise NodeExit(2, f'{path}: {error}') from None
        if Path(output).exists():
            raise NodeExit(2, f'output {output} exists already (the recorder never overwrites)')
        if mode not in RECORDED_MODES:
            raise NodeExit(2, f'parameter mode must be one of {RECORDED_MODES}, got {mode!r}')
        poses = str(params['poses'])

        pose_qos = str(params['pose_qos'])
        self.scenario = scenario
        self.output = Path(output)
        self.stop_at_end = bool(params['stop_at_end'])
        self.last_write = time.monotonic()
        units = Units.of_scenario(scenario)
        self.units = units
        self.mode = mode
        self.end = RecordingEnd(units, scenario.names, self.stop_at_end)
        """When the recording is over, which steps it lacks (rig/recording_end.py)."""

        self.writer: Writer | None = None
        try:
            writer = Writer(self.output, version=9, storage_plugin=StoragePlugin.MCAP)
            writer.set_custom_data(CUSTOM_SCENARIO, text)
            writer.set_custom_data(CUSTOM_MODE, mode)
            writer.set_custom_data(CUSTOM_VERSION, __version__)
            writer.open()
        except (WriterError, OSError) as error:
            raise NodeExit(2, f'cannot create the bag {output}: {error}') from None
        self.writer = writer

        plan = recorded_topics(scenario, poses, pose_qos)
        # which topics must be matched, are checked step by step, carry the final poses
        roles = RecordingTopics.of(scenario.names, poses, mode)
        self.steps_seen: dict[str, set[int]] = {topic: set() for topic in roles.checked}
        """The stamps each per-step topic held (steps at close: the start S may come later)."""
        self.must_match = list(roles.must_match)
        self.matched = False
        self.recorded: list[Subscription] = []
        self.latched: list[_Channel] = []
        for topic, msg_type, qos in plan:
            channel = _Channel(self, topic, msg_type, qos, roles.finals.get(topic, ()),
                               topic == topics.DIAGNOSTICS, topic == topics.FLIGHT_START,
                               self.steps_seen.get(topic))
            self.recorded.append(self.create_subscription(msg_type, topic, channel,
                                                          recording_qos(qos), raw=True))
            # /team/stopped has a publisher (the planner) in every flight, a message only
            # after a stop: the bag must not wait for it
            if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL and topic != topics.STOPPED:
                self.latched.append(channel)
        # by the topic asked for (a remap -r changes the subscription's own topic_name)
        self.subscriptions_by_topic = {topic: sub for (topic, _, _), sub
                                       in zip(plan, self.recorded)}
        # a new /diagnostics reader (the simulator waiting for the handshake) hears the
        # status at once, not at the next report
        self.diag_pub = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, topics.DIAGNOSTICS_QOS,
            event_callbacks=PublisherEventCallbacks(matched=self.on_diagnostics_matched))
        self.sim_time = bool(self.get_parameter('use_sim_time').value)
        """Receive times from /clock (use_sim_time) instead of the system clock."""
        self.own_status = f'{self.get_name()}: recorder'.encode() + b'\x00'
        """The CDR of this recorder's status name (its /diagnostics are not recorded)."""
        self.match_timer = self.create_timer(0.1, self.report_matched)
        self.get_logger().info(f'recording {len(plan)} topics to {self.output}')

    def unmatched(self) -> list[str]:
        """Return the topics that must have a publisher and have none matched yet."""
        return [topic for topic in self.must_match
                if self.subscriptions_by_topic[topic].get_publisher_count() == 0]

    def on_diagnostics_matched(self, info: QoSPublisherMatchedInfo) -> None:
        """Report the status at once to a new /diagnostics reader."""
        if info.current_count_change > 0:
            self.report_matched()

    def report_matched(self) -> None:
        """Publish whether every topic the flight needs has a matched publisher."""
        missing = self.unmatched()
        if not missing and not self.matched:
            self.matched = True
            self.get_logger().info('every publisher of the flight is matched')
            self.destroy_timer(self.match_timer)
            self.match_timer = self.create_timer(1.0, self.report_matched)
        values = [KeyValue(key='matched', value=str(not missing)),
                  KeyValue(key='unmatched', value=','.join(missing))]
        status = DiagnosticStatus(level=DiagnosticStatus.OK if not missing
                                  else DiagnosticStatus.WARN,
                                  name=f'{self.get_name()}: recorder', hardware_id='team',
                                  message='recording' if not missing else
                                  f'waiting for publishers of {len(missing)} topics',
                                  values=values)
        self.diag_pub.publish(DiagnosticArray(header=Header(stamp=self.get_clock().now().to_msg()),
                                              status=[status]))

    def step_recorded(self, steps: set[int], data: bytes) -> None:
        """Note the stamp of a per-step message, for the check at close."""
        try:
            stamp_ns = header_stamp_ns(data)
        except ValueError:
            return
        steps.add(stamp_ns)     # a step only at close: the start S may come later

    def missing_steps(self) -> dict[str, list[list[int]]]:
        """Return, per checked topic, the runs of steps it lacks (see the module docstring)."""
        return self.end.missing_steps(self.steps_seen)

    @property
    def start_ns(self) -> int:
        """Return the flight start S recorded (ROS time, ns; 0 before)."""
        return self.end.start_ns

    @property
    def finished(self) -> bool:
        """Return whether the recording is over (``stop_at_end``)."""
        return self.end.finished

    spin_period = SPIN_PERIOD

    def hot_subscriptions(self) -> list[Subscription]:
        """Return every recorded topic's subscription: the lean loop serves them all."""
        return self.recorded

    def should_stop(self) -> bool:
        """Return True once the flight is recorded (``stop_at_end``; see check_end)."""
        return self.check_end()

    def drain(self, executor: SingleThreadedExecutor) -> None:
        """Write what is still queued or arriving before the bag closes (:func:`drain`)."""
        drain(executor, self)

    def poses_recorded(self, members: tuple[str, ...], data: bytes) -> None:
        """Note poses of ``members``: the final ones of every member start the end."""
        if not self.end.waiting_final.intersection(members):
            return
        try:
            stamp_ns = header_stamp_ns(data)
        except ValueError:          # not plain CDR: written to the bag, never a final pose
            return
        line = self.end.poses(members, stamp_ns)
        if line is not None:
            self.get_logger().info(line)
            self.check_end()

    def start_recorded(self, data: bytes) -> None:
        """Note the flight start S (/team/flight_start): final poses are stamped S + τ_N."""
        try:
            self.end.start_ns = header_stamp_ns(data)
        except ValueError:
            return

    def status_recorded(self, data: bytes) -> None:
        """Note the controllers' final /diagnostics statuses (``final: True``)."""
        waiting = self.end.waiting_status
        if not waiting:
            return
        try:
            msg = decode(data, 'diagnostic_msgs/msg/DiagnosticArray')
        except Exception:       # noqa: B902 - a message we cannot read is still recorded
            return
        for status in msg.status:
            if (status.name.endswith(': controller') and status.hardware_id in waiting
                    and any(kv.key == 'final' and kv.value == 'True' for kv in status.values)):
                self.end.final_status(status.hardware_id)
        if self.end.final_poses_at is not None:
            self.check_end()

    def check_end(self) -> bool:
        """Return whether recording is over (``stop_at_end``; rig/recording_end.py)."""
        finished, line, level = self.end.check()
        if line is not None:
            if level == 'warning':
                self.get_logger().warning(line)
            else:
                self.get_logger().info(line)
        return finished

    def latched_missing(self) -> list[str]:
        """Return the latched topics that have a publisher but no message in the bag yet."""
        return [c.topic for c in self.latched
                if c.connection is None and self.count_publishers(c.topic) > 0]

    def add_connection(self, topic: str, msg_type: type, qos: QoSProfile) -> Any:
        """Add ``topic`` to the bag with the QoS profiles its publishers offer."""
        offered = [bag_qos(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]
        assert self.writer is not None
        return self.writer.add_connection(topic, type_name(msg_type), typestore=TYPESTORE,
                                          offered_qos_profiles=offered or [bag_qos(qos)])

    def close(self) -> None:
        """Close the bag (MCAP summary, metadata.yaml); safe to call twice."""
        writer, self.writer = self.writer, None
        if writer is not None:
            missing = self.missing_steps()
            writer.set_custom_data(CUSTOM_MISSING, json.dumps(missing, sort_keys=True))
            for topic, runs in missing.items():
                count = sum(b - a + 1 for a, b in runs)
                self.get_logger().error(
                    f'{topic}: {count} steps missing from the bag (steps '
                    f'{", ".join(f"{a}-{b}" for a, b in runs[:5])}'
                    f'{" ..." if len(runs) > 5 else ""}); noted in its custom data '
                    f'{CUSTOM_MISSING}')
            writer.close()
            count = sum(writer.counts.values())
            self.get_logger().info(f'bag closed: {count} messages in {self.output}')


class _Channel:
    """
    One recorded topic: the subscription callback and the bag connection.

    The connection is added on the first message, when the publishers' QoS is known.
    The per-step topics are drained by :func:`team_control.ros.hot_loop.spin_hot`,
    because one pass through rclpy's executor costs far more than a write: this is what
    lets the recorder keep up with a 16-member lockstep flight.
    """

    __slots__ = ('node', 'topic', 'msg_type', 'qos', 'members', 'statuses', 'start',
                 'steps', 'connection')

    def __init__(self, node: FlightRecorder, topic: str, msg_type: type, qos: QoSProfile,
                 members: tuple[str, ...], statuses: bool = False, start: bool = False,
                 steps: set[int] | None = None) -> None:
        self.node = node
        self.topic = topic
        self.msg_type = msg_type
        self.qos = qos
        self.members = members
        self.statuses = statuses
        self.start = start
        self.steps = steps
        self.connection: Any = None

    def __call__(self, data: bytes) -> None:
        node = self.node
        writer = node.writer
        if writer is None:
            return
        if self.statuses and node.own_status in data:
            return      # the recorder's own status is about the recording, not the flight
        if self.connection is None:
            self.connection = node.add_connection(self.topic, self.msg_type, self.qos)
        # the receive time: the system clock (as rosbag2 records), or /clock with use_sim_time
        stamp = time.time_ns() if not node.sim_time else node.get_clock().now().nanoseconds
        writer.write(self.connection, stamp, data)
        if self.steps is not None:
            node.step_recorded(self.steps, data)
        if self.members:
            node.poses_recorded(self.members, data)
        elif self.statuses:
            node.status_recorded(data)
        elif self.start:
            node.start_recorded(data)
        node.last_write = time.monotonic()


def drain(executor: SingleThreadedExecutor, node: FlightRecorder) -> None:
    """Write what is still queued or arriving until the drain rule (rig/drain.py) says stop."""
    rule = Drain()
    node.last_write = max(node.last_write, rule.start)
    logger = node.get_logger()
    while True:
        go, line, level = rule.check(node.latched_missing(), node.last_write)
        if line is not None and level == 'warning':
            logger.warning(line)
        elif line is not None:
            logger.info(line)
        if not go:
            return
        executor.spin_once(timeout_sec=DRAIN_IDLE / 4)


def main(args: list[str] | None = None) -> None:
    """Record until the final poses are in (stop_at_end) or SIGINT/SIGTERM; exit 0."""
    run(FlightRecorder, 'flight_recorder', args)


if __name__ == '__main__':
    main()
