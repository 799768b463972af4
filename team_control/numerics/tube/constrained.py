"""
Mode constrained: the tube of mode optimal (paper eq 16) under hard constraints.

The ellipsoid moves as in mode optimal (paper eqs 2–4, A, B, C, T constant, B and C
invertible),

    q' = A q + C v,        Q' = T Q + Q Tᵀ + B V Bᵀ,        q(t0) = q0, Q(t0) = Q0,

and Ψ (eq 16, the same weights and conventions as
:class:`team_control.numerics.tube.optimal.OptimalTube`; with ``volume_measure: trace``
the β terms weigh tr Q, the paper's Case 4) is minimised subject to

    Q(t) ⪰ ε I,   ⟨v, v⟩ ≤ μ²,  [V, V] ≤ υ²  (5),   λ₋² ≤ [Q, Q] (or tr Q) ≤ λ₊²  (6, 7),
    (q(θ), Q(θ)) ∈ M_σ  (15, ``terminal: hard``),
    dist(E(q(t), Q(t)), O_i(t)) ≥ clearance_i  for every obstacle (Case 2),
    and, with ``safety.filter: barrier``, the team-fit conditions (below).

**Transcription** (direct collocation of the flat outputs). The flight grid's points
t_{k_j}, k_j = round(j·steps/N), j = 0…N, are the nodes τ_j (every knot of the tube is
a control-step boundary). The decision variables are, at every node j ≥ 1, the centre
q_j and a lower-triangular factor L_j with

    Q_j = ε I + L_j L_jᵀ,     ε = max(min_eig, ρ_fit²)·(1 + 1e-9)  (ρ_fit below),

and between nodes q and Q are linear in t (s = (t − τ_j)/h_j ∈ [0, 1]):

    q(t) = (1 − s) q_j + s q_{j+1},        Q(t) = (1 − s) Q_j + s Q_{j+1}.

That *is* the tube (:class:`ConstrainedTube` evaluates exactly this at any t; its knots
are its ``breakpoints``). Q(t) ⪰ ε I holds at every t **by construction** (a convex
combination of matrices ⪰ εI), with no constraint row. The controls are what eqs 2–3
require of this path, v = C⁻¹(q' − A q), V = B⁻¹(Q' − T Q − Q Tᵀ) B⁻ᵀ, with q', Q'
the constant slopes of the interval: the dynamics hold exactly on the whole horizon
and there is no defect constraint. On each interval v and V are affine in s and Q is
affine; Ψ's integrands are quadratics in s, integrated exactly in the Bernstein basis
(the integral over [0, 1] is the mean of the coefficients).

**Constraints hold at every t** (so on the flight grid and between its points):

* eq 5, ⟨v, v⟩ ≤ μ² and [V, V] ≤ υ²: v, V affine, so |v|², [V, V] are convex in s:
  their values at both ends of each interval (one end when A = 0, resp. T = 0: then
  they are constant) — exact;
* eq 6, [Q, Q] ≤ λ₊² (or tr Q): convex (linear) in s, so at the nodes — exact;
* eq 7, [Q, Q] ≥ λ₋²: the three Bernstein coefficients |Q_j|², ⟨Q_j, Q_{j+1}⟩,
  |Q_{j+1}|² of the quadratic [Q(s), Q(s)] are ≥ λ₋² (sufficient: a polynomial lies
  above its smallest Bernstein coefficient); tr Q is linear: the nodes — exact;
* eq 15: |q_N − m_f|² + [Q_N − M, Q_N − M] ≤ σ² at the last node — exact;
* Q ⪰ min_eig I: by construction.

**Obstacles** (Case 2) are balls B(c(t), ρ) or ellipsoids E(c(t), S) whose centre moves
as c(t) = c + w (t − t0); the tube keeps ``clearance`` δ. For convex sets the distance
is a maximum over directions of the gap between support functions, so (with the
support function h_E(d) = qᵀd + √(dᵀQd) of E(q, Q)) the clearance holds at t when some
d with |d| ≤ 1 has

    G(d, t) = dᵀ(c(t) − q(t)) − √(dᵀQ(t)d) − √(dᵀSd) ≥ r       (S-term absent for a ball)

with r = ρ + δ for a ball and r = δ for an ellipsoid (then the slab between the two
supporting planes of normal d/|d| has width ≥ r/|d| ≥ r: *sufficient*, and exact at
each t for the best unit d — this is the separating-hyperplane form of the condition;
Kurzhanski's external approximation of E ⊕ B(r), the usual alternative, is its dual). One
decision direction d_j per interval and obstacle, 1/4 ≤ |d_j|² ≤ 1 (the lower bound
only keeps d away from 0, where the condition is vacuous when r = 0). The interval
condition is made linear in s: dᵀ(c − q) is linear in s, and √(x(s)),
x(s) = dᵀQ(s)d linear in s, is concave, so it lies below its tangent at the midpoint x_m:

    √x(s) ≤ √x_m + (x(s) − x_m) / (2√x_m),

and G(d, t) ≥ (a linear function of s) whose values at s = 0 and s = 1 are the two rows
(both ≥ r). Hence the clearance holds at every t of the interval (√ is evaluated as
√(x + δ_s²), δ_s = 1e-9, which only makes the rows stricter). Conservative by one
direction per interval and by the tangent's error (√x_a − √x_m)²/(2√x_m) = O(h²).

**Team fit** (with ``safety.filter: barrier``; team_control/numerics/safety/fit.py has the
checks ``plan`` runs). *Reach*: a member can stay inside iff max_speed ≥ R(t), the
fastest inward normal speed of the boundary, max over unit d of −ḣ(d),
ḣ(d) = q'ᵀd + dᵀQ'd / (2√(dᵀQd)). On an interval q' is constant and √(dᵀQ(s)d) is
concave in s, so its slope is smallest at s = 1: the shape part of R is largest at the
interval's end, ≤ max_d (dᵀQ_jd − dᵀQ_{j+1}d)⁺ / (2h√(dᵀQ_{j+1}d)). With a = |L_jᵀd|,
b = |L_{j+1}ᵀd|, g = |ΔLᵀd| ≥ a − b (ΔL = L_{j+1} − L_j) this is
(a − b)(a + b) / (2h√(ε + b²)) ≤ g (2b + g) / (2h√(ε + b²)) ≤ (g/h)(1 + g/(2√ε)), so

    (|Δq| + ‖ΔL‖_F (1 + ‖ΔL‖_F / (2√ε))) / h_j ≤ max_speed           (one row per interval)

is a sufficient condition for R(t) ≤ max_speed at every t (exact for a translating
ball; norms smoothed as √(x² + δ_s²)). It bounds the step excess of team_fit too
(e_k/h ≤ max R over the step). *Packing*: ρ_fit is the smallest radius (to 1e-6
relative, by bisection) of a ball in which team_fit's hexagonal / FCC lattice search
places m points at mutual distance γ; with ε ≥ ρ_fit², E(t) contains that ball at every
t, so the m members fit. Sufficient, and strict for a flat tube.

**Solving**: CasADi builds the NLP once per structure (dimension, intervals, which
bounds, obstacles by kind; the scenario's numbers are parameters) and IPOPT solves it
(exact Hessian, MUMPS). The cold starts are, first, the ways around the obstacles of
numerics/tube/detour.py (centre paths clear of every obstacle grown by its clearance + √ε,
one per side of each obstacle near the line, timed around the moving ones) with the
optimal (LQ) tube's shapes scaled down to the ball that clears the obstacles; then the
optimal tube of the same data (linear interpolation if that one is ill-posed), bent
around the obstacles; always L_j = chol(Q_j − εI). Up to :data:`WAYS_SOLVED` ways are
solved (mirror images skipped) and the cheapest tube kept; the bent LQ tube only when
no way gave one. A start's result counts when IPOPT converged, or when it stopped
otherwise but its iterate meets every row and passes tube_report's independent check on
the flight grid (it is then kept and ``notes`` says so).
``ConstrainedTube(..., warm_start=previous)`` starts from a
previous solution of the same structure, its multipliers included. Every inequality is
tightened by 1e-9 (relative) so that IPOPT's tolerances cannot leave the returned tube
outside a bound. What no tube can meet is refused before solving (:class:`ScenarioConflict`,
exit 2 on the command line, naming the field): Q(t0) below the packing floor, an obstacle
within its clearance of E(t0), an obstacle covering M_σ; and (:class:`TubeBlocked`, exit 3,
numerics/tube/blocking.py) a
target set out of reach at |v| ≤ μ, or — when the roadmap finds no way — static
obstacles that provably wall the start off from M_σ. When IPOPT fails (infeasible, iteration
limit, ...) the error is :class:`TubeInfeasible` (a NoSolution: exit 3), one line
with IPOPT's status and the constraint most violated at its last iterate, normalised by
its bound — the one most likely infeasible.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import hashlib
import math
import sys
import time
from typing import Any

import casadi as ca
import numpy as np

from team_control.errors import IllPosedError, ScenarioConflict, TubeBlocked, TubeInfeasible
from team_control.numerics.core.plain import plain_form
from team_control.numerics.geometry.ellipsoids import point_ellipsoid_distance
from team_control.numerics.geometry.packing import lattice_placement
from team_control.numerics.tube import blocking
from team_control.numerics.tube.detour import centre_guesses, path_clear
from team_control.numerics.tube.ellipsoid import Tube
from team_control.numerics.tube.obstacles import obstacle_separation
from team_control.numerics.tube.optimal import OptimalTube, PsiCost
from team_control.numerics.tube.rates import required_speed
from team_control.numerics.tube.report import ConstraintSummary, tube_report
from team_control.scenario import ConstrainedTubeSpec, Horizon, Obstacle, OptimalTubeSpec

SMOOTH = 1e-9
"""δ_s of the smoothed norms √(x² + δ_s²) (they only make the rows stricter)."""
FLOOR_MARGIN = 1e-9
"""ε = max(min_eig, ρ_fit²)·(1 + FLOOR_MARGIN): room for rounding in Q_j = εI + L_jL_jᵀ."""
TIGHTEN = 1e-9
"""Relative tightening of every inequality, room for IPOPT's tolerances."""
ACTIVE = 1e-6
"""A constraint is reported active when its NLP slack is below this, relative to its scale."""
FEASIBLE = 1e-7
"""Largest normalised violation accepted from IPOPT (after the tightening, ~1e-10 is usual)."""
PROGRESS_AFTER = 1.0
"""Seconds of solving before the progress line appears (on a terminal)."""
NORMAL_RANGE = (0.25, 1.0)
"""Range of |d|² of the separating directions (|d| ≤ 1 makes the rows sufficient)."""
IPOPT_OPTIONS = {
    'ipopt.tol': 1e-8,
    'ipopt.constr_viol_tol': 1e-10,
    'ipopt.acceptable_tol': 1e-6,
    'ipopt.acceptable_constr_viol_tol': 1e-9,
    'ipopt.max_iter': 500,
    'ipopt.print_level': 0,
    'ipopt.sb': 'yes',
}
WARM_OPTIONS = {
    'ipopt.warm_start_init_point': 'yes',
    'ipopt.warm_start_bound_push': 1e-6,
    'ipopt.warm_start_slack_bound_push': 1e-6,
    'ipopt.warm_start_mult_bound_push': 1e-6,
    'ipopt.mu_init': 1e-5,
}
ACCEPTED = ('Solve_Succeeded', 'Solved_To_Acceptable_Level')
WAYS_SOLVED = 3
"""At most this many ways around are solved (detour.py returns them shortest first)."""
SAME_LENGTH = 1e-6
"""A way around as long as one already solved (to this, relative) is its mirror image: skipped."""
LQ_CLEAR = 'the LQ tube, clear of every obstacle'
"""The start label of an LQ tube whose centre clears every grown obstacle (solved first)."""

Progress = Callable[[int, float, float, float], None]
"""progress(iteration, objective, infeasibility, elapsed seconds) after every IPOPT iteration."""


# --------------------------------------------------------------------------- small algebra

def tril_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Row and column indices of the entries of a lower-triangular n × n factor (row-major).

    Parameters
    ----------
    n : int
        The factor's size.

    Returns
    -------
    rows, cols : ndarray of int, shape (n(n+1)/2,)
        ``np.tril_indices(n)``.

    """
    return np.tril_indices(n)


def tril_matrix(entries: np.ndarray, n: int) -> np.ndarray:
    """
    Return lower-triangular L (..., n, n) from its entries (..., n(n+1)/2), row-major.

    Parameters
    ----------
    entries : array_like, shape (..., n(n+1)/2)
        The entries in :func:`tril_indices` order.
    n : int
        The factor's size.

    Returns
    -------
    ndarray, shape (..., n, n)
        L, zero above the diagonal.

    """
    entries = np.asarray(entries, dtype=float)
    L = np.zeros(entries.shape[:-1] + (n, n))
    rows, cols = tril_indices(n)
    L[..., rows, cols] = entries
    return L


def tril_entries(L: np.ndarray) -> np.ndarray:
    """
    Return the lower-triangular entries (..., n(n+1)/2) of L (..., n, n), row-major.

    Parameters
    ----------
    L : array_like, shape (..., n, n)
        Any square stack (the part above the diagonal is not read).

    Returns
    -------
    ndarray, shape (..., n(n+1)/2)
        The entries in :func:`tril_indices` order (the inverse of :func:`tril_matrix`).

    """
    L = np.asarray(L, dtype=float)
    rows, cols = tril_indices(L.shape[-1])
    return L[..., rows, cols]


def _ca_tril(entries: ca.SX, n: int) -> ca.SX:
    """Lower-triangular n × n SX matrix from its entries (row-major)."""
    L = ca.SX.zeros(n, n)
    rows, cols = tril_indices(n)
    for k, (i, j) in enumerate(zip(rows, cols)):
        L[int(i), int(j)] = entries[k]
    return L


def _inner(X: ca.SX, Y: ca.SX) -> ca.SX:
    return ca.sum1(ca.sum2(X * Y))


def _bernstein_product(a: list[ca.SX], b: list[ca.SX],
                       inner: Callable[[ca.SX, ca.SX], ca.SX]) -> list[ca.SX | int]:
    """Bernstein coefficients of the product of two polynomials of degrees len − 1."""
    p, r = len(a) - 1, len(b) - 1
    out: list[ca.SX | int] = []
    for k in range(p + r + 1):
        total: ca.SX | int = 0
        for i in range(max(0, k - r), min(p, k) + 1):
            total = total + (math.comb(p, i) * math.comb(r, k - i) / math.comb(p + r, k)
                             * inner(a[i], b[k - i]))
        out.append(total)
    return out


def _mean(values: list[ca.SX | int]) -> ca.SX | float:
    total: ca.SX | int = 0
    for v in values:
        total = total + v
    return total / len(values)


def _norm_smooth(x: ca.SX) -> ca.SX:
    return ca.sqrt(ca.sumsqr(x) + SMOOTH ** 2)


def floor_factor(Q: np.ndarray, eps: float, lift: float = 1e-3) -> np.ndarray:
    """
    Return L (T, n, n), lower triangular, with ε I + L Lᵀ ≈ Q (T, n, n).

    Eigenvalues of Q below ε(1 + ``lift``) are raised to it first, so that Q − εI is
    positive definite and has a Cholesky factor.

    Parameters
    ----------
    Q : array_like, shape (..., n, n)
        Shape matrices (symmetrised first) [plan units²], e.g. (T, n, n).
    eps : float
        ε, the floor of Q(t) ⪰ εI [plan units²].
    lift : float, optional
        The relative lift of the eigenvalues below ε.

    Returns
    -------
    ndarray, shape (..., n, n)
        L; ε I + L Lᵀ = Q exactly for every Q whose eigenvalues all reach ε(1 + ``lift``).

    """
    Q = 0.5 * (np.asarray(Q, dtype=float) + np.swapaxes(np.asarray(Q, dtype=float), -1, -2))
    e, U = np.linalg.eigh(Q)
    e = np.maximum(e, eps * (1.0 + lift)) - eps
    return np.linalg.cholesky(np.einsum('...ij,...j,...kj->...ik', U, e, U))


# --------------------------------------------------------------------------- packing radius

def packing_radius(n: int, m: int, gamma: float) -> float:
    """
    Smallest radius (1e-6 relative) of a ball in which team_fit's lattice search puts m points.

    The points are at mutual distance ≥ γ (geometry.packing.lattice_placement); 0 when m ≤ 1 or
    γ = 0. Bisection between the necessary packing bound and a radius that works.

    Parameters
    ----------
    n : int
        The dimension (2 or 3).
    m : int
        The number of members.
    gamma : float
        γ, the members' least mutual distance [plan units].

    Returns
    -------
    float
        ρ_fit [plan units].

    """
    if m <= 1 or gamma <= 0:
        return 0.0

    def fits(radius: float) -> bool:
        return len(lattice_placement(radius ** 2 * np.eye(n), gamma, m)) >= m

    lo, hi = 0.0, 0.5 * gamma
    while not fits(hi):
        lo, hi = hi, 1.5 * hi
    for _ in range(60):
        if hi - lo <= 1e-6 * hi:
            break
        mid = 0.5 * (lo + hi)
        if fits(mid):
            hi = mid
        else:
            lo = mid
    return hi


# --------------------------------------------------------------------------- structure

@dataclass(frozen=True)
class _Structure:
    """What fixes the NLP's shape (the numbers are parameters)."""

    n: int
    N: int
    mu: bool
    upsilon: bool
    lower: bool
    upper: bool
    trace: bool
    terminal: bool
    reach: bool
    obstacles: tuple[str, ...]
    linear_v: bool
    """A = 0: v constant on each interval."""
    linear_V: bool
    """T = 0: V constant on each interval."""


@dataclass
class _Group:
    """A block of constraints g[start:stop] (each row's scale), for reports and failures."""

    name: str
    label: str
    start: int
    stop: int
    times: np.ndarray
    scale: np.ndarray
    auxiliary: bool = False
    """Rows of the formulation (the separating directions' norms), not constraints of the tube."""


class _Params:
    """Named blocks of the NLP's parameter vector."""

    def __init__(self) -> None:
        self.blocks: list[tuple[str, int]] = []

    def add(self, name: str, size: int) -> None:
        self.blocks.append((name, int(size)))

    @property
    def size(self) -> int:
        return sum(size for _, size in self.blocks)

    def split(self, p: ca.MX) -> dict[str, ca.MX]:
        out: dict[str, ca.MX] = {}
        k = 0
        for name, size in self.blocks:
            out[name] = p[k:k + size]
            k += size
        return out

    def vector(self, values: dict[str, Any]) -> np.ndarray:
        return np.concatenate([np.ravel(np.asarray(values[name], dtype=float)).reshape(size)
                               for name, size in self.blocks])


class _NLP:
    """The transcribed problem of one structure: CasADi functions and IPOPT solvers."""

    def __init__(self, s: _Structure) -> None:
        self.s = s
        n, N = s.n, s.N
        nl = n * (n + 1) // 2
        self.nl = nl
        params = _Params()
        for name, size in (('eps', 1), ('A', n * n), ('T', n * n), ('Binv', n * n),
                           ('Cinv', n * n), ('alpha1', 1), ('alpha2', 1), ('beta', 1),
                           ('Dc', n * n), ('Ds', n * n), ('mf', n), ('M', n * n),
                           ('q0', n), ('l0', nl), ('t', N + 1), ('t0', 1)):
            params.add(name, size)
        for k, kind in enumerate(s.obstacles):
            for name, size in (('c', n), ('w', n), ('r', 1)):
                params.add(f'o{k}_{name}', size)
            if kind == 'ellipsoid':
                params.add(f'o{k}_S', n * n)
        self.params = params
        P = ca.MX.sym('p', params.size)
        pp = params.split(P)

        # ------------------------------------------------------------ one interval
        qa, qb = ca.SX.sym('qa', n), ca.SX.sym('qb', n)
        la, lb = ca.SX.sym('la', nl), ca.SX.sym('lb', nl)
        h, eps = ca.SX.sym('h'), ca.SX.sym('eps')
        A, T, Binv, Cinv = (ca.reshape(ca.SX.sym(name, n * n), n, n)
                            for name in ('A', 'T', 'Binv', 'Cinv'))
        a1, a2, beta = ca.SX.sym('a1'), ca.SX.sym('a2'), ca.SX.sym('beta')
        I = ca.SX.eye(n)  # noqa: E741 - the identity, as in the paper
        La, Lb = _ca_tril(la, n), _ca_tril(lb, n)
        Qa = eps * I + ca.mtimes(La, La.T)
        Qb = eps * I + ca.mtimes(Lb, Lb.T)
        dq, dQ = (qb - qa) / h, (Qb - Qa) / h
        ends = [(qa, Qa), (qb, Qb)]
        v = [ca.mtimes(Cinv, dq - ca.mtimes(A, x)) for x, _ in ends[:1 if s.linear_v else 2]]
        V = [ca.mtimes([Binv, dQ - ca.mtimes(T, X) - ca.mtimes(X, T.T), Binv.T])
             for _, X in ends[:1 if s.linear_V else 2]]
        cost = a1 * h * _mean(_bernstein_product(v, v, ca.dot))
        cost = cost + a2 * h * _mean(_bernstein_product(V, V, _inner))
        if s.trace:
            cost = cost + beta * h * 0.5 * (ca.trace(Qa) + ca.trace(Qb))
        else:
            cost = cost + beta * h * _mean(_bernstein_product([Qa, Qb], [Qa, Qb], _inner))
        outs = {
            'cost': cost,
            'center_speed': ca.vertcat(*[ca.sumsqr(x) for x in v]),
            'shape_rate': ca.vertcat(*[ca.sumsqr(X) for X in V]),
            # the middle Bernstein coefficient of the quadratic [Q(s), Q(s)]
            'size_inner': _inner(Qa, Qb),
            'measure': ca.trace(Qb) if s.trace else ca.sumsqr(Qb),
        }
        ca_, cb_ = ca.SX.sym('reach_a'), ca.SX.sym('reach_b')
        if s.reach:
            # a ≥ |Δq|, b ≥ ‖ΔL‖_F as smooth rows |Δq|² ≤ a², ‖ΔL‖² ≤ b² (a, b ≥ 0):
            # |x| itself has no bounded Hessian where x = 0 (a shape that does not change)
            outs['reach'] = (ca_ + cb_ * (1 + cb_ / (2 * ca.sqrt(eps)))) / h
            outs['reach_center'] = ca.sumsqr(qb - qa) - ca_ * ca_
            outs['reach_factor'] = ca.sumsqr(lb - la) - cb_ * cb_
        ins = [qa, la, qb, lb, h, eps, ca.vec(A), ca.vec(T), ca.vec(Binv), ca.vec(Cinv),
               a1, a2, beta, ca_, cb_]
        self.out_names = list(outs)
        self.interval = ca.Function('interval', ins, list(outs.values()))

        # ------------------------------------------------------------ obstacles
        ta, tb, t0, r = (ca.SX.sym(name) for name in ('ta', 'tb', 't0', 'r'))
        c, w, d = ca.SX.sym('c', n), ca.SX.sym('w', n), ca.SX.sym('d', n)
        xa = ca.mtimes([d.T, Qa, d])
        xb = ca.mtimes([d.T, Qb, d])
        root = ca.sqrt(0.5 * (xa + xb) + SMOOTH ** 2)
        # tangent of √ at the midpoint: an upper bound of √(dᵀQ(s)d), linear in s
        upper_a = root + (xa - xb) / (4 * root)
        upper_b = root + (xb - xa) / (4 * root)
        gap_a = ca.dot(d, c + w * (ta - t0) - qa) - upper_a - r
        gap_b = ca.dot(d, c + w * (tb - t0) - qb) - upper_b - r
        self.obstacle_fns: dict[str, ca.Function] = {}
        for kind in ('sphere', 'ellipsoid'):
            extra: ca.SX | int = 0
            inputs: list[ca.SX] = []
            if kind == 'ellipsoid':
                S = ca.reshape(ca.SX.sym('S', n * n), n, n)
                extra = ca.sqrt(ca.mtimes([d.T, S, d]) + SMOOTH ** 2)
                inputs = [ca.vec(S)]
            self.obstacle_fns[kind] = ca.Function(
                f'obstacle_{kind}', [qa, la, qb, lb, eps, ta, tb, t0, c, w, r, d, *inputs],
                [ca.vertcat(gap_a - extra, gap_b - extra), ca.sumsqr(d)])

        # ------------------------------------------------------------ assemble
        nq, nL, nd = n * N, nl * N, n * N
        nr = 2 * N if s.reach else 0
        n_x = nq + nL + nr + nd * len(s.obstacles)
        X = ca.MX.sym('x', n_x)
        qn_all = ca.reshape(X[:nq], n, N)
        ln_all = ca.reshape(X[nq:nq + nL], nl, N)
        q_a = ca.horzcat(pp['q0'], qn_all[:, :N - 1])
        l_a = ca.horzcat(pp['l0'], ln_all[:, :N - 1])
        times = pp['t']
        h_all = (times[1:] - times[:N]).T
        shared = [pp['eps'], pp['A'], pp['T'], pp['Binv'], pp['Cinv'], pp['alpha1'],
                  pp['alpha2'], pp['beta']]
        if s.reach:
            reach_ab = ca.reshape(X[nq + nL:nq + nL + nr], 2, N)
            reach_a, reach_b = reach_ab[0, :], reach_ab[1, :]
        else:
            reach_a = reach_b = ca.MX.zeros(1, N)
        self.reach_slice = slice(nq + nL, nq + nL + nr)
        mapped = dict(zip(self.out_names, self.interval.map(N)(
            q_a, l_a, qn_all, ln_all, h_all, *shared, reach_a, reach_b)))
        J = ca.sum2(mapped['cost'])
        qN, lN = qn_all[:, N - 1], ln_all[:, N - 1]
        LN = ca.MX.zeros(n, n)
        rows, cols = tril_indices(n)
        for k, (i, j) in enumerate(zip(rows, cols)):
            LN[int(i), int(j)] = lN[k]
        QN = pp['eps'] * ca.MX.eye(n) + ca.mtimes(LN, LN.T)
        Dc, Ds, M = (ca.reshape(pp[name], n, n) for name in ('Dc', 'Ds', 'M'))
        dqN, dQN = qN - pp['mf'], QN - M
        J = J + ca.mtimes([dqN.T, Dc, dqN]) + ca.trace(ca.mtimes([dQN, Ds, dQN]))

        g: list[ca.MX] = []
        self.layout: list[tuple[str, int]] = []

        def add(name: str, expr: ca.MX) -> None:
            self.layout.append((name, int(expr.numel())))
            g.append(ca.vec(expr))

        if s.mu:
            add('center_speed', mapped['center_speed'])
        if s.upsilon:
            add('shape_rate', mapped['shape_rate'])
        if s.lower or s.upper:
            add('size_nodes', mapped['measure'])
        if s.lower and not s.trace:
            add('size_inner', mapped['size_inner'])
        if s.terminal:
            add('target', ca.sumsqr(dqN) + ca.sumsqr(dQN))
        if s.reach:
            add('reach', mapped['reach'])
            add('reach_center', mapped['reach_center'])
            add('reach_factor', mapped['reach_factor'])
        offset = nq + nL + nr
        self.direction_slices: list[slice] = []
        for k, kind in enumerate(s.obstacles):
            d_all = ca.reshape(X[offset:offset + nd], n, N)
            self.direction_slices.append(slice(offset, offset + nd))
            offset += nd
            args = [q_a, l_a, qn_all, ln_all, pp['eps'], times[:N].T, times[1:].T, pp['t0'],
                    pp[f'o{k}_c'], pp[f'o{k}_w'], pp[f'o{k}_r'], d_all]
            if kind == 'ellipsoid':
                args.append(pp[f'o{k}_S'])
            gaps, norms = self.obstacle_fns[kind].map(N)(*args)
            add(f'obstacle{k}', gaps)
            add(f'normal{k}', norms)
        self.n_x = n_x
        self.lbx = np.full(n_x, -np.inf)
        self.lbx[self.reach_slice] = 0.0
        self.g = ca.vertcat(*g)
        self.n_g = int(self.g.numel())
        # every row is divided by its scale (a parameter): IPOPT's barrier then sees O(1) slacks
        G = ca.MX.sym('row_scale', self.n_g)
        self.nlp = {'x': X, 'p': ca.vertcat(P, G), 'f': J, 'g': self.g * G}
        self.functions = ca.Function('nlp_fg', [X, P], [J, self.g])
        self._solvers: dict[bool, ca.Function] = {}
        self.callback: _Callback | None = None

    def solver(self, warm: bool) -> ca.Function:
        """Return IPOPT on this NLP (built on first use; ``warm`` takes warm-start options)."""
        if warm not in self._solvers:
            if self.callback is None:
                self.callback = _Callback(self.n_x, self.n_g, self.params.size + self.n_g)
            options: dict[str, Any] = {'expand': True, 'print_time': False,
                                       'iteration_callback': self.callback, **IPOPT_OPTIONS}
            if warm:
                options.update(WARM_OPTIONS)
            self._solvers[warm] = ca.nlpsol('tube', 'ipopt', self.nlp, options)
        return self._solvers[warm]


class _Callback(ca.Callback):
    """IPOPT iteration callback: counts iterations and forwards them to a progress function."""

    def __init__(self, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.np_ = nx, ng, np_
        self.target: Callable[[int, float, float], None] | None = None
        self.iterations = 0
        self.construct('tube_progress', {})

    def get_n_in(self) -> int:  # noqa: D102 - CasADi hook
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:  # noqa: D102 - CasADi hook
        return 1

    def get_name_in(self, i: int) -> str:  # noqa: D102 - CasADi hook
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:  # noqa: D102 - CasADi hook
        return 'ret'

    def get_sparsity_in(self, i: int) -> ca.Sparsity:  # noqa: D102 - CasADi hook
        name = ca.nlpsol_out(i)
        if name == 'f':
            return ca.Sparsity.scalar()
        if name in ('x', 'lam_x'):
            return ca.Sparsity.dense(self.nx)
        if name in ('g', 'lam_g'):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg: Sequence[ca.DM]) -> list[int]:  # noqa: D102, A003 - CasADi hook
        self.iterations += 1
        if self.target is not None:
            self.target(self.iterations, float(arg[1]), 0.0)
        return [0]


_NLPS: dict[_Structure, _NLP] = {}
_TUBES: dict[str, 'ConstrainedTube'] = {}
CACHE_TUBES = 16


def _nlp(structure: _Structure) -> _NLP:
    if structure not in _NLPS:
        _NLPS[structure] = _NLP(structure)
    return _NLPS[structure]


# --------------------------------------------------------------------------- the tube

def node_indices(steps: int, intervals: int) -> np.ndarray:
    """
    Return the grid indices of the nodes: round(j·steps/N), j = 0 … N (increasing).

    Parameters
    ----------
    steps : int
        Control steps of the flight grid.
    intervals : int
        N, the tube's intervals.

    Returns
    -------
    ndarray of int, shape (N + 1,)
        From 0 to ``steps``.

    Raises
    ------
    ValueError
        ``intervals`` is not in [1, steps].

    """
    if not 1 <= intervals <= steps:
        raise ValueError(f'intervals must be in [1, {steps}], got {intervals}')
    return np.round(np.arange(intervals + 1) * steps / intervals).astype(int)


@dataclass(frozen=True)
class Attempt:
    """One IPOPT solve from one start: what it returned and what became of it."""

    label: str
    status: str
    iterations: int
    seconds: float
    cost: float
    verdict: str
    """'converged', 'accepted: ...' (not converged, checked on the grid) or 'failed'."""


@dataclass
class Solution:
    """What IPOPT returned, for reports, warm starts and the dual bound."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    g: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    p: np.ndarray
    status: str
    iterations: int
    build_seconds: float
    solve_seconds: float
    groups: list[_Group] = field(default_factory=list)


class ConstrainedTube(PsiCost):
    """
    ``mode: constrained``: the tube of Ψ (eq 16) under hard constraints (module docstring).

    Build with ``ConstrainedTube(spec, t0, θ, steps)`` (or :func:`build_tube`). The tube is
    the transcription's interpolant itself: q and Q linear between the nodes, where
    Q_j = εI + L_jL_jᵀ (so Q(t) ⪰ εI at every t).
    ``cost`` is Ψ without the constant terms (as :class:`OptimalTube.cost`),
    ``cost_with_constants`` with them; ``summary`` lists every constraint group with
    its NLP margin, activity and multiplier; ``solution`` holds IPOPT's answer.
    """

    solution: Solution
    spec: ConstrainedTubeSpec

    def __init__(self, spec: ConstrainedTubeSpec, t0: float, theta: float, steps: int,
                 warm_start: ConstrainedTube | None = None,
                 progress: Progress | None = None, guesses: str = 'around') -> None:
        """
        Solve the NLP (ScenarioConflict for what no tube can meet, TubeInfeasible on failure).

        ``guesses``: ``around`` (the ways around, then the bent LQ tube) or ``legacy`` (only
        the bent LQ tube, solved once, IPOPT's verdict final: the former behaviour, kept
        as bench/tube.py's baseline).
        """
        if guesses not in ('around', 'legacy'):
            raise ValueError(f'guesses must be around or legacy, got {guesses!r}')
        self.guesses = guesses
        self.spec = spec
        n = int(np.asarray(spec.center).shape[0])
        self.dimension = n
        self.t0, self.theta = float(t0), float(theta)
        self.steps = int(steps)
        grid = Horizon(t0, theta, steps).grid
        self.node_index = node_indices(steps, spec.intervals)
        self.node_t = grid[self.node_index]
        self.breakpoints = self.node_t[1:-1].copy()
        self.A, self.B, self.C, self.T = (np.asarray(X, dtype=float)
                                          for X in (spec.A, spec.B, spec.C, spec.T))
        self.Binv, self.Cinv = np.linalg.inv(self.B), np.linalg.inv(self.C)
        team = spec.team
        self.fit_radius = (packing_radius(n, team.members, team.gamma) if team is not None
                           else 0.0)
        self.eps = max(float(spec.min_eig), self.fit_radius ** 2) * (1.0 + FLOOR_MARGIN)
        self.max_speed = (team.max_speed if team is not None and math.isfinite(team.max_speed)
                          else None)
        _precheck(self)
        self.structure = _Structure(
            n=n, N=int(spec.intervals), mu=spec.bounds.mu is not None,
            upsilon=spec.bounds.upsilon is not None,
            lower=spec.bounds.lambda_minus is not None,
            upper=spec.bounds.lambda_plus is not None,
            trace=spec.volume_measure == 'trace', terminal=spec.terminal == 'hard',
            reach=self.max_speed is not None,
            obstacles=tuple(o.kind for o in spec.obstacles),
            linear_v=not np.any(self.A), linear_V=not np.any(self.T))
        self.ways: list[np.ndarray] | None = None
        """The centre paths around the obstacles (tube/detour.py); None with a warm start."""
        if spec.obstacles and warm_start is None and guesses == 'around':

            self.ways = centre_guesses(
                np.asarray(spec.center, dtype=float), np.asarray(spec.target.center, dtype=float),
                spec.obstacles, math.sqrt(self.eps), self.node_t, self.guess_speed(), self.t0,
                roomy=self.roomy_radius())
            if not self.ways:
                _blocked(self, walls=True)
        self._solve(warm_start, progress)

    # ---------------------------------------------------------------- evaluation
    def _segment(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        j = np.clip(np.searchsorted(self.node_t, t, side='right') - 1, 0, len(self.node_t) - 2)
        h = self.node_t[j + 1] - self.node_t[j]
        return j, (t - self.node_t[j]) / h

    def _pieces(self, t: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        j, s = self._segment(t)
        h = self.node_t[j + 1] - self.node_t[j]
        dq = (self.node_q[j + 1] - self.node_q[j]) / h[:, None]
        dQ = (self.node_Q[j + 1] - self.node_Q[j]) / h[:, None, None]
        q = self.node_q[j] + s[:, None] * (self.node_q[j + 1] - self.node_q[j])
        Q = self.node_Q[j] + s[:, None, None] * (self.node_Q[j + 1] - self.node_Q[j])
        return q, Q, dq, dQ

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return q(t) (T, n) and Q(t) (T, n, n): linear between nodes."""
        q, Q, _, _ = self._pieces(t)
        return q, Q

    def controls(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return v = C⁻¹(q' − Aq) and V = B⁻¹(Q' − TQ − QTᵀ)B⁻ᵀ (right derivative at a knot)."""
        q, Q, dq, dQ = self._pieces(t)
        v = (dq - q @ self.A.T) @ self.Cinv.T
        TQ = self.T @ Q
        V = self.Binv @ (dQ - TQ - np.swapaxes(TQ, 1, 2)) @ self.Binv.T
        return v, 0.5 * (V + np.swapaxes(V, 1, 2))

    def rates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return q'(t) and Q'(t) of the interpolant (right derivative at a knot)."""
        _, _, dq, dQ = self._pieces(t)
        return dq, dQ

    # ---------------------------------------------------------------- solving
    def _parameters(self) -> dict[str, Any]:
        spec = self.spec
        w = spec.weights
        values = {
            'eps': self.eps, 'A': self.A.T, 'T': self.T.T, 'Binv': self.Binv.T,
            'Cinv': self.Cinv.T, 'alpha1': w.alpha1, 'alpha2': w.alpha2,
            'beta': (w.beta2 - w.beta1), 'Dc': np.asarray(w.D_center).T,
            'Ds': np.asarray(w.D_shape).T, 'mf': spec.target.center,
            'M': np.asarray(spec.target.shape).T, 'q0': spec.center,
            'l0': tril_entries(floor_factor(np.asarray(spec.shape, dtype=float), self.eps,
                                            lift=0.0)),
            't': self.node_t, 't0': self.t0,
        }
        for k, o in enumerate(spec.obstacles):
            values[f'o{k}_c'] = o.center
            values[f'o{k}_w'] = o.velocity
            if o.kind == 'sphere':
                assert o.radius is not None   # a sphere always has one (scenario validation)
                values[f'o{k}_r'] = float(o.radius) + o.clearance
            else:
                values[f'o{k}_r'] = o.clearance
                values[f'o{k}_S'] = np.asarray(o.shape, dtype=float).T
        return values

    def _bounds(self, nlp: _NLP) -> tuple[np.ndarray, np.ndarray, list[_Group]]:
        """Bounds and labelled groups of the NLP's rows (each row divided by its scale)."""
        spec, b = self.spec, self.spec.bounds
        lbg, ubg, groups = [], [], []
        start = 0
        node_t = self.node_t
        N = spec.intervals

        def along(per: int) -> np.ndarray:
            """Return the times of ``per`` rows per interval at its ends (one row: its start)."""
            h = np.diff(node_t)
            result: np.ndarray = (node_t[:-1, None]
                                  + h[:, None] * np.linspace(0, 1, per)[None]).ravel()
            return result

        measure = 'tr Q' if spec.volume_measure == 'trace' else '[Q,Q]'
        lam_lo = None if b.lambda_minus is None else b.lambda_minus ** 2
        lam_hi = None if b.lambda_plus is None else b.lambda_plus ** 2
        length = math.sqrt(float(np.linalg.eigvalsh(np.asarray(spec.shape, dtype=float))[-1]))
        lo: float | None
        hi: float | None
        for name, size in nlp.layout:
            per = max(size // N, 1)
            aux = False
            if name == 'center_speed':
                assert b.mu is not None   # the row exists only with mu given
                lo, hi, label, times = None, b.mu ** 2, '<v,v> <= mu^2 (5)', along(per)
            elif name == 'shape_rate':
                assert b.upsilon is not None   # the row exists only with upsilon given
                lo, hi, label, times = None, b.upsilon ** 2, '[V,V] <= upsilon^2 (5)', along(per)
            elif name == 'size_nodes':
                label = f'{measure} in [lambda-^2, lambda+^2] (6, 7)'
                lo, hi, times = lam_lo, lam_hi, node_t[1:]
            elif name == 'size_inner':
                lo, hi, label = lam_lo, None, '[Q,Q] >= lambda-^2 between nodes (7)'
                times = 0.5 * (node_t[:-1] + node_t[1:])
            elif name == 'target':
                lo, hi, label = None, spec.target.sigma ** 2, 'target set M_sigma (15)'
                times = np.array([self.theta])
            elif name == 'reach':
                lo, hi, label = None, self.max_speed, 'reach: inward speed <= max_speed (12, 14)'
                times = node_t[:-1]
            elif name in ('reach_center', 'reach_factor'):
                lo, hi, aux = None, 0.0, True
                label = ('reach: |q_j+1 - q_j| <= a_j' if name == 'reach_center' else
                         'reach: |L_j+1 - L_j| <= b_j')
                times = node_t[:-1]
            elif name.startswith('obstacle'):
                k = int(name[len('obstacle'):])
                lo, hi, label = 0.0, None, f'clear of obstacle {spec.obstacles[k].name} (Case 2)'
                times = np.stack([node_t[:-1], node_t[1:]], axis=1).ravel()
            else:
                k = int(name[len('normal'):])
                (lo, hi), aux = NORMAL_RANGE, True
                label = f'separating direction of {spec.obstacles[k].name}'
                times = node_t[:-1]
            if name.startswith(('obstacle', 'normal')):
                scale = length if name.startswith('obstacle') else 1.0
            elif name in ('reach_center', 'reach_factor'):
                unit = (length if name == 'reach_center' else math.sqrt(length)) * 1.0
                scale = (unit / N) ** 2
            else:
                scale = max(abs(hi) if hi is not None else 0.0, abs(lo) if lo is not None else 0.0)
            scales = np.full(size, max(scale, 1e-300))
            up = np.full(size, np.inf) if hi is None else np.full(size, hi - TIGHTEN * scales)
            down = np.full(size, -np.inf) if lo is None else np.full(size, lo + TIGHTEN * scales)
            lbg.append(down)
            ubg.append(up)
            groups.append(_Group(name, label, start, start + size, times, scales, aux))
            start += size
        if not groups:
            return np.zeros(0), np.zeros(0), groups
        return np.concatenate(lbg), np.concatenate(ubg), groups

    def _base_tube(self) -> tuple[np.ndarray, np.ndarray]:
        """Return q, Q at the nodes τ_1..τ_N of the optimal (LQ) tube (linear if ill-posed)."""
        spec = self.spec
        t = self.node_t[1:]
        q: np.ndarray | None = None
        Q: np.ndarray | None = None
        try:

            base = OptimalTube(OptimalTubeSpec(
                center=spec.center, shape=spec.shape, target=spec.target, A=spec.A, B=spec.B,
                C=spec.C, T=spec.T, weights=spec.weights, bounds=spec.bounds),
                self.t0, self.theta)
            q, Q = base.evaluate(t)
        except (IllPosedError, ValueError, RuntimeError, np.linalg.LinAlgError):
            pass
        if q is None or Q is None or not (np.all(np.isfinite(q)) and np.all(np.isfinite(Q))):
            a = ((t - self.t0) / (self.theta - self.t0))[:, None]
            q = (1 - a) * spec.center + a * spec.target.center
            Q = (1 - a[:, :, None]) * spec.shape + a[:, :, None] * spec.target.shape
        return q, Q

    def roomy_radius(self) -> float:
        """
        Return the radius of the smallest ball the size bound λ₋ (eq 7) allows, ≥ √ε.

        [r²I, r²I] = n r⁴ ≥ λ₋² (``frobenius``) or tr r²I = n r² ≥ λ₋² (``trace``): ways
        around with this much room need no flattening of the tube.
        """
        low = self.spec.bounds.lambda_minus
        r = math.sqrt(self.eps)
        if low is None:
            return r
        n = self.dimension
        ball = ((low ** 2 / n) ** 0.25 if self.spec.volume_measure == 'frobenius'
                else low / math.sqrt(n))
        return max(r, 1.05 * ball)

    def guess_speed(self) -> float:
        """Return the centre speed of the guesses' timing: 0.95 of what eq 5 and reach allow."""
        limits = [math.inf]
        b = self.spec.bounds
        if b.mu is not None and not np.any(self.A):
            limits.append(0.95 * b.mu / float(np.linalg.norm(self.Cinv, 2)))
        if self.max_speed is not None:
            limits.append(0.95 * self.max_speed)
        return min(limits)

    def _initial_guesses(self, nlp: _NLP, values: dict[str, Any]) -> list[tuple[str, np.ndarray]]:
        """
        Return the starts to solve from, in the order they are solved.

        First the LQ tube itself when its centre clears every grown obstacle
        (:data:`LQ_CLEAR`), then the ways around, then the bent LQ tube.

        Each way around (numerics/tube/detour.py) is a centre path clear of every obstacle grown
        by its clearance + √ε; the shape is the LQ tube's, scaled down where the ball of
        radius ρ(t) = min_i dist(q(t), O_i(t)) − δ_i around the centre is smaller, so that
        the start's ellipsoids clear the obstacles too (Q ⪰ εI kept).
        """
        spec = self.spec
        t = self.node_t[1:]
        q_base, Q_base = self._base_tube()
        out: list[tuple[str, np.ndarray]] = []
        self.guess_paths: list[np.ndarray] = []
        """The centre paths q(τ_j) (N + 1, n) of the ways around, in solving order."""
        if spec.obstacles and self.ways is not None:

            if path_clear(np.vstack([np.asarray(spec.center, dtype=float)[None], q_base]),
                          self.node_t, spec.obstacles, math.sqrt(self.eps), self.t0):
                # the LQ tube's own centre already clears every obstacle: its way is the
                # natural one, solved first; when it gives a tube no way around is solved
                out.append((LQ_CLEAR, self._pack(nlp, values, q_base, Q_base)))
        if spec.obstacles:
            paths = self.ways if self.ways is not None else []
            for k, path in enumerate(paths):
                self.guess_paths.append(path)
                q = path[1:]
                Q = self._shrink(t, q, Q_base)
                out.append((f'way around {k + 1} of {len(paths)}', self._pack(nlp, values, q, Q)))
        q = self._detour(t, q_base, Q_base)
        out.append(('the LQ tube bent around the obstacles' if spec.obstacles else
                    'the LQ tube', self._pack(nlp, values, q, Q_base)))
        return out

    def _shrink(self, t: np.ndarray, q: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """Scale Q(t) so that E(q(t), Q(t)) lies in the ball that clears every obstacle (0.9 ρ)."""
        room = np.full(len(t), np.inf)
        for o in self.spec.obstacles:
            c = o.center_at(t, self.t0)
            if o.kind == 'sphere':
                d = np.linalg.norm(q - c, axis=1) - float(o.radius or 0.0)
            else:
                d = point_ellipsoid_distance(q, c, o.matrix)
            room = np.minimum(room, d - o.clearance)
        big = np.linalg.eigvalsh(Q)[:, -1]
        size = np.sqrt(big) * np.minimum(1.0, 0.9 * np.maximum(room, 0.0) / np.sqrt(big))
        # lower Lipschitz envelope in t: the size changes at most at the rate [V, V] <= υ²
        # allows a ball (|Q'| = 2 r r' √n), so the start does not jump where it shrinks
        upsilon = self.spec.bounds.upsilon
        top = float(np.max(np.sqrt(big)))
        rate = (0.5 * upsilon / (2 * top * math.sqrt(self.dimension)) if upsilon is not None
                else 4 * top / (self.theta - self.t0))
        size = np.min(size[None, :] + rate * np.abs(t[:, None] - t[None, :]), axis=1)
        scale = (size / np.sqrt(big)) ** 2
        result: np.ndarray = Q * scale[:, None, None]
        return result

    def _pack(self, nlp: _NLP, values: dict[str, Any], q: np.ndarray,
              Q: np.ndarray) -> np.ndarray:
        """Return the NLP's x for centres q and shapes Q at τ_1..τ_N (Q floored at εI)."""
        spec = self.spec
        L = floor_factor(Q, self.eps)
        Q = self.eps * np.eye(self.dimension) + L @ np.swapaxes(L, 1, 2)
        q_all = np.concatenate([np.asarray(spec.center, dtype=float)[None], q])
        Q_all = np.concatenate([np.asarray(spec.shape, dtype=float)[None], Q])
        return np.concatenate([q.ravel(), tril_entries(L).ravel(),
                               *self._reach_guess(q_all, L, values, nlp),
                               *self._direction_guess(q_all, Q_all)])

    def _reach_guess(self, q_all: np.ndarray, L: np.ndarray, values: dict[str, Any],
                     nlp: _NLP) -> list[np.ndarray]:
        """Return a_j = |Δq|, b_j = ‖ΔL‖_F of the start (the reach rows' auxiliaries)."""
        if not self.structure.reach:
            return []
        l_all = np.concatenate([values['l0'][None], tril_entries(L)])
        a = np.linalg.norm(np.diff(q_all, axis=0), axis=1)
        b = np.linalg.norm(np.diff(l_all, axis=0), axis=1)
        return [np.stack([a, b], axis=1).ravel() * (1 + 1e-6) + 1e-9]

    def _direction_guess(self, q_all: np.ndarray, Q_all: np.ndarray) -> list[np.ndarray]:
        """Return unit directions from the tube to each obstacle at every interval's midpoint."""
        out: list[np.ndarray] = []
        mid_t = 0.5 * (self.node_t[:-1] + self.node_t[1:])
        qm = 0.5 * (q_all[:-1] + q_all[1:])
        for o in self.spec.obstacles:
            d = o.center_at(mid_t, self.t0) - qm
            size = np.linalg.norm(d, axis=1)
            d = np.where(size[:, None] > 1e-12, d / np.maximum(size, 1e-300)[:, None],
                         np.eye(self.dimension)[0])
            out.append(d.ravel())
        del Q_all
        return out

    def _detour(self, t: np.ndarray, q: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """
        Bend the initial centre path around the obstacles (a start that IPOPT can repair).

        Taking the tube as the ball of radius √λ_max(Q) and an obstacle as the ball of
        radius √λ_max(S) (plus clearance), the node that needs the largest push away
        from the obstacle's centre (sideways to the straight path if it sits on it) sets a
        direction u and a size P; every node moves by P·bump((t − t*)/W) along u, a smooth
        bump of half-width W = 3P / (a speed budget: μ/2, or the path's mean speed), cut
        to end at t0 and θ (where the tube is given).
        """
        spec = self.spec
        if not spec.obstacles:
            return q
        q = np.array(q, dtype=float)
        path = np.asarray(spec.target.center, dtype=float) - np.asarray(spec.center, dtype=float)
        side = np.zeros(self.dimension)
        side[0], side[1] = -path[1], path[0]
        if not np.any(side):
            side[1] = 1.0
        side = side / np.linalg.norm(side)
        span = self.theta - self.t0
        budget = (0.5 * spec.bounds.mu if spec.bounds.mu is not None
                  else max(np.linalg.norm(path) / span, 1e-3))
        size = np.sqrt(np.linalg.eigvalsh(Q)[:, -1])
        for o in spec.obstacles:
            c = o.center_at(t, self.t0)
            reach = math.sqrt(float(np.linalg.eigvalsh(o.matrix)[-1])) + o.clearance
            need = 1.1 * (size + reach)
            gap = q - c
            dist = np.linalg.norm(gap, axis=1)
            push = np.maximum(need - dist, 0.0)
            if not np.any(push > 0):
                continue
            k = int(np.argmax(push))
            u = gap[k] / dist[k] if dist[k] > 1e-9 * need[k] else side
            width = max(3.0 * push[k] / budget, 4.0 * span / max(len(t), 1))
            left, right = min(width, t[k] - self.t0), min(width, self.theta - t[k])
            x = np.where(t < t[k], (t - t[k]) / max(left, 1e-300),
                         (t - t[k]) / max(right, 1e-300))
            x = np.clip(x, -1.0, 1.0)
            q = q + push[k] * np.cos(0.5 * np.pi * x)[:, None] ** 2 * u[None, :]
        return q

    def _solve(self, warm_start: ConstrainedTube | None, progress: Progress | None) -> None:
        """
        Solve from the warm start, or from each initial guess in turn; keep the best tube.

        A start's result counts when IPOPT converged (:data:`ACCEPTED`) with every row
        within :data:`FEASIBLE`, or when it stopped otherwise but its iterate meets every
        row *and* passes the independent check on the flight grid (:meth:`_holds`). Every
        way around within :data:`WAYS_SOLVED` is solved (but not one exactly as long as a way
        already solved: on a symmetric placement that is its mirror image, of the same cost)
        and the cheapest result kept; a result from the clear LQ tube (:data:`LQ_CLEAR`,
        solved first) ends the search at once, and the
        bent LQ tube is tried only when no way around gave one. No result: TubeInfeasible
        (exit 3) with the first failure's status and culprit.
        """
        started = time.perf_counter()
        nlp = _nlp(self.structure)
        values = self._parameters()
        p = nlp.params.vector(values)
        lbg, ubg, groups = self._bounds(nlp)
        warm = (warm_start is not None and getattr(warm_start, 'structure', None)
                == self.structure)
        solver = nlp.solver(warm)
        built = time.perf_counter()
        row = (np.concatenate([group.scale for group in groups]) if groups
               else np.zeros(0))
        base = {'p': np.concatenate([p, 1.0 / row]), 'lbg': lbg / row, 'ubg': ubg / row,
                'lbx': nlp.lbx}
        self.warm_started = warm
        starts: list[tuple[str, dict[str, Any]]]
        if warm:
            assert warm_start is not None   # warm implies a warm start was given
            starts = [('the warm start', dict(base, x0=warm_start.solution.x,
                                              lam_x0=warm_start.solution.lam_x,
                                              lam_g0=warm_start.solution.lam_g * row))]
            self.guess_paths = []
        else:
            starts = [(label, dict(base, x0=x0)) for label, x0
                      in self._initial_guesses(nlp, values)]
        self.attempts: list[Attempt] = []
        """Every start solved: its label, IPOPT status, iterations, seconds, cost, verdict."""
        best: tuple[float, Any, str, int, str] | None = None
        failure: TubeInfeasible | None = None
        ways = [k for k, (label, _) in enumerate(starts) if label.startswith('way around')]
        lengths = [float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)))
                   for w in (self.ways or [])]
        solved_lengths: list[float] = []
        for k, (label, args) in enumerate(starts):
            if best is not None and (k not in ways or len(solved_lengths) >= WAYS_SOLVED):
                break
            length = lengths[ways.index(k)] if k in ways else 0.0
            if k in ways and any(abs(length - other) <= SAME_LENGTH * other
                                 for other in solved_lengths):
                continue      # a mirror image of a way already solved (a symmetric placement)
            if k in ways:
                solved_lengths.append(length)
            t_start = time.perf_counter()
            result, status, iterations = self._run(nlp, solver, args, progress, t_start)
            seconds = time.perf_counter() - t_start
            x = np.asarray(result['x']).ravel()
            g = np.asarray(result['g']).ravel() * row
            violation, worst = _violations(g, lbg, ubg, groups)
            finite = bool(np.all(np.isfinite(x)))
            cost = float(result['f'])
            if status in ACCEPTED and violation <= FEASIBLE and finite:
                verdict = 'converged'
            elif (self.guesses == 'around' and violation <= FEASIBLE and finite
                  and self._holds(x, values, nlp)):
                verdict = 'accepted: not converged, but meets every constraint on the grid'
            else:
                verdict = 'failed'
                if failure is None:
                    group, when = worst
                    failure = TubeInfeasible(status, group.label if group else '(none)',
                                             violation, when, iterations, seconds)
            self.attempts.append(Attempt(label, status, iterations, seconds, cost, verdict))
            if verdict != 'failed' and (best is None or cost < best[0]):
                best = (cost, result, status, iterations, label)
            if verdict != 'failed' and label == LQ_CLEAR:
                break
        solved = time.perf_counter()
        if best is None:
            assert failure is not None   # no result means some start failed
            if len(self.attempts) > 1:
                failure.text += f' ({len(self.attempts)} starts tried)'
                failure.args = (failure.text,)
            raise failure
        cost, result, status, iterations, label = best
        self.start_label = label
        """Which start gave the kept tube."""
        x = np.asarray(result['x']).ravel()
        g = np.asarray(result['g']).ravel() * row
        self.solution = Solution(x=x, lam_x=np.asarray(result['lam_x']).ravel(),
                                 lam_g=np.asarray(result['lam_g']).ravel() / row, g=g, lbg=lbg,
                                 ubg=ubg, p=p, status=status, iterations=iterations,
                                 build_seconds=built - started, solve_seconds=solved - built,
                                 groups=groups)
        self._set_nodes(x, values, nlp)
        self.directions = [x[sl].reshape(self.spec.intervals, self.dimension)
                           for sl in nlp.direction_slices]
        """Per obstacle, the separating direction d_j of every interval (N, n)."""
        self.cost = float(result['f'])
        """Ψ at the solution without the constant terms (θ − t0)(β1 λ₊² − β2 λ₋²)."""
        self.summary = _summaries(self.solution)

    def _run(self, nlp: _NLP, solver: ca.Function, args: dict[str, Any],
             progress: Progress | None, started: float) -> tuple[Any, str, int]:
        """One IPOPT solve from ``args``: (result, status, iterations)."""
        reporter = progress if progress is not None else _terminal_progress()
        assert nlp.callback is not None   # nlp.solver() made it
        nlp.callback.iterations = 0
        nlp.callback.target = (lambda k, f, _: reporter(k, f, float('nan'),
                                                        time.perf_counter() - started))
        try:
            result = solver(**args)
        finally:
            nlp.callback.target = None
            if progress is None:
                reporter(-1, 0.0, 0.0, 0.0)
        stats = solver.stats()
        status = str(stats.get('return_status', 'unknown'))
        return result, status, int(stats.get('iter_count', nlp.callback.iterations))

    def _set_nodes(self, x: np.ndarray, values: dict[str, Any], nlp: _NLP) -> None:
        """Set node_q, node_L, node_Q (the tube) from the NLP's x."""
        n, N, nl = self.dimension, self.spec.intervals, nlp.nl
        q = x[:n * N].reshape(N, n)
        L = tril_matrix(np.concatenate([values['l0'][None], x[n * N:(n + nl) * N].reshape(N, nl)]),
                        n)
        self.node_q = np.concatenate([np.asarray(self.spec.center, dtype=float)[None], q])
        self.node_L = L
        """Factors L_j (N + 1, n, n) of the nodes: Q_j = εI + L_jL_jᵀ (L_0 = chol(Q0 − εI))."""
        self.node_Q = self.eps * np.eye(n) + L @ np.swapaxes(L, 1, 2)
        self.node_Q[0] = np.asarray(self.spec.shape, dtype=float)

    def _holds(self, x: np.ndarray, values: dict[str, Any], nlp: _NLP) -> bool:
        """
        Check the tube of ``x`` independently of the NLP's rows, on the flight grid.

        tube_report's dense samples (the grid, 4 points inside every step, the nodes):
        eqs 5–7, eq 15, Q ⪰ min_eig·I, the exact clearance of every obstacle; and, with a
        team, team_fit's reach R(t) ≤ max_speed on the grid.
        """
        self._set_nodes(x, values, nlp)
        report = tube_report(self, self.spec, Horizon(self.t0, self.theta, self.steps),
                             self.spec.obstacles)
        if not report.ok:
            return False
        if self.max_speed is not None:

            grid = Horizon(self.t0, self.theta, self.steps).grid
            if required_speed(self, grid).required > self.max_speed * (1 + 1e-9):
                return False
        return True

    @property
    def notes(self) -> tuple[str, ...]:
        """Summary lines: which start gave the tube, and how every start fared."""
        if not getattr(self, 'attempts', None):
            return ()
        kept = next(a for a in self.attempts if a.label == self.start_label
                    and a.verdict != 'failed')
        out = [f'  solved from {kept.label}: IPOPT {kept.status} after {kept.iterations} '
               f'iterations ({kept.seconds:.2f} s), cost {kept.cost:.6g}'
               + ('' if kept.verdict == 'converged' else
                  '; IPOPT did not converge, but its last iterate meets every constraint on '
                  'the flight grid (checked independently): accepted')]
        if len(self.attempts) > 1:
            out.append('  starts tried: ' + '; '.join(
                f'{a.label}: {a.status}, cost {a.cost:.6g}'
                + ('' if a.verdict == 'converged' else f' ({a.verdict.split(":")[0]})')
                for a in self.attempts))
        return tuple(out)

    def group(self, name: str) -> ConstraintSummary:
        """Return the summary of constraint group ``name`` (KeyError if the NLP has none)."""
        for item in self.summary:
            if item.name == name:
                return item
        raise KeyError(name)

    def transcribed_cost(self, other: Tube) -> float:
        """
        Return Ψ_N(x̂), the NLP's cost of ``other`` tube's nodes (e.g. the optimal tube).

        x̂: q_j = q(τ_j), L_j = chol(Q(τ_j) − εI) (eigenvalues below ε(1 + 1e-3) raised), so
        the value is Ψ (without constants) of the interpolant of ``other`` on this tube's nodes.
        """
        nlp = _nlp(self.structure)
        q, Q = other.evaluate(self.node_t[1:])
        N = self.spec.intervals
        x = self.solution.x.copy()
        x[:(self.dimension + nlp.nl) * N] = np.concatenate([
            q.ravel(), tril_entries(floor_factor(Q, self.eps)).ravel()])
        f, _ = nlp.functions(x, self.solution.p)
        return float(f)


def _violations(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray,
                groups: list[_Group]) -> tuple[float, tuple[_Group | None, float | None]]:
    """
    Largest violation of g ∈ [lbg, ubg] relative to each group's scale, and where.

    The culprit named is the most violated constraint of the tube; the formulation's
    auxiliary rows are named only when nothing else is violated.
    """
    best: dict[bool, tuple[float, tuple[_Group | None, float | None]]] = {
        False: (0.0, (None, None)), True: (0.0, (None, None))}
    for group in groups:
        sl = slice(group.start, group.stop)
        over = np.maximum(g[sl] - ubg[sl], lbg[sl] - g[sl]) / group.scale
        over = np.where(np.isfinite(over), over, np.inf)
        if over.size and np.max(over) > best[group.auxiliary][0]:
            k = int(np.argmax(over))
            best[group.auxiliary] = (float(np.max(over)), (group, float(group.times[k])))
    worst = max(best[False][0], best[True][0])
    return worst, (best[False] if best[False][0] > 0 else best[True])[1]


def _summaries(solution: Solution) -> tuple[ConstraintSummary, ...]:
    out = []
    for group in solution.groups:
        if group.auxiliary:
            continue
        sl = slice(group.start, group.stop)
        g, lo, hi = solution.g[sl], solution.lbg[sl], solution.ubg[sl]
        slack = np.minimum(np.where(np.isfinite(hi), hi - g, np.inf),
                           np.where(np.isfinite(lo), g - lo, np.inf)) / group.scale
        k = int(np.argmin(slack))
        lam = np.abs(solution.lam_g[sl])
        out.append(ConstraintSummary(group.name, group.label, float(slack[k]),
                                     float(group.times[k]), bool(slack[k] <= ACTIVE),
                                     float(np.max(lam)) if lam.size else 0.0))
    return tuple(out)


def _terminal_progress() -> Callable[[int, float, float, float], None]:
    """Draw one progress line on stderr (a terminal only) once a solve takes > 1 s; -1 clears."""
    shown = [False]
    tty = sys.stderr.isatty()

    def report(iteration: int, objective: float, _infeasibility: float, elapsed: float) -> None:
        if not tty:
            return
        if iteration < 0:
            if shown[0]:
                sys.stderr.write('\r\033[K')
                sys.stderr.flush()
            return
        if elapsed >= PROGRESS_AFTER:
            shown[0] = True
            sys.stderr.write(f'\rtube (mode constrained): IPOPT iteration {iteration}, '
                             f'cost {objective:.6g}, {elapsed:.1f} s\033[K')
            sys.stderr.flush()

    return report


# --------------------------------------------------------------------------- pre-checks

def _precheck(tube: ConstrainedTube) -> None:
    """Refuse (ScenarioConflict, exit 2) what no tube can meet, naming the field."""
    spec, n = tube.spec, tube.dimension
    Q0 = np.asarray(spec.shape, dtype=float)
    low = float(np.linalg.eigvalsh(Q0)[0])
    if tube.fit_radius ** 2 >= low:
        team = spec.team
        assert team is not None   # fit_radius > 0 needs a team (Q0 is positive definite)
        raise ScenarioConflict(
            f'min_separation: mode constrained keeps a ball of radius '
            f'{tube.fit_radius:.4g} (where {team.members} members at mutual distance '
            f'{team.gamma:g} fit) inside the tube, but Q(t0) = ellipsoid.shape has '
            f'smallest semi-axis {math.sqrt(low):.4g}')
    q0 = np.asarray(spec.center, dtype=float)[None]
    for i, o in enumerate(spec.obstacles):
        field_name = f'obstacles[{i}] ({o.name})'
        sep = float(obstacle_separation(o, q0, Q0[None], np.array([tube.t0]), tube.t0)[0])
        if sep < o.clearance:
            raise ScenarioConflict(
                f'{field_name}: the initial tube E(t0) is {sep:.4g} from it '
                f'(negative: overlapping), less than its clearance {o.clearance:g}; '
                'no tube can keep the clearance')
        if spec.terminal == 'hard':
            c = o.center_at(np.array([tube.theta]), tube.t0)
            m_f = np.asarray(spec.target.center, dtype=float)[None]
            if o.kind == 'sphere':
                assert o.radius is not None   # a sphere always has one (scenario validation)
                depth = float(np.linalg.norm(m_f - c)) - float(o.radius)
            else:
                assert o.shape is not None   # an ellipsoid always has one (scenario validation)
                depth = float(point_ellipsoid_distance(m_f, c, o.shape)[0])
            room = depth + spec.target.sigma - o.clearance - math.sqrt(tube.eps)
            if room < 0:
                raise ScenarioConflict(
                    f'{field_name}: covers the target set: every centre within '
                    f'sigma = {spec.target.sigma:g} of target_center is closer than '
                    f'clearance {o.clearance:g} + the smallest semi-axis '
                    f'{math.sqrt(tube.eps):.3g} to it at theta = {tube.theta:g}, so no '
                    'tube in M_sigma (eq 15) keeps the clearance')
    del n
    _blocked(tube)


def _blocked(tube: ConstrainedTube, walls: bool = False) -> None:
    """
    Refuse (TubeBlocked, exit 3) a scenario whose speed bound or obstacles leave no way.

    The obstacle check (a grid, up to ~1 s in 3-D) runs only when the roadmap found no
    way around (:meth:`ConstrainedTube._initial_guesses`).
    """
    spec = tube.spec
    if spec.terminal != 'hard':
        return
    reach = blocking.travel(spec.bounds.mu, tube.A, tube.C, tube.theta - tube.t0)
    if reach is None:
        return
    q0 = np.asarray(spec.center, dtype=float)
    m_f = np.asarray(spec.target.center, dtype=float)
    found = blocking.too_far(q0, m_f, spec.target.sigma, reach)
    if found is None and walls and spec.obstacles:
        found = blocking.walled_off(q0, m_f, spec.target.sigma, reach, spec.obstacles,
                                    math.sqrt(tube.eps))
    if found is not None:
        raise TubeBlocked(found.field, found.reason)


# --------------------------------------------------------------------------- entry point

def spec_digest(spec: ConstrainedTubeSpec, t0: float, theta: float, steps: int) -> str:
    """
    Hash everything the constrained tube depends on (for the in-process cache).

    Parameters
    ----------
    spec : ConstrainedTubeSpec
        The ``ellipsoid`` section (mode constrained).
    t0, theta : float
        The horizon [plan time].
    steps : int
        Control steps of the flight grid.

    Returns
    -------
    str
        The SHA-256 hex digest (64 digits) of the spec's plain form and the horizon.

    """
    text = repr((plain_form(spec), float(t0), float(theta), int(steps)))
    return hashlib.sha256(text.encode()).hexdigest()


def constrained_tube(spec: ConstrainedTubeSpec, horizon: Horizon,
                     warm_start: ConstrainedTube | None = None,
                     progress: Progress | None = None) -> ConstrainedTube:
    """
    Return the constrained tube of ``spec`` on ``horizon`` (cached per spec in this process).

    The cache makes the several :func:`build_tube` calls of one command solve once; a
    cached tube is returned as is (the same object), whatever ``warm_start`` says.

    Parameters
    ----------
    spec : ConstrainedTubeSpec
        The ``ellipsoid`` section (mode constrained), plan units.
    horizon : Horizon
        t0, θ [plan time] and the steps of the flight grid.
    warm_start : ConstrainedTube, optional
        A previous solution of the same NLP structure to start IPOPT from.
    progress : callable, optional
        ``progress(iteration, objective, infeasibility, seconds)`` after every IPOPT iteration.

    Returns
    -------
    ConstrainedTube
        q (T, n) and Q (T, n, n) linear between the nodes [plan units], with its cost and
        constraint summary.

    Raises
    ------
    ScenarioConflict
        A constraint no tube can meet (Q(t0) below the packing floor, an obstacle within its
        clearance of E(t0), an obstacle covering M_σ).
    TubeBlocked
        The target set is out of reach at |v| ≤ μ, or static obstacles wall the start off.
    TubeInfeasible
        IPOPT finds no tube from any start.

    """
    key = spec_digest(spec, horizon.t0, horizon.theta, horizon.steps)
    if key in _TUBES:
        return _TUBES[key]
    tube = ConstrainedTube(spec, horizon.t0, horizon.theta, horizon.steps,
                           warm_start=warm_start, progress=progress)
    if len(_TUBES) >= CACHE_TUBES:
        _TUBES.pop(next(iter(_TUBES)))
    _TUBES[key] = tube
    return tube


def obstacle_kinds(obstacles: tuple[Obstacle, ...]) -> tuple[str, ...]:
    """
    Return the kinds of the obstacles, in order (the NLP structure depends on them).

    Parameters
    ----------
    obstacles : tuple of Obstacle
        The scenario's obstacles.

    Returns
    -------
    tuple of str
        ``sphere`` or ``ellipsoid``, one per obstacle.

    """
    return tuple(o.kind for o in obstacles)
