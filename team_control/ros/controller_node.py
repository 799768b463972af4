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
plan_info.py), the controller runs the lead-point filter of numerics/lead_team.py, as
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

from collections import Counter, deque
import math
import time
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, Header
from team_control.contract import cdr
from team_control.contract.names import POSE_QOS, POSE_SOURCES, WORLD_FRAME
from team_control.contract.plan_info import filter_settings
from team_control.contract.units import nanoseconds, pose_problem, Units
from team_control.numerics.catch_up import catch_up_of, CatchUp
from team_control.numerics.lead_team import lead_tick, LeadTeam, LeadTick, travel
from team_control.numerics.safety_filter import FilterResult, SafetyFilter, TubeSteps
from team_control.numerics.stall import StallWatch
from team_control.numerics.vehicle_bound import member_bound, shrink_steps
from team_control.ros import topics
from team_control.ros.diagnostics import diagnostic_array, OK, WARN
from team_control.ros.node_main import NodeExit, run
from team_control.ros.plan_codec import (decode_gains, decode_tube, GainsMessage, PlanMessageError,
                                         TubeMessage)
from team_control.scenario import Vehicle

DEFAULT_COMMAND_TIMEOUT = 0.1
"""Seconds: the controllers' default ``command_timeout``, the simulator's default too."""

SOLVE_WINDOW = 1000
"""Filter calls over which /diagnostics gives the solve time median, p99 and max."""

TICKS_PER_PERIOD = 4
"""Realtime: the controller's timer runs this many times per control period."""

FALLBACK_AFTER = 0.5
"""Realtime: a step no pose has triggered is commanded this many periods after its stamp,
from the newest poses (a pose stamped in the step triggers it at once)."""

EARLY_POSES = 64
"""Poses kept from before the flight start message, replayed when it comes (poses and the
start travel on different topics, so the first poses may overtake it)."""

OWN_HISTORY = 64
"""Own commands kept (effect instant, command) for the lead point's prediction (§6)."""

STALL_WARN_STEPS = 10
"""/diagnostics WARNs while this member has stalled (numerics/stall.py) this many control
periods in a row: it stands still far from its target (a jam)."""

TRACKING_SLACK = 0.05
"""/diagnostics WARNs when the vehicle's tracking error exceeds its bound by this share
(and 1e-6 plan units): measurement noise is not a vehicle leaving its declared behaviour."""

NOT_BAD = ('before_plan', 'before_tube', 'before_start', 'other_plan_start')
"""Dropped poses that are no fault of the sender: they came before the plan was complete."""


def finite_command(u: np.ndarray, n: int) -> bool:
    """Return whether ``u`` is a command of shape (n,) with every entry finite."""
    if type(u) is np.ndarray and u.dtype == np.float64 and u.shape == (n,):
        for value in u.tolist():     # (a third of np.all(np.isfinite(u))'s cost)
            if not math.isfinite(value):
                return False
        return True
    return np.shape(u) == (n,) and bool(np.all(np.isfinite(u)))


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
        self.late_holds = 0
        """Realtime: commands not replaced within the vehicle's command_timeout (it braked on
        its own: inside the guarantee of docs/safety.md §6; a starved or paused controller)."""
        self.max_hold = 0.0
        """Realtime: the longest gap between two of this controller's commands [plan time]."""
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
        if result.active:   # an inactive result is u_lq itself: |u − u_lq| = 0 exactly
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
            'filter.late_holds': self.late_holds, 'filter.max_hold': self.max_hold,
            'filter.solve_us.samples': len(self.solve_us),
            'filter.active_runs': ','.join(f'{a}-{b}' for a, b in self.runs)}
        if self.solve_us:
            window = np.array(self.solve_us)
            out.update({'filter.solve_us.median': float(np.median(window)),
                        'filter.solve_us.p99': float(np.percentile(window, 99)),
                        'filter.solve_us.max': float(window.max())})
        return out


class TrackingWatch:
    """
    The own vehicle's tracking error |x_i − p_i| = τ_i |v_i| against its bound (§6, eq T).

    ``bound`` the lag_i the filter allows for [plan units]; ``tau`` τ_i [plan time]. A
    measurement beyond bound·(1 + TRACKING_SLACK) + 1e-6 counts as the vehicle leaving
    its declared behaviour (/diagnostics WARN).
    """

    def __init__(self, bound: float = 0.0, tau: float = 0.0) -> None:
        """Watch a vehicle of lag ``tau`` [plan time] held to ``bound`` [plan units]."""
        self.bound, self.tau = float(bound), float(tau)
        self.max_error = 0.0
        self.outside = 0

    def note(self, v: np.ndarray) -> None:
        """Take one velocity measurement v_i [plan units / plan time]: |x − p| = τ|v|."""
        self.note_error(self.tau * float(np.sqrt(v @ v)))

    def note_error(self, error: float) -> None:
        """Take one tracking error [plan units] (a tracked vehicle: |x − q|)."""
        self.max_error = max(self.max_error, error)
        if error > self.bound * (1.0 + TRACKING_SLACK) + 1e-6:
            self.outside += 1

    def values(self) -> dict[str, object]:
        """Return what /diagnostics shows of the vehicle (plan units)."""
        return {'vehicle.tracking_error': self.max_error, 'vehicle.tracking_bound': self.bound,
                'vehicle.outside_bound': self.outside}


class PoseBook:
    """
    Positions of the members (plan units): by step for the last few steps, and the latest.

    ``latest_stamps_ns`` holds the stamp (ROS time, ns) of each member's latest position,
    what its age is measured from.
    """

    def __init__(self, roster: tuple[str, ...], n: int, keep: int = 8) -> None:
        """Start empty for ``roster`` in R^n; keep the last ``keep`` steps."""
        self.roster = roster
        self.index = {name: i for i, name in enumerate(roster)}
        self.n = n
        self.keep = keep
        self.by_step: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.latest = np.zeros((len(roster), n))
        self.have_latest = np.zeros(len(roster), dtype=bool)
        self.latest_stamps_ns = np.zeros(len(roster), dtype=np.int64)

    def _slot(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m, n) and presence mask (m,) of ``step``, dropping steps too old."""
        slot = self.by_step.get(step)
        if slot is None:
            slot = self.by_step[step] = (np.zeros((len(self.roster), self.n)),
                                         np.zeros(len(self.roster), dtype=bool))
            if len(self.by_step) > self.keep:
                del self.by_step[min(self.by_step)]
        return slot

    def add(self, name: str, step: int | None, x: np.ndarray, stamp_ns: int) -> bool:
        """
        Store member ``name``'s position stamped ``stamp_ns`` (at ``step``, if not None).

        Returns False for a member not in the roster.
        """
        i = self.index.get(name)
        if i is None:
            return False
        if step is not None:
            positions, present = self._slot(step)
            positions[i], present[i] = x, True
        self.latest[i], self.have_latest[i], self.latest_stamps_ns[i] = x, True, stamp_ns
        return True

    def add_all(self, step: int | None, X: np.ndarray, stamp_ns: int) -> None:
        """Store every member's position (m, n) stamped ``stamp_ns`` (at ``step``)."""
        if step is not None:
            positions, present = self._slot(step)
            positions[:], present[:] = X, True
        self.latest[:], self.have_latest[:], self.latest_stamps_ns[:] = X, True, stamp_ns

    def complete(self, step: int) -> np.ndarray | None:
        """Return the stacked positions of ``step`` if every member's is in, else None."""
        slot = self.by_step.get(step)
        if slot is None or not slot[1].all():
            return None
        return slot[0].ravel()

    def newest(self) -> np.ndarray | None:
        """Return the stacked latest position of every member, or None while one is missing."""
        return self.latest.ravel() if self.have_latest.all() else None

    def ages_s(self, now_ns: int) -> np.ndarray:
        """Return how old each member's latest position is at ``now_ns`` [s] (≥ 0)."""
        return np.maximum(now_ns - self.latest_stamps_ns, 0) / 1e9


class UavController(Node):
    """Computes and publishes one member's velocity command at every control step."""

    def __init__(self, **kwargs) -> None:
        """Declare parameters; wait for the plan on /<member>/gains and /team/tube."""
        super().__init__('uav_controller', **kwargs)
        describe = ParameterDescriptor
        self.declare_parameter('member', '', describe(
            description="this member's name in the plan, e.g. uav2 (default: the namespace)",
            read_only=True))
        self.declare_parameter('pose_source', 'members', describe(
            description="'members': every /<name>/pose; 'team': the simulator's /team/poses",
            read_only=True))
        self.declare_parameter('pose_qos', 'sensor_data', describe(
            description="/<name>/pose subscriptions: 'sensor_data' (best effort, as UAV "
                        "drivers publish; matches reliable publishers too) or 'reliable'",
            read_only=True))
        self.declare_parameter('pose_frame', WORLD_FRAME, describe(
            description="frame_id the poses must have (e.g. 'map' for MAVROS); the commands "
                        'are published in it too', read_only=True))
        self.declare_parameter('lockstep', False, describe(
            description="command step k only once every member's pose of step k has arrived "
                        '(the simulator in lockstep); false: command at the control period on '
                        "this node's clock from the newest pose of every member"))
        self.declare_parameter('lost_timeout', 0.5, describe(
            description='realtime: seconds without a new pose after which a member is lost '
                        '(its own controller commands zero velocity; the others keep gamma '
                        'from its last position, inflated by max_speed times its age)',
            read_only=True))
        self.declare_parameter('hover_before_start', False, describe(
            description='realtime: publish zero velocity at the control period while waiting '
                        'for the flight start (drivers such as PX4 offboard want a setpoint '
                        'stream before they switch mode)', read_only=True))
        self.declare_parameter('pose_age_bound', 0.0, describe(
            description='seconds (flight time): the least age the safety filter allows for '
                        "each member's pose (lockstep: the age of every pose, 0 by default). "
                        'Realtime: the actual age of each pose counts if larger, the hold '
                        '(command_timeout) is always added, and a bound below a vehicle '
                        "block's pose_latency is raised to it (one warning)", read_only=True))
        self.declare_parameter('command_timeout', DEFAULT_COMMAND_TIMEOUT, describe(
            description='realtime: seconds (flight time) the vehicle holds one command at most, '
                        'from the instant it takes effect; then the vehicle itself commands '
                        'zero velocity until the next one (the simulator: its own '
                        "command_timeout; PX4: the offboard loss timeout; MAVROS: the driver's "
                        'setpoint timeout). The safety filter covers every command for this '
                        'long, so a controller that stops commanding stays safe. Must be > 0; '
                        'below one control period the filter allows one period (one warning)',
            read_only=True))
        self.declare_parameter('publish_nominal', False, describe(
            description='also publish the LQ command on /<member>/cmd_vel_nominal on the steps '
                        'where the safety filter changed it (one more message on those steps; '
                        'the active steps are in /diagnostics filter.active_runs anyway)',
            read_only=True))
        self.declare_parameter('diagnostics_period', 1.0, describe(
            description='seconds between /diagnostics messages'))
        self.member = self.get_parameter('member').value or self.get_namespace().strip('/')
        if not self.member or '/' in self.member:
            raise NodeExit(2, 'parameter member is empty: give -p member:=NAME')
        self.pose_source = self.get_parameter('pose_source').value
        if self.pose_source not in POSE_SOURCES:
            raise NodeExit(2, f'parameter pose_source must be one of {POSE_SOURCES}, '
                              f'got {self.pose_source!r}')
        self.pose_qos = self.get_parameter('pose_qos').value
        if self.pose_qos not in POSE_QOS:
            raise NodeExit(2, f'parameter pose_qos must be one of {POSE_QOS}, '
                              f'got {self.pose_qos!r}')
        self.frame = self.get_parameter('pose_frame').value
        if not self.frame:
            raise NodeExit(2, 'parameter pose_frame is empty: give the frame of the poses')
        self.encode = cdr.CommandEncoder(self.frame)
        """Commands as CDR bytes in ``pose_frame``: encode(stamp ns, velocity (3,) m/s)."""
        self.lockstep = bool(self.get_parameter('lockstep').value)
        self.pose_age_bound = float(self.get_parameter('pose_age_bound').value)
        if not self.pose_age_bound >= 0.0:
            raise NodeExit(2, f'parameter pose_age_bound must be >= 0 seconds, got '
                              f'{self.pose_age_bound!r}')
        self.lost_timeout = float(self.get_parameter('lost_timeout').value)
        if not self.lost_timeout > 0.0:
            raise NodeExit(2, f'parameter lost_timeout must be > 0 seconds, got '
                              f'{self.lost_timeout!r}')
        self.hover_before_start = bool(self.get_parameter('hover_before_start').value)
        self.command_timeout = float(self.get_parameter('command_timeout').value)
        if not (self.command_timeout > 0.0 and math.isfinite(self.command_timeout)):
            raise NodeExit(2, f'parameter command_timeout must be a finite number of seconds '
                              f'> 0, got {self.command_timeout!r}')

        self.plan: GainsMessage | None = None
        self.units: Units | None = None
        self.book: PoseBook | None = None
        self.tube: TubeMessage | None = None
        self.safety: SafetyFilter | None = None
        self.lead: LeadTeam | None = None
        """The lead-point filter's constants (docs/safety.md §6): realtime, or vehicles
        that lag; None: the filter of §1–§3 on X_k (lockstep with kinematic vehicles)."""
        self.lead_samples: TubeSteps | None = None
        """The tube samples of this member's lead point: every sample shrunk by ρ_i."""
        self.age_floor = np.zeros(0)
        """Realtime: the least age [plan time] of each member's measurement (pose_age_bound,
        the vehicle's pose_latency)."""
        self.velocity_book: PoseBook | None = None
        self.velocity_subs: list = []
        self.needs_velocity = False
        self.effects: list[float] = []
        self.hold_bound = 0.0
        """Realtime: the hold H [plan time] every command's rows allow for: the vehicle's
        command_timeout, at least one control period."""
        self.vehicle_timeout = math.inf
        """Realtime: the vehicle's command_timeout [plan time] (its own prediction's)."""
        self.own_commands: list[np.ndarray] = []
        """Own commands in flight: the plan times they take effect (+ℓ_i), and the commands."""
        self.tracking = TrackingWatch()
        self.reference: np.ndarray | None = None
        """A tracked vehicle's reference q_i (q' = u; numerics/lead_team.py lead_tick)."""
        self.stall: StallWatch | None = None
        """This member's stall (numerics/stall.py) on its own positions, as they come."""
        self.samples: TubeSteps | None = None
        self.h: np.ndarray | None = None
        self.ready = False
        self.age_bound_s = 0.0
        self.stats = FilterStats()
        self.last_step = -1
        self.final_commanded = False
        self.start_offer: tuple[str, int] | None = None
        """(plan id, stamp ns) of the latest /team/flight_start."""
        self.start_ns: int | None = None
        """The flight's start S (ROS time, ns) of the plan in use; None: not started."""
        self.stopped = False
        self.lost = np.zeros(0, dtype=bool)
        self.lost_checked_ns = -(1 << 62)
        self.hover_commands = 0
        self.max_pose_age_s = 0.0
        """Realtime: the largest pose age [s of flight time] a tick's rows used."""
        self.hover_step = -1
        self.zero_period = -1
        self.tick_timer = None
        self.early: deque[tuple[str | None, int, np.ndarray]] = deque(maxlen=EARLY_POSES)
        """Poses that came before the flight start (replayed once it is in)."""
        self.early_velocities: deque[tuple[str, int, np.ndarray]] = deque(maxlen=EARLY_POSES)
        self.pose_subs = []
        self.sent: dict[int, bytes] = {}
        self.outbox: list[bytes] | None = None
        """None: commands go out at once; a list (a composed lockstep flight,
        controller_group.py): they are held there until the host's loop calls flush()."""
        self.dropped: Counter[str] = Counter()
        self.commands = 0
        self.waiting_logged = False
        self.said: set[str] = set()

        self.cmd_pub = self.create_publisher(TwistStamped, topics.cmd_topic(self.member),
                                             topics.STATE)
        self.publish_nominal = bool(self.get_parameter('publish_nominal').value)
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
        self.create_timer(self.get_parameter('diagnostics_period').value, self.publish_diagnostics)
        self.get_logger().info(f'controller of {self.member}: waiting for the plan on '
                               f'{topics.gains_topic(self.member)}')

    def send(self, msg: bytes) -> None:
        """Publish the command ``msg`` (CDR bytes) on /<member>/cmd_vel, or hold it (outbox)."""
        if self.outbox is None:
            self.cmd_pub.publish(msg)
        else:
            self.outbox.append(msg)

    def flush(self) -> None:
        """Publish the commands held in ``outbox``, in order."""
        if self.outbox:
            for msg in self.outbox:
                self.cmd_pub.publish(msg)
            self.outbox.clear()

    def on_diagnostics_matched(self, info: QoSPublisherMatchedInfo) -> None:
        """Send the status again to a new /diagnostics reader once a plan is held."""
        if info.current_count_change > 0 and self.plan is not None:
            self.publish_diagnostics()

    def hot_subscriptions(self) -> list:
        """Return the subscriptions the lean loop serves: poses, plan, start and stop."""
        return [*self.pose_subs, *self.velocity_subs, self.gains_sub, self.tube_sub,
                self.start_sub, self.stop_sub]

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

    def now_ns(self) -> int:
        """Return this node's clock (ROS time) in nanoseconds."""
        return self.get_clock().now().nanoseconds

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
        n = plan.gains.n
        roster = plan.info.members
        if self.book is None or self.book.roster != roster:
            if self.pose_source == 'members':
                for sub in self.pose_subs:
                    self.destroy_subscription(sub)
                qos = topics.pose_qos(self.pose_qos)
                self.pose_subs = [self.create_subscription(
                    PoseStamped, topics.pose_topic(name),
                    lambda raw, name=name: self.on_pose(name, raw), qos, raw=True)
                    for name in roster]
        self.needs_velocity = plan.info.filtered and (
            (plan.info.vehicles is not None and any(
                vehicle.velocity_time_constant > 0.0 for vehicle in plan.info.vehicles))
            or (plan.info.tracked is not None and any(row[0] > 0.0
                                                      for row in plan.info.tracked)))
        for sub in self.velocity_subs:
            self.destroy_subscription(sub)
        self.velocity_subs = ([self.create_subscription(
            TwistStamped, topics.velocity_topic(name),
            lambda raw, name=name: self.on_velocity(name, raw), topics.pose_qos(self.pose_qos),
            raw=True) for name in roster] if self.needs_velocity else [])
        self.plan, self.units = plan, Units.of(plan.info, n)
        self.book = PoseBook(roster, n)
        self.velocity_book = PoseBook(roster, n)
        self.lead = self.lead_samples = None
        self.effects, self.own_commands = [], []
        self.reference = None
        self.tracking = TrackingWatch()
        info = plan.info
        self.stall = (None if plan.target is None or info.gamma is None
                      or info.max_speeds is None else
                      StallWatch(plan.target, info.max_speeds[plan.gains.index], info.gamma))
        self.lost = np.zeros(len(roster), dtype=bool)
        self.h = np.diff(plan.gains.t)
        self.age_bound_s = (self.pose_age_bound if self.pose_age_bound > 0.0 else
                            0.0 if self.lockstep else self.units.period_ns / 1e9)
        self.safety = self.samples = None
        self.catch_up: CatchUp | None = None
        self.ready = not plan.info.filtered
        self.stats = FilterStats()
        self.last_step, self.final_commanded, self.hover_step = -1, False, -1
        self.start_ns = None
        self.early.clear()
        self.early_velocities.clear()
        self.said.clear()
        self.sent.clear()
        if not self.lockstep:
            if self.tick_timer is not None:
                self.destroy_timer(self.tick_timer)
            self.tick_timer = self.create_timer(self.units.period_ns / 1e9 / TICKS_PER_PERIOD,
                                                self.tick)
        if self.ready:
            self.log_taking()
        else:
            self.arm()
            if not self.ready:
                self.get_logger().info(
                    f'plan {plan.info.plan_id} flies with the safety filter: waiting for '
                    f'{topics.TUBE} of the same plan before commanding')
        self.apply_start()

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
            samples = tube.filter_steps()
            if samples.steps != plan.info.steps or samples.dimension != self.units.n:
                raise PlanMessageError(f'tube has {samples.steps} steps in R^'
                                       f'{samples.dimension}, the gains {plan.info.steps} in '
                                       f'R^{self.units.n}')
        except PlanMessageError as error:
            self.dropped['bad_plan'] += 1
            self.get_logger().error(f'cannot fly plan {plan.info.plan_id} with its safety '
                                    f'filter: {error}')
            return
        if (plan.info.vehicles is not None or plan.info.tracked is not None
                or not self.lockstep):
            try:
                self.lead, self.lead_samples = self.lead_filter(plan, tube, samples)
            except ValueError as error:
                self.dropped['bad_plan'] += 1
                self.get_logger().error(f'cannot fly plan {plan.info.plan_id} with its safety '
                                        f'filter: {error}')
                return
            settings = self.lead.settings(settings.gamma, settings.rate, settings.deadlock)
        self.safety = SafetyFilter(plan.gains.index, settings)
        self.catch_up = None if plan.target is None else catch_up_of(
            settings.deadlock, plan.target, plan.gains.t)
        self.samples = samples
        self.ready = True
        self.log_taking()

    def lead_filter(self, plan: GainsMessage, tube: TubeMessage, samples: TubeSteps
                    ) -> tuple[LeadTeam, TubeSteps]:
        """
        Return the lead-point constants and this member's shrunk tube (docs/safety.md §6).

        The bounds are numerics/vehicle_bound.py's of the plan's vehicles (kinematic where
        the plan has none), as ``simulate`` derives them; the tube is step k's samples
        (midpoint, end, knots inside the step) shrunk by ρ_i, as vehicle_loop.member_tube
        shrinks them. Sets the realtime age floors (one warning when ``pose_age_bound`` is
        raised).
        """
        info, units = plan.info, self.units
        i = plan.gains.index
        vehicles = info.vehicles or tuple(Vehicle() for _ in info.members)
        if info.tracked is not None:    # a mujoco team: the planner's derived constants
            if not self.lockstep:
                raise ValueError('a tracked (mujoco) team flies in lockstep only')
            lead = LeadTeam.of_rows(info.tracked, float(info.gamma), units.dt)
            tracking = TrackingWatch(float(lead.rho[i]), float(lead.tau[i]))
        else:
            bounds = tuple(member_bound(vehicle, float(r), units.dt, units.length_scale,
                                        units.time_scale)
                           for vehicle, r in zip(vehicles, info.max_speeds))
            lead = LeadTeam.of(bounds, float(info.gamma), units.dt)
            tracking = TrackingWatch(bounds[i].lag, bounds[i].tau)
        knots = tube.Q_knot if tube.Q_knot is not None else np.zeros((0, 1, 1))
        samples = shrink_steps(samples, tube.Q_mid, tube.Q[1:], knots, float(lead.rho[i]))
        declared = np.array([vehicle.pose_latency for vehicle in vehicles])
        if 0.0 < self.pose_age_bound < float(declared.max()):
            self.get_logger().warning(
                f'pose_age_bound {self.pose_age_bound:g} s is below the pose_latency '
                f'{float(declared.max()):g} s the plan declares: raised to it per member '
                '(docs/safety.md §6)')
        self.age_floor = np.maximum(self.pose_age_bound, declared) / units.time_scale
        if not self.lockstep:
            period_s = units.period_ns / 1e9
            if self.command_timeout < period_s * (1.0 - 1e-9):
                self.get_logger().warning(
                    f'command_timeout {self.command_timeout:g} s is below the control period '
                    f'{period_s:g} s (the vehicle brakes between two commands): the filter '
                    'allows one period (docs/safety.md §6)')
            self.vehicle_timeout = self.command_timeout / units.time_scale
            self.hold_bound = max(self.vehicle_timeout, units.dt)
        self.age_bound_s = float(np.max(self.age_floor)) * units.time_scale
        self.tracking = tracking
        return lead, samples

    def log_taking(self) -> None:
        """Say that the plan is taken and commands will go out (``fly`` waits for this line)."""
        info = self.plan.info
        safety = ('no safety filter' if self.safety is None else
                  f'safety filter barrier (max speed {self.safety.r:g}, pose age bound '
                  f'{self.age_bound_s:g} s)' if self.lead is None else
                  f'safety filter barrier on lead points (max speed {self.safety.r:g}, '
                  f'rho {float(self.lead.rho[self.plan.gains.index]):g}, '
                  + ('hold one period, ' if self.lockstep else
                     f'hold up to command_timeout {self.hold_bound * self.units.time_scale:g} s, ')
                  + ('velocities from /<member>/velocity)' if self.needs_velocity
                     else 'kinematic vehicles)'))
        poses = ('/team/poses' if self.pose_source == 'team' else
                 f'/<member>/pose ({self.pose_qos}, frame {self.frame})')
        self.get_logger().info(
            f'taking plan {info.plan_id} ({info.scenario}, {len(info.members)} members, '
            f'{info.steps} steps of {self.units.period_ns / 1e9:g} s, poses from {poses}, '
            f'{"lockstep" if self.lockstep else "realtime"}, {safety})')
        self.publish_diagnostics()      # says at once that this controller holds the plan

    # start and stop ------------------------------------------------------------------

    def on_flight_start(self, msg: Header) -> None:
        """Note the flight's start (/team/flight_start); apply it if it is the plan's."""
        self.start_offer = (msg.frame_id, nanoseconds(msg.stamp))
        self.apply_start()

    def apply_start(self) -> None:
        """Take the latest flight start if it belongs to the plan in use (else refuse it)."""
        if self.start_offer is None:
            return
        plan_id, stamp_ns = self.start_offer
        if self.plan is None:
            self.say_once(f'start-before-plan:{plan_id}', 'info',
                          f'flight start for plan {plan_id} received before any plan: kept '
                          'until the plan is in')
            return
        if plan_id != self.plan.info.plan_id:
            self.dropped['other_plan_start'] += 1
            self.say_once(f'refused-start:{plan_id}', 'error',
                          f'refusing the flight start of plan {plan_id!r}: this controller '
                          f'flies plan {self.plan.info.plan_id}')
            return
        if self.start_ns == stamp_ns:
            return
        moved = self.start_ns is not None
        self.start_ns = stamp_ns
        if moved:       # the steps begin again from the new start
            self.last_step, self.final_commanded, self.hover_step = -1, False, -1
            self.sent.clear()
            self.book = PoseBook(self.book.roster, self.units.n)
            self.velocity_book = PoseBook(self.book.roster, self.units.n)
            self.effects, self.own_commands = [], []
            self.reference = None
        self.get_logger().info(
            f'flight of plan {plan_id} starts at {stamp_ns / 1e9:.3f} s (ROS time)'
            + (' (start moved)' if moved else ''))
        velocities, self.early_velocities = (list(self.early_velocities),
                                             deque(maxlen=EARLY_POSES))
        for name, stamp, v in velocities:
            self.take_velocity(name, stamp, v)
        early, self.early = list(self.early), deque(maxlen=EARLY_POSES)
        for name, pose_ns, x in early:      # poses that came before the start message
            if name is None:
                self.take_team(pose_ns, x)
            else:
                self.take_pose(name, pose_ns, x)

    def on_stopped(self, msg: Header) -> None:
        """/team/stopped: zero velocity from now on, for good, whatever the plan."""
        if self.stopped:
            return
        self.stopped = True
        self.sent.clear()
        self.get_logger().warning(f'team stopped (/team/stop, plan {msg.frame_id or "?"}): '
                                  'commanding zero velocity from now on, for good')
        if self.plan is not None:
            self.publish_zero(self.current_step())

    def current_step(self) -> int:
        """Return the step to stamp a command with now (lockstep: the next one not sent)."""
        if self.start_ns is None:
            return max(self.last_step, 0)
        if self.lockstep:
            return self.last_step + 1
        return max(self.units.step_in_ns(self.now_ns() - self.start_ns), 0)

    def stamp_ns(self, step: int) -> int:
        """Return the ROS time stamp (ns) of ``step``: S + τ_k (S = 0 before the start)."""
        return (self.start_ns or 0) + self.units.stamp_ns(step)

    def publish_zero(self, step: int, stamp_ns: int | None = None) -> None:
        """Publish zero velocity stamped ``stamp_ns`` (default: ``step``'s stamp)."""
        self.send(self.encode(self.stamp_ns(step) if stamp_ns is None else stamp_ns,
                              np.zeros(3)))

    # poses ---------------------------------------------------------------------------

    def _usable(self) -> bool:
        """Return whether poses can be used now (the plan and its filter are in; counted)."""
        if self.plan is None:
            self.dropped['before_plan'] += 1
            if not self.waiting_logged:
                self.waiting_logged = True
                self.get_logger().info('poses arrive but no plan yet: waiting for '
                                       f'{topics.gains_topic(self.member)}')
            return False
        if not self.ready:
            self.dropped['before_tube'] += 1
            self.say_once('before_tube', 'info',
                          f'poses arrive but the safety filter of plan {self.plan.info.plan_id} '
                          f'has no {topics.TUBE} of that plan yet: not commanding')
            return False
        return True

    def _step(self, stamp_ns: int) -> int | None:
        """
        Return the step of a pose stamped ``stamp_ns`` (ROS time), or None.

        Lockstep: the nearest step (None, counted, before the start or outside the
        horizon). Realtime: the step whose interval holds the stamp (None before the start
        or after the horizon: the timer hovers then).
        """
        if self.start_ns is None:
            if self.lockstep:
                self.dropped['before_start'] += 1
                self.say_once('before_start', 'info',
                              f'poses arrive but plan {self.plan.info.plan_id} has no flight '
                              f'start on {topics.FLIGHT_START} yet: not commanding')
            return None
        if self.lockstep:
            step = self.units.step_of_ns(stamp_ns - self.start_ns)
            if not 0 <= step <= self.units.steps:
                self.dropped['outside_horizon'] += 1
                self.say_once('outside_horizon', 'warning',
                              f'a pose stamped {stamp_ns / 1e9:.3f} s is outside the flight of '
                              f'plan {self.plan.info.plan_id} (start {self.start_ns / 1e9:.3f}'
                              f' s, {self.units.steps} steps): dropped (counted as '
                              'dropped.outside_horizon; logged once)')
                return None
            return step
        step = self.units.step_in_ns(stamp_ns - self.start_ns)
        return step if 0 <= step < self.units.steps else None

    def on_pose(self, name: str, raw: bytes) -> None:
        """Take one member's pose (pose_source: members), as CDR bytes."""
        msg = cdr.decode(raw, 'geometry_msgs/msg/PoseStamped')
        problem = pose_problem(msg, self.frame)
        if problem is not None:
            self.dropped[problem] += 1
            if problem == 'wrong_frame':
                self.say_once('wrong_frame', 'warning',
                              f'a pose of {name} in frame {msg.header.frame_id!r}, expected '
                              f'{self.frame!r} (parameter pose_frame): dropped (counted as '
                              'dropped.wrong_frame; logged once)')
            return
        if not self._usable():
            return
        stamp_ns = nanoseconds(msg.header.stamp)
        if self.start_ns is None and name in self.book.index:
            self.early.append((name, stamp_ns, self.units.position(msg.pose)))
        self.take_pose(name, stamp_ns, self.units.position(msg.pose))

    def take_pose(self, name: str, stamp_ns: int, x: np.ndarray) -> None:
        """Store one member's position (plan units) stamped ``stamp_ns``; command if due."""
        step = self._step(stamp_ns)
        if self.lockstep and step is None:
            return
        if not self.book.add(name, step, x, stamp_ns):
            self.dropped['unknown_member'] += 1
            return
        if step is not None:
            self.command(step)

    def on_velocity(self, name: str, raw: bytes) -> None:
        """Take one member's velocity (/<name>/velocity, TwistStamped in m/s), as CDR bytes."""
        try:
            stamp_ns, frame, linear = cdr.twist_stamped_linear(raw)
        except ValueError:
            self.dropped['bad_velocity'] += 1
            return
        if frame != self.frame:
            self.dropped['wrong_frame'] += 1
            return
        if not np.all(np.isfinite(linear)):
            self.dropped['not_finite'] += 1
            return
        if not self._usable():
            return
        if self.start_ns is None:
            self.early_velocities.append((name, stamp_ns, self.units.control_of(linear)))
            return
        self.take_velocity(name, stamp_ns, self.units.control_of(linear))

    def take_velocity(self, name: str, stamp_ns: int, v: np.ndarray) -> None:
        """Store one member's velocity (plan units) stamped ``stamp_ns``; command if due."""
        step = self._step(stamp_ns)
        if self.lockstep and step is None:
            return
        if not self.velocity_book.add(name, step, v, stamp_ns):
            self.dropped['unknown_member'] += 1
            return
        if step is not None and self.lockstep:
            self.command(step)

    def on_team_poses(self, raw: bytes) -> None:
        """Take every member's pose in roster order (pose_source: team), as CDR bytes."""
        stamp_ns, frame, metres = cdr.pose_array_positions(raw)
        if frame != self.frame:
            self.dropped['wrong_frame'] += 1
            return
        if not self._usable():
            return
        if len(metres) != len(self.book.roster):
            self.dropped['unknown_member'] += 1
            return
        X = self.units.positions(metres)
        if not np.isfinite(X).all():
            self.dropped['not_finite'] += 1
            return
        if self.start_ns is None:
            self.early.append((None, stamp_ns, X))
        self.take_team(stamp_ns, X)

    def take_team(self, stamp_ns: int, X: np.ndarray) -> None:
        """Store every member's position (m, n) stamped ``stamp_ns``; command if due."""
        step = self._step(stamp_ns)
        if self.lockstep and step is None:
            return
        self.book.add_all(step, X, stamp_ns)
        if step is not None:
            self.command(step)

    # command -------------------------------------------------------------------------

    def tick(self) -> None:
        """
        Realtime, every control period on this node's clock: lost members, hover, fallback.

        Commands the step due (half a period after its stamp) from the newest poses when
        no pose has triggered it; after the horizon, and once stopped, zero velocity.
        """
        if self.plan is None:
            return
        now = self.now_ns()
        if now - self.lost_checked_ns >= self.units.period_ns:     # once per control period
            self.lost_checked_ns = now
            self.watch_lost(now)
        if self.stopped or self.start_ns is None:
            # zero velocity once per control period (the timer ticks TICKS_PER_PERIOD times)
            period = int((now - (self.start_ns or 0)) // self.units.period_ns)
            if period > self.zero_period and (self.stopped or self.hover_before_start):
                self.zero_period = period
                if self.stopped:
                    self.publish_zero(self.current_step())
                else:
                    self.publish_zero(0, stamp_ns=now)
                self.hover_commands += 1
            return
        if not self.ready:
            return
        due = self.units.step_in_ns(now - self.start_ns - int(FALLBACK_AFTER
                                                              * self.units.period_ns))
        if due < 0:
            return
        if due >= self.units.steps:
            self.hover(due)
            return
        if due > self.last_step:
            self.command(due)

    def hover(self, step: int) -> None:
        """After the horizon: zero velocity at every control period (drivers need a stream)."""
        if step <= self.hover_step:
            return
        self.hover_step = step
        self.say_once('hover', 'info',
                      f'horizon of plan {self.plan.info.plan_id} over: commanding zero velocity '
                      '(hover) at every control period')
        self.publish_zero(step)
        self.hover_commands += 1
        if not self.final_commanded:
            self.final_commanded = True
            self.publish_diagnostics()

    def watch_lost(self, now_ns: int) -> None:
        """Mark the members whose latest pose is older than ``lost_timeout`` (logged)."""
        if self.book is None or self.start_ns is None:
            return
        ages = self.book.ages_s(now_ns)
        lost = self.book.have_latest & (ages > self.lost_timeout)
        lost |= ~self.book.have_latest & (now_ns - self.start_ns > self.lost_timeout * 1e9)
        for i in np.flatnonzero(lost != self.lost):
            name = self.book.roster[i]
            if lost[i]:
                what = ('commanding zero velocity' if name == self.member else
                        'keeping gamma from its last position, inflated by max_speed × age')
                self.get_logger().warning(f'{name} lost: no pose for {ages[i]:.2f} s '
                                          f'(lost_timeout {self.lost_timeout:g} s); {what}')
            else:
                self.get_logger().info(f'{name} tracked again')
        self.lost = lost

    def command(self, step: int) -> None:
        """Publish u_i for ``step`` once its positions are known (see the module docstring)."""
        if step >= self.units.steps:
            return
        if step in self.sent:
            if self.lockstep:
                self.send(self.sent[step])   # the simulator asked again
            return
        if self.lockstep:
            X = self.book.complete(step)
        else:
            if step <= self.last_step:
                return
            X = self.book.newest()
        if X is None:
            return
        own_lost = not self.lockstep and bool(self.lost[self.plan.gains.index])
        lead = None if self.lead is None else self.lead_points(step, X)
        if lead is None and self.lead is not None:
            return          # a velocity is missing (said once)
        if self.stopped or own_lost:
            u_lq = u = np.zeros(self.units.n)
            result = None
        elif lead is not None and self.tracked:
            u_lq, result, u = self.tracked_command(step, X)
        elif lead is not None:
            P, ages, now = lead
            u_lq = self.plan.gains.command(step, P.ravel())
            result = self.lead_filtered(step, P, u_lq, ages, now)
            u = result.u
        else:
            u_lq = self.plan.gains.command(step, X)
            result = None if self.safety is None else self.filtered(step, X, u_lq,
                                                                    self.pose_margin())
            u = u_lq if result is None else result.u
        if lead is not None:
            self.note_own(lead[2], u)
        self.note_stall(step, X)
        stamp_ns = self.stamp_ns(step)
        msg = self.encode(stamp_ns, self.units.velocity(u))
        self.send(msg)
        if result is not None and result.active and self.publish_nominal:
            self.nominal_pub.publish(self.encode(stamp_ns, self.units.velocity(u_lq)))
        self.sent[step] = msg
        for old in [s for s in self.sent if s < step - 8]:
            del self.sent[old]
        self.commands += 1
        self.last_step = step
        if step == self.units.steps - 1:
            self.final_commanded = True
            self.publish_diagnostics()      # the totals, right after the final step

    def pose_margin(self) -> float | np.ndarray:
        """
        Return the positions' age the filter allows for, in plan time (see the module doc).

        Lockstep: ``pose_age_bound`` (0 by default), one for all; realtime: each member's
        actual age now, at least the bound (one control period by default). Only the
        filter needs it: a flight without one skips the clock read (~10 µs a step).
        """
        if self.lockstep:
            return self.age_bound_s / self.units.time_scale
        ages = self.book.ages_s(self.now_ns())
        return np.maximum(ages, self.age_bound_s) / self.units.time_scale

    @property
    def tracked(self) -> bool:
        """Return True for a tracked vehicle (a mujoco team's reference tracker, lockstep)."""
        gain = None if self.lead is None else self.lead.gain
        return gain is not None and float(gain[self.plan.gains.index]) > 0.0

    def tracked_command(self, step: int, X: np.ndarray
                        ) -> tuple[np.ndarray, FilterResult, np.ndarray]:
        """
        Return (u_lq, the filter's result, the command sent) of a tracked member's tick.

        :func:`~team_control.numerics.lead_team.lead_tick`, as ``simulate`` calls it
        (numerics/quadrotor_loop.py): the filter holds the reference q_i, the vehicle gets
        u + k_i (q_i − p_i) within its velocity ball, and q_i moves on by h u. An exception
        or a non-finite answer gives u = 0: the reference stops, the vehicle is pulled onto
        it (the braking of docs/safety.md §6), counted as a QP failure.
        """
        m, n = len(self.book.roster), self.units.n
        i = self.plan.gains.index
        Xm = np.asarray(X, dtype=float).reshape(m, n)
        V = self.velocity_book.complete(step).reshape(m, n)
        tube = self.lead_samples.step(step)
        start = time.perf_counter()
        try:
            tick: LeadTick = lead_tick(self.lead, i, self.plan.gains, self.safety, step, Xm, V,
                                       tube, self.reference)
            if tick.result is None or not np.all(np.isfinite(tick.command)):
                raise FloatingPointError(f'the tracked tick answered {tick.command}')
            result = tick.result
        except Exception as error:      # noqa: B902 - whatever the solver does, fly on
            p = Xm[i] + float(self.lead.tau[i]) * V[i]
            own = p if self.reference is None else self.reference
            command = float(self.lead.gain[i]) * (own - p)
            result = FilterResult(u=np.zeros(n), active=True, failed=True)
            self.stats.exceptions += 1
            self.say_once(f'exception:{type(error).__name__}', 'error',
                          f'step {step}: the tracked tick raised {type(error).__name__}: '
                          f'{error}; the reference stops (counted as qp_failures; logged once)')
            tick = LeadTick(u=result.u, command=command, reference=own, lq=np.zeros(n),
                            result=result)
        seconds = time.perf_counter() - start
        if result.failed:
            self.say_once('qp_failed', 'warning',
                          f'step {step}: the safety QP gave no solution; the reference stops '
                          '(counted as qp_failures on /diagnostics; logged once)')
        self.stats.record(result, tick.lq, seconds, 0.0)
        if result.active:
            self.stats.note_active(step)
        if self.reference is not None:      # |x_i − q_i| now (q: the last tick's reference)
            self.tracking.note_error(float(np.linalg.norm(Xm[i] - self.reference)))
        self.reference = tick.reference
        return tick.lq, result, tick.command

    def note_stall(self, step: int, X: np.ndarray) -> None:
        """Feed this member's own position (at its pose's time) to its stall watch."""
        if self.stall is None or self.start_ns is None:
            return
        i = self.plan.gains.index
        n = self.units.n
        t = (float(self.plan.gains.t[step]) if self.lockstep else self.units.t0
             + (int(self.book.latest_stamps_ns[i]) - self.start_ns) / (self.units.time_scale
                                                                       * 1e9))
        self.stall.note(t, np.asarray(X, dtype=float)[i * n:(i + 1) * n])

    def lead_points(self, step: int, X: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray | None, float] | None:
        """
        Return (P, ages, now) of this tick of the lead-point filter (docs/safety.md §6).

        P (m, n) the lead points x_j + τ_j v_j, row i this member's own predicted at the
        instant its command takes effect (its commands in flight, numerics/lead_team.py);
        ages (m,) [plan time] each measurement's age, at least its floor (None in lockstep:
        the declared ones); now the tick's plan time. None while a velocity is missing.
        """
        lead, units = self.lead, self.units
        m, n = len(self.book.roster), units.n
        X = np.asarray(X, dtype=float).reshape(m, n)
        V = np.zeros((m, n))
        if self.needs_velocity:
            seen = (self.velocity_book.complete(step) if self.lockstep
                    else self.velocity_book.newest())
            if seen is None:
                self.say_once('no_velocity', 'info',
                              "poses arrive but not every member's /<member>/velocity yet "
                              '(the lead points need them, docs/safety.md §6): not commanding')
                return None
            V = seen.reshape(m, n)
        i = self.plan.gains.index
        P = lead.lead_points(X, V)
        scale = units.time_scale * 1e9
        if self.lockstep:
            now = float(self.plan.gains.t[step])
            ages, since = None, now - float(lead.age[i])
        else:
            now_ns = self.now_ns()
            stamps = self.book.latest_stamps_ns
            if self.needs_velocity:
                stamps = np.minimum(stamps, self.velocity_book.latest_stamps_ns)
            now = units.t0 + (now_ns - self.start_ns) / scale
            ages = np.maximum(np.maximum(now_ns - stamps, 0) / scale, self.age_floor)
            self.max_pose_age_s = max(self.max_pose_age_s,
                                      float(ages.max()) * units.time_scale)
            since = units.t0 + (int(stamps[i]) - self.start_ns) / scale
        P[i] = P[i] + travel(self.effects, self.own_commands, since,
                             now + float(lead.latency[i]),
                             math.inf if self.lockstep else self.vehicle_timeout)
        if self.needs_velocity and not self.tracked:
            self.tracking.note(V[i])
        return P, ages, now

    def hold(self) -> float:
        """
        Return the hold H [plan time] the next command allows for (docs/safety.md §6).

        Realtime: the longest the vehicle holds it, its ``command_timeout`` (at least one
        control period), however late the next tick comes; lockstep: one period.
        """
        return self.units.dt if self.lockstep else self.hold_bound

    def note_own(self, now: float, u: np.ndarray) -> None:
        """Keep the command just sent: it takes effect at ``now`` + ℓ_i (plan time)."""
        effect = now + float(self.lead.latency[self.plan.gains.index])
        if self.effects and effect < self.effects[-1]:
            effect = self.effects[-1]       # a command never takes effect before the last
        if self.effects and not self.lockstep:
            gap = effect - self.effects[-1]
            self.stats.max_hold = max(self.stats.max_hold, gap)
            if gap > self.hold_bound * (1 + 1e-9):
                self.stats.late_holds += 1      # not replaced in time: the vehicle braked
        self.effects.append(effect)
        self.own_commands.append(np.array(u, dtype=float))
        if len(self.effects) > OWN_HISTORY:
            del self.effects[0], self.own_commands[0]

    def lead_filtered(self, step: int, P: np.ndarray, u_lq: np.ndarray,
                      ages: np.ndarray | None, now: float) -> FilterResult:
        """
        Return the lead-point filter's answer for ``step``, counted (as :meth:`filtered`).

        The tube is the step's whose interval holds the instant the command takes effect
        (realtime: now + ℓ_i; lockstep: step k), shrunk by ρ_i.
        """
        lead = self.lead
        k = step
        if not self.lockstep:
            effect = now + float(lead.latency[self.plan.gains.index])
            k = min(max(int((effect - self.units.t0) // self.units.dt), 0), self.units.steps - 1)
        tube = self.lead_samples.step(k)
        margin = 0.0 if ages is None else float(np.max(ages))
        hold = self.hold()
        catch_up = self.catch_up
        if catch_up is None:
            return self.guarded(step, u_lq, margin, lambda: lead.command(
                self.safety, P, u_lq, tube, ages, None if self.lockstep else hold))
        own = P[self.plan.gains.index]
        return self.guarded(step, u_lq, margin, lambda: catch_up.command(
            step, own, u_lq, lambda aim: lead.command(
                self.safety, P, aim, tube, ages, None if self.lockstep else hold)))

    def filtered(self, step: int, X: np.ndarray, u_lq: np.ndarray,
                 margin: float | np.ndarray) -> FilterResult:
        """
        Return the filter's answer for ``step`` (as ``simulate`` asks it), counted.

        ``margin``: the positions' age in plan time, one for all (lockstep) or one per
        member (realtime). Never raises: an exception or a non-finite command gives u = 0,
        ``failed``.
        """
        n = self.units.n
        tube = self.samples.step(step)
        most = margin if type(margin) is float else float(np.max(margin))
        catch_up = self.catch_up
        if catch_up is None:
            return self.guarded(step, u_lq, most, lambda: self.safety.command(
                X.reshape(-1, n), u_lq, float(self.h[step]), tube, margin))
        team = X.reshape(-1, n)
        return self.guarded(step, u_lq, most, lambda: catch_up.command(
            step, team[self.plan.gains.index], u_lq, lambda aim: self.safety.command(
                team, aim, float(self.h[step]), tube, margin)))

    def guarded(self, step: int, u_lq: np.ndarray, margin: float,
                solve: Callable[[], FilterResult]) -> FilterResult:
        """
        Return ``solve()``, counted; an exception or a non-finite command gives u = 0.

        For a lead point u = 0 is the braking command of docs/safety.md §6 (p stops).
        """
        n = self.units.n
        start = time.perf_counter()
        try:
            result = solve()
            if not finite_command(result.u, n):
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
        lost = ([name for name, gone in zip(self.book.roster, self.lost) if gone]
                if self.book is not None else [])
        values = {'member': self.member, 'plan_id': info.plan_id if info else '',
                  'commands': self.commands, 'step': self.last_step,
                  'steps': info.steps if info else 0, 'final': self.final_commanded,
                  'lockstep': self.lockstep, 'pose_source': self.pose_source,
                  'pose_frame': self.frame, 'safety_filter': info.safety if info else '',
                  'pose_age_bound_s': self.age_bound_s,
                  'command_timeout_s': self.command_timeout,
                  'flight_start_ns': self.start_ns if self.start_ns is not None else '',
                  'stopped': self.stopped, 'lost': ','.join(lost),
                  'hover_commands': self.hover_commands,
                  'max_pose_age_s': self.max_pose_age_s}
        if self.safety is not None:
            values.update(self.stats.values())
        if self.needs_velocity:
            values.update(self.tracking.values())
        if self.stall is not None:
            values.update({'stall.current': self.stall.current,
                           'stall.longest': self.stall.longest})
        values.update({f'dropped.{reason}': count
                       for reason, count in sorted(self.dropped.items())})
        bad = sum(c for r, c in self.dropped.items() if r not in NOT_BAD)
        problems = []
        if lost:
            problems.append(f'lost: {", ".join(lost)}')
        if self.stats.failures:
            problems.append(f'{self.stats.failures} QP failures (zero velocity)')
        if self.stats.relaxed:
            problems.append(f'containment relaxed on {self.stats.relaxed} steps')
        if bad:
            problems.append(f'{bad} bad messages dropped')
        if self.stall is not None and self.stall.current >= STALL_WARN_STEPS * self.units.dt:
            problems.append(f'stalled for {self.stall.current:.3g} plan time: slower than 2 % '
                            'of max_speed, far from the target (a jam)')
        if self.stats.late_holds:
            problems.append(f'{self.stats.late_holds} commands not replaced within '
                            f'command_timeout (the vehicle braked; gaps up to '
                            f'{self.stats.max_hold:.3g} plan time: a starved controller)')
        if self.tracking.outside:
            problems.append(f'vehicle outside its tracking bound ({self.tracking.max_error:.4g} > '
                            f'{self.tracking.bound:.4g} plan units, {self.tracking.outside} '
                            'times): not behaving as declared')
        level = WARN if not self.ready or problems or self.stopped else OK
        state = ('waiting for the plan' if self.plan is None else
                 'waiting for the tube' if not self.ready else
                 'stopped by /team/stop: zero velocity' if self.stopped else
                 'waiting for the flight start' if self.start_ns is None else
                 'horizon over: hovering' if self.hover_step >= 0 else
                 'final step commanded' if self.final_commanded else 'commanding')
        self.diag_pub.publish(diagnostic_array(f'{self.get_fully_qualified_name()}: controller',
                                               self.member, level, '; '.join([state] + problems),
                                               values, self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    """Run one member's controller until shut down."""
    run(UavController, 'uav_controller', args)


if __name__ == '__main__':
    main()
