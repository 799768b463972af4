"""
Per-member tracking bounds of vehicles that lag, wait and drift (docs/safety.md §6).

A member's vehicle (the ``vehicle`` block, SI units) is taken as

    v' = (u − v)/τ,   x' = v + w,   |w| ≤ w_max,   |v'| ≤ a_max,

commands replaced every control period h (the hold H = h), applied ℓ after they were
published (``command_latency``), computed from poses up to a old (``pose_latency``).
Everything here is in plan units (lengths / length_scale, times / time_scale; the
conversions are numerics/core/wire.py's). The bounds, with the paragraphs of docs/safety.md §6
(which restates the team's safety notes on lagging vehicles and asynchronous switching)
they come from:

* **Lead point** ("Lead point", eq T). p = x + τv moves as p' = v + w + τ(u − v)/τ = u + w: for
  w = 0 exactly the x' = u the filter assumes. |v| stays ≤ r when |u| ≤ r (v is a
  convex combination of its start and the commands), so the tracking error
  |x − p| = τ|v| ≤ τ r. A disturbance that enters the velocity loop instead,
  v' = (u + w − v)/τ, gives the same p' = u + w and |v| ≤ r + w_max; the bound
  **lag = τ (r + w_max)** covers both (or ``max_tracking_error`` when measured).
* **Acceleration.** |v'| = |u − v|/τ ≤ 2r/τ. The vehicle behaves as the declared lag
  only if that is within a_max, so the filter's speed limit is
  **r = min(max_speed, a_max τ / 2)** (absent a_max: max_speed, whose 2r/τ it implies).
* **Span** (assumptions V3, V4). A command computed at c from poses measured at c − a takes
  effect at c + ℓ and is held until c + ℓ + H: the uncertain span of every position
  the filter holds is **s = a + ℓ + H**.
* **Drift.** The filter predicts p by the commands alone; with |w| ≤ w_max the true p
  drifts from that prediction by at most **drift = w_max · s** over the span.
* **Hold.** What the others must allow for this member's lead point over the span:
  **hold = (r + w_max) · s**; the bound δ_ij = r_i(a_i + H_i + ℓ_i) + r_j(a_j + H_j + ℓ_j)
  is hold_i + hold_j at w = 0. (The filter uses a tighter split of it: a member knows
  its own commands in flight, docs/safety.md §6.)

``rho = lag + drift`` is what the filter adds to the pair distance and shrinks the tube
by (Γ_ij = γ + ρ_i + ρ_j), and ``bound = rho + hold`` the room a member can need in all
(what ``plan`` prints and the team-fit check allows).

**Tracked vehicles** (``reference_gain`` k > 0: the quadrotors of ``flight.backend:
mujoco``, numerics/safety/quadrotor_vehicle.py). The member keeps a reference q, q' = u
exactly, and sends the vehicle u + k (q − p); the filter holds q. Then ``lag`` is the
declared bound of |x − q| (``max_tracking_error``), **stray** E the bound of |p − q|
(how far the lead point the others measure is from the reference the filter holds:
added to their δ_ij), the disturbance is inside both (the rows get w = 0: q has none),
the speed limit is the smaller of max_speed and the vehicle's, and every command is
scaled towards 0 into the **velocity ball** |u + k (q − p) − v| ≤ β, within which the
vehicle does not saturate (numerics/safety/quadrotor_vehicle.py derives all of them).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import TYPE_CHECKING

import numpy as np

from team_control.numerics.core.wire import from_metres, from_speed, to_metres
from team_control.numerics.tube.ellipsoid import Tube
from team_control.scenario import Scenario, Vehicle

if TYPE_CHECKING:
    from team_control.numerics.safety.filter import TubeSteps


@dataclass(frozen=True)
class MemberBound:
    """
    One member's vehicle in plan units and the bounds it implies (module docstring).

    ``tau`` [plan time] the lag τ; ``speed`` [plan units / plan time] the filter's speed
    limit r; ``disturbance`` w_max [plan units / plan time]; ``pose_age`` a,
    ``latency`` ℓ and ``hold_time`` H [plan time]; ``lag`` [plan units] the bound of
    |x − q| (q = p untracked); ``measured`` whether ``lag`` is the declared
    ``max_tracking_error``; ``stray`` E [plan units] the bound of |p − q|, ``gain``
    k [1/plan time] and ``ball`` β [plan units / plan time] of a tracked vehicle
    (0, 0, inf: untracked, q = p); ``frame`` A [plan units / plan time²] the tube frame's
    acceleration its bounds hold for (0: no frame, ``speed`` is absolute; > 0: ``speed``
    bounds the command relative to the frame, numerics/safety/tube_frame.py) and ``top``
    [plan units / plan time] the absolute |u| then (eq 12).
    """

    tau: float
    speed: float
    disturbance: float
    pose_age: float
    latency: float
    hold_time: float
    lag: float
    measured: bool = False
    stray: float = 0.0
    gain: float = 0.0
    ball: float = math.inf
    frame: float = 0.0
    top: float = math.inf

    @property
    def span(self) -> float:
        """Return a + ℓ + H [plan time]: from a pose's measurement to the command's end."""
        return self.pose_age + self.latency + self.hold_time

    @property
    def drift(self) -> float:
        """Return w_max·(a + ℓ + H) [plan units]: how far p drifts from its prediction."""
        return self.disturbance * self.span

    @property
    def hold(self) -> float:
        """Return (r + w_max)·(a + ℓ + H) [plan units]: how far p moves unseen by the others."""
        return (self.speed + self.disturbance) * self.span

    @property
    def rho(self) -> float:
        """Return lag + drift [plan units]: the pair distance's and the tube's allowance."""
        return self.lag + self.drift

    @property
    def bound(self) -> float:
        """Return rho + hold [plan units]: all the room the member can need."""
        return self.rho + self.hold


def member_bound(vehicle: Vehicle, max_speed: float, h: float, length_scale: float,
                 time_scale: float) -> MemberBound:
    """
    Return a member's bounds in plan units from its vehicle (SI) and speed limit.

    ``max_speed`` [plan units per unit plan time] is its P_i radius (eq 12), ``h`` the
    control period [plan time]: the hold H.

    Parameters
    ----------
    vehicle : Vehicle
        The member's ``vehicle`` block [SI: s, m, m/s, m/s²; ``reference_gain`` 1/s].
    max_speed : float
        Its speed limit r [plan units per unit plan time].
    h : float
        The control period, the hold H [plan time].
    length_scale : float
        Metres per plan unit [m].
    time_scale : float
        Seconds per unit plan time [s].

    Returns
    -------
    MemberBound
        τ, r (≤ ``max_speed``; ≤ a_max τ/2 untracked), w_max, a, ℓ, H, lag and, tracked,
        E, k, β, A and top, all in plan units / plan time.

    """
    tau = vehicle.velocity_time_constant / time_scale
    speed = float(max_speed)
    if vehicle.tracked:
        # a tracked vehicle (module docstring): its bounds are measured, w is inside them
        assert vehicle.max_tracking_error is not None
        limit = float(from_speed(np.array(vehicle.speed_limit), length_scale, time_scale))
        top = min(speed, float(from_speed(np.array(vehicle.top_speed), length_scale,
                                          time_scale)))
        frame = (float(from_speed(np.array(vehicle.frame_acceleration), length_scale,
                                  time_scale)) * time_scale)
        return MemberBound(tau=tau, speed=min(speed, limit), disturbance=0.0,
                           pose_age=vehicle.pose_latency / time_scale,
                           latency=vehicle.command_latency / time_scale, hold_time=float(h),
                           lag=float(from_metres(np.array(vehicle.max_tracking_error),
                                                 length_scale)),
                           measured=True,
                           stray=float(from_metres(np.array(vehicle.lead_stray), length_scale)),
                           gain=vehicle.reference_gain * time_scale,
                           ball=float(from_speed(np.array(vehicle.velocity_ball), length_scale,
                                                 time_scale)),
                           frame=frame, top=top if frame > 0.0 else math.inf)
    if vehicle.max_acceleration is not None and tau > 0.0:
        # a_max [m/s²] in plan units per unit plan time²: (T²/L)·a_max
        a_max = np.array(vehicle.max_acceleration)
        accel = float(from_speed(a_max, length_scale, time_scale)) * time_scale
        speed = min(speed, 0.5 * accel * tau)
    disturbance = float(from_speed(np.array(vehicle.max_disturbance), length_scale, time_scale))
    if vehicle.max_tracking_error is not None:
        lag = float(from_metres(np.array(vehicle.max_tracking_error), length_scale))
        measured = True
    else:
        lag = tau * (speed + disturbance) if tau > 0.0 else 0.0
        measured = False
    return MemberBound(tau=tau, speed=speed, disturbance=disturbance,
                       pose_age=vehicle.pose_latency / time_scale,
                       latency=vehicle.command_latency / time_scale, hold_time=float(h),
                       lag=lag, measured=measured)


def team_bounds(scenario: Scenario) -> tuple[MemberBound, ...]:
    """
    Return every member's bounds (plan units) of a scenario's vehicles.

    Parameters
    ----------
    scenario : Scenario
        Its ``vehicles``, ``max_speeds`` [plan units per unit plan time], control period
        ``horizon.dt`` [plan time] and ``flight`` length and time scales [m, s].

    Returns
    -------
    tuple of MemberBound, length m
        :func:`member_bound` of each member, in the scenario's member order.

    """
    flight = scenario.flight
    return tuple(member_bound(vehicle, float(r), scenario.horizon.dt, flight.length_scale,
                              flight.time_scale)
                 for vehicle, r in zip(scenario.vehicles, scenario.max_speeds))


def bound_lines(scenario: Scenario) -> list[str]:
    """
    Describe every member's bound in plan units and metres (what ``plan`` prints).

    Parameters
    ----------
    scenario : Scenario
        The scenario (its vehicles, ``flight`` scales and backend, ``safety``).

    Returns
    -------
    list of str
        A header line, the quadrotor derivation (``flight.backend: mujoco``,
        :func:`~team_control.numerics.safety.quadrotor_vehicle.derivation_lines`), then one
        line per member: bound, lag, drift, hold, ρ [plan units, and m] and speed limit
        [plan units per unit plan time]. Empty for kinematic vehicles.

    """
    if scenario.kinematic_vehicles:
        return []
    L = scenario.flight.length_scale
    point = ("each member's reference q (q' = u, its quadrotor chases it; the others see "
             'its lead point p = x + tau v)' if scenario.flight.backend == 'mujoco'
             else 'lead points p = x + tau v')
    what = (f'the filter keeps {point} gamma + rho_i + rho_j apart, inside the tube shrunk '
            'by rho_i' if scenario.safety.enabled else
            'no safety filter: the bounds are not enforced')
    lines = [f"vehicles (v' = (u - v)/tau, x' = v + w; docs/safety.md §6): {what}; "
             'bound = rho + hold (what pose age, latency and hold can add):']
    if scenario.flight.backend == 'mujoco':
        from team_control.numerics.safety.quadrotor_vehicle import derivation_lines

        lines += derivation_lines(scenario)
    for name, b in zip(scenario.names, team_bounds(scenario)):
        source = 'measured' if b.measured else 'tau (r + w)'
        bound_m = float(to_metres(np.array(b.bound), L))
        rho_m = float(to_metres(np.array(b.rho), L))
        stray = (f', lead point within {b.stray:.4g} '
                 f'({float(to_metres(np.array(b.stray), L)):.3g} m) of it' if b.gain else '')
        lines.append(
            f'  {name}: bound {b.bound:.4g} ({bound_m:.3g} m) = lag {b.lag:.4g} ({source}) + '
            f'drift {b.drift:.4g} + hold {b.hold:.4g}; rho {b.rho:.4g} ({rho_m:.3g} m)'
            f'{stray}, speed limit {b.speed:.4g}')
    return lines


def speeds(bounds: tuple[MemberBound, ...]) -> np.ndarray:
    """
    Return the filter's speed limits r_i (m,) of the members' bounds.

    Parameters
    ----------
    bounds : tuple of MemberBound, length m
        The members' bounds.

    Returns
    -------
    ndarray, shape (m,)
        r_i = ``bounds[i].speed`` [plan units per unit plan time].

    """
    return np.array([b.speed for b in bounds], dtype=float)


class ShrunkTube:
    """
    A tube shrunk by ρ: Q(t) scaled by s(t)², s = 1 − ρ/√λ_min(Q(t)).

    The scaled ellipsoid sE lies at least (1 − s)·√λ_min = ρ inside E everywhere, so a
    lead point in sE puts the true position (within ρ of it) in E. The rates of the
    wrapper are finite differences (numerics/safety/fit.py, ``tube_rates``). ``evaluate``
    raises ValueError where ρ is not below the smallest semi-axis.
    """

    def __init__(self, tube: Tube, rho: float) -> None:
        """Shrink ``tube`` by ``rho`` ≥ 0 [plan units]."""
        self.tube = tube
        self.rho = float(rho)
        self.dimension = tube.dimension
        self.t0 = tube.t0
        self.theta = tube.theta
        self.breakpoints = tube.breakpoints

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre q(t) (T, n) and the shrunk shape s(t)² Q(t) (T, n, n)."""
        q, Q = self.tube.evaluate(t)
        scale = shrink_factors(Q, self.rho)
        return q, Q * (scale * scale)[:, None, None]

    def controls(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return v(t), V(t) of the inner tube (not the shrunk one's: use finite differences)."""
        return self.tube.controls(t)


def shrink_factors(Q: np.ndarray, rho: float) -> np.ndarray:
    """
    Return s = 1 − ρ/√λ_min(Q) for shapes Q (..., n, n); ValueError if some s ≤ 0.

    Parameters
    ----------
    Q : ndarray, shape (..., n, n)
        Symmetric positive definite tube shapes [plan units²].
    rho : float
        ρ, the shrink [plan units].

    Returns
    -------
    ndarray, shape (...)
        s per shape (dimensionless), all > 0.

    Raises
    ------
    ValueError
        ρ is not below the smallest semi-axis √λ_min of some Q (s ≤ 0).

    """
    smallest = np.sqrt(np.linalg.eigvalsh(Q)[..., 0])
    scale: np.ndarray = 1.0 - float(rho) / smallest
    if not np.all(scale > 0.0):
        raise ValueError(f'a vehicle bound of {rho:.4g} is not below the smallest semi-axis '
                         f'{float(smallest.min()):.4g} of the tube')
    return scale


def shrink_steps(samples: TubeSteps, Q_mid: np.ndarray, Q_end: np.ndarray, Q_knot: np.ndarray,
                 rho: float) -> TubeSteps:
    """
    Return ``samples`` of the tube shrunk by ``rho``: each W over its sample's shrink factor.

    ``Q_mid``, ``Q_end`` (steps, n, n) and ``Q_knot`` (K, n, n) the shapes the samples were
    made of (s = 1 − ρ/√λ_min(Q), numerics/safety/vehicle_bound.py). The one shrink of the offline
    loops and the controllers (which have the shapes from /team/tube).

    Parameters
    ----------
    samples : TubeSteps
        The tube's filter samples on every step.
    Q_mid, Q_end : ndarray, shape (steps, n, n)
        The shapes at each step's midpoint and end [plan units²].
    Q_knot : ndarray, shape (K, n, n)
        The shapes at the knots inside steps [plan units²] (K may be 0).
    rho : float
        ρ [plan units]; ≤ 0: no shrink.

    Returns
    -------
    TubeSteps
        The samples with every whitening W divided by its sample's s (``samples`` itself
        when ρ ≤ 0).

    Raises
    ------
    ValueError
        ρ is not below the smallest semi-axis at some sample (:func:`shrink_factors`).

    """
    if rho <= 0.0:
        return samples
    return samples.scaled(shrink_factors(np.stack([Q_mid, Q_end], axis=1), rho),
                          shrink_factors(Q_knot, rho) if len(Q_knot) else np.zeros(0))
