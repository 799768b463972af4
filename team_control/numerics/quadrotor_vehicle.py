"""
The vehicle of ``flight.backend: mujoco``, derived from ``flight.quadrotor`` (docs/safety.md §6).

A quadrotor is not the first-order lag v' = (u − v)/τ of the ``vehicle`` block. Its
acceleration is its tilt, which cannot jump (the attitude and rate loops and the rotors
take ~0.1 s): after a command step Δu its lead point p = x + τ v moves at p' = u − Δu
at first (p' = v + τ v', and v' has not changed yet). And the tilt is limited: a
velocity step larger than ~1.6 m/s saturates it, and then the lead point falls behind
for good (a reversal at 3 m/s: 1.6 m). Filtering p as measured at every tick, the
shipped filter (which switches commands by up to 2 r in one step near its barriers)
lets lead points come closer than its rows allow, and the team jams (swarm3d:
containment 31). What this module derives instead, per member (SI units; plan units in
numerics/vehicle_bound.py):

* **τ** = 1 / (velocity_gain + drag / mass) [s]: the velocity loop with its drag
  feed-forward, v' = (K_v + c/m)(u − v) while the tilt is free and follows at once.
* **a** [m/s²] (:func:`tilt_acceleration`): the acceleration the tilt limit always
  allows: g·tan(max_tilt) horizontally in 2-D (altitude held), and in 3-D the radius of
  the ball about hover inside the feasible set, min(g·sin(max_tilt), 3g/4, 4 max_thrust
  / mass − g) (a descent leaves less thrust to tilt with).
* **The reference tracker.** Each member keeps a reference q, q' = u exactly (its own
  integral of its commands from q(t0) = x(t0)), and sends the vehicle
  v_cmd = u + k (q − p), k = :data:`REFERENCE_GAIN`: the vehicle chases q (the planning
  point of FaSTrack, Herbert et al. 2017) and the filter holds q, which moves exactly as
  it assumes; the others see the member's lead point p.
* **The velocity ball** β [m/s]: v_cmd within β of the vehicle's velocity asks the
  velocity loop for at most K_v β + (c/m)|v_cmd| ≤ a, within the tilt:
  β = (a − (c/m) r_c) / K_v, r_c = r + k E the largest |v_cmd|. Every command is
  scaled towards 0 into |u − c| ≤ β, c = v − k (q − p) (numerics/lead_team.py): the
  rows still hold (they are convex and hold at 0 and at u), and the vehicle never
  saturates, so it stays the linear system below.
* **The speed limit** r = min(max_speed, r*): r* the largest speed at which u = 0 is
  always inside the ball, g_c r + g_cw w ≤ β (so the filter's fallback u = 0 is always a
  command the vehicle follows unsaturated: q stops, the vehicle brakes onto it).
* **E and ρ from the linear gains** (:func:`linear_gains`): the closed loop of tracker
  and quadrotor is linear while the tilt is free, so for any commands |u| ≤ r and winds
  |w| ≤ w_max (``max_disturbance``, air velocity [m/s]),

      |p − q| ≤ E = M (e_u r + e_w w),   |x − q| ≤ ρ = M (g_u r + g_w w),
      |v − k (q − p)| ≤ M (g_c r + g_cw w),

  where e_u, g_u, g_c (e_w, g_w, g_cw) are the ℓ1 norms of the responses of p − q,
  x − q and v + k (p − q) to a unit command (wind) pulse one control period long — the
  worst-case gain of a linear system for piecewise-constant inputs on the control grid
  — sampled at every physics step, measured on the MuJoCo model itself with a 1 mm/s
  pulse, and M = :data:`MARGIN` for what is not linear (the tilt reaches 0.6 rad).
  In 3-D the horizontal and vertical responses are combined step by step (the larger
  of the two, a bound of the block-diagonal response).

For the default quadrotor at 10 ms periods in 2-D and still air: τ = 0.2326 s,
a = 6.711 m/s², r* = 1.432 m/s, β = 1.546 m/s, E = 0.266 m, ρ = 0.366 m
(test/test_mujoco_vehicle.py holds random commands and winds within these to E and ρ on
MuJoCo, and the shipped flights too).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import math
from typing import TYPE_CHECKING

import numpy as np

from team_control.errors import ScenarioError
from team_control.numerics.quadrotor_model import GRAVITY
from team_control.scenario import Flight, Quadrotor, Vehicle

if TYPE_CHECKING:
    from team_control.scenario import Scenario

REFERENCE_GAIN = 1.0
"""k [1/s] of the reference tracker v_cmd = u + k (q − p): slow beside the lead point's
own lag (~0.1 s), so the tracking loop is damped and adds little to |v_cmd|; fast enough
that a steady wind leaves only (its push on p)/k of stray."""
MARGIN = 1.1
"""M: the linear gains' bounds are taken 10 % larger for the tilt's nonlinearity."""
PULSE = 1e-3
"""[m/s] the command (and wind) pulse of :func:`linear_gains`: small, so the loop is linear."""
SETTLE = 10.0
"""[s] how long :func:`linear_gains` follows each response (e^{−k·10} of the tracker's tail)."""


def velocity_time_constant(vehicle: Quadrotor) -> float:
    """Return τ = 1 / (velocity_gain + drag / mass) [s] (module docstring)."""
    return 1.0 / (vehicle.velocity_gain + vehicle.drag / vehicle.mass)


def tilt_acceleration(vehicle: Quadrotor, dimension: int) -> float:
    """
    Return a [m/s²]: the acceleration demand the inner loop always meets (module docstring).

    2-D: g tan(max_tilt) horizontally at hover thrust. 3-D: the largest ball about hover
    inside {|a_xy| ≤ (g + a_z) tan(max_tilt), g + a_z ≥ g/4, g + |a| ≤ 4 max_thrust / mass}.
    """
    if dimension == 2:
        return GRAVITY * math.tan(vehicle.max_tilt)
    return min(GRAVITY * math.sin(vehicle.max_tilt), 0.75 * GRAVITY,
               4.0 * vehicle.max_thrust / vehicle.mass - GRAVITY)


@dataclass(frozen=True)
class LinearGains:
    """
    ℓ1 gains of the tracked quadrotor's linear closed loop (module docstring).

    Per unit command speed [m per m/s] ``stray`` e_u (p − q), ``error`` g_u (x − q), and
    [m/s per m/s] ``centre`` g_c (v + k (p − q)); ``wind_stray`` e_w, ``wind_error`` g_w
    [m per m/s of wind] and ``wind_centre`` g_cw [m/s per m/s].
    """

    stray: float
    error: float
    centre: float
    wind_stray: float
    wind_error: float
    wind_centre: float


@lru_cache(maxsize=32)
def linear_gains(vehicle: Quadrotor, period: float, dimension: int, tau: float,
                 gain: float = REFERENCE_GAIN) -> LinearGains:
    """
    Measure the ℓ1 gains on the MuJoCo model: unit pulses of command and wind (SI).

    One model holds a member per pulse (command along x, wind along x; in 3-D also along
    z), each tracking its reference q with gain ``gain`` [1/s] from hover; ``period`` h
    [s] the control period, ``tau`` the lead point's τ [s]. Each response r(t) (per unit
    pulse) is sampled at every physics step; the gain is max over the phase j within a
    period of Σ_k |r(j + k S)| (S physics steps per period).
    """
    from team_control.numerics.mujoco_team import MujocoTeam

    n = int(dimension)
    axes = [0, 0] if n == 2 else [0, 0, 2, 2]
    winds = [False, True] * (len(axes) // 2)
    m = len(axes)
    air = np.zeros((m, n))
    flight = Flight(time_scale=1.0, length_scale=1.0, altitude=50.0, backend='mujoco',
                    quadrotor=vehicle)
    team = MujocoTeam(np.zeros((m, n)), flight=flight, wind=lambda positions, t: air)
    team.record = True
    q = np.zeros((m, n))
    responses: dict[str, list[np.ndarray]] = {'stray': [], 'error': [], 'centre': []}
    for k in range(int(math.ceil(SETTLE / period))):
        u = np.zeros((m, n))
        air[:] = 0.0
        if k == 0:
            for i, (axis, wind) in enumerate(zip(axes, winds)):
                (air if wind else u)[i, axis] = PULSE
        p = team.positions + tau * team.velocities
        team.substeps.clear()
        team.step(u + gain * (q - p), period)
        for j, (xs, vs) in enumerate(team.substeps, start=1):
            qs = q + (j * period / len(team.substeps)) * u
            stray = xs + tau * vs - qs
            responses['stray'].append(np.linalg.norm(stray, axis=1) / PULSE)
            responses['error'].append(np.linalg.norm(xs - qs, axis=1) / PULSE)
            responses['centre'].append(np.linalg.norm(vs + gain * stray, axis=1) / PULSE)
        q = q + period * u
    S = len(team.substeps)
    out = {}
    for name, rows in responses.items():
        r = np.array(rows)                                   # (T, m)
        for wind in (False, True):
            own = [i for i in range(m) if winds[i] == wind]
            worst = r[:, own].max(axis=1)                    # the larger axis, step by step
            out[('wind_' if wind else '') + name] = max(float(worst[j::S].sum())
                                                        for j in range(S))
    return LinearGains(**out)


@dataclass(frozen=True)
class QuadrotorLimits:
    """
    A member's derived numbers (SI; module docstring).

    ``tau`` [s]; ``acceleration`` a [m/s²]; ``braking`` r* [m/s]; ``speed`` r [m/s];
    ``ball`` β [m/s]; ``stray`` E and ``error`` ρ [m]; ``wind`` w [m/s]; ``gains``.
    """

    tau: float
    acceleration: float
    braking: float
    speed: float
    ball: float
    stray: float
    error: float
    wind: float
    gains: LinearGains


def limits(vehicle: Quadrotor, max_speed: float, period: float, dimension: int,
           wind: float = 0.0, tau: float | None = None, acceleration: float | None = None
           ) -> QuadrotorLimits:
    """
    Return a member's derived numbers (module docstring) for ``max_speed`` [m/s] (inf: none).

    ``period`` [s] the control period, ``wind`` w [m/s], ``tau`` [s] and ``acceleration``
    [m/s²] override the derived τ and a. ValueError if no speed leaves u = 0 in the ball.
    """
    tau = velocity_time_constant(vehicle) if tau is None else float(tau)
    a = tilt_acceleration(vehicle, dimension) if acceleration is None else float(acceleration)
    g = linear_gains(vehicle, float(period), int(dimension), tau)
    k, kv, cm, M, w = REFERENCE_GAIN, vehicle.velocity_gain, vehicle.drag / vehicle.mass, \
        MARGIN, float(wind)
    # M (g_c r + g_cw w) <= (a - cm (r + k M (e_u r + e_w w))) / kv, solved for r
    braking = ((a - cm * k * M * g.wind_stray * w) / kv - M * g.wind_centre * w) / (
        M * g.centre + cm * (1.0 + k * M * g.stray) / kv)
    if not braking > 0.0:
        raise ValueError(f'a wind of {w:g} m/s leaves this quadrotor no speed it can brake from '
                         f'within its tilt (acceleration {a:.4g} m/s^2)')
    speed = min(float(max_speed), braking)
    stray = M * (g.stray * speed + g.wind_stray * w)
    ball = (a - cm * (speed + k * stray)) / kv
    return QuadrotorLimits(tau=tau, acceleration=a, braking=braking, speed=speed, ball=ball,
                           stray=stray, error=M * (g.error * speed + g.wind_error * w),
                           wind=w, gains=g)


def derived_vehicle(vehicle: Quadrotor, given: Vehicle, keys: tuple[str, ...], max_speed: float,
                    period: float, dimension: int, where: str = 'vehicle') -> Vehicle:
    """
    Return a member's vehicle derived from ``vehicle`` (module docstring; SI).

    ``given`` is the member's merged ``vehicle`` block and ``keys`` the keys it gave: each
    replaces the derived value (``max_disturbance`` is the wind the bounds are for;
    ``max_tracking_error`` replaces ρ). ``max_speed`` [m/s] is the member's P_i radius
    (inf: none), ``period`` the control period [s]; ``where`` names the member's block.
    """
    tau = given.velocity_time_constant if 'velocity_time_constant' in keys else None
    accel = (given.max_acceleration if 'max_acceleration' in keys
             and given.max_acceleration is not None else None)
    try:
        found = limits(vehicle, max_speed, period, dimension, given.max_disturbance, tau, accel)
    except ValueError as error:
        raise ScenarioError(f'{where}.max_disturbance', str(error)) from error
    error_m = (given.max_tracking_error if 'max_tracking_error' in keys
               and given.max_tracking_error is not None else found.error)
    return Vehicle(velocity_time_constant=found.tau, max_acceleration=found.acceleration,
                   command_latency=given.command_latency, pose_latency=given.pose_latency,
                   max_disturbance=found.wind, max_tracking_error=error_m,
                   lead_stray=found.stray, reference_gain=REFERENCE_GAIN,
                   velocity_ball=found.ball, speed_limit=found.speed)


def derived_vehicles(scenario: Scenario) -> tuple[Vehicle, ...]:
    """Return every member's vehicle of a ``flight.backend: mujoco`` scenario (derived)."""
    flight = scenario.flight
    speed = flight.length_scale / flight.time_scale
    period = flight.time_scale * scenario.horizon.dt
    return tuple(derived_vehicle(flight.quadrotor, member.vehicle or Vehicle(),
                                 member.vehicle_keys, float(r) * speed, period,
                                 scenario.dimension, f'members[{i}].vehicle'
                                 if member.vehicle_keys else 'vehicle')
                 for i, (member, r) in enumerate(zip(scenario.members, scenario.max_speeds)))


def derivation_lines(scenario: Scenario) -> list[str]:
    """Describe each distinct derived vehicle (what ``plan`` prints)."""
    flight = scenario.flight
    period = flight.time_scale * scenario.horizon.dt
    scale = flight.length_scale / flight.time_scale
    lines, seen = [], set()
    for i, (member, derived) in enumerate(zip(scenario.members, scenario.vehicles)):
        given = float(scenario.max_speeds[i]) * scale
        key = (derived.velocity_time_constant, derived.max_acceleration, given,
               derived.max_disturbance)
        if key in seen:
            continue
        seen.add(key)
        found = limits(flight.quadrotor, given, period, scenario.dimension,
                       derived.max_disturbance, derived.velocity_time_constant,
                       derived.max_acceleration)
        g = found.gains
        lines.append(
            f'  quadrotor of flight.quadrotor ({member.name}'
            f'{" and the members like it" if scenario.m > 1 else ""}): tau = 1/(velocity_gain '
            f'+ drag/mass) = {found.tau:.4g} s, tilt-limited acceleration '
            f'{found.acceleration:.4g} m/s^2, reference tracker k = {REFERENCE_GAIN:g}/s; '
            f'linear gains per m/s of command (wind) |p - q| {g.stray:.4g} ({g.wind_stray:.4g})'
            f' m, |x - q| {g.error:.4g} ({g.wind_error:.4g}) m, x {MARGIN:g}; wind '
            f'{found.wind:g} m/s: speed limit min(max_speed {given:.4g}, braking '
            f'{found.braking:.4g}) = {found.speed:.4g} m/s, velocity ball {found.ball:.4g} m/s, '
            f'|p - q| <= {found.stray:.3g} m, |x - q| <= {found.error:.3g} m')
    return lines
