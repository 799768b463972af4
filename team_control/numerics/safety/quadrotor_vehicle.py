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
numerics/safety/vehicle_bound.py):

* **τ** = 1 / (velocity_gain + drag / mass) [s]: the velocity loop with its drag
  feed-forward, v' = (K_v + c/m)(u − v) while the tilt is free and follows at once.
* **a** [m/s²] (:func:`tilt_acceleration`): the acceleration demand the tilt limit always
  meets: g·tan(max_tilt) horizontally in 2-D (altitude held), and in 3-D the radius of
  the ball about hover inside the feasible set, min(g·sin(max_tilt), 3g/4,
  4 max_thrust / mass − g) (a descent leaves less thrust to tilt with).
* **The tube frame** (numerics/safety/tube_frame.py; a team that starts inside its tube, what
  ships): commands u = f + ũ relative to the tube's smoothed motion f, whose
  acceleration is at most A = a/16 (:data:`FRAME_SHARE`); |u| ≤ top = min(max_speed,
  a m/(4c)) absolute (eq 12), the velocity ball β = (a − (c/m) top − K_v τ A)/K_v and the
  relative speed limit r = min(max_speed, 0.9 β) (:data:`SPEED_SHARE`); the fallback
  ũ = 0 moves with the frame, and the tracker feeds the frame's acceleration forward, τ ḟ.
* **Without a frame** (a member starts outside the tube): the speed limit r =
  min(max_speed, r*), r* = a τ: braking from r (the filter's fallback u = 0, and any stop)
  asks the velocity loop for K_v r ≤ a: within the tilt. That r* (1.288 m/s in 3-D) is
  this modelling choice, every stop one command step, not the vehicle's physics.
* **The reference tracker.** Each member keeps a reference q, q' = u exactly (its own
  integral of its commands from q(t0) = x(t0)), and sends the vehicle
  v_cmd = u + k (q − p), k = 1/τ (:func:`reference_gain`): the vehicle chases q (the planning
  point of FaSTrack, Herbert et al. 2017) and the filter holds q, which moves exactly as
  it assumes; the others see the member's lead point p.
* **The velocity ball** β = (a − (c/m) r) / K_v [m/s]: every command is scaled towards 0
  into |u − c| ≤ β, c = v − k (q − p) (numerics/safety/lead_team.py ``into_ball``), so that
  |v_cmd − v| ≤ β asks for at most K_v β + (c/m) r = a. Scaling towards 0 keeps the
  filter's rows and speed limit (convex, holding at 0 and at u). (At r = r*, β = r.)
* **E and ρ by characterisation** (:func:`characterise`): the tracked quadrotor flies,
  on MuJoCo, the commands a filter can send within r — starts, stops, turns, reversals
  after several dwells, ±r flipped every 1 … 32 control periods, ±r reversed after
  random dwells (mean 0.01 … 0.5 s), seeded random sequences switching at 0.02 … 0.7
  per period, and random sequences that also reverse — in still air and, with a
  declared wind w (``max_disturbance``, air velocity [m/s]), in a steady wind against
  and in random winds within w; every tick is the member's (ball, tracker) and
  |p − q|, |x − q| are taken at every physics step. E = M max |p − q| (``lead_stray``)
  and ρ = M max |x − q| (``max_tracking_error``), M = :data:`MARGIN`. With the tracker
  as fast as the velocity loop, ρ is close to τ r, the lead point's own offset at
  cruise (|x − p| = τ|v|); what is left above it is the chattering: the attitude cannot
  follow a tilt demand reversed every few periods (its rotors saturate in torque), the
  more so in 3-D, where climbing and descending take the collective thrust the torques
  need: measured, not derived.

For the default quadrotor at 10 ms periods in 2-D and still air, in the tube frame:
τ = 0.2326 s, a = 6.711 m/s², A = 0.419 m/s², β = 1.355 m/s, r = 1.220 m/s, k = 4.3 /s,
E = 0.32 m, ρ = 0.40 m (τ r = 0.28 m; set by ±r reversed after random dwells); 3-D at
20 ms: r = 0.971 m/s, E = 0.51 m, ρ = 0.43 m. Without the frame (2-D, 10 ms): r = β =
1.561 m/s, E = 0.40 m, ρ = 0.49 m. test/numerics/safety/test_quadrotor_vehicle.py flies
other random commands and winds within these and holds them to E and ρ on MuJoCo, and the shipped
flights too.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import math
from typing import TYPE_CHECKING

import numpy as np

from team_control.numerics.world.quadrotor_model import GRAVITY
from team_control.scenario import Flight, Quadrotor, Vehicle

if TYPE_CHECKING:
    from team_control.scenario import Scenario

MARGIN = 1.25
"""M: E and ρ are the characterisation's largest |p − q| and |x − q| times this."""
DURATION = 8.0
"""[s] how long every characterisation case flies."""
FRAME_SHARE = 0.0625
"""The share of the tilt-limited acceleration a kept for the tube frame's: A = a/16."""
SPEED_SHARE = 0.9
"""With the tube frame, the relative speed limit r is this share of the velocity ball β:
the rest is room for the frame's start (the team starts at rest in a moving frame) and
the tracker's pull; chattering at r = β (3-D, 20 ms) strays 1.44 m, at 0.9 β 0.38 m."""
DRAG_SHARE = 0.25
"""The share of a the drag at the top speed may take when no max_speed bounds |u|."""


def reference_gain(tau: float) -> float:
    """
    Return k = 1/τ [1/s] of the reference tracker v_cmd = u + k (q − p) (module docstring).

    The lead point strays from q only in the transients a command step leaves (the
    attitude's ~0.1 s: p' = u − Δu at first); e = p − q obeys e' = −k e + (those), so a
    slow tracker lets the transients of a chattering filter pile up over 1/k, and E, ρ
    are set by the chattering instead of the lag. As fast as the velocity loop itself,
    they decay within τ. A faster tracker's pull k (q − p) moves the velocity ball's
    centre, and the ball then scales the filter's commands more (docs/safety.md). The
    bounds each gain gave are in bench/README.md ("mujoco_vehicle.py").

    Parameters
    ----------
    tau : float
        The vehicle's velocity time constant τ [s].

    Returns
    -------
    float
        k = 1/τ [1/s].

    """
    return 1.0 / float(tau)


def velocity_time_constant(vehicle: Quadrotor) -> float:
    """
    Return τ = 1 / (velocity_gain + drag / mass) [s] (module docstring).

    Parameters
    ----------
    vehicle : Quadrotor
        ``flight.quadrotor``: ``velocity_gain`` K_v [1/s], ``drag`` c [kg/s], ``mass``
        m [kg].

    Returns
    -------
    float
        τ [s].

    """
    return 1.0 / (vehicle.velocity_gain + vehicle.drag / vehicle.mass)


def tilt_acceleration(vehicle: Quadrotor, dimension: int) -> float:
    """
    Return a [m/s²]: the acceleration demand the inner loop always meets (module docstring).

    2-D: g tan(max_tilt) horizontally at hover thrust. 3-D: the largest ball about hover
    inside {|a_xy| ≤ (g + a_z) tan(max_tilt), g + a_z ≥ g/4, g + |a| ≤ 4 max_thrust / mass}.

    Parameters
    ----------
    vehicle : Quadrotor
        ``flight.quadrotor``: ``max_tilt`` [rad], ``max_thrust`` per rotor [N], ``mass``
        [kg].
    dimension : int
        n, 2 or 3.

    Returns
    -------
    float
        a [m/s²]: g tan(max_tilt) in 2-D, min(g sin(max_tilt), 3g/4, 4 max_thrust / mass
        − g) in 3-D.

    """
    if dimension == 2:
        return GRAVITY * math.tan(vehicle.max_tilt)
    return min(GRAVITY * math.sin(vehicle.max_tilt), 0.75 * GRAVITY,
               4.0 * vehicle.max_thrust / vehicle.mass - GRAVITY)


@dataclass(frozen=True)
class Characterisation:
    """
    What the tracked quadrotor did on :func:`characterise`'s commands (SI).

    ``stray`` max |p − q| [m], ``error`` max |x − q| [m] and ``centre`` max
    |v + k (p − q)| [m/s] over every case and physics step (before :data:`MARGIN`);
    ``worst`` the case that set ``stray``; ``cases`` how many were flown.
    """

    stray: float
    error: float
    centre: float
    worst: str
    cases: int


def _cases(speed: float, dimension: int, wind: float, period: float, steps: int
           ) -> tuple[list[str], np.ndarray, np.ndarray]:
    """
    Return the names, commands (steps, m, n) and winds (steps, m, n) [m/s] of the cases.

    The random commands come from one seeded stream and the winds from another, so a
    wind adds cases and blows on the same commands as still air.
    """
    rng, gusts = np.random.default_rng(0), np.random.default_rng(1)
    n, r, w = dimension, float(speed), float(wind)
    e = np.eye(n)
    names: list[str] = []
    commands: list[np.ndarray] = []
    winds: list[np.ndarray] = []
    t = np.arange(steps) * period

    def add(name: str, u: np.ndarray, blow: np.ndarray | None = None) -> None:
        names.append(name)
        commands.append(u)
        winds.append(np.zeros((steps, n)) if blow is None else blow)

    def held(values: list[tuple[float, np.ndarray]]) -> np.ndarray:
        out = np.zeros((steps, n))
        for since, value in values:
            out[t >= since - 1e-9] = value
        return out

    blows: list[tuple[str, np.ndarray | None]] = [('still air', None)]
    if w > 0.0:
        blows.append(('a steady wind against', np.tile(-w * e[0], (steps, 1))))
    for label, blow in blows:
        add(f'start, {label}', held([(0.0, r * e[0])]), blow)
        add(f'stop, {label}', held([(0.0, r * e[0]), (2.0, 0.0 * e[0])]), blow)
        add(f'turn, {label}', held([(0.0, r * e[0]), (2.0, r * e[1])]), blow)
        for dwell in (0.25, 0.5, 1.0, 2.0):
            add(f'reverse after {dwell:g} s, {label}',
                held([(0.0, r * e[0]), (dwell, -r * e[0])]), blow)
    axes = [('x', e[0])]
    if n == 3:
        axes += [('z', e[2]), ('x + z', (e[0] + e[2]) / math.sqrt(2.0))]
    for label, axis in axes:
        for every in (1, 2, 4, 8, 16, 32):
            sign = np.where((np.arange(steps) // every) % 2 == 0, 1.0, -1.0)
            for air, blow in blows:
                add(f'+-r along {label} flipped every {every} periods, {air}',
                    sign[:, None] * r * axis, blow)
    for j, rate in enumerate(np.geomspace(0.02, 0.7, 24)):
        switch = rng.random(steps) < rate
        switch[0] = True
        d = rng.normal(size=(steps, n))
        d /= np.linalg.norm(d, axis=1)[:, None]
        size = r * (rng.random(steps) < 0.5) if j % 2 else r * rng.random(steps) ** 0.3
        u = np.zeros((steps, n))
        for k in range(steps):
            u[k] = size[k] * d[k] if switch[k] else u[k - 1]
        add(f'random commands switching at {rate:.3g} per period, still air', u)
        if w > 0.0:
            gust = gusts.random(steps) < 0.05
            gust[0] = True
            g = gusts.normal(size=(steps, n))
            g *= (w * gusts.random(steps) ** 0.3 / np.linalg.norm(g, axis=1))[:, None]
            blow = np.zeros((steps, n))
            for k in range(steps):
                blow[k] = g[k] if gust[k] else blow[k - 1]
            add(f'random commands switching at {rate:.3g} per period, random winds', u, blow)
    for mean in np.geomspace(0.01, 0.5, 12):
        # ±r reversed after random dwells (exponential, mean 0.01 … 0.5 s), along a
        # random axis: what a filter's chattering at a barrier does, at no fixed period
        d = rng.normal(size=n)
        d /= np.linalg.norm(d)
        flips = np.cumsum(rng.exponential(mean, steps)) // period
        sign = np.where(np.isin(np.arange(steps), flips.astype(int)), -1.0, 1.0)
        add(f'+-r reversed after random dwells of mean {mean:.3g} s, still air',
            np.cumprod(sign)[:, None] * r * d)
    for rate in np.geomspace(0.02, 1.0, 12):
        # random commands that also reverse: at each switch the last command reversed,
        # r in a random direction or a random speed in one, a third each
        switch = rng.random(steps) < rate
        kind = rng.integers(0, 3, steps)
        d = rng.normal(size=(steps, n))
        d /= np.linalg.norm(d, axis=1)[:, None]
        size = r * rng.random(steps)
        u = np.zeros((steps, n))
        u[0] = r * d[0]
        for k in range(1, steps):
            u[k] = u[k - 1] if not switch[k] else (
                -u[k - 1] if kind[k] == 0 else (r if kind[k] == 1 else size[k]) * d[k])
        add(f'random commands reversing or jumping at {rate:.3g} per period, still air', u)
    return names, np.stack(commands, axis=1), np.stack(winds, axis=1)


def _frames(cases: int, steps: int, period: float, dimension: int, frame: float,
            top: float) -> np.ndarray:
    """
    Return the frame velocities (steps + 1, cases, n) [m/s]: still, then the moving frame.

    The first half of the cases fly in a still frame (f = 0), the second half the same
    commands in the frame f(t) = F sin(A t / F) along x (3-D: x + z), F = ``top``
    (at most 10 m/s), A = ``frame``: it accelerates at up to A, reaches ±F, reverses.
    """
    n = int(dimension)
    out = np.zeros((steps + 1, cases, n))
    if frame <= 0.0:
        return out
    F = min(float(top), 10.0)
    axis = np.zeros(n)
    axis[0] = 1.0
    if n == 3:
        axis = np.array([1.0, 0.0, 1.0]) / math.sqrt(2.0)
    t = np.arange(steps + 1) * period
    out[:, cases // 2:] = (F * np.sin(frame * t / F))[:, None, None] * axis
    return out


@lru_cache(maxsize=32)
def characterise(vehicle: Quadrotor, speed: float, period: float, dimension: int, wind: float,
                 tau: float, ball: float, gain: float, frame: float = 0.0,
                 top: float = math.inf) -> Characterisation:
    """
    Fly the characterisation cases on MuJoCo, as a member flies them; return the largest strays.

    One model holds a quadrotor per case (module docstring: starts, stops, turns,
    reversals after several dwells, ±r flipped every 1 … 32 control periods along x (in
    3-D also z and x + z), 12 of ±r reversed after random dwells along random axes, 24
    seeded random command sequences within ``speed`` r [m/s] switching at 0.02 … 0.7
    per period, in random winds within ``wind`` w [m/s], and 12 that also reverse at
    0.02 … 1 per period; 8 s each). Each tick is the member's: the command scaled into
    the ``ball`` β [m/s] about v − k (q − p) (numerics/safety/lead_team.py ``into_balls``), the
    vehicle sent u + k (q − p), the reference moved on by h u; ``period`` h [s], ``tau``
    τ [s], ``gain`` k [1/s]. |p − q|, |x − q| and |v + k (p − q)| are taken at every physics
    step. Deterministic (seeds 0 and 1; plan units are metres and seconds here).

    With a tube frame (``frame`` A [m/s²] > 0, numerics/safety/tube_frame.py) every case is flown
    twice, in a still frame and in the frame of :func:`_frames`, as ``lead_tick`` flies
    it: the commands are relative (u = f + ũ), the points p = x + τ (v − f), ũ scaled into
    the ball about v − f − k (q − p) and into |f + ũ| ≤ ``top`` [m/s], the frame's
    acceleration fed forward, τ (f_k+1 − f_k)/h.

    Parameters
    ----------
    vehicle : Quadrotor
        ``flight.quadrotor``, flown on MuJoCo.
    speed : float
        r, the speed limit the commands keep to [m/s] (relative to the frame with one).
    period : float
        h, the control period [s].
    dimension : int
        n, 2 or 3.
    wind : float
        w, the largest wind [m/s] (0: still air only).
    tau : float
        τ, the lead point's lag [s].
    ball : float
        β, the velocity ball's radius [m/s].
    gain : float
        k, the reference tracker's gain [1/s].
    frame : float
        A, the tube frame's acceleration [m/s²] (0: no frame, each case flown once).
    top : float
        The absolute speed limit |f + ũ| [m/s] with a frame (inf: none).

    Returns
    -------
    Characterisation
        max |p − q|, max |x − q| [m] and max |v + k (p − q)| [m/s] over every case and
        physics step (before :data:`MARGIN`), the worst case's name and the case count.

    """
    from team_control.numerics.geometry.balls import into_balls
    from team_control.numerics.world.mujoco_team import MujocoTeam

    steps = int(math.ceil(DURATION / period))
    names, commands, winds = _cases(speed, dimension, wind, period, steps)
    if frame > 0.0:
        names = names + [f'{name}, in the moving frame' for name in names]
        commands = np.concatenate([commands, commands], axis=1)
        winds = np.concatenate([winds, winds], axis=1)
    m, n = len(names), int(dimension)
    frames = _frames(m, steps, period, dimension, frame, top)
    air = np.zeros((m, n))
    flight = Flight(time_scale=1.0, length_scale=1.0, altitude=50.0, backend='mujoco',
                    quadrotor=vehicle)
    team = MujocoTeam(np.zeros((m, n)), flight=flight,
                      wind=(lambda positions, t: air) if wind > 0.0 else None)
    team.record = True
    q = np.zeros((m, n))
    stray, error, centre = np.zeros(m), np.zeros(m), np.zeros(m)
    for k in range(steps):
        air[:] = winds[k]
        f, ahead = frames[k], frames[k + 1]
        p = team.positions + tau * (team.velocities - f)
        pull = gain * (q - p)
        u = into_balls(commands[k], team.velocities - f - pull, ball)
        if frame > 0.0 and math.isfinite(top):
            u = into_balls(u, -f, top)
        u = f + u
        team.substeps.clear()
        team.step(u + pull + tau * (ahead - f) / period, period)
        sub = len(team.substeps)
        for j, (xs, vs) in enumerate(team.substeps, start=1):
            fs = f + (j / sub) * (ahead - f)
            off = xs + tau * (vs - fs) - (q + (j * period / sub) * u)
            stray = np.maximum(stray, np.sqrt(np.einsum('mn,mn->m', off, off)))
            back = off - tau * (vs - fs)
            error = np.maximum(error, np.sqrt(np.einsum('mn,mn->m', back, back)))
            c = vs - fs + gain * off
            centre = np.maximum(centre, np.sqrt(np.einsum('mn,mn->m', c, c)))
        q = q + period * u
    return Characterisation(stray=float(stray.max()), error=float(error.max()),
                            centre=float(centre.max()), worst=names[int(np.argmax(stray))],
                            cases=m)


@dataclass(frozen=True)
class QuadrotorLimits:
    """
    A member's derived numbers (SI; module docstring).

    ``tau`` [s]; ``acceleration`` a [m/s²]; ``braking`` r* = a τ [m/s]; ``speed`` r
    [m/s] (relative to the tube frame with one); ``ball`` β [m/s]; ``stray`` E and
    ``error`` ρ [m]; ``wind`` w [m/s]; ``gain`` k [1/s]; ``frame`` A [m/s²] the tube
    frame's acceleration (0: no frame); ``top`` [m/s] the absolute speed limit with a
    frame (inf without); ``found`` the characterisation they come from.
    """

    tau: float
    gain: float
    acceleration: float
    braking: float
    speed: float
    ball: float
    stray: float
    error: float
    wind: float
    found: Characterisation
    frame: float = 0.0
    top: float = math.inf


def limits(vehicle: Quadrotor, max_speed: float, period: float, dimension: int,
           wind: float = 0.0, tau: float | None = None, acceleration: float | None = None,
           frame: bool = True) -> QuadrotorLimits:
    """
    Return a member's derived numbers (module docstring) for ``max_speed`` [m/s] (inf: none).

    ``period`` [s] the control period, ``wind`` w [m/s]; ``tau`` [s] and ``acceleration``
    [m/s²] replace the derived τ and a. ``frame`` True (what ships): the tube frame, A =
    a/16 (:data:`FRAME_SHARE`), the absolute limit top = min(max_speed, a m / (4 c)) (the
    drag there takes a/4),
    β = (a − (c/m) top − K_v τ A)/K_v and the relative speed limit r = min(max_speed,
    0.9 β) (:data:`SPEED_SHARE`);
    False: no frame, r = min(max_speed, a τ), β = (a − (c/m) r)/K_v (a reference that
    may stop at once, braking within the tilt).

    Parameters
    ----------
    vehicle : Quadrotor
        ``flight.quadrotor``.
    max_speed : float
        The member's P_i radius [m/s] (inf: none).
    period : float
        h, the control period [s].
    dimension : int
        n, 2 or 3.
    wind : float
        w, the wind the bounds are for [m/s].
    tau : float or None
        τ [s] replacing :func:`velocity_time_constant` (None: derived).
    acceleration : float or None
        a [m/s²] replacing :func:`tilt_acceleration` (None: derived).
    frame : bool
        Whether the team flies in the tube frame.

    Returns
    -------
    QuadrotorLimits
        τ [s], k [1/s], a [m/s²], r* = aτ, r, β [m/s], E = M max |p − q| and
        ρ = M max |x − q| [m] (:func:`characterise`, M = :data:`MARGIN`), w [m/s],
        A [m/s²] (0 without a frame) and top [m/s] (inf without a frame).

    """
    tau = velocity_time_constant(vehicle) if tau is None else float(tau)
    a = tilt_acceleration(vehicle, dimension) if acceleration is None else float(acceleration)
    braking = a * tau
    gain = reference_gain(tau)
    drag = vehicle.drag / vehicle.mass
    if frame:
        accel = FRAME_SHARE * a
        top = min(float(max_speed), DRAG_SHARE * a / drag if drag > 0.0 else math.inf)
        ball = (a - drag * (top if math.isfinite(top) else 0.0)
                - vehicle.velocity_gain * tau * accel) / vehicle.velocity_gain
        speed = min(float(max_speed), SPEED_SHARE * ball)
    else:
        accel, top = 0.0, math.inf
        speed = min(float(max_speed), braking)
        ball = (a - drag * speed) / vehicle.velocity_gain
    found = characterise(vehicle, speed, float(period), int(dimension), float(wind), tau, ball,
                         gain, accel, top)
    return QuadrotorLimits(tau=tau, gain=gain, acceleration=a, braking=braking, speed=speed,
                           ball=ball, stray=MARGIN * found.stray, error=MARGIN * found.error,
                           wind=float(wind), found=found, frame=accel, top=top)


def derived_vehicle(vehicle: Quadrotor, given: Vehicle, keys: tuple[str, ...], max_speed: float,
                    period: float, dimension: int, frame: bool = True) -> Vehicle:
    """
    Return a member's vehicle derived from ``vehicle`` (module docstring; SI).

    ``given`` is the member's merged ``vehicle`` block and ``keys`` the keys it gave: each
    replaces the derived value (``max_disturbance`` is the wind the bounds are for;
    ``max_tracking_error`` replaces ρ). ``max_speed`` [m/s] is the member's P_i radius
    (inf: none), ``period`` the control period [s]; ``frame`` whether the team flies in
    the tube frame (:func:`limits`).

    Parameters
    ----------
    vehicle : Quadrotor
        ``flight.quadrotor``.
    given : Vehicle
        The member's merged ``vehicle`` block [SI].
    keys : tuple of str
        The keys the scenario gave in it (those values replace the derived ones).
    max_speed : float
        The member's P_i radius [m/s] (inf: none).
    period : float
        The control period [s].
    dimension : int
        n, 2 or 3.
    frame : bool
        Whether the team flies in the tube frame.

    Returns
    -------
    Vehicle
        The derived block [SI]: τ [s], a [m/s²], the given latencies [s], w [m/s], ρ
        (``max_tracking_error``) and E (``lead_stray``) [m], k [1/s], β, r [m/s],
        A [m/s²] and top [m/s].

    """
    tau = given.velocity_time_constant if 'velocity_time_constant' in keys else None
    accel = (given.max_acceleration if 'max_acceleration' in keys
             and given.max_acceleration is not None else None)
    found = limits(vehicle, max_speed, period, dimension, given.max_disturbance, tau, accel,
                   frame)
    error_m = (given.max_tracking_error if 'max_tracking_error' in keys
               and given.max_tracking_error is not None else found.error)
    return Vehicle(velocity_time_constant=found.tau, max_acceleration=found.acceleration,
                   command_latency=given.command_latency, pose_latency=given.pose_latency,
                   max_disturbance=found.wind, max_tracking_error=error_m,
                   lead_stray=found.stray, reference_gain=found.gain,
                   velocity_ball=found.ball, speed_limit=found.speed,
                   frame_acceleration=found.frame, top_speed=found.top)


def starts_inside(scenario: Scenario) -> bool:
    """
    Return True when every member starts in the tube at t0 (its spec's first centre, shape).

    A team flies in the tube frame only then (docs/safety.md §6): a member that starts
    outside (the paper's Figure 2) must cross the tube's motion to enter it, which,
    relative to the frame, costs it the frame's speed; such a team flies without one.

    Parameters
    ----------
    scenario : Scenario
        Its ``starts`` (m, n) [plan units] and the ``ellipsoid`` spec's first knot (or the
        spec itself): ``center`` q (n,) [plan units] and ``shape`` Q (n, n) [plan units²].

    Returns
    -------
    bool
        True when (x_i − q)ᵀ Q⁻¹ (x_i − q) ≤ 1 for every start x_i.

    """
    spec = scenario.ellipsoid
    knots = getattr(spec, 'knots', None)
    first = knots[0] if knots else spec
    q = np.asarray(getattr(first, 'center'), dtype=float)
    Q = np.asarray(getattr(first, 'shape'), dtype=float)
    d = np.asarray(scenario.starts, dtype=float) - q
    return bool(np.all(np.einsum('mn,mn->m', d, np.linalg.solve(Q, d.T).T) <= 1.0))


def derived_vehicles(scenario: Scenario) -> tuple[Vehicle, ...]:
    """
    Return every member's vehicle of a ``flight.backend: mujoco`` scenario (derived).

    Parameters
    ----------
    scenario : Scenario
        Its ``flight`` (quadrotor, length and time scales [m, s]), control period
        ``horizon.dt`` [plan time], members and ``max_speeds`` [plan units per unit plan
        time], converted to SI here.

    Returns
    -------
    tuple of Vehicle, length m
        :func:`derived_vehicle` of each member [SI], with the tube frame when
        :func:`starts_inside`.

    """
    flight = scenario.flight
    speed = flight.length_scale / flight.time_scale
    period = flight.time_scale * scenario.horizon.dt
    frame = starts_inside(scenario)
    return tuple(derived_vehicle(flight.quadrotor, member.vehicle or Vehicle(),
                                 member.vehicle_keys, float(r) * speed, period,
                                 scenario.dimension, frame)
                 for member, r in zip(scenario.members, scenario.max_speeds))


def derivation_lines(scenario: Scenario) -> list[str]:
    """
    Describe each distinct derived vehicle (what ``plan`` prints).

    Parameters
    ----------
    scenario : Scenario
        A ``flight.backend: mujoco`` scenario whose ``vehicles`` are the derived ones.

    Returns
    -------
    list of str
        One line per distinct (τ, a, max_speed, wind): τ [s], a [m/s²], speed limit and
        velocity ball [m/s], k [1/s] and the characterisation's |p − q|, |x − q| [m]
        (after :data:`MARGIN`). :func:`limits` runs again for each (cached).

    """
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
                       derived.max_acceleration, derived.frame_acceleration > 0.0)
        c = found.found
        if found.frame > 0.0:
            speed = (f'in the tube frame (frame acceleration A = a/16 = {found.frame:.4g} '
                     f'm/s^2, |u| <= {found.top:.4g} m/s): velocity ball (a - drag/mass x '
                     f'{found.top:.4g} - velocity_gain tau A)/velocity_gain = '
                     f'{found.ball:.4g} m/s, speed limit relative to the frame '
                     f'min(max_speed {given:.4g}, 0.9 x ball) = {found.speed:.4g} m/s')
        else:
            speed = (f'speed limit min(max_speed {given:.4g}, a tau {found.braking:.4g}) = '
                     f'{found.speed:.4g} m/s, velocity ball {found.ball:.4g} m/s (no tube '
                     'frame: a member starts outside the tube)')
        lines.append(
            f'  quadrotor of flight.quadrotor ({member.name}'
            f'{" and the members like it" if scenario.m > 1 else ""}): tau = 1/(velocity_gain '
            f'+ drag/mass) = {found.tau:.4g} s, tilt-limited acceleration a = '
            f'{found.acceleration:.4g} m/s^2, {speed}, '
            f'reference tracker k = 1/tau = {found.gain:.4g}/s; {c.cases} characterisation '
            f'cases on '
            f'MuJoCo (wind {found.wind:g} m/s) x {MARGIN:g}: |p - q| <= {found.stray:.3g} m, '
            f'|x - q| <= {found.error:.3g} m (largest: {c.worst})')
    return lines
