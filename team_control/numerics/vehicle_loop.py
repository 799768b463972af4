"""
The offline closed loop of vehicles that lag, wait and switch on their own clocks.

What ``simulate`` flies when a scenario's vehicles are not kinematic (docs/safety.md §6,
numerics/safety/vehicle_bound.py). Member i's vehicle is v' = (u − v)/τ_i, x' = v (τ_i = 0:
x' = u), integrated **exactly** between the instants any command changes: over a held
command u, with e = exp(−s/τ),

    v(s) = u + (v0 − u) e,    x(s) = x0 + u s + τ (v0 − u)(1 − e)    (1 − e = −expm1(−s/τ)),

the closed form of the linear flow (numpy's expm1; no integrator). Member i's
controller ticks at c_ik = t0 + φ_i + k h (k = 0 … steps − 1) with its own phase φ_i in
[0, h) (:func:`phases`: deterministic from the scenario), reads every member j's pose
and velocity as measured a_j = ``pose_latency`` earlier (lead point p_j = x_j + τ_j v_j),
predicts its own lead point at the instant its command takes effect, c_ik + ℓ_i
(ℓ_i = ``command_latency``), from the commands it has in flight, and computes the LQ
command and the filter's command (:meth:`SafetyFilter.lead_command`) from those lead
points. The command is applied from c_ik + ℓ_i until the next one (H = h); before the
first one and after the last one's hold the command is 0 (the vehicle brakes, p stops).
A vehicle with a command ``timeout`` T holds a command at most T after it took effect,
then brakes (u = 0) until the next one; ``starved`` ticks do not happen (a controller
that stops commanding for a while: starved, crashed, cut off), and the rows allow for
the longest hold the vehicle can apply, H = max(T, h) (docs/safety.md §6).
A constant wind per member the controllers do not know (``winds``, x' = v + w) can be
added: the flow then gains w·s.

:func:`closest_approach_exact` returns the minimum distance of every pair on these TRUE
continuous paths (not only at samples), to 1e-12 of the time: sampled on every interval
between command changes, every sub-interval whose Lipschitz bound could hold a smaller
distance refined by scipy's bounded scalar minimisation.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field
import math
import time
from typing import Collection, TYPE_CHECKING
import zlib

import numpy as np
from scipy.optimize import minimize_scalar

from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.safety.catch_up import catch_ups
from team_control.numerics.safety.filter import (FilterSettings, SafetyFilter, steps_of_samples,
                                                 tube_steps, TubeSteps)
from team_control.numerics.safety.filter_log import FilterLog, FilterResult
from team_control.numerics.safety.lead_team import LeadTeam, travel
from team_control.numerics.safety.vehicle_bound import MemberBound, shrink_steps, team_bounds
from team_control.numerics.tube.ellipsoid import knot_rows, knots_inside

if TYPE_CHECKING:
    from team_control.numerics.plan import Plan
    from team_control.numerics.tube.ellipsoid import Tube
    from team_control.scenario import Scenario


def phases(scenario: Scenario) -> np.ndarray:
    """
    Return every member's phase φ_i ∈ [0, h) (m,): CRC-32 of the scenario and member names.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario; its name, the members' names and h are read.

    Returns
    -------
    ndarray, shape (m,)
        φ_i = h · crc32(``name/member``) / 2³² [plan time].

    """
    h = scenario.horizon.dt
    return np.array([h * (zlib.crc32(f'{scenario.name}/{name}'.encode()) / 2.0 ** 32)
                     for name in scenario.names])


def flow(x0: np.ndarray, v0: np.ndarray, u: np.ndarray, tau: float, s: float | np.ndarray,
         wind: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (x, v) after holding ``u`` for ``s`` from (x0, v0): the exact first-order lag.

    The vehicle model of docs/safety.md §6: τ v' = u − v, x' = v + w, so that
    v(s) = u + (v0 − u) e^{−s/τ} and x(s) = x0 + (u + w) s + τ (v0 − u)(1 − e^{−s/τ}).

    Parameters
    ----------
    x0, v0 : ndarray, shape (..., n)
        Position and velocity at the start [plan units, per unit plan time].
    u : ndarray, shape (..., n)
        The command held [plan units per unit plan time].
    tau : float
        The velocity time constant τ [plan time]; τ = 0 is x' = u (v = u at once).
    s : float or ndarray, shape (S,)
        How long it is held [plan time]; an array gives the results a leading axis S.
    wind : ndarray, shape (n,), optional
        A constant wind w of x' = v + w (None: 0).

    Returns
    -------
    x, v : ndarray
        Position and velocity after ``s``, shaped as ``x0`` (with the leading axis S).

    """
    s_arr = np.asarray(s, dtype=float)
    grow = s_arr[..., None] if s_arr.ndim else s_arr
    drift = 0.0 if wind is None else grow * wind
    if tau <= 0.0:
        x = x0 + grow * u + drift
        return x, np.broadcast_to(u, np.shape(x)).copy()
    e = np.exp(-grow / tau)
    one_minus = -np.expm1(-grow / tau)
    return x0 + grow * u + tau * (v0 - u) * one_minus + drift, u + (v0 - u) * e


@dataclass
class _Member:
    """One member's command history: breakpoints, the command after each, the state at each."""

    tau: float
    times: list[float]
    commands: list[np.ndarray]
    states: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    wind: np.ndarray | None = None

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Return (x, v) at time t (every command in effect before t must be known)."""
        k = bisect_right(self.times, t) - 1
        if k < 0:
            return self.states[0]
        self._fill(k)
        x0, v0 = self.states[k]
        if t == self.times[k]:
            return x0, v0
        x, v = flow(x0, v0, self.commands[k], self.tau, t - self.times[k], self.wind)
        return x, v

    def _fill(self, k: int) -> None:
        """Compute the states at breakpoints up to ``k`` (their previous commands are known)."""
        while len(self.states) <= k:
            j = len(self.states) - 1
            x0, v0 = self.states[j]
            self.states.append(flow(x0, v0, self.commands[j], self.tau,
                                    self.times[j + 1] - self.times[j], self.wind))

    def travel(self, start: float, end: float) -> np.ndarray:
        """Return ∫ u over [start, end] of the known commands (the lead point's own motion)."""
        return travel(self.times, self.commands, start, end)


@dataclass(frozen=True)
class VehicleRun:
    """
    A flight of vehicles on their true continuous paths.

    ``times[i]`` member i's breakpoints (t0, then every instant a command takes effect,
    then the end of the last hold); ``commands[i]`` (len(times[i]), n) the command from
    each breakpoint on; ``states[i]`` the (x, v) at each; ``taus`` (m,) the lags.
    ``trajectory`` samples the true positions at the plan grid (its ``u`` the command
    each member's controller computed on step k); ``filter_log`` what the filters did.
    """

    times: tuple[np.ndarray, ...]
    commands: tuple[np.ndarray, ...]
    positions: tuple[np.ndarray, ...]
    velocities: tuple[np.ndarray, ...]
    taus: np.ndarray
    trajectory: Trajectory
    filter_log: FilterLog | None
    bounds: tuple[MemberBound, ...]
    winds: np.ndarray
    """(m, n) the constant unknown wind of each member's x' = v + w (zeros: none)."""

    def state(self, i: int, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Return member i's true (x, v) at time ``t``."""
        times = self.times[i]
        k = max(int(np.searchsorted(times, t, side='right')) - 1, 0)
        return flow(self.positions[i][k], self.velocities[i][k], self.commands[i][k],
                    float(self.taus[i]), max(t - float(times[k]), 0.0), self.winds[i])

    def positions_at(self, times: np.ndarray) -> np.ndarray:
        """
        Return every member's true position x_i(t) at ``times`` (T,): (T, m, n).

        The position of :meth:`state` at each time, the same floats (the exact flow from
        the last breakpoint before it, by the same operations), for all times at once.
        """
        times = np.asarray(times, dtype=float)
        m, n = len(self.times), self.trajectory.n
        out = np.empty((len(times), m, n))
        for i in range(m):
            breaks = self.times[i]
            k = np.maximum(np.searchsorted(breaks, times, side='right') - 1, 0)
            out[:, i] = _flow_many(self.positions[i][k], self.velocities[i][k],
                                   self.commands[i][k], float(self.taus[i]),
                                   np.maximum(times - breaks[k], 0.0), self.winds[i])[0]
        return out

    def tracking_error(self) -> np.ndarray:
        """Return max over the breakpoints of |x_i − p_i| = τ_i |v_i| per member (m,)."""
        return np.array([float(tau * np.max(np.linalg.norm(v, axis=1)))
                         for tau, v in zip(self.taus, self.velocities)])


def simulate_vehicles(plan: Plan, phase: np.ndarray | None = None, filtered: bool = True,
                      old_filter: bool = False, winds: np.ndarray | None = None,
                      timeout: float | None = None,
                      starved: dict[int, Collection[int]] | None = None,
                      hold: float | None = None) -> VehicleRun:
    """
    Fly a plan's team as its vehicles (module docstring) with every member's filter.

    ``phase`` (m,) overrides :func:`phases`; ``filtered`` False flies the LQ alone;
    ``old_filter`` True uses the filter of docs/safety.md §2 on measured positions with
    the pose ages declared (:meth:`SafetyFilter.command` with one age per member) — the
    kinematic realtime filter, kept to show what asynchronous switching does to it.
    ``winds`` (m, n): a constant wind per member the controllers do not know,
    x' = v + w [plan units per unit plan time] (None: none). ``timeout`` T [plan time]:
    every vehicle holds a command at most T after it took effect, then u = 0 (None: until
    the next one, however late). ``starved`` member → the ticks k its controller misses
    (no command: the vehicle holds the last one). ``hold`` the H the rows allow for
    (None: max(T, h) with a timeout, else h).

    Parameters
    ----------
    plan : Plan
        The plan (:func:`~team_control.numerics.plan.make_plan`); its scenario's vehicle
        blocks give each member's τ_i, pose age and command latency [plan time].
    phase : ndarray, shape (m,), optional
        The controllers' phases φ_i ∈ [0, h) [plan time].
    filtered : bool, optional
        False: the LQ command alone.
    old_filter : bool, optional
        True: the kinematic filter on measured positions (see above).
    winds : array_like, shape (m, n), optional
        The unknown constant winds [plan units per plan time].
    timeout : float, optional
        T [plan time].
    starved : dict of int to collection of int, optional
        Member index → the tick indices k it misses.
    hold : float, optional
        H [plan time].

    Returns
    -------
    VehicleRun
        Per member the breakpoints (B_i,), commands, positions and velocities (B_i, n) of
        the true path [plan units, plan units per plan time], the lags τ (m,), the
        trajectory sampled on the plan grid (x (steps + 1, m, n), u (steps, m, n): what the
        controllers computed), the filter log (None when not filtered), the bounds and the
        winds (m, n).

    """
    sc = plan.scenario
    gains = plan.gains
    m, n = sc.m, sc.dimension
    h = float(sc.horizon.dt)
    t0 = float(sc.horizon.t0)
    bounds = team_bounds(sc)
    phase = phases(sc) if phase is None else np.asarray(phase, dtype=float)
    taus = np.array([b.tau for b in bounds])
    ages = np.array([b.pose_age for b in bounds])
    latency = np.array([b.latency for b in bounds])
    winds = np.zeros((m, n)) if winds is None else np.asarray(winds, dtype=float).reshape(m, n)
    skipped = {} if starved is None else {int(i): set(ks) for i, ks in starved.items()}
    limit = math.inf if timeout is None else float(timeout)
    rows_hold = (None if hold is None and timeout is None
                 else float(hold) if hold is not None else max(limit, h))
    members, effects, slots = [], [], []
    for i in range(m):
        effect = [t0 + float(phase[i]) + k * h + float(latency[i]) for k in range(gains.steps)]
        ticked = [k for k in range(gains.steps) if k not in skipped.get(i, ())]
        times, slot = [t0], {}
        for a, k in enumerate(ticked):
            slot[k] = len(times)
            times.append(effect[k])
            until = effect[ticked[a + 1]] if a + 1 < len(ticked) else effect[k] + h
            if effect[k] + limit < until:
                times.append(effect[k] + limit)     # the vehicle's timeout: u = 0 (braking)
        if len(ticked) and effect[ticked[-1]] + limit >= effect[ticked[-1]] + h:
            times.append(effect[ticked[-1]] + h)
        members.append(_Member(tau=float(taus[i]), times=times,
                               commands=[np.zeros(n) for _ in times],
                               states=[(np.array(sc.starts[i], dtype=float), np.zeros(n))],
                               wind=winds[i] if np.any(winds[i]) else None))
        effects.append(np.array(effect))
        slots.append(slot)
    filters, tubes = None, None
    lead = LeadTeam.of(bounds, float(sc.min_separation), h)
    log = FilterLog.empty(gains.steps, m) if filtered else None
    catch_up = (catch_ups(sc.safety.deadlock, sc.targets, gains.t, gains,
                          float(sc.min_separation)) if filtered else None)
    if filtered:
        settings = (lead.settings(float(sc.min_separation), float(sc.safety.rate),
                                  sc.safety.deadlock) if not old_filter
                    else FilterSettings.of_scenario(sc))
        filters = [SafetyFilter(i, settings) for i in range(m)]
        rho = lead.rho if not old_filter else np.zeros(m)
        tubes = [member_tube(plan.tube, effects[i], h, float(rho[i])) for i in range(m)]
    member_gains = [gains.member(i) for i in range(m)]
    ticks = sorted((t0 + float(phase[i]) + k * h, i, k)
                   for i in range(m) for k in slots[i])
    computed = np.zeros((gains.steps, m, n))
    for c, i, k in ticks:
        X = np.empty((m, n))
        V = np.empty((m, n))
        for j in range(m):
            X[j], V[j] = members[j].state(max(c - float(ages[j]), t0))
        P = lead.lead_points(X, V)
        own = members[i]
        seen = max(c - float(ages[i]), t0)
        if not old_filter:
            P[i] = P[i] + own.travel(seen, c + float(latency[i]))
        state = X if old_filter else P
        lq = member_gains[i].command(k, state.ravel())
        u = lq
        if filters is not None and tubes is not None and log is not None:
            start = time.perf_counter()
            tube = tubes[i].step(k)
            member_filter = filters[i]
            if old_filter:
                def solve(aim: np.ndarray) -> FilterResult:
                    return member_filter.command(X, aim, h, tube, ages)
            else:
                def solve(aim: np.ndarray) -> FilterResult:
                    return lead.command(member_filter, P, aim, tube, hold=rows_hold)
            if catch_up is None:
                result = solve(lq)
            else:       # the member's own state: what its LQ command is computed from
                result = catch_up[i].command(k, state[i], lq, solve, state)
            log.record(k, i, result, lq, time.perf_counter() - start)
            u = result.u
        own.commands[slots[i][k]] = np.array(u, dtype=float)
        computed[k, i] = u
    for member in members:
        member._fill(len(member.times) - 1)
    grid = np.asarray(gains.t, dtype=float)
    x_grid = np.array([[members[i].state(float(t))[0] for i in range(m)] for t in grid])
    trajectory = Trajectory(t=grid.copy(), x=x_grid, u=computed, names=tuple(sc.names))
    return VehicleRun(times=tuple(np.array(mb.times) for mb in members),
                      commands=tuple(np.array(mb.commands) for mb in members),
                      positions=tuple(np.array([s[0] for s in mb.states]) for mb in members),
                      velocities=tuple(np.array([s[1] for s in mb.states]) for mb in members),
                      taus=taus, trajectory=trajectory, filter_log=log, bounds=bounds,
                      winds=winds)


def member_tube(tube: Tube, effect: np.ndarray, h: float, rho: float) -> TubeSteps:
    """
    Sample the tube shrunk by ``rho`` where a member's commands hold containment.

    ``effect`` (steps,) the instants its commands take effect; each is checked at the
    midpoint and end of its own hold (clipped to [t0, θ]) and at every knot of the tube
    inside the hold (at s = t_knot − effect, docs/safety.md §3). Returns the
    :class:`~team_control.numerics.safety.filter.TubeSteps` of the holds, each W divided by
    the shrink factor of its sample.

    Parameters
    ----------
    tube : Tube
        q(t), Q(t) [plan units].
    effect : ndarray, shape (steps,)
        The instants the member's commands take effect [plan time].
    h : float
        The hold, one control step [plan time].
    rho : float
        ρ_i, the shrink of the tube (the member's lead-point allowance) [plan units].

    Returns
    -------
    TubeSteps
        One containment sample set per step: the midpoint, the end and the knots of each hold.

    """
    lo, hi = tube.t0, tube.theta
    effect = np.asarray(effect, dtype=float)
    mid = np.clip(effect + 0.5 * h, lo, hi)
    end = np.clip(effect + h, lo, hi)
    q_mid, Q_mid = tube.evaluate(mid)
    q_end, Q_end = tube.evaluate(end)
    breaks = np.asarray(tube.breakpoints, dtype=float)
    step, index = knots_inside(effect, mid, end, breaks)
    when = breaks[index]
    q_knot, Q_knot = (tube.evaluate(when) if len(when) else
                      (np.zeros((0,) + q_mid.shape[1:]), np.zeros((0,) + Q_mid.shape[1:])))
    samples = steps_of_samples(q_mid, Q_mid, q_end, Q_end, step, when - effect[step], q_knot,
                               Q_knot)
    return shrink_steps(samples, Q_mid, Q_end, Q_knot, rho)


def grid_tube(t: np.ndarray, tube: Tube, rho: float) -> TubeSteps:
    """
    Return the tube of commands that take effect on the grid ``t`` (lockstep), shrunk by ρ.

    The samples of :func:`~team_control.numerics.safety.filter.tube_steps` (what /team/tube
    carries, so a lockstep controller builds the same ones) through :func:`shrink_steps`.

    Parameters
    ----------
    t : array_like, shape (steps + 1,)
        The control grid [plan time].
    tube : Tube
        q(t), Q(t) [plan units].
    rho : float
        ρ, the shrink of the tube [plan units].

    Returns
    -------
    TubeSteps
        The samples of each step [t_k, t_k+1] (midpoint, end, knots), W divided by the
        shrink factor of its sample.

    """
    t = np.asarray(t, dtype=float)
    _, Q_mid = tube.evaluate(0.5 * (t[:-1] + t[1:]))
    _, Q_end = tube.evaluate(t[1:])
    Q_knot = knot_rows(t, tube)[3]
    return shrink_steps(tube_steps(t, tube), Q_mid, Q_end, Q_knot, rho)


def closest_approach_exact(run: VehicleRun, until: float | None = None
                           ) -> tuple[float, int, int, float]:
    """
    Return the closest approach of eq 13 on the TRUE continuous paths of a vehicle flight.

    Over [t0, ``until``]. Every interval between command changes of any member is sampled
    at 16 sub-intervals; a sub-interval whose bound (mean of its ends − half its length ×
    the pair's largest relative speed) is below the best sample is refined by bounded
    scalar minimisation (xatol 1e-12 of the interval), so the result is the minimum to
    that accuracy.

    Parameters
    ----------
    run : VehicleRun
        The flight (:func:`simulate_vehicles`): each member's breakpoints, commands and
        states on its first-order-lag path.
    until : float, optional
        The end [plan time] (None: the end of the last hold plus 5 τ_max, when every lead
        point has stopped).

    Returns
    -------
    distance : float
        min over pairs and time of |x_i(t) − x_j(t)| [plan units].
    i, j : int
        The pair, i < j.
    t : float
        When [plan time].

    """
    m = len(run.times)
    tau_max = float(np.max(run.taus)) if m else 0.0
    end = max(float(t[-1]) for t in run.times) + 5.0 * tau_max if until is None else until
    t0 = float(run.times[0][0])
    events = np.unique(np.concatenate([t[t <= end] for t in run.times] + [np.array([end])]))
    events = events[(events >= t0) & (events <= end)]
    samples = 16
    frac = np.linspace(0.0, 1.0, samples + 1)
    best = (math.inf, 0, 1, t0)
    # per member: at each event interval, the state at its start and the command held
    starts = events[:-1]
    lengths = np.diff(events)
    pos, vel, cmd = [], [], []
    for i in range(m):
        times = run.times[i]
        k = np.clip(np.searchsorted(times, starts, side='right') - 1, 0, len(times) - 1)
        s = starts - times[k]
        x, v = _flow_many(run.positions[i][k], run.velocities[i][k], run.commands[i][k],
                          float(run.taus[i]), s, run.winds[i])
        pos.append(x)
        vel.append(v)
        cmd.append(run.commands[i][k])
    ts = starts[:, None] + lengths[:, None] * frac[None, :]     # (E, S+1)
    for i in range(m):
        wi = run.winds[i]
        xi = _flow_grid(pos[i], vel[i], cmd[i], float(run.taus[i]), ts - starts[:, None], wi)
        speed_i = (np.maximum(np.linalg.norm(vel[i], axis=1), np.linalg.norm(cmd[i], axis=1))
                   + float(np.linalg.norm(wi)))
        for j in range(i + 1, m):
            wj = run.winds[j]
            xj = _flow_grid(pos[j], vel[j], cmd[j], float(run.taus[j]), ts - starts[:, None],
                            wj)
            dist = np.linalg.norm(xi - xj, axis=-1)                    # (E, S+1)
            e, s = np.unravel_index(int(np.argmin(dist)), dist.shape)
            if dist[e, s] < best[0]:
                best = (float(dist[e, s]), i, j, float(ts[e, s]))
            speed = (speed_i + np.maximum(np.linalg.norm(vel[j], axis=1),
                                          np.linalg.norm(cmd[j], axis=1))
                     + float(np.linalg.norm(wj)))
            bound = (0.5 * (dist[:, :-1] + dist[:, 1:])
                     - 0.5 * (lengths / samples * speed)[:, None])
            for e, s in zip(*np.nonzero(bound < best[0])):
                lo, hi = frac[s] * lengths[e], frac[s + 1] * lengths[e]
                if hi <= lo:
                    continue

                def gap(t: float, e: int = int(e), i: int = i, j: int = j) -> float:
                    a = flow(pos[i][e], vel[i][e], cmd[i][e], float(run.taus[i]), t,
                             run.winds[i])[0]
                    b = flow(pos[j][e], vel[j][e], cmd[j][e], float(run.taus[j]), t,
                             run.winds[j])[0]
                    return float(np.linalg.norm(a - b))
                found = minimize_scalar(gap, bounds=(lo, hi), method='bounded',
                                        options={'xatol': 1e-12 * max(lengths[e], 1e-300)})
                value = float(found.fun)
                if value < best[0]:
                    best = (value, i, j, float(starts[e] + found.x))
    return best


def closest_lead_approach(run: VehicleRun, need: np.ndarray) -> tuple[float, int, int, float]:
    """
    Return (gap, i, j, t): the least |p_i(t) − p_j(t)| − need_ij on the true paths.

    The lead points p = x + τv move as p' = u, straight between command changes, so the
    minimum on each interval is that of a linear relative motion (closed form). ``need``
    (m, m) the pair distances the filter keeps (Γ_ij = γ + ρ_i + ρ_j).

    Parameters
    ----------
    run : VehicleRun
        The flight (:func:`simulate_vehicles`), over [t0, the end of the last hold].
    need : ndarray, shape (m, m)
        Γ_ij [plan units]; only i < j is read.

    Returns
    -------
    gap : float
        min over pairs and time of |p_i(t) − p_j(t)| − Γ_ij [plan units] (negative: the
        lead points came closer than the filter keeps them).
    i, j : int
        The pair, i < j.
    t : float
        When [plan time].

    """
    m = len(run.times)
    t0 = float(run.times[0][0])
    end = max(float(t[-1]) for t in run.times)
    events = np.unique(np.concatenate(list(run.times)))
    events = events[(events >= t0) & (events <= end)]
    starts, lengths = events[:-1], np.diff(events)
    lead, cmd = [], []
    for i in range(m):
        times = run.times[i]
        k = np.clip(np.searchsorted(times, starts, side='right') - 1, 0, len(times) - 1)
        x, v = _flow_many(run.positions[i][k], run.velocities[i][k], run.commands[i][k],
                          float(run.taus[i]), starts - times[k], run.winds[i])
        lead.append(x + float(run.taus[i]) * v)
        cmd.append(run.commands[i][k] + run.winds[i])     # p' = u + w
    best = (math.inf, 0, 1, t0)
    for i in range(m):
        for j in range(i + 1, m):
            d0, delta = lead[i] - lead[j], cmd[i] - cmd[j]
            speed2 = np.einsum('en,en->e', delta, delta)
            with np.errstate(divide='ignore', invalid='ignore'):
                s = np.where(speed2 > 0.0, -np.einsum('en,en->e', d0, delta) / speed2, 0.0)
            s = np.clip(s, 0.0, lengths)
            gap = np.linalg.norm(d0 + s[:, None] * delta, axis=1) - float(need[i, j])
            e = int(np.argmin(gap))
            if gap[e] < best[0]:
                best = (float(gap[e]), i, j, float(starts[e] + s[e]))
    return best


def _flow_many(x0: np.ndarray, v0: np.ndarray, u: np.ndarray, tau: float, s: np.ndarray,
               wind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`flow` row by row: x0, v0, u (E, n), s (E,), one wind (n,)."""
    s = s[:, None]
    if tau <= 0.0:
        return x0 + s * u + s * wind, u.copy()
    one_minus = -np.expm1(-s / tau)
    return (x0 + s * u + tau * (v0 - u) * one_minus + s * wind,
            u + (v0 - u) * np.exp(-s / tau))


def _flow_grid(x0: np.ndarray, v0: np.ndarray, u: np.ndarray, tau: float, s: np.ndarray,
               wind: np.ndarray) -> np.ndarray:
    """Positions of :func:`flow` for x0, v0, u (E, n) at offsets s (E, S): (E, S, n)."""
    s = s[:, :, None]
    out: np.ndarray = x0[:, None, :] + s * (u[:, None, :] + wind)
    if tau > 0.0:
        out = out + tau * (v0 - u)[:, None, :] * -np.expm1(-s / tau)
    return out


def vehicle_metrics(run: VehicleRun, gamma: float) -> dict[str, object]:
    """
    Return the metrics.json keys of a vehicle flight (docs/interface.md §3, plan units).

    ``max_tracking_error`` max over members and time of |x_i − p_i| = τ_i |v_i| (the lead
    point is the reference the filter steers; |v| is largest at a breakpoint, since v
    moves straight between them), ``tracking_bound`` each member's declared or derived
    bound of it (None without a speed limit), and ``min_pairwise_distance``,
    ``min_pairwise_pair``, ``min_pairwise_time`` and ``separation_ok`` on the TRUE
    continuous paths (:func:`closest_approach_exact`), replacing the values of the sampled
    grid. (Containment on the true paths is
    :func:`~team_control.numerics.evaluation.metrics.run_metrics` with ``path=run.positions_at``.)

    Parameters
    ----------
    run : VehicleRun
        The flight (:func:`simulate_vehicles`).
    gamma : float
        γ, the minimum separation of eq 13 [plan units].

    Returns
    -------
    dict
        ``max_tracking_error`` (float), ``tracking_bound`` (m floats or None),
        ``min_pairwise_distance`` (float), ``min_pairwise_pair`` (two member names),
        ``min_pairwise_time`` (float, plan time), ``separation_ok`` (bool: the distance
        ≥ γ); lengths in plan units.

    """
    closest, i, j, t = closest_approach_exact(run)
    names = run.trajectory.names
    return {'max_tracking_error': float(np.max(run.tracking_error(), initial=0.0)),
            'tracking_bound': [float(b.lag) if math.isfinite(b.lag) else None
                               for b in run.bounds],
            'min_pairwise_distance': float(closest),
            'min_pairwise_pair': [names[i], names[j]],
            'min_pairwise_time': float(t),
            'separation_ok': bool(closest >= gamma)}
