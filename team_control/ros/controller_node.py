"""
Executable ``uav_controller``: one member's controller, one process per member.

    ros2 run team_control uav_controller --ros-args -r __ns:=/uav2 -p member:=uav2

On step k it computes the LQ command ū_i = −(K_k[i] X_k + k_k[i]) (its own rows of the
gains, from /<member>/gains) from the latest positions X_k of every member and publishes
a TwistStamped on /<member>/cmd_vel stamped with step k's stamp. Full-state feedback,
computed locally: the member needs every member's pose (docs/paper-notes.md §5).

**Safety filter.** When the plan says ``safety=barrier`` (its label, plan_info.py) the
command published is not ū_i but the member's own
:class:`~team_control.numerics.safety_filter.SafetyFilter` answer, called exactly as
``simulate`` calls it (``TeamSafety.team_command``): ``command(X_k (m, n), ū_i, h_k,
TubeStep(centers[k], whiten[k]), margin)``, with the tube's step midpoints and ends from
/team/tube (latched). The filter is built once per plan, and only once the tube and the
gains of the *same* plan id are both in; until then the controller does not command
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

**Pose age bound** (``pose_age_bound``, seconds of flight time). The filter's pair rows
are exact when every member filters from the same, current X_k (lockstep). A pose
that is ``a`` old may be off by r_j·a (r_j the member's speed limit); the filter then
replaces γ by γ + (r_i + r_j)·margin in b_ij with margin = a / time_scale (plan time),
safety-notes.md §2. The margin used on step k is ``pose_age_bound`` (0, the default:
0 in lockstep, one control period otherwise), and without lockstep the larger of that
and the actual age of the oldest pose used, relative to step k's stamp. Known limit
(test/test_safety_flight.py): this inflation of γ is not a proof for perturbed
positions. The direction of d_ij is off by up to δ/|d_ij|, δ = (r_i + r_j)·a, so a member
can approach faster than its row allows, by up to δ·|u_i|/|d_ij|; and within γ + δ the
rows (b_ij = 0) only forbid approaching in the member's own view: the true distance can
drop below γ (counterexamples there: 0.88 γ at a = one control period). Lockstep
(margin 0) is exact.

Poses come from each member's /<name>/pose (``pose_source: members``, as real UAVs
publish them) or from the simulator's /team/poses, one PoseArray per step
(``pose_source: team``: m deliveries per step instead of m²). With ``lockstep: true``
step k is commanded only once the poses of every member for step k are in, so a
lockstep flight is deterministic. Bad poses (NaN/inf, a frame other than ``world``,
a member not in the plan) are dropped and counted on /diagnostics, never used. A new
plan (other plan id) is taken whole: gains, roster, grid and filter switch together.
"""

from __future__ import annotations

from collections import Counter, deque
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from team_control.numerics.safety_filter import FilterResult, SafetyFilter, TubeStep
from team_control.ros import topics, wire
from team_control.ros.conversions import nanoseconds, pose_problem, Units
from team_control.ros.diagnostics import diagnostic_array, OK, WARN
from team_control.ros.names import POSE_SOURCES
from team_control.ros.node_main import NodeExit, run
from team_control.ros.plan_codec import (decode_gains, decode_tube, GainsMessage,
                                         PlanMessageError, TubeMessage)
from team_control.ros.plan_info import filter_settings

SOLVE_WINDOW = 1000
"""Filter calls over which /diagnostics gives the solve time median, p99 and max."""

NOT_BAD = ('before_plan', 'before_tube')
"""Dropped poses that are no fault of the sender: they came before the plan was complete."""


class FilterStats:
    """What one member's filter did on the steps of one plan (the /diagnostics counters)."""

    def __init__(self) -> None:
        """Start at zero."""
        self.active = 0
        self.max_deviation = 0.0
        self.relaxed = 0
        self.failures = 0
        self.exceptions = 0
        self.max_margin = 0.0
        self.solve_us: deque[float] = deque(maxlen=SOLVE_WINDOW)
        self.runs: list[list[int]] = []
        """The steps on which the filter changed the command, as [first, last] runs."""

    def note_active(self, step: int) -> None:
        """Add ``step`` to the active runs (steps come in increasing order)."""
        if self.runs and self.runs[-1][1] == step - 1:
            self.runs[-1][1] = step
        elif not self.runs or self.runs[-1][1] < step:
            self.runs.append([step, step])

    def record(self, result: FilterResult, u_lq: np.ndarray, seconds: float,
               margin: float) -> None:
        """Count one filter call (as FilterLog.record does in ``simulate``)."""
        self.active += bool(result.active)
        self.relaxed += bool(result.relaxed)
        self.failures += bool(result.failed)
        self.max_deviation = max(self.max_deviation,
                                 float(np.linalg.norm(result.u - u_lq)))
        self.max_margin = max(self.max_margin, margin)
        self.solve_us.append(seconds * 1e6)

    def values(self) -> dict[str, object]:
        """Return the counters as /diagnostics key/values."""
        out: dict[str, object] = {
            'filter.active_steps': self.active, 'filter.max_deviation': self.max_deviation,
            'filter.relaxed_steps': self.relaxed, 'filter.qp_failures': self.failures,
            'filter.exceptions': self.exceptions, 'filter.max_margin': self.max_margin,
            'filter.solve_us.samples': len(self.solve_us),
            'filter.active_runs': ','.join(f'{a}-{b}' for a, b in self.runs)}
        if self.solve_us:
            window = np.array(self.solve_us)
            out.update({'filter.solve_us.median': float(np.median(window)),
                        'filter.solve_us.p99': float(np.percentile(window, 99)),
                        'filter.solve_us.max': float(window.max())})
        return out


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
        self.latest_steps = np.full(len(roster), -1)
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
        self.latest[i], self.have_latest[i], self.latest_steps[i] = x, True, step
        return True

    def add_all(self, step: int, X: np.ndarray) -> None:
        """Store every member's position (m, n) at ``step``."""
        positions, present = self._slot(step)
        positions[:], present[:] = X, True
        self.latest[:], self.have_latest[:], self.latest_steps[:] = X, True, step

    def complete(self, step: int) -> np.ndarray | None:
        """Return the stacked positions of ``step`` if every member's is in, else None."""
        slot = self.by_step.get(step)
        if slot is None or not slot[1].all():
            return None
        return slot[0].ravel()

    def newest(self) -> np.ndarray | None:
        """Return the stacked latest position of every member, or None while one is missing."""
        return self.latest.ravel() if self.have_latest.all() else None

    def oldest_step(self) -> int:
        """Return the step of the oldest of the latest positions (what :meth:`newest` mixes)."""
        return int(self.latest_steps.min())


class UavController(Node):
    """Computes and publishes one member's velocity command at every control step."""

    def __init__(self, **kwargs) -> None:
        """Declare parameters; wait for the plan on /<member>/gains and /team/tube."""
        super().__init__('uav_controller', **kwargs)
        self.declare_parameter('member', '', ParameterDescriptor(
            description="this member's name in the plan, e.g. uav2 (default: the namespace)",
            read_only=True))
        self.declare_parameter('pose_source', 'members', ParameterDescriptor(
            description="'members': every /<name>/pose; 'team': the simulator's /team/poses",
            read_only=True))
        self.declare_parameter('lockstep', False, ParameterDescriptor(
            description="command step k only once every member's pose of step k has arrived"))
        self.declare_parameter('pose_age_bound', 0.0, ParameterDescriptor(
            description='seconds (flight time): how old the positions the safety filter uses '
                        'may be; the filter keeps gamma + (r_i + r_j) * bound / time_scale. '
                        '0: 0 with lockstep, one control period without (then the actual age '
                        'of the oldest pose used counts if larger)', read_only=True))
        self.declare_parameter('publish_nominal', False, ParameterDescriptor(
            description='also publish the LQ command on /<member>/cmd_vel_nominal on the steps '
                        'where the safety filter changed it (one more message on those steps; '
                        'the active steps are in /diagnostics filter.active_runs anyway)',
            read_only=True))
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
        self.pose_age_bound = float(self.get_parameter('pose_age_bound').value)
        if not self.pose_age_bound >= 0.0:
            raise NodeExit(2, f'parameter pose_age_bound must be >= 0 seconds, got '
                              f'{self.pose_age_bound!r}')

        self.plan: GainsMessage | None = None
        self.units: Units | None = None
        self.book: PoseBook | None = None
        self.tube: TubeMessage | None = None
        self.safety: SafetyFilter | None = None
        self.centers: np.ndarray | None = None
        self.whiten: np.ndarray | None = None
        self.h: np.ndarray | None = None
        self.ready = False
        self.age_bound_s = 0.0
        self.stats = FilterStats()
        self.last_step = -1
        self.final_commanded = False
        self.pose_subs = []
        self.sent: dict[int, bytes] = {}
        self.dropped: Counter[str] = Counter()
        self.commands = 0
        self.waiting_logged = False
        self.said: set[str] = set()

        self.cmd_pub = self.create_publisher(TwistStamped, topics.cmd_topic(self.member),
                                             topics.STATE)
        self.publish_nominal = bool(self.get_parameter('publish_nominal').value)
        self.nominal_pub = self.create_publisher(TwistStamped, topics.nominal_topic(self.member),
                                                 topics.STATE)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.DIAGNOSTICS_QOS)
        self.gains_sub = self.create_subscription(
            Float64MultiArray, topics.gains_topic(self.member), self.on_gains, topics.LATCHED)
        self.tube_sub = self.create_subscription(Float64MultiArray, topics.TUBE, self.on_tube,
                                                 topics.LATCHED)
        if self.pose_source == 'team':
            self.pose_subs = [self.create_subscription(PoseArray, topics.TEAM_POSES,
                                                       self.on_team_poses, topics.STATE,
                                                       raw=True)]
        self.create_timer(self.get_parameter('diagnostics_period').value, self.publish_diagnostics)
        self.get_logger().info(f'controller of {self.member}: waiting for the plan on '
                               f'{topics.gains_topic(self.member)}')

    def hot_subscriptions(self) -> list:
        """Return the subscriptions the lean loop serves: the poses and the plan."""
        return [*self.pose_subs, self.gains_sub, self.tube_sub]

    def say_once(self, key: str, level: str, text: str) -> None:
        """Log ``text`` at ``level`` the first time ``key`` comes up (per plan)."""
        if key in self.said:
            return
        self.said.add(key)
        # one call site per severity: rclpy keys a logger's context on the caller's line and
        # refuses another severity from the same line ("Logger severity cannot be changed")
        logger = self.get_logger()
        if level == 'error':
            logger.error(text)
        elif level == 'warning':
            logger.warning(text)
        else:
            logger.info(text)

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
        self.h = np.diff(plan.gains.t)
        self.age_bound_s = (self.pose_age_bound if self.pose_age_bound > 0.0 else
                            0.0 if self.lockstep else self.units.period_ns / 1e9)
        self.safety = self.centers = self.whiten = None
        self.ready = not plan.info.filtered
        self.stats = FilterStats()
        self.last_step, self.final_commanded = -1, False
        self.said.clear()
        self.sent.clear()
        if self.ready:
            self.log_taking()
        else:
            self.arm()
            if not self.ready:
                self.get_logger().info(
                    f'plan {plan.info.plan_id} flies with the safety filter: waiting for '
                    f'{topics.TUBE} of the same plan before commanding')

    def on_tube(self, msg: Float64MultiArray) -> None:
        """Keep the latest /team/tube; arm the filter if it belongs to the plan in use."""
        try:
            tube = decode_tube(msg)
        except PlanMessageError as error:
            self.dropped['bad_plan'] += 1
            self.get_logger().error(f'ignoring a malformed tube message: {error}')
            return
        if self.tube is not None and tube.info.plan_id == self.tube.info.plan_id:
            return
        self.tube = tube
        self.arm()

    def arm(self) -> None:
        """Build the plan's safety filter once its gains and its tube (same plan id) are in."""
        plan, tube = self.plan, self.tube
        if (self.ready or plan is None or tube is None
                or tube.info.plan_id != plan.info.plan_id):
            return
        try:
            settings = filter_settings(plan.info)
            centers, whiten = tube.filter_steps()
            if centers.shape[0] != plan.info.steps or centers.shape[2] != self.units.n:
                raise PlanMessageError(f'tube has {centers.shape[0]} steps in R^'
                                       f'{centers.shape[2]}, the gains {plan.info.steps} in '
                                       f'R^{self.units.n}')
        except PlanMessageError as error:
            self.dropped['bad_plan'] += 1
            self.get_logger().error(f'cannot fly plan {plan.info.plan_id} with its safety '
                                    f'filter: {error}')
            return
        self.safety = SafetyFilter(plan.gains.index, settings)
        self.centers, self.whiten = centers, whiten
        self.ready = True
        self.log_taking()

    def log_taking(self) -> None:
        """Say that the plan is taken and commands will go out (``fly`` waits for this line)."""
        info = self.plan.info
        safety = (f'safety filter barrier (max speed {self.safety.r:g}, pose age bound '
                  f'{self.age_bound_s:g} s)' if self.safety is not None else 'no safety filter')
        self.get_logger().info(
            f'taking plan {info.plan_id} ({info.scenario}, {len(info.members)} members, '
            f'{info.steps} steps of {self.units.period_ns / 1e9:g} s, '
            f'poses from {"/team/poses" if self.pose_source == "team" else "/<member>/pose"}, '
            f'{safety})')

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
        if not self.ready:
            self.dropped['before_tube'] += 1
            self.say_once('before_tube', 'info',
                          f'poses arrive but the safety filter of plan {self.plan.info.plan_id} '
                          f'has no {topics.TUBE} of that plan yet: not commanding')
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
        u_lq = self.plan.gains.command(step, X)
        result = None if self.safety is None else self.filtered(step, X, u_lq)
        u = u_lq if result is None else result.u
        stamp = wire.stamp(self.units.stamp_ns(step))
        msg = wire.encode(self.units.command(u, stamp))
        self.cmd_pub.publish(msg)
        if result is not None and result.active and self.publish_nominal:
            self.nominal_pub.publish(wire.encode(self.units.command(u_lq, stamp)))
        self.sent[step] = msg
        for old in [s for s in self.sent if s < step - 8]:
            del self.sent[old]
        self.commands += 1
        self.last_step = step
        if step == self.units.steps - 1:
            self.final_commanded = True
            self.publish_diagnostics()      # the totals, right after the final step

    def margin(self, step: int) -> float:
        """Return the filter's pose-age margin for ``step`` in plan time (module docstring)."""
        age_s = self.age_bound_s
        if not self.lockstep:
            oldest = self.book.oldest_step()
            age_s = max(age_s, (self.units.stamp_ns(step) - self.units.stamp_ns(oldest)) / 1e9)
        return age_s / self.units.time_scale

    def filtered(self, step: int, X: np.ndarray, u_lq: np.ndarray) -> FilterResult:
        """
        Return the filter's answer for ``step`` (as ``simulate`` asks it), counted.

        Never raises: an exception or a non-finite command gives u = 0, ``failed``.
        """
        n = self.units.n
        margin = self.margin(step)
        start = time.perf_counter()
        try:
            result = self.safety.command(X.reshape(-1, n), u_lq, float(self.h[step]),
                                         TubeStep(self.centers[step], self.whiten[step]), margin)
            if np.shape(result.u) != (n,) or not np.all(np.isfinite(result.u)):
                raise FloatingPointError(f'the filter answered a non-finite command {result.u}')
        except Exception as error:      # noqa: B902 - whatever the solver does, fly on
            seconds = time.perf_counter() - start
            result = FilterResult(u=np.zeros(n), active=True, failed=True)
            self.stats.exceptions += 1
            self.say_once(f'exception:{type(error).__name__}', 'error',
                          f'step {step}: the safety filter raised {type(error).__name__}: '
                          f'{error}; commanding zero velocity (counted as qp_failures; '
                          'logged once)')
        else:
            seconds = time.perf_counter() - start
            if result.failed:
                self.say_once('qp_failed', 'warning',
                              f'step {step}: the safety QP gave no solution; commanding zero '
                              'velocity (counted as qp_failures on /diagnostics; logged once)')
        self.stats.record(result, u_lq, seconds, margin)
        if result.active:
            self.stats.note_active(step)
        return result

    def publish_diagnostics(self) -> None:
        """Publish the plan in use, commands sent, the filter's counters and dropped poses."""
        info = self.plan.info if self.plan else None
        values = {'member': self.member, 'plan_id': info.plan_id if info else '',
                  'commands': self.commands, 'step': self.last_step,
                  'steps': info.steps if info else 0, 'final': self.final_commanded,
                  'lockstep': self.lockstep, 'pose_source': self.pose_source,
                  'safety_filter': info.safety if info else '',
                  'pose_age_bound_s': self.age_bound_s}
        if self.safety is not None:
            values.update(self.stats.values())
        values.update({f'dropped.{reason}': count
                       for reason, count in sorted(self.dropped.items())})
        bad = sum(c for r, c in self.dropped.items() if r not in NOT_BAD)
        problems = []
        if self.stats.failures:
            problems.append(f'{self.stats.failures} QP failures (zero velocity)')
        if self.stats.relaxed:
            problems.append(f'containment relaxed on {self.stats.relaxed} steps')
        if bad:
            problems.append(f'{bad} bad messages dropped')
        level = WARN if not self.ready or problems else OK
        state = ('waiting for the plan' if self.plan is None else
                 'waiting for the tube' if not self.ready else
                 'final step commanded' if self.final_commanded else 'commanding')
        self.diag_pub.publish(diagnostic_array(f'{self.get_fully_qualified_name()}: controller',
                                               self.member, level, '; '.join([state] + problems),
                                               values, self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    """Run one member's controller until shut down."""
    run(UavController, 'uav_controller', args)


if __name__ == '__main__':
    main()
