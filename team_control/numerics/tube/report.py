"""
Checks of a tube against the paper's conditions, for the plan summary.

Sampled densely on [t0, θ] (the horizon grid, 4 points inside every step, at least
2001 equispaced points, and the tube's breakpoints), a tube is checked for

* Q(t) ≻ 0 (the ellipsoid of paper eq 1 needs it; the optimal tube's LQ does not
  enforce it): margin = min over samples of λ_min(Q(t));
* eq 5: ⟨v, v⟩ ≤ μ² and [V, V] ≤ υ², margins μ² − max⟨v, v⟩, υ² − max[V, V];
* eq 6: [Q, Q] ≤ λ₊², margin λ₊² − max[Q, Q];
* eq 7: [Q, Q] ≥ λ₋², margin min[Q, Q] − λ₋²;
* eq 15, the target set M_σ: |q(θ) − m_f|² + [Q(θ) − M, Q(θ) − M] ≤ σ²,
  margin σ² minus the left side;

* with obstacles (the paper's Case 2): the clearance margin dist(E(t), O_i(t)) −
  clearance_i, minimised over the samples, the distance computed exactly at each
  sample (numerics/tube/obstacles.py: the secular equation for a ball, the support-function
  maximisation for an ellipsoid);
* mode constrained only: Q(t) ⪰ min_eig·I (margin min λ_min(Q) − min_eig), and one
  line per constraint group of the NLP (:attr:`TubeReport.constraints`): its worst
  margin in the NLP's terms (relative to the group's scale), where, whether it is active
  and its largest multiplier.

with [X, Y] = tr(XᵀY) (= tr(XY) for symmetric X, Y). A bound the scenario does not
give is reported as 'not given' (ok = None) and does not count towards ``ok``.
A margin passes when it is ≥ −1e-12·max(1, |bound|) (rounding of an equality), except
Q ≻ 0, which needs λ_min > 0. Sampling can miss a violation narrower than the
spacing. For the waypoint tube (piecewise linear, knots sampled as breakpoints) the
maxima of ⟨v, v⟩ and [V, V] (piecewise constant), of [Q, Q] (convex on each piece) and
the minimum of λ_min(Q) (concave on each piece) are exact; so positive definite knots
give Q(t) ≻ 0 throughout. Only min [Q, Q] may fall between samples.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass, Field
from typing import Any, ClassVar, Protocol

import numpy as np

from team_control.numerics.tube.ellipsoid import Tube
from team_control.scenario import ConstrainedTubeSpec, Horizon, Obstacle, TubeSpec

INSIDE_PER_STEP = 4
MIN_SAMPLES = 2001
ROUNDING = 1e-12


class NamedCheck(Protocol):
    """A dataclass instance with a ``name``: what :func:`checks_by_name` takes."""

    __dataclass_fields__: ClassVar[dict[str, Field[Any]]]

    @property
    def name(self) -> str:
        """Return the check's name."""


def checks_by_name(checks: Iterable[NamedCheck]) -> dict[str, dict[str, Any]]:
    """
    Return {check.name: the check's other fields} of dataclass checks (JSON-able reports).

    Parameters
    ----------
    checks : iterable of NamedCheck
        Dataclass instances with a ``name`` field (:class:`TubeCheck`,
        :class:`ConstraintSummary`, ...).

    Returns
    -------
    dict
        {name: {field: value}} with every field but ``name`` (``dataclasses.asdict``), in
        the order of ``checks``; a repeated name keeps the last.

    """
    out: dict[str, dict[str, Any]] = {}
    for check in checks:
        entry = asdict(check)
        del entry['name']
        out[check.name] = entry
    return out


@dataclass(frozen=True)
class ConstraintSummary:
    """
    One constraint group at the NLP's solution.

    ``margin`` is the smallest slack of the group in the NLP's own terms (bound minus
    value for upper bounds, normalised by ``scale``), ``time`` where; ``active`` when
    that slack is below ``tube.constrained.ACTIVE``; ``multiplier`` the largest |Lagrange
    multiplier| of the group (its shadow price).
    """

    name: str
    label: str
    margin: float
    time: float
    active: bool
    multiplier: float


@dataclass(frozen=True)
class TubeCheck:
    """
    One check: ``value`` compared with ``bound``; ``margin`` ≥ 0 means satisfied.

    For a check whose bound is not given, value, bound, margin, ok and time are None.
    ``time`` is where the worst value was found (plan units).
    """

    name: str
    label: str
    inequality: str
    given: bool
    value: float | None = None
    bound: float | None = None
    margin: float | None = None
    ok: bool | None = None
    time: float | None = None

    def line(self) -> str:
        """One summary line, e.g. ``  Q(t) > 0 throughout      ok     min eig 0.25 at t=0.000``."""
        if not self.given:
            return f'  {self.label:<25}{"-":<7}not given'
        status = 'ok' if self.ok else 'FAIL'
        detail = _DETAIL[self.name.split(':')[0]].format(
            value=self.value, bound=self.bound, margin=self.margin, time=self.time)
        return f'  {self.label:<25}{status:<7}{detail}'


_DETAIL = {
    'positive_definite': 'min eig {value:.4g} at t={time:.3f}',
    'center_speed': 'max <v,v> {value:.4g} <= {bound:.4g} (margin {margin:.3g}) at t={time:.3f}',
    'shape_rate': 'max [V,V] {value:.4g} <= {bound:.4g} (margin {margin:.3g}) at t={time:.3f}',
    'size_upper': 'max [Q,Q] {value:.4g} <= {bound:.4g} (margin {margin:.3g}) at t={time:.3f}',
    'size_lower': 'min [Q,Q] {value:.4g} >= {bound:.4g} (margin {margin:.3g}) at t={time:.3f}',
    'target': 'distance^2 {value:.4g} <= sigma^2 {bound:.4g} (margin {margin:.3g}) '
              'at t={time:.3f}',
    'min_eig': 'min eig {value:.4g} >= min_eig {bound:.4g} (margin {margin:.3g}) at t={time:.3f}',
    'clearance': 'distance {value:.4g} >= clearance {bound:.4g} (margin {margin:.3g}) '
                 'at t={time:.3f}',
}


@dataclass(frozen=True)
class TubeReport:
    """All checks of one tube, in a fixed order (see the module docstring)."""

    checks: tuple[TubeCheck, ...]
    samples: int
    constraints: tuple[ConstraintSummary, ...] = ()
    """Mode constrained: the NLP's constraint groups (:class:`ConstraintSummary`)."""

    @property
    def ok(self) -> bool:
        """Return True when every given check passes."""
        return all(check.ok for check in self.checks if check.given)

    def __getitem__(self, name: str) -> TubeCheck:
        """Return the check called ``name`` (KeyError if none)."""
        for check in self.checks:
            if check.name == name:
                return check
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: {'ok', 'samples', 'checks': {name: {label, inequality, given, ...}}}."""
        return {'ok': bool(self.ok), 'samples': int(self.samples),
                'checks': checks_by_name(self.checks),
                'constraints': checks_by_name(self.constraints)}

    def lines(self) -> list[str]:
        """Human-readable lines, one per check (and per NLP constraint), for the CLI summary."""
        out = [check.line() for check in self.checks]
        if self.constraints:
            out.append('  NLP constraints (worst margin relative to scale, where, active, '
                       'multiplier):')
            out += [f'    {c.label:<46}{"ACTIVE" if c.active else "inactive":<9}'
                    f'margin {c.margin:.3g} at t={c.time:.3f}, multiplier {c.multiplier:.3g}'
                    for c in self.constraints]
        return out


def sample_times(tube: Tube, horizon: Horizon) -> np.ndarray:
    """
    Return the sorted sample times: grid, 4 inside each step, ≥ 2001 points, breakpoints.

    Parameters
    ----------
    tube : Tube
        The tube (its ``breakpoints`` [plan time] are used).
    horizon : Horizon
        t0, θ and the control grid (steps + 1,) [plan time].

    Returns
    -------
    numpy.ndarray
        Unique increasing times in [t0, θ], shape (S,) [plan time]: the grid, INSIDE_PER_STEP
        equispaced points inside each step, the breakpoints, and MIN_SAMPLES equispaced
        points when the grid and those give fewer.

    """
    grid = horizon.grid
    inside = grid[:-1, None] + np.diff(grid)[:, None] * (np.arange(1, INSIDE_PER_STEP + 1)
                                                         / (INSIDE_PER_STEP + 1))
    parts = [grid, inside.ravel(), np.asarray(tube.breakpoints, dtype=float)]
    if grid.size + inside.size < MIN_SAMPLES:
        parts.append(np.linspace(horizon.t0, horizon.theta, MIN_SAMPLES))
    t = np.unique(np.concatenate(parts))
    return t[(t >= horizon.t0) & (t <= horizon.theta)]


def _passes(margin: float, bound: float) -> bool:
    """Check margin ≥ 0 up to rounding of the bound's size."""
    return bool(margin >= -ROUNDING * max(1.0, abs(bound)))


def _upper(name: str, label: str, inequality: str, values: np.ndarray, t: np.ndarray,
           bound_root: float | None) -> TubeCheck:
    """Check max values ≤ bound_root² (or 'not given')."""
    if bound_root is None:
        return TubeCheck(name, label, inequality, given=False)
    j = int(np.argmax(values))
    bound = float(bound_root) ** 2
    margin = bound - float(values[j])
    return TubeCheck(name, label, inequality, True, float(values[j]), bound, margin,
                     _passes(margin, bound), float(t[j]))


def tube_report(tube: Tube, spec: TubeSpec, horizon: Horizon,
                obstacles: tuple[Obstacle, ...] | None = None) -> TubeReport:
    """
    Check ``tube`` (built from ``spec``) on ``horizon``; see the module docstring.

    ``obstacles`` (the scenario's) default to those of a mode-constrained ``spec``.

    Parameters
    ----------
    tube : Tube
        q(t), Q(t) and the controls v(t), V(t) [plan units].
    spec : TubeSpec
        The ``ellipsoid`` section the tube was built from: its bounds μ, υ, λ₊, λ₋
        (eqs 5–7), the target set M_σ (eq 15) and, mode constrained, ``min_eig``.
    horizon : Horizon
        t0, θ and the control grid [plan time] (:func:`sample_times`).
    obstacles : tuple of Obstacle, optional
        The scenario's obstacles (Case 2); None takes ``spec.obstacles`` (mode
        constrained), else none.

    Returns
    -------
    TubeReport
        The checks in a fixed order (Q ≻ 0, mode constrained min_eig, eqs 5, 6, 7, 15,
        one clearance per obstacle), each with value, bound and margin in the terms of its
        inequality (λ_min(Q) [plan units²], ⟨v, v⟩ [(plan units / plan time)²], [V, V]
        [(plan units² / plan time)²], [Q, Q] [plan units⁴], the eq 15 sum as written,
        clearance [plan units]) and the plan time of the worst sample; the number of
        samples; mode constrained, the NLP's constraint groups.

    """
    t = sample_times(tube, horizon)
    q, Q = tube.evaluate(t)
    v, V = tube.controls(t)
    Q = np.asarray(Q, dtype=float)
    eig_min = np.linalg.eigvalsh(0.5 * (Q + Q.transpose(0, 2, 1)))[:, 0]
    speed = np.einsum('ti,ti->t', v, v)
    rate = np.einsum('tij,tij->t', V, V)
    size = np.einsum('tij,tij->t', Q, Q)
    bounds = spec.bounds

    j = int(np.argmin(eig_min))
    checks = [TubeCheck('positive_definite', 'Q(t) > 0 throughout', 'Q(t) > 0', True,
                        float(eig_min[j]), 0.0, float(eig_min[j]), bool(eig_min[j] > 0.0),
                        float(t[j]))]
    checks.append(_upper('center_speed', '<v,v> <= mu^2 (5)', '<v, v> <= mu^2',
                         speed, t, bounds.mu))
    checks.append(_upper('shape_rate', '[V,V] <= upsilon^2 (5)', '[V, V] <= upsilon^2',
                         rate, t, bounds.upsilon))
    checks.append(_upper('size_upper', '[Q,Q] <= lambda+^2 (6)', '[Q, Q] <= lambda_plus^2',
                         size, t, bounds.lambda_plus))
    inequality = '[Q, Q] >= lambda_minus^2'
    if bounds.lambda_minus is None:
        checks.append(TubeCheck('size_lower', '[Q,Q] >= lambda-^2 (7)', inequality, False))
    else:
        j = int(np.argmin(size))
        bound = float(bounds.lambda_minus) ** 2
        margin = float(size[j]) - bound
        checks.append(TubeCheck('size_lower', '[Q,Q] >= lambda-^2 (7)', inequality, True,
                                float(size[j]), bound, margin, _passes(margin, bound),
                                float(t[j])))
    inequality = '|q(theta) - m_f|^2 + [Q(theta) - M, Q(theta) - M] <= sigma^2'
    target = spec.target
    if target is None:
        checks.append(TubeCheck('target', 'target set M_sigma (15)', inequality, False))
    else:
        q_end, Q_end = tube.evaluate(np.array([horizon.theta]))
        dq = q_end[0] - np.asarray(target.center, dtype=float)
        dQ = Q_end[0] - np.asarray(target.shape, dtype=float)
        value = float(dq @ dq + np.sum(dQ * dQ))
        bound = float(target.sigma) ** 2
        margin = bound - value
        checks.append(TubeCheck('target', 'target set M_sigma (15)', inequality, True,
                                value, bound, margin, _passes(margin, bound),
                                float(horizon.theta)))
    if isinstance(spec, ConstrainedTubeSpec):
        floor = float(spec.min_eig)
        j = int(np.argmin(eig_min))
        margin = float(eig_min[j]) - floor
        checks.insert(1, TubeCheck('min_eig', 'Q(t) >= min_eig I', 'lambda_min(Q) >= min_eig',
                                   True, float(eig_min[j]), floor, margin,
                                   bool(margin >= -ROUNDING * floor), float(t[j])))
    if obstacles is None:
        obstacles = getattr(spec, 'obstacles', ())
    if obstacles:
        from team_control.numerics.tube.obstacles import obstacle_separation

        for o in obstacles:
            sep = obstacle_separation(o, q, Q, t, horizon.t0)
            j = int(np.argmin(sep))
            margin = float(sep[j]) - o.clearance
            checks.append(TubeCheck(f'clearance:{o.name}', f'clear of {o.name} (Case 2)',
                                    f'dist(E(t), {o.name}) >= clearance', True, float(sep[j]),
                                    float(o.clearance), margin,
                                    _passes(margin, max(o.clearance, 1e-3)), float(t[j])))
    return TubeReport(tuple(checks), int(t.size), tuple(getattr(tube, 'summary', ())))
