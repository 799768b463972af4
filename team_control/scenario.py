"""
Scenario files (docs/interface.md §2): the typed model of one mission.

A scenario is read once by :func:`team_control.scenario_loader.load_scenario`, which
validates every field; everything downstream works on these frozen dataclasses.
All quantities are in plan units (the paper's units); ``Flight`` holds the scales that
turn them into seconds and metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np

METHODS = ('exact', 'euler')
"""Ways to compute the team gains: ``exact`` is the sampled-data optimum over
piecewise-constant controls; ``euler`` is the paper's explicit Euler (typos fixed)."""
PLANNER_PATHS = ('auto', 'dense', 'per_axis', 'modal', 'per_axis_modal', 'uniform')
"""``planner_path``: ``auto`` (default) picks the cheapest exact path; the others force one
(numerics/lq/structured.py; a forced path the structure does not allow is refused by ``plan``)."""
SAFETY_FILTERS = ('barrier', 'none')
"""``safety.filter``: ``barrier`` holds eqs 12–14 in every controller (docs/safety.md);
``none`` is the paper's soft problem, where (13) and (14) are only measured."""
DEADLOCK_RULES = ('on_time', 'roundabout', 'catch_up', 'right_hand', 'none')
"""``safety.deadlock``: how the filter breaks symmetric jams, by its objective only (never
weakens separation): ``on_time`` (the default: the roundabout, and for a member that the
filter has held behind its LQ shadow an aim that reaches its target by θ,
numerics/safety/catch_up.py), ``roundabout`` (the right-hand aim, and a circulation when
neighbours block the member, numerics/safety/deadlock.py), ``catch_up`` (the roundabout, and from
t_0 on a blend towards the aim that reaches the target by θ, whatever the delay),
``right_hand``, ``none``."""
OBSTACLE_KINDS = ('sphere', 'ellipsoid')
"""``obstacles[i].kind``: a ball (a disc in 2-D) of ``radius``, or an ellipsoid of ``shape``."""
VOLUME_MEASURES = ('frobenius', 'trace')
"""``ellipsoid.volume_measure`` of mode constrained: [Q, Q] in eqs 6–7, or tr Q (paper Case 4)."""
TERMINAL_MODES = ('hard', 'soft')
"""``ellipsoid.terminal`` of mode constrained: M_σ (eq 15) as a constraint, or only the cost's
D terms (as in mode optimal; M_σ is then reported)."""


@dataclass(frozen=True)
class Horizon:
    """Plan time interval [t0, θ] cut into ``steps`` equal control steps."""

    t0: float
    theta: float
    steps: int

    @property
    def dt(self) -> float:
        """Control step in plan time: (θ − t0) / steps."""
        return (self.theta - self.t0) / self.steps

    @property
    def grid(self) -> np.ndarray:
        """Return the steps + 1 grid times t_k = t0 + k·dt (t_steps = θ exactly)."""
        t = self.t0 + self.dt * np.arange(self.steps + 1)
        t[-1] = self.theta
        return t


@dataclass(frozen=True)
class Vehicle:
    """
    The ``vehicle`` block (docs/interface.md §2.1): how a real vehicle follows a command.

    SI units, as a vehicle's data sheet or ``team-control identify`` gives them; the
    model is v' = (u − v)/τ, x' = v + w (docs/safety.md §6). Every field defaults to the
    kinematic vehicle x' = u (all zeros, ``max_acceleration`` and ``max_tracking_error``
    None): then the filter is the one of docs/safety.md §1–§3, bit for bit.
    """

    velocity_time_constant: float = 0.0
    """τ [s; per axis, world frame]: the velocity loop v' = (u − v)/τ (0: follows at once)."""
    max_acceleration: float | None = None
    """[m/s²; world frame, the norm of v']: what it can brake and accelerate with (None:
    what τ and max_speed imply, 2·max_speed/τ)."""
    command_latency: float = 0.0
    """ℓ [s; at most]: from a controller publishing a command to the vehicle applying it."""
    pose_latency: float = 0.0
    """a [s; at most]: from a pose being measured to the controllers receiving it."""
    max_disturbance: float = 0.0
    """w_max [m/s; world frame, the norm]: at most, what moves the vehicle beside its
    command (x' = v + w, unknown wind)."""
    max_tracking_error: float | None = None
    """[m; world frame, |x − q|, q the member's reference (q = p without a tracker)]: a
    measured bound used instead of the derived τ·(r + w_max) (None: derived)."""
    lead_stray: float = 0.0
    """E [m; world frame, |p − q|]: how far the lead point strays from the reference q
    (q' = u) the vehicle is made to chase (``reference_gain`` > 0). Derived only
    (``flight.backend: mujoco``, numerics/safety/quadrotor_vehicle.py); not a key of the block."""
    reference_gain: float = 0.0
    """k [1/s]: the reference tracker v_cmd = u + k (q − p) (docs/safety.md §6; 0: none,
    the vehicle is sent u and q is its measured lead point). Derived only."""
    velocity_ball: float = math.inf
    """β [m/s; world, |v_cmd − v|]: the largest velocity step the vehicle follows without
    saturating; every command is scaled towards 0 to keep within it. Derived only."""
    speed_limit: float = math.inf
    """[m/s; world]: the filter's speed limit the vehicle's bounds hold for (the smaller of
    it and the member's max_speed is used). Derived only."""
    frame_acceleration: float = 0.0
    """A [m/s²; world]: the largest acceleration of the tube frame (numerics/safety/tube_frame.py)
    the bounds hold for; > 0: the filter bounds the command relative to the frame,
    ``speed_limit`` is that relative limit and ``top_speed`` the absolute one (0: no
    frame). Derived only."""
    top_speed: float = math.inf
    """[m/s; world]: the absolute speed |u| the bounds hold for with a frame (eq 12: the
    smaller of it and the member's max_speed). Derived only."""

    @property
    def kinematic(self) -> bool:
        """Return True for x' = u with exact, synchronous commands (every field zero/None)."""
        return (self.velocity_time_constant == 0.0 and self.max_acceleration is None
                and self.command_latency == 0.0 and self.pose_latency == 0.0
                and self.max_disturbance == 0.0 and self.max_tracking_error is None
                and self.lead_stray == 0.0 and self.reference_gain == 0.0
                and self.velocity_ball == math.inf and self.speed_limit == math.inf
                and self.frame_acceleration == 0.0 and self.top_speed == math.inf)

    @property
    def tracked(self) -> bool:
        """Return True when the vehicle chases a reference q (``reference_gain`` > 0)."""
        return self.reference_gain > 0.0


VEHICLE_KEYS = ('velocity_time_constant', 'max_acceleration', 'command_latency', 'pose_latency',
                'max_disturbance', 'max_tracking_error')
"""The keys of a ``vehicle`` block, in the order of docs/interface.md §2.1."""


@dataclass(frozen=True)
class Member:
    """One team member: its ROS name, start x_i(t0), terminal target m_i and weight β_i."""

    name: str
    start: np.ndarray
    target: np.ndarray
    beta: float
    max_speed: float | None = None
    """This member's P_i radius (|u_i| ≤ max_speed), overriding ``safety.max_speed``."""
    vehicle: Vehicle | None = None
    """This member's vehicle: the top-level ``vehicle`` block with ``members[i].vehicle``
    laid over it key by key (None: the kinematic vehicle, no block anywhere)."""
    vehicle_keys: tuple[str, ...] = ()
    """The keys of ``vehicle`` the file gave (top level or the member's own): with
    ``flight.backend: mujoco`` each replaces its value derived from ``flight.quadrotor``."""


@dataclass(frozen=True)
class Safety:
    """
    The ``safety`` block (docs/interface.md §2.1): how each controller holds eqs 12–14.

    ``max_speed`` is the radius of P_i (eq 12), plan units per unit plan time; ``rate``
    is α ∈ (0, 1], the share of a pair's separation margin one step may spend
    (docs/safety.md §2); ``deadlock`` the symmetry-breaking rule of the filter's
    objective. ``declared`` is False when the file had no ``safety`` block (then the
    filter is ``none`` and ``plan`` warns that nothing is guaranteed).
    """

    filter: str = 'none'  # noqa: A003 - the field name is fixed by docs/interface.md §2.1
    max_speed: float = float('inf')
    rate: float = 1.0
    deadlock: str = 'on_time'
    declared: bool = False

    @property
    def enabled(self) -> bool:
        """Return True when the controllers filter their commands (``filter: barrier``)."""
        return self.filter == 'barrier'


@dataclass(frozen=True)
class Knot:
    """A waypoint of the tube: centre q and shape Q (symmetric positive definite) at time t."""

    t: float
    center: np.ndarray
    shape: np.ndarray


@dataclass(frozen=True)
class TargetSet:
    """The target set M_σ of paper eq 15: |q − m_f|² + [Q − M, Q − M] ≤ σ²."""

    center: np.ndarray
    shape: np.ndarray
    sigma: float


@dataclass(frozen=True)
class Bounds:
    """
    The tube bounds of paper eqs 5–7; ``None`` where the file gives none.

    ⟨v, v⟩ ≤ μ², [V, V] ≤ υ², λ₋² ≤ [Q, Q] ≤ λ₊².
    """

    mu: float | None = None
    upsilon: float | None = None
    lambda_minus: float | None = None
    lambda_plus: float | None = None


@dataclass(frozen=True)
class TubeWeights:
    """Weights of the ellipsoid cost Ψ (paper eq 16); D matrices are n × n."""

    alpha1: float
    alpha2: float
    beta1: float
    beta2: float
    D_center: np.ndarray
    D_shape: np.ndarray


@dataclass(frozen=True)
class WaypointTubeSpec:
    """``mode: waypoints``: q and Q linear in t between knots (knots cover [t0, θ])."""

    knots: tuple[Knot, ...]
    target: TargetSet | None = None
    bounds: Bounds = field(default_factory=Bounds)
    mode: str = 'waypoints'


@dataclass(frozen=True)
class OptimalTubeSpec:
    """
    ``mode: optimal``: the Kurzhanski–Mesyats LQ of paper eqs 2–7, 15, 16.

    q' = A q + C v, Q' = T Q + Q Tᵀ + B V Bᵀ from q(t0) = center, Q(t0) = shape,
    steered towards ``target`` by minimising Ψ with ``weights``.
    """

    center: np.ndarray
    shape: np.ndarray
    target: TargetSet
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    T: np.ndarray
    weights: TubeWeights
    bounds: Bounds = field(default_factory=Bounds)
    mode: str = 'optimal'


@dataclass(frozen=True)
class Obstacle:
    """
    One obstacle of the paper's Case 2 (top-level ``obstacles``), in plan units.

    ``center`` is its centre at t = t0; it moves at the constant ``velocity`` (zero for a
    static one), so its centre at t is center + velocity·(t − t0). A ``sphere`` (a disc
    in 2-D) has ``radius``; an ``ellipsoid`` is {x : (x − c)ᵀ shape⁻¹ (x − c) ≤ 1}. The
    tube keeps at least ``clearance`` from it (mode constrained enforces it, the other
    modes report it).
    """

    name: str
    kind: str
    center: np.ndarray
    velocity: np.ndarray
    clearance: float = 0.0
    radius: float | None = None
    shape: np.ndarray | None = None

    @property
    def matrix(self) -> np.ndarray:
        """Return the obstacle's shape matrix: radius²·I for a sphere, ``shape`` otherwise."""
        if self.kind == 'sphere':
            assert self.radius is not None  # the loader sets it for every sphere
            return self.radius ** 2 * np.eye(len(self.center))
        return np.asarray(self.shape, dtype=float)

    def center_at(self, t: np.ndarray, t0: float) -> np.ndarray:
        """Centre at plan times ``t`` (shape (T, n)): center + velocity·(t − t0)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        centres: np.ndarray = self.center[None, :] + (t - t0)[:, None] * self.velocity[None, :]
        return centres


@dataclass(frozen=True)
class TeamLimits:
    """
    What mode constrained needs to know of the team to keep it a team motion (eqs 12–14).

    Set from ``safety`` and ``members`` when ``safety.filter`` is ``barrier``: the
    tube's boundary must move within ``max_speed`` (the slowest member's P_i radius,
    inf when unbounded) and ``members`` at mutual distance ``gamma`` must fit in it.
    """

    max_speed: float
    members: int
    gamma: float


@dataclass(frozen=True)
class ConstrainedTubeSpec:
    """
    ``mode: constrained``: the cost Ψ of mode optimal (eq 16) under hard constraints.

    The fields shared with :class:`OptimalTubeSpec` mean the same; ``bounds`` (eqs 5–7)
    are constraints, on [Q, Q] or, with ``volume_measure`` ``trace``, on tr Q (Case 4,
    which also replaces [Q, Q] by tr Q in Ψ's β terms); Q(t) ⪰ ``min_eig``·I;
    ``terminal`` ``hard`` puts E(θ) in M_σ (eq 15). ``intervals`` is the number of
    transcription intervals on [t0, θ] (their nodes lie on the flight grid).
    ``obstacles`` (a copy of the scenario's) are kept at their clearance; ``team``
    (None without a barrier filter) adds the team-fit constraints.
    See :mod:`team_control.numerics.tube.constrained`.
    """

    center: np.ndarray
    shape: np.ndarray
    target: TargetSet
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    T: np.ndarray
    weights: TubeWeights
    bounds: Bounds = field(default_factory=Bounds)
    intervals: int = 100
    volume_measure: str = 'frobenius'
    min_eig: float = 1e-3
    terminal: str = 'hard'
    obstacles: tuple[Obstacle, ...] = ()
    team: TeamLimits | None = None
    mode: str = 'constrained'


TubeSpec = WaypointTubeSpec | OptimalTubeSpec | ConstrainedTubeSpec


FLIGHT_BACKENDS = ('kinematic', 'mujoco')
"""``flight.backend``: ``kinematic`` (x_i' = u_i, exact) or ``mujoco`` (each member a
quadrotor rigid body with an inner velocity loop, numerics/world/mujoco_team.py)."""


@dataclass(frozen=True)
class Quadrotor:
    """
    The ``mujoco`` backend's vehicle and inner loop (``flight.quadrotor``; docs/mujoco.md).

    An X2-like 1 kg quadrotor in X configuration. Units and frames: mass [kg]; arm [m;
    body: centre to each rotor]; inertia [kg m²; body principal axes x, y, z];
    max_thrust [N per rotor; along body z]; yaw_moment [N·m of rotor torque per N of
    thrust; about body z]; motor_time_constant [s; first-order lag of each rotor's
    thrust]; drag [N per m/s; world: F = −drag·(v − v_air)]; timestep [s; the largest
    physics step, ≤ 0.002]; velocity_gain, attitude_gain, rate_gain, altitude_gain [1/s]
    (the cascade velocity → attitude → body rate; altitude hold in 2-D); max_tilt [rad;
    the largest angle between body z and up the velocity loop may ask for].
    """

    mass: float = 1.0
    arm: float = 0.18
    inertia: tuple[float, float, float] = (0.010, 0.010, 0.018)
    max_thrust: float = 6.0
    yaw_moment: float = 0.016
    motor_time_constant: float = 0.02
    drag: float = 0.3
    timestep: float = 0.002
    velocity_gain: float = 4.0
    attitude_gain: float = 12.0
    rate_gain: float = 30.0
    altitude_gain: float = 2.0
    max_tilt: float = 0.6


@dataclass(frozen=True)
class Flight:
    """
    How plan units map to a flight: τ = time_scale·(t − t0), pose = length_scale·x.

    ``backend`` (FLIGHT_BACKENDS) is what the simulator and ``simulate`` step; ``quadrotor``
    the vehicle of the ``mujoco`` backend.
    """

    time_scale: float = 10.0
    length_scale: float = 10.0
    altitude: float = 50.0
    backend: str = 'kinematic'
    quadrotor: Quadrotor = field(default_factory=Quadrotor)

    def backend_options(self, t0: float = 0.0) -> dict[str, object]:
        """
        Return the keyword options the backend needs beyond starts, dynamics, wind and t0.

        For :func:`team_control.numerics.world.team_model.team_model` (which passes ``t0`` to
        every backend itself, so ``t0`` is not repeated here): none for ``kinematic``;
        ``mujoco`` takes this flight section.
        """
        del t0
        return {} if self.backend == 'kinematic' else {'flight': self}


@dataclass(frozen=True)
class Dynamics:
    """
    The ``dynamics`` block: every member follows x_i' = A x_i + B u_i + w0(t) (paper Case 3).

    ``A`` and ``B`` are n × n (defaults 0 and I); ``w0`` is the drift the controllers know
    (Case 1's mean wind), plan units per unit plan time: piecewise linear in t through the
    knots (``w0_times`` strictly increasing, ``w0_values`` one row per knot) and constant
    before the first and after the last knot; a constant w0 is one knot. The team LQ, the
    exact sampled-data recursion and the kinematic backend all use this model
    (numerics/world/dynamics.py; docs/math.md §6).
    """

    A: np.ndarray
    B: np.ndarray
    w0_times: np.ndarray
    w0_values: np.ndarray

    @property
    def trivial(self) -> bool:
        """Return True for x_i' = u_i (A = 0, B = I, w0 = 0): today's exact integrator path."""
        n = self.A.shape[0]
        return bool(not np.any(self.A) and np.array_equal(self.B, np.eye(n))
                    and not np.any(self.w0_values))

    def w0(self, t: np.ndarray) -> np.ndarray:
        """Return the known drift at plan times ``t`` (T,): shape (T, n)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([np.interp(t, self.w0_times, column) for column in self.w0_values.T],
                        axis=-1)

    def lines(self) -> list[str]:
        """Describe the model for the summary ``plan`` prints."""
        def matrix(M: np.ndarray) -> str:
            return '[' + '; '.join(' '.join(f'{v:g}' for v in row) for row in M) + ']'

        if len(self.w0_times) == 1:
            drift = 'w0 = [' + ' '.join(f'{v:g}' for v in self.w0_values[0]) + '] (constant)'
        else:
            drift = (f'w0(t) piecewise linear through {len(self.w0_times)} knots on '
                     f'[{self.w0_times[0]:g}, {self.w0_times[-1]:g}]')
        return [f"dynamics (Case 3): x_i' = A x_i + B u_i + w0(t), A = {matrix(self.A)}, "
                f'B = {matrix(self.B)}, {drift}']


@dataclass(frozen=True)
class Gusts:
    """
    ``wind.gusts``: a seeded gust per member and axis the controllers do not know.

    Each component is an Ornstein–Uhlenbeck process with stationary standard deviation
    ``intensity`` [plan units per unit plan time] and correlation time
    ``correlation_time`` [plan time], sampled exactly on a lattice of spacing
    ``resolution`` [plan time] anchored at t0 and held between lattice points
    (numerics/world/wind.py); ``seed`` fixes it.
    """

    intensity: float
    correlation_time: float
    seed: int
    resolution: float


@dataclass(frozen=True)
class WindSpec:
    """
    The ``wind`` block (paper Case 1): disturbances the controllers do NOT know.

    ``gusts`` (or None) and ``field``, an entry point ``package.module:function`` of
    w(x, t) -> R^n (or None). The simulator adds both to x_i' (numerics/world/wind.py).
    """

    gusts: Gusts | None = None
    field: str | None = None

    def lines(self) -> list[str]:
        """Describe the wind in one line (what ``plan`` prints)."""
        parts = []
        if self.gusts is not None:
            g = self.gusts
            parts.append(f'gusts OU std {g.intensity:g}, correlation time {g.correlation_time:g}, '
                         f'lattice {g.resolution:g}, seed {g.seed}')
        if self.field is not None:
            parts.append(f'field {self.field}')
        return [f"wind (unknown to the controllers; the simulator adds it to x_i'): "
                f"{'; '.join(parts) or 'none'}"]


@dataclass(frozen=True)
class Scenario:
    """
    One mission (docs/interface.md §2), validated.

    ``kappa`` is the full m × m symmetric matrix κ with zero diagonal, whatever form
    the file used.
    """

    name: str
    dimension: int
    horizon: Horizon
    omega: float
    min_separation: float
    members: tuple[Member, ...]
    kappa: np.ndarray
    ellipsoid: TubeSpec
    flight: Flight = field(default_factory=Flight)
    method: str = 'exact'
    safety: Safety = field(default_factory=Safety)
    source: Path | None = None
    obstacles: tuple[Obstacle, ...] = ()
    """The paper's Case 2 obstacles (top-level ``obstacles``); empty when none."""
    planner_path: str = 'auto'
    """``planner_path`` (PLANNER_PATHS): force a planner path (testing); ``auto`` takes the
    cheapest exact path the team's structure allows (numerics/lq/structured.py)."""
    dynamics: Dynamics | None = None
    """The member dynamics (``dynamics``); None: x_i' = u_i (no block)."""
    wind: WindSpec | None = None
    """The unknown wind (``wind``); None: no wind."""
    vehicle: Vehicle | None = None
    """The top-level ``vehicle`` block as given (None: none); each member's own, with its
    override, is ``members[i].vehicle`` (see :attr:`vehicles`)."""

    @property
    def vehicles(self) -> tuple[Vehicle, ...]:
        """
        Return every member's vehicle (the kinematic ``Vehicle()`` where none is given).

        With ``flight.backend: mujoco`` every member's vehicle is derived from
        ``flight.quadrotor``, the keys a block gives replacing the derived values
        (numerics/safety/quadrotor_vehicle.py; a characterisation flight of the quadrotor, cached).
        """
        if self.flight.backend == 'mujoco':
            from team_control.numerics.safety.quadrotor_vehicle import derived_vehicles

            return derived_vehicles(self)
        return tuple(member.vehicle or Vehicle() for member in self.members)

    @property
    def kinematic_vehicles(self) -> bool:
        """Return True when every member's vehicle is kinematic (x' = u, no latency)."""
        if self.flight.backend == 'mujoco':
            return False            # quadrotors: derived, never x' = u
        return all(vehicle.kinematic for vehicle in self.vehicles)

    @property
    def lead_points(self) -> bool:
        """
        Return True when the filter flies lead points (docs/safety.md §6).

        A vehicle that is not kinematic, or a mujoco team with the filter (its vehicle is
        derived from ``flight.quadrotor``): the flight then carries each member's velocity
        (/<member>/velocity) and metrics.json the tracking error against its bound.
        """
        mujoco = self.flight.backend == 'mujoco' and self.safety.enabled
        return mujoco or not self.kinematic_vehicles

    @property
    def m(self) -> int:
        """Return the number of members."""
        return len(self.members)

    @property
    def names(self) -> tuple[str, ...]:
        """Member names in index order."""
        return tuple(member.name for member in self.members)

    @property
    def starts(self) -> np.ndarray:
        """Return the initial positions, shape (m, n)."""
        return np.array([member.start for member in self.members], dtype=float)

    @property
    def targets(self) -> np.ndarray:
        """Terminal targets m_i, shape (m, n)."""
        return np.array([member.target for member in self.members], dtype=float)

    @property
    def betas(self) -> np.ndarray:
        """Containment weights β_i, shape (m,)."""
        return np.array([member.beta for member in self.members], dtype=float)

    @property
    def max_speeds(self) -> np.ndarray:
        """Radius of each member's P_i, shape (m,): its own max_speed or safety.max_speed."""
        return np.array([self.safety.max_speed if member.max_speed is None else member.max_speed
                         for member in self.members], dtype=float)

    def index(self, name: str) -> int:
        """Index i of the member called ``name`` (ValueError if unknown)."""
        return self.names.index(name)

    @property
    def kappa_uniform(self) -> float | None:
        """Return the one κ of every pair when κ is uniform (either form), else None."""
        return uniform_kappa_value(self.kappa)


def uniform_kappa_matrix(m: int, value: float) -> np.ndarray:
    """
    Return the m × m uniform κ (``value`` off the diagonal, 0 on it) in O(m) memory.

    A read-only Toeplitz view of one buffer of 2m − 1 numbers (entry (i, j) is
    buffer[m − 1 + j − i]): a true ndarray with the matrix's values, so every consumer
    works unchanged, while the planner's uniform path reads only ``value`` and m
    (:func:`uniform_kappa_value`); what needs the matrix itself materialises it.
    """
    buffer = np.full(max(2 * m - 1, 1), float(value))
    buffer[m - 1] = 0.0
    step = buffer.itemsize
    view: np.ndarray = np.lib.stride_tricks.as_strided(
        buffer[m - 1:], shape=(m, m), strides=(-step, step), writeable=False)
    return view


def uniform_kappa_value(kappa: np.ndarray, dense: bool = True) -> float | None:
    """
    Return κ when every off-diagonal entry of ``kappa`` is one number κ and the diagonal is 0.

    O(m) for the view of :func:`uniform_kappa_matrix` (its first row and column are its
    whole buffer); for any other matrix an O(m²) check, or None at once when ``dense`` is
    False. None for fewer than two members.
    """
    m = kappa.shape[0] if kappa.ndim == 2 else 0
    if m < 2 or kappa.shape != (m, m):
        return None
    value = float(kappa[0, 1])
    if kappa.strides == (-kappa.itemsize, kappa.itemsize):
        ok = (kappa[0, 0] == 0 and bool(np.all(kappa[0, 1:] == value))
              and bool(np.all(kappa[1:, 0] == value)))
        return value if ok else None
    if not dense:
        return None
    differ = int(np.count_nonzero(kappa != value))
    ok = differ == (m if value != 0 else 0) and not np.any(np.diagonal(kappa))
    return value if ok else None
