"""
One member's controller without ROS: the plan it holds, the poses, and each step's command.

The node (ros/controller_node.py) decodes messages into calls of :class:`ControllerCore`
and publishes what it answers through :class:`Outputs`; a test drives it on a fake clock.
The rules (what the node ros/controller_node.py does with every message):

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
"""

from __future__ import annotations

from collections import Counter, deque
from typing import Any, Callable, Protocol

import numpy as np

from team_control.contract.names import gains_topic, TUBE
from team_control.contract.plan_info import filter_settings
from team_control.contract.plan_messages import GainsMessage, TubeMessage
from team_control.contract.units import nanoseconds, pose_problem, Units
from team_control.control.decision import FilterSeat, lead_setup, LeadSetup, needs_velocity
from team_control.control.held_plan import HeldPlan
from team_control.control.lost_watch import LostWatch
from team_control.control.pose_book import PoseBook
from team_control.control.schedulers import Lockstep, Realtime
from team_control.control.settings import ControllerSettings, EARLY_POSES, TICKS_PER_PERIOD
from team_control.control.step_clock import StepClock
from team_control.errors import PlanMessageError
from team_control.numerics.evaluation.stall import StallWatch
from team_control.numerics.safety.filter import SafetyFilter
from team_control.numerics.safety.filter_log import FilterTally


class Outputs(Protocol):
    """Where a core's commands, log lines and status go (the node, or a test's fake)."""

    def send(self, stamp_ns: int, velocity: np.ndarray) -> object:
        """Send a command of velocity (3,) [m/s] stamped ``stamp_ns``; return what was sent."""

    def repeat(self, sent: object) -> None:
        """Send again what :meth:`send` returned."""

    def nominal(self, stamp_ns: int, velocity: np.ndarray) -> None:
        """Send the LQ command (3,) [m/s] of a step the filter changed (publish_nominal)."""

    def log(self, level: str, text: str) -> None:
        """Log ``text`` at ``level`` ('info', 'warning' or 'error')."""

    def status(self) -> None:
        """Publish the status now (/diagnostics)."""


class ControllerCore:
    """One member's controller: plan, poses, start, stop, and the command of each step."""

    def __init__(self, settings: ControllerSettings, out: Outputs,
                 now_ns: Callable[[], int]) -> None:
        """Wait for a plan; ``now_ns`` reads the node's clock (ROS time, ns)."""
        self.settings = settings
        self.member = settings.member
        self.lockstep = settings.lockstep
        self.out = out
        self.now_ns = now_ns
        self.scheduler: Lockstep | Realtime = Lockstep() if self.lockstep else Realtime()
        self.held: HeldPlan | None = None
        """The plan in use with its clock and pose books (None: no plan yet)."""
        self.tube: TubeMessage | None = None
        self.lost_watch = LostWatch(0, settings.lost_timeout, 1)
        self.seat: FilterSeat | None = None
        """The plan's safety filter once armed (None: no filter, or not armed yet)."""
        self.ready = False
        self.age_bound_s = 0.0
        self.stats = FilterTally()
        self.start_offer: tuple[str, int] | None = None
        """(plan id, stamp ns) of the latest /team/flight_start."""
        self.stopped = False
        self.max_pose_age_s = 0.0
        """Realtime: the largest pose age [s of flight time] a tick's rows used."""
        self.hover_commands = 0
        self.zero_period = -1
        self.early: deque[tuple[str | None, int, np.ndarray]] = deque(maxlen=EARLY_POSES)
        """Poses that came before the flight start (replayed once it is in)."""
        self.early_velocities: deque[tuple[str, int, np.ndarray]] = deque(maxlen=EARLY_POSES)
        self.sent: dict[int, object] = {}
        self.dropped: Counter[str] = Counter()
        self.commands = 0
        self.waiting_logged = False
        self.said: set[str] = set()

    # what the node and the status read ------------------------------------------------

    @property
    def plan(self) -> GainsMessage | None:
        """Return the plan in use (None: none yet)."""
        return None if self.held is None else self.held.plan

    @property
    def units(self) -> Units | None:
        """Return the conversions of the plan in use (None: no plan)."""
        return None if self.held is None else self.held.units

    @property
    def clock(self) -> StepClock | None:
        """Return the step clock of the plan in use (None: no plan)."""
        return None if self.held is None else self.held.clock

    @property
    def book(self) -> PoseBook | None:
        """Return the pose book of the plan in use (None: no plan)."""
        return None if self.held is None else self.held.book

    @property
    def stall(self) -> StallWatch | None:
        """Return this member's stall watch (None: no plan, or no target)."""
        return None if self.held is None else self.held.stall

    @property
    def plan_id(self) -> str:
        """Return the id of the plan in use ('' without one)."""
        return '' if self.held is None else self.held.plan_id

    @property
    def start_ns(self) -> int | None:
        """Return the flight's start S (ROS time, ns) of the plan in use; None: not started."""
        return None if self.held is None else self.held.clock.start_ns

    @property
    def last_step(self) -> int:
        """Return the last step commanded (−1: none)."""
        return -1 if self.held is None else self.held.clock.last_step

    @property
    def final_commanded(self) -> bool:
        """Return whether the final step was commanded (or the horizon is over)."""
        return self.held is not None and self.held.clock.final_commanded

    @property
    def hover_step(self) -> int:
        """Return the last step after the horizon a hover was sent for (−1: none)."""
        return -1 if self.held is None else self.held.clock.hover_step

    @property
    def lost(self) -> np.ndarray:
        """Return a mask (m,): True for each member gone missing (realtime; roster order)."""
        return self.lost_watch.lost

    @property
    def needs_velocity(self) -> bool:
        """Return whether the plan's filter needs every member's velocity."""
        return self.held is not None and needs_velocity(self.held.plan)

    def say_once(self, key: str, level: str, text: str) -> None:
        """Log ``text`` at ``level`` the first time ``key`` comes up (per plan)."""
        if key in self.said:
            return
        self.said.add(key)
        self.out.log(level, text)

    def repeat(self, sent: object) -> None:
        """Send a command again (lockstep: the simulator asked again)."""
        self.out.repeat(sent)

    # plan ------------------------------------------------------------------------------

    def takes(self, plan: GainsMessage) -> bool:
        """Return whether :meth:`take_plan` takes ``plan``: this member's, a new plan id."""
        return plan.member == self.member and (self.held is None
                                               or plan.info.plan_id != self.held.plan_id)

    def malformed(self, what: str, error: Exception) -> None:
        """Refuse a plan message (``what``: gains, tube) that does not decode (counted)."""
        self.dropped['bad_plan'] += 1
        self.out.log('error', f'ignoring a malformed {what} message: {error}')

    def tick_period_s(self, plan: GainsMessage) -> float | None:
        """Return the period [s] of the timer ``plan`` needs (realtime), None: no timer."""
        if not self.scheduler.ticks:
            return None
        return Units.of(plan.info, plan.gains.n).period_ns / 1e9 / TICKS_PER_PERIOD

    def hold(self) -> float:
        """
        Return the hold H [plan time] the next command's rows allow for (docs/safety.md §6).

        The filter's (:meth:`FilterSeat.hold`); without one, the scheduler's: one control
        period in lockstep, 0 in realtime (and 0 without a plan).
        """
        if self.seat is not None:
            return self.seat.hold()
        return 0.0 if self.held is None else self.scheduler.idle_hold(self.held.units)

    def take_plan(self, plan: GainsMessage) -> bool:
        """
        Take a decoded /<member>/gains; return False when it is not taken.

        Refused (``dropped.bad_plan``, logged): gains of another member. Ignored: the plan
        in use again. Otherwise the plan is taken whole.
        """
        if plan.member != self.member:
            self.dropped['bad_plan'] += 1
            self.out.log('error', f'ignoring gains of {plan.member} on my topic')
            return False
        if self.held is not None and plan.info.plan_id == self.held.plan_id:
            return False
        held = self.held = HeldPlan.of(plan)
        self.seat = None
        checked = self.lost_watch.checked_ns
        self.lost_watch = LostWatch(len(plan.info.members), self.settings.lost_timeout,
                                    held.units.period_ns)
        self.lost_watch.checked_ns = checked
        bound = self.settings.pose_age_bound
        self.age_bound_s = bound if bound > 0.0 else self.scheduler.default_age_bound_s(held.units)
        self.ready = not plan.info.filtered
        self.stats = FilterTally()
        self.early.clear()
        self.early_velocities.clear()
        self.said.clear()
        self.sent.clear()
        if self.ready:
            self.log_taking(held)
        else:
            self.arm()
            if not self.ready:
                self.out.log('info', f'plan {plan.info.plan_id} flies with the safety filter: '
                             f'waiting for {TUBE} of the same plan before commanding')
        self.apply_start()
        return True

    def take_tube(self, tube: TubeMessage) -> None:
        """Keep the latest /team/tube; arm the filter if it belongs to the plan in use."""
        if self.tube is not None and tube.info.plan_id == self.tube.info.plan_id:
            return
        self.tube = tube
        self.arm()

    def arm(self) -> None:
        """Build the plan's safety filter once its gains and its tube (same plan id) are in."""
        held, tube = self.held, self.tube
        if self.ready or held is None or tube is None or tube.info.plan_id != held.plan_id:
            return
        plan = held.plan
        try:
            settings = filter_settings(plan.info)
            samples = tube.filter_steps()
            if samples.steps != plan.info.steps or samples.dimension != held.units.n:
                raise PlanMessageError(f'tube has {samples.steps} steps in R^'
                                       f'{samples.dimension}, the gains {plan.info.steps} in '
                                       f'R^{held.units.n}')
        except PlanMessageError as error:
            self.dropped['bad_plan'] += 1
            self.out.log('error', f'cannot fly plan {plan.info.plan_id} with its safety '
                         f'filter: {error}')
            return
        assert settings is not None         # only a filtered plan waits to be armed
        setup: LeadSetup | None = None
        if (plan.info.vehicles is not None or plan.info.tracked is not None
                or self.scheduler.lead_points):
            try:
                setup = lead_setup(held, tube, samples, self.settings, self.out.log)
            except ValueError as error:
                self.dropped['bad_plan'] += 1
                self.out.log('error', f'cannot fly plan {plan.info.plan_id} with its safety '
                             f'filter: {error}')
                return
            settings = setup.lead.settings(settings.gamma, settings.rate, settings.deadlock)
            self.age_bound_s = float(np.max(setup.age_floor)) * held.units.time_scale
        self.seat = FilterSeat(held, self.settings, samples,
                               SafetyFilter(plan.gains.index, settings), setup, self.stats,
                               self.say_once, self.now_ns)
        self.ready = True
        self.log_taking(held)

    def log_taking(self, held: HeldPlan) -> None:
        """Say that the plan is taken and commands will go out (``fly`` waits for this line)."""
        info, s = held.plan.info, self.settings
        safety = ('no safety filter' if self.seat is None else
                  self.seat.describe(self.age_bound_s))
        poses = ('/team/poses' if s.pose_source == 'team' else
                 f'/<member>/pose ({s.pose_qos}, frame {s.frame})')
        self.out.log('info',
                     f'taking plan {info.plan_id} ({info.scenario}, {len(info.members)} members, '
                     f'{info.steps} steps of {held.units.period_ns / 1e9:g} s, poses from '
                     f'{poses}, {self.scheduler.name}, {safety})')
        self.out.status()      # says at once that this controller holds the plan

    # start and stop --------------------------------------------------------------------

    def offer_start(self, plan_id: str, stamp_ns: int) -> None:
        """Note the flight's start (/team/flight_start); apply it if it is the plan's."""
        self.start_offer = (plan_id, stamp_ns)
        self.apply_start()

    def apply_start(self) -> None:
        """Take the latest flight start if it belongs to the plan in use (else refuse it)."""
        if self.start_offer is None:
            return
        plan_id, stamp_ns = self.start_offer
        held = self.held
        if held is None:
            self.say_once(f'start-before-plan:{plan_id}', 'info',
                          f'flight start for plan {plan_id} received before any plan: kept '
                          'until the plan is in')
            return
        if plan_id != held.plan_id:
            self.dropped['other_plan_start'] += 1
            self.say_once(f'refused-start:{plan_id}', 'error',
                          f'refusing the flight start of plan {plan_id!r}: this controller '
                          f'flies plan {held.plan_id}')
            return
        clock = held.clock
        if clock.start_ns == stamp_ns:
            return
        moved = clock.start_ns is not None
        clock.start_ns = stamp_ns
        if moved:       # the steps begin again from the new start
            held.restart()
            self.sent.clear()
            if self.seat is not None:
                self.seat.restart()
        self.out.log('info', f'flight of plan {plan_id} starts at {stamp_ns / 1e9:.3f} s '
                     '(ROS time)' + (' (start moved)' if moved else ''))
        velocities, self.early_velocities = (list(self.early_velocities),
                                             deque(maxlen=EARLY_POSES))
        for name, stamp, v in velocities:
            self.take_velocity(held, name, stamp, v)
        early, self.early = list(self.early), deque(maxlen=EARLY_POSES)
        for who, pose_ns, x in early:      # poses that came before the start message
            if who is None:
                self.take_team(held, pose_ns, x)
            else:
                self.take_pose(held, who, pose_ns, x)

    def stop(self, plan_id: str) -> None:
        """/team/stopped: zero velocity from now on, for good, whatever the plan."""
        if self.stopped:
            return
        self.stopped = True
        self.sent.clear()
        self.out.log('warning', f'team stopped (/team/stop, plan {plan_id or "?"}): '
                     'commanding zero velocity from now on, for good')
        if self.held is not None:
            self.publish_zero(self.held, self.current_step(self.held))

    def current_step(self, held: HeldPlan) -> int:
        """Return the step to stamp a command with now (lockstep: the next one not sent)."""
        if held.clock.start_ns is None:
            return max(held.clock.last_step, 0)
        return self.scheduler.current_step(held, self.now_ns())

    def publish_zero(self, held: HeldPlan, step: int, stamp_ns: int | None = None) -> None:
        """Send zero velocity stamped ``stamp_ns`` (default: ``step``'s stamp)."""
        self.out.send(held.clock.stamp_ns(step) if stamp_ns is None else stamp_ns, np.zeros(3))

    # poses as decoded ------------------------------------------------------------------

    def member_pose(self, name: str, msg: Any) -> None:
        """Take /<name>/pose (a decoded PoseStamped, metres): checked, then :meth:`pose`."""
        problem = pose_problem(msg, self.settings.frame)
        if problem is not None:
            self.dropped[problem] += 1
            if problem == 'wrong_frame':
                self.say_once('wrong_frame', 'warning',
                              f'a pose of {name} in frame {msg.header.frame_id!r}, expected '
                              f'{self.settings.frame!r} (parameter pose_frame): dropped '
                              '(counted as dropped.wrong_frame; logged once)')
            return
        held = self.usable()
        if held is not None:
            self.pose(held, name, nanoseconds(msg.header.stamp), held.units.position(msg.pose))

    def member_velocity(self, name: str, stamp_ns: int, frame: str,
                        linear: np.ndarray) -> None:
        """Take /<name>/velocity (linear (3,) m/s in ``frame``): checked, then :meth:`velocity`."""
        if frame != self.settings.frame:
            self.dropped['wrong_frame'] += 1
            return
        if not np.all(np.isfinite(linear)):
            self.dropped['not_finite'] += 1
            return
        held = self.usable()
        if held is not None:
            self.velocity(held, name, stamp_ns, held.units.control_of(linear))

    def team_poses(self, stamp_ns: int, frame: str, metres: np.ndarray) -> None:
        """Take /team/poses (positions (m, 3) m in roster order): checked, then :meth:`team`."""
        if frame != self.settings.frame:
            self.dropped['wrong_frame'] += 1
            return
        held = self.usable()
        if held is None:
            return
        if len(metres) != len(held.book.roster):
            self.dropped['unknown_member'] += 1
            return
        X = held.units.positions(metres)
        if not np.isfinite(X).all():
            self.dropped['not_finite'] += 1
            return
        self.team(held, stamp_ns, X)

    # poses -----------------------------------------------------------------------------

    def usable(self) -> HeldPlan | None:
        """Return the plan if poses can be used now (it and its filter are in), else None."""
        held = self.held
        if held is None:
            self.dropped['before_plan'] += 1
            if not self.waiting_logged:
                self.waiting_logged = True
                self.out.log('info', 'poses arrive but no plan yet: waiting for '
                             f'{gains_topic(self.member)}')
            return None
        if not self.ready:
            self.dropped['before_tube'] += 1
            self.say_once('before_tube', 'info',
                          f'poses arrive but the safety filter of plan {held.plan_id} '
                          f'has no {TUBE} of that plan yet: not commanding')
            return None
        return held

    def pose(self, held: HeldPlan, name: str, stamp_ns: int, x: np.ndarray) -> None:
        """Take one member's position x (plan units) stamped ``stamp_ns`` (checked, usable)."""
        if held.clock.start_ns is None and name in held.book.index:
            self.early.append((name, stamp_ns, x))
        self.take_pose(held, name, stamp_ns, x)

    def take_pose(self, held: HeldPlan, name: str, stamp_ns: int, x: np.ndarray) -> None:
        """Store one member's position (plan units) stamped ``stamp_ns``; command if due."""
        step = self.scheduler.step_of(self, held, stamp_ns)
        if step is None and not self.scheduler.keeps_unstepped:
            return
        if not held.book.add(name, step, x, stamp_ns):
            self.dropped['unknown_member'] += 1
            return
        if step is not None:
            self.command(step)

    def velocity(self, held: HeldPlan, name: str, stamp_ns: int, v: np.ndarray) -> None:
        """Take one member's velocity v (plan units) stamped ``stamp_ns`` (checked, usable)."""
        if held.clock.start_ns is None:
            self.early_velocities.append((name, stamp_ns, v))
            return
        self.take_velocity(held, name, stamp_ns, v)

    def take_velocity(self, held: HeldPlan, name: str, stamp_ns: int, v: np.ndarray) -> None:
        """Store one member's velocity (plan units) stamped ``stamp_ns``; command if due."""
        step = self.scheduler.step_of(self, held, stamp_ns)
        if step is None and not self.scheduler.keeps_unstepped:
            return
        if not held.velocity_book.add(name, step, v, stamp_ns):
            self.dropped['unknown_member'] += 1
            return
        if step is not None and self.scheduler.commands_on_velocity:
            self.command(step)

    def team(self, held: HeldPlan, stamp_ns: int, X: np.ndarray) -> None:
        """Take every member's position (m, n) stamped ``stamp_ns`` (checked, usable)."""
        if held.clock.start_ns is None:
            self.early.append((None, stamp_ns, X))
        self.take_team(held, stamp_ns, X)

    def take_team(self, held: HeldPlan, stamp_ns: int, X: np.ndarray) -> None:
        """Store every member's position (m, n) stamped ``stamp_ns``; command if due."""
        step = self.scheduler.step_of(self, held, stamp_ns)
        if step is None and not self.scheduler.keeps_unstepped:
            return
        held.book.add_all(step, X, stamp_ns)
        if step is not None:
            self.command(step)

    # time ------------------------------------------------------------------------------

    def tick(self) -> None:
        """Run the realtime timer's rules (TICKS_PER_PERIOD a period; control/schedulers.py)."""
        if self.held is not None:
            self.scheduler.tick(self, self.held, self.now_ns())

    def zero_stream(self, now_ns: int) -> None:
        """Send zero once per period: stopped, or before the start (``hover_before_start``)."""
        held = self.held
        assert held is not None
        period = held.clock.period_of(now_ns)
        if period > self.zero_period and (self.stopped or self.settings.hover_before_start):
            self.zero_period = period
            if self.stopped:
                self.publish_zero(held, self.current_step(held))
            else:
                self.publish_zero(held, 0, stamp_ns=now_ns)
            self.hover_commands += 1

    def hover(self, step: int) -> None:
        """After the horizon: zero velocity at every control period (drivers need a stream)."""
        held = self.held
        assert held is not None
        clock = held.clock
        if step <= clock.hover_step:
            return
        clock.hover_step = step
        self.say_once('hover', 'info',
                      f'horizon of plan {held.plan_id} over: commanding zero velocity '
                      '(hover) at every control period')
        self.publish_zero(held, step)
        self.hover_commands += 1
        if not clock.final_commanded:
            clock.final_commanded = True
            self.out.status()

    def watch_lost(self, now_ns: int) -> None:
        """Mark the members whose latest pose is older than ``lost_timeout`` (logged)."""
        held = self.held
        if held is None or held.clock.start_ns is None:
            return
        timeout = self.settings.lost_timeout
        for i, lost, age in self.lost_watch.update(held.book, now_ns, held.clock.start_ns):
            name = held.book.roster[i]
            if lost:
                what = ('commanding zero velocity' if name == self.member else
                        'keeping gamma from its last position, inflated by max_speed × age')
                self.out.log('warning', f'{name} lost: no pose for {age:.2f} s '
                             f'(lost_timeout {timeout:g} s); {what}')
            else:
                self.out.log('info', f'{name} tracked again')

    # command ---------------------------------------------------------------------------

    def command(self, step: int) -> None:
        """Send u_i for ``step`` once its positions are known (see the module docstring)."""
        held = self.held
        assert held is not None
        units, gains = held.units, held.plan.gains
        if step >= units.steps:
            return
        X = self.scheduler.positions(self, held, step)
        if X is None:
            return
        seat = self.seat
        own_lost = self.scheduler.watches_lost and bool(self.lost_watch.lost[held.index])
        lead = None if seat is None or seat.lead is None else seat.lead_points(step, X)
        if lead is None and seat is not None and seat.lead is not None:
            return          # a velocity is missing (said once)
        if lead is not None and lead[1] is not None:
            self.max_pose_age_s = max(self.max_pose_age_s,
                                      float(lead[1].max()) * units.time_scale)
        if self.stopped or own_lost:
            u_lq = u = np.zeros(units.n)
            result = None
        elif seat is not None and lead is not None and seat.tracked:
            u_lq, result, u = seat.tracked_command(step, X)
        elif seat is not None and lead is not None:
            P, ages, now = lead
            u_lq = gains.command(step, P.ravel())
            result = seat.lead_filtered(step, P, u_lq, ages, now)
            u = result.u
        else:
            u_lq = gains.command(step, X)
            result = None if seat is None else seat.filtered(step, X, u_lq,
                                                             self.pose_margin(held))
            u = u_lq if result is None else result.u
        if seat is not None and lead is not None:
            seat.note_own(lead[2], u)
        self.note_stall(held, step, X)
        stamp_ns = held.clock.stamp_ns(step)
        self.sent[step] = self.out.send(stamp_ns, units.velocity(u))
        if result is not None and result.active and self.settings.publish_nominal:
            self.out.nominal(stamp_ns, units.velocity(u_lq))
        for old in [s for s in self.sent if s < step - 8]:
            del self.sent[old]
        self.commands += 1
        held.clock.last_step = step
        if step == units.steps - 1:
            held.clock.final_commanded = True
            self.out.status()      # the totals, right after the final step

    def pose_margin(self, held: HeldPlan) -> float | np.ndarray:
        """
        Return the positions' age the filter allows for, in plan time (the scheduler's rule).

        Lockstep: ``pose_age_bound`` (0 by default), one for all; realtime: each member's
        actual age now, at least the bound (one control period by default). Only the
        filter needs it: a flight without one skips the clock read (~10 µs a step).
        """
        return self.scheduler.pose_margin(held, self.age_bound_s, self.now_ns)

    def note_stall(self, held: HeldPlan, step: int, X: np.ndarray) -> None:
        """Feed this member's own position (at its pose's time) to its stall watch."""
        start_ns = held.clock.start_ns
        if held.stall is None or start_ns is None:
            return
        i, units = held.index, held.units
        n = units.n
        t = self.scheduler.own_time(held, step, start_ns)
        held.stall.note(t, np.asarray(X, dtype=float)[i * n:(i + 1) * n])
