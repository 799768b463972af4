"""
One member's controller without ROS: the plan it holds, the poses, and each step's command.

The node (ros/controller_node.py) decodes messages into calls of :class:`ControllerCore`
and publishes what it answers through :class:`Outputs`; a test drives it on a fake clock.
The rules (module docstring of ros/controller_node.py for the whole story):

* **Plan.** A new plan (other plan id) is taken whole: gains, roster, grid, filter and
  start switch together. A plan that says ``safety=barrier`` commands nothing until the
  tube of the same plan id is in (the filter is armed then).
* **Start.** Step k is the ROS time S + τ_k, S from /team/flight_start; a start for
  another plan id is refused (``dropped.other_plan_start``), one that comes before the
  plan is kept until it is in; poses that overtake the start are kept (EARLY_POSES) and
  replayed once it is in. A start that moves restarts the steps.
* **When** step k is commanded: the scheduler's (control/schedulers.py, lockstep or
  realtime).
* **Command** ū_i = −(K_k[i] X_k + k_k[i]) (the LQ rows), then: the safety filter's
  answer (``safety=barrier``: on X_k with the pose margin, or on lead points,
  control/decision.py), zero velocity once stopped or when this member is lost
  (realtime), zero velocity after the horizon (hover, realtime).
* **Stop.** /team/stopped: zero velocity at once and for good, whatever the plan.
"""

from __future__ import annotations

from collections import Counter, deque
from typing import Callable, Protocol

import numpy as np

from team_control.contract.names import gains_topic, TUBE
from team_control.contract.plan_info import filter_settings
from team_control.contract.plan_messages import GainsMessage, TubeMessage
from team_control.contract.units import Units
from team_control.control.decision import FilterSeat, lead_setup, LeadSetup, needs_velocity
from team_control.control.held_plan import HeldPlan
from team_control.control.lost_watch import LostWatch
from team_control.control.pose_book import PoseBook
from team_control.control.schedulers import Lockstep, Realtime
from team_control.control.settings import ControllerSettings, EARLY_POSES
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
        self.age_bound_s = (bound if bound > 0.0 else
                            0.0 if self.lockstep else held.units.period_ns / 1e9)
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
                or not self.lockstep):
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
                     f'{poses}, {"lockstep" if self.lockstep else "realtime"}, {safety})')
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
        own_lost = not self.lockstep and bool(self.lost_watch.lost[held.index])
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
        Return the positions' age the filter allows for, in plan time.

        Lockstep: ``pose_age_bound`` (0 by default), one for all; realtime: each member's
        actual age now, at least the bound (one control period by default). Only the
        filter needs it: a flight without one skips the clock read (~10 µs a step).
        """
        if self.lockstep:
            return self.age_bound_s / held.units.time_scale
        ages = held.book.ages_s(self.now_ns())
        margin: np.ndarray = np.maximum(ages, self.age_bound_s) / held.units.time_scale
        return margin

    def note_stall(self, held: HeldPlan, step: int, X: np.ndarray) -> None:
        """Feed this member's own position (at its pose's time) to its stall watch."""
        start_ns = held.clock.start_ns
        if held.stall is None or start_ns is None:
            return
        i, units = held.index, held.units
        n = units.n
        t = (float(held.plan.gains.t[step]) if self.lockstep else units.t0
             + (int(held.book.latest_stamps_ns[i]) - start_ns) / (units.time_scale * 1e9))
        held.stall.note(t, np.asarray(X, dtype=float)[i * n:(i + 1) * n])
