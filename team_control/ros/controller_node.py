"""
Executable ``uav_controller``: one member's controller, one process per member.

    ros2 run team_control uav_controller --ros-args -r __ns:=/uav2 -p member:=uav2

On step k it computes the LQ command ū_i = −(K_k[i] X_k + k_k[i]) (its own rows of the
gains, from /<member>/gains) from the latest positions X_k of every member and publishes
a TwistStamped on /<member>/cmd_vel stamped with step k's stamp. Full-state feedback,
computed locally: the member needs every member's pose (docs/paper-notes.md §5).

Poses come from each member's /<name>/pose (``pose_source: members``, as real UAVs
publish them; best effort by default, ``pose_qos``; frame ``pose_frame``, which the
commands carry too) or from the simulator's /team/poses, one PoseArray per step
(``pose_source: team``: m deliveries per step instead of m²). Bad poses (NaN/inf, another
frame, a member not in the plan) are dropped and counted on /diagnostics, never used.
A new plan (other plan id) is taken whole: the node subscribes to its roster's poses (and
velocities, when its filter needs them) and, in realtime, runs the core's timer.

The node only decodes, feeds :class:`~team_control.control.core.ControllerCore` and
publishes what it answers (commands, /diagnostics of control/status.py); every rule — the
safety filter, the pose age bound, realtime and vehicles that lag, the time base, lockstep,
lost tracking, end and stop — is the core's, stated in the module docstring of
control/core.py and tested there on a fake clock (test/control/).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
import numpy as np
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from std_msgs.msg import Float64MultiArray, Header
from team_control.contract import cdr
from team_control.contract.node_parameters import CONTROLLER
from team_control.contract.plan_messages import GainsMessage
from team_control.contract.units import nanoseconds
from team_control.control.core import ControllerCore
from team_control.control.decision import needs_velocity
from team_control.control.settings import ControllerSettings
from team_control.control.status import controller_status
from team_control.errors import PlanMessageError
from team_control.ros import topics
from team_control.ros.diagnostics import diagnostic_array, OK, WARN
from team_control.ros.node_main import NodeExit, run
from team_control.ros.parameters import declare
from team_control.ros.plan_codec import decode_gains, decode_tube
from team_control.ros.typed_node import TypedNode


class UavController(TypedNode):
    """Computes and publishes one member's velocity command at every control step."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters; wait for the plan on /<member>/gains and /team/tube."""
        super().__init__('uav_controller', **kwargs)
        p = declare(self, CONTROLLER)
        member = str(p['member'] or self.get_namespace().strip('/'))
        if not member or '/' in member:
            raise NodeExit(2, 'parameter member is empty: give -p member:=NAME')
        self.settings = ControllerSettings(
            member=member, lockstep=bool(p['lockstep']), pose_source=str(p['pose_source']),
            pose_qos=str(p['pose_qos']), frame=str(p['pose_frame']),
            lost_timeout=float(p['lost_timeout']),
            hover_before_start=bool(p['hover_before_start']),
            pose_age_bound=float(p['pose_age_bound']),
            command_timeout=float(p['command_timeout']),
            publish_nominal=bool(p['publish_nominal']))
        self.member = member
        self.lockstep = self.settings.lockstep
        self.pose_source, self.pose_qos = self.settings.pose_source, self.settings.pose_qos
        self.frame = self.settings.frame
        self.encode = cdr.CommandEncoder(self.frame)
        """Commands as CDR bytes in ``pose_frame``: encode(stamp ns, velocity (3,) m/s)."""
        self.core = ControllerCore(self.settings, self, self.now_ns)
        """The controller without ROS (control/core.py): this node feeds it and publishes."""
        self.roster: tuple[str, ...] | None = None
        """The members whose /<name>/pose this node subscribes to (pose_source members)."""
        self.tick_timer: Timer | None = None
        self.pose_subs: list[Subscription] = []
        self.velocity_subs: list[Subscription] = []
        self.outbox: list[bytes] | None = None
        """None: commands go out at once; a list (a composed lockstep flight,
        controller_group.py): they are held there until the host's loop calls flush()."""

        self.cmd_pub = self.create_publisher(TwistStamped, topics.cmd_topic(self.member),
                                             topics.STATE)
        self.nominal_pub = self.create_publisher(TwistStamped, topics.nominal_topic(self.member),
                                                 topics.STATE)
        # a new /diagnostics reader (the simulator, fly, the recorder) hears at once whether
        # this controller holds a plan, not only at the next diagnostics_period
        self.diag_pub = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, topics.DIAGNOSTICS_QOS,
            event_callbacks=PublisherEventCallbacks(matched=self.on_diagnostics_matched))
        self.gains_sub = self.create_subscription(
            Float64MultiArray, topics.gains_topic(self.member), self.on_gains, topics.LATCHED)
        self.tube_sub = self.create_subscription(Float64MultiArray, topics.TUBE, self.on_tube,
                                                 topics.LATCHED)
        self.start_sub = self.create_subscription(Header, topics.FLIGHT_START,
                                                  self.on_flight_start, topics.LATCHED)
        self.stop_sub = self.create_subscription(Header, topics.STOPPED, self.on_stopped,
                                                 topics.LATCHED)
        if self.pose_source == 'team':
            self.pose_subs = [self.create_subscription(PoseArray, topics.TEAM_POSES,
                                                       self.on_team_poses, topics.STATE,
                                                       raw=True)]
        self.create_timer(float(p['diagnostics_period']), self.publish_diagnostics)
        self.get_logger().info(f'controller of {self.member}: waiting for the plan on '
                               f'{topics.gains_topic(self.member)}')

    # the core's Outputs ----------------------------------------------------------------

    def send(self, stamp_ns: int, velocity: np.ndarray) -> bytes:
        """Publish a command (m/s) on /<member>/cmd_vel, or hold it (outbox); return it."""
        msg = self.encode(stamp_ns, velocity)
        self.repeat(msg)
        return msg

    def repeat(self, sent: object) -> None:
        """Publish the command ``sent`` (CDR bytes) again, or hold it (outbox)."""
        assert isinstance(sent, bytes)
        if self.outbox is None:
            self.cmd_pub.publish(sent)
        else:
            self.outbox.append(sent)

    def nominal(self, stamp_ns: int, velocity: np.ndarray) -> None:
        """Publish the LQ command (m/s) on /<member>/cmd_vel_nominal."""
        self.nominal_pub.publish(self.encode(stamp_ns, velocity))

    def status(self) -> None:
        """Publish the status now."""
        self.publish_diagnostics()

    def flush(self) -> None:
        """Publish the commands held in ``outbox``, in order."""
        if self.outbox:
            for msg in self.outbox:
                self.cmd_pub.publish(msg)
            self.outbox.clear()

    def on_diagnostics_matched(self, info: QoSPublisherMatchedInfo) -> None:
        """Send the status again to a new /diagnostics reader once a plan is held."""
        if info.current_count_change > 0 and self.core.plan is not None:
            self.publish_diagnostics()

    def hot_subscriptions(self) -> list[Subscription]:
        """Return the subscriptions the lean loop serves: poses, plan, start and stop."""
        return [*self.pose_subs, *self.velocity_subs, self.gains_sub, self.tube_sub,
                self.start_sub, self.stop_sub]

    def now_ns(self) -> int:
        """Return this node's clock (ROS time) in nanoseconds."""
        return self.get_clock().now().nanoseconds

    # plan ------------------------------------------------------------------------------

    def on_gains(self, msg: Float64MultiArray) -> None:
        """Take a new plan whole (gains, roster, grid), or reject a malformed one."""
        try:
            plan = decode_gains(msg)
        except PlanMessageError as error:
            self.core.malformed('gains', error)
            return
        if self.core.takes(plan):       # else refused (counted, logged) or the plan in use
            self.subscribe(plan)
            period_s = self.core.tick_period_s(plan)
            if period_s is not None:
                if self.tick_timer is not None:
                    self.destroy_timer(self.tick_timer)
                self.tick_timer = self.create_timer(period_s, self.core.tick)
        self.core.take_plan(plan)

    def subscribe(self, plan: GainsMessage) -> None:
        """Subscribe to the poses (a new roster) and velocities (when needed) of ``plan``."""
        roster = plan.info.members
        if self.roster != roster:
            self.roster = roster
            if self.pose_source == 'members':
                for sub in self.pose_subs:
                    self.destroy_subscription(sub)
                qos = topics.pose_qos(self.pose_qos)
                self.pose_subs = [self.create_subscription(
                    PoseStamped, topics.pose_topic(name),
                    self._raw_callback(self.on_pose, name), qos, raw=True)
                    for name in roster]
        for sub in self.velocity_subs:
            self.destroy_subscription(sub)
        self.velocity_subs = ([self.create_subscription(
            TwistStamped, topics.velocity_topic(name),
            self._raw_callback(self.on_velocity, name), topics.pose_qos(self.pose_qos),
            raw=True) for name in roster] if needs_velocity(plan) else [])

    def on_tube(self, msg: Float64MultiArray) -> None:
        """Keep the latest /team/tube; arm the filter if it belongs to the plan in use."""
        try:
            tube = decode_tube(msg)
        except PlanMessageError as error:
            self.core.malformed('tube', error)
            return
        self.core.take_tube(tube)

    # start and stop --------------------------------------------------------------------

    def on_flight_start(self, msg: Header) -> None:
        """Note the flight's start (/team/flight_start); apply it if it is the plan's."""
        self.core.offer_start(msg.frame_id, nanoseconds(msg.stamp))

    def on_stopped(self, msg: Header) -> None:
        """/team/stopped: zero velocity from now on, for good, whatever the plan."""
        self.core.stop(msg.frame_id)

    # poses -----------------------------------------------------------------------------

    @staticmethod
    def _raw_callback(handle: Callable[[str, bytes], None], name: str
                      ) -> Callable[[bytes], None]:
        """Return the raw-message callback of member ``name``'s subscription: ``handle``."""
        return lambda raw: handle(name, raw)

    def on_pose(self, name: str, raw: bytes) -> None:
        """Take one member's pose (pose_source: members), as CDR bytes."""
        self.core.member_pose(name, cdr.decode(raw, 'geometry_msgs/msg/PoseStamped'))

    def on_velocity(self, name: str, raw: bytes) -> None:
        """Take one member's velocity (/<name>/velocity, TwistStamped in m/s), as CDR bytes."""
        try:
            stamp_ns, frame, linear = cdr.twist_stamped_linear(raw)
        except ValueError:
            self.core.dropped['bad_velocity'] += 1
            return
        self.core.member_velocity(name, stamp_ns, frame, linear)

    def on_team_poses(self, raw: bytes) -> None:
        """Take every member's pose in roster order (pose_source: team), as CDR bytes."""
        self.core.team_poses(*cdr.pose_array_positions(raw))

    # status ----------------------------------------------------------------------------

    def publish_diagnostics(self) -> None:
        """Publish the plan in use, commands sent, the filter's counters and dropped poses."""
        warn, message, values = controller_status(self.core)
        self.diag_pub.publish(diagnostic_array(f'{self.get_fully_qualified_name()}: controller',
                                               self.member, WARN if warn else OK, message,
                                               values, self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    """Run one member's controller until shut down."""
    run(UavController, 'uav_controller', args)


if __name__ == '__main__':
    main()
