"""
Whether the team can be a team motion in its tube (paper Definition 1: eqs 12–14).

Before anything flies, ``team-control plan`` checks the three things a tube must allow
for the members to hold (12) |u_i| ≤ s_i (s_i = max_speed of member i), (13)
|x_i − x_j| ≥ γ and (14) x_i ∈ E(t) = {p : (p − q)ᵀQ⁻¹(p − q) ≤ 1} at every instant.
Everything here is numpy only and works on any :class:`~team_control.numerics.tube.ellipsoid.Tube`.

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
   viability tube of x' = u, |u| ≤ s (the tangency condition of Nagumo's theorem for
   a moving convex set): a member that starts inside can always stay inside. If
   s < R(t*), a member sitting on the boundary point with the worst normal d* at t*
   leaves E whatever it does, so containment cannot be guaranteed. R is exact; the
   two bounds one might use instead are not: max |ḣ| is too strict (a growing circle,
   ḣ = r' > 0, needs no speed at all), and |q'| + max (−dᵀQ'd / (2√(dᵀQd)))⁺ is only
   an upper bound of R (equal when the worst directions of the two terms coincide).
   Analytic cases (tested): a translating circle needs R = |q'|, a circle of radius
   r(t) shrinking needs R = −r', an ellipse rotating about its centre at rate ω needs
   the largest inward normal component of the boundary velocity ω J (x − q).

   The filter holds (14) at the grid times: from x_k ∈ E_k = E(t_k) a member reaches
   E_{k+1} with one held command iff dist(x_k, E_{k+1}) ≤ s·h. Over all x_k ∈ E_k
   (convex sets: A ⊂ B + εB₁ iff h_A ≤ h_B + ε) that is

       s ≥ e_k / h,   e_k = max over unit d of (h_k(d) − h_{k+1}(d))⁺,

   the excess of E_k over E_{k+1}. e_k / h → R as h → 0 and e_k / h ≤ max of R over the
   step, so it also catches what the sampling of R between grid times could miss. The
   **required speed** reported is the larger of max_k R(t_k) (on the grid, both sides
   of every breakpoint) and max_k e_k / h; for a translating circle and a circle whose
   radius shrinks linearly both are exact.

   q' and Q' come from the tube: waypoints v = q', V = Q' (the right derivative; the
   left one at breakpoints); mode optimal q' = A q + C v, Q' = T Q + Q Tᵀ + B V Bᵀ
   (paper eqs 2–3); any other tube a finite difference of ``evaluate``. The maxima
   over d start from 64 directions on the circle (2-D) or a 200-point Fibonacci
   sphere (3-D), plus ±the eigenvectors of Q and Q' (of Q_{k+1} − Q_k for e_k) and
   ±q' / |q'|, and are then refined by a pattern search on the sphere to 1e-7 rad
   (the value is stationary there, so it is found to ~1e-14 relative).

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
   quadrature. (docs/safety.md §3 discusses the bound m (γ/2)ⁿ ≤ Π (a_l + γ/2). The
   ellipsoid with semi-axes a_l + r lies *inside* E ⊕ rB — ‖diag(a + r) d‖ ≤ ‖diag(a)
   d‖ + r — not around it, so the volume argument does not prove that formula: it is
   stricter than the volume bound for every ellipsoid but a ball. We know no proof
   and found no counterexample, so an error is never based on it. In 2-D, Oler's
   bound is the tighter of the two on every case we tried.)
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
(13) and relax only (14) (docs/safety.md §3), so a scenario that makes them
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

from dataclasses import dataclass
import math
from typing import Any, cast

import numpy as np

from team_control.errors import ScenarioConflict
from team_control.numerics.geometry.packing import lattice_placement, packing_capacity, semi_axes
from team_control.numerics.safety.lead_team import LeadTeam
from team_control.numerics.safety.planned import Planned
from team_control.numerics.safety.tube_frame import frame_acceleration, FramedTube, grid_frame
from team_control.numerics.safety.vehicle_bound import MemberBound, ShrunkTube, speeds, team_bounds
from team_control.numerics.safety.watch import pair_min
from team_control.numerics.tube.ellipsoid import Tube
from team_control.numerics.tube.rates import (chunked, first_max, inward_speed, Reach,
                                              required_speed, ROUNDING, tube_rates)
from team_control.numerics.tube.report import checks_by_name
from team_control.scenario import Scenario


PACKING_TIMES = 200
"""Grid times of the sufficient packing check (:func:`_packing_times`)."""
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
    safety_filter: str
    declared: bool

    def __getitem__(self, name: str) -> FitCheck:
        """Return the check called ``name`` (KeyError if none)."""
        for check in self.checks:
            if check.name == name:
                return check
        raise KeyError(name)

    @property
    def errors(self) -> tuple[FitCheck, ...]:
        """Return the checks at level 'error' (only with ``filter: barrier``)."""
        return tuple(check for check in self.checks if check.level == 'error')

    @property
    def warnings(self) -> tuple[FitCheck, ...]:
        """Return the checks at level 'warning'."""
        return tuple(check for check in self.checks if check.level == 'warning')

    @property
    def ok(self) -> bool:
        """Return True when every check holds (no error, no warning, nothing unknown)."""
        return all(check.ok is True for check in self.checks)

    def lines(self) -> list[str]:
        """Summary lines for ``team-control plan`` (one warning line without a safety block)."""
        if not self.declared:
            return [NO_SAFETY_LINE]
        head = f'team motion (Definition 1, eqs 12-14), safety filter {self.safety_filter}'
        if self.safety_filter != 'barrier':
            head += ': nothing enforced, failures are warnings'
        head += ':'
        return [head, *(check.line() for check in self.checks)]

    def raise_errors(self) -> None:
        """Raise :class:`ScenarioConflict`: the first error's line (others named at its end)."""
        errors = self.errors
        if not errors:
            return
        message = errors[0].message
        if len(errors) > 1:
            message += ' (also failing: ' + ', '.join(e.field for e in errors[1:]) + ')'
        raise ScenarioConflict(message)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: {'safety_filter', 'declared', 'ok', 'checks': {name: {...}}}."""
        return {'safety_filter': self.safety_filter, 'declared': bool(self.declared),
                'ok': bool(self.ok), 'checks': checks_by_name(self.checks)}


def _packing_times(capacity: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Return the indices of at most PACKING_TIMES grid times for the sufficient check."""
    T = capacity.shape[0]
    if T <= PACKING_TIMES:
        return np.arange(T)
    a = semi_axes(Q)
    special = [0, T - 1, int(np.argmin(capacity)), int(np.argmin(np.prod(a, axis=1))),
               int(np.argmin(a[:, 0]))]
    fill = np.round(np.linspace(0, T - 1, PACKING_TIMES - len(special))).astype(int)
    return np.unique(np.concatenate([special, fill]))


# --------------------------------------------------------------------------- the checks

def _at_most(value: float, limit: float) -> bool:
    """Return value ≤ limit, up to rounding."""
    return bool(value <= limit + ROUNDING * max(1.0, abs(limit)))


def _level(name: str, ok: bool | None, barrier: bool) -> str:
    if ok is True:
        return 'ok'
    return 'error' if (barrier and ok is False and name in HARD) else 'warning'


def _members_text(names: list[str], limit: int = 3) -> str:
    if len(names) <= limit:
        return ', '.join(names)
    return ', '.join(names[:limit]) + f' and {len(names) - limit} more'


def _reach_check(scenario: Scenario, reach: Reach, barrier: bool,
                 speeds: np.ndarray | None = None) -> FitCheck:
    speeds = scenario.max_speeds if speeds is None else speeds
    names = list(scenario.names)
    where = f'at t={reach.time:.3f}'
    label = 'reach (eqs 12, 14)'
    if not np.any(np.isfinite(speeds)):
        return FitCheck('reach', label, True, 'ok', reach.time, reach.required, None,
                        'safety.max_speed',
                        f'the tube needs speed {reach.required:.4g} at t = {reach.time:.6g}; '
                        'no max_speed, P_i unbounded',
                        f'required speed {reach.required:.4g} {where} (no max_speed: P_i '
                        'unbounded)')
    i = int(np.argmin(speeds))
    slowest = float(speeds[i])
    ok = _at_most(reach.required, slowest)
    own = scenario.members[i].max_speed is not None
    field = f'members[{i}].max_speed' if own else 'safety.max_speed'
    limit = 'max_speed'
    if slowest < float(scenario.max_speeds[i]):
        # the vehicle's own limit (docs/safety.md §6), not the file's max_speed
        field = ('flight.quadrotor' if scenario.flight.backend == 'mujoco'
                 else 'vehicle.max_acceleration')
        limit = ('the speed limit its quadrotor follows the tube frame within, relative to '
                 'the frame,' if scenario.flight.backend == 'mujoco' else
                 'the speed limit its vehicle accelerates within')
    failing = [names[j] for j in np.argsort(speeds, kind='stable')
               if not _at_most(reach.required, float(speeds[j]))]
    finite = speeds[np.isfinite(speeds)]
    who = ('every member' if finite.size == len(names) and np.all(finite == slowest)
           else f'slowest {names[i]}')
    if ok:
        message = (f'the tube needs speed {reach.required:.4g} at t = {reach.time:.6g}, '
                   f'within max_speed {slowest:g} ({who})')
        detail = f'required speed {reach.required:.4g} <= max_speed {slowest:g} ({who}) {where}'
    else:
        others = '' if len(failing) == 1 else f' (and {_members_text(failing[1:])})'
        message = (f"{field}: the tube's boundary moves inward at {reach.required:.4g} at "
                   f't = {reach.time:.6g}, faster than {limit} {slowest:.4g} of {names[i]}'
                   f'{others}: a member on the boundary there cannot stay inside '
                   '(eqs 12 and 14)')
        detail = (f'required speed {reach.required:.4g} > max_speed {slowest:g} of '
                  f'{_members_text(failing)} {where}')
    return FitCheck('reach', label, ok, _level('reach', ok, barrier), reach.time,
                    reach.required, slowest, field, message, detail)


def _framed_reach(scenario: Scenario, moving: Tube, grid: np.ndarray, barrier: bool,
                  limits: np.ndarray) -> FitCheck:
    """
    Return the reach check of a team in the tube frame (``moving``: the tube seen from it).

    Where the relative inward speed R(t) of the boundary exceeds the relative speed limit
    r (the team starts at rest while the tube already moves, and the frame takes a while
    to catch up: swarm3d), a member on the boundary can fall behind it by at most the
    deficit D = ∫ (R − r)⁺ dt (the support function argument of the module docstring,
    integrated). That is a warning with D, not an error, while D is below a hundredth of
    the shrunk tube's smallest semi-axis; above it, an error.
    """
    check = _reach_check(scenario, required_speed(moving, grid), barrier, limits)
    if check.ok:
        return check
    r = float(np.min(limits))
    q_dot, Q_dot = tube_rates(moving, grid, 'right')
    _, Q = moving.evaluate(grid)
    rate, _ = chunked(inward_speed, q_dot, Q, Q_dot)
    excess = np.maximum(rate[:-1] - r, 0.0)
    deficit = float(np.sum(excess * np.diff(grid)))
    smallest = float(np.sqrt(np.linalg.eigvalsh(Q)[:, 0]).min())
    if deficit > 0.01 * smallest:
        return check
    late = grid[:-1][excess > 0.0]
    span = (f'{float(late.min()):.4g} to {float(late.max()) + float(np.diff(grid)[0]):.4g}'
            if late.size else f'{check.time:.4g}')
    message = (f"{check.message.split(':', 1)[1].strip()}; relative to the tube frame only "
               f'from t = {span}: a member on the boundary falls behind it by at most '
               f'{deficit:.3g} (1/{smallest / max(deficit, 1e-300):.0f} of the smallest '
               'semi-axis; containment is measured)')
    return FitCheck(check.name, check.label, False, 'warning', check.time, check.value,
                    check.limit, check.field, message,
                    check.detail + f' relative to the tube frame, from t = {span}: a member '
                    f'on the boundary falls behind it by at most {deficit:.3g}')


def _frame_checks(scenario: Scenario, bounds: tuple[MemberBound, ...], grid: np.ndarray,
                  frame: np.ndarray, accel: float) -> None:
    """
    Refuse (ScenarioConflict, one line) a tube frame the tracked quadrotors cannot follow.

    Its acceleration above A (numerics/safety/tube_frame.py: a tube whose centre's velocity
    varies too much within the smoothing window), its speed above an absolute limit
    (eq 12 needs the fallback ũ = 0, u = f, within it), or its first velocity outside
    the velocity ball (the team starts at rest).
    """
    L, T = scenario.flight.length_scale, scenario.flight.time_scale
    found = frame_acceleration(grid, frame)
    if found > accel * (1.0 + 1e-9):
        raise ScenarioConflict(
            f'flight.quadrotor: the tube frame accelerates at {found * L / T ** 2:.4g}'
            f' m/s^2, above the {accel * L / T ** 2:.4g} m/s^2 the bounds of the '
            'quadrotors hold for (docs/safety.md §6, the tube frame)')
    speed = np.linalg.norm(frame, axis=1)
    top = min(b.top for b in bounds)
    k = int(np.argmax(speed))
    if float(speed[k]) > top * (1.0 + 1e-9):
        raise ScenarioConflict(
            f'flight.quadrotor: the tube frame moves at {float(speed[k]):.4g} at '
            f't = {float(grid[min(k, len(grid) - 1)]):.6g}, faster than the absolute '
            f'speed limit {top:.4g} (max_speed, eq 12)')
    ball = min(b.ball for b in bounds)
    if float(speed[0]) > ball:
        raise ScenarioConflict(
            f'flight.quadrotor: the tube frame starts at {float(speed[0]):.4g}, '
            f'beyond the velocity ball {ball:.4g} of quadrotors at rest')


def _packing_checks(scenario: Scenario, tube: Tube, grid: np.ndarray, barrier: bool,
                    vehicle: tuple[float, float] | None = None) -> tuple[FitCheck, FitCheck]:
    m = scenario.m
    gamma = float(scenario.min_separation)
    about = ''
    if vehicle is not None:
        # the filter's own constraints: lead points γ + ρ_i + ρ_j apart in the tube shrunk
        # by ρ_i; with the smallest ρ this is still necessary for them (docs/safety.md §6)
        rho = vehicle[0]
        about = (f' (gamma {gamma:g} + 2 x vehicle rho {rho:.4g}, in the tube shrunk by '
                 f'{rho:.4g})')
        gamma = vehicle[1]
    _, Q = tube.evaluate(grid)
    capacity = packing_capacity(Q, gamma) if gamma > 0 else np.full(grid.size, np.inf)
    j = first_max(-capacity)
    room = float(capacity[j])
    ok = _at_most(m, room)
    where = f'at t={grid[j]:.3f}'
    bound = 'volume/Oler bound' if scenario.dimension == 2 else 'volume bound'
    if ok:
        message = (f'room for at most {room:.4g} members at mutual distance {gamma:g} at '
                   f't = {grid[j]:.6g}, {m} needed')
        detail = f'room for at most {room:.4g} >= {m} members {where} ({bound})'
    else:
        distance = f'{gamma:.4g}{about}' if about else f'{gamma:g}'
        message = (f'min_separation: {m} members at mutual distance {distance} do not fit in '
                   f'the tube at t = {grid[j]:.6g}: room for at most {room:.4g} '
                   f'({bound}; eqs 13 and 14 cannot both hold)')
        detail = f'room for at most {room:.4g} < {m} members {where} ({bound})'
    necessary = FitCheck('packing_necessary', 'packing, necessary', ok,
                         _level('packing_necessary', ok, barrier), float(grid[j]), room,
                         float(m), 'min_separation', message, detail)

    lattice = 'hexagonal' if scenario.dimension == 2 else 'FCC'
    indices = _packing_times(capacity, Q)
    fewest, fewest_time = None, None
    for k in indices:
        if gamma <= 0 or m <= 1:
            break
        if not _at_most(m, float(capacity[k])):
            count = 0
        else:
            count = len(lattice_placement(Q[k], gamma, m))
        if count < m and (fewest is None or count < fewest):
            fewest, fewest_time = count, float(grid[k])
    if fewest is None:
        ok_s = True
        message = (f'a {lattice} lattice places {m} members at mutual distance {gamma:g} in '
                   f'the tube at each of {len(indices)} checked times')
        detail = f'{lattice} lattice places {m} at all {len(indices)} checked times'
        value, time = float(m), None
    else:
        ok_s = None
        message = (f'min_separation: no placement of {m} members at mutual distance '
                   f'{gamma:g} found in the tube at t = {fewest_time:.6g} (a {lattice} '
                   f'lattice fits {fewest}); they may still fit')
        detail = (f'unknown: {lattice} lattice fits only {fewest} < {m} at '
                  f't={fewest_time:.3f} ({len(indices)} times checked)')
        value, time = float(fewest), fewest_time
    sufficient = FitCheck('packing_sufficient', 'packing, sufficient', ok_s,
                          _level('packing_sufficient', ok_s, barrier), time, value, float(m),
                          'min_separation', message, detail)
    return necessary, sufficient


def _start_checks(scenario: Scenario, tube: Tube, barrier: bool,
                  rho: np.ndarray | None = None) -> tuple[FitCheck, FitCheck]:
    x = scenario.starts
    names = scenario.names
    t0 = float(scenario.horizon.t0)
    gamma = float(scenario.min_separation)
    m = scenario.m
    i: int | np.intp
    j: int | np.intp
    about = ''
    if m > 1 and rho is not None:
        # lead points start at rest (p = x) and must be γ + ρ_i + ρ_j apart
        i, j, need, closest = _closest_against(x, gamma, rho)
        ok = bool(closest >= need * (1.0 - ROUNDING))
        pair = f'{names[i]}, {names[j]}'
        about = f' + vehicle rho {float(rho[i]):.4g} + {float(rho[j]):.4g}'
        gamma_text = f'{need:.4g}'
    elif m > 1:
        closest, i, j = pair_min(x)   # the first closest pair (i < j); k-d tree for large m
        ok = bool(closest >= gamma * (1.0 - ROUNDING))
        pair = f'{names[i]}, {names[j]}'
        gamma_text = f'{gamma:g}'
    else:
        i = j = 0
        closest, ok, pair = float('inf'), True, names[0]
        gamma_text = f'{gamma:g}'
    field = f'members[{j}].start'
    if ok:
        message = (f'the starts are at least {closest:.4g} apart (min_separation '
                   f'{gamma_text}{about})')
        detail = f'min distance {closest:.4g} ({pair}) >= gamma {gamma_text} at t={t0:.3f}'
    elif about:
        message = (f'{field}: {names[j]} starts {closest:.4g} from {names[i]} at t = {t0:g}, '
                   f'closer than {gamma_text} = min_separation {gamma:g}{about} (the lead '
                   'points, eq 13, fail from the start)')
        detail = f'min distance {closest:.4g} ({pair}) < gamma {gamma_text} at t={t0:.3f}'
    else:
        message = (f'{field}: {names[j]} starts {closest:.4g} from {names[i]} at t = {t0:g}, '
                   f'closer than min_separation {gamma:g} (eq 13 fails from the start)')
        detail = f'min distance {closest:.4g} ({pair}) < gamma {gamma:g} at t={t0:.3f}'
    apart = FitCheck('starts_apart', 'starts apart (eq 13)', ok,
                     _level('starts_apart', ok, barrier), t0, closest, gamma, field,
                     message, detail)

    q, Q = tube.evaluate(np.array([t0]))
    diff = x - q[0]
    level = np.einsum('in,in->i', diff, np.linalg.solve(Q[0], diff.T).T)
    k = int(np.argmax(level))
    outside = [i for i in range(m) if not _at_most(float(level[i]), 1.0)]
    ok_in = not outside
    if ok_in:
        message = f'every member starts inside E(t0) (largest level {level[k]:.4g})'
        detail = f'max level {level[k]:.4g} ({names[k]}) <= 1 at t={t0:.3f}'
        field_in = 'members[].start'
    else:
        listed = ', '.join(f'{names[i]} (level {level[i]:.4g})' for i in outside)
        message = (f'members[{outside[0]}].start: {listed} start outside the tube E(t0) at '
                   f't = {t0:g} (eq 14 is relaxed until they are in)')
        detail = f'{listed} outside E(t0) at t={t0:.3f}'
        field_in = f'members[{outside[0]}].start'
    inside = FitCheck('starts_inside', 'starts inside (eq 14)', ok_in,
                      _level('starts_inside', ok_in, barrier), t0, float(level[k]), 1.0,
                      field_in, message, detail)
    return apart, inside


def _closest_against(x: np.ndarray, gamma: float, rho: np.ndarray
                     ) -> tuple[int, int, float, float]:
    """
    Return (i, j, need, distance) of the pair (i < j) least apart relative to its need.

    need_ij = γ + ρ_i + ρ_j; the pair with the least |x_i − x_j| / need_ij (the first on
    a tie), computed in chunks of 512 rows (O(m²) time, O(512 m) memory).
    """
    m = x.shape[0]
    best = (0, 1, math.inf, math.inf, math.inf)
    for lo in range(0, m, 512):
        rows = np.arange(lo, min(lo + 512, m))
        d = np.sqrt(((x[rows, None, :] - x[None, :, :]) ** 2).sum(axis=-1))
        need = gamma + rho[rows, None] + rho[None, :]
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = np.where(rows[:, None] < np.arange(m)[None, :], d / need, np.inf)
        k = int(np.argmin(ratio))
        a, b = divmod(k, m)
        if ratio[a, b] < best[4]:
            best = (int(rows[a]), b, float(need[a, b]), float(d[a, b]), float(ratio[a, b]))
    return best[0], best[1], best[2], best[3]


def team_fit(plan_or_scenario: Planned | Scenario, tube: Tube | None = None) -> TeamFit:
    """
    Check whether the team can be a team motion in the tube (see the module docstring).

    Reach (|u_i| ≤ max_speed_i against the tube's boundary speed, eq 12), packing (m
    members at mutual distance γ in E(t), eq 13) and the starts (pairwise ≥ γ and inside
    E(t0), eqs 13–14).

    Parameters
    ----------
    plan_or_scenario : Plan or Scenario
        A plan (anything with ``scenario`` and ``tube``, e.g. the result of
        :func:`team_control.numerics.plan.make_plan`) or a scenario.
    tube : Tube, optional
        The tube, with a scenario.

    Returns
    -------
    TeamFit
        Every check in a fixed order; ``raise_errors()`` raises the first error as a
        :class:`~team_control.errors.ScenarioConflict`.

    """
    # the call form (a plan alone, or a scenario and its tube) is told by ``tube``
    if tube is None:
        plan = cast(Planned, plan_or_scenario)
        scenario = plan.scenario
        tube = plan.tube
    else:
        scenario = cast(Scenario, plan_or_scenario)
    safety = scenario.safety
    barrier = safety.filter == 'barrier'
    grid = scenario.horizon.grid
    if scenario.kinematic_vehicles or not barrier:
        # (the vehicle bounds are the filter's: without one the checks are the plain ones)
        reach = _reach_check(scenario, required_speed(tube, grid), barrier)
        necessary, sufficient = _packing_checks(scenario, tube, grid, barrier)
        apart, inside = _start_checks(scenario, tube, barrier)
    else:
        # vehicles: the filter's constraints on lead points (docs/safety.md §6)
        bounds = team_bounds(scenario)
        rho = np.array([b.rho for b in bounds])
        least = float(rho.min())
        shrunk = ShrunkTube(tube, least)
        try:
            shrunk.evaluate(grid)
        except ValueError as error:
            raise ScenarioConflict(f'vehicle: {error}: the lead points cannot be held in the tube '
                                   f'(min_separation {scenario.min_separation:g})') from error
        gamma = float(scenario.min_separation)
        accel = LeadTeam.of(bounds, gamma, scenario.horizon.dt).frame_acceleration
        if accel > 0.0:
            # a tracked team in the tube frame: its speed limits are relative to the frame
            frame = grid_frame(tube, grid, accel)
            _frame_checks(scenario, bounds, grid, frame, accel)
            moving: Tube = FramedTube(shrunk, grid, frame)    # type: ignore[assignment]
            reach = _framed_reach(scenario, moving, grid, barrier, speeds(bounds))
        else:
            reach = _reach_check(scenario, required_speed(shrunk, grid), barrier,
                                 speeds(bounds))
        necessary, sufficient = _packing_checks(scenario, shrunk, grid, barrier,
                                                (least, gamma + 2.0 * least))
        apart, inside = _start_checks(scenario, tube, barrier, rho)
    return TeamFit(checks=(reach, necessary, sufficient, apart, inside),
                   safety_filter=safety.filter, declared=bool(safety.declared))
