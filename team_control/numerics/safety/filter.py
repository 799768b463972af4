"""
The decentralised safety filter: each member's command holds the paper's eqs 12–14.

Member i on step k, from the positions X_k it holds and its LQ command ū_i
(docs/interface.md §1), solves (docs/safety.md §1)::

    minimise   |u_i − ū_i|²
    subject to |u_i| ≤ r_i                                         (12)  P_i
               2h d_ijᵀ u_i ≥ −α b_ij / 2    for every j ≠ i,      (13)  its half of each pair
               |W_e (x_i + s_e u_i − q_e)|² ≤ 1,  s_e ∈ {h/2, h}   (14)  containment

with h the held step, d_ij = x_i − x_j, b_ij = |d_ij|² − γ², α = ``safety.rate`` and
W_e = chol(Q_e)⁻¹ the tube's shape at the step's midpoint and end (so the containment
is the tube's own (x − q)ᵀQ⁻¹(x − q) ≤ 1 at the times metrics.json checks).

**Why the pair rows are exact between samples** (docs/safety.md §2): with member j's
mirrored half, Δ = u_i − u_j satisfies 2h dᵀΔ ≥ −α b, and convexity of |·|² gives
|d + sΔ|² − γ² ≥ b + 2s dᵀΔ ≥ (1 − α s/h) b ≥ 0 for every s ∈ [0, h]. u_i = 0
satisfies every half (b ≥ 0), so without containment the problem is always feasible
and a stopped member keeps its half.

**How it is solved.** The linear rows and outer cutting planes of the two convex sets
(the ball of P_i, the containment ellipsoids) go to daqp (a dense active-set QP
solver, primal tolerance PRIMAL_TOL = 1e-12), whose exit flag — and the finiteness of
its answer — is checked on every call. Each round adds the supporting hyperplane of
every set the current solution still violates (at its radial point in the set's own
metric), until the violation is below TOLERANCE (1e-13); an outer approximation that
is infeasible proves the true problem infeasible. A step that does not settle in
MAX_ROUNDS goes to clarabel with the ball and ellipsoids as second-order cones (status
checked), and clarabel's answer (accurate to ~1e-8) is polished by daqp on the
supporting planes at it, which land within rounding of the optimum. A step without aged
or lead-point rows whose first QP does not settle it is solved in closed form when it can
be (:meth:`SafetyFilter._projected`, numerics/geometry/ball_projection.py: the projection onto the
ball and the pair rows, kept when it is also contained). When containment
cannot be held with (12) and (13), it is **relaxed**: the member takes the command
that brings it closest into the tube (min Σ_e |W_e(x_i + s_e u − q_e)|² under (12),
(13)), and the step is counted. A final scaling u ← λu, λ ∈ [0, 1], puts the answer
exactly inside the star-shaped set of (12) and (13) (both contain 0), so QP
tolerances never weaken separation or speed. A QP that fails (any exit flag but
optimal, or infeasible where the problem cannot be) gives the documented fallback
u_i = 0, which keeps (12) and every pair half; it is counted as a failure.

**Deadlock.** With ``deadlock: right_hand`` the objective's target is ū_i turned
towards the member's right, ū_i + η·R ū_i (R: a quarter turn clockwise about the up
axis, z in 3-D), on the steps where ū_i itself is not admissible. With ``roundabout``
(the default) the same, and when that leaves the member blocked by its neighbours (most
of the aim lost, a pair row active) one or two further solves aim along the consistent
circulation of numerics/safety/deadlock.py (docs/safety.md §1.1), and a slide along
a neighbour at γ is not scaled to 0 by rounding. Both change
only which admissible command is chosen, never the constraints; symmetric jams
(antipodal swaps) then resolve as a roundabout. Progress is still not guaranteed.

**Pose age** (realtime, ``margin`` > 0): positions up to ``age`` old can be off by
r_j·age each, so the relative position d̂_ij a member holds is within δ_ij =
(r_i + r_j)·age of the truth. The filter then uses the robust rows of
:meth:`SafetyFilter.robust_rows`, 2h d̂ᵀu − 2hδ|u| ≥ −α max(b_low, 0)/2 with
b_low = max(|d̂| − δ, 0)² − γ²: since dᵀu ≥ d̂ᵀu − δ|u| for the true d, the two halves
again add up to the exact pair constraint, and (13) holds on the whole held step for
the TRUE positions. (A plain inflation γ → γ + δ, discussed in docs/safety.md §2, does
not: test/flight/test_safety_flight.py keeps its two counterexamples.) The rows are
second-order cones containing u = 0: cut like the ball, a cone in clarabel, scaled like
the rest. The guarantee assumes each command is held at most h/α (α = 1: one step).

**Vehicles** (docs/safety.md §6). For vehicles that lag (v' = (u − v)/τ), wait (pose
age, command latency) and switch on their own clocks, :meth:`SafetyFilter.lead_command`
filters the lead point p = x + τv, which moves as p' = u: robust rows
(:meth:`SafetyFilter.lead_rows`) with pair distance Γ_ij = γ + ρ_i + ρ_j and an
uncertainty δ_ij that covers the others' motion since their poses, the latency and the
hold until the next command, so that each member's half holds at every instant of its own
hold, whenever the other switches. Its fallback u = 0 stops the lead point: the braking
the proof assumes. Such a step is first solved ONCE on inner polytopes of the ball, the
robust cones and the containment ellipsoids (numerics/safety/inner_polytope.py, docs/safety.md
§4.1): linear rows whose every solution meets the exact sets, so one daqp QP gives an
admissible command; its answer is checked on the exact sets, and only an infeasible or
rejected inner QP goes to the cutting planes and clarabel above. A member that cannot reach
the tube at all (a triangle-inequality bound) is relaxed without a QP.

**Cost** (bench/safety.py). On arrays of 2–3 entries every numpy call costs about a
µs, so the filter computes every number that reaches the answer (the cuts, the QP data,
the final scaling) with the same numpy expressions as the plain implementation, or, for
the pair rows of teams up to FLOAT_PAIRS_MAX, with the same IEEE operations on Python
floats (bit for bit the same rows); the yes/no questions (is ū_i admissible, which set
does a QP answer still violate, must it be scaled) are decided on Python floats with a
guard far above their rounding, and a question within the guard of its threshold by the
numpy expression itself, so every decision is the one numpy would take. Far pairs are
dropped by a distance bound before the exact row test; daqp gets its lower bounds
(−1e30, its own default) from a cache, which halves its per-call overhead. The same
holds for the vehicle-aware filter: its lead-point rows are built on floats (with their
own distance bound, :meth:`SafetyFilter._lead_cutoff`), the robust rows' yes/no
questions (admissible, violated, must be scaled) are decided on floats, and their cuts
computed in numpy row by row. An answer the cutting planes checked is not checked for
containment again; results and each step's tube floats are built directly
(:func:`_result`, :meth:`TubeSteps.step`). The containment and ball cuts, |u|² and the
scaled answer's row test are computed on floats too, with numpy's matrix–vector product
W (x + s u − q) the one numpy call left in a cut: 2–3-entry dot products and transposed
products are left-to-right sums in numpy's BLAS here, so these floats are numpy's bits
(test/numerics/safety/test_filter_fast_paths.py holds them to 1e-12 of numpy's on any
BLAS). With
``SafetyFilter.project = False`` every command, flag and solve count is bit for bit what
the plain numpy implementation gives; the closed-form projection changes the commands of
the steps it settles by the cutting planes' tolerance (bench/README.md "safety.py").
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
import time
from typing import Sequence, TYPE_CHECKING

import daqp
import numpy as np

from team_control.numerics.geometry.ball_projection import MAX_ROWS, project
from team_control.numerics.safety.catch_up import catch_ups, CatchUp
from team_control.numerics.safety.deadlock import circulation_aims, frozen, off_contacts
from team_control.numerics.safety.filter_log import FilterLog, FilterResult
from team_control.numerics.safety.inner_polytope import canonical_rows, reflection as _reflection
from team_control.numerics.tube.ellipsoid import knot_rows

if TYPE_CHECKING:
    from team_control.numerics.safety.planned import Planned
    from team_control.numerics.tube.ellipsoid import Tube
    from team_control.scenario import Scenario

RIGHT_HAND_GAIN = 0.5
"""η of the right-hand rule: the sideways share added to ū_i when it is not admissible."""
TOLERANCE = 1e-13
"""Cutting planes stop once each convex set is violated by less than this (relative)."""
CONTAINMENT_LEVEL = 1.0 - 1e-7
"""The containment bound the filter enforces: (x − q)ᵀQ⁻¹(x − q) ≤ 1 − 1e-7 (room for
the solvers' tolerances, so the flown level stays ≤ 1)."""
SEPARATION_ROOM = 1e-9
"""The filter keeps pairs γ (1 + 1e-9) apart: room for rounding, so flown distances stay ≥ γ."""
LEAD_ROOM = 1e-7
"""The lead-point rows (§6) keep pairs Γ (1 + 1e-7) apart: room for rows with b < 0 (a
declared disturbance), which the final scaling cannot restore and which therefore only
hold to 1e-7 of their terms (:meth:`SafetyFilter._robust_scale`)."""
SPEED_ROOM = 1e-12
"""The final scaling aims at |u| ≤ r (1 − 1e-12): rounding never takes a command past r."""
PRIMAL_TOL = 1e-12
"""daqp's primal feasibility tolerance (its default 1e-6 lets the cutting planes stall
~1e-6 outside the ball, and send the step to the slower conic solver)."""
INNER_ROOM = 1e-10
"""Relative room of the inner polytopes' rows (:meth:`SafetyFilter._inner`): their answers
meet the exact sets with room for daqp's primal tolerance."""
MAX_ROUNDS = 5
POLISH_ROUNDS = 30
"""Rounds of the polish after the conic solver (rare steps; an ill-conditioned relaxed
objective converges slowly). Without convergence its last iterate is used."""
"""daqp cutting-plane rounds before the step goes to the conic solver (clarabel)."""
_EXIT_OPTIMAL = (1, 2)
_EYE = {n: np.eye(n) for n in (1, 2, 3)}
_EXIT_INFEASIBLE = -1
_GUARD = 1e-13
"""Relative guard of the float fast paths: Python-float sums of 2–3 products differ from
numpy's (BLAS, fused multiply–add) by a few 1e-16 of the sum of the terms' sizes; within
1e-13 of it a decision is left to the numpy expression the filter always used."""
_SQRT_LEVEL = math.sqrt(CONTAINMENT_LEVEL)
_ROW_SUMS: dict[int, float] = {}
"""max_k Σ_a |G_ka| of the inner polytopes, by n (built on first use): bounds |c_j G_k u|
by c_j·that·r."""
_CUT_LEVEL = CONTAINMENT_LEVEL + TOLERANCE
_NO_ROWS = {n: (np.zeros((1, n)), np.ones(1)) for n in (1, 2, 3)}
_LOWER: dict[int, np.ndarray] = {}
_count = np.count_nonzero
FLOAT_PAIRS_MAX = 32
"""Teams up to this size build their pair rows on Python floats (bit for bit numpy's),
larger ones in numpy (a Python loop over m − 1 pairs then costs more than numpy's calls)."""
FLOAT_BLOCK = 256
"""Steps whose tube floats :meth:`TubeSteps.step` converts at a time."""
"""Number of True entries: ``bool(_count(mask))`` is ``mask.any()`` at a third of its cost."""


class _Csc:
    """
    A compressed-sparse-column matrix as clarabel's Python interface reads one.

    clarabel takes the ``data``, ``indices``, ``indptr``, ``shape`` and
    ``has_canonical_format`` of a ``scipy.sparse.csc_matrix``; this holds exactly those
    (the same arrays scipy would hold), without scipy's constructor and its format
    check (~20 µs, most of building the conic problem).
    """

    has_canonical_format = True
    __slots__ = ('data', 'indices', 'indptr', 'shape')

    def __init__(self, data: np.ndarray, indices: np.ndarray, indptr: np.ndarray,
                 shape: tuple[int, int]) -> None:
        """Hold the arrays (sorted row indices in each column, no duplicates)."""
        self.data, self.indices, self.indptr, self.shape = data, indices, indptr, shape


def _csc(M: np.ndarray) -> _Csc:
    """
    Return ``scipy.sparse.csc_matrix(M)`` of a dense matrix as clarabel reads it.

    The same data, row indices (int32, sorted in each column) and column pointers as
    scipy's own conversion (:class:`_Csc`). clarabel is imported on the first fallback
    to the conic solver: a controller that never needs it starts faster.
    """
    MT = M.T
    cols, rows = np.nonzero(MT)
    indptr = np.zeros(M.shape[1] + 1, dtype=np.int32)
    np.cumsum(np.count_nonzero(M, axis=0), out=indptr[1:])
    return _Csc(MT[cols, rows], rows.astype(np.int32), indptr, M.shape)


_UPPER_EYE: dict[int, _Csc] = {}
"""The conic problem's P for H = I (clarabel only reads it), by n; built on first use."""


def _finite(u: np.ndarray) -> bool:
    """Return whether every entry of a solver's answer is a finite number."""
    for a in u.tolist():
        if not math.isfinite(a):
            return False
    return True


def _lower(rows: int) -> np.ndarray:
    """
    Return daqp's lower bounds for ``rows`` constraints: −1e30 (= −DAQP_INF) each.

    The same bounds daqp.solve builds itself when none are given (its answers are
    identical), but built once: that is about half of a small solve's overhead.
    """
    lower = _LOWER.get(rows)
    if lower is None:
        lower = _LOWER[rows] = np.full(rows, -1e30)   # daqp reads it only (checked)
    return lower


_Cut = tuple[np.ndarray | list[float], float]
"""One cut aᵀu ≤ c: ``a`` an array, or floats (a robust row's, SafetyFilter._robust_cuts)."""


def _write_cuts(A_buf: np.ndarray, b_buf: np.ndarray, rows: int,
                cuts: Sequence[_Cut]) -> int:
    """Write the cuts aᵀu ≤ c into the buffers from row ``rows`` on; return the row count."""
    for a, c in cuts:
        A_buf[rows] = a
        b_buf[rows] = c
        rows += 1
    return rows


def _ball_cut(u: np.ndarray, ul: list[float], r: float) -> _Cut:
    """
    Return the ball's supporting hyperplane (u/|u|)ᵀv ≤ r at u's radial point.

    numpy's ``u / sqrt(u @ u)``: for 2–3 entries ``u @ u`` (ddot) is the left-to-right sum
    of the squares, and the division is element by element, so floats give the same bits.
    """
    if len(ul) <= 3:
        speed = math.sqrt(_square(ul))
        return [a / speed for a in ul], r
    return u / math.sqrt(float(u @ u)), r


def _cut_floats(W: np.ndarray, part: Sequence[float], s: float, xl: list[float],
                ul: list[float]) -> _Cut:
    """
    :meth:`SafetyFilter._containment_cut` of one sample, n = 2 or 3, on floats.

    ``W`` the sample's whitening matrix, ``part`` its W (row by row) then q as
    :meth:`TubeStep._floats` holds them. numpy's expression is
    z = W @ (x + s u − q), ẑ = z / sqrt(z @ z), w = W.T @ ẑ, (s w, √level − w @ (x − q)):
    the vector x + s u − q and ẑ element by element (the same IEEE operations), W @ v
    numpy's own product, z @ z, W.T @ ẑ and w @ (x − q) left-to-right sums.
    """
    if len(xl) == 3:
        w00, w01, w02, w10, w11, w12, w20, w21, w22, q0, q1, q2 = part
        x0, x1, x2 = xl
        u0, u1, u2 = ul
        z0, z1, z2 = (W @ np.array([x0 + s * u0 - q0, x1 + s * u1 - q1,
                                    x2 + s * u2 - q2])).tolist()
        norm = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
        z0, z1, z2 = z0 / norm, z1 / norm, z2 / norm
        a0 = w00 * z0 + w10 * z1 + w20 * z2
        a1 = w01 * z0 + w11 * z1 + w21 * z2
        a2 = w02 * z0 + w12 * z1 + w22 * z2
        return ([s * a0, s * a1, s * a2],
                _SQRT_LEVEL - (a0 * (x0 - q0) + a1 * (x1 - q1) + a2 * (x2 - q2)))
    w00, w01, w10, w11, q0, q1 = part
    x0, x1 = xl
    u0, u1 = ul
    z0, z1 = (W @ np.array([x0 + s * u0 - q0, x1 + s * u1 - q1])).tolist()
    norm = math.sqrt(z0 * z0 + z1 * z1)
    z0, z1 = z0 / norm, z1 / norm
    a0 = w00 * z0 + w10 * z1
    a1 = w01 * z0 + w11 * z1
    return [s * a0, s * a1], _SQRT_LEVEL - (a0 * (x0 - q0) + a1 * (x1 - q1))


@dataclass(frozen=True)
class FilterSettings:
    """
    What every member's filter knows of the team (plan units).

    ``gamma`` is γ of eq 13; ``rate`` α ∈ (0, 1]; ``max_speeds`` the radius r_j of
    every member's P_j, shape (m,); ``deadlock`` ``on_time`` (the default),
    ``catch_up``, ``roundabout``, ``right_hand`` or ``none`` (``on_time`` and ``catch_up``
    solve as ``roundabout``: their catch-up changes the aim before the filter,
    numerics/safety/catch_up.py).
    """

    gamma: float
    rate: float
    max_speeds: np.ndarray
    deadlock: str = 'on_time'

    @classmethod
    def of_scenario(cls, scenario: Scenario) -> FilterSettings:
        """Return the settings of a scenario's ``safety`` block and ``min_separation``."""
        return cls(gamma=float(scenario.min_separation), rate=float(scenario.safety.rate),
                   max_speeds=scenario.max_speeds, deadlock=scenario.safety.deadlock)


@dataclass(frozen=True)
class TubeStep:
    """
    The tube where step k's containment is checked: midpoint, end, and every knot inside.

    ``centers`` (2, n) are q(t_k + h/2), q(t_k+1); ``whiten`` (2, n, n) the matrices W
    with WᵀW = Q⁻¹ (W = L⁻¹, Q = L Lᵀ), so (x − q)ᵀQ⁻¹(x − q) = |W (x − q)|².
    ``knot_offsets`` (k,): where the tube has a knot inside the step, t_k + s with
    0 < s < h (docs/safety.md §3: q and Q kink there), the offsets s; ``knot_centers``
    (k, n) and ``knot_whiten`` (k, n, n) the tube there. None: no knot inside the step.
    """

    centers: np.ndarray
    whiten: np.ndarray
    knot_offsets: np.ndarray | None = None
    knot_centers: np.ndarray | None = None
    knot_whiten: np.ndarray | None = None

    def _floats(self) -> tuple[float, ...]:
        """W_0, q_0, W_1, q_1 flattened to Python floats, then |W_0|²_F, |W_1|²_F (cached)."""
        floats = self.__dict__.get('_cached_floats')
        if floats is None:
            W, q = self.whiten[:2].reshape(2, -1).tolist(), self.centers[:2].tolist()
            norms = [sum([w * w for w in We]) for We in W]
            floats = self.__dict__['_cached_floats'] = (*W[0], *q[0], *W[1], *q[1], *norms)
        return floats

    def samples(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return every sample of the step: offsets s_e (E,), centres (E, n), W_e (E, n, n).

        The midpoint and the end (s = h/2, h) first, then the knots inside the step; the
        filter holds |W_e (x + s_e u − q_e)|² ≤ 1 at each.
        """
        if self.knot_offsets is None:
            return np.array([0.5 * h, h]), self.centers, self.whiten
        assert self.knot_centers is not None and self.knot_whiten is not None
        return (np.concatenate([[0.5 * h, h], self.knot_offsets]),
                np.concatenate([self.centers, self.knot_centers]),
                np.concatenate([self.whiten, self.knot_whiten]))

    def _relax_hessian(self, h: float) -> np.ndarray:
        """Return 2 Σ_e s_e² W_eᵀW_e (the relaxed problem's H; the same for every member)."""
        cache: dict[float, np.ndarray] = self.__dict__.setdefault('_cached_relax_H', {})
        H = cache.get(h)
        if H is None:
            s, _, whiten = self.samples(h)
            H = cache[h] = 2.0 * np.einsum('eca,ecb,e->ab', whiten, whiten, s * s)
        return H


@dataclass(frozen=True)
class TubeSteps:
    """
    The tube sampled for the filter on every step of a flight (:func:`tube_steps`).

    ``centers`` (steps, 2, n), ``whiten`` (steps, 2, n, n): each step's midpoint and end,
    as :class:`TubeStep`; ``knot_step`` (K,) the step of each knot inside a step (sorted),
    ``knot_offsets`` (K,) its offset s = t_knot − t_k from the step's start,
    ``knot_centers`` (K, n) and ``knot_whiten`` (K, n, n) the tube there.
    """

    centers: np.ndarray
    whiten: np.ndarray
    knot_step: np.ndarray
    knot_offsets: np.ndarray
    knot_centers: np.ndarray
    knot_whiten: np.ndarray

    @property
    def steps(self) -> int:
        """Return the number of steps."""
        return int(self.centers.shape[0])

    @property
    def dimension(self) -> int:
        """Return the space dimension n."""
        return int(self.centers.shape[2])

    def step(self, k: int) -> TubeStep:
        """Return where step ``k``'s containment is checked."""
        if not len(self.knot_step):
            return self._with_floats(k, TubeStep(self.centers[k], self.whiten[k]))
        first = self.__dict__.get('_first')
        if first is None:
            first = self.__dict__['_first'] = np.searchsorted(
                self.knot_step, np.arange(self.steps + 1)).tolist()
        a, b = first[k], first[k + 1]
        if a == b:
            return self._with_floats(k, TubeStep(self.centers[k], self.whiten[k]))
        return self._with_floats(k, TubeStep(self.centers[k], self.whiten[k],
                                             self.knot_offsets[a:b], self.knot_centers[a:b],
                                             self.knot_whiten[a:b]))

    def _with_floats(self, k: int, step: TubeStep) -> TubeStep:
        """
        Give step ``k``'s TubeStep its Python floats (:meth:`TubeStep._floats`), cached.

        The same floats, from the same arrays, as the TubeStep computes itself, but
        converted FLOAT_BLOCK steps at a time: a controller (or the offline loop's members)
        builds a fresh TubeStep every step, and converting its 2–3 small arrays is most of
        that.
        """
        blocks: dict[int, tuple[list[list[list[float]]], list[list[list[float]]]]] = (
            self.__dict__.setdefault('_float_blocks', {}))
        block = blocks.get(k // FLOAT_BLOCK)
        if block is None:
            lo = k - k % FLOAT_BLOCK
            whiten, centers = self.whiten[lo:lo + FLOAT_BLOCK], self.centers[lo:lo + FLOAT_BLOCK]
            block = blocks[k // FLOAT_BLOCK] = (
                whiten.reshape(len(whiten), 2, -1).tolist(), centers.tolist())
        W, q = block[0][k % FLOAT_BLOCK], block[1][k % FLOAT_BLOCK]
        norms = [sum([w * w for w in We]) for We in W]
        step.__dict__['_cached_floats'] = (*W[0], *q[0], *W[1], *q[1], *norms)
        return step

    def scaled(self, main: np.ndarray, knots: np.ndarray) -> TubeSteps:
        """
        Return the samples with every W divided by a factor: the tube shrunk about q.

        ``main`` (steps, 2) the factors of the midpoints and ends, ``knots`` (K,) those of
        the knot samples; |W (x − q)/c|² ≤ 1 is x in q + c (E(q, Q) − q).
        """
        return replace(self, whiten=self.whiten / main[:, :, None, None],
                       knot_whiten=self.knot_whiten / np.asarray(knots)[:, None, None])


def _levels(x: list[float], u: list[float], h: float, tube: TubeStep
            ) -> tuple[float, float, float, float]:
    """
    Return the levels |W_e (x + s_e u − q_e)|² in Python floats, each with its guard.

    (level_0, guard_0, level_1, guard_1); a guard (_GUARD |W_e|²_F |v_e|²) bounds by far
    how much numpy's value of the same level can differ.
    """
    s = 0.5 * h
    if len(x) == 3:
        (a00, a01, a02, a10, a11, a12, a20, a21, a22, p0, p1, p2,
         b00, b01, b02, b10, b11, b12, b20, b21, b22, c0, c1, c2, n0, n1) = tube._floats()
        x0, x1, x2 = x
        u0, u1, u2 = u
        v0, v1, v2 = x0 + s * u0 - p0, x1 + s * u1 - p1, x2 + s * u2 - p2
        w0, w1, w2 = x0 + h * u0 - c0, x1 + h * u1 - c1, x2 + h * u2 - c2
        z0 = a00 * v0 + a01 * v1 + a02 * v2
        z1 = a10 * v0 + a11 * v1 + a12 * v2
        z2 = a20 * v0 + a21 * v1 + a22 * v2
        y0 = b00 * w0 + b01 * w1 + b02 * w2
        y1 = b10 * w0 + b11 * w1 + b12 * w2
        y2 = b20 * w0 + b21 * w1 + b22 * w2
        return (z0 * z0 + z1 * z1 + z2 * z2, _GUARD * n0 * (v0 * v0 + v1 * v1 + v2 * v2),
                y0 * y0 + y1 * y1 + y2 * y2, _GUARD * n1 * (w0 * w0 + w1 * w1 + w2 * w2))
    if len(x) == 2:
        a00, a01, a10, a11, p0, p1, b00, b01, b10, b11, c0, c1, n0, n1 = tube._floats()
        x0, x1 = x
        u0, u1 = u
        v0, v1 = x0 + s * u0 - p0, x1 + s * u1 - p1
        w0, w1 = x0 + h * u0 - c0, x1 + h * u1 - c1
        z0, z1 = a00 * v0 + a01 * v1, a10 * v0 + a11 * v1
        y0, y1 = b00 * w0 + b01 * w1, b10 * w0 + b11 * w1
        return (z0 * z0 + z1 * z1, _GUARD * n0 * (v0 * v0 + v1 * v1),
                y0 * y0 + y1 * y1, _GUARD * n1 * (w0 * w0 + w1 * w1))
    n = len(x)
    floats = tube._floats()
    out: list[float] = []
    for e, step in ((0, s), (1, h)):
        part = floats[e * (n * n + n):(e + 1) * (n * n + n)]
        v = [xa + step * ua - qa for xa, ua, qa in zip(x, u, part[n * n:])]
        z = [sum(w * vb for w, vb in zip(part[a * n:(a + 1) * n], v)) for a in range(n)]
        out += [sum(za * za for za in z), _GUARD * floats[-2 + e] * sum(vb * vb for vb in v)]
    return out[0], out[1], out[2], out[3]


_new = object.__new__


def _result(u: np.ndarray, active: bool, relaxed: bool = False, failed: bool = False,
            solves: int = 0) -> FilterResult:
    """
    Return ``FilterResult(u, active, relaxed, failed, solves)``, built directly.

    The same frozen instance as the dataclass constructor makes (its fields in its
    ``__dict__``), at a third of its cost: it is built once per member and step.
    """
    result = _new(FilterResult)
    fields = result.__dict__
    fields['u'] = u
    fields['active'] = active
    fields['relaxed'] = relaxed
    fields['failed'] = failed
    fields['solves'] = solves
    return result


def whitening(Q: np.ndarray) -> np.ndarray:
    """
    Return W = L⁻¹ with Q = L Lᵀ (batched over leading axes), so WᵀW = Q⁻¹.

    Then (x − q)ᵀQ⁻¹(x − q) = |W (x − q)|²: the containment level of (14).

    Parameters
    ----------
    Q : numpy.ndarray
        Symmetric positive definite tube shapes, shape (..., n, n) [plan units²]
        (numpy.linalg.LinAlgError when one is not positive definite).

    Returns
    -------
    numpy.ndarray
        W = L⁻¹, shape (..., n, n) (that of ``Q``) [1 / plan units].

    """
    L = np.linalg.cholesky(Q)
    eye = np.broadcast_to(np.eye(Q.shape[-1]), Q.shape)
    return np.linalg.solve(L, eye)


def tube_steps(t: np.ndarray, tube: Tube) -> TubeSteps:
    """
    Sample a tube for the filter: midpoints, ends and knots inside every step of grid ``t``.

    Step k's :class:`TubeStep` is ``tube_steps(t, tube).step(k)``: the midpoint and end of
    [t_k, t_k+1] and every knot t_k < t_knot < t_k+1 of a waypoint (or constrained) tube,
    where q and Q kink (docs/safety.md §3).

    Parameters
    ----------
    t : array_like
        The control grid t_0 < … < t_steps, shape (steps + 1,) [plan time].
    tube : Tube
        q(t), Q(t) [plan units, plan units²]; evaluated at the midpoints and ends, and
        its ``breakpoints`` are the knots
        (:func:`~team_control.numerics.tube.ellipsoid.knot_rows`).

    Returns
    -------
    TubeSteps
        ``centers`` (steps, 2, n) [plan units] and ``whiten`` (steps, 2, n, n)
        [1 / plan units] at each step's midpoint and end; the knots inside steps as
        ``knot_step`` (K,), ``knot_offsets`` (K,) [plan time], ``knot_centers`` (K, n)
        and ``knot_whiten`` (K, n, n) (K = 0 for a tube without knots inside a step).

    """
    t = np.asarray(t, dtype=float)
    q_mid, Q_mid = tube.evaluate(0.5 * (t[:-1] + t[1:]))
    q_end, Q_end = tube.evaluate(t[1:])
    step, when, q_knot, Q_knot = knot_rows(t, tube)
    return steps_of_samples(q_mid, Q_mid, q_end, Q_end, step, when - t[:-1][step], q_knot,
                            Q_knot)


def steps_of_samples(q_mid: np.ndarray, Q_mid: np.ndarray, q_end: np.ndarray,
                     Q_end: np.ndarray, knot_step: np.ndarray | None = None,
                     knot_offsets: np.ndarray | None = None, q_knot: np.ndarray | None = None,
                     Q_knot: np.ndarray | None = None) -> TubeSteps:
    """
    Return the :class:`TubeSteps` of :func:`tube_steps` from tube samples.

    ``q_mid`` (steps, n), ``Q_mid`` (steps, n, n) at the step midpoints t_k + h/2;
    ``q_end``, ``Q_end`` at the step ends t_k+1 (what /team/tube carries); the knots inside
    steps (None: none): ``knot_step`` (K,) their steps, ``knot_offsets`` (K,) s = t_knot − t_k,
    ``q_knot`` (K, n), ``Q_knot`` (K, n, n) the tube there.

    Parameters
    ----------
    q_mid : numpy.ndarray
        The tube's centre at the step midpoints t_k + h/2, shape (steps, n) [plan units].
    Q_mid : numpy.ndarray
        Its shape there, shape (steps, n, n) [plan units²], positive definite.
    q_end : numpy.ndarray
        The centre at the step ends t_k+1, shape (steps, n) [plan units].
    Q_end : numpy.ndarray
        The shape at the step ends, shape (steps, n, n) [plan units²], positive definite.
    knot_step : numpy.ndarray, optional
        The step each knot lies strictly inside, int, shape (K,), sorted (None or empty:
        no knots; the other three knot arguments are then not read).
    knot_offsets : numpy.ndarray, optional
        Each knot's offset s = t_knot − t_k from its step's start, shape (K,) [plan time];
        required with ``knot_step``.
    q_knot : numpy.ndarray, optional
        The centre at the knots, shape (K, n) [plan units]; required with ``knot_step``.
    Q_knot : numpy.ndarray, optional
        The shape at the knots, shape (K, n, n) [plan units²]; required with ``knot_step``.

    Returns
    -------
    TubeSteps
        ``centers`` (steps, 2, n) = (q_mid, q_end) per step [plan units], ``whiten``
        (steps, 2, n, n) their :func:`whitening` [1 / plan units]; ``knot_step`` (K,),
        ``knot_offsets`` (K,) [plan time], ``knot_centers`` (K, n) [plan units] and
        ``knot_whiten`` (K, n, n) [1 / plan units] (K = 0 without knots).

    """
    centers = np.stack([q_mid, q_end], axis=1)
    whiten = whitening(np.stack([Q_mid, Q_end], axis=1))
    n = centers.shape[2]
    if knot_step is None or not len(knot_step):
        return TubeSteps(centers, whiten, np.zeros(0, dtype=int), np.zeros(0),
                         np.zeros((0, n)), np.zeros((0, n, n)))
    assert knot_offsets is not None and q_knot is not None and Q_knot is not None
    return TubeSteps(centers, whiten, np.asarray(knot_step, dtype=int),
                     np.asarray(knot_offsets, dtype=float), np.asarray(q_knot, dtype=float),
                     whitening(np.asarray(Q_knot, dtype=float)))


def _knot_levels(x: np.ndarray, u: np.ndarray, tube: TubeStep) -> np.ndarray:
    """Return |W_e (x + s_e u − q_e)|² at the knots inside the step, (k,)."""
    assert tube.knot_offsets is not None and tube.knot_whiten is not None
    assert tube.knot_centers is not None
    v = x[None, :] + tube.knot_offsets[:, None] * u[None, :] - tube.knot_centers
    z = np.einsum('eab,eb->ea', tube.knot_whiten, v)
    out: np.ndarray = np.einsum('ea,ea->e', z, z)
    return out


def _right_turn(u: np.ndarray) -> np.ndarray:
    """Rotate a command a quarter turn clockwise about the up axis (z in 3-D)."""
    out = np.zeros_like(u)
    out[0], out[1] = u[1], -u[0]
    return out


def _square(u: list[float]) -> float:
    """Return |u|² of a short list of floats."""
    if len(u) == 3:
        return u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    if len(u) == 2:
        return u[0] * u[0] + u[1] * u[1]
    return sum(a * a for a in u)


def _dot_self(u: np.ndarray, ul: list[float], u2: float) -> float:
    """
    Return numpy's ``u @ u`` given u2 = :func:`_square` of its floats.

    For 2–3 entries numpy's (BLAS's) ddot is the same left-to-right sum of the squares
    (test/numerics/safety/test_filter_fast_paths.py checks it on the installed BLAS), so
    u2 is its value.
    """
    return u2 if len(ul) <= 3 else float(u @ u)


def _cone_above(rows: list[list[float]], rhs: list[float], cs: list[float], u: list[float],
                speed: float) -> list[int] | None:
    """
    Return the rows j with A_j u + c_j |u| > rhs_j as numpy decides them (None: too close).

    ``speed`` is |u| on floats; each row is decided with a guard of _GUARD times the sum
    of its terms' sizes, far above the difference to numpy's ``A @ u + c * speed``; a row
    within it is left to numpy (None).
    """
    out = []
    if len(u) == 2:
        u0, u1 = u
        for j, (row, bj, cj) in enumerate(zip(rows, rhs, cs)):
            t0, t1, tc = row[0] * u0, row[1] * u1, cj * speed
            lhs = t0 + t1 + tc
            guard = _GUARD * (abs(t0) + abs(t1) + abs(tc))
            if lhs > bj + guard:
                out.append(j)
            elif not lhs <= bj - guard:
                return None
        return out
    if len(u) == 3:
        u0, u1, u2 = u
        for j, (row, bj, cj) in enumerate(zip(rows, rhs, cs)):
            t0, t1, t2, tc = row[0] * u0, row[1] * u1, row[2] * u2, cj * speed
            lhs = t0 + t1 + t2 + tc
            guard = _GUARD * (abs(t0) + abs(t1) + abs(t2) + abs(tc))
            if lhs > bj + guard:
                out.append(j)
            elif not lhs <= bj - guard:
                return None
        return out
    for j, (row, bj, cj) in enumerate(zip(rows, rhs, cs)):
        terms = [a * b for a, b in zip(row, u)]
        tc = cj * speed
        lhs = sum(terms) + tc
        guard = _GUARD * (sum([abs(t) for t in terms]) + abs(tc))
        if lhs > bj + guard:
            out.append(j)
        elif not lhs <= bj - guard:
            return None
    return out


def _sample_frame(part: Sequence[float], s: float, xl: list[float], aim: list[float]
                  ) -> tuple[list[list[float]], list[float]]:
    """
    Return R M and R z of one containment sample, as lists (:meth:`SafetyFilter._inner`).

    ``part`` the sample's W (row by row) then q, as :meth:`TubeStep._floats` holds them;
    M = s W, z = W (x − q), and R = −t (I − c v vᵀ) the reflection of
    numerics/safety/inner_polytope.py that turns the inner polytope's pole to the aim's image
    y = M·aim + z (v = e_n + t y/|y|, c = 2/vᵀv): R M = −t (M − c v (vᵀM)), likewise R z.
    Unrolled for n = 2, 3; R from :func:`~team_control.numerics.safety.inner_polytope.reflection`
    otherwise.
    """
    n = len(xl)
    if n == 3:
        w00, w01, w02, w10, w11, w12, w20, w21, w22, q0, q1, q2 = part
        d0, d1, d2 = xl[0] - q0, xl[1] - q1, xl[2] - q2
        z0 = w00 * d0 + w01 * d1 + w02 * d2
        z1 = w10 * d0 + w11 * d1 + w12 * d2
        z2 = w20 * d0 + w21 * d1 + w22 * d2
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = (
            s * w00, s * w01, s * w02, s * w10, s * w11, s * w12, s * w20, s * w21, s * w22)
        a0, a1, a2 = aim
        y0 = m00 * a0 + m01 * a1 + m02 * a2 + z0
        y1 = m10 * a0 + m11 * a1 + m12 * a2 + z1
        y2 = m20 * a0 + m21 * a1 + m22 * a2 + z2
        norm = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
        if norm > 0.0 and math.isfinite(norm):
            t = 1.0 if y2 >= 0.0 else -1.0
            v0, v1, v2 = t * y0 / norm, t * y1 / norm, 1.0 + t * y2 / norm
            c = 2.0 / (v0 * v0 + v1 * v1 + v2 * v2)
            t0 = c * (v0 * m00 + v1 * m10 + v2 * m20)
            t1 = c * (v0 * m01 + v1 * m11 + v2 * m21)
            t2 = c * (v0 * m02 + v1 * m12 + v2 * m22)
            tz = c * (v0 * z0 + v1 * z1 + v2 * z2)
            t = -t
            return ([[t * (m00 - v0 * t0), t * (m01 - v0 * t1), t * (m02 - v0 * t2)],
                     [t * (m10 - v1 * t0), t * (m11 - v1 * t1), t * (m12 - v1 * t2)],
                     [t * (m20 - v2 * t0), t * (m21 - v2 * t1), t * (m22 - v2 * t2)]],
                    [t * (z0 - v0 * tz), t * (z1 - v1 * tz), t * (z2 - v2 * tz)])
        return [[m00, m01, m02], [m10, m11, m12], [m20, m21, m22]], [z0, z1, z2]
    if n == 2:
        w00, w01, w10, w11, q0, q1 = part
        d0, d1 = xl[0] - q0, xl[1] - q1
        z0, z1 = w00 * d0 + w01 * d1, w10 * d0 + w11 * d1
        m00, m01, m10, m11 = s * w00, s * w01, s * w10, s * w11
        a0, a1 = aim
        y0, y1 = m00 * a0 + m01 * a1 + z0, m10 * a0 + m11 * a1 + z1
        norm = math.sqrt(y0 * y0 + y1 * y1)
        if norm > 0.0 and math.isfinite(norm):
            t = 1.0 if y1 >= 0.0 else -1.0
            v0, v1 = t * y0 / norm, 1.0 + t * y1 / norm
            c = 2.0 / (v0 * v0 + v1 * v1)
            t0, t1 = c * (v0 * m00 + v1 * m10), c * (v0 * m01 + v1 * m11)
            tz = c * (v0 * z0 + v1 * z1)
            t = -t
            return ([[t * (m00 - v0 * t0), t * (m01 - v0 * t1)],
                     [t * (m10 - v1 * t0), t * (m11 - v1 * t1)]],
                    [t * (z0 - v0 * tz), t * (z1 - v1 * tz)])
        return [[m00, m01], [m10, m11]], [z0, z1]
    W = [list(part[a * n:(a + 1) * n]) for a in range(n)]
    d = [xa - qa for xa, qa in zip(xl, part[n * n:])]
    z = [sum([w * da for w, da in zip(Wa, d)]) for Wa in W]
    M = [[s * w for w in Wa] for Wa in W]
    image = [sum([m * ua for m, ua in zip(Ma, aim)]) + za for Ma, za in zip(M, z)]
    R = _reflection(image)
    if R is None:
        return M, z
    cols = list(zip(*M))
    return ([[sum([ra * mb for ra, mb in zip(Ra, col)]) for col in cols] for Ra in R],
            [sum([ra * za for ra, za in zip(Ra, z)]) for Ra in R])


_Lists = tuple[list[list[float]], list[float], list[float], list[float]]
"""Robust rows as lists: A, the cut bound b + TOLERANCE max(1, |b|), c, b."""


class SafetyFilter:
    """
    Member ``index``'s filter (one per controller; ``simulate`` holds one per member).

    Stateless between steps: :meth:`command` depends only on its arguments, so every
    process that calls it with the same positions gets the same command.
    """

    inner = False
    """Whether lead-point steps try the inner polytopes first (docs/safety.md §4.1); False
    (the default): the exact cutting planes alone. The polytopes are safe and 3-5x faster
    at the p99, but their answers can be far from the exact optimum where a cone row
    binds away from the aim: a realtime 3-member flight under ``deadlock: catch_up`` ended
    0.26-0.63 from its targets with them, 0.002 without (bench/safety.py measures both)."""

    project = True
    """Whether a step without aged or lead-point rows first tries the closed-form projection
    onto the ball and the pair rows (numerics/geometry/ball_projection.py), kept when it is also
    contained: the same optimum as the cutting planes (to rounding rather than to their
    1e-13), in one closed formula instead of 1–5 QPs. False: the cutting planes alone
    (bench/safety.py times both)."""

    def __init__(self, index: int, settings: FilterSettings) -> None:
        """Filter for member ``index`` of a team with ``settings``."""
        self.index = index
        self.settings = settings
        self.r = float(settings.max_speeds[index])
        self.others = np.array([j for j in range(len(settings.max_speeds)) if j != index],
                               dtype=int)
        speeds = np.asarray(settings.max_speeds, dtype=float)
        self._m = len(speeds)
        # r_i + r_j for every j, 0 for j = i (that row is never kept: its distance is inf)
        self._speed_sum = np.where(np.arange(self._m) == index, 0.0, self.r + speeds)
        self._speeds = speeds
        self._speed_max = float(self._speed_sum.max())
        self._speed_sum_list = self._speed_sum.tolist()
        self._gamma2 = settings.gamma ** 2
        self._room = settings.gamma * (1.0 + SEPARATION_ROOM)
        self._room2 = self._room ** 2
        self._half_rate = 0.5 * settings.rate
        self._r2 = self.r * self.r
        self._star = self.r * (1.0 - SPEED_ROOM)
        self._star2 = self._star * self._star * (1.0 - 1e3 * _GUARD)
        self._ball = self.r * (1.0 + TOLERANCE)
        self._ball_above = self._ball * self._ball * (1.0 + 1e3 * _GUARD)
        self._ball_below = self._ball * self._ball * (1.0 - 1e3 * _GUARD)
        self._right_hand = settings.deadlock in ('right_hand', 'roundabout', 'catch_up',
                                                 'on_time')
        self._circulate = settings.deadlock in ('roundabout', 'catch_up', 'on_time')
        self._robust: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        """The robust pair rows (A, b, c) of the step being solved with aged positions."""
        self._lead = False
        """Whether the step being solved has lead-point rows (§6)."""
        self._robust_bound: np.ndarray | None = None
        """b + TOLERANCE max(1, |b|) of the robust rows being solved (built on first use)."""
        self._robust_lists: _Lists | None = None
        """The robust rows being solved as lists: A, b + TOLERANCE max(1, |b|), c, b."""
        self._checked: np.ndarray | None = None
        """The answer of the step being solved that passed every set's check, if any."""
        self._cut2: dict[float, float] = {}
        for n in (2, 3):
            canonical_rows(n)   # the inner polytopes (~10 ms once): not on a first step
        self._inner_ball: dict[int, np.ndarray] = {}
        """The right-hand side r (1 − INNER_ROOM) of the inner ball rows, by row count."""
        """The squared pruning distance of :meth:`_pairs_plain`, by step h."""

    # constraints ----------------------------------------------------------------------

    def pair_rows(self, X: np.ndarray, h: float, margin: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray]:
        """
        Return member i's halves of the pair constraints that can bind, as A u ≤ b.

        Row j: −2h d_ijᵀ u ≤ α b_ij / 2 with b_ij = |d_ij|² − γ_ij², where γ_ij =
        γ (1 + SEPARATION_ROOM) + margin·(r_i + r_j). A pair at least γ apart whose b_ij
        rounding or the pose-age margin made negative gets b_ij = 0 (do not approach);
        only a pair already closer than γ keeps b_ij < 0 (move apart). A row with
        2h |d_ij| r_i ≤ α b_ij / 2 cannot bind for |u| ≤ r_i and is left out.
        """
        X = np.asarray(X, dtype=float)
        h = float(h)
        if self._floats_ok(X, margin):
            pairs = self._pairs_floats(X.tolist(), h, margin)
            if pairs is not None:
                return self._arrays(*pairs, X.shape[1])
        return self._pairs_numpy(X, h, margin)

    def _floats_ok(self, X: np.ndarray, margin: float) -> bool:
        """Return whether :meth:`_pairs_floats` applies (small team, n ≤ 3, margin ≥ 0)."""
        return self._m <= FLOAT_PAIRS_MAX and X.shape[1] <= 3 and margin >= 0.0

    def _cutoff(self, reach: float, margin: float) -> float:
        """
        Return the distance beyond which no pair row can be near (inf: do not prune).

        For |d| ≥ γ_ij a row is near iff α/2 (|d|² − γ_ij²) < 2h r_i |d| (= reach·|d|),
        i.e. |d| < D* = (reach + √(reach² + (α γ_ij)²)) / α, increasing in γ_ij. Rows
        beyond D* (1 + 1e-6), far beyond rounding, are left out before the exact test.
        """
        rate = self.settings.rate
        if not (rate > 0.0 and margin >= 0.0 and reach >= 0.0):
            return math.inf
        gamma = self._room + margin * self._speed_max if margin else self._room
        return (reach + math.sqrt(reach * reach + (rate * gamma) ** 2)) / rate * (1.0 + 1e-6)

    def _pairs_numpy(self, X: np.ndarray, h: float, margin: float
                     ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`pair_rows` in numpy (any team size)."""
        d = X[self.index] - X
        dist2 = np.add.reduce(d * d, axis=1)   # = (d * d).sum(axis=1)
        dist2[self.index] = math.inf   # i's own row: b = inf, never near
        reach = 2.0 * h * self.r
        cutoff = self._cutoff(reach, margin)
        if cutoff < math.inf and np.minimum.reduce(dist2) == np.minimum.reduce(dist2):
            # (no nan distance: a nan would have turned the b < 0 test below off for all rows)
            close = dist2 < cutoff * cutoff
            if not _count(close):
                return np.empty((0, X.shape[1])), np.empty(0)
            d, dist2 = d[close], dist2[close]
            gamma = self._room + margin * self._speed_sum[close] if margin else None
        else:
            gamma = self._room + margin * self._speed_sum if margin else None
        if gamma is not None:   # i.e. margin: gamma is None exactly when margin is 0
            b = dist2 - gamma * gamma
        else:
            b = dist2 - self._room2
        if np.minimum.reduce(b) < 0.0:
            apart = dist2 >= self._gamma2
            b = np.where(apart, np.maximum(b, 0.0), dist2 - self._gamma2)
        rhs = self._half_rate * b
        near = reach * np.sqrt(dist2) > rhs
        return (-2.0 * h) * d[near], rhs[near]

    def _pairs_floats(self, Xl: list[list[float]], h: float, margin: float
                      ) -> tuple[list[list[float]], list[float]] | None:
        """
        :meth:`pair_rows` on Python floats, as (rows, rhs) lists; None if a distance is nan.

        The same numbers bit for bit: every step is one IEEE operation on the same
        operands as in numpy, and |d|² is summed left to right as numpy sums 2–3 terms.
        Per-row clamping equals numpy's (applied to all rows when any b < 0) because a
        row with b ≥ 0 and margin ≥ 0 is at least γ apart, where the clamp keeps b.
        """
        i = self.index
        xi = Xl[i]
        n = len(xi)
        reach = 2.0 * h * self.r
        scale = -2.0 * h
        room2, gamma2, half = self._room2, self._gamma2, self._half_rate
        if not margin and 2 <= n <= 3:
            return self._pairs_plain(Xl, h, reach, scale)
        cutoff = self._cutoff(reach, margin)
        cut2 = cutoff * cutoff
        sums = self._speed_sum_list
        rows, rhs = [], []
        for j, xj in enumerate(Xl):
            if j == i:
                continue
            if n == 3:
                d0, d1, d2 = xi[0] - xj[0], xi[1] - xj[1], xi[2] - xj[2]
                dist2 = d0 * d0 + d1 * d1 + d2 * d2
            elif n == 2:
                d0, d1 = xi[0] - xj[0], xi[1] - xj[1]
                dist2 = d0 * d0 + d1 * d1
            else:
                d0 = xi[0] - xj[0]
                dist2 = d0 * d0
            if not dist2 < cut2:
                if dist2 != dist2:
                    return None
                continue
            if margin:
                gamma = self._room + margin * sums[j]
                b = dist2 - gamma * gamma
            else:
                b = dist2 - room2
            if b < 0.0:
                b = 0.0 if dist2 >= gamma2 else dist2 - gamma2
            b = half * b
            if reach * math.sqrt(dist2) > b:
                rows.append([scale * d0, scale * d1, scale * d2] if n == 3
                            else [scale * d0, scale * d1] if n == 2 else [scale * d0])
                rhs.append(b)
        return rows, rhs

    def _pairs_plain(self, Xl: list[list[float]], h: float, reach: float, scale: float
                     ) -> tuple[list[list[float]], list[float]] | None:
        """
        :meth:`_pairs_floats` without a margin, n = 2 or 3: the same operations, unrolled.

        (The hot loop of every lockstep step: one pass over the other members.)
        """
        cut2 = self._cut2.get(h)
        if cut2 is None:
            cutoff = self._cutoff(reach, 0.0)
            cut2 = self._cut2[h] = cutoff * cutoff
        room2, gamma2, half = self._room2, self._gamma2, self._half_rate
        i = self.index
        xi = Xl[i]
        others = Xl[:i] + Xl[i + 1:]
        rows: list[list[float]] = []
        rhs: list[float] = []
        sqrt = math.sqrt
        if len(xi) == 2:
            x0, x1 = xi
            for xj in others:
                d0, d1 = x0 - xj[0], x1 - xj[1]
                dist2 = d0 * d0 + d1 * d1
                if not dist2 < cut2:
                    if dist2 != dist2:
                        return None
                    continue
                b = dist2 - room2
                if b < 0.0:
                    b = 0.0 if dist2 >= gamma2 else dist2 - gamma2
                b = half * b
                if reach * sqrt(dist2) > b:
                    rows.append([scale * d0, scale * d1])
                    rhs.append(b)
            return rows, rhs
        x0, x1, x2 = xi
        for xj in others:
            d0, d1, d2 = x0 - xj[0], x1 - xj[1], x2 - xj[2]
            dist2 = d0 * d0 + d1 * d1 + d2 * d2
            if not dist2 < cut2:
                if dist2 != dist2:
                    return None
                continue
            b = dist2 - room2
            if b < 0.0:
                b = 0.0 if dist2 >= gamma2 else dist2 - gamma2
            b = half * b
            if reach * sqrt(dist2) > b:
                rows.append([scale * d0, scale * d1, scale * d2])
                rhs.append(b)
        return rows, rhs

    @staticmethod
    def _arrays(rows: list[list[float]], rhs: list[float], n: int
                ) -> tuple[np.ndarray, np.ndarray]:
        """Return pair rows given as lists as the arrays (A, b) of :meth:`pair_rows`."""
        if not rows:
            return np.empty((0, n)), np.empty(0)
        return np.array(rows), np.array(rhs)

    @staticmethod
    def _rows_hold(rows: list[list[float]], rhs: list[float], u: list[float]) -> bool | None:
        """
        Return whether A u ≤ b on every row as numpy's A @ u decides it (None: too close).

        Each row is decided on floats with a guard of _GUARD Σ_a |A_ja u_a|, far above
        the difference to numpy's sum; a row within it is left to numpy (None).
        """
        if len(u) == 2:
            u0, u1 = u
            for (a0, a1), c in zip(rows, rhs):
                t0, t1 = a0 * u0, a1 * u1
                lhs = t0 + t1
                guard = _GUARD * (abs(t0) + abs(t1))
                if lhs > c + guard:
                    return False
                if not lhs <= c - guard:
                    return None
            return True
        if len(u) == 3:
            u0, u1, u2 = u
            for (a0, a1, a2), c in zip(rows, rhs):
                t0, t1, t2 = a0 * u0, a1 * u1, a2 * u2
                lhs = t0 + t1 + t2
                guard = _GUARD * (abs(t0) + abs(t1) + abs(t2))
                if lhs > c + guard:
                    return False
                if not lhs <= c - guard:
                    return None
            return True
        for row, c in zip(rows, rhs):
            terms = [a * b for a, b in zip(row, u)]
            lhs = sum(terms)
            guard = _GUARD * sum(abs(t) for t in terms)
            if lhs > c + guard:
                return False
            if not lhs <= c - guard:
                return None
        return True

    def robust_rows(self, X: np.ndarray, h: float, age: float | np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return member i's pair halves for positions up to ``age`` old: A u + c|u| ≤ b.

        Every position may be off by r_j·age, so d̂_ij = x̂_i − x̂_j is within δ_ij =
        (r_i + r_j)·age of the true d_ij; with one age per member (an array (m,): a lost
        member's grows with the time since its last pose) δ_ij = r_i·a_i + r_j·a_j. Row j,

            −2h d̂_ijᵀu + 2h δ_ij |u| ≤ α max(b_low, 0) / 2,
            b_low = max(|d̂_ij| − δ_ij, 0)² − γ²  (≤ the true b_ij),

        implies the exact half for the TRUE positions (dᵀu ≥ d̂ᵀu − δ|u|), so the two
        members' halves again add up to the pair constraint of §2 and (13) holds on the
        whole step. It is a second-order cone containing u = 0. Returns A (k, n), b (k,)
        and c = 2h δ (k,) for the rows that can bind.
        """
        X = np.asarray(X, dtype=float)
        d = X[self.index] - X[self.others]
        dist = np.sqrt((d * d).sum(axis=1))
        if np.ndim(age) == 0:
            delta = age * self._speed_sum[self.others]
        else:
            ages = np.asarray(age, dtype=float)
            delta = self.r * ages[self.index] + self._speeds[self.others] * ages[self.others]
        low = np.maximum(dist - delta, 0.0)
        b = self._half_rate * np.maximum(low * low - self._room2, 0.0)
        c = 2.0 * h * delta
        near = (2.0 * h * self.r) * (dist + delta) > b
        return (-2.0 * h) * d[near], b[near], c[near]

    @staticmethod
    def _containment(x: np.ndarray, u: np.ndarray, h: float, tube: TubeStep
                     ) -> tuple[float, ...]:
        """
        Return the levels |W_e (x + s_e u − q_e)|² at every sample of the step.

        The midpoint and the end, then the knots inside the step (:meth:`TubeStep.samples`).
        """
        z0 = tube.whiten[0] @ (x + (0.5 * h) * u - tube.centers[0])
        z1 = tube.whiten[1] @ (x + h * u - tube.centers[1])
        if tube.knot_offsets is None:
            return (float(z0 @ z0), float(z1 @ z1))
        return (float(z0 @ z0), float(z1 @ z1), *_knot_levels(x, u, tube).tolist())

    @staticmethod
    def _containment_cut(x: np.ndarray, u: np.ndarray, h: float, tube: TubeStep, e: int,
                         xl: list[float] | None = None, ul: list[float] | None = None
                         ) -> _Cut:
        """
        Supporting hyperplane aᵀu ≤ c of containment set ``e`` at u's radial point.

        With z = W (x + s u − q) and ẑ = z/|z|: a = s Wᵀẑ, c = √level − (Wᵀẑ)ᵀ(x − q).
        For the midpoint and the end (n = 2, 3; ``xl``, ``ul``: x and u as lists) only
        W (x + s u − q) is numpy's (the matrix–vector product of the plain expression);
        the rest is the same element-by-element IEEE operations on floats, and the dot
        products and Wᵀẑ the left-to-right sums that numpy's (BLAS's) ddot and transposed
        gemv of 2–3 entries compute (:func:`_cut_floats`;
        test/numerics/safety/test_filter_fast_paths.py holds it against the numpy
        expression to 1e-12).
        """
        if e < 2 and xl is not None and ul is not None and 2 <= len(xl) <= 3:
            s = (0.5 * h, h)[e]
            floats = tube._floats()
            n = len(xl)
            part = floats[e * (n * n + n):(e + 1) * (n * n + n)]
            return _cut_floats(tube.whiten[e], part, s, xl, ul)
        if e < 2:
            s, W, q = (0.5 * h, h)[e], tube.whiten[e], tube.centers[e]
        else:
            assert tube.knot_offsets is not None and tube.knot_whiten is not None
            assert tube.knot_centers is not None
            s = float(tube.knot_offsets[e - 2])
            W, q = tube.knot_whiten[e - 2], tube.knot_centers[e - 2]
        z = W @ (x + s * u - q)
        z_hat = z / math.sqrt(float(z @ z))
        wz = W.T @ z_hat
        return s * wz, float(_SQRT_LEVEL - wz @ (x - q))

    def _above_one(self, x: np.ndarray, u: np.ndarray, h: float, tube: TubeStep) -> bool:
        """Return max_e |W_e (x + s_e u − q_e)|² > 1, as numpy decides it (knots included)."""
        l0, g0, l1, g1 = _levels(x.tolist(), u.tolist(), h, tube)
        if l0 > 1.0 + g0 or l1 > 1.0 + g1:
            return True
        if tube.knot_offsets is None and l0 <= 1.0 - g0 and l1 <= 1.0 - g1:
            return False
        return max(self._containment(x, u, h, tube)) > 1.0

    def _inside(self, x: np.ndarray, u: np.ndarray, h: float, tube: TubeStep,
                xl: list[float], ul: list[float]) -> bool:
        """Return max_e |W_e (x + s_e u − q_e)|² ≤ CONTAINMENT_LEVEL, as numpy decides it."""
        l0, g0, l1, g1 = _levels(xl, ul, h, tube)
        if l0 > CONTAINMENT_LEVEL + g0 or l1 > CONTAINMENT_LEVEL + g1:
            return False
        if tube.knot_offsets is not None:
            return max(self._containment(x, u, h, tube)) <= CONTAINMENT_LEVEL
        if l0 <= CONTAINMENT_LEVEL - g0 and l1 <= CONTAINMENT_LEVEL - g1:
            return True
        return max(self._containment(x, u, h, tube)) <= CONTAINMENT_LEVEL

    # solving --------------------------------------------------------------------------

    def _cutting_planes(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
                        x: np.ndarray, h: float, tube: TubeStep | None, start: np.ndarray
                        ) -> tuple[np.ndarray | None, int, int]:
        """
        Minimise ½uᵀHu + fᵀu over A u ≤ b, |u| ≤ r and (if ``tube``) containment.

        Returns (u or None, exit flag of the last solve, solves). ``start`` is the
        unconstrained minimiser, whose violated sets seed the first cuts.
        """
        return self._planes(H, f, A, b, x, x.tolist(), h, tube, start)

    def _planes(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
                x: np.ndarray, xl: list[float], h: float, tube: TubeStep | None, start: np.ndarray
                ) -> tuple[np.ndarray | None, int, int]:
        """
        :meth:`_cutting_planes` with ``x`` also as a list ``xl``.

        An answer that passed the final check of every set is kept in ``_checked`` (so
        :meth:`_solve` need not check its containment again). A lead-point step (§6)
        first tries the inner polytopes (:meth:`_inner`): one QP whose every answer meets
        the exact rows; only when it is infeasible or its answer fails the exact check do
        the cutting planes below run.
        """
        if self._lead and self.inner:
            u = self._inner(H, f, A, b, x, h, tube, start)
            if u is not None:
                return u, 1, 1
            u, flag, count = self._exact_planes(H, f, A, b, x, xl, h, tube, start)
            return u, flag, count + 1
        return self._exact_planes(H, f, A, b, x, xl, h, tube, start)

    def _projected(self, A: np.ndarray, b: np.ndarray, x: np.ndarray, xl: list[float],
                   h: float, tube: TubeStep | None, start: np.ndarray) -> np.ndarray | None:
        """
        Return the step's optimum from the closed-form projection, or None (docs/safety.md §2).

        min |u − aim|² over the ball (12) and the pair rows (13) alone is the projection
        of numerics/geometry/ball_projection.py (n = 2, 3; at most MAX_ROWS rows); when
        its answer also meets containment (eq 14, at CONTAINMENT_LEVEL, knots included)
        it is the optimum of the whole problem (its feasible set is a subset of the
        projection's), and is kept as checked. None: no closed form, or containment
        binds (the cutting planes).
        """
        if not 2 <= len(xl) <= 3 or len(b) > MAX_ROWS:
            return None
        ul = project(start.tolist(), A.tolist(), b.tolist(), self.r)
        if ul is None:
            return None
        u = np.array(ul)
        if tube is not None and not self._inside(x, u, h, tube, xl, ul):
            return None
        self._checked = u
        return u

    def _inner(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
               x: np.ndarray, h: float, tube: TubeStep | None, start: np.ndarray
               ) -> np.ndarray | None:
        """
        Solve the step once on inner polytopes of its convex sets (docs/safety.md §4.1).

        The ball, each robust row's cone and each containment ellipsoid are replaced by
        the linear rows of numerics/safety/inner_polytope.py, oriented so that the polytopes are
        tight at the unconstrained minimiser ``start`` (the aim; for an ellipsoid, the
        aim's image in its whitened coordinates): every point of the rows meets the exact
        set, so one daqp QP gives an admissible command. The answer is still checked on
        the exact sets (ball and cones to 1e-9 of their terms, which the final scaling of
        :meth:`_solve` then makes exact; containment to CONTAINMENT_LEVEL); None when the
        QP fails or is infeasible, or the check fails.
        """
        n = len(start)
        if tube is not None and tube.knot_offsets is not None:
            return None     # a knot inside the step (rare): the exact planes take it
        G = canonical_rows(n)
        k = len(G)
        aim = start.tolist()
        R = _reflection(aim)
        GR = G @ np.array(R) if R is not None else G    # the rows of R P, tight at the aim
        blocks_A = [A.reshape(-1, n), GR]
        ball_b = self._inner_ball.get(k)
        if ball_b is None:
            ball_b = self._inner_ball[k] = np.full(k, self.r * (1.0 - INNER_ROOM))
        blocks_b = [b, ball_b]      # (I1): r R P ⊆ ball
        robust = self._robust
        if robust is not None and len(robust[1]):
            Ar, br, cr = robust
            # (I2): (a_j + c_j G_k) u ≤ b_j for every k implies a_j u + c_j |u| ≤ b_j
            blocks_A.append((cr[:, None, None] * GR[None, :, :] + Ar[:, None, :]).reshape(-1, n))
            rows, _, cs, rhs = self._lists()
            g1 = _ROW_SUMS.get(n)
            if g1 is None:
                # |v|₁ ≤ √n |v|₂, and |G_k|₂ is the same in every orientation
                g1 = _ROW_SUMS[n] = math.sqrt(n) * float(np.sqrt((G * G).sum(axis=1)).max())
            blocks_b.append(np.repeat([bj - INNER_ROOM * (abs(bj) + (sum(map(abs, a)) + cj * g1)
                                                          * self.r)
                                       for a, bj, cj in zip(rows, rhs, cs)], k))
        if tube is not None:
            # (I1) in each sample's whitened coordinates w = s_e W_e u + W_e (x − q_e):
            # G R_e (s_e W_e u + z_e) ≤ √level, R_e tight at the aim's image
            floats = tube._floats()
            xl = x.tolist()
            Ms, zs = [], []
            for e, s_e in enumerate((0.5 * h, h)):
                M, z = _sample_frame(floats[e * (n * n + n):(e + 1) * (n * n + n)], s_e, xl, aim)
                Ms.append(M)
                zs.append(z)
            blocks_A.append((G @ np.array(Ms)).reshape(-1, n))
            blocks_b.append((_SQRT_LEVEL * (1.0 - INNER_ROOM) - np.array(zs) @ G.T).ravel())
        A_all = np.concatenate(blocks_A)
        b_all = np.concatenate(blocks_b)
        u, _, flag, _ = daqp.solve(H, f, A_all, b_all, _lower(len(b_all)), primal_tol=PRIMAL_TOL)
        if flag not in _EXIT_OPTIMAL or not _finite(u):
            return None
        return u if self._inner_holds(u, x, h, tube) else None

    def _inner_holds(self, u: np.ndarray, x: np.ndarray, h: float, tube: TubeStep | None
                     ) -> bool:
        """
        Return whether an inner answer meets the exact sets (:meth:`_inner`'s check).

        |u| ≤ r (1 + 1e-9) and every robust row within 1e-9 of its terms (the final
        scaling makes them exact), containment at every sample ≤ CONTAINMENT_LEVEL (on
        floats with guards; numpy's levels within a guard).
        """
        ul = u.tolist()
        speed = math.sqrt(_square(ul))
        if not speed <= self.r * (1.0 + 1e-9):
            return False
        if self._robust is not None and len(self._robust[1]):
            rows, _, cs, rhs = self._lists()
            for row, cj, bj in zip(rows, cs, rhs):
                lhs = cj * speed
                size = abs(bj) + cj * speed
                for a, ua in zip(row, ul):
                    lhs += a * ua
                    size += abs(a * ua)
                if not lhs <= bj + 1e-9 * size:
                    return False
        if tube is None:
            return True
        xl = x.tolist()
        l0, g0, l1, g1 = _levels(xl, ul, h, tube)
        if l0 > CONTAINMENT_LEVEL - g0 or l1 > CONTAINMENT_LEVEL - g1:
            return max(self._containment(x, u, h, tube)) <= CONTAINMENT_LEVEL
        return tube.knot_offsets is None or bool(
            _knot_levels(x, u, tube).max() <= CONTAINMENT_LEVEL)

    def _exact_planes(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
                      x: np.ndarray, xl: list[float], h: float, tube: TubeStep | None,
                      start: np.ndarray) -> tuple[np.ndarray | None, int, int]:
        """Run the cutting planes of :meth:`_planes` on the exact sets (module docstring)."""
        n = len(xl)
        k = rows = len(b)
        A_all, b_all = A, b
        A_buf: np.ndarray | None = None
        b_buf: np.ndarray   # allocated together with A_buf, read only after it
        count = 0
        probe = start
        project = self.project and self._robust is None and H is _EYE.get(n)
        for _ in range(MAX_ROUNDS):
            cuts = self._violated(probe, x, xl, h, tube)
            if cuts is None and count:
                self._checked = probe
                return probe, 1, count
            if count == 1 and project:
                # the first QP did not settle it: the closed form, if it applies
                u = self._projected(A, b, x, xl, h, tube, start)
                if u is not None:
                    return u, 1, count      # (the closed form is no QP call)
            if cuts:
                if A_buf is None:
                    # room for every cut of every round: at most the ball and one per
                    # containment sample (midpoint, end, knots) each, and one per robust
                    # pair row (an aged or lead-point step)
                    per_round = 3 + (len(self._robust[1]) if self._robust is not None else 0)
                    if tube is not None and tube.knot_offsets is not None:
                        per_round += len(tube.knot_offsets)
                    A_buf = np.empty((k + per_round * MAX_ROUNDS, n))
                    b_buf = np.empty(k + per_round * MAX_ROUNDS)
                    A_buf[:k] = A
                    b_buf[:k] = b
                rows = _write_cuts(A_buf, b_buf, rows, cuts)
                A_all, b_all = A_buf[:rows], b_buf[:rows]
            if rows == 0:
                A_all, b_all = _NO_ROWS[n] if n in _NO_ROWS else (np.zeros((1, n)), np.ones(1))
            u, _, flag, _ = daqp.solve(H, f, A_all, b_all, _lower(len(b_all)),
                                       primal_tol=PRIMAL_TOL)
            count += 1
            if flag not in _EXIT_OPTIMAL:
                return None, int(flag), count
            if not _finite(u):
                return None, 0, count   # an "optimal" answer that is not a number: a failure
            probe = u
        if self._violated(probe, x, xl, h, tube) is None:
            self._checked = probe
            return probe, 1, count
        u, status = self._conic(H, f, A, b, x, h, tube)
        if u is None:
            return None, (_EXIT_INFEASIBLE if 'Infeasible' in status else 0), count + 1
        polished, solves = self._polish(H, f, A, b, x, xl, h, tube, u)
        return (u if polished is None else polished), 1, count + 1 + solves

    def _polish(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
                x: np.ndarray, xl: list[float], h: float, tube: TubeStep | None, u: np.ndarray
                ) -> tuple[np.ndarray | None, int]:
        """
        Refine the conic answer ``u`` (accurate to ~1e-8) to the cutting planes' accuracy.

        The supporting hyperplanes of the ball and the ellipsoids at ``u``'s radial points
        approximate those sets to second order near the optimum, so daqp on them lands
        within ~1e-16 of it; then the usual rounds. Returns (u or None, solves).
        """
        n = len(xl)
        cuts: list[_Cut] = [(u / math.sqrt(float(u @ u)), self.r)] if float(u @ u) > 0.0 else []
        if tube is not None:
            cuts += [self._containment_cut(x, u, h, tube, e)
                     for e, level in enumerate(self._containment(x, u, h, tube)) if level > 0.0]
        # room for the first cuts and every round's: the ball and one per containment
        # sample (midpoint, end, knots) each, and one per robust row
        per_round = 3 + (len(self._robust[1]) if self._robust is not None else 0)
        if tube is not None and tube.knot_offsets is not None:
            per_round += len(tube.knot_offsets)
        k = len(b)
        rows_buf = np.empty((k + per_round * (POLISH_ROUNDS + 1), n))
        rhs_buf = np.empty(len(rows_buf))
        rows_buf[:k] = A.reshape(-1, n)
        rhs_buf[:k] = b
        count = _write_cuts(rows_buf, rhs_buf, k, cuts)
        solves = 0
        best = None
        for _ in range(POLISH_ROUNDS):
            rows, rhs = rows_buf[:count], rhs_buf[:count]
            v, _, flag, _ = daqp.solve(H, f, rows, rhs, _lower(len(rhs)), primal_tol=PRIMAL_TOL)
            solves += 1
            if flag not in _EXIT_OPTIMAL or not _finite(v):
                # e.g. cycling on nearly parallel cuts: the last optimal iterate stands
                return best, solves
            best = v
            more = self._violated(v, x, xl, h, tube)
            if more is None:
                self._checked = v
                return v, solves
            count = _write_cuts(rows_buf, rhs_buf, count, more)
        # not settled to TOLERANCE (an ill-conditioned objective converges linearly): the
        # last iterate is still far closer than the conic answer; the final scaling makes
        # (12)-(13) exact and command() re-checks containment
        return v, solves

    def _conic(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
               x: np.ndarray, h: float, tube: TubeStep | None) -> tuple[np.ndarray | None, str]:
        """
        Solve the problem with the ball and the ellipsoids as second-order cones (clarabel).

        For steps the cutting planes did not settle within MAX_ROUNDS. Returns (u or None,
        solver status).
        """
        import clarabel     # and scipy.sparse with it: only when the planes did not settle

        n = len(x)
        k = len(b)
        samples = tube.samples(h) if tube is not None else None
        robust = self._robust
        cones = ([clarabel.NonnegativeConeT(k)] if k else []) + [clarabel.SecondOrderConeT(n + 1)]
        blocks = 1 + (len(samples[0]) if samples is not None else 0) + (
            len(robust[1]) if robust is not None else 0)
        # one block of n + 1 rows per cone: [0; −I] ≤ [r; 0] (the ball), then each sample's
        # [0; −s W] ≤ [√level; W (x − q)] and each robust row's [a_j; −c_j I] ≤ [b_j; 0]
        # (‖c_j u‖ ≤ b_j − a_jᵀu); zero entries are left out of the matrix (_csc)
        G = np.zeros((k + blocks * (n + 1), n))
        rhs = np.zeros(len(G))
        G[:k] = A
        rhs[:k] = b
        diagonal = np.arange(n)
        G[k + 1 + diagonal, diagonal] = -1.0
        rhs[k] = self.r
        row = k + n + 1
        if samples is not None:
            for s, q, W in zip(*samples):
                G[row + 1:row + 1 + n] = -s * W
                rhs[row] = np.sqrt(CONTAINMENT_LEVEL)
                rhs[row + 1:row + 1 + n] = W @ (x - q)
                cones.append(clarabel.SecondOrderConeT(n + 1))
                row += n + 1
        if robust is not None:
            for a_j, b_j, c_j in zip(*robust):
                G[row] = a_j
                G[row + 1 + diagonal, diagonal] = -c_j
                rhs[row] = b_j
                cones.append(clarabel.SecondOrderConeT(n + 1))
                row += n + 1
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        if H is _EYE.get(n):
            if n not in _UPPER_EYE:
                _UPPER_EYE[n] = _csc(np.triu(np.eye(n)))
            P = _UPPER_EYE[n]
        else:
            P = _csc(np.triu(H))
        solver = clarabel.DefaultSolver(P, f, _csc(G), rhs, cones, settings)
        result = solver.solve()
        status = str(result.status)
        if status not in ('Solved', 'AlmostSolved'):
            return None, status
        return np.array(result.x, dtype=float), status

    def _violated_cuts(self, u: np.ndarray, x: np.ndarray, h: float, tube: TubeStep | None
                       ) -> list[_Cut] | None:
        """Return the cuts of every set ``u`` violates by more than TOLERANCE (None: none)."""
        return self._violated(u, x, x.tolist(), h, tube)

    def _violated(self, u: np.ndarray, x: np.ndarray, xl: list[float], h: float,
                  tube: TubeStep | None) -> list[_Cut] | None:
        """
        :meth:`_violated_cuts` with ``x`` also as a list ``xl``.

        Which sets are violated is decided on floats (numpy's own expression when a level
        is within the guard of its bound); the cuts themselves are computed in numpy.
        """
        cuts = []
        ul = u.tolist()
        if self._robust is not None:
            cuts += self._robust_cuts(u, ul)
        u2 = _square(ul)
        if u2 > self._ball_above or (u2 >= self._ball_below
                                     and math.sqrt(_dot_self(u, ul, u2)) > self._ball):
            cuts.append(_ball_cut(u, ul, self.r))
        if tube is not None:
            l0, g0, l1, g1 = _levels(xl, ul, h, tube)
            if l0 > _CUT_LEVEL - g0 or l1 > _CUT_LEVEL - g1:
                exact = None
                for e, level, guard in ((0, l0, g0), (1, l1, g1)):
                    if level > _CUT_LEVEL + guard:
                        violated = True
                    elif level > _CUT_LEVEL - guard:
                        if exact is None:
                            exact = self._containment(x, u, h, tube)
                        violated = exact[e] > _CUT_LEVEL
                    else:
                        violated = False
                    if violated:
                        cuts.append(self._containment_cut(x, u, h, tube, e, xl, ul))
            if tube.knot_offsets is not None:
                for e, level in enumerate(_knot_levels(x, u, tube).tolist(), start=2):
                    if level > _CUT_LEVEL:
                        cuts.append(self._containment_cut(x, u, h, tube, e))
        return cuts or None

    def _lists(self) -> _Lists:
        """Return the robust rows being solved as lists (A, the cut bound, c, b), cached."""
        lists = self._robust_lists
        if lists is None:
            assert self._robust is not None   # called only while a step has robust rows
            A, b, c = self._robust
            bound = self._robust_bound
            if bound is None:
                bound = self._robust_bound = b + TOLERANCE * np.maximum(1.0, np.abs(b))
            lists = self._robust_lists = (A.tolist(), bound.tolist(), c.tolist(), b.tolist())
        return lists

    def _robust_cuts(self, u: np.ndarray, ul: list[float] | None = None
                     ) -> list[_Cut]:
        """
        Return the cuts (A_j + c_j u/|u|)ᵀv ≤ b_j of the robust rows ``u`` violates.

        In the rows' order. Which rows are violated is decided on floats (numpy's
        expression when a row is within the guard); the cuts are numpy's
        ``A[j] + c_j * (u / |u|)`` computed element by element on floats (the same IEEE
        operations, so the same bits).
        """
        assert self._robust is not None   # called only while a step has robust rows
        A, b, c = self._robust
        if not len(b):
            return []
        ul = u.tolist() if ul is None else ul
        u2 = _square(ul)
        bad: list[int] | None = None
        if u2 > 1e-200:     # far from underflow: numpy's |u| is not 0 either
            rows, bound_l, cs, _ = self._lists()
            bad = _cone_above(rows, bound_l, cs, ul, math.sqrt(u2))
            if bad is not None and not bad:
                return []
        speed = math.sqrt(float(u @ u))
        if bad is None:
            if speed == 0.0:
                return []
            bound = self._robust_bound
            if bound is None:
                bound = self._robust_bound = b + TOLERANCE * np.maximum(1.0, np.abs(b))
            bad = np.flatnonzero(A @ u + c * speed > bound).tolist()
            if not bad:
                return []
        rows, _, cs, rhs = self._lists()
        # numpy's A[j] + c_j (u / |u|), element by element on floats: the same operations
        units = [a / speed for a in ul]
        return [([a + cs[j] * e for a, e in zip(rows[j], units)], rhs[j]) for j in bad]

    def _robust_scale(self, u: np.ndarray) -> np.ndarray | None:
        """Scale u into the robust rows (a star set around 0), or None if rounding defeats it."""
        assert self._robust is not None   # called only while a step has robust rows
        A, b, c = self._robust
        if not len(b):
            return u
        rows, _, cs, rhs = self._lists()
        ul = u.tolist()
        u2 = _square(ul)
        if u2 > 1e-200 and _cone_above(rows, rhs, cs, ul, math.sqrt(u2)) == [] and min(rhs) >= 0.0:
            return u    # no row over: numpy's checks below would all pass u as it is
        speed = math.sqrt(float(u @ u))
        lhs = A @ u + c * speed
        if _count(b < 0.0):
            # a disturbance left rows with b < 0 (§6): they do not contain 0, so scaling
            # towards 0 cannot restore them; every row must hold as solved, within
            # 1e-7 of the row's terms (the solvers' tolerance on them), far inside the
            # Γ·1e-7 of LEAD_ROOM
            terms = np.abs(b) + (np.sqrt((A * A).sum(axis=1)) + c) * speed
            slack = TOLERANCE * np.maximum(1.0, np.abs(b)) + 1e-7 * terms
            return u if not _count(lhs > b + slack) else None
        over = lhs > b
        if _count(over):
            u = u * (float(np.min(b[over] / lhs[over])) * (1.0 - SPEED_ROOM))
            ul = u.tolist()
            u2 = _square(ul)
            if u2 > 1e-200 and _cone_above(rows, rhs, cs, ul, math.sqrt(u2)) == []:
                return u    # every scaled row at or below b, as numpy decides it
            lhs = A @ u + c * math.sqrt(float(u @ u))
        if self._lead and _count(lhs > b):
            # lead-point rows: a b ~1e-12 next to terms ~1e-5 leaves the scaled row a few
            # 1e-22 over by rounding alone; 1e-12 of the terms is far inside LEAD_ROOM
            terms = np.abs(b) + (np.sqrt((A * A).sum(axis=1)) + c) * math.sqrt(float(u @ u))
            return u if not _count(lhs > b + 1e-12 * terms) else None
        return u if not _count(lhs > b) else None

    def _into_star(self, u: np.ndarray, A: np.ndarray, b: np.ndarray,
                   lists: tuple[list[list[float]], list[float]] | None = None
                   ) -> np.ndarray | None:
        """
        Scale u by the largest λ ∈ [0, 1] that keeps |λu| ≤ r and A λu ≤ b.

        Both sets contain 0 when b ≥ 0, so this only undoes solver tolerances. A row with
        b < 0 (a pair already closer than γ) does not contain 0: it must hold as solved
        (to 1e-9 relative), else None. Checks allow the rounding of A u, which is far
        below the γ·1e-9 of SEPARATION_ROOM. ``lists``: A and b as lists, if at hand (an
        answer that needs no scaling is then recognised on floats).
        """
        lam = 1.0
        ul = u.tolist()
        u2 = _square(ul)
        if u2 >= self._star2:
            speed = math.sqrt(_dot_self(u, ul, u2))
            if speed > self._star:
                lam = self._star / speed
        if not len(b):
            return u if lam == 1.0 else lam * u   # 1.0 · u is u, bit for bit
        if lists is not None and self._rows_hold(lists[0], lists[1], ul):
            # no row above b as numpy decides it: u as it is, or scaled onto the ball
            if lam == 1.0:
                return u
            scaled = [lam * a for a in ul]      # numpy's lam * u, element by element
            if self._rows_hold(lists[0], lists[1], scaled):
                return np.array(scaled)     # numpy's A @ (lam u) ≤ b on every row too
        lhs = A @ u
        above = lhs > b
        if _count(above):
            over = above & (b >= 0.0)
            if _count(over):
                lam = min(lam, float(np.min(b[over] / lhs[over])) * (1.0 - SPEED_ROOM))
        elif lam == 1.0:
            return u
        u = lam * u
        lhs = A @ u
        if not _count(lhs > b):
            return u   # then also lhs ≤ b + slack below (slack ≥ 0)
        # rounding of A u (|A_j||u| ≫ |b_j| near the boundary), far inside SEPARATION_ROOM
        rounding = 1e-12 * (np.sqrt((A * A).sum(axis=1)) * math.sqrt(float(u @ u)) + np.abs(b))
        slack = np.where(b >= 0.0, rounding,
                         rounding + 1e-9 * np.abs(lhs) + 1e-12 * self.settings.gamma ** 2)
        if _count(lhs > b + slack):
            return None
        return u

    def _speed_ok(self, u: np.ndarray, ul: list[float]) -> bool:
        """Return |u|² ≤ r² as numpy's u @ u decides it."""
        u2 = _square(ul)
        if u2 <= self._r2 * (1.0 - 1e3 * _GUARD):
            return True
        if u2 > self._r2 * (1.0 + 1e3 * _GUARD):
            return False
        return float(u @ u) <= self._r2

    def command(self, X: np.ndarray, u_lq: np.ndarray, h: float, tube: TubeStep | None,
                margin: float | np.ndarray = 0.0) -> FilterResult:
        """
        Return the admissible command closest to ``u_lq`` (see the module docstring).

        The QP of docs/safety.md §2: minimise |u − u_lq|² over u with |u| ≤ r_i (eq 12), this
        member's half of every pair row of the exact sampled-data separation (eq 13), and
        containment at the step's samples (eq 14, relaxed and counted when it cannot be held
        with the others); a QP that fails gives u = 0.

        Parameters
        ----------
        X : ndarray, shape (m, n) or (mn,)
            The team's positions at the start of the step [plan units].
        u_lq : ndarray, shape (n,)
            This member's LQ command [plan units per unit plan time].
        h : float
            The step the command is held [plan time].
        tube : TubeStep or None
            Where containment is checked on this step (None: not enforced).
        margin : float or ndarray, shape (m,), optional
            The age of the positions [plan time; 0 in lockstep], or one age per member: with an
            age > 0 the pair rows are the robust ones of :meth:`robust_rows`.

        Returns
        -------
        FilterResult
            ``u`` (n,) the command to apply and what the filter did (active, relaxed, failed,
            solves).

        """
        if not isinstance(margin, float):
            if np.ndim(margin):
                if np.any(np.asarray(margin) > 0.0):
                    X = np.asarray(X, dtype=float).reshape(self._m, -1)
                    return self._aged_command(X, np.asarray(u_lq, dtype=float), float(h),
                                              tube, np.asarray(margin, dtype=float))
                margin = 0.0
            margin = float(margin)
        X = np.asarray(X, dtype=float).reshape(self._m, -1)
        u_lq = np.asarray(u_lq, dtype=float)
        h = float(h)   # a numpy scalar would make every float operation below slow
        x = X[self.index]
        ul, xl = u_lq.tolist(), x.tolist()
        n = len(ul)
        if margin > 0.0:
            return self._aged_command(X, u_lq, h, tube, margin)
        pairs = self._pairs_floats(X.tolist(), h, margin) if self._floats_ok(X, margin) else None
        hold: bool | None
        if pairs is None:
            A, b = self._pairs_numpy(X, h, margin)
            hold = not (len(b) and _count(A @ u_lq > b))
        else:
            A = None
            hold = self._rows_hold(*pairs, ul)
            if hold is None:
                A, b = self._arrays(*pairs, n)
                hold = not (len(b) and _count(A @ u_lq > b))
        admissible = (self._speed_ok(u_lq, ul) and hold
                      and (tube is None or self._inside(x, u_lq, h, tube, xl, ul)))
        if admissible:
            return _result(u_lq, False)
        if A is None:
            assert pairs is not None   # A is None only on the float path
            A, b = self._arrays(*pairs, n)
        return self._solve(X, u_lq, h, tube, A, b, x, xl, ul, pairs)

    def _solve(self, X: np.ndarray, u_lq: np.ndarray, h: float, tube: TubeStep | None,
               A: np.ndarray, b: np.ndarray, x: np.ndarray | None = None,
               xl: list[float] | None = None, ul: list[float] | None = None,
               lists: tuple[list[list[float]], list[float]] | None = None) -> FilterResult:
        """
        Solve the filter's QP of a step whose LQ command is not admissible.

        ``x``, ``xl``, ``ul``: the member's position (array and list) and ``u_lq`` as a
        list, if the caller has them already; ``lists`` the rows A, b as lists.
        """
        if x is None or xl is None or ul is None:
            x = X[self.index]
            ul, xl = u_lq.tolist(), x.tolist()
        n = len(ul)
        self._checked = None
        if self._right_hand and n >= 2:
            # u_lq + RIGHT_HAND_GAIN · (quarter turn of u_lq), element by element as numpy
            turned = [ul[0] + RIGHT_HAND_GAIN * ul[1], ul[1] + RIGHT_HAND_GAIN * -ul[0]]
            turned += [a + RIGHT_HAND_GAIN * 0.0 for a in ul[2:]]
            target = np.array(turned)
        elif self._right_hand:
            target = u_lq + RIGHT_HAND_GAIN * _right_turn(u_lq)
        else:
            target = u_lq
        u, flag, solves = self._planes(_EYE[n], -target, A, b, x, xl, h, tube, target)
        if self._circulate and u is not None:
            # deadlock: roundabout (numerics/safety/deadlock.py): only the aim changes
            for aim in circulation_aims(target, u_lq, u, A, b, None if self._robust is None
                                        else self._robust[2], self.r):
                v, flag_v, more = self._planes(_EYE[n], -aim, A, b, x, xl, h, tube, aim)
                solves += more
                if v is not None:
                    u, flag = v, flag_v
                    if not frozen(v, self.r):
                        break
            if self._robust is None:
                u = off_contacts(u, A, b)    # a slide along a contact is not scaled to 0
        relaxed = False
        if u is None and flag == _EXIT_INFEASIBLE and tube is not None:
            # containment cannot be held with (12)-(13): come as close into the tube as we can
            relaxed = True
            s, centers, whiten = tube.samples(h)
            H = tube._relax_hessian(h)
            offsets = np.einsum('eab,eb->ea', whiten, x - centers)
            f = 2.0 * np.einsum('eca,ec,e->a', whiten, offsets, s)
            u, flag, more = self._planes(H, f, A, b, x, xl, h, None, np.linalg.solve(H, -f))
            solves += more
        if u is not None:
            u = self._into_star(u, A, b, lists)
        if u is not None and self._robust is not None:
            u = self._robust_scale(u)
        if (u is not None and tube is not None and not relaxed and u is not self._checked
                and self._above_one(x, u, h, tube)):
            # (an answer the cutting planes checked is within CONTAINMENT_LEVEL + guard < 1)
            relaxed = True      # solver tolerances ate the containment room: say so
        if u is None:
            return _result(np.zeros(n), True, relaxed, True, solves)
        return _result(u, True, relaxed, False, solves)

    def lead_rows(self, P: np.ndarray, h: float, need: np.ndarray, delta: np.ndarray,
                  own_reach: float, push: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return member i's pair halves for lead points (docs/safety.md §6): A u + c|u| ≤ b.

        ``P`` (m, n): row i the member's own lead point predicted at the instant its
        command takes effect, the others' lead points as last measured. ``need`` (m,) the
        pair distance Γ_ij = γ + ρ_i + ρ_j; ``delta`` (m,) δ_ij, how far the true
        p_i − p_j can be from P_i − P_j beside i's own commanded motion at any instant
        the command is held; ``own_reach`` = r_i·H, that motion; ``push`` w_i, the
        member's own unknown disturbance. Row j,

            −2h d̂ᵀu + 2h δ|u| ≤ α max(low² − Γ², 0)/2 − 2h w_i (|d̂| + δ + r_i H),
            low = max(|d̂| − δ − r_i H, 0),

        implies 2h dᵀ(u + w_i) ≥ −α b/2 for the TRUE d(t) = p_i(t) − p_j(t) and
        b(t) = |d(t)|² − Γ² at every instant of the hold; the two halves add up to
        h b' ≥ −α b, whatever the instants each member switches at. Returns A, b, c as
        :meth:`robust_rows` (only the rows that can bind for |u| ≤ r_i).
        """
        P = np.asarray(P, dtype=float)
        h, own_reach, push = float(h), float(own_reach), float(push)
        if self._m <= FLOAT_PAIRS_MAX and 2 <= P.shape[1] <= 3:
            rows = self._lead_floats(P.tolist(), h, np.asarray(need, dtype=float).tolist(),
                                     np.asarray(delta, dtype=float).tolist(), own_reach, push)
            if rows is not None:
                return rows
        others = self.others
        d = P[self.index] - P[others]
        dist = np.sqrt((d * d).sum(axis=1))
        delta = np.asarray(delta, dtype=float)[others]
        room = np.asarray(need, dtype=float)[others] * (1.0 + LEAD_ROOM)
        low = np.maximum(dist - delta - own_reach, 0.0)
        b = self._half_rate * np.maximum(low * low - room * room, 0.0)
        if push:
            b = b - 2.0 * h * push * (dist + delta + own_reach)
        c = 2.0 * h * delta
        near = (2.0 * h * self.r) * (dist + delta) > b
        return (-2.0 * h) * d[near], b[near], c[near]

    def _lead_floats(self, Pl: list[list[float]], h: float, need: list[float],
                     delta: list[float], own_reach: float, push: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """
        :meth:`lead_rows` on Python floats (n = 2, 3); None if a number is not finite.

        The same numbers bit for bit: every step is one IEEE operation on the same
        operands as in numpy (|d|² summed left to right, as numpy sums 2–3 terms), and
        max(·, 0) is numpy's maximum for every finite operand (a −0 can only become a
        product's +0). A nan or inf goes to numpy (None).
        """
        i = self.index
        pi = Pl[i]
        n = len(pi)
        half = self._half_rate
        scale, rate_reach = -2.0 * h, 2.0 * h * self.r
        two_h, push_scale = 2.0 * h, 2.0 * h * push
        room_scale = 1.0 + LEAD_ROOM
        rows: list[list[float]] = []
        rhs: list[float] = []
        cs: list[float] = []
        check = 0.0
        cut2 = self._lead_cutoff(rate_reach, max(delta), max(max(need), -min(need)) * room_scale,
                                 own_reach, push) ** 2
        p0, p1, p2 = pi[0], pi[1], pi[2] if n == 3 else 0.0
        for j, pj in enumerate(Pl):
            if j == i:
                continue
            if n == 3:
                d0, d1, d2 = p0 - pj[0], p1 - pj[1], p2 - pj[2]
                dist2 = d0 * d0 + d1 * d1 + d2 * d2
            else:
                d0, d1 = p0 - pj[0], p1 - pj[1]
                dist2 = d0 * d0 + d1 * d1
            if dist2 > cut2:
                continue    # no row beyond the cutoff can be near (not nan: nan > x is False)
            dist = math.sqrt(dist2)
            dj = delta[j]
            room = need[j] * room_scale
            low = dist - dj - own_reach
            if low < 0.0:
                low = 0.0
            b = low * low - room * room
            if b < 0.0:
                b = 0.0
            b = half * b
            if push:
                b = b - push_scale * (dist + dj + own_reach)
            check += b + dist + dj   # nan or inf anywhere shows here
            if rate_reach * (dist + dj) > b:
                rows.append([scale * d0, scale * d1, scale * d2] if n == 3
                            else [scale * d0, scale * d1])
                rhs.append(b)
                cs.append(two_h * dj)
        if not math.isfinite(check):
            return None
        if not rows:
            return np.empty((0, n)), np.empty(0), np.empty(0)
        return np.array(rows), np.array(rhs), np.array(cs)

    def _lead_cutoff(self, reach: float, delta: float, room: float, own_reach: float,
                     push: float) -> float:
        """
        Return the distance beyond which no lead-point row can be near (inf: do not prune).

        ``delta`` and ``room`` bound every δ_ij and Γ_ij(1 + LEAD_ROOM) from above. With
        y = |d̂| − δ − r_i H ≥ 0 the row's b is at least α/2 (y² − Γ²) and it is near iff
        b < reach (|d̂| + δ) (reach = 2h r_i); that cannot hold once
        α/2 y² − reach y − α/2 Γ² − reach (2δ + r_i H) ≥ 0, i.e. beyond the larger root
        y*. Rows beyond (y* + δ + r_i H)(1 + 1e-6), far beyond rounding, are left out
        before the exact test. A disturbance (push > 0), a nan or inf: no pruning.
        """
        half = self._half_rate
        if not (push == 0.0 and half > 0.0 and reach >= 0.0 and delta >= 0.0
                and math.isfinite(delta + room + own_reach + reach)):
            return math.inf
        c = half * room * room + reach * (2.0 * delta + own_reach)
        y = (reach + math.sqrt(reach * reach + 4.0 * half * c)) / (2.0 * half)
        return (y + delta + own_reach) * (1.0 + 1e-6)

    def lead_command(self, P: np.ndarray, u_lq: np.ndarray, h: float, tube: TubeStep | None,
                     need: np.ndarray, delta: np.ndarray, own_reach: float, push: float = 0.0
                     ) -> FilterResult:
        """
        Return the admissible command of a lagging, late vehicle's lead point (§6).

        The rows are :meth:`lead_rows`; ``tube`` is checked at the lead point's
        prediction (the tube shrunk by ρ_i, sampled at the command's own midpoint and
        end). The fallback of a failed QP is u = 0, which for a lead point is the
        braking command: p' = u stops p, and x, within τ r of it, brakes towards it
        along the vehicle's lag (docs/safety.md §6).
        """
        P = np.asarray(P, dtype=float).reshape(self._m, -1)
        rows = self.lead_rows(P, float(h), need, delta, float(own_reach), float(push))
        self._lead = True
        try:
            return self._robust_command(P, np.asarray(u_lq, dtype=float), float(h), tube, rows)
        finally:
            self._lead = False

    def _aged_command(self, X: np.ndarray, u_lq: np.ndarray, h: float, tube: TubeStep | None,
                      age: float | np.ndarray) -> FilterResult:
        """:meth:`command` for positions up to ``age`` old (robust pair rows)."""
        return self._robust_command(X, u_lq, h, tube, self.robust_rows(X, h, age))

    def _robust_command(self, X: np.ndarray, u_lq: np.ndarray, h: float, tube: TubeStep | None,
                        rows: tuple[np.ndarray, np.ndarray, np.ndarray]) -> FilterResult:
        """:meth:`command` with the robust pair rows ``rows`` = (A, b, c): A u + c|u| ≤ b."""
        A, b, c = rows
        x = X[self.index]
        ul, xl = u_lq.tolist(), x.tolist()
        Al, bl, cl = A.tolist(), b.tolist(), c.tolist()
        if (self._robust_hold(u_lq, ul, A, b, c, Al, bl, cl)
                and (tube is None or self._inside(x, u_lq, h, tube, xl, ul))):
            return _result(u_lq, False)
        self._robust = (A, b, c)
        bound = self._robust_bound = b + TOLERANCE * np.maximum(1.0, np.abs(b))
        self._robust_lists = (Al, bound.tolist(), cl, bl)
        try:
            return self._solve(X, u_lq, h, tube, A, b, x, xl, ul, (Al, bl))
        finally:
            self._robust = self._robust_bound = self._robust_lists = None

    def _robust_hold(self, u: np.ndarray, ul: list[float], A: np.ndarray, b: np.ndarray,
                     c: np.ndarray, Al: list[list[float]], bl: list[float], cl: list[float]
                     ) -> bool:
        """
        Return |u| ≤ r and A u + c|u| ≤ b on every row, as numpy decides it.

        That is, ``speed <= r and not any(A @ u + c * speed > b)`` with speed =
        √(u·u) in numpy; decided on floats with guards, and by that expression itself
        when a number is within its guard.
        """
        u2 = _square(ul)
        if u2 <= self._r2 * (1.0 - 1e3 * _GUARD):
            fast = True
        elif u2 > self._r2 * (1.0 + 1e3 * _GUARD):
            return False
        else:
            fast = False
        if fast and u2 > 1e-200:
            above = _cone_above(Al, bl, cl, ul, math.sqrt(u2)) if bl else []
            if above is not None:
                return not above
        speed = math.sqrt(float(u @ u))
        return speed <= self.r and not (len(b) and _count(A @ u + c * speed > b))


class TeamSafety:
    """
    Every member's filter and the tube sampled for them: what ``simulate`` runs.

    A controller holds one :class:`SafetyFilter` and builds the same :class:`TubeSteps`
    from /team/tube (``TubeMessage.filter_steps``); this class only loops over the members.
    """

    def __init__(self, settings: FilterSettings, tube: TubeSteps,
                 catch_up: list[CatchUp] | None = None) -> None:
        """Build every member's filter (``tube`` from :func:`tube_steps`; ``catch_up`` each's)."""
        self.settings = settings
        self.filters = [SafetyFilter(i, settings) for i in range(len(settings.max_speeds))]
        self.tube = tube
        self.catch_up = catch_up
        """Every member's catch-up aim (numerics/safety/catch_up.py; None: the aim is ū_i)."""

    @classmethod
    def of_plan(cls, plan: Planned) -> TeamSafety:
        """Return the team's filters for ``plan`` (its scenario's safety block and tube)."""
        settings = FilterSettings.of_scenario(plan.scenario)
        return cls(settings, tube_steps(plan.gains.t, plan.tube),
                   catch_ups(settings.deadlock, plan.scenario.targets, plan.gains.t,
                             plan.gains, settings.gamma))

    def step(self, k: int) -> TubeStep:
        """Return where step ``k``'s containment is checked."""
        return self.tube.step(k)

    def team_command(self, k: int, X: np.ndarray, U_lq: np.ndarray, h: float,
                     log: FilterLog | None = None, margin: float = 0.0) -> np.ndarray:
        """
        Filter every member's LQ command of step ``k``, each from the same X_k; (m, n).

        ``margin``: the positions' age (plan time) the filters allow for, as a realtime
        controller does (0: exact positions, lockstep).
        """
        m = len(self.filters)
        X = np.asarray(X, dtype=float).reshape(m, -1)
        U_lq = np.asarray(U_lq, dtype=float).reshape(m, -1)
        tube = self.step(k)
        out = np.empty_like(U_lq)
        for i, member in enumerate(self.filters):
            start = time.perf_counter()
            if self.catch_up is None:
                result = member.command(X, U_lq[i], h, tube, margin)
            else:
                result = self.catch_up[i].command(
                    k, X[i], U_lq[i], lambda aim: member.command(X, aim, h, tube, margin), X)
            seconds = time.perf_counter() - start
            out[i] = result.u
            if log is not None:
                log.record(k, i, result, U_lq[i], seconds)
        return out
