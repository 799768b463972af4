"""
Scenario files (docs/interface.md §2): the typed model of one mission.

A scenario is read once by :func:`team_control.scenario_loader.load_scenario`, which
validates every field; everything downstream works on these frozen dataclasses.
All quantities are in plan units (the paper's units); ``Flight`` holds the scales that
turn them into seconds and metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

METHODS = ('exact', 'euler')
"""Ways to compute the team gains: ``exact`` is the sampled-data optimum over
piecewise-constant controls; ``euler`` is the paper's explicit Euler (typos fixed)."""
PLANNER_PATHS = ('auto', 'dense', 'per_axis', 'modal', 'per_axis_modal', 'uniform')
"""``planner_path``: ``auto`` (default) picks the cheapest exact path; the others force one
(numerics/structured.py; a forced path the structure does not allow is refused by ``plan``)."""
SAFETY_FILTERS = ('barrier', 'none')
"""``safety.filter``: ``barrier`` holds eqs 12–14 in every controller (docs/safety.md);
``none`` is the paper's soft problem, where (13) and (14) are only measured."""
DEADLOCK_RULES = ('right_hand', 'none')
"""``safety.deadlock``: how the filter breaks symmetric jams (never weakens separation)."""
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
class Member:
    """One team member: its ROS name, start x_i(t0), terminal target m_i and weight β_i."""

    name: str
    start: np.ndarray
    target: np.ndarray
    beta: float
    max_speed: float | None = None
    """This member's P_i radius (|u_i| ≤ max_speed), overriding ``safety.max_speed``."""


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
    deadlock: str = 'right_hand'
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
            return float(self.radius) ** 2 * np.eye(len(self.center))
        return np.asarray(self.shape, dtype=float)

    def center_at(self, t: np.ndarray, t0: float) -> np.ndarray:
        """Centre at plan times ``t`` (shape (T, n)): center + velocity·(t − t0)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return self.center[None, :] + (t - t0)[:, None] * self.velocity[None, :]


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
    See :mod:`team_control.numerics.tube_constrained`.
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


@dataclass(frozen=True)
class Flight:
    """How plan units map to a flight: τ = time_scale·(t − t0), pose = length_scale·x."""

    time_scale: float = 10.0
    length_scale: float = 10.0
    altitude: float = 50.0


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
    cheapest exact path the team's structure allows (numerics/structured.py)."""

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
