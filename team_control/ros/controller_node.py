"""
Executable ``uav_controller``: one member's controller, one process per member.

    ros2 run team_control uav_controller --ros-args -r __ns:=/uav2 -p member:=uav2

On step k it commands u_i = −(K_k[i] X_k + k_k[i]) (its own rows of the gains, from
/<member>/gains) from the latest positions X_k of every member, and publishes a
TwistStamped on /<member>/cmd_vel stamped with step k's stamp. Full-state feedback,
computed locally: the member needs every member's pose (docs/paper-notes.md §5).

Poses come from each member's /<name>/pose (``pose_source: members``, as real UAVs
publish them) or from the simulator's /team/poses, one PoseArray per step
(``pose_source: team``: m deliveries per step instead of m²). With ``lockstep: true``
step k is commanded only once the poses of every member for step k are in, so a
lockstep flight is deterministic. Bad poses (NaN/inf, a frame other than ``world``,
a member not in the plan) are dropped and counted on /diagnostics, never used. A new
plan (other plan id) is taken whole: gains, roster and grid switch together.
"""

from __future__ import annotations

from collections import Counter

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from team_control.ros import topics, wire
from team_control.ros.conversions import nanoseconds, pose_problem, Units
from team_control.ros.diagnostics import diagnostic_array, OK, WARN
from team_control.ros.names import POSE_SOURCES
from team_control.ros.node_main import NodeExit, run
from team_control.ros.plan_codec import decode_gains, GainsMessage, PlanMessageError


class PoseBook:
    """Positions of the members (plan units) for the last few steps, and the latest ones."""

    def __init__(self, roster: tuple[str, ...], n: int, keep: int = 8) -> None:
        """Start empty for ``roster`` in R^n; keep the last ``keep`` steps."""
        self.roster = roster
        self.index = {name: i for i, name in enumerate(roster)}
        self.n = n
        self.keep = keep
        self.by_step: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.latest = np.zeros((len(roster), n))
        self.have_latest = np.zeros(len(roster), dtype=bool)
        self.latest_step = -1

    def _slot(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m, n) and presence mask (m,) of ``step``, dropping steps too old."""
        slot = self.by_step.get(step)
        if slot is None:
            slot = self.by_step[step] = (np.zeros((len(self.roster), self.n)),
                                         np.zeros(len(self.roster), dtype=bool))
            if len(self.by_step) > self.keep:
                del self.by_step[min(self.by_step)]
        self.latest_step = max(self.latest_step, step)
        return slot

    def add(self, name: str, step: int, x: np.ndarray) -> bool:
        """Store member ``name``'s position at ``step``; False for a member not in the roster."""
        i = self.index.get(name)
        if i is None:
            return False
        positions, present = self._slot(step)
        positions[i], present[i] = x, True
        self.latest[i], self.have_latest[i] = x, True
        return True

    def add_all(self, step: int, X: np.ndarray) -> None:
        """Store every member's position (m, n) at ``step``."""
        positions, present = self._slot(step)
        positions[:], present[:] = X, True
        self.latest[:], self.have_latest[:] = X, True

    def complete(self, step: int) -> np.ndarray | None:
        """Return the stacked positions of ``step`` if every member's is in, else None."""
        slot = self.by_step.get(step)
        if slot is None or not slot[1].all():
            return None
        return slot[0].ravel()

    def newest(self) -> np.ndarray | None:
        """Return the stacked latest position of every member, or None while one is missing."""
        return self.latest.ravel() if self.have_latest.all() else None


class UavController(Node):
    """Computes and publishes one member's velocity command at every control step."""

    def __init__(self, **kwargs) -> None:
        """Declare parameters; wait for the plan on /<member>/gains."""
        super().__init__('uav_controller', **kwargs)
        self.declare_parameter('member', '', ParameterDescriptor(
            description="this member's name in the plan, e.g. uav2 (default: the namespace)",
            read_only=True))
        self.declare_parameter('pose_source', 'members', ParameterDescriptor(
            description="'members': every /<name>/pose; 'team': the simulator's /team/poses",
            read_only=True))
        self.declare_parameter('lockstep', False, ParameterDescriptor(
            description="command step k only once every member's pose of step k has arrived"))
        self.declare_parameter('diagnostics_period', 1.0, ParameterDescriptor(
            description='seconds between /diagnostics messages'))
        self.member = self.get_parameter('member').value or self.get_namespace().strip('/')
        if not self.member or '/' in self.member:
            raise NodeExit(2, 'parameter member is empty: give -p member:=NAME')
        self.pose_source = self.get_parameter('pose_source').value
        if self.pose_source not in POSE_SOURCES:
            raise NodeExit(2, f'parameter pose_source must be one of {POSE_SOURCES}, '
                              f'got {self.pose_source!r}')
        self.lockstep = bool(self.get_parameter('lockstep').value)

        self.plan: GainsMessage | None = None
        self.units: Units | None = None
        self.book: PoseBook | None = None
        self.pose_subs = []
        self.sent: dict[int, bytes] = {}
        self.dropped: Counter[str] = Counter()
        self.commands = 0
        self.waiting_logged = False

        self.cmd_pub = self.create_publisher(TwistStamped, topics.cmd_topic(self.member),
                                             topics.STATE)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.DIAGNOSTICS_QOS)
        self.gains_sub = self.create_subscription(
            Float64MultiArray, topics.gains_topic(self.member), self.on_gains, topics.LATCHED)
        if self.pose_source == 'team':
            self.pose_subs = [self.create_subscription(PoseArray, topics.TEAM_POSES,
                                                       self.on_team_poses, topics.STATE,
                                                       raw=True)]
        self.create_timer(self.get_parameter('diagnostics_period').value, self.publish_diagnostics)
        self.get_logger().info(f'controller of {self.member}: waiting for the plan on '
                               f'{topics.gains_topic(self.member)}')

    def hot_subscriptions(self) -> list:
        """Return the subscriptions the lean loop serves: the poses and the plan."""
        return [*self.pose_subs, self.gains_sub]

    # plan ----------------------------------------------------------------------------

    def on_gains(self, msg: Float64MultiArray) -> None:
        """Take a new plan whole (gains, roster, grid), or reject a malformed one."""
        try:
            plan = decode_gains(msg)
        except PlanMessageError as error:
            self.dropped['bad_plan'] += 1
            self.get_logger().error(f'ignoring a malformed gains message: {error}')
            return
        if plan.member != self.member:
            self.dropped['bad_plan'] += 1
            self.get_logger().error(f'ignoring gains of {plan.member} on my topic')
            return
        if self.plan is not None and plan.info.plan_id == self.plan.info.plan_id:
            return
        n = plan.gains.K.shape[1]
        roster = plan.info.members
        if self.book is None or self.book.roster != roster:
            if self.pose_source == 'members':
                for sub in self.pose_subs:
                    self.destroy_subscription(sub)
                self.pose_subs = [self.create_subscription(
                    PoseStamped, topics.pose_topic(name),
                    lambda raw, name=name: self.on_pose(name, raw), topics.STATE, raw=True)
                    for name in roster]
        self.plan, self.units = plan, Units.of(plan.info, n)
        self.book = PoseBook(roster, n)
        self.sent.clear()
        self.get_logger().info(
            f'taking plan {plan.info.plan_id} ({plan.info.scenario}, {len(roster)} members, '
            f'{plan.info.steps} steps of {self.units.period_ns / 1e9:g} s, '
            f'poses from {"/team/poses" if self.pose_source == "team" else "/<member>/pose"})')

    # poses ---------------------------------------------------------------------------

    def _usable(self, stamp_ns: int) -> int | None:
        """Return the step of a pose stamped ``stamp_ns``, or None (counted) if unusable."""
        if self.plan is None:
            self.dropped['before_plan'] += 1
            if not self.waiting_logged:
                self.waiting_logged = True
                self.get_logger().info('poses arrive but no plan yet: waiting for '
                                       f'{topics.gains_topic(self.member)}')
            return None
        step = self.units.step_of_ns(stamp_ns)
        if not 0 <= step <= self.units.steps:
            self.dropped['outside_horizon'] += 1
            return None
        return step

    def on_pose(self, name: str, raw: bytes) -> None:
        """Take one member's pose (pose_source: members), as CDR bytes."""
        msg = wire.decode(raw, 'geometry_msgs/msg/PoseStamped')
        problem = pose_problem(msg)
        if problem is not None:
            self.dropped[problem] += 1
            return
        step = self._usable(nanoseconds(msg.header.stamp))
        if step is None:
            return
        if not self.book.add(name, step, self.units.position(msg.pose)):
            self.dropped['unknown_member'] += 1
            return
        self.command(step)

    def on_team_poses(self, raw: bytes) -> None:
        """Take every member's pose in roster order (pose_source: team), as CDR bytes."""
        stamp_ns, frame, metres = wire.pose_array_positions(raw)
        if frame != topics.WORLD_FRAME:
            self.dropped['wrong_frame'] += 1
            return
        step = self._usable(stamp_ns)
        if step is None:
            return
        if len(metres) != len(self.book.roster):
            self.dropped['unknown_member'] += 1
            return
        X = self.units.positions(metres)
        if not np.isfinite(X).all():
            self.dropped['not_finite'] += 1
            return
        self.book.add_all(step, X)
        self.command(step)

    # command -------------------------------------------------------------------------

    def command(self, step: int) -> None:
        """Publish u_i for ``step`` once its positions are known (see the module docstring)."""
        if step >= self.units.steps:
            return
        if step in self.sent:
            if self.lockstep:
                self.cmd_pub.publish(self.sent[step])   # the simulator asked again
            return
        X = self.book.complete(step) if self.lockstep else self.book.newest()
        if X is None or (not self.lockstep and step < self.book.latest_step):
            return
        u = self.plan.gains.command(step, X)
        msg = wire.encode(self.units.command(u, wire.stamp(self.units.stamp_ns(step))))
        self.cmd_pub.publish(msg)
        self.sent[step] = msg
        for old in [s for s in self.sent if s < step - 8]:
            del self.sent[old]
        self.commands += 1

    def publish_diagnostics(self) -> None:
        """Publish the plan in use, commands sent and dropped poses by reason."""
        values = {'member': self.member, 'plan_id': self.plan.info.plan_id if self.plan else '',
                  'commands': self.commands, 'lockstep': self.lockstep,
                  'pose_source': self.pose_source}
        values.update({f'dropped.{reason}': count
                       for reason, count in sorted(self.dropped.items())})
        bad = sum(c for r, c in self.dropped.items() if r not in ('before_plan',))
        level = WARN if self.plan is None or bad else OK
        message = ('waiting for the plan' if self.plan is None else
                   f'{bad} bad pose messages dropped' if bad else 'commanding')
        self.diag_pub.publish(diagnostic_array(f'{self.get_fully_qualified_name()}: controller',
                                               self.member, level, message, values,
                                               self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    """Run one member's controller until shut down."""
    run(UavController, 'uav_controller', args)


if __name__ == '__main__':
    main()
