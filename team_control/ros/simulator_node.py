"""
Executable ``kinematic_simulator``: integrates x_i' = u_i and publishes poses and /clock.

    ros2 run team_control kinematic_simulator --ros-args -p scenario:=config/paper_fig1.yaml

It waits for the plan on /team/tube (for its plan id), for a command publisher of every
member, for every member's controller (the node in namespace /<member>) to subscribe to
/team/poses or to its own /<member>/pose (else the first steps' poses would reach
nobody and be sent again after ``resend_period``), with ``wait_for_controllers`` for
every controller to say on /diagnostics that it holds the plan, and for the nodes of
``wait_for_subscribers`` (the recorder's handshake) and for the nodes of
``wait_for_status_readers`` to subscribe to /team/flight_status (fly's own node, which
would otherwise miss a short flight); then it fixes the flight's start S and
publishes it latched on /team/flight_start (std_msgs/Header: stamp S, frame_id the plan
id), the same message the planner's /team/start publishes for a real flight, so the
controllers map stamps to steps the same way in both. Lockstep: S = ``start_time`` on
its /clock (default 0). Realtime: S = its ROS clock (wall time) + ``start_lead``; the
ticks keep to the schedule S + τ_k on wall time.

From the scenario's starts it publishes, for every step k, /clock (S + τ_k, flight time
τ_k = time_scale·(t_k − t0)), /<member>/pose (PoseStamped, ``world``, metres, stamped
S + τ_k; to the topics somebody subscribes to) and /team/poses (all members, one
PoseArray), then integrates
X_{k+1} with the members' commands held over the step by its team model (a
:class:`team_control.numerics.world.team_model.TeamModel` backend: ``kinematic``, X + h U, the
integrator the offline ``simulate`` steps), and keeps the safety watch of
:mod:`team_control.numerics.safety.watch` (the one ``simulate``'s metrics use): the node is a
shell over both. It publishes its state on /team/flight_status (latched;
:mod:`team_control.contract.flight_status`): waiting, flying (with the step), done or
failed — what ``fly`` follows.

``mode: lockstep``: step k is integrated only once every member's command stamped τ_k
has arrived, so a flight is deterministic and equals ``simulate`` to rounding; the
current poses are sent again while a command is missing, and the flight stops with an
error after ``stall_timeout`` seconds without one. ``mode: realtime``: one step per
control period of wall time, the last command of each member held, but at most
``command_timeout`` of flight time from the step it first flew (whole steps: floor(T/h)
of them, T ≥ one control period h), then replaced by zero velocity until the member's
next command — the vehicle's own braking, which the controllers' rows allow for when they
are given the same ``command_timeout`` (docs/safety.md §6; ``fly`` gives both the same);
late ticks and commands missing at their tick are counted on /diagnostics together with
the pose → command latency.

The node integrates, watches and publishes; the rules of when (the start S, the wait, the
lockstep gate, the realtime ticks and held commands, the stall) are
:class:`~team_control.rig.simulator_core.SimulatorCore`'s, tested on a fake clock
(test/rig/).
"""

from __future__ import annotations

from collections.abc import Callable
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
import numpy as np
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray, Header
from team_control.contract import cdr
from team_control.contract import flight_status
from team_control.contract.node_parameters import SIMULATOR
from team_control.contract.plan_info import PlanInfo
from team_control.contract.units import Units
from team_control.errors import PlanMessageError
from team_control.errors import ScenarioError
from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.safety.watch import SafetyWatch
from team_control.numerics.tube.build import build_tube
from team_control.numerics.world.mujoco_team import MujocoTeam
from team_control.numerics.world.team_model import team_model, TeamModel
from team_control.numerics.world.wind import wind_of
from team_control.rig.simulator_core import SimulatorCore
from team_control.rig.simulator_settings import hold_steps, SimulatorSettings
from team_control.rig.simulator_status import simulator_status
from team_control.rig.start_wait import StartWait
from team_control.ros import topics
from team_control.ros.diagnostics import diagnostic_array, ERROR, OK, WARN
from team_control.ros.markers import flight_markers
from team_control.ros.node_main import finish, NodeExit, run
from team_control.ros.parameters import declare
from team_control.ros.stamps import time_msg
from team_control.ros.typed_node import TypedNode
from team_control.scenario import Scenario
from team_control.scenario_loader import load_scenario
from visualization_msgs.msg import MarkerArray

LEVELS = {'ok': OK, 'warn': WARN, 'error': ERROR}
"""The core's status levels as DiagnosticStatus levels."""


class KinematicSimulator(TypedNode):
    """The team's kinematics x_i' = u_i in lockstep or real time (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, load the scenario, wait for the controllers."""
        super().__init__('kinematic_simulator', **kwargs)
        params = declare(self, SIMULATOR)
        path = str(params['scenario'])
        try:
            self.scenario: Scenario = load_scenario(path)
        except ScenarioError as error:
            raise NodeExit(2, f'{path}: {error}') from None
        self.mode = str(params['mode'])
        sc = self.scenario
        hz = sc.horizon
        self.units = Units.of_scenario(sc)
        self.grid = hz.grid
        tube = build_tube(sc.ellipsoid, hz)
        # the markers use the tube at the grid times; the watch takes it at t_0, t_0 + h/2,
        # t_1, …, t_N and at the knots inside steps, where the filter holds (14)
        self.tube_q, self.tube_Q = tube.evaluate(hz.grid)
        self.watch = SafetyWatch.of_tube(tube, hz.grid, sc.dynamics)
        self.period = self.units.period_ns / 1e9
        try:
            steps = hold_steps(self.mode, float(params['command_timeout']), self.period)
        except ValueError as error:
            raise NodeExit(2, str(error)) from None
        self.wait = StartWait(sc.names, self.get_parameter('wait_for_subscribers').value,
                              self.get_parameter('wait_for_status_readers').value,
                              bool(self.get_parameter('wait_for_controllers').value))
        """What the start waits for (rig/start_wait.py)."""

        m = sc.m
        self.model: TeamModel = team_model(      # the same team model as simulate
            sc.starts, sc.flight.backend, dynamics=sc.dynamics, wind=wind_of(sc),
            t0=sc.horizon.t0, **sc.flight.backend_options(sc.horizon.t0))
        self.X = self.model.positions.ravel().copy()
        self.xs = [self.X.copy()]
        self.watch.start(self.model.positions)
        self.us: list[np.ndarray] = []
        self.core = SimulatorCore(self.units, sc.names, SimulatorSettings(
            mode=self.mode, hold_steps=steps, start_time=float(params['start_time']),
            start_lead=float(params['start_lead'])), self, self.now_ns)
        """The simulator's state machine without ROS (rig/simulator_core.py)."""
        self.arm_timer: Timer | None = None
        self.last_marker_step = -10 ** 9
        self.marker_every = max(1, int(round(self.get_parameter('marker_period').value
                                             / self.period)))
        self.exit_status = 0

        self.clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, topics.CLOCK_QOS)
        self.pose_pubs = [self.create_publisher(PoseStamped, topics.pose_topic(name), topics.STATE)
                          for name in sc.names]
        self.team_pub = self.create_publisher(PoseArray, topics.TEAM_POSES, topics.STATE)
        # a mujoco team's velocities: its controllers' lead points need them (§6)
        self.velocity_pubs = ([self.create_publisher(TwistStamped, topics.velocity_topic(name),
                                                     topics.STATE) for name in sc.names]
                              if sc.flight.backend == 'mujoco' and sc.safety.enabled else [])
        self.encode_team = cdr.PoseArrayEncoder(topics.WORLD_FRAME, self.scenario.m)
        """/team/poses as CDR bytes: encode_team(stamp ns, metres (m, 3), xyzw (m, 4))."""
        self.markers_pub = self.create_publisher(MarkerArray, topics.MARKERS, topics.MARKERS_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.DIAGNOSTICS_QOS)
        self.start_pub = self.create_publisher(Header, topics.FLIGHT_START, topics.LATCHED)
        self.status_pub = self.create_publisher(DiagnosticStatus, topics.FLIGHT_STATUS,
                                                topics.LATCHED)
        self.diag_sub = None
        if self.wait.reads_diagnostics:
            # their "every publisher matched" status (the recorder's), the controllers' plan
            self.diag_sub = self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                                     self.on_diagnostics, topics.DIAGNOSTICS_QOS)
        self.tube_sub = self.create_subscription(Float64MultiArray, topics.TUBE, self.on_tube,
                                                 topics.LATCHED)
        self.cmd_subs = [self.create_subscription(
            TwistStamped, topics.cmd_topic(name), self._command_callback(i),
            topics.STATE, raw=True) for i, name in enumerate(sc.names)]
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.wait_timer = self.create_timer(0.05, self.check_ready, clock=self.steady)
        self.create_timer(self.get_parameter('diagnostics_period').value,
                          self.publish_diagnostics, clock=self.steady)
        self.status_every = max(1, self.units.steps // flight_status.STATUS_EVERY)
        self.publish_status('waiting')
        self.get_logger().info(
            f'{sc.name}: {m} members, {hz.steps} steps of {self.period:g} s, {self.mode}; '
            f'waiting for {m} controllers'
            + (f' and {self.wait.wait_for}' if self.wait.wait_for else ''))

    @property
    def plan_id(self) -> str | None:
        """Return the plan id of /team/tube in use (None: none yet)."""
        return self.core.plan_id

    @property
    def step(self) -> int:
        """Return the step whose poses are out."""
        return self.core.step

    @property
    def started(self) -> bool:
        """Return whether S is fixed and step 0 is out."""
        return self.core.started

    @property
    def finished(self) -> bool:
        """Return whether the final step's poses are out."""
        return self.core.finished

    @property
    def start_ns(self) -> int:
        """Return the flight start S (ROS time, ns)."""
        return self.core.start_ns

    @property
    def started_wall(self) -> float:
        """Return when the flight (realtime: its ticks) started, steady seconds."""
        return self.core.started_wall

    @property
    def last_missing(self) -> set[str] | None:
        """Return what the start waited for at the last look (None: no look yet)."""
        return self.core.last_missing

    def now_ns(self) -> int:
        """Return this node's clock (ROS time) in nanoseconds."""
        return self.get_clock().now().nanoseconds

    def hot_subscriptions(self) -> list[Subscription]:
        """
        Return the subscriptions the lean loop drains: every member's commands.

        Before the start also /diagnostics: the awaited nodes' status must not wait for
        the executor's turn (every ``spin_period``) behind the others'.
        """
        if self.diag_sub is not None and not self.started:
            return [*self.cmd_subs, self.diag_sub]
        return self.cmd_subs

    # start -------------------------------------------------------------------------

    def on_tube(self, msg: Float64MultiArray) -> None:
        """Note the plan id of /team/tube; a new plan mid-flight gets the same start."""
        try:
            info, _ = PlanInfo.parse(msg.layout.dim[0].label if msg.layout.dim else '')
        except PlanMessageError as error:
            self.get_logger().error(f'ignoring a malformed {topics.TUBE}: {error}')
            return
        self.core.take_plan(info)

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Note the awaited nodes that say every publisher they need is matched."""
        for status in msg.status:
            self.wait.note_status(status.name, status.hardware_id,
                                  [(kv.key, kv.value) for kv in status.values])

    def publish_status(self, state: str, reason: str = '') -> None:
        """Publish /team/flight_status (latched): the state, the step, the timings."""
        flying, waited = self.core.timings()
        extra = {'min_separation': repr(float(self.watch.min_distance)),
                 'max_containment': repr(float(self.watch.max_containment))}
        self.status_pub.publish(flight_status.encode(flight_status.FlightStatus(
            state=state, plan_id=self.plan_id or '', step=self.step, steps=self.units.steps,
            mode=self.mode, start_ns=self.start_ns, flying_s=flying, waited_s=waited,
            reason=reason, extra=extra)))

    def fail(self, reason: str) -> None:
        """Log ``reason``, publish the state ``failed`` and exit with status 1."""
        self.get_logger().error(reason)
        self.exit_status = 1
        self.publish_status('failed', reason)
        finish(self, 1)

    def publish_start(self) -> None:
        """Publish the flight start S of the plan in use on /team/flight_start (latched)."""
        self.start_pub.publish(Header(stamp=time_msg(self.start_ns), frame_id=self.plan_id))

    def _missing(self) -> list[str]:
        """List what the flight still waits for: the plan, controllers, subscribers."""
        return self.wait.missing(self, self.plan_id,
                                 bool(self.get_parameter('wait_for_member_poses').value))

    # the wait's Graph ----------------------------------------------------------------

    def command_publishers(self, member: str) -> int:
        """Return the publishers matched to /<member>/cmd_vel."""
        return self.cmd_subs[self.scenario.names.index(member)].get_publisher_count()

    def reader_namespaces(self, topic: str) -> set[str]:
        """Return the namespaces of the nodes subscribed to ``topic``."""
        return {info.node_namespace for info in self.get_subscriptions_info_by_topic(topic)}

    def reader_nodes(self, topic: str) -> set[str]:
        """Return the names of the nodes subscribed to ``topic``."""
        return {info.node_name for info in self.get_subscriptions_info_by_topic(topic)}

    def check_ready(self) -> None:
        """Start the flight once every controller and awaited subscriber is there."""
        if not self.core.wait_over(self._missing(), self.get_parameter('start_timeout').value):
            return
        self.wait_timer.cancel()
        self.core.begin()
        self.create_timer(self.get_parameter('resend_period').value, self.check_stall,
                          clock=self.steady)

    def arm(self) -> None:
        """Realtime: look for the instant S every 2 ms (the core armed the ticks)."""
        self.arm_timer = self.create_timer(0.002, self.start_ticks, clock=self.steady)

    def start_ticks(self) -> None:
        """Realtime: at S, start the ticks (one per control period on the steady clock)."""
        if not self.core.start_ticks():
            return
        if self.arm_timer is not None:
            self.destroy_timer(self.arm_timer)
        self.create_timer(self.period, self.core.tick, clock=self.steady)
        self.get_logger().info('every member answered step 0: real-time ticks start')

    # commands ----------------------------------------------------------------------

    def _command_callback(self, i: int) -> Callable[[bytes], None]:
        """Return the callback of member ``i``'s command subscription (raw CDR)."""
        return lambda raw: self.on_command(i, raw)

    def on_command(self, i: int, raw: bytes) -> None:
        """Take a member's command (CDR bytes): the core's rules."""
        if not self.core.listening:
            return
        try:
            stamp_ns, frame, linear = cdr.twist_stamped_linear(raw)
        except (ValueError, UnicodeDecodeError):
            self.core.counts['bad_commands'] += 1
            return
        self.core.command(i, stamp_ns, frame, linear)

    def check_stall(self) -> None:
        """Send the poses again while commands are missing; stop after stall_timeout."""
        self.core.check_stall(self.get_parameter('resend_period').value,
                              self.get_parameter('stall_timeout').value)

    # state -------------------------------------------------------------------------

    def advance(self, U: np.ndarray) -> None:
        """X_{k+1} = X_k + h U_k, then publish step k + 1 and watch step k."""
        k = self.step
        h = float(self.grid[k + 1] - self.grid[k])
        m, n = self.scenario.m, self.units.n
        X_k = self.model.positions.copy()
        U = U.reshape(m, n)
        self.X = self.model.step(U, h).ravel().copy()
        self.us.append(U.ravel().copy())
        self.xs.append(self.X.copy())
        self.core.stepped()
        self.publish_state()
        # after the poses are out: the watch of step k is done while the controllers compute
        self.watch.step(k, X_k, U, h)
        if self.core.end():
            self.get_logger().info(
                f'flight complete: {self.units.steps} steps in '
                f'{time.monotonic() - self.started_wall:.2f} s wall, min separation '
                f'{self.watch.min_distance:.4g}, max containment '
                f'{self.watch.max_containment:.4g}')
            self.publish_status('done')
            self.publish_diagnostics()
            if self.get_parameter('exit_at_end').value:
                self.create_timer(0.5, lambda: finish(self, 0), clock=self.steady)

    def publish_state(self) -> None:
        """
        Publish /team/poses, every member's pose and /clock for the current step.

        The poses go first (the controllers wait for them), from a template
        (cdr.PoseArrayEncoder). The markers (a MarkerArray takes ~1 ms to build) are built
        while the controllers compute in lockstep, and before the poses go out in
        realtime, where the simulator must then be free to take the answers (their arrival
        is the latency measured).
        """
        stamp_ns = self.start_ns + self.units.stamp_ns(self.step)
        x = self.X.reshape(self.scenario.m, self.units.n)
        realtime = self.mode == 'realtime'
        if realtime:
            self.publish_markers(stamp_ns, x)
        metres = self.units.metres(x)
        quats = self.model.orientations      # the backend's attitudes [x, y, z, w]
        self.team_pub.publish(self.encode_team(stamp_ns, metres, quats))
        for pub, row, quat in zip(self.pose_pubs, metres, quats):
            if pub.get_subscription_count():   # nobody listens in a /team/poses flight
                pub.publish(cdr.encode(cdr.pose_stamped(stamp_ns, topics.WORLD_FRAME, row,
                                                        quat)))
        if self.velocity_pubs:
            speeds = np.zeros((self.scenario.m, 3))
            assert isinstance(self.model, MujocoTeam)   # velocity_pubs: the mujoco backend
            speeds[:, :self.units.n] = self.model.velocities     # [m/s; world]
            stamp = cdr.stamp(stamp_ns)
            for pub, v in zip(self.velocity_pubs, speeds):
                pub.publish(cdr.encode(cdr.twist_stamped(stamp, topics.WORLD_FRAME, v)))
        self.clock_pub.publish(cdr.clock_bytes(stamp_ns))
        self.core.published()
        if not realtime:
            self.publish_markers(stamp_ns, x)
        if self.started and not self.finished and (self.step % self.status_every == 0):
            self.publish_status('flying')
        tenth = max(1, self.units.steps // 10)
        if self.step % tenth == 0:
            self.get_logger().info(f'step {self.step}/{self.units.steps}')

    def publish_markers(self, stamp_ns: int, x: np.ndarray) -> None:
        """Publish the team and the tube on /team/markers every ``marker_every`` steps."""
        if self.step - self.last_marker_step >= self.marker_every or self.step == self.units.steps:
            self.last_marker_step = self.step
            self.markers_pub.publish(flight_markers(self.units, x, self.tube_q[self.step],
                                                    self.tube_Q[self.step],
                                                    time_msg(stamp_ns)))

    def trajectory(self) -> Trajectory:
        """Return the flight so far (plan units): states of the steps done, controls between."""
        m, n = self.scenario.m, self.units.n
        steps = len(self.us)
        u = np.array(self.us).reshape(steps, m, n) if steps else np.zeros((0, m, n))
        return Trajectory(t=self.grid[:steps + 1].copy(), x=np.array(self.xs).reshape(-1, m, n),
                          u=u, names=self.scenario.names)

    def publish_diagnostics(self) -> None:
        """Publish progress, containment margin, minimum separation and timing counters."""
        level, message, values = simulator_status(self.core, self.watch,
                                                  self.scenario.min_separation,
                                                  bool(self.exit_status))
        self.diag_pub.publish(diagnostic_array(
            f'{self.get_name()}: simulator', 'team', LEVELS[level], message, values,
            time_msg(self.start_ns + self.units.stamp_ns(self.step))))


def main(args: list[str] | None = None) -> None:
    """Run the simulator until the flight ends or it is shut down."""
    run(KinematicSimulator, 'kinematic_simulator', args)


if __name__ == '__main__':
    main()
