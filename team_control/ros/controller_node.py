"""
Executable ``uav_controller``: one member's controller, one process per member.

    ros2 run team_control uav_controller --ros-args -r __ns:=/uav2 -p member:=uav2

On step k it computes the LQ command ū_i = −(K_k[i] X_k + k_k[i]) (its own rows of the
gains, from /<member>/gains) from the latest positions X_k of every member and publishes
a TwistStamped on /<member>/cmd_vel stamped with step k's stamp. Full-state feedback,
computed locally: the member needs every member's pose (docs/paper-notes.md §5).

**Safety filter.** When the plan says ``safety=barrier`` (its label, plan_info.py) the
command published is not ū_i but the member's own
:class:`~team_control.numerics.safety.filter.SafetyFilter` answer, called exactly as
``simulate`` calls it (``TeamSafety.team_command``): ``command(X_k (m, n), ū_i, h_k,
samples.step(k), margin)``, with the tube's step midpoints, ends and knots inside steps
from /team/tube (latched; ``TubeMessage.filter_steps``, the numerics of ``simulate``).
The filter is built once per plan, and only once the tube and the gains of the *same*
plan id are both in; until then the controller does not command
(it says so once). On the steps where the filter changed the command, ū_i is published
too, on /<member>/cmd_vel_nominal (same stamp and units; sparse) when ``publish_nominal``
is true; the steps where it acted are always in /diagnostics ``filter.active_runs``.
A failed QP never stops the controller: the filter's own fallback (u = 0, ``failed``) and
any exception or
non-finite answer of the solver give zero velocity, counted as ``qp_failures`` and
logged once per kind. The counters (commands, active steps, max |u − ū|, relaxed
containment, QP failures, solve time median/p99/max in µs over the last SOLVE_WINDOW
calls) go out on /diagnostics every ``diagnostics_period`` and right after the final
step (k = N − 1) is commanded (``final: True``), so a bag always holds the totals.

**Pose age bound** (``pose_age_bound``, seconds of flight time). Lockstep with kinematic
vehicles: the filter's pair rows are exact when every member filters from the same,
current X_k; ``pose_age_bound`` (0 by default) > 0 makes them robust rows
(SafetyFilter.robust_rows: d̂_ij within δ_ij = r_i a + r_j a of the truth).

**Realtime, and vehicles that lag** (docs/safety.md §6). Without lockstep, and in lockstep
when the plan declares vehicles that are not kinematic (its ``vehicles`` label,
plan_info.py), the controller runs the lead-point filter of numerics/safety/lead_team.py, as
``simulate`` does (numerics/vehicle_loop.py): every member's lead point p_j = x_j + τ_j v_j
from its newest pose and velocity (``/<member>/velocity``, TwistStamped [m/s; the pose
frame], stamped like the pose: a driver's twist; read only when some τ_j > 0), its own
predicted at the instant its command takes effect (now + ``command_latency``) from the
commands it sent, the LQ command of the lead points, and rows whose δ_ij = w_i(a_i + ℓ_i +
H) + (r_j + w_j)(a_j + ℓ_i + H) hold eq 13 for the TRUE positions whatever instants the
members switch at. a_j is each measurement's actual age (now − its stamp), at least its
floor: ``pose_age_bound`` and the vehicle's declared ``pose_latency`` (a ``pose_age_bound``
below a declared ``pose_latency`` is raised to it, with one warning); H is the longest
the vehicle can hold one command, its ``command_timeout`` T (the vehicle holds a command
at most T after it takes effect, then commands itself zero velocity, the braking the proof
assumes; a T below one control period is raised to one period in the rows, with one
warning). So a controller that stops commanding — starved, crashed, cut off — stays
inside the guarantee without having seen it happen: its last command is covered until the
vehicle's timeout ends it. Its own prediction models that timeout too. A command not
replaced within T is counted (``filter.late_holds``, the longest gap ``filter.max_hold``;
WARN): the vehicle braked on its own, which is inside the guarantee as long as it honours
its declared timeout. The tube is the
step's that holds the instant the command takes effect, shrunk by ρ_i. /diagnostics shows
the own vehicle's tracking error τ_i|v_i| against its bound (``vehicle.tracking_error``,
``vehicle.tracking_bound``) and goes WARN when a measurement leaves it (the vehicle is not
behaving as declared): the controller flies on with the declared bounds (nothing better is
known), and the guarantee is void until the block is fixed — stop the team (/team/stop) or
re-identify the vehicle. What the rows cannot see: a latency that varies (they assume the
declared one, constant), a vehicle that holds a command longer than its declared
``command_timeout``, a driver's delay between sampling and stamping.

**Time base.** Step k is the ROS time S + τ_k, S the flight's start on
/team/flight_start (latched; published by the planner's /team/start for a real flight,
by the simulator for a simulated one; frame_id = the plan id). A start for another plan
id is refused (logged, ``dropped.other_plan_start``); a start that comes before the
plan is kept until the plan of that id is in; poses that overtake the start are kept
(EARLY_POSES) and used once it is in (poses before the plan are not: nothing says they
belong to it). Before the start nothing is commanded (with ``hover_before_start``, zero
velocity at the control period, for drivers that want a setpoint stream before they
switch mode).

**Lockstep** (``lockstep: true``, the simulator in lockstep): step k (the nearest step
of the stamp) is commanded once the poses of every member for step k are in, so a
flight is deterministic. **Realtime** (``lockstep: false``, real UAVs): a pose stamped
in [S + τ_k, S + τ_k+1) commands step k at once (if not yet commanded) from the newest
pose of every member, and a timer on this node's clock (TICKS_PER_PERIOD per control
period) commands a step no pose has triggered FALLBACK_AFTER periods after its stamp:
poses arrive at their own rates, members apart. The filter is the lead-point filter above,
with one age per member.

**Lost tracking** (realtime). A member whose newest pose is older than
``lost_timeout`` is lost: its own controller commands zero velocity; the others keep
γ from its last known position inflated by r_j times its age (its ages entry grows),
and say so in /diagnostics (``lost``; level WARN) and once in the log.

**End and stop.** After the horizon (realtime) every controller commands zero velocity
at the control period (hover: PX4 offboard mode needs a continuous setpoint stream).
/team/stopped (latched; the planner's /team/stop) makes the controller command zero
velocity at once and for good, whatever the plan, also when it starts after the stop.

Poses come from each member's /<name>/pose (``pose_source: members``, as real UAVs
publish them; best effort by default, ``pose_qos``; frame ``pose_frame``, which the
commands carry too) or from the simulator's /team/poses, one PoseArray per step
(``pose_source: team``: m deliveries per step instead of m²). Bad poses (NaN/inf, another
frame, a member not in the plan) are dropped and counted on /diagnostics, never used.
A new plan (other plan id) is taken whole: gains, roster, grid, filter and start switch
together.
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
from team_control.contract.units import nanoseconds, pose_problem, Units
from team_control.control.core import ControllerCore
from team_control.control.decision import needs_velocity
from team_control.control.settings import ControllerSettings, TICKS_PER_PERIOD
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

    def log(self, level: str, text: str) -> None:
        """Log ``text`` at ``level``."""
        # one call site per severity: rclpy keys a logger's context on the caller's line and
        # refuses another severity from the same line ("Logger severity cannot be changed")
        logger = self.get_logger()
        if level == 'error':
            logger.error(text)
        elif level == 'warning':
            logger.warning(text)
        else:
            logger.info(text)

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

    def say_once(self, key: str, level: str, text: str) -> None:
        """Log ``text`` at ``level`` the first time ``key`` comes up (per plan)."""
        self.core.say_once(key, level, text)

    @property
    def said(self) -> set[str]:
        """Return the keys said once (per plan)."""
        return self.core.said

    def now_ns(self) -> int:
        """Return this node's clock (ROS time) in nanoseconds."""
        return self.get_clock().now().nanoseconds

    # plan ------------------------------------------------------------------------------

    def on_gains(self, msg: Float64MultiArray) -> None:
        """Take a new plan whole (gains, roster, grid), or reject a malformed one."""
        try:
            plan = decode_gains(msg)
        except PlanMessageError as error:
            self.core.dropped['bad_plan'] += 1
            self.get_logger().error(f'ignoring a malformed gains message: {error}')
            return
        core = self.core
        if plan.member != self.member or (core.plan is not None
                                          and plan.info.plan_id == core.plan.info.plan_id):
            core.take_plan(plan)        # refused (counted, logged) or the plan in use
            return
        self.subscribe(plan)
        if not self.lockstep:
            if self.tick_timer is not None:
                self.destroy_timer(self.tick_timer)
            period_s = Units.of(plan.info, plan.gains.n).period_ns / 1e9
            self.tick_timer = self.create_timer(period_s / TICKS_PER_PERIOD, self.tick)
        core.take_plan(plan)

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
            self.core.dropped['bad_plan'] += 1
            self.get_logger().error(f'ignoring a malformed tube message: {error}')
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
        msg = cdr.decode(raw, 'geometry_msgs/msg/PoseStamped')
        problem = pose_problem(msg, self.frame)
        core = self.core
        if problem is not None:
            core.dropped[problem] += 1
            if problem == 'wrong_frame':
                core.say_once('wrong_frame', 'warning',
                              f'a pose of {name} in frame {msg.header.frame_id!r}, expected '
                              f'{self.frame!r} (parameter pose_frame): dropped (counted as '
                              'dropped.wrong_frame; logged once)')
            return
        held = core.usable()
        if held is not None:
            core.pose(held, name, nanoseconds(msg.header.stamp), held.units.position(msg.pose))

    def on_velocity(self, name: str, raw: bytes) -> None:
        """Take one member's velocity (/<name>/velocity, TwistStamped in m/s), as CDR bytes."""
        core = self.core
        try:
            stamp_ns, frame, linear = cdr.twist_stamped_linear(raw)
        except ValueError:
            core.dropped['bad_velocity'] += 1
            return
        if frame != self.frame:
            core.dropped['wrong_frame'] += 1
            return
        if not np.all(np.isfinite(linear)):
            core.dropped['not_finite'] += 1
            return
        held = core.usable()
        if held is not None:
            core.velocity(held, name, stamp_ns, held.units.control_of(linear))

    def on_team_poses(self, raw: bytes) -> None:
        """Take every member's pose in roster order (pose_source: team), as CDR bytes."""
        stamp_ns, frame, metres = cdr.pose_array_positions(raw)
        core = self.core
        if frame != self.frame:
            core.dropped['wrong_frame'] += 1
            return
        held = core.usable()
        if held is None:
            return
        if len(metres) != len(held.book.roster):
            core.dropped['unknown_member'] += 1
            return
        X = held.units.positions(metres)
        if not np.isfinite(X).all():
            core.dropped['not_finite'] += 1
            return
        core.team(held, stamp_ns, X)

    # time ------------------------------------------------------------------------------

    def tick(self) -> None:
        """Realtime, TICKS_PER_PERIOD times per control period: the core's timer rules."""
        self.core.tick()

    def command(self, step: int) -> None:
        """Send u_i for ``step`` once its positions are known (the core's rule)."""
        self.core.command(step)

    def publish_diagnostics(self) -> None:
        """Publish the plan in use, commands sent, the filter's counters and dropped poses."""
        warn, message, values = controller_status(self.core)
        self.diag_pub.publish(diagnostic_array(f'{self.get_fully_qualified_name()}: controller',
                                               self.member, WARN if warn else OK, message,
                                               values, self.get_clock().now().to_msg()))

    # the hold the next command's rows allow for ------------------------------------------

    def hold(self) -> float:
        """Return the hold H [plan time] the next command's rows allow for (§6)."""
        seat, units = self.core.seat, self.core.units
        if seat is None:
            return units.dt if self.lockstep and units is not None else 0.0
        return seat.hold()


def main(args: list[str] | None = None) -> None:
    """Run one member's controller until shut down."""
    run(UavController, 'uav_controller', args)


if __name__ == '__main__':
    main()
