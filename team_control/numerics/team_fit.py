"""
Can the team be a team motion in this tube? (paper Definition 1: eqs 12–14 for all t.)

Before anything flies, ``team-control plan`` checks the three things a tube must allow
for the members to hold (12) |u_i| ≤ s_i (s_i = max_speed of member i), (13)
|x_i − x_j| ≥ γ and (14) x_i ∈ E(t) = {p : (p − q)ᵀQ⁻¹(p − q) ≤ 1} at every instant.
Everything here is numpy only and works on any :class:`~team_control.numerics.tube.Tube`.

1. Reach (eqs 12 and 14): can a member on the boundary stay inside?
   E(t) is the convex set whose support function is h(d, t) = qᵀd + √(dᵀQd) (d a unit
   vector). A member at the boundary point x with outward unit normal d
   (d ∝ Q⁻¹(x − q), so |Q⁻¹(x − q)| = 1/√(dᵀQd)) sees g = (x − q)ᵀQ⁻¹(x − q) − 1 change
   at the rate

       g' = 2 |Q⁻¹(x − q)| (dᵀu − ḣ(d)),   ḣ(d) = q'ᵀd + dᵀQ'd / (2 √(dᵀQd)),

   ḣ(d) being the normal speed of the boundary at that point. The member stays inside
   iff it can make dᵀu ≤ ḣ(d); the best it can do with |u| ≤ s is dᵀu = −s. The normal
   map is a bijection from the boundary onto the unit sphere, so **every** point of
   E(t) can be held iff

       s ≥ R(t) = max over unit d of (−ḣ(d, t))⁺,

   the fastest inward normal speed of the boundary. If s ≥ R(t) for all t, E is a
   viability tube of x' = u, |u| ≤ s (Nagumo's theorem for a moving convex set): a
   member that starts inside can always stay inside. If s < R(t*), a member sitting on
   the boundary point with the worst normal d* at t* leaves E whatever it does, so
   containment cannot be guaranteed. R is exact; the two bounds one might use instead
   are not: max |ḣ| is too strict (a growing circle, ḣ = r' > 0, needs no speed at
   all), and |q'| + max (−dᵀQ'd / (2√(dᵀQd)))⁺ is only an upper bound of R (equal
   when the worst directions of the two terms coincide). Analytic cases (tested): a
   translating circle needs R = |q'|, a circle of radius r(t) shrinking needs R = −r',
   an ellipse rotating about its centre at rate ω needs the largest inward normal
   component of the boundary velocity ω J x.

   The filter holds (14) at the grid times: from x_k ∈ E_k = E(t_k) a member reaches
   E_{k+1} with one held command iff dist(x_k, E_{k+1}) ≤ s·h. Over all x_k ∈ E_k
   (convex sets: A ⊂ B + εB₁ iff h_A ≤ h_B + ε) that is

       s ≥ e_k / h,   e_k = max over unit d of (h_k(d) − h_{k+1}(d))⁺,

   the excess of E_k over E_{k+1}. e_k / h → R as h → 0 and e_k / h ≤ max of R over the
   step, so it also catches what the sampling of R between grid times could miss. The
   **required speed** reported is the larger of max_k R(t_k) (on the grid, both sides
   of every breakpoint) and max_k e_k / h; for the analytic cases above both are exact.

   q' and Q' come from the tube: waypoints v = q', V = Q' (the right derivative; the
   left one at breakpoints); mode optimal q' = A q + C v, Q' = T Q + Q Tᵀ + B V Bᵀ
   (paper eqs 2–3); any other tube a finite difference of ``evaluate``. The maxima
   over d start from 64 directions on the circle (2-D) or a 200-point Fibonacci
   sphere (3-D), plus ±the eigenvectors of Q and Q' (of Q_{k+1} − Q_k for e_k) and
   ±q' / |q'|, and are then refined by a pattern search on the sphere to ~1e-9 rad.

2. Packing (eqs 13 and 14): do m members at mutual distance γ fit in E(t)?
   *Necessary.* The balls of radius r = γ/2 around the members are disjoint and lie in
   E ⊕ rB, so m ≤ vol(E ⊕ rB) / vol(rB), with Steiner's formula (a_l = √λ_l(Q), the
   means over unit d)

       2-D: vol(E ⊕ rB) = π a1 a2 + P r + π r²,           P = 2π mean √(dᵀQd),
       3-D: vol(E ⊕ rB) = V + S r + M r² + (4π/3) r³,   V = (4π/3) a1 a2 a3,
            S = 4π mean √(d1²(a2a3)² + d2²(a1a3)² + d3²(a1a2)²)   (Cauchy),
            M = 4π mean √(dᵀQd)   (integrated mean curvature).

   In 2-D Oler's inequality (1961) is tighter and also necessary: at most
   (2/√3) A/γ² + P/(2γ) + 1 points at mutual distance ≥ γ fit in a convex set of
   area A and perimeter P. The capacity is the smaller of the two; the means are by
   trapezoid (circle, 512 angles) and Gauss–Legendre × trapezoid (sphere, 48 × 96)
   quadrature. (safety-notes.md §3 writes the bound as m (γ/2)ⁿ ≤ Π (a_l + γ/2). The
   ellipsoid with semi-axes a_l + r lies *inside* E ⊕ rB — ‖diag(a + r) d‖ ≤ ‖diag(a)
   d‖ + r — not around it, so the volume argument does not give that formula; it is
   equal to the one here only for a ball and would refuse some teams that fit.)
   Checked at every grid time; reported at the time of least room.

   *Sufficient.* A placement: the points of a hexagonal (2-D) or face-centred cubic
   (3-D) lattice of nearest-neighbour spacing γ(1 + 1e-9) that lie in E(t), for a few
   rotations and offsets of the lattice (in the principal frame of Q, which keeps all
   distances). If some lattice puts ≥ m points in E(t), m members fit at that time.
   Checked at ≤ 200 grid times (all of them for a short grid; otherwise the ends, the
   times of least necessary room, least volume and smallest semi-axis, and equally
   spaced times). This is a snapshot at each checked time — it says a configuration
   exists, not that the team can move between them. Finding none is 'unknown', not a
   proof that the team does not fit.

3. Starts: (13) at t0, min |x_i(t0) − x_j(t0)| ≥ γ; and (14) at t0, whether every
   start lies in E(t0) (the paper's Figure 2 starts outside on purpose).

Errors and warnings. With ``safety.filter: barrier`` the controllers *hold* (12) and
(13) and relax only (14) (safety-notes.md §3), so a scenario that makes them
impossible is refused (``team-control plan`` exits 2 with one line naming the field,
the time and the numbers, e.g. ``safety.max_speed: the tube's boundary moves inward
at 3.41 at t = 0.25, faster than max_speed 3 of uav2 ...``):

=====================  =====================  ==================================
check                  fails with barrier     why
=====================  =====================  ==================================
reach                  error                  containment cannot be guaranteed
packing, necessary     error                  (13) and (14) cannot hold together
packing, sufficient    warning (unknown)      no placement found is no proof
starts apart           error                  (13) is violated at t0 already
starts inside          warning                (14) is the relaxed constraint
=====================  =====================  ==================================

With ``filter: none`` nothing is enforced: every failure is a warning line. A file
without a ``safety`` block (``safety.declared`` False) prints one warning line only:
``safety: no safety block: filter none, nothing is guaranteed (eqs 12-14 only
measured)`` (the checks are still computed and available in :class:`TeamFit`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
import math

import numpy as np

from team_control.errors import BadInput
from team_control.numerics.tube import Tube, WaypointTube
from team_control.scenario import OptimalTubeSpec, Scenario

CIRCLE_DIRECTIONS = 64
SPHERE_DIRECTIONS = 200
PACKING_TIMES = 200
LATTICE_STRETCH = 1.0 + 1e-9
ROUNDING = 1e-9
"""Relative tolerance of every comparison (so equalities pass despite rounding)."""
LEVELS = ('ok', 'warning', 'error')
HARD = ('reach', 'packing_necessary', 'starts_apart')
"""Checks that are errors with ``filter: barrier`` (the others are warnings)."""
NO_SAFETY_LINE = ('safety: no safety block: filter none, nothing is guaranteed '
                  '(eqs 12-14 only measured)')
_STATUS = {'ok': 'ok', 'warning': 'WARN', 'error': 'FAIL'}


@dataclass(frozen=True)
class FitCheck:
    """
    One check of the team's fit in the tube.

    ``ok`` is True (holds), False (fails) or None (unknown: the sufficient packing check
    found no placement). ``level`` is 'ok', 'warning' or 'error'; ``time`` the worst
    time (plan units), ``value`` the worst value and ``limit`` what it is compared
    with; ``field`` the scenario field concerned; ``message`` the one-line statement
    (the error line when ``level`` is 'error'); ``detail`` the summary text.
    """

    name: str
    label: str
    ok: bool | None
    level: str
    time: float | None
    value: float | None
    limit: float | None
    field: str
    message: str
    detail: str

    def line(self) -> str:
        """One summary line, e.g. ``  reach (eqs 12, 14)        ok     ...``."""
        return f'  {self.label:<25}{_STATUS[self.level]:<7}{self.detail}'


@dataclass(frozen=True)
class TeamFit:
    """Every check of :func:`team_fit`, in a fixed order (see the module docstring)."""

    checks: tuple[FitCheck, ...]
    filter: str
    declared: bool

    def __getitem__(self, name: str) -> FitCheck:
        """Return the check called ``name`` (KeyError if none)."""
        for check in self.checks:
            if check.name == name:
                return check
        raise KeyError(name)

    @property
    def errors(self) -> tuple[FitCheck, ...]:
        """The checks at level 'error' (only with ``filter: barrier``)."""
        return tuple(check for check in self.checks if check.level == 'error')

    @property
    def warnings(self) -> tuple[FitCheck, ...]:
        """The checks at level 'warning'."""
        return tuple(check for check in self.checks if check.level == 'warning')

    @property
    def ok(self) -> bool:
        """Return True when every check holds (no error, no warning, nothing unknown)."""
        return all(check.ok is True for check in self.checks)

    def lines(self) -> list[str]:
        """Summary lines for ``team-control plan`` (one warning line without a safety block)."""
        if not self.declared:
            return [NO_SAFETY_LINE]
        head = (f'team motion (Definition 1, eqs 12-14), safety filter {self.filter}'
                + ('' if self.filter == 'barrier' else ': nothing enforced, failures are '
                   'warnings') + ':')
        return [head, *(check.line() for check in self.checks)]

    def raise_errors(self) -> None:
        """Raise :class:`BadInput` with the first error's line (others named at its end)."""
        errors = self.errors
        if not errors:
            return
        message = errors[0].message
        if len(errors) > 1:
            message += ' (also failing: ' + ', '.join(e.field for e in errors[1:]) + ')'
        raise BadInput(message)

    def to_dict(self) -> dict:
        """JSON-able: {'filter', 'declared', 'ok', 'checks': {name: {...}}}."""
        checks = {}
        for check in self.checks:
            entry = asdict(check)
            del entry['name']
            checks[check.name] = entry
        return {'filter': self.filter, 'declared': bool(self.declared), 'ok': bool(self.ok),
                'checks': checks}


# --------------------------------------------------------------------------- directions

def unit_directions(n: int) -> np.ndarray:
    """Return the fixed sample of unit directions: 64 on the circle or a 200-point Fibonacci sphere."""
    if n == 2:
        angle = 2.0 * np.pi * np.arange(CIRCLE_DIRECTIONS) / CIRCLE_DIRECTIONS
        return np.stack([np.cos(angle), np.sin(angle)], axis=1)
    if n == 3:
        k = np.arange(SPHERE_DIRECTIONS) + 0.5
        z = 1.0 - 2.0 * k / SPHERE_DIRECTIONS
        phi = np.pi * (1.0 + math.sqrt(5.0)) * k
        rho = np.sqrt(1.0 - z * z)
        return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    raise ValueError(f'dimension must be 2 or 3, not {n}')


def _normalise(d: np.ndarray) -> np.ndarray:
    """Scale the last axis to unit length (a zero vector becomes NaN, dropped later)."""
    with np.errstate(invalid='ignore', divide='ignore'):
        return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _tangent_basis(d: np.ndarray) -> np.ndarray:
    """Orthonormal bases of the tangent spaces at unit vectors d (T, n): shape (T, n−1, n)."""
    if d.shape[1] == 2:
        return np.stack([-d[:, 1], d[:, 0]], axis=1)[:, None, :]
    axis = np.where((np.abs(d[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = _normalise(axis - np.sum(axis * d, axis=1, keepdims=True) * d)
    return np.stack([e1, np.cross(d, e1)], axis=1)


def maximise_on_sphere(f: Callable[[np.ndarray], np.ndarray], candidates: np.ndarray,
                       step: float, tolerance: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """
    Maximise f over unit d, for T problems at once.

    ``f`` maps directions (T, K, n) to values (T, K); ``candidates`` (T, K, n) are the
    starting sample (NaN rows are ignored). From the best candidate a pattern search on
    the sphere (steps of ``step`` radians along a tangent basis, halved when no
    neighbour is better) refines to ``tolerance``. Returns the maxima (T,) and the
    maximisers (T, n).
    """
    values = f(candidates)
    values = np.where(np.isnan(values), -np.inf, values)
    best = np.argmax(values, axis=1)
    rows = np.arange(candidates.shape[0])
    d = candidates[rows, best]
    value = values[rows, best]
    n = d.shape[1]
    grid = np.stack(np.meshgrid(*([[-1.0, 0.0, 1.0]] * (n - 1)), indexing='ij'),
                    axis=-1).reshape(-1, n - 1)
    grid = grid[np.any(grid != 0.0, axis=1)]
    delta = np.full(d.shape[0], float(step))
    for _ in range(400):
        active = delta > tolerance
        if not np.any(active):
            break
        basis = _tangent_basis(d)
        trial = _normalise(d[:, None, :] + delta[:, None, None]
                           * np.einsum('pj,tjn->tpn', grid, basis))
        trial_values = f(trial)
        trial_values = np.where(np.isnan(trial_values), -np.inf, trial_values)
        j = np.argmax(trial_values, axis=1)
        better = active & (trial_values[rows, j] > value)
        d = np.where(better[:, None], trial[rows, j], d)
        value = np.where(better, trial_values[rows, j], value)
        delta = np.where(active & ~better, 0.5 * delta, delta)
    return value, d


def _candidates(n: int, extra: list[np.ndarray]) -> np.ndarray:
    """Fixed directions plus, per time, ± each extra direction (T, K_e, n): (T, K, n)."""
    fixed = unit_directions(n)
    T = extra[0].shape[0]
    parts = [np.broadcast_to(fixed, (T,) + fixed.shape)]
    for e in extra:
        e = _normalise(e)
        parts += [e, -e]
    return np.concatenate(parts, axis=1)


def _eigenvectors(S: np.ndarray) -> np.ndarray:
    """Eigenvectors of symmetric matrices (T, n, n) as rows: (T, n, n)."""
    return np.swapaxes(np.linalg.eigh(0.5 * (S + np.swapaxes(S, 1, 2)))[1], 1, 2)


def _start_step(n: int) -> float:
    """Angular spacing of the fixed direction sample, the first pattern-search step."""
    return 2.0 * np.pi / CIRCLE_DIRECTIONS if n == 2 else math.sqrt(4.0 * np.pi
                                                                     / SPHERE_DIRECTIONS)


# --------------------------------------------------------------------------- reach

def tube_rates(tube: Tube, t: np.ndarray, side: str = 'right') -> tuple[np.ndarray, np.ndarray]:
    """
    Return q'(t), shape (T, n), and Q'(t), shape (T, n, n).

    Waypoints: v = q', V = Q' of the segment (``side`` 'left' takes the segment ending
    at t, which differs at a knot). Mode optimal: q' = A q + C v, Q' = T Q + Q Tᵀ +
    B V Bᵀ. Any other tube: a central finite difference of ``evaluate`` (one-sided at
    the ends of the horizon and on the chosen ``side`` at its breakpoints).
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if isinstance(tube, WaypointTube):
        return tube.controls(t if side == 'right' else np.nextafter(t, -np.inf))
    spec = getattr(tube, 'spec', None)
    if isinstance(spec, OptimalTubeSpec):
        q, Q = tube.evaluate(t)
        v, V = tube.controls(t)
        A, B, C, T = (np.asarray(X, dtype=float) for X in (spec.A, spec.B, spec.C, spec.T))
        return q @ A.T + v @ C.T, T @ Q + Q @ T.T + B @ V @ B.T
    span = tube.theta - tube.t0
    breaks = np.asarray(tube.breakpoints, dtype=float)
    at_break = np.isin(t, breaks)
    delta = np.where(at_break, 1e-7, 1e-5) * span
    lo = t - delta
    hi = t + delta
    one_sided_right = (lo < tube.t0) | (at_break & (side == 'right'))
    one_sided_left = (hi > tube.theta) | (at_break & (side == 'left'))
    lo = np.where(one_sided_right, t, lo)
    hi = np.where(one_sided_left & ~one_sided_right, t, hi)
    q_lo, Q_lo = tube.evaluate(lo)
    q_hi, Q_hi = tube.evaluate(hi)
    width = hi - lo
    return (q_hi - q_lo) / width[:, None], (Q_hi - Q_lo) / width[:, None, None]


def _quad(d: np.ndarray, S: np.ndarray) -> np.ndarray:
    """dᵀ S d for directions (T, K, n) and matrices (T, n, n): (T, K)."""
    return np.einsum('tkn,tnm,tkm->tk', d, S, d)


def support_rate(q_dot: np.ndarray, Q: np.ndarray, Q_dot: np.ndarray,
                 d: np.ndarray) -> np.ndarray:
    """ḣ(d) = q'ᵀd + dᵀQ'd / (2√(dᵀQd)): the boundary's outward normal speed at normal d (T, K)."""
    return (np.einsum('tn,tkn->tk', q_dot, d)
            + _quad(d, Q_dot) / (2.0 * np.sqrt(_quad(d, Q))))


def inward_speed(q_dot: np.ndarray, Q: np.ndarray,
                 Q_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R = max over unit d of (−ḣ(d))⁺ at each of T times, and the worst normal d (T, n)."""
    n = Q.shape[1]
    cand = _candidates(n, _rate_extras(q_dot, Q, Q_dot))
    value, d = maximise_on_sphere(lambda x: -support_rate(q_dot, Q, Q_dot, x), cand,
                                  _start_step(n))
    return np.maximum(value, 0.0), d


def _rate_extras(q_dot: np.ndarray, Q: np.ndarray, Q_dot: np.ndarray) -> list[np.ndarray]:
    """Per-time extra candidate directions: eigenvectors of Q and Q', and q'."""
    return [_eigenvectors(Q), _eigenvectors(Q_dot), q_dot[:, None, :]]
