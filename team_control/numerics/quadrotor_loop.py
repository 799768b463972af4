"""
The offline closed loop of ``flight.backend: mujoco``: the quadrotors fly the lead-point filter.

What ``simulate`` flies for a mujoco scenario (docs/safety.md §6, numerics/safety/lead_team.py).
Every member's vehicle is the one derived from ``flight.quadrotor``
(numerics/safety/quadrotor_vehicle.py): a first-order lag τ up to a characterised stray, chased
by the member's reference tracker. At every control step k, in lockstep (no latency):

1. X_k [plan units] and V_k [plan units per unit plan time] of every member are read from
   the MuJoCo team as a lockstep controller receives them, positions from poses
   (``Wire.seen``) and velocities from the m/s the simulator publishes
   (numerics/core/wire.py ``from_speed``);
2. each member's tick (:func:`~team_control.numerics.safety.lead_team.lead_tick`): the lead
   points P = X + τ V, its own row its reference q_i, the LQ on them, its filter on the
   tube shrunk by ρ_i (``member_tube``: sampled at the midpoint and end of this hold and
   at the tube's knots inside it),
   the vehicle command u_i + k (q_i − p_i);
3. the MuJoCo team flies the commands as the simulator reads them from cmd_vel
   (``Wire.applied``) for h, and records every physics step.

The run keeps the true states at every physics step (the model's 500 Hz or faster):
the metrics (:meth:`QuadrotorRun.metrics`) take the closest approach, containment and
the tracking errors |x − q|, |p − q| on them, between the control steps too.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import TYPE_CHECKING

import numpy as np

from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.core.wire import from_speed, Wire
from team_control.numerics.safety.filter import SafetyFilter
from team_control.numerics.safety.filter_log import FilterLog
from team_control.numerics.safety.lead_team import lead_tick, LeadTeam
from team_control.numerics.safety.tube_frame import grid_frame
from team_control.numerics.safety.vehicle_bound import MemberBound, team_bounds
from team_control.numerics.safety.watch import levels
from team_control.numerics.vehicle_loop import grid_tube
from team_control.numerics.world.mujoco_team import MujocoTeam

if TYPE_CHECKING:
    from team_control.numerics.plan import Plan
    from team_control.numerics.tube.ellipsoid import Tube
    from team_control.numerics.world.wind import Wind


@dataclass(frozen=True)
class QuadrotorRun:
    """
    A mujoco flight of the lead-point filter, with its true states at every physics step.

    ``trajectory`` the states at the plan grid and the commands the vehicles were sent;
    ``filter_log`` what the filters did (None without); ``bounds`` each member's;
    ``times`` (S + 1,) [plan time] t0 and the end of every physics step; ``positions``
    (S + 1, m, n) [plan units]; ``velocities`` (S + 1, m, n) [plan units per unit plan
    time]; ``references`` (S + 1, m, n) the members' references q [plan units] (the
    measured lead point for untracked members).
    """

    trajectory: Trajectory
    filter_log: FilterLog | None
    bounds: tuple[MemberBound, ...]
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    references: np.ndarray
    frames: np.ndarray | None = None
    """(S + 1, n) the tube frame's velocity at every state (numerics/safety/tube_frame.py: f_k,
    straight between steps); None: no frame."""

    @property
    def leads(self) -> np.ndarray:
        """Return the lead points p = x + τ (v − f) (S + 1, m, n) [plan units] (f: the frame)."""
        tau = np.array([b.tau for b in self.bounds])
        v = self.velocities if self.frames is None else self.velocities - self.frames[:, None]
        lead: np.ndarray = self.positions + tau[None, :, None] * v
        return lead

    def tracking_errors(self) -> np.ndarray:
        """Return max over the physics steps of |x_i − q_i| per member (m,) [plan units]."""
        error: np.ndarray = np.linalg.norm(self.positions - self.references, axis=2).max(axis=0)
        return error

    def strays(self) -> np.ndarray:
        """Return max over the physics steps of |p_i − q_i| per member (m,) [plan units]."""
        stray: np.ndarray = np.linalg.norm(self.leads - self.references, axis=2).max(axis=0)
        return stray

    def closest(self) -> tuple[float, int, int, float]:
        """
        Return (distance, i, j, t): the closest approach on the physics-step states.

        Exact on the straight segments between consecutive physics steps (2 ms or less:
        at 6 m/s of closing speed the true path is within 1e-5 m of them).
        """
        x = self.positions
        m = x.shape[1]
        best = (np.inf, 0, 1, float(self.times[0]))
        for i in range(m):
            for j in range(i + 1, m):
                d = x[:, i] - x[:, j]
                a, b = d[:-1], d[1:]
                step = b - a
                length = np.einsum('sn,sn->s', step, step)
                with np.errstate(divide='ignore', invalid='ignore'):
                    s = np.where(length > 0.0, -np.einsum('sn,sn->s', a, step) / length, 0.0)
                s = np.clip(s, 0.0, 1.0)
                gap = np.linalg.norm(a + s[:, None] * step, axis=1)
                e = int(np.argmin(gap))
                if gap[e] < best[0]:
                    t = float(self.times[e] + s[e] * (self.times[e + 1] - self.times[e]))
                    best = (float(gap[e]), i, j, t)
        return best

    def positions_at(self, t: np.ndarray) -> np.ndarray:
        """Return the positions (T, m, n) at plan times ``t`` (T,), straight between steps."""
        t = np.clip(np.asarray(t, dtype=float), self.times[0], self.times[-1])
        k = np.clip(np.searchsorted(self.times, t, side='right') - 1, 0, len(self.times) - 2)
        s = (t - self.times[k]) / (self.times[k + 1] - self.times[k])
        step = self.positions[k + 1] - self.positions[k]
        x: np.ndarray = self.positions[k] + s[:, None, None] * step
        return x

    def containment(self, tube: Tube) -> tuple[np.ndarray, np.ndarray]:
        """
        Return (times, (x_i − q)ᵀQ⁻¹(x_i − q) (T, m)) at every physics step and tube knot.

        The knots inside the flight (where q and Q kink, docs/safety.md §3) at the
        positions between the physics steps around them.
        """
        knots = np.asarray(tube.breakpoints, dtype=float)
        knots = knots[(knots > self.times[0]) & (knots < self.times[-1])]
        times = np.concatenate([self.times, knots])
        x = np.concatenate([self.positions, self.positions_at(knots)])
        order = np.argsort(times, kind='stable')
        times, x = times[order], x[order]
        q, Q = tube.evaluate(np.clip(times, tube.t0, tube.theta))
        level: np.ndarray = levels(x, q, np.linalg.inv(Q))
        return times, level

    def metrics(self, gamma: float, tube: Tube) -> dict[str, object]:
        """
        Return the metrics.json keys of the flight on its true states (docs/interface.md §3).

        ``min_pairwise_distance`` (and pair, time), ``separation_ok``, ``max_containment``
        (and member, time), ``contained_ok`` on the physics-step states and at the tube's
        knots (replacing the grid's); ``max_tracking_error`` max |x_i − q_i| and
        ``tracking_bound`` the ρ_i it is bounded by; ``max_lead_stray`` max |p_i − q_i| and
        ``lead_stray_bound`` E_i.
        """
        distance, i, j, t = self.closest()
        times, level = self.containment(tube)
        worst_s, worst_i = np.unravel_index(int(np.argmax(level)), level.shape)
        names = self.trajectory.names
        return {'min_pairwise_distance': distance, 'min_pairwise_pair': [names[i], names[j]],
                'min_pairwise_time': t, 'separation_ok': bool(distance >= gamma),
                'max_containment': float(level[worst_s, worst_i]),
                'max_containment_member': names[int(worst_i)],
                'max_containment_time': float(times[worst_s]),
                'contained_ok': bool(level.max() <= 1.0),
                'max_tracking_error': float(self.tracking_errors().max()),
                'tracking_bound': [float(b.lag) for b in self.bounds],
                'max_lead_stray': float(self.strays().max()),
                'lead_stray_bound': [float(b.stray) for b in self.bounds]}


def simulate_quadrotors(plan: Plan, filtered: bool = True, wind: Wind | None = None
                        ) -> QuadrotorRun:
    """
    Fly a mujoco plan's team with every member's lead-point filter (module docstring).

    ``filtered`` False flies the LQ on the lead points alone; ``wind`` the unknown wind
    (numerics/world/wind.py) the MuJoCo team feels as air velocity.

    Parameters
    ----------
    plan : Plan
        A plan of a ``flight.backend: mujoco`` scenario
        (:func:`~team_control.numerics.plan.make_plan`); ``flight`` gives the scales to
        [m] and [s] and the quadrotor model.
    filtered : bool, optional
        False: the LQ command on the lead points alone.
    wind : Wind, optional
        The air velocity the quadrotors feel (None: still air).

    Returns
    -------
    QuadrotorRun
        The trajectory on the plan grid (x (steps + 1, m, n), u (steps, m, n): the
        commands as the simulator read them [plan units]), the filter log (None when not
        filtered), the members' bounds, and at every physics step (S + 1 states) the times
        [plan time], positions, velocities, references (S + 1, m, n) and tube-frame
        velocities (S + 1, n) or None [plan units, plan units per plan time].

    """
    sc = plan.scenario
    gains = plan.gains
    m, n = sc.m, sc.dimension
    h = float(sc.horizon.dt)
    t0 = float(sc.horizon.t0)
    L, T = sc.flight.length_scale, sc.flight.time_scale
    wire = Wire(L, T)
    bounds = team_bounds(sc)
    gamma = float(sc.min_separation)
    lead = LeadTeam.of(bounds, gamma, h)
    filters: list[SafetyFilter | None] = [None] * m
    tubes = None
    if filtered:
        settings = lead.settings(gamma, float(sc.safety.rate), sc.safety.deadlock)
        filters = [SafetyFilter(i, settings) for i in range(m)]
        # lockstep: the grid's samples (as /team/tube carries them) shrunk by ρ_i
        tubes = [grid_tube(gains.t, plan.tube, float(lead.rho[i])) for i in range(m)]
    log = FilterLog.empty(gains.steps, m) if filtered else None
    members = [gains.member(i) for i in range(m)]
    grid = np.asarray(gains.t, dtype=float)
    frame = grid_frame(plan.tube, grid, lead.frame_acceleration)
    framed = bool(np.any(frame))
    team = MujocoTeam(sc.starts, flight=sc.flight, t0=t0, dynamics=sc.dynamics, wind=wind)
    team.record = True
    references: list[np.ndarray | None] = [None] * m
    x = np.empty((gains.steps + 1, m, n))
    sent = np.empty((gains.steps, m, n))
    times, states, speeds, refs = [t0], [team.positions.copy()], [team.velocities.copy()], []
    frames = [frame[0]]
    for k in range(gains.steps):
        X = wire.seen(team.positions)
        V = from_speed(team.velocities, L, T)
        x[k] = team.positions
        U = np.empty((m, n))
        start = np.empty((m, n))
        moving = np.empty((m, n))
        for i in range(m):
            began = time.perf_counter()
            tube = None if tubes is None else tubes[i].step(k)
            tick = lead_tick(lead, i, members[i], filters[i], k, X, V, tube, references[i],
                             frame[k] if framed else None, frame[k + 1] if framed else None)
            if log is not None and tick.result is not None:
                log.record(k, i, tick.result, tick.lq, time.perf_counter() - began)
            U[i] = tick.command
            start[i] = X[i] + lead.tau[i] * (V[i] - frame[k]) if tick.reference is None else (
                tick.reference - h * tick.u)
            moving[i] = 0.0 if tick.reference is None else tick.u
            references[i] = tick.reference
        sent[k] = wire.applied(U)
        team.substeps.clear()
        team.step(sent[k], float(grid[k + 1] - grid[k]))     # as the simulator node steps
        sub = len(team.substeps)
        for j, (xs, vs) in enumerate(team.substeps, start=1):
            s = h * j / sub
            times.append(t0 + k * h + s)
            states.append(xs)
            speeds.append(vs)
            refs.append(start + s * moving)
            frames.append(frame[k] + (j / sub) * (frame[k + 1] - frame[k]))
    x[-1] = team.positions
    # the reference at t0 is every member's first (its lead point then); untracked
    # members' references are their measured lead points, held over each step
    positions = np.array(states)
    velocities = from_speed(np.array(speeds), L, T)
    taus = np.array([b.tau for b in bounds])
    first = positions[0] + taus[:, None] * (velocities[0] - frame[0])
    references_all = np.concatenate([first[None], np.array(refs)])
    trajectory = Trajectory(t=np.asarray(gains.t, dtype=float).copy(), x=x, u=sent,
                            names=tuple(sc.names))
    return QuadrotorRun(trajectory=trajectory, filter_log=log, bounds=bounds,
                        times=np.array(times), positions=positions, velocities=velocities,
                        references=references_all,
                        frames=np.array(frames) if framed else None)
