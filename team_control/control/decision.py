"""
The command decision with the safety filter: one member's filter, as ``simulate`` asks it.

On X_k (lockstep, kinematic vehicles): the command is the member's
:class:`~team_control.numerics.safety_filter.SafetyFilter` answer ``command(X_k (m, n), ū_i,
h_k, samples.step(k), margin)``, margin the pose age (:meth:`ControllerCore.pose_margin`).

On lead points (realtime, or vehicles that lag; docs/safety.md §6): every member's lead
point p_j = x_j + τ_j v_j from its newest pose and velocity, its own predicted at the
instant its command takes effect (now + ℓ_i) from the commands it sent (numerics/lead_team.py
``travel``), and rows whose δ_ij = w_i(a_i + ℓ_i + H) + (r_j + w_j)(a_j + ℓ_i + H) hold eq 13
for the true positions: a_j each measurement's age, at least its floor (``pose_age_bound``,
the vehicle's ``pose_latency``), H the hold (realtime: the vehicle's ``command_timeout``, at
least one period; lockstep: one period). The tube is the step's that holds the instant the
command takes effect, shrunk by ρ_i. A tracked (MuJoCo) member runs ``lead_tick``.

A failed QP never stops the controller: the filter's own fallback (u = 0, ``failed``) and any
exception or non-finite answer give zero velocity (counted as QP failures, logged once per
kind) — for a lead point the braking command of §6.
"""

from __future__ import annotations

import math
import time
from typing import Callable, TYPE_CHECKING

import numpy as np

from team_control.contract.plan_messages import GainsMessage, TubeMessage
from team_control.control.settings import OWN_HISTORY
from team_control.control.tracking_watch import TrackingWatch
from team_control.numerics.lead_team import lead_tick, LeadTeam, LeadTick, travel
from team_control.numerics.safety_filter import FilterResult, SafetyFilter, TubeSteps
from team_control.numerics.vehicle_bound import member_bound, shrink_steps
from team_control.scenario import Vehicle

if TYPE_CHECKING:
    from team_control.control.core import ControllerCore


def finite_command(u: np.ndarray, n: int) -> bool:
    """Return whether ``u`` is a command of shape (n,) with every entry finite."""
    if type(u) is np.ndarray and u.dtype == np.float64 and u.shape == (n,):
        for value in u.tolist():     # (a third of np.all(np.isfinite(u))'s cost)
            if not math.isfinite(value):
                return False
        return True
    return np.shape(u) == (n,) and bool(np.all(np.isfinite(u)))


class FilterSeat:
    """One plan's safety filter of one member, and the state its lead point needs."""

    def __init__(self, core: ControllerCore, plan: GainsMessage, samples: TubeSteps) -> None:
        """Seat the filter of ``plan`` with the tube ``samples`` (``safety`` set by the core)."""
        self.core = core
        self.plan = plan
        self.units = core.units
        self.lockstep = core.lockstep
        self.samples = samples
        self.h = np.diff(plan.gains.t)
        self.safety: SafetyFilter | None = None
        self.lead: LeadTeam | None = None
        """The lead-point filter's constants (docs/safety.md §6): realtime, or vehicles
        that lag; None: the filter of §1–§3 on X_k (lockstep with kinematic vehicles)."""
        self.lead_samples: TubeSteps | None = None
        """The tube samples of this member's lead point: every sample shrunk by ρ_i."""
        self.age_floor = np.zeros(0)
        """Realtime: the least age [plan time] of each member's measurement (pose_age_bound,
        the vehicle's pose_latency)."""
        self.hold_bound = 0.0
        """Realtime: the hold H [plan time] every command's rows allow for: the vehicle's
        command_timeout, at least one control period."""
        self.vehicle_timeout = math.inf
        """Realtime: the vehicle's command_timeout [plan time] (its own prediction's)."""
        self.tracking = TrackingWatch()
        self.restart()

    def restart(self) -> None:
        """Forget the commands in flight and the reference (a new start)."""
        self.effects: list[float] = []
        self.own_commands: list[np.ndarray] = []
        """Own commands in flight: the plan times they take effect (+ℓ_i), and the commands."""
        self.reference: np.ndarray | None = None
        """A tracked vehicle's reference q_i (q' = u; numerics/lead_team.py lead_tick)."""

    def lead_filter(self, tube: TubeMessage) -> None:
        """
        Set the lead-point constants and this member's shrunk tube (docs/safety.md §6).

        The bounds are numerics/vehicle_bound.py's of the plan's vehicles (kinematic where
        the plan has none), as ``simulate`` derives them; the tube is step k's samples
        (midpoint, end, knots inside the step) shrunk by ρ_i, as vehicle_loop.member_tube
        shrinks them. Sets the realtime age floors (one warning when ``pose_age_bound`` is
        raised). Raises ValueError for a tracked team in realtime.
        """
        core, plan, units = self.core, self.plan, self.units
        info = plan.info
        i = plan.gains.index
        settings = core.settings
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
        self.lead_samples = shrink_steps(self.samples, tube.Q_mid, tube.Q[1:], knots,
                                         float(lead.rho[i]))
        self.lead = lead
        declared = np.array([vehicle.pose_latency for vehicle in vehicles])
        bound = settings.pose_age_bound
        if 0.0 < bound < float(declared.max()):
            core.out.log('warning',
                         f'pose_age_bound {bound:g} s is below the pose_latency '
                         f'{float(declared.max()):g} s the plan declares: raised to it per '
                         'member (docs/safety.md §6)')
        self.age_floor = np.maximum(bound, declared) / units.time_scale
        if not self.lockstep:
            period_s = units.period_ns / 1e9
            if settings.command_timeout < period_s * (1.0 - 1e-9):
                core.out.log('warning',
                             f'command_timeout {settings.command_timeout:g} s is below the '
                             f'control period {period_s:g} s (the vehicle brakes between two '
                             'commands): the filter allows one period (docs/safety.md §6)')
            self.vehicle_timeout = settings.command_timeout / units.time_scale
            self.hold_bound = max(self.vehicle_timeout, units.dt)
        core.age_bound_s = float(np.max(self.age_floor)) * units.time_scale
        self.tracking = tracking

    def describe(self) -> str:
        """Return how this filter flies, for the log line of a plan taken."""
        core = self.core
        if self.lead is None:
            return (f'safety filter barrier (max speed {self.safety.r:g}, pose age bound '
                    f'{core.age_bound_s:g} s)')
        return (f'safety filter barrier on lead points (max speed {self.safety.r:g}, '
                f'rho {float(self.lead.rho[self.plan.gains.index]):g}, '
                + ('hold one period, ' if self.lockstep else
                   f'hold up to command_timeout {self.hold_bound * self.units.time_scale:g} s, ')
                + ('velocities from /<member>/velocity)' if core.needs_velocity
                   else 'kinematic vehicles)'))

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
        core = self.core
        m, n = len(core.book.roster), self.units.n
        i = self.plan.gains.index
        Xm = np.asarray(X, dtype=float).reshape(m, n)
        V = core.velocity_book.complete(step).reshape(m, n)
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
            core.stats.exceptions += 1
            core.say_once(f'exception:{type(error).__name__}', 'error',
                          f'step {step}: the tracked tick raised {type(error).__name__}: '
                          f'{error}; the reference stops (counted as qp_failures; logged once)')
            tick = LeadTick(u=result.u, command=command, reference=own, lq=np.zeros(n),
                            result=result)
        seconds = time.perf_counter() - start
        if result.failed:
            core.say_once('qp_failed', 'warning',
                          f'step {step}: the safety QP gave no solution; the reference stops '
                          '(counted as qp_failures on /diagnostics; logged once)')
        core.stats.record(step, result, tick.lq, seconds, 0.0)
        if self.reference is not None:      # |x_i − q_i| now (q: the last tick's reference)
            self.tracking.note_error(float(np.linalg.norm(Xm[i] - self.reference)))
        self.reference = tick.reference
        return tick.lq, result, tick.command

    def lead_points(self, step: int, X: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray | None, float] | None:
        """
        Return (P, ages, now) of this tick of the lead-point filter (docs/safety.md §6).

        P (m, n) the lead points x_j + τ_j v_j, row i this member's own predicted at the
        instant its command takes effect (its commands in flight, numerics/lead_team.py);
        ages (m,) [plan time] each measurement's age, at least its floor (None in lockstep:
        the declared ones); now the tick's plan time. None while a velocity is missing.
        """
        core, lead, units = self.core, self.lead, self.units
        m, n = len(core.book.roster), units.n
        X = np.asarray(X, dtype=float).reshape(m, n)
        V = np.zeros((m, n))
        needs_velocity = core.needs_velocity
        if needs_velocity:
            seen = (core.velocity_book.complete(step) if self.lockstep
                    else core.velocity_book.newest())
            if seen is None:
                core.say_once('no_velocity', 'info',
                              "poses arrive but not every member's /<member>/velocity yet "
                              '(the lead points need them, docs/safety.md §6): not commanding')
                return None
            V = seen.reshape(m, n)
        i = self.plan.gains.index
        P = lead.lead_points(X, V)
        scale = units.time_scale * 1e9
        start_ns = core.clock.start_ns
        if self.lockstep:
            now = float(self.plan.gains.t[step])
            ages, since = None, now - float(lead.age[i])
        else:
            now_ns = core.now_ns()
            stamps = core.book.latest_stamps_ns
            if needs_velocity:
                stamps = np.minimum(stamps, core.velocity_book.latest_stamps_ns)
            now = units.t0 + (now_ns - start_ns) / scale
            ages = np.maximum(np.maximum(now_ns - stamps, 0) / scale, self.age_floor)
            core.max_pose_age_s = max(core.max_pose_age_s,
                                      float(ages.max()) * units.time_scale)
            since = units.t0 + (int(stamps[i]) - start_ns) / scale
        P[i] = P[i] + travel(self.effects, self.own_commands, since,
                             now + float(lead.latency[i]),
                             math.inf if self.lockstep else self.vehicle_timeout)
        if needs_velocity and not self.tracked:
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
        stats = self.core.stats
        effect = now + float(self.lead.latency[self.plan.gains.index])
        if self.effects and effect < self.effects[-1]:
            effect = self.effects[-1]       # a command never takes effect before the last
        if self.effects and not self.lockstep:
            gap = effect - self.effects[-1]
            stats.max_hold = max(stats.max_hold, gap)
            if gap > self.hold_bound * (1 + 1e-9):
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
        lead = self.lead
        k = step
        if not self.lockstep:
            effect = now + float(lead.latency[self.plan.gains.index])
            k = min(max(int((effect - self.units.t0) // self.units.dt), 0), self.units.steps - 1)
        tube = self.lead_samples.step(k)
        margin = 0.0 if ages is None else float(np.max(ages))
        hold = self.hold()
        return self.guarded(step, u_lq, margin, lambda: lead.command(
            self.safety, P, u_lq, tube, ages, None if self.lockstep else hold))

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
        return self.guarded(step, u_lq, most, lambda: self.safety.command(
            X.reshape(-1, n), u_lq, float(self.h[step]), tube, margin))

    def guarded(self, step: int, u_lq: np.ndarray, margin: float,
                solve: Callable[[], FilterResult]) -> FilterResult:
        """
        Return ``solve()``, counted; an exception or a non-finite command gives u = 0.

        For a lead point u = 0 is the braking command of docs/safety.md §6 (p stops).
        """
        core = self.core
        n = self.units.n
        start = time.perf_counter()
        try:
            result = solve()
            if not finite_command(result.u, n):
                raise FloatingPointError(f'the filter answered a non-finite command {result.u}')
        except Exception as error:      # noqa: B902 - whatever the solver does, fly on
            seconds = time.perf_counter() - start
            result = FilterResult(u=np.zeros(n), active=True, failed=True)
            core.stats.exceptions += 1
            core.say_once(f'exception:{type(error).__name__}', 'error',
                          f'step {step}: the safety filter raised {type(error).__name__}: '
                          f'{error}; commanding zero velocity (counted as qp_failures; '
                          'logged once)')
        else:
            seconds = time.perf_counter() - start
            if result.failed:
                core.say_once('qp_failed', 'warning',
                              f'step {step}: the safety QP gave no solution; commanding zero '
                              'velocity (counted as qp_failures on /diagnostics; logged once)')
        core.stats.record(step, result, u_lq, seconds, margin)
        return result
