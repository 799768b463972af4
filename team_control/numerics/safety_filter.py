"""
The decentralised safety filter: each member's command holds the paper's eqs 12–14.

Member i on step k, from the positions X_k it holds and its LQ command ū_i
(interfaces.md §1), solves (safety-notes.md §1)::

    minimise   |u_i − ū_i|²
    subject to |u_i| ≤ r_i                                         (12)  P_i
               2h d_ijᵀ u_i ≥ −α b_ij / 2    for every j ≠ i,      (13)  its half of each pair
               |W_e (x_i + s_e u_i − q_e)|² ≤ 1,  s_e ∈ {h/2, h}   (14)  containment

with h the held step, d_ij = x_i − x_j, b_ij = |d_ij|² − γ², α = ``safety.rate`` and
W_e = chol(Q_e)⁻¹ the tube's shape at the step's midpoint and end (so the containment
is the tube's own (x − q)ᵀQ⁻¹(x − q) ≤ 1 at the times metrics.json checks).

**Why the pair rows are exact between samples** (safety-notes §2): with member j's
mirrored half, Δ = u_i − u_j satisfies 2h dᵀΔ ≥ −α b, and convexity of |·|² gives
|d + sΔ|² − γ² ≥ b + 2s dᵀΔ ≥ (1 − α s/h) b ≥ 0 for every s ∈ [0, h]. u_i = 0
satisfies every half (b ≥ 0), so without containment the problem is always feasible
and a stopped member keeps its half.

**How it is solved.** The linear rows and outer cutting planes of the two convex sets
(the ball of P_i, the containment ellipsoids) go to daqp (a dense active-set QP
solver), whose exit flag is checked on every call. Each round adds the supporting
hyperplane of every set the current solution still violates (at its radial point in
the set's own metric), until the violation is below ``tolerance``; an outer
approximation that is infeasible proves the true problem infeasible. When containment
cannot be held with (12) and (13), it is **relaxed**: the member takes the command
that brings it closest into the tube (min Σ_e |W_e(x_i + s_e u − q_e)|² under (12),
(13)), and the step is counted. A final scaling u ← λu, λ ∈ [0, 1], puts the answer
exactly inside the star-shaped set of (12) and (13) (both contain 0), so QP
tolerances never weaken separation or speed. A QP that fails (any exit flag but
optimal, or infeasible where the problem cannot be) gives the documented fallback
u_i = 0, which keeps (12) and every pair half; it is counted as a failure.

**Deadlock.** With ``deadlock: right_hand`` the objective's target is ū_i turned
towards the member's right, ū_i + η·R ū_i (R: a quarter turn clockwise about the up
axis, z in 3-D), on the steps where ū_i itself is not admissible. This changes only
which admissible command is closest, never the constraints; symmetric jams
(antipodal swaps) then resolve as a roundabout. Progress is still not guaranteed.

**Pose age** (realtime): positions up to ``age`` old can be off by r_j·age each; the
filter then uses γ + (r_i + r_j)·age in b_ij (``margin``), which restores (13) for
the true positions (safety-notes §2).
"""

from __future__ import annotations

from dataclasses import dataclass

import math
import time

import clarabel
import daqp
import numpy as np
from scipy import sparse

RIGHT_HAND_GAIN = 0.5
"""η of the right-hand rule: the sideways share added to ū_i when it is not admissible."""
TOLERANCE = 1e-10
"""Cutting planes stop once each convex set is violated by less than this (relative)."""
CONTAINMENT_LEVEL = 1.0 - 1e-7
"""The containment bound the filter enforces: (x − q)ᵀQ⁻¹(x − q) ≤ 1 − 1e-7 (room for
the solvers' tolerances, so the flown level stays ≤ 1)."""
SEPARATION_ROOM = 1e-9
"""The filter keeps pairs γ (1 + 1e-9) apart: room for rounding, so flown distances stay ≥ γ."""
SPEED_ROOM = 1e-12
"""The final scaling aims at |u| ≤ r (1 − 1e-12): rounding never takes a command past r."""
MAX_ROUNDS = 5
"""daqp cutting-plane rounds before the step goes to the conic solver (clarabel)."""
_EXIT_OPTIMAL = (1, 2)
_EYE = {n: np.eye(n) for n in (1, 2, 3)}
_EXIT_INFEASIBLE = -1


@dataclass(frozen=True)
class FilterSettings:
    """
    What every member's filter knows of the team (plan units).

    ``gamma`` is γ of eq 13; ``rate`` α ∈ (0, 1]; ``max_speeds`` the radius r_j of
    every member's P_j, shape (m,); ``deadlock`` ``right_hand`` or ``none``.
    """

    gamma: float
    rate: float
    max_speeds: np.ndarray
    deadlock: str = 'right_hand'

    @classmethod
    def of_scenario(cls, scenario) -> FilterSettings:
        """Return the settings of a scenario's ``safety`` block and ``min_separation``."""
        return cls(gamma=float(scenario.min_separation), rate=float(scenario.safety.rate),
                   max_speeds=scenario.max_speeds, deadlock=scenario.safety.deadlock)


@dataclass(frozen=True)
class TubeStep:
    """
    The tube where step k's containment is checked: midpoint and end of the step.

    ``centers`` (2, n) are q(t_k + h/2), q(t_k+1); ``whiten`` (2, n, n) the matrices W
    with WᵀW = Q⁻¹ (W = L⁻¹, Q = L Lᵀ), so (x − q)ᵀQ⁻¹(x − q) = |W (x − q)|².
    """

    centers: np.ndarray
    whiten: np.ndarray


@dataclass(frozen=True)
class FilterResult:
    """
    One member's filtered command and what the filter did.

    ``u`` (n,) is the command to apply; ``active`` whether it differs from the LQ
    command; ``relaxed`` whether containment was given up on this step (it could not be
    held with eqs 12–13); ``failed`` whether the QP gave no usable solution and the
    fallback u = 0 was used; ``solves`` the number of QP calls.
    """

    u: np.ndarray
    active: bool
    relaxed: bool = False
    failed: bool = False
    solves: int = 0


def whitening(Q: np.ndarray) -> np.ndarray:
    """Return W = L⁻¹ with Q = L Lᵀ (batched over leading axes), so WᵀW = Q⁻¹."""
    L = np.linalg.cholesky(Q)
    eye = np.broadcast_to(np.eye(Q.shape[-1]), Q.shape)
    return np.linalg.solve(L, eye)


def tube_steps(t: np.ndarray, tube) -> tuple[np.ndarray, np.ndarray]:
    """
    Sample a tube for the filter: midpoints and ends of every step of grid ``t``.

    Returns ``centers`` (steps, 2, n) and ``whiten`` (steps, 2, n, n); step k's
    :class:`TubeStep` is ``TubeStep(centers[k], whiten[k])``.
    """
    t = np.asarray(t, dtype=float)
    q_mid, Q_mid = tube.evaluate(0.5 * (t[:-1] + t[1:]))
    q_end, Q_end = tube.evaluate(t[1:])
    return steps_of_samples(q_mid, Q_mid, q_end, Q_end)


def steps_of_samples(q_mid: np.ndarray, Q_mid: np.ndarray, q_end: np.ndarray,
                     Q_end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (``centers``, ``whiten``) of :func:`tube_steps` from tube samples.

    ``q_mid`` (steps, n), ``Q_mid`` (steps, n, n) at the step midpoints t_k + h/2;
    ``q_end``, ``Q_end`` at the step ends t_k+1 (what /team/tube carries).
    """
    centers = np.stack([q_mid, q_end], axis=1)
    whiten = whitening(np.stack([Q_mid, Q_end], axis=1))
    return centers, whiten


def _right_turn(u: np.ndarray) -> np.ndarray:
    """Rotate a command a quarter turn clockwise about the up axis (z in 3-D)."""
    out = np.zeros_like(u)
    out[0], out[1] = u[1], -u[0]
    return out


class SafetyFilter:
    """
    Member ``index``'s filter (one per controller; ``simulate`` holds one per member).

    Stateless between steps: :meth:`command` depends only on its arguments, so every
    process that calls it with the same positions gets the same command.
    """

    def __init__(self, index: int, settings: FilterSettings) -> None:
        """Filter for member ``index`` of a team with ``settings``."""
        self.index = index
        self.settings = settings
        self.r = float(settings.max_speeds[index])
        self.others = np.array([j for j in range(len(settings.max_speeds)) if j != index],
                               dtype=int)
        self._speed_sum = self.r + np.asarray(settings.max_speeds, dtype=float)[self.others]
        self._gamma2 = settings.gamma ** 2
        self._room2 = (settings.gamma * (1.0 + SEPARATION_ROOM)) ** 2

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
        d = X[self.index] - X[self.others]
        dist2 = (d * d).sum(axis=1)
        if margin:
            gamma = self.settings.gamma * (1.0 + SEPARATION_ROOM) + margin * self._speed_sum
            b = dist2 - gamma * gamma
        else:
            b = dist2 - self._room2
        if b.min() < 0.0:
            apart = dist2 >= self._gamma2
            b = np.where(apart, np.maximum(b, 0.0), dist2 - self._gamma2)
        rhs = (0.5 * self.settings.rate) * b
        near = (2.0 * h * self.r) * np.sqrt(dist2) > rhs
        if near.all():
            return (-2.0 * h) * d, rhs
        return (-2.0 * h) * d[near], rhs[near]

    @staticmethod
    def _containment(x: np.ndarray, u: np.ndarray, h: float, tube: TubeStep
                     ) -> tuple[float, float]:
        """Return the levels |W_e (x + s_e u − q_e)|² at the step's midpoint and end."""
        z0 = tube.whiten[0] @ (x + (0.5 * h) * u - tube.centers[0])
        z1 = tube.whiten[1] @ (x + h * u - tube.centers[1])
        return (float(z0 @ z0), float(z1 @ z1))

    @staticmethod
    def _containment_cut(x: np.ndarray, u: np.ndarray, h: float, tube: TubeStep, e: int
                         ) -> tuple[np.ndarray, float]:
        """Supporting hyperplane aᵀu ≤ c of containment set ``e`` at u's radial point."""
        s = (0.5 * h, h)[e]
        W = tube.whiten[e]
        z = W @ (x + s * u - tube.centers[e])
        z_hat = z / math.sqrt(float(z @ z))
        wz = W.T @ z_hat
        return s * wz, float(np.sqrt(CONTAINMENT_LEVEL) - wz @ (x - tube.centers[e]))

    # solving --------------------------------------------------------------------------

    def _cutting_planes(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
                        x: np.ndarray, h: float, tube: TubeStep | None, start: np.ndarray
                        ) -> tuple[np.ndarray | None, int, int]:
        """
        Minimise ½uᵀHu + fᵀu over A u ≤ b, |u| ≤ r and (if ``tube``) containment.

        Returns (u or None, exit flag of the last solve, solves). ``start`` is the
        unconstrained minimiser, whose violated sets seed the first cuts.
        """
        n = len(x)
        rows, rhs = [A], [b]
        count = 0
        probe = start
        for _ in range(MAX_ROUNDS):
            cuts = self._violated_cuts(probe, x, h, tube)
            if cuts is None and count:
                return probe, 1, count
            for a, c in cuts or ():
                rows.append(a[None, :])
                rhs.append(np.array([c]))
            A_all = np.concatenate(rows) if len(rows) > 1 else A
            b_all = np.concatenate(rhs) if len(rhs) > 1 else b
            if A_all.shape[0] == 0:
                A_all, b_all = np.zeros((1, n)), np.ones(1)
            u, _, flag, _ = daqp.solve(H, f, np.ascontiguousarray(A_all), b_all)
            count += 1
            if flag not in _EXIT_OPTIMAL:
                return None, int(flag), count
            probe = np.asarray(u, dtype=float)
        if self._violated_cuts(probe, x, h, tube) is None:
            return probe, 1, count
        u, status = self._conic(H, f, A, b, x, h, tube)
        if u is not None:
            return u, 1, count + 1
        return None, (_EXIT_INFEASIBLE if 'Infeasible' in status else 0), count + 1

    def _conic(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
               x: np.ndarray, h: float, tube: TubeStep | None) -> tuple[np.ndarray | None, str]:
        """
        Solve the problem with the ball and the ellipsoids as second-order cones (clarabel).

        For steps the cutting planes did not settle within MAX_ROUNDS. Returns (u or None,
        solver status).
        """
        n = len(x)
        rows = [A, np.zeros((1, n)), -np.eye(n)]
        rhs = [b, np.array([self.r]), np.zeros(n)]
        cones = [clarabel.NonnegativeConeT(len(b)), clarabel.SecondOrderConeT(n + 1)]
        if tube is not None:
            for e, s in enumerate((0.5 * h, h)):
                W = tube.whiten[e]
                rows += [np.zeros((1, n)), -s * W]
                rhs += [np.array([np.sqrt(CONTAINMENT_LEVEL)]), W @ (x - tube.centers[e])]
                cones.append(clarabel.SecondOrderConeT(n + 1))
        if not len(b):
            rows, rhs, cones = rows[1:], rhs[1:], cones[1:]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        solver = clarabel.DefaultSolver(sparse.csc_matrix(np.triu(H)), f,
                                        sparse.csc_matrix(np.concatenate(rows)),
                                        np.concatenate(rhs), cones, settings)
        result = solver.solve()
        status = str(result.status)
        if status not in ('Solved', 'AlmostSolved'):
            return None, status
        return np.array(result.x, dtype=float), status

    def _violated_cuts(self, u: np.ndarray, x: np.ndarray, h: float, tube: TubeStep | None
                       ) -> list[tuple[np.ndarray, float]] | None:
        """Return the cuts of every set ``u`` violates by more than TOLERANCE (None: none)."""
        cuts = []
        speed = math.sqrt(float(u @ u))
        if speed > self.r * (1.0 + TOLERANCE):
            cuts.append((u / speed, self.r))
        if tube is not None:
            for e, level in enumerate(self._containment(x, u, h, tube)):
                if level > CONTAINMENT_LEVEL + TOLERANCE:
                    cuts.append(self._containment_cut(x, u, h, tube, e))
        return cuts or None

    def _into_star(self, u: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """
        Scale u by the largest λ ∈ [0, 1] that keeps |λu| ≤ r and A λu ≤ b.

        Both sets contain 0 when b ≥ 0, so this only undoes solver tolerances. A row with
        b < 0 (a pair already closer than γ) does not contain 0: it must hold as solved
        (to 1e-9 relative), else None. Checks allow the rounding of A u, which is far
        below the γ·1e-9 of SEPARATION_ROOM.
        """
        lam = 1.0
        speed = math.sqrt(float(u @ u))
        if speed > self.r * (1.0 - SPEED_ROOM):
            lam = self.r * (1.0 - SPEED_ROOM) / speed
        if not len(b):
            return lam * u
        lhs = A @ u
        over = (lhs > b) & (b >= 0.0)
        if over.any():
            lam = min(lam, float(np.min(b[over] / lhs[over])) * (1.0 - SPEED_ROOM))
        if lam == 1.0 and not (lhs > b).any():
            return u
        u = lam * u
        lhs = A @ u
        # rounding of A u (|A_j||u| ≫ |b_j| near the boundary), far inside SEPARATION_ROOM
        rounding = 1e-12 * (np.sqrt((A * A).sum(axis=1)) * math.sqrt(float(u @ u)) + np.abs(b))
        slack = np.where(b >= 0.0, rounding,
                         rounding + 1e-9 * np.abs(lhs) + 1e-12 * self.settings.gamma ** 2)
        if np.any(lhs > b + slack):
            return None
        return u

    def command(self, X: np.ndarray, u_lq: np.ndarray, h: float, tube: TubeStep | None,
                margin: float = 0.0) -> FilterResult:
        """
        Return the admissible command closest to ``u_lq`` (see the module docstring).

        ``X`` (m, n) are the positions at the start of the step (plan units), ``h`` the
        held step (plan time), ``tube`` where containment is checked (None: not
        enforced), ``margin`` the pose age that inflates γ (plan time; 0 in lockstep).
        """
        X = np.asarray(X, dtype=float).reshape(len(self.settings.max_speeds), -1)
        u_lq = np.asarray(u_lq, dtype=float)
        x = X[self.index]
        A, b = self.pair_rows(X, h, margin)
        admissible = (float(u_lq @ u_lq) <= self.r * self.r and not (A @ u_lq > b).any()
                      and (tube is None
                           or max(self._containment(x, u_lq, h, tube)) <= CONTAINMENT_LEVEL))
        if admissible:
            return FilterResult(u=u_lq, active=False)
        target = u_lq
        if self.settings.deadlock == 'right_hand':
            target = u_lq + RIGHT_HAND_GAIN * _right_turn(u_lq)
        n = len(x)
        u, flag, solves = self._cutting_planes(_EYE[n], -target, A, b, x, h, tube, target)
        relaxed = False
        if u is None and flag == _EXIT_INFEASIBLE and tube is not None:
            # containment cannot be held with (12)-(13): come as close into the tube as we can
            relaxed = True
            s = np.array([0.5 * h, h])
            H = 2.0 * np.einsum('eca,ecb,e->ab', tube.whiten, tube.whiten, s * s)
            offsets = np.einsum('eab,eb->ea', tube.whiten, x - tube.centers)
            f = 2.0 * np.einsum('eca,ec,e->a', tube.whiten, offsets, s)
            u, flag, more = self._cutting_planes(H, f, A, b, x, h, None,
                                                 np.linalg.solve(H, -f))
            solves += more
        if u is not None:
            u = self._into_star(u, A, b)
        if u is None:
            return FilterResult(u=np.zeros(n), active=True, relaxed=relaxed, failed=True,
                                solves=solves)
        return FilterResult(u=u, active=True, relaxed=relaxed, solves=solves)


@dataclass
class FilterLog:
    """
    What the filters did on every member-step of a run, arrays (steps, m).

    ``deviation`` is |u_i − u_i^LQ|; ``solve_s`` the filter's wall time per call [s].
    """

    active: np.ndarray
    relaxed: np.ndarray
    failed: np.ndarray
    deviation: np.ndarray
    solve_s: np.ndarray

    @classmethod
    def empty(cls, steps: int, m: int) -> FilterLog:
        """Return a log of ``steps`` × ``m`` member-steps where nothing happened yet."""
        return cls(active=np.zeros((steps, m), dtype=bool),
                   relaxed=np.zeros((steps, m), dtype=bool),
                   failed=np.zeros((steps, m), dtype=bool),
                   deviation=np.zeros((steps, m)), solve_s=np.zeros((steps, m)))

    def record(self, step: int, i: int, result: FilterResult, u_lq: np.ndarray,
               seconds: float) -> None:
        """Note member ``i``'s filter result on ``step``."""
        self.active[step, i] = result.active
        self.relaxed[step, i] = result.relaxed
        self.failed[step, i] = result.failed
        self.deviation[step, i] = float(np.linalg.norm(result.u - u_lq))
        self.solve_s[step, i] = seconds

    def counts(self) -> FilterCounts:
        """Return the totals metrics.json reports."""
        return FilterCounts(active_steps=int(self.active.sum()),
                            max_deviation=float(self.deviation.max(initial=0.0)),
                            relaxed_steps=int(self.relaxed.sum()),
                            qp_failures=int(self.failed.sum()))


@dataclass(frozen=True)
class FilterCounts:
    """Totals over a run's member-steps (metrics.json, interfaces.md §3)."""

    active_steps: int = 0
    max_deviation: float = 0.0
    relaxed_steps: int = 0
    qp_failures: int = 0

    def __add__(self, other: FilterCounts) -> FilterCounts:
        """Combine the counts of two sets of members (a flight's controllers)."""
        return FilterCounts(self.active_steps + other.active_steps,
                            max(self.max_deviation, other.max_deviation),
                            self.relaxed_steps + other.relaxed_steps,
                            self.qp_failures + other.qp_failures)


class TeamSafety:
    """
    Every member's filter and the tube sampled for them: what ``simulate`` runs.

    A controller holds one :class:`SafetyFilter` and builds the same ``centers`` /
    ``whiten`` arrays from /team/tube; this class only loops over the members.
    """

    def __init__(self, settings: FilterSettings, centers: np.ndarray, whiten: np.ndarray
                 ) -> None:
        """Build every member's filter; ``centers``, ``whiten`` from :func:`tube_steps`."""
        self.settings = settings
        self.filters = [SafetyFilter(i, settings) for i in range(len(settings.max_speeds))]
        self.centers = centers
        self.whiten = whiten

    @classmethod
    def of_plan(cls, plan) -> TeamSafety:
        """Return the team's filters for ``plan`` (its scenario's safety block and tube)."""
        centers, whiten = tube_steps(plan.gains.t, plan.tube)
        return cls(FilterSettings.of_scenario(plan.scenario), centers, whiten)

    def step(self, k: int) -> TubeStep:
        """Return where step ``k``'s containment is checked."""
        return TubeStep(self.centers[k], self.whiten[k])

    def team_command(self, k: int, X: np.ndarray, U_lq: np.ndarray, h: float,
                     log: FilterLog | None = None) -> np.ndarray:
        """Filter every member's LQ command of step ``k``, each from the same X_k; (m, n)."""
        m = len(self.filters)
        X = np.asarray(X, dtype=float).reshape(m, -1)
        U_lq = np.asarray(U_lq, dtype=float).reshape(m, -1)
        tube = self.step(k)
        out = np.empty_like(U_lq)
        for i, member in enumerate(self.filters):
            start = time.perf_counter()
            result = member.command(X, U_lq[i], h, tube)
            seconds = time.perf_counter() - start
            out[i] = result.u
            if log is not None:
                log.record(k, i, result, U_lq[i], seconds)
        return out
