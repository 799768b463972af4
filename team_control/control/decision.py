"""
The command decision with the safety filter: one member's filter, as ``simulate`` asks it.

On X_k (lockstep, kinematic vehicles): the command is the member's
:class:`~team_control.numerics.safety.filter.SafetyFilter` answer ``command(X_k (m, n), ū_i,
h_k, samples.step(k), margin)``, margin the pose age (:meth:`ControllerCore.pose_margin`).

On lead points (realtime, or vehicles that lag; docs/safety.md §6): every member's lead
point p_j = x_j + τ_j v_j from its newest pose and velocity, its own predicted at the
instant its command takes effect (now + ℓ_i) from the commands it sent
(numerics/safety/lead_team.py ``travel``), and rows whose
δ_ij = w_i(a_i + ℓ_i + H) + (r_j + w_j)(a_j + ℓ_i + H) hold eq 13
for the true positions: a_j each measurement's age, at least its floor (``pose_age_bound``,
the vehicle's ``pose_latency``), H the hold (realtime: the vehicle's ``command_timeout``, at
least one period; lockstep: one period). The tube is the step's that holds the instant the
command takes effect, shrunk by ρ_i. A tracked (MuJoCo) member runs ``lead_tick``.

A failed QP never stops the controller: the filter's own fallback (u = 0, ``failed``) and any
exception or non-finite answer give zero velocity (counted as QP failures, logged once per
kind) — for a lead point the braking command of §6.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Callable

import numpy as np

from team_control.contract.plan_messages import GainsMessage, TubeMessage
from team_control.control.held_plan import HeldPlan
from team_control.control.settings import ControllerSettings, OWN_HISTORY
from team_control.control.tracking_watch import TrackingWatch
from team_control.numerics.safety.catch_up import catch_up_of, CatchUp
from team_control.numerics.safety.filter import SafetyFilter, TubeSteps
from team_control.numerics.safety.filter_log import FilterResult
from team_control.numerics.safety.filter_log import FilterTally
from team_control.numerics.safety.lead_team import lead_tick, LeadTeam, LeadTick, travel
from team_control.numerics.safety.tube_frame import frame_velocities
from team_control.numerics.safety.vehicle_bound import member_bound, shrink_steps
from team_control.scenario import Vehicle

SayOnce = Callable[[str, str, str], None]
"""say_once(key, level, text): log ``text`` the first time ``key`` comes up (per plan)."""


def finite_command(u: np.ndarray, n: int) -> bool:
    """Return whether ``u`` is a command of shape (n,) with every entry finite."""
    if type(u) is np.ndarray and u.dtype == np.float64 and u.shape == (n,):
        for value in u.tolist():     # (a third of np.all(np.isfinite(u))'s cost)
            if not math.isfinite(value):
                return False
        return True
    return np.shape(u) == (n,) and bool(np.all(np.isfinite(u)))


@dataclass(frozen=True)
class LeadSetup:
    """The lead-point filter's constants of one member (docs/safety.md §6)."""

    lead: LeadTeam
    samples: TubeSteps
    """This member's tube samples, every one shrunk by ρ_i."""
    tracking: TrackingWatch
    age_floor: np.ndarray
    """The least age [plan time] of each member's measurement (pose_age_bound, the vehicle's
    pose_latency)."""
    hold_bound: float = 0.0
    """Realtime: the hold H [plan time] every command's rows allow for: the vehicle's
    command_timeout, at least one control period (0 in lockstep: one period)."""
    vehicle_timeout: float = math.inf
    """Realtime: the vehicle's command_timeout [plan time] (its own prediction's)."""
    tube_frame: np.ndarray | None = None
    """A tracked team's tube frame f_k (N + 1, n) [plan units / plan time]
    (numerics/safety/tube_frame.py; None: no frame)."""


def lead_setup(held: HeldPlan, tube: TubeMessage, samples: TubeSteps,
               settings: ControllerSettings, log: Callable[[str, str], None]) -> LeadSetup:
    """
    Return the lead-point constants and this member's shrunk tube (docs/safety.md §6).

    The bounds are numerics/safety/vehicle_bound.py's of the plan's vehicles (kinematic where
    the plan has none), as ``simulate`` derives them; the tube is step k's samples
    (midpoint, end, knots inside the step) shrunk by ρ_i, as vehicle_loop.member_tube
    shrinks them. The age floors are ``pose_age_bound`` raised to each vehicle's
    ``pose_latency`` (one warning when raised). Raises ValueError for a tracked team in
    realtime.
    """
    info, units, i = held.plan.info, held.units, held.index
    vehicles = info.vehicles or tuple(Vehicle() for _ in info.members)
    gamma = float(info.gamma or 0.0)
    if info.tracked is not None:    # a mujoco team: the planner's derived constants
        if not settings.lockstep:
            raise ValueError('a tracked (mujoco) team flies in lockstep only')
        lead = LeadTeam.of_rows(info.tracked, gamma, units.dt)
        tracking = TrackingWatch(float(lead.rho[i]), float(lead.tau[i]))
    else:
        speeds = info.max_speeds or ()
        bounds = tuple(member_bound(vehicle, float(r), units.dt, units.length_scale,
                                    units.time_scale)
                       for vehicle, r in zip(vehicles, speeds))
        lead = LeadTeam.of(bounds, gamma, units.dt)
        tracking = TrackingWatch(bounds[i].lag, bounds[i].tau)
    knots = tube.Q_knot if tube.Q_knot is not None else np.zeros((0, 1, 1))
    assert tube.Q_mid is not None       # filter_steps() refused a tube without midpoints
    shrunk = shrink_steps(samples, tube.Q_mid, tube.Q[1:], knots, float(lead.rho[i]))
    declared = np.array([vehicle.pose_latency for vehicle in vehicles])
    bound = settings.pose_age_bound
    if 0.0 < bound < float(declared.max()):
        log('warning', f'pose_age_bound {bound:g} s is below the pose_latency '
            f'{float(declared.max()):g} s the plan declares: raised to it per member '
            '(docs/safety.md §6)')
    age_floor = np.maximum(bound, declared) / units.time_scale
    # a tracked team flies in the tube frame (numerics/safety/tube_frame.py): the grid and
    # centres /team/tube carries are those simulate computes it from
    accel = lead.frame_acceleration
    frame = (frame_velocities(tube.t, tube.q, accel)
             if info.tracked is not None and accel > 0.0 else None)
    if settings.lockstep:
        return LeadSetup(lead, shrunk, tracking, age_floor, tube_frame=frame)
    period_s = units.period_ns / 1e9
    if settings.command_timeout < period_s * (1.0 - 1e-9):
        log('warning', f'command_timeout {settings.command_timeout:g} s is below the control '
            f'period {period_s:g} s (the vehicle brakes between two commands): the filter '
            'allows one period (docs/safety.md §6)')
    timeout = settings.command_timeout / units.time_scale
    return LeadSetup(lead, shrunk, tracking, age_floor, max(timeout, units.dt), timeout, frame)


class FilterSeat:
    """One plan's safety filter of one member, and the state its lead point needs."""

    def __init__(self, held: HeldPlan, settings: ControllerSettings, samples: TubeSteps,
                 safety: SafetyFilter, setup: LeadSetup | None, stats: FilterTally,
                 say_once: SayOnce, now_ns: Callable[[], int]) -> None:
        """Seat ``safety`` with the tube ``samples``; ``setup`` for the lead-point filter."""
        self.held = held
        self.settings = settings
        self.lockstep = settings.lockstep
        self.samples = samples
        self.safety = safety
        self.setup = setup
        self.stats = stats
        self.say_once = say_once
        self.now_ns = now_ns
        self.h = np.diff(held.plan.gains.t)
        self.tracking = setup.tracking if setup is not None else TrackingWatch()
        self.needs_velocity = needs_velocity(held.plan)
        self.effects: list[float] = []
        """Own commands in flight: the plan times they take effect (+ℓ_i) …"""
        self.own_commands: list[np.ndarray] = []
        """… and the commands."""
        self.reference: np.ndarray | None = None
        """A tracked vehicle's reference q_i (q' = u; numerics/safety/lead_team.py lead_tick)."""
        plan = held.plan
        self.catch_up: CatchUp | None = None if plan.target is None else catch_up_of(
            safety.settings.deadlock, plan.target, plan.gains.t, plan.gains,
            float(safety.settings.gamma))
        """The catch-up aim of ``deadlock: catch_up`` (numerics/safety/catch_up.py; None: the
        filter's aim is ū_i)."""

    def restart(self) -> None:
        """Forget the commands in flight and the reference (a new start)."""
        self.effects, self.own_commands = [], []
        self.reference = None
        if self.catch_up is not None:
            self.catch_up.restart()

    @property
    def lead(self) -> LeadTeam | None:
        """Return the lead-point constants (None: the filter of §1–§3 on X_k)."""
        return None if self.setup is None else self.setup.lead

    @property
    def lead_samples(self) -> TubeSteps | None:
        """Return this member's lead-point tube samples (shrunk by ρ_i)."""
        return None if self.setup is None else self.setup.samples

    @property
    def age_floor(self) -> np.ndarray:
        """Return the least age [plan time] of each member's measurement (lead points)."""
        return np.zeros(0) if self.setup is None else self.setup.age_floor

    @property
    def vehicle_timeout(self) -> float:
        """Return the vehicle's command_timeout [plan time] (realtime; inf otherwise)."""
        return math.inf if self.setup is None else self.setup.vehicle_timeout

    def describe(self, age_bound_s: float) -> str:
        """Return how this filter flies, for the log line of a plan taken."""
        setup = self.setup
        if setup is None:
            return (f'safety filter barrier (max speed {self.safety.r:g}, pose age bound '
                    f'{age_bound_s:g} s)')
        units = self.held.units
        return (f'safety filter barrier on lead points (max speed {self.safety.r:g}, '
                f'rho {float(setup.lead.rho[self.held.index]):g}, '
                + ('hold one period, ' if self.lockstep else
                   f'hold up to command_timeout {setup.hold_bound * units.time_scale:g} s, ')
                + ('velocities from /<member>/velocity)' if self.needs_velocity
                   else 'kinematic vehicles)'))

    @property
    def tracked(self) -> bool:
        """Return True for a tracked vehicle (a mujoco team's reference tracker, lockstep)."""
        gain = None if self.setup is None else self.setup.lead.gain
        return gain is not None and float(gain[self.held.index]) > 0.0

    def tracked_command(self, step: int, X: np.ndarray
                        ) -> tuple[np.ndarray, FilterResult, np.ndarray]:
        """
        Return (u_lq, the filter's result, the command sent) of a tracked member's tick.

        :func:`~team_control.numerics.safety.lead_team.lead_tick`, as ``simulate`` calls it
        (numerics/quadrotor_loop.py): the filter holds the reference q_i, the vehicle gets
        u + k_i (q_i − p_i) within its velocity ball, and q_i moves on by h u. An exception
        or a non-finite answer gives ũ = 0: the reference moves with the tube frame (u = f;
        without a frame it stops), the vehicle is pulled onto it (the fallback of
        docs/safety.md §6), counted as a QP failure.
        """
        assert self.setup is not None
        lead, held = self.setup.lead, self.held
        m, n = len(held.book.roster), held.units.n
        i = held.index
        Xm = np.asarray(X, dtype=float).reshape(m, n)
        seen = held.velocity_book.complete(step)
        assert seen is not None         # a tracked member's lead points had them
        V = seen.reshape(m, n)
        tube = self.setup.samples.step(step)
        start = time.perf_counter()
        try:
            f = self.setup.tube_frame
            tick: LeadTick = lead_tick(lead, i, held.plan.gains, self.safety, step, Xm, V,
                                       tube, self.reference,
                                       None if f is None else f[step],
                                       None if f is None else f[step + 1])
            if tick.result is None or not np.all(np.isfinite(tick.command)):
                raise FloatingPointError(f'the tracked tick answered {tick.command}')
            result = tick.result
        except Exception as error:      # noqa: B902 - whatever the solver does, fly on
            assert lead.gain is not None
            frame = self.setup.tube_frame
            f = np.zeros(n) if frame is None else frame[step]
            p = Xm[i] + float(lead.tau[i]) * (V[i] - f)
            own = p if self.reference is None else self.reference
            # the fallback ũ = 0: the reference moves with the tube frame (u = f)
            command = f + float(lead.gain[i]) * (own - p)
            own = own + held.units.dt * f
            result = FilterResult(u=np.zeros(n), active=True, failed=True)
            self.stats.exceptions += 1
            self.say_once(f'exception:{type(error).__name__}', 'error',
                          f'step {step}: the tracked tick raised {type(error).__name__}: '
                          f'{error}; the reference moves with the tube frame (counted as '
                          'qp_failures; logged once)')
            tick = LeadTick(u=result.u, command=command, reference=own, lq=np.zeros(n),
                            result=result)
        seconds = time.perf_counter() - start
        if result.failed:
            self.say_once('qp_failed', 'warning',
                          f'step {step}: the safety QP gave no solution; the reference moves '
                          'with the tube frame '
                          '(counted as qp_failures on /diagnostics; logged once)')
        self.stats.record(step, result, tick.lq, seconds, 0.0)
        if self.reference is not None:      # |x_i − q_i| now (q: the last tick's reference)
            self.tracking.note_error(float(np.linalg.norm(Xm[i] - self.reference)))
        self.reference = tick.reference
        return tick.lq, result, tick.command

    def lead_points(self, step: int, X: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray | None, float] | None:
        """
        Return (P, ages, now) of this tick of the lead-point filter (docs/safety.md §6).

        P (m, n) the lead points x_j + τ_j v_j, row i this member's own predicted at the
        instant its command takes effect (its commands in flight, numerics/safety/lead_team.py);
        ages (m,) [plan time] each measurement's age, at least its floor (None in lockstep:
        the declared ones); now the tick's plan time. None while a velocity is missing.
        """
        assert self.setup is not None
        setup, held = self.setup, self.held
        lead, units = setup.lead, held.units
        m, n = len(held.book.roster), units.n
        X = np.asarray(X, dtype=float).reshape(m, n)
        V = np.zeros((m, n))
        if self.needs_velocity:
            seen = (held.velocity_book.complete(step) if self.lockstep
                    else held.velocity_book.newest())
            if seen is None:
                self.say_once('no_velocity', 'info',
                              "poses arrive but not every member's /<member>/velocity yet "
                              '(the lead points need them, docs/safety.md §6): not commanding')
                return None
            V = seen.reshape(m, n)
        i = held.index
        P = lead.lead_points(X, V)
        scale = units.time_scale * 1e9
        ages: np.ndarray | None
        if self.lockstep:
            now = float(held.plan.gains.t[step])
            ages, since = None, now - float(lead.age[i])
        else:
            start_ns = held.clock.start_ns
            assert start_ns is not None         # realtime commands only once started
            now_ns = self.now_ns()
            stamps = held.book.latest_stamps_ns
            if self.needs_velocity:
                stamps = np.minimum(stamps, held.velocity_book.latest_stamps_ns)
            now = units.t0 + (now_ns - start_ns) / scale
            ages = np.maximum(np.maximum(now_ns - stamps, 0) / scale, setup.age_floor)
            since = units.t0 + (int(stamps[i]) - start_ns) / scale
        P[i] = P[i] + travel(self.effects, self.own_commands, since,
                             now + float(lead.latency[i]),
                             math.inf if self.lockstep else setup.vehicle_timeout)
        if self.needs_velocity and not self.tracked:
            self.tracking.note(V[i])
        return P, ages, now

    def hold(self) -> float:
        """
        Return the hold H [plan time] the next command allows for (docs/safety.md §6).

        Realtime: the longest the vehicle holds it, its ``command_timeout`` (at least one
        control period), however late the next tick comes; lockstep: one period.
        """
        if self.lockstep or self.setup is None:
            return self.held.units.dt if self.lockstep else 0.0
        return self.setup.hold_bound

    def note_own(self, now: float, u: np.ndarray) -> None:
        """Keep the command just sent: it takes effect at ``now`` + ℓ_i (plan time)."""
        assert self.setup is not None
        stats = self.stats
        effect = now + float(self.setup.lead.latency[self.held.index])
        if self.effects and effect < self.effects[-1]:
            effect = self.effects[-1]       # a command never takes effect before the last
        if self.effects and not self.lockstep:
            gap = effect - self.effects[-1]
            stats.max_hold = max(stats.max_hold, gap)
            if gap > self.setup.hold_bound * (1 + 1e-9):
                stats.late_holds += 1      # not replaced in time: the vehicle braked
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
        assert self.setup is not None
        lead, units = self.setup.lead, self.held.units
        k = step
        if not self.lockstep:
            effect = now + float(lead.latency[self.held.index])
            k = min(max(int((effect - units.t0) // units.dt), 0), units.steps - 1)
        tube = self.setup.samples.step(k)
        margin = 0.0 if ages is None else float(np.max(ages))
        hold = self.hold()
        catch_up = self.catch_up
        if catch_up is None:
            return self.guarded(step, u_lq, margin, lambda: lead.command(
                self.safety, P, u_lq, tube, ages, None if self.lockstep else hold))
        own = P[self.held.index]
        return self.guarded(step, u_lq, margin, lambda: catch_up.command(
            step, own, u_lq, lambda aim: lead.command(
                self.safety, P, aim, tube, ages, None if self.lockstep else hold), P))

    def filtered(self, step: int, X: np.ndarray, u_lq: np.ndarray,
                 margin: float | np.ndarray) -> FilterResult:
        """
        Return the filter's answer for ``step`` (as ``simulate`` asks it), counted.

        ``margin``: the positions' age in plan time, one for all (lockstep) or one per
        member (realtime). Never raises: an exception or a non-finite command gives u = 0,
        ``failed``.
        """
        n = self.held.units.n
        tube = self.samples.step(step)
        most = margin if type(margin) is float else float(np.max(margin))
        catch_up = self.catch_up
        if catch_up is None:
            return self.guarded(step, u_lq, most, lambda: self.safety.command(
                X.reshape(-1, n), u_lq, float(self.h[step]), tube, margin))
        team = X.reshape(-1, n)
        return self.guarded(step, u_lq, most, lambda: catch_up.command(
            step, team[self.held.index], u_lq, lambda aim: self.safety.command(
                team, aim, float(self.h[step]), tube, margin), team))

    def guarded(self, step: int, u_lq: np.ndarray, margin: float,
                solve: Callable[[], FilterResult]) -> FilterResult:
        """
        Return ``solve()``, counted; an exception or a non-finite command gives u = 0.

        For a lead point u = 0 is the braking command of docs/safety.md §6 (p stops).
        """
        n = self.held.units.n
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
        self.stats.record(step, result, u_lq, seconds, margin)
        return result


def needs_velocity(plan: GainsMessage) -> bool:
    """Return whether a plan's filter needs every member's /<member>/velocity (some τ_j > 0)."""
    info = plan.info
    return info.filtered and (
        (info.vehicles is not None and any(vehicle.velocity_time_constant > 0.0
                                           for vehicle in info.vehicles))
        or (info.tracked is not None and any(row[0] > 0.0 for row in info.tracked)))
