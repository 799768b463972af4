"""
One member's tick of the lead-point filter (docs/safety.md §6): what every flier shares.

The offline vehicle loop (numerics/vehicle_loop.py) and every realtime controller
(ros/controller_node.py) compute a lagging member's command the same way, from this
module; only where the measurements come from differs. At member i's tick c, with every
member j's position x_j and velocity v_j measured a_j earlier (plan units),

    p_j = x_j + τ_j v_j                                  (the lead point; p' = u + w)
    p̂_i = p_i(c − a_i) + ∫_{c − a_i}^{c + ℓ_i} u_i       (its own commands in flight)
    Γ_ij = γ + ρ_i + ρ_j,   ρ = lag + drift               (numerics/safety/vehicle_bound.py)
    δ_ij = w_i (a_i + ℓ_i + H) + (r_j + w_j)(a_j + ℓ_i + H)

and :meth:`SafetyFilter.lead_command` solves member i's rows with them. ``a_j`` is the
declared ``pose_latency`` offline and the measured age (at least the declared one) in a
controller; ℓ_i the declared ``command_latency``; H the longest the vehicle can hold the
command: h in lockstep, and where the vehicle brakes on its own ``command_timeout`` T
(a realtime controller, the offline loop given one) H = max(T, h), so that a command the
controller does not replace in time (starved, crashed, lost) is still covered until the
vehicle's own braking ends it (docs/safety.md §6, commands held until a timeout).

**Tracked vehicles** (a quadrotor of ``flight.backend: mujoco``; ``gain`` k_i > 0,
numerics/safety/quadrotor_vehicle.py). Member i holds its reference q_i (q_i' = u_i exactly,
q_i(t0) = p_i(t0)) instead of its measured lead point: row i of the filter's points is
q_i, the vehicle is sent u_i + k_i (q_i − p_i), and the others' measured lead points
are within E_j (``stray``) of their references, so

    δ_ij += E_j.

:func:`lead_tick` is one member's whole tick in lockstep (no latency): what
``simulate`` (numerics/quadrotor_loop.py) and a lockstep controller both call, from the
team's positions and velocities at the tick.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from team_control.numerics.geometry.balls import into_ball
from team_control.numerics.lq.gains import MemberCommand
from team_control.numerics.safety.filter import FilterSettings, SafetyFilter, TubeStep
from team_control.numerics.safety.filter_log import FilterResult
from team_control.numerics.safety.tube_frame import shifted
from team_control.numerics.safety.vehicle_bound import MemberBound


def travel(times: Sequence[float], commands: Sequence[np.ndarray], start: float,
           end: float, timeout: float = math.inf) -> np.ndarray:
    """
    Return ∫_start^end u [plan units] of a held command history (the own lead point's motion).

    ``times`` (sorted) the instants the ``commands`` take effect, each held until the next
    (the last one on) or until ``timeout`` [plan time] after it took effect, whichever
    comes first: then the vehicle brakes, u = 0 (docs/safety.md §6, the command timeout);
    before the first one u = 0. A lead point obeys p' = u, so this is how far the member's
    own commands in flight move it (module docstring, p̂_i).

    Parameters
    ----------
    times : sequence of float, length K, sorted
        The instants the commands take effect [plan time].
    commands : sequence of ndarray, length K, each shape (n,)
        The commands u [plan units per unit plan time].
    start, end : float
        The interval integrated over [plan time]; none when end ≤ start.
    timeout : float
        T, how long a command is held at most [plan time] (inf: until the next).

    Returns
    -------
    ndarray, shape (n,)
        ∫_start^end u [plan units] (shape () zero when ``commands`` is empty).

    """
    total = np.zeros_like(np.asarray(commands[0], dtype=float)) if len(commands) else 0.0
    k = max(bisect_right(times, start) - 1, 0)
    while k < len(times) and times[k] < end:
        lo = max(times[k], start)
        hi = min(times[k + 1], end) if k + 1 < len(times) else end
        hi = min(hi, times[k] + timeout)
        if hi > lo:
            total = total + (hi - lo) * commands[k]
        k += 1
    return np.asarray(total, dtype=float)


@dataclass(frozen=True)
class LeadTeam:
    """
    The team's lead-point constants (plan units), from every member's :class:`MemberBound`.

    ``tau`` (m,) τ_j [plan time]; ``speed`` (m,) the filters' speed limits r_j [plan units
    / plan time]; ``push`` (m,) w_j; ``age`` (m,) the declared pose ages a_j and
    ``latency`` (m,) ℓ_j [plan time]; ``rho`` (m,) ρ_j [plan units]; ``need`` (m, m)
    Γ_ij; ``hold`` H = h [plan time]; ``stray`` (m,) E_j [plan units] and ``gain``
    (m,) k_j [1/plan time] and ``ball`` (m,) β_j [plan units / plan time] of tracked
    vehicles (0, 0, inf: untracked); ``frame`` (m,) A_j [plan units / plan time²] of a
    team flying in the tube frame (0: none) and ``top`` (m,) the absolute speed limits
    then (numerics/safety/tube_frame.py).
    """

    tau: np.ndarray
    speed: np.ndarray
    push: np.ndarray
    age: np.ndarray
    latency: np.ndarray
    rho: np.ndarray
    need: np.ndarray
    hold: float
    stray: np.ndarray | None = None
    gain: np.ndarray | None = None
    ball: np.ndarray | None = None
    frame: np.ndarray | None = None
    top: np.ndarray | None = None

    @classmethod
    def of(cls, bounds: tuple[MemberBound, ...], gamma: float, h: float) -> LeadTeam:
        """Return the constants of a team of ``bounds`` with γ = ``gamma`` and hold ``h``."""
        rho = np.array([b.rho for b in bounds], dtype=float)
        return cls(tau=np.array([b.tau for b in bounds], dtype=float),
                   speed=np.array([b.speed for b in bounds], dtype=float),
                   push=np.array([b.disturbance for b in bounds], dtype=float),
                   age=np.array([b.pose_age for b in bounds], dtype=float),
                   latency=np.array([b.latency for b in bounds], dtype=float),
                   rho=rho, need=float(gamma) + rho[:, None] + rho[None, :], hold=float(h),
                   stray=np.array([b.stray for b in bounds], dtype=float),
                   gain=np.array([b.gain for b in bounds], dtype=float),
                   ball=np.array([b.ball for b in bounds], dtype=float),
                   frame=np.array([b.frame for b in bounds], dtype=float),
                   top=np.array([b.top for b in bounds], dtype=float))

    @classmethod
    def of_rows(cls, rows: tuple[tuple[float, ...], ...], gamma: float, h: float) -> LeadTeam:
        """
        Return the constants of per-member rows (τ, r, w, a, ℓ, ρ, E, k, β, A, top), as :meth:`of`.

        What a plan label's ``tracked=`` carries (contract/plan_info.py): the same arrays
        :meth:`of` builds from the members' bounds, value for value.
        """
        a = np.array(rows, dtype=float).reshape(len(rows), 11)
        rho = a[:, 5].copy()
        return cls(tau=a[:, 0].copy(), speed=a[:, 1].copy(), push=a[:, 2].copy(),
                   age=a[:, 3].copy(), latency=a[:, 4].copy(), rho=rho,
                   need=float(gamma) + rho[:, None] + rho[None, :], hold=float(h),
                   stray=a[:, 6].copy(), gain=a[:, 7].copy(), ball=a[:, 8].copy(),
                   frame=a[:, 9].copy(), top=a[:, 10].copy())

    def settings(self, gamma: float, rate: float, deadlock: str) -> FilterSettings:
        """Return the filters' settings: the lead points' speed limits r_i = min(r, a τ / 2)."""
        return FilterSettings(gamma=float(gamma), rate=float(rate), max_speeds=self.speed,
                              deadlock=deadlock)

    @property
    def frame_acceleration(self) -> float:
        """Return the team's tube-frame acceleration A (the least of the members'; 0: none)."""
        if self.frame is None or not len(self.frame) or not np.all(self.frame > 0.0):
            return 0.0
        return float(self.frame.min())

    def lead_points(self, X: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Return p_j = x_j + τ_j v_j (m, n) of positions X and velocities V (m, n)."""
        P: np.ndarray = np.asarray(X, dtype=float) + self.tau[:, None] * np.asarray(V, dtype=float)
        return P

    def delta(self, i: int, ages: np.ndarray | None = None,
              hold: float | None = None) -> np.ndarray:
        """
        Return δ_ij (m,) of member i's rows (module docstring).

        ``ages`` (m,) the measurements' ages a_j [plan time] (None: the declared ones);
        ``hold`` how long this command may be held, H [plan time] (None: h).
        """
        a = self.age if ages is None else np.asarray(ages, dtype=float)
        h = self.hold if hold is None else float(hold)
        span = a + float(self.latency[i]) + h
        drift = float(self.push[i]) * (float(a[i]) + float(self.latency[i]) + h)
        # element by element drift + (r_j + w_j)·span_j: the same IEEE operations as a loop
        delta: np.ndarray = drift + (self.speed + self.push) * span
        if self.stray is not None and np.any(self.stray):
            delta = delta + self.stray       # (entry i is not a row of member i's)
        return delta

    def _declared_delta(self, i: int) -> np.ndarray:
        """Return :meth:`delta` of member i with the declared ages and H = h (cached)."""
        cache: dict[int, np.ndarray] = self.__dict__.setdefault('_cached_delta', {})
        delta = cache.get(i)
        if delta is None:
            delta = cache[i] = self.delta(i)
            delta.flags.writeable = False
        return delta

    def command(self, safety: SafetyFilter, P: np.ndarray, u_lq: np.ndarray,
                tube: TubeStep | None, ages: np.ndarray | None = None,
                hold: float | None = None) -> FilterResult:
        """
        Return member ``safety.index``'s filtered command from the lead points ``P`` (m, n).

        Row i of ``P`` is the member's own prediction p̂_i at the instant its command
        takes effect; ``tube`` the tube shrunk by ρ_i where this command holds
        containment; ``ages`` and ``hold`` as :meth:`delta`. The hold enters δ and the
        own reach r_i H only: the rate of the rows stays α/h, and members with other
        holds still add up (each row covers every instant of its own hold).
        """
        i = safety.index
        H = self.hold if hold is None else float(hold)
        delta = (self._declared_delta(i) if ages is None and hold is None
                 else self.delta(i, ages, hold))
        return safety.lead_command(P, u_lq, self.hold, tube, self.need[i], delta,
                                   float(safety.r) * H, float(self.push[i]))


@dataclass(frozen=True)
class LeadTick:
    """
    One member's tick (:func:`lead_tick`), plan units.

    ``u`` (n,) the filter's command [plan units / plan time]: the velocity of the
    reference q (of the lead point, untracked); ``command`` (n,) what the vehicle is sent,
    u + k (q − p_i) (u untracked); ``reference`` (n,) q after this command's hold,
    q + h u (None untracked: the next tick measures it); ``lq`` (n,) the LQ command;
    ``result`` the filter's (None without a filter).
    """

    u: np.ndarray
    command: np.ndarray
    reference: np.ndarray | None
    lq: np.ndarray
    result: FilterResult | None


def lead_tick(lead: LeadTeam, i: int, gains: MemberCommand, safety: SafetyFilter | None,
              k: int, X: np.ndarray, V: np.ndarray, tube: TubeStep | None,
              reference: np.ndarray | None = None, frame: np.ndarray | None = None,
              frame_next: np.ndarray | None = None) -> LeadTick:
    """
    Return member ``i``'s tick ``k`` in lockstep from every member's X, V (m, n), plan units.

    With P = X + τ V (the lead points) and row i replaced by the member's ``reference``
    q_i (tracked; None: its first tick, q_i = p_i), u_lq = ``gains``.command(k, P) (the
    LQ on the lead points), u = the filter's command (``safety``; the LQ's without),
    ``tube`` the tube shrunk by ρ_i where this command holds containment. Tracked
    (k_i > 0): the vehicle gets u + k_i (q_i − p_i) and q_i moves on to q_i + h u.

    **In the tube frame** (``frame`` f_k (n,), the step's frame velocity, and
    ``frame_next`` f_k+1; numerics/safety/tube_frame.py): the points are P = X + τ (V − f_k)
    (the lead points relative to the frame), the filter is solved for ũ = u − f_k (the
    LQ's u_lq − f_k, the tube's samples moved by −s f_k: :func:`tube_frame.shifted`),
    ũ is scaled towards 0 into the velocity ball about V_i − f_k − k_i (q_i − p_i) and
    into |f_k + ũ| ≤ top_i (eq 12), u = f_k + ũ, and the vehicle is sent
    u + k_i (q_i − p_i) + τ_i (f_k+1 − f_k)/h (the frame's acceleration fed forward).
    ``frame`` None: the above with f = 0, bit for bit the tick without a frame.

    Parameters
    ----------
    lead : LeadTeam
        The team's lead-point constants (τ, k, β, top, hold h, ...).
    i : int
        The member.
    gains : MemberCommand
        The member's LQ rows: ``command(k, P.ravel())`` gives ū_i (n,).
    safety : SafetyFilter or None
        Member i's filter (None: the LQ command unfiltered).
    k : int
        The control step.
    X, V : ndarray, shape (m, n)
        Every member's position [plan units] and velocity [plan units per unit plan time]
        at the tick.
    tube : TubeStep or None
        The tube shrunk by ρ_i on step k (None: no containment rows).
    reference : ndarray, shape (n,), or None
        q_i, the tracked member's reference [plan units] (None: its first tick, q_i = p_i).
    frame, frame_next : ndarray, shape (n,), or None
        f_k and f_k+1, the tube frame's velocities [plan units per unit plan time] (None:
        no frame; ``frame_next`` None: f_k+1 = f_k).

    Returns
    -------
    LeadTick
        ``u``, ``command``, ``lq`` (n,) [plan units per unit plan time], ``reference``
        q_i + h u (n,) [plan units] (None untracked) and the filter's ``result``.

    """
    f = None if frame is None or not np.any(frame) and (
        frame_next is None or not np.any(frame_next)) else np.asarray(frame, dtype=float)
    P = lead.lead_points(X, V if f is None else np.asarray(V, dtype=float) - f)
    gain = 0.0 if lead.gain is None else float(lead.gain[i])
    own = P[i].copy() if reference is None else np.asarray(reference, dtype=float)
    if gain:
        measured = P[i].copy()
        P[i] = own
    lq = gains.command(k, P.ravel())
    if f is None:
        result = None if safety is None else lead.command(safety, P, lq, tube)
        u = lq if result is None else result.u
    else:
        result = (None if safety is None else
                  lead.command(safety, P, lq - f, shifted(tube, f, lead.hold)))
        u = lq - f if result is None else result.u          # ũ, relative to the frame
    top = math.inf if f is None or lead.top is None else float(lead.top[i])
    if not gain:
        if f is not None:
            u = f + (into_ball(u, -f, top) if math.isfinite(top) else u)
        return LeadTick(u=u, command=u, reference=None, lq=lq, result=result)
    pull = gain * (own - measured)
    centre = np.asarray(V[i], dtype=float) - pull
    if f is not None:
        centre = centre - f
    if lead.ball is not None and math.isfinite(float(lead.ball[i])):
        u = into_ball(u, centre, float(lead.ball[i]))
    if f is None:
        command: np.ndarray = u + pull
    else:
        if math.isfinite(top):
            u = into_ball(u, -f, top)                       # eq 12: |f + ũ| ≤ top
        u = f + u
        ahead = f if frame_next is None else np.asarray(frame_next, dtype=float)
        command = u + pull + float(lead.tau[i]) * (ahead - f) / lead.hold
    return LeadTick(u=u, command=command, reference=own + lead.hold * u, lq=lq, result=result)
