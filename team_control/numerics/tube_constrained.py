"""
Mode constrained: the tube of mode optimal (paper eq 16) under hard constraints.

The ellipsoid moves as in mode optimal (paper eqs 2–4, A, B, C, T constant, B and C
invertible),

    q' = A q + C v,        Q' = T Q + Q Tᵀ + B V Bᵀ,        q(t0) = q0, Q(t0) = Q0,

and Ψ (eq 16, the same weights and conventions as
:class:`team_control.numerics.tube_lq.OptimalTube`; with ``volume_measure: trace``
the β terms weigh tr Q, the paper's Case 4) is minimised subject to

    Q(t) ⪰ ε I,   ⟨v, v⟩ ≤ μ²,  [V, V] ≤ υ²  (5),   λ₋² ≤ [Q, Q] (or tr Q) ≤ λ₊²  (6, 7),
    (q(θ), Q(θ)) ∈ M_σ  (15, ``terminal: hard``),
    dist(E(q(t), Q(t)), O_i(t)) ≥ clearance_i  for every obstacle (Case 2),
    and, with ``safety.filter: barrier``, the team-fit conditions (below).

**Transcription** (direct collocation of the flat outputs). The flight grid's points
t_{k_j}, k_j = round(j·steps/N), j = 0…N, are the nodes τ_j (so every knot of the
tube is a control-step boundary). The decision variables are, at every node, the
centre q_j and a lower-triangular factor L_j; between nodes both are linear in t:

    q(t) = (1 − s) q_j + s q_{j+1},   L(t) = (1 − s) L_j + s L_{j+1},   s = (t − τ_j)/h_j,
    Q(t) = ε I + L(t) L(t)ᵀ,          ε = max(min_eig, ρ_fit²)  (below).

That *is* the tube (:class:`ConstrainedTube` evaluates exactly this at any t; its
knots are its ``breakpoints``): q is piecewise linear, Q piecewise quadratic, and
Q(t) ⪰ ε I holds at every t by construction. Its controls are what eqs 2–3 require of
this path, v = C⁻¹(q' − A q) and V = B⁻¹(Q' − T Q − Q Tᵀ) B⁻ᵀ with q' = (q_{j+1} − q_j)/h_j,
Q' = L'Lᵀ + L L'ᵀ, L' = (L_{j+1} − L_j)/h_j — so the dynamics hold exactly on the whole
horizon, not only at the nodes, and there is no defect constraint. Every quantity is
then a polynomial in s on each interval, written in the Bernstein basis: v is affine,
Q quadratic (control matrices εI + L_jL_jᵀ, εI + (L_jL_{j+1}ᵀ + L_{j+1}L_jᵀ)/2,
εI + L_{j+1}L_{j+1}ᵀ), V affine (T = 0) or quadratic. Ψ's integrals are exact (the
integral of a Bernstein polynomial on [0, 1] is the mean of its coefficients).

**Constraints hold at every t** (hence on the flight grid and between its points), by
the convex-hull property of Bernstein polynomials — a polynomial lies between its
smallest and largest coefficient, and a matrix polynomial's norm is at most the
largest norm of its coefficients:

* eq 5, ⟨v, v⟩ ≤ μ²: v is affine, |v|² convex: its values at both ends of each
  interval (exact);
* eq 5, [V, V] ≤ υ²: the norms of V's Bernstein matrices (exact when T = 0, affine V);
* eqs 6–7: the five Bernstein coefficients of the quartic [Q(s), Q(s)] (or the three
  of the quadratic tr Q(s)) in [λ₋², λ₊²] — node values once per node, the interior
  coefficients per interval (sufficient; they converge to the values as h → 0);
* eq 15: |q_N − m_f|² + [Q_N − M, Q_N − M] ≤ σ² at the last node (exact);
* Q ⪰ min_eig I: by construction.

**Obstacles** (Case 2). An obstacle is a ball B(c(t), ρ) or an ellipsoid E(c(t), S),
c(t) = c + w (t − t0); the tube keeps ``clearance`` δ. A ball: dist(E(q, Q), B(c, ρ)) ≥ δ
iff c ∉ E(q, Q) ⊕ B(r), r = ρ + δ. Kurzhanski's external approximations
E(q, Q) ⊕ B(r) ⊆ E(q, (1 + a)(Q + r² I / a)), a > 0, are tight in every direction for
some a, so "c outside E(q, (1 + a)(Q + r²I/a)) for some a > 0" is *equivalent* to the
clearance, and smooth: with a = e^π (π a decision variable per check point),

    zᵀ N⁻¹ z ≥ 1 + a,   N = Q + (r²/a) I,   z = c − q,

(N⁻¹ through the adjugate, n ≤ 3). An ellipsoid obstacle uses the three-term
approximation E(Q) ⊕ E(S) ⊕ B(δ) ⊆ E((1 + a + b)(Q + S/a + δ² I/b)), tight in every
direction for some a, b > 0, the same way. The condition is imposed at K = 6 check
points per interval (the midpoints of K equal parts), each covering its part of
half-width w_c = h_j/(2K) with the radius inflated by w_c (ℓ_j + |w|): the support
function of E(q, εI + LLᵀ) is qᵀd + √(ε + |Lᵀd|²), so the tube's Hausdorff speed on the
interval is at most ℓ_j = |q'| + ‖L'‖_F, and the obstacle's is |w|. So the clearance
holds at every t, not only at the check points.

**Team fit** (with ``safety.filter: barrier``; team_control/numerics/team_fit.py has the
checks ``plan`` runs). *Reach*: the boundary's inward normal speed is
R(t) = max_d (−ḣ(d))⁺ ≤ |q'| + |L'ᵀd| ≤ |q'| + ‖L'‖_F (from the support function
above), so √(|Δq|² + δ_s²) + √(‖ΔL‖_F² + δ_s²) ≤ max_speed · h_j per interval
(δ_s = 1e-9, smoothing) is a smooth sufficient condition for R(t) ≤ max_speed at every
t (it is exact for a translating circle, √n too strict for a shrinking one, and it also
limits growth). *Packing*: ρ_fit is the smallest radius (to 1e-6 relative, by bisection)
of a ball in which team_fit's hexagonal / FCC lattice search places m points at mutual
distance γ; with ε ≥ ρ_fit², E(t) contains that ball at every t, so the m members fit
(and the necessary Steiner/Oler bound of ``plan`` holds). Sufficient, and strict for a
flat tube.

**Solving**: CasADi builds the NLP once per structure (dimension, intervals, which
bounds, obstacles by kind; the scenario's numbers are parameters) and IPOPT solves it
(exact Hessian, MUMPS). The cold start is the optimal (LQ) tube of the same data
(linear interpolation if that one is ill-posed), with L_j = chol(Q_j − εI).
``ConstrainedTube(..., warm_start=previous)`` starts from a previous solution of the
same structure, its multipliers included. Every inequality is tightened by 1e-9
(relative) so that IPOPT's tolerances cannot leave the returned tube outside a bound.
What no tube can meet is refused before solving (:class:`BadInput`, exit 2, naming the
field): Q(t0) below the packing floor, an obstacle within its clearance of E(t0), an
obstacle covering M_σ. When IPOPT fails (infeasible, iteration limit, ...) the error is
:class:`TubeInfeasible` (an IllPosedError: exit 3), one line with IPOPT's status and the
constraint most violated at its last iterate, normalised by its bound — the one most
likely infeasible.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import hashlib
import math
import sys
import time

import casadi as ca
import numpy as np

from team_control.errors import BadInput
from team_control.numerics.wellposed import IllPosedError
from team_control.scenario import ConstrainedTubeSpec, Horizon, Obstacle

CHECKS_PER_INTERVAL = 6
"""K: obstacle check points per transcription interval."""
SMOOTH = 1e-9
"""δ of √(x² + δ²) in the obstacle rows (√ of the level, smooth where z = 0)."""
GROW_SMOOTH = 1e-3
"""δ_g/√λ_max(Q0) of the smoothed Hausdorff speed √(2(|Δq|² + ‖ΔL‖²) + δ_g²) (a radius
inflation of δ_g/(2K) at most: it keeps the Hessian of the square root bounded)."""
TIGHTEN = 1e-9
"""Relative tightening of every inequality, room for IPOPT's tolerances."""
ACTIVE = 1e-6
"""A constraint is reported active when its NLP slack is below this, relative to its bound."""
FEASIBLE = 1e-7
"""Largest normalised violation accepted from IPOPT (after the tightening, ~1e-10 is usual)."""
PROGRESS_AFTER = 1.0
"""Seconds of solving before the progress line appears (on a terminal)."""
IPOPT_OPTIONS = {
    'ipopt.tol': 1e-9,
    'ipopt.constr_viol_tol': 1e-10,
    'ipopt.acceptable_tol': 1e-7,
    'ipopt.acceptable_constr_viol_tol': 1e-9,
    'ipopt.max_iter': 1000,
    'ipopt.print_level': 0,
    'ipopt.sb': 'yes',
}
WARM_OPTIONS = {
    'ipopt.warm_start_init_point': 'yes',
    'ipopt.warm_start_bound_push': 1e-9,
    'ipopt.warm_start_slack_bound_push': 1e-9,
    'ipopt.warm_start_mult_bound_push': 1e-9,
    'ipopt.mu_strategy': 'monotone',
    'ipopt.mu_init': 1e-6,
}
ACCEPTED = ('Solve_Succeeded', 'Solved_To_Acceptable_Level')
AUX_BOUND = 25.0
"""|log a| ≤ 25 for the parameters a of the external approximations (e^25 ≈ 7e10)."""

Progress = Callable[[int, float, float, float], None]
"""progress(iteration, objective, infeasibility, elapsed seconds) after every IPOPT iteration."""


class TubeInfeasible(IllPosedError):
    """
    IPOPT found no constrained tube: exit status 3, one line.

    ``status`` is IPOPT's return status, ``constraint`` the label of the constraint most
    violated at the last iterate (the most likely infeasible one), ``time`` where.
    """

    def __init__(self, status: str, constraint: str, violation: float, when: float | None,
                 iterations: int, seconds: float) -> None:
        """Record what IPOPT said and which constraint is the likely culprit."""
        super().__init__(when if when is not None else float('nan'), problem='tube')
        self.status = status
        self.constraint = constraint
        self.violation = violation
        where = '' if when is None else f' at t = {when:.6g}'
        culprit = (f'most likely infeasible: {constraint} (violated by {violation:.3g}'
                   f'{where})' if violation > 0 else
                   'the last iterate violates no constraint (IPOPT did not converge)')
        self.text = (f'ellipsoid: mode constrained: no tube found: IPOPT {status} after '
                     f'{iterations} iterations ({seconds:.2f} s); {culprit}')
        self.args = (self.text,)

    def __str__(self) -> str:
        """Return the one-line message."""
        return self.text


# --------------------------------------------------------------------------- small algebra

def tril_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the entries of a lower-triangular n × n factor (row-major)."""
    return np.tril_indices(n)


def sym_matrix(entries: np.ndarray, n: int) -> np.ndarray:
    """Return symmetric Q (..., n, n) from its lower-triangular entries (..., n(n+1)/2)."""
    entries = np.asarray(entries, dtype=float)
    Q = np.zeros(entries.shape[:-1] + (n, n))
    rows, cols = tril_indices(n)
    Q[..., rows, cols] = entries
    Q[..., cols, rows] = entries
    return Q


def sym_entries(Q: np.ndarray) -> np.ndarray:
    """Return the lower-triangular entries of symmetric Q (..., n, n) as (..., n(n+1)/2)."""
    Q = np.asarray(Q, dtype=float)
    n = Q.shape[-1]
    rows, cols = tril_indices(n)
    return 0.5 * (Q[..., rows, cols] + Q[..., cols, rows])


def _sym(entries, n: int, zeros=ca.SX.zeros):
    """Symmetric n × n CasADi matrix from its lower-triangular entries (row-major)."""
    X = zeros(n, n)
    rows, cols = tril_indices(n)
    for k, (i, j) in enumerate(zip(rows, cols)):
        X[int(i), int(j)] = entries[k]
        X[int(j), int(i)] = entries[k]
    return X


def _sx_adj_det(N, n: int):
    """Adjugate and determinant of a symmetric n × n SX matrix (n = 2 or 3)."""
    if n == 2:
        adj = ca.vertcat(ca.horzcat(N[1, 1], -N[0, 1]), ca.horzcat(-N[1, 0], N[0, 0]))
        return adj, N[0, 0] * N[1, 1] - N[0, 1] * N[1, 0]
    if n != 3:
        raise ValueError('dimension must be 2 or 3')
    c = [[N[(i + 1) % 3, (j + 1) % 3] * N[(i + 2) % 3, (j + 2) % 3]
          - N[(i + 1) % 3, (j + 2) % 3] * N[(i + 2) % 3, (j + 1) % 3] for j in range(3)]
         for i in range(3)]
    adj = ca.vertcat(*[ca.horzcat(*[c[j][i] for j in range(3)]) for i in range(3)])
    det = N[0, 0] * c[0][0] + N[0, 1] * c[0][1] + N[0, 2] * c[0][2]
    return adj, det


def _principal_minors(X, n: int) -> list:
    """All principal minors of a symmetric n × n SX matrix (n = 2 or 3): X ⪰ 0 iff all ≥ 0."""
    if n == 2:
        return [X[0, 0], X[1, 1], X[0, 0] * X[1, 1] - X[0, 1] * X[1, 0]]
    out = [X[0, 0], X[1, 1], X[2, 2]]
    for i, j in ((0, 1), (0, 2), (1, 2)):
        out.append(X[i, i] * X[j, j] - X[i, j] * X[j, i])
    out.append(_sx_adj_det(X, 3)[1])
    return out


def _frob2(X):
    return ca.sumsqr(X)


def _inner(X, Y):
    return ca.sum1(ca.sum2(X * Y))


def _bernstein_product(a: list, b: list, inner) -> list:
    """Bernstein coefficients of the product of two polynomials of degrees len − 1."""
    p, r = len(a) - 1, len(b) - 1
    out = []
    for k in range(p + r + 1):
        total = 0
        for i in range(max(0, k - r), min(p, k) + 1):
            total = total + (math.comb(p, i) * math.comb(r, k - i) / math.comb(p + r, k)
                             * inner(a[i], b[k - i]))
        out.append(total)
    return out


def _mean(values: list):
    total = 0
    for v in values:
        total = total + v
    return total / len(values)


def _norm_smooth(x):
    return ca.sqrt(ca.sumsqr(x) + SMOOTH ** 2)


# --------------------------------------------------------------------------- packing radius

def packing_radius(n: int, m: int, gamma: float) -> float:
    """
    Smallest radius (1e-6 relative) of a ball in which team_fit's lattice search puts m points.

    The points are at mutual distance ≥ γ (team_fit.lattice_placement); 0 when m ≤ 1 or
    γ = 0. Bisection between the necessary packing bound and a radius that works.
    """
    if m <= 1 or gamma <= 0:
        return 0.0
    from team_control.numerics.team_fit import lattice_placement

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
    """T = 0: V affine on each interval."""


@dataclass
class _Group:
    """A block of constraints g[start:stop] (each row's scale), for reports and failures."""

    name: str
    label: str
    start: int
    stop: int
    times: np.ndarray
    scale: np.ndarray


class _Params:
    """Named blocks of the NLP's parameter vector."""

    def __init__(self) -> None:
        self.blocks: list[tuple[str, int]] = []

    def add(self, name: str, size: int) -> None:
        self.blocks.append((name, int(size)))

    @property
    def size(self) -> int:
        return sum(size for _, size in self.blocks)

    def split(self, p) -> dict:
        out, k = {}, 0
        for name, size in self.blocks:
            out[name] = p[k:k + size]
            k += size
        return out

    def vector(self, values: dict) -> np.ndarray:
        return np.concatenate([np.ravel(np.asarray(values[name], dtype=float)).reshape(size)
                               for name, size in self.blocks])


class _NLP:
    """The transcribed problem of one structure: CasADi functions and IPOPT solvers."""

    def __init__(self, s: _Structure) -> None:
        self.s = s
        n, N = s.n, s.N
        nl = n * (n + 1) // 2
        self.nl = nl
        K = CHECKS_PER_INTERVAL
        params = _Params()
        for name, size in (('eps', 1), ('A', n * n), ('T', n * n), ('Binv', n * n),
                           ('Cinv', n * n), ('alpha1', 1), ('alpha2', 1), ('beta', 1),
                           ('Dc', n * n), ('Ds', n * n), ('mf', n), ('M', n * n), ('speed', 1),
                           ('q0', n), ('l0', nl), ('t', N + 1), ('t0', 1), ('scale', 1)):
            params.add(name, size)
        for k, kind in enumerate(s.obstacles):
            for name, size in (('c', n), ('w', n), ('wn', 1), ('r', 1)):
                params.add(f'o{k}_{name}', size)
            if kind == 'ellipsoid':
                params.add(f'o{k}_S', n * n)
        self.params = params
        P = ca.MX.sym('p', params.size)
        pp = params.split(P)

        # ------------------------------------------------------------ one interval
        qa, qb = ca.SX.sym('qa', n), ca.SX.sym('qb', n)
        la, lb = ca.SX.sym('la', nl), ca.SX.sym('lb', nl)
        h, eps, scale, speed, kappa, span = (ca.SX.sym(name) for name in
                                             ('h', 'eps', 'scale', 'speed', 'kappa', 'span'))
        A, T, Binv, Cinv = (ca.reshape(ca.SX.sym(name, n * n), n, n)
                            for name in ('A', 'T', 'Binv', 'Cinv'))
        a1, a2, beta = ca.SX.sym('a1'), ca.SX.sym('a2'), ca.SX.sym('beta')
        I = ca.SX.eye(n)  # noqa: E741 - the identity, as in the paper
        Qa, Qb = _sym(la, n), _sym(lb, n)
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
            # the middle Bernstein coefficient of the convex quadratic [Q(s), Q(s)]
            'size_inner': _inner(Qa, Qb),
        }
        if s.reach:
            # Q' + κ Q(t) ⪰ 0 on the interval (at both ends: it is affine), and
            # |q'| + (κ/2) [Q, Q]^(1/4) ≤ max_speed at both ends
            minors, rows = [], []
            move = ca.sqrt(ca.sumsqr(dq) + (GROW_SMOOTH * scale / span) ** 2)
            for X in (Qa, Qb):
                minors += _principal_minors(dQ + kappa * X, n)
                rows.append(move + 0.5 * kappa * (ca.sumsqr(X)) ** 0.25)
            outs['reach_shape'] = ca.vertcat(*minors)
            outs['reach_speed'] = ca.vertcat(*rows)
        ins = [qa, la, qb, lb, h, eps, ca.vec(A), ca.vec(T), ca.vec(Binv), ca.vec(Cinv),
               a1, a2, beta, speed, kappa, scale, span]
        self.out_names = list(outs)
        self.interval = ca.Function('interval', ins, list(outs.values()))
        ln = ca.SX.sym('l', nl)
        Qn = _sym(ln, n)
        self.node = ca.Function('node', [ln, eps], [ca.trace(Qn) if s.trace else ca.sumsqr(Qn),
                                                    ca.vertcat(*_principal_minors(Qn - eps * I,
                                                                                  n))])

        # ------------------------------------------------------------ obstacles
        sc, tc, wn, r, t0 = (ca.SX.sym(name) for name in ('sc', 'tc', 'wn', 'r', 't0'))
        c, w = ca.SX.sym('c', n), ca.SX.sym('w', n)
        half = 0.5 / K
        # E(q(s), Q(s)) for |s − s_c| ≤ half lies in E(q_c, Q_c + half ‖ΔQ‖ I) ⊕ B(half |Δq|)
        grow_Q = half * ca.sqrt(ca.sumsqr(Qb - Qa) + (GROW_SMOOTH * scale * scale) ** 2)
        grow_q = half * ca.sqrt(ca.sumsqr(qb - qa) + (GROW_SMOOTH * scale) ** 2)
        Qc = (1 - sc) * Qa + sc * Qb + grow_Q * I
        qc = (1 - sc) * qa + sc * qb
        z = c + w * (tc - t0) - qc
        rr = r + grow_q + wn * half * h
        self.obstacle_fns = {}
        for kind in ('sphere', 'ellipsoid'):
            if kind == 'sphere':
                pa = ca.SX.sym('pa')
                a = ca.exp(pa)
                Nm = Qc + (rr * rr / a) * I
                spread = 1 + a
                aux, extra = [pa], []
            else:
                pa, pb = ca.SX.sym('pa'), ca.SX.sym('pb')
                a, b = ca.exp(pa), ca.exp(pb)
                S = ca.reshape(ca.SX.sym('S', n * n), n, n)
                Nm = Qc + S / a + (rr * rr / b) * I
                spread = 1 + a + b
                aux, extra = [pa, pb], [ca.vec(S)]
            adj, det = _sx_adj_det(Nm, n)
            level = ca.sqrt(ca.mtimes([z.T, adj, z]) / (det * spread) + SMOOTH ** 2)
            self.obstacle_fns[kind] = ca.Function(
                f'obstacle_{kind}',
                [qa, la, qb, lb, h, eps, scale, sc, tc, c, w, wn, r, t0, ca.vertcat(*aux),
                 *extra], [level])

        # ------------------------------------------------------------ assemble
        nq, nL = n * N, nl * N
        nk = N if s.reach else 0
        self.n_aux = [1 if kind == 'sphere' else 2 for kind in s.obstacles]
        n_x = nq + nL + nk + K * N * sum(self.n_aux)
        X = ca.MX.sym('x', n_x)
        qn_all = ca.reshape(X[:nq], n, N)
        ln_all = ca.reshape(X[nq:nq + nL], nl, N)
        kappa_all = X[nq + nL:nq + nL + nk].T if s.reach else ca.MX.zeros(1, N)
        q_a = ca.horzcat(pp['q0'], qn_all[:, :N - 1])
        l_a = ca.horzcat(pp['l0'], ln_all[:, :N - 1])
        times = pp['t']
        h_all = (times[1:] - times[:N]).T
        shared = [pp['eps'], pp['A'], pp['T'], pp['Binv'], pp['Cinv'], pp['alpha1'],
                  pp['alpha2'], pp['beta'], pp['speed']]
        mapped = dict(zip(self.out_names, self.interval.map(N)(
            q_a, l_a, qn_all, ln_all, h_all, *shared, kappa_all, pp['scale'],
            times[N] - times[0])))
        J = ca.sum2(mapped['cost'])
        qN, lN = qn_all[:, N - 1], ln_all[:, N - 1]
        QN = _sym(lN, n, ca.MX.zeros)
        Dc, Ds, M = (ca.reshape(pp[name], n, n) for name in ('Dc', 'Ds', 'M'))
        dqN, dQN = qN - pp['mf'], QN - M
        J = J + ca.mtimes([dqN.T, Dc, dqN]) + ca.trace(ca.mtimes([dQN, Ds, dQN]))

        g, self.layout = [], []

        def add(name: str, expr) -> None:
            self.layout.append((name, int(expr.numel())))
            g.append(ca.vec(expr))

        node_measure, node_minors = self.node.map(N)(ln_all, pp['eps'])
        add('floor', node_minors)

        if s.mu:
            add('center_speed', mapped['center_speed'])
        if s.upsilon:
            add('shape_rate', mapped['shape_rate'])
        if s.lower or s.upper:
            add('size_nodes', node_measure)
        if s.lower and not s.trace:
            add('size_inner', mapped['size_inner'])
        if s.terminal:
            add('target', ca.sumsqr(dqN) + ca.sumsqr(dQN))
        if s.reach:
            add('reach_shape', mapped['reach_shape'])
            add('reach_speed', mapped['reach_speed'])
        offset = nq + nL + nk
        seg = np.repeat(np.arange(N), K)
        frac = np.tile((np.arange(K) + 0.5) / K, N)
        self.check_segment, self.check_fraction = seg, frac
        sel = [int(j) for j in seg]
        for k, kind in enumerate(s.obstacles):
            count = self.n_aux[k]
            aux = ca.reshape(X[offset:offset + count * K * N], count, K * N)
            offset += count * K * N
            h_c = h_all[:, sel]
            t_c = times[sel].T + frac[None, :] * h_c
            args = [q_a[:, sel], l_a[:, sel], qn_all[:, sel], ln_all[:, sel], h_c, pp['eps'],
                    pp['scale'], ca.DM(frac).T, t_c, pp[f'o{k}_c'], pp[f'o{k}_w'],
                    pp[f'o{k}_wn'], pp[f'o{k}_r'], pp['t0'], aux]
            if kind == 'ellipsoid':
                args.append(pp[f'o{k}_S'])
            add(f'obstacle{k}', self.obstacle_fns[kind].map(K * N)(*args))
        self.n_x = n_x
        self.n_kappa = nk
        self.lbx = np.full(n_x, -np.inf)
        self.ubx = np.full(n_x, np.inf)
        import os as _os
        self.lbx[nq + nL:nq + nL + nk] = float(_os.environ.get('KMIN', '0'))
        self.lbx[nq + nL + nk:] = -AUX_BOUND
        self.ubx[nq + nL + nk:] = AUX_BOUND
        self.g = ca.vertcat(*g)
        self.n_g = int(self.g.numel())
        # every row is divided by its scale (a parameter): IPOPT's barrier then sees O(1) slacks
        G = ca.MX.sym('row_scale', self.n_g)
        self.f = J
        self.x = X
        self.p = P
        self.nlp = {'x': X, 'p': ca.vertcat(P, G), 'f': J, 'g': self.g * G}
        self.functions = ca.Function('nlp_fg', [X, P], [J, self.g])
        self._solvers: dict[bool, object] = {}
        self.callback: _Callback | None = None

    def solver(self, warm: bool):
        """Return IPOPT on this NLP (built on first use; ``warm`` takes warm-start options)."""
        if warm not in self._solvers:
            if self.callback is None:
                self.callback = _Callback(self.n_x, self.n_g, self.params.size + self.n_g)
            options = {'expand': True, 'print_time': False, 'iteration_callback': self.callback,
                       **IPOPT_OPTIONS}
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

    def get_sparsity_in(self, i: int):  # noqa: D102 - CasADi hook
        name = ca.nlpsol_out(i)
        if name == 'f':
            return ca.Sparsity.scalar()
        if name in ('x', 'lam_x'):
            return ca.Sparsity.dense(self.nx)
        if name in ('g', 'lam_g'):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):  # noqa: D102, A003 - CasADi hook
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
    """Return the grid indices of the nodes: round(j·steps/N), j = 0 … N (increasing)."""
    if not 1 <= intervals <= steps:
        raise ValueError(f'intervals must be in [1, {steps}], got {intervals}')
    return np.round(np.arange(intervals + 1) * steps / intervals).astype(int)


@dataclass(frozen=True)
class ConstraintSummary:
    """
    One constraint group at the NLP's solution.

    ``margin`` is the smallest slack of the group in the NLP's own terms (bound minus
    value for upper bounds, normalised by ``scale``), ``time`` where; ``active`` when
    that slack is below :data:`ACTIVE`; ``multiplier`` the largest |Lagrange multiplier|
    of the group (its shadow price).
    """

    name: str
    label: str
    margin: float
    time: float
    active: bool
    multiplier: float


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
    groups: list = field(default_factory=list)


class ConstrainedTube:
    """
    ``mode: constrained``: the tube of Ψ (eq 16) under hard constraints (module docstring).

    Build with ``ConstrainedTube(spec, t0, θ, steps)`` (or :func:`build_tube`). The tube is
    the transcription's interpolant itself: q, L linear between the nodes, Q = εI + LLᵀ.
    ``cost`` is Ψ without the constant terms (as :class:`OptimalTube.cost`),
    ``cost_with_constants`` with them; ``summary`` lists every constraint group with
    its NLP margin, activity and multiplier; ``solution`` holds IPOPT's answer.
    """

    def __init__(self, spec: ConstrainedTubeSpec, t0: float, theta: float, steps: int,
                 warm_start: ConstrainedTube | None = None,
                 progress: Progress | None = None) -> None:
        """Solve the NLP (raises BadInput for what no tube can meet, TubeInfeasible on failure)."""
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
        self.eps = max(float(spec.min_eig), self.fit_radius ** 2)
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
        self._solve(warm_start, progress)

    # ---------------------------------------------------------------- evaluation
    def _segment(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        j = np.clip(np.searchsorted(self.node_t, t, side='right') - 1, 0, len(self.node_t) - 2)
        h = self.node_t[j + 1] - self.node_t[j]
        return j, (t - self.node_t[j]) / h

    def _pieces(self, t: np.ndarray):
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

    # ---------------------------------------------------------------- costs
    @property
    def constant_cost(self) -> float | None:
        """(θ − t0)(β1 λ₊² − β2 λ₋²), Ψ's constant terms (None if a needed λ is missing)."""
        w, b = self.spec.weights, self.spec.bounds
        total = 0.0
        for beta, lam, sign in ((w.beta1, b.lambda_plus, 1.0), (w.beta2, b.lambda_minus, -1.0)):
            if beta != 0.0:
                if lam is None:
                    return None
                total += sign * beta * lam ** 2
        return (self.theta - self.t0) * total

    @property
    def cost_with_constants(self) -> float | None:
        """Ψ of eq 16 including its constant terms (None if a needed λ is not given)."""
        constant = self.constant_cost
        return None if constant is None else self.cost + constant

    # ---------------------------------------------------------------- solving
    def _parameters(self) -> dict:
        spec = self.spec
        w = spec.weights
        values = {
            'eps': self.eps, 'A': self.A.T, 'T': self.T.T, 'Binv': self.Binv.T,
            'Cinv': self.Cinv.T, 'alpha1': w.alpha1, 'alpha2': w.alpha2,
            'beta': (w.beta2 - w.beta1), 'Dc': np.asarray(w.D_center).T,
            'Ds': np.asarray(w.D_shape).T, 'mf': spec.target.center,
            'M': np.asarray(spec.target.shape).T,
            'speed': self.max_speed if self.max_speed is not None else 0.0,
            'q0': spec.center, 'l0': sym_entries(spec.shape), 't': self.node_t, 't0': self.t0,
            'scale': math.sqrt(float(np.linalg.eigvalsh(np.asarray(spec.shape))[-1])),
        }
        for k, o in enumerate(spec.obstacles):
            values[f'o{k}_c'] = o.center
            values[f'o{k}_w'] = o.velocity
            values[f'o{k}_wn'] = float(np.linalg.norm(o.velocity))
            if o.kind == 'sphere':
                values[f'o{k}_r'] = float(o.radius) + o.clearance
            else:
                values[f'o{k}_r'] = o.clearance
                values[f'o{k}_S'] = np.asarray(o.shape, dtype=float).T
        return values

    def _bounds(self, nlp: _NLP) -> tuple[np.ndarray, np.ndarray, list[_Group]]:
        spec, b = self.spec, self.spec.bounds
        K = CHECKS_PER_INTERVAL
        lbg, ubg, groups = [], [], []
        start = 0
        node_t = self.node_t
        h = np.diff(node_t)

        def along(per: int) -> np.ndarray:
            """Return the times of ``per`` rows per interval at its ends (one row: its start)."""
            return (node_t[:-1, None] + h[:, None] * np.linspace(0, 1, per)[None]).ravel()

        measure = 'tr Q' if spec.volume_measure == 'trace' else '[Q,Q]'
        lam_lo = None if b.lambda_minus is None else b.lambda_minus ** 2
        lam_hi = None if b.lambda_plus is None else b.lambda_plus ** 2
        shape_scale = float(np.linalg.eigvalsh(np.asarray(spec.shape, dtype=float))[-1])
        span = self.theta - self.t0
        speed = self.max_speed if self.max_speed is not None else 1.0
        for name, size in nlp.layout:
            per = max(size // self.spec.intervals, 1)
            if name == 'floor':
                lo, hi, label = 0.0, None, 'Q(t) >= eps I (minors of Q_j - eps I)'
                times = np.repeat(node_t[1:], per)
            elif name == 'center_speed':
                lo, hi, label, times = None, b.mu ** 2, '<v,v> <= mu^2 (5)', along(per)
            elif name == 'shape_rate':
                lo, hi, label, times = None, b.upsilon ** 2, '[V,V] <= upsilon^2 (5)', along(per)
            elif name == 'size_nodes':
                label = f'{measure} in [lambda-^2, lambda+^2] (6, 7)'
                lo, hi, times = lam_lo, lam_hi, node_t[1:]
            elif name == 'size_inner':
                lo, hi, label = lam_lo, None, '[Q,Q] >= lambda-^2 between nodes (7)'
                times = node_t[:-1] + 0.5 * h
            elif name == 'target':
                lo, hi, label = None, spec.target.sigma ** 2, 'target set M_sigma (15)'
                times = np.array([self.theta])
            elif name == 'reach_shape':
                lo, hi, label = 0.0, None, "reach: Q' + kappa Q >= 0"
                times = np.repeat(node_t[:-1], per)
            elif name == 'reach_speed':
                lo, hi = None, self.max_speed
                label = "reach: |q'| + (kappa/2)[Q,Q]^(1/4) <= max_speed"
                times = along(per)
            else:
                k = int(name[len('obstacle'):])
                lo, hi, label = 1.0, None, f'clear of {spec.obstacles[k].name}'
                times = (node_t[:-1, None] + h[:, None] * ((np.arange(K) + 0.5) / K)[None]).ravel()
            if name in ('floor', 'reach_shape'):
                # minors of order 1, 1, 2 (2-D) or 1, 1, 1, 2, 2, 2, 3 (3-D), per matrix
                order = np.array([1, 1, 2] if self.dimension == 2 else [1, 1, 1, 2, 2, 2, 3])
                unit = shape_scale if name == 'floor' else shape_scale / span
                scale = unit ** np.resize(order, size).astype(float)
            elif name == 'reach_speed':
                scale = np.full(size, speed)
            else:
                scale = np.full(size, max(abs(hi) if hi is not None else 0.0,
                                          abs(lo) if lo is not None else 0.0))
            scale = np.maximum(scale, 1e-300)
            up = np.full(size, np.inf) if hi is None else np.full(size, hi - TIGHTEN * scale)
            down = np.full(size, -np.inf) if lo is None else np.full(size, lo + TIGHTEN * scale)
            lbg.append(down)
            ubg.append(up)
            groups.append(_Group(name, label, start, start + size, times, scale))
            start += size
        if not groups:
            return np.zeros(0), np.zeros(0), groups
        return np.concatenate(lbg), np.concatenate(ubg), groups

    def _initial_guess(self, nlp: _NLP, values: dict) -> np.ndarray:
        spec = self.spec
        t = self.node_t[1:]
        q = Q = None
        try:
            from team_control.numerics.tube_lq import OptimalTube
            from team_control.scenario import OptimalTubeSpec

            base = OptimalTube(OptimalTubeSpec(
                center=spec.center, shape=spec.shape, target=spec.target, A=spec.A, B=spec.B,
                C=spec.C, T=spec.T, weights=spec.weights, bounds=spec.bounds),
                self.t0, self.theta)
            q, Q = base.evaluate(t)
        except (IllPosedError, ValueError, RuntimeError):
            pass
        if q is None:
            a = ((t - self.t0) / (self.theta - self.t0))[:, None]
            q = (1 - a) * spec.center + a * spec.target.center
            Q = (1 - a[:, :, None]) * spec.shape + a[:, :, None] * spec.target.shape
        q = self._detour(t, q, Q)
        Q = project_floor(Q, self.eps)
        x = [q.ravel(), sym_entries(Q).ravel()]
        q_all = np.concatenate([np.asarray(spec.center, dtype=float)[None], q])
        Q_all = np.concatenate([np.asarray(spec.shape, dtype=float)[None], Q])
        if nlp.n_kappa:
            x.append(_kappa_guess(Q_all, np.diff(self.node_t)))
        x += self._aux_guess(q_all, Q_all, nlp)
        return np.concatenate(x)

    def _aux_guess(self, q_all: np.ndarray, Q_all: np.ndarray, nlp: _NLP) -> list:
        """Log-parameters of the external approximations, tight towards each obstacle centre."""
        spec = self.spec
        seg, frac = nlp.check_segment, nlp.check_fraction
        qc = (1 - frac)[:, None] * q_all[seg] + frac[:, None] * q_all[seg + 1]
        Qc = (1 - frac)[:, None, None] * Q_all[seg] + frac[:, None, None] * Q_all[seg + 1]
        tc = self.node_t[seg] + frac * np.diff(self.node_t)[seg]
        out = []
        for o in spec.obstacles:
            d = o.center_at(tc, self.t0) - qc
            d = d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
            pQ = np.sqrt(np.einsum('ti,tij,tj->t', d, Qc, d))
            r = float(o.radius) + o.clearance if o.kind == 'sphere' else max(o.clearance, 1e-6)
            pb = np.clip(np.log(r / pQ), -AUX_BOUND, AUX_BOUND)
            if o.kind == 'sphere':
                out.append(pb)
            else:
                pS = np.sqrt(np.einsum('ti,ij,tj->t', d, np.asarray(o.shape), d))
                pa = np.clip(np.log(pS / pQ), -AUX_BOUND, AUX_BOUND)
                out.append(np.stack([pa, pb]).T.ravel())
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
        args = {'p': np.concatenate([p, 1.0 / row]), 'lbg': lbg / row, 'ubg': ubg / row,
                'lbx': nlp.lbx, 'ubx': nlp.ubx}
        if warm:
            args.update(x0=warm_start.solution.x, lam_x0=warm_start.solution.lam_x,
                        lam_g0=warm_start.solution.lam_g * row)
        else:
            args['x0'] = self._initial_guess(nlp, values)
        reporter = progress if progress is not None else _terminal_progress()
        nlp.callback.iterations = 0
        nlp.callback.target = (lambda k, f, _: reporter(k, f, float('nan'),
                                                        time.perf_counter() - built))
        try:
            result = solver(**args)
        finally:
            nlp.callback.target = None
            if progress is None:
                reporter(-1, 0.0, 0.0, 0.0)
        solved = time.perf_counter()
        stats = solver.stats()
        status = str(stats.get('return_status', 'unknown'))
        iterations = int(stats.get('iter_count', nlp.callback.iterations))
        x = np.asarray(result['x']).ravel()
        g = np.asarray(result['g']).ravel() * row
        violation, worst = _violations(g, lbg, ubg, groups)
        if status not in ACCEPTED or violation > FEASIBLE or not np.all(np.isfinite(x)):
            group, when = worst
            raise TubeInfeasible(status, group.label if group else '(none)', violation, when,
                                 iterations, solved - built)
        self.solution = Solution(x=x, lam_x=np.asarray(result['lam_x']).ravel(),
                                 lam_g=np.asarray(result['lam_g']).ravel() / row, g=g, lbg=lbg,
                                 ubg=ubg, p=p, status=status, iterations=iterations,
                                 build_seconds=built - started, solve_seconds=solved - built,
                                 groups=groups)
        n, N, nl = self.dimension, self.spec.intervals, nlp.nl
        q = x[:n * N].reshape(N, n)
        ls = x[n * N:n * N + nl * N].reshape(N, nl)
        self.node_q = np.concatenate([np.asarray(self.spec.center, dtype=float)[None], q])
        # IPOPT leaves the floor's minors within ~1e-10 of their bound: lift the few nodes whose
        # λ_min is below ε by that much, so that Q(t) ⪰ εI holds exactly (by convexity between)
        self.node_Q = lift_floor(sym_matrix(np.concatenate([values['l0'][None], ls]), n),
                                 self.eps)
        self.node_Q[0] = np.asarray(self.spec.shape, dtype=float)
        self.cost = float(result['f'])
        """Ψ at the solution without the constant terms (θ − t0)(β1 λ₊² − β2 λ₋²)."""
        self.summary = _summaries(self.solution)

    def group(self, name: str) -> ConstraintSummary:
        """Return the summary of constraint group ``name`` (KeyError if the NLP has none)."""
        for item in self.summary:
            if item.name == name:
                return item
        raise KeyError(name)

    def dual_bound(self, other) -> tuple[float, float]:
        """
        Return (Ψ_N(x̂), Σ λ_i (g_i(x̂) − b_i)) for ``other`` tube projected on the transcription.

        x̂: q_j = q(τ_j), L_j = chol(Q(τ_j) − εI) of ``other`` (e.g. the optimal tube); Ψ_N is the
        NLP's cost of its interpolant, the sum the price of the constraints the multipliers
        λ of this solution put on x̂ (b_i the bound each multiplier belongs to). For a convex
        problem (the centre part always is) Ψ ≤ Ψ_N(x̂) + price (Lagrangian duality).
        """
        nlp = _nlp(self.structure)
        q, Q = other.evaluate(self.node_t[1:])
        Q = project_floor(Q, self.eps)
        x = np.concatenate([q.ravel(), sym_entries(Q).ravel(),
                            self.solution.x[(self.dimension + nlp.nl) * self.spec.intervals:]])
        if nlp.n_kappa:
            Q_all = np.concatenate([np.asarray(self.spec.shape, dtype=float)[None], Q])
            k0 = (self.dimension + nlp.nl) * self.spec.intervals
            x[k0:k0 + nlp.n_kappa] = _kappa_guess(Q_all, np.diff(self.node_t))
        f, g = nlp.functions(x, self.solution.p)
        g = np.asarray(g).ravel()
        lam = self.solution.lam_g
        bound = np.where(lam > 0, self.solution.ubg, self.solution.lbg)
        terms = np.where(lam != 0, lam * (g - bound), 0.0)
        return float(f), float(np.sum(terms[np.isfinite(terms)]))


def _kappa_guess(Q: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Smallest κ_j ≥ 0 with Q' + κ_j Q ⪰ 0 at both ends of every interval, times 1.1 (+ 1e-3)."""
    dQ = np.diff(Q, axis=0) / h[:, None, None]
    worst = np.zeros(len(h))
    for X in (Q[:-1], Q[1:]):
        lam = np.linalg.eigvals(np.linalg.solve(X, dQ)).real.min(axis=1)
        worst = np.maximum(worst, -lam)
    return 1.1 * worst + 1e-3 / max(float(np.sum(h)), 1e-300)


def project_floor(Q: np.ndarray, eps: float) -> np.ndarray:
    """Return Q (T, n, n) with each eigenvalue below ε·(1 + 1e-3) raised to it."""
    Q = 0.5 * (np.asarray(Q, dtype=float) + np.swapaxes(np.asarray(Q, dtype=float), 1, 2))
    e, U = np.linalg.eigh(Q)
    e = np.maximum(e, eps * (1.0 + 1e-3))
    return np.einsum('tij,tj,tkj->tik', U, e, U)


def lift_floor(Q: np.ndarray, eps: float) -> np.ndarray:
    """Return Q + (ε − λ_min(Q))⁺ I per matrix (T, n, n): λ_min ≥ ε exactly, others unchanged."""
    Q = 0.5 * (np.asarray(Q, dtype=float) + np.swapaxes(np.asarray(Q, dtype=float), 1, 2))
    low = np.linalg.eigvalsh(Q)[:, 0]
    lift = np.maximum(eps - low, 0.0)
    lift = np.where(lift > 0, lift + 4 * np.finfo(float).eps * np.abs(Q).max(axis=(1, 2)), 0.0)
    return Q + lift[:, None, None] * np.eye(Q.shape[-1])


def _violations(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray,
                groups: list[_Group]) -> tuple[float, tuple[_Group | None, float | None]]:
    """Largest violation of g ∈ [lbg, ubg] relative to each group's scale, and where."""
    worst, where = 0.0, (None, None)
    for group in groups:
        sl = slice(group.start, group.stop)
        over = np.maximum(g[sl] - ubg[sl], lbg[sl] - g[sl]) / group.scale
        over = np.where(np.isfinite(over), over, np.inf)
        if over.size and np.max(over) > worst:
            k = int(np.argmax(over))
            worst, where = float(np.max(over)), (group, float(group.times[k]))
    return worst, where


def _summaries(solution: Solution) -> tuple[ConstraintSummary, ...]:
    out = []
    for group in solution.groups:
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
    """Refuse (BadInput, exit 2) what no tube can meet, naming the field."""
    from team_control.numerics.obstacles import obstacle_separation, point_ellipsoid_distance

    spec, n = tube.spec, tube.dimension
    Q0 = np.asarray(spec.shape, dtype=float)
    low = float(np.linalg.eigvalsh(Q0)[0])
    if tube.fit_radius ** 2 >= low:
        team = spec.team
        raise BadInput(f'min_separation: mode constrained keeps a ball of radius '
                       f'{tube.fit_radius:.4g} (where {team.members} members at mutual distance '
                       f'{team.gamma:g} fit) inside the tube, but Q(t0) = ellipsoid.shape has '
                       f'smallest semi-axis {math.sqrt(low):.4g}')
    q0 = np.asarray(spec.center, dtype=float)[None]
    for i, o in enumerate(spec.obstacles):
        field_name = f'obstacles[{i}] ({o.name})'
        sep = float(obstacle_separation(o, q0, Q0[None], np.array([tube.t0]), tube.t0)[0])
        if sep < o.clearance:
            raise BadInput(f'{field_name}: the initial tube E(t0) is {sep:.4g} from it '
                           f'(negative: overlapping), less than its clearance {o.clearance:g}; '
                           'no tube can keep the clearance')
        if spec.terminal == 'hard':
            c = o.center_at(np.array([tube.theta]), tube.t0)
            m_f = np.asarray(spec.target.center, dtype=float)[None]
            if o.kind == 'sphere':
                depth = float(np.linalg.norm(m_f - c)) - float(o.radius)
            else:
                depth = float(point_ellipsoid_distance(m_f, c, o.shape)[0])
            room = depth + spec.target.sigma - o.clearance - math.sqrt(tube.eps)
            if room < 0:
                raise BadInput(f'{field_name}: covers the target set: every centre within '
                               f'sigma = {spec.target.sigma:g} of target_center is closer than '
                               f'clearance {o.clearance:g} + the smallest semi-axis '
                               f'{math.sqrt(tube.eps):.3g} to it at theta = {tube.theta:g}, so no '
                               'tube in M_sigma (eq 15) keeps the clearance')
    del n


# --------------------------------------------------------------------------- entry point

def spec_digest(spec: ConstrainedTubeSpec, t0: float, theta: float, steps: int) -> str:
    """Hash everything the constrained tube depends on (for the in-process cache)."""
    from team_control.numerics.plan import _plain

    text = repr((_plain(spec), float(t0), float(theta), int(steps)))
    return hashlib.sha256(text.encode()).hexdigest()


def constrained_tube(spec: ConstrainedTubeSpec, horizon: Horizon,
                     warm_start: ConstrainedTube | None = None,
                     progress: Progress | None = None) -> ConstrainedTube:
    """
    Return the constrained tube of ``spec`` on ``horizon`` (cached per spec in this process).

    The cache makes the several :func:`build_tube` calls of one command solve once; a
    cached tube is returned as is (the same object), whatever ``warm_start`` says.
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
    """Return the kinds of the obstacles, in order (the NLP structure depends on them)."""
    return tuple(o.kind for o in obstacles)
