"""
The safety filter with room for tracking error: γ inflated, the tube shrunk, a slower rate.

The filter (numerics/safety/filter.py) assumes every member moves exactly by h·u_i over
a step. A quadrotor (numerics/world/mujoco_team.py) does not: its velocity lags the command
by the inner loop's time constant (1/velocity_gain = 0.25 s by default) and it cannot
stop within one control period, so a pair the filter stops at γ overshoots it. Two
knobs give the filter that room, both only in the filter (the LQ and the metrics keep
the scenario's γ and tube):

* **inflation** Δ [plan units]: the filter keeps pairs γ + Δ apart and each member
  inside the tube shrunk by Δ — every Q(t) scaled by s² with s = 1 − Δ/√λ_min(Q(t)),
  i.e. the whitening W/s; the shrunk ellipsoid sE lies at least (1 − s)·√λ_min = Δ
  inside E everywhere (s is taken per sample, s > 0 required).
* **rate** α: the share of a pair's margin one step may spend. At α = 1 the filter
  brakes a closing pair within one control step, which no vehicle with inertia can
  follow; the gap then closes at the rate α/h per unit plan time, and a vehicle whose
  velocity lags by τ follows that without overshoot when α ≲ h/(4τ) (a first-order
  lag: the closed loop τ g'' + g' + (α/h) g = 0 is not oscillatory).

bench/gap.py measures which (Δ, α) keeps the quadrotors at ≥ γ and inside the tube on
the shipped scenarios; docs/mujoco.md, "MuJoCo" gives the table and
test/numerics/world/test_mujoco_team.py holds the recommended setting, :data:`RECOMMENDED`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from team_control.numerics.safety.filter import FilterSettings, TeamSafety, tube_steps
from team_control.numerics.tube.ellipsoid import knot_rows

if TYPE_CHECKING:
    from team_control.numerics.safety.planned import Planned

RECOMMENDED = (0.1, 0.1)
"""(Δ [plan units], α): what the default quadrotor needs at the shipped scenarios' scales
(length_scale 10 m, time_scale 10 s; Δ = 1 m)."""


def inflated_safety(plan: Planned, inflation: float, rate: float | None = None) -> TeamSafety:
    """
    Return the team's filters for ``plan`` keeping γ + ``inflation`` inside the shrunk tube.

    ``inflation`` Δ ≥ 0 [plan units]; ``rate`` α ∈ (0, 1] (None: the scenario's).
    Δ = 0 and the scenario's rate give exactly :meth:`TeamSafety.of_plan`.

    Parameters
    ----------
    plan : Planned
        The plan: its scenario (γ, rate, max_speeds, deadlock), control grid
        ``gains.t`` (steps + 1,) [plan time] and tube.
    inflation : float
        Δ ≥ 0 [plan units]: added to γ, and the tube shrunk by it (every Q(t) scaled by
        s², s = 1 − Δ/√λ_min(Q(t)), at each step's mid-point, end and inner knots).
    rate : float or None
        α ∈ (0, 1] [dimensionless share of the margin per step]; None: the scenario's
        ``safety.rate``.

    Returns
    -------
    TeamSafety
        The team's filters with γ + Δ and the shrunk tube samples (the unshrunk ones
        when Δ = 0).

    Raises
    ------
    ValueError
        Δ < 0 (or NaN), α outside (0, 1], or Δ ≥ the tube's smallest semi-axis √λ_min
        at some sample (s ≤ 0).

    """
    sc = plan.scenario
    if not inflation >= 0.0:
        raise ValueError(f'the inflation must be ≥ 0, got {inflation!r}')
    alpha = float(sc.safety.rate if rate is None else rate)
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f'the rate must be in (0, 1], got {rate!r}')
    samples = tube_steps(plan.gains.t, plan.tube)
    settings = FilterSettings(gamma=float(sc.min_separation) + float(inflation), rate=alpha,
                              max_speeds=sc.max_speeds, deadlock=sc.safety.deadlock)
    if inflation == 0.0:
        return TeamSafety(settings, samples)
    t = np.asarray(plan.gains.t, dtype=float)
    _, Q_mid = plan.tube.evaluate(0.5 * (t[:-1] + t[1:]))
    _, Q_end = plan.tube.evaluate(t[1:])
    Q_knot = knot_rows(t, plan.tube)[3]
    smallest = np.linalg.eigvalsh(np.stack([Q_mid, Q_end], axis=1))[..., 0]    # (steps, 2)
    knot_smallest = np.linalg.eigvalsh(Q_knot)[..., 0] if len(Q_knot) else np.ones(0)
    shrink = 1.0 - float(inflation) / np.sqrt(smallest)
    knot_shrink = 1.0 - float(inflation) / np.sqrt(knot_smallest)
    if not (np.all(shrink > 0.0) and np.all(knot_shrink > 0.0)):
        raise ValueError(f'an inflation of {inflation:g} is wider than the tube '
                         f'(smallest semi-axis {float(np.sqrt(smallest.min())):.4g})')
    return TeamSafety(settings, samples.scaled(shrink, knot_shrink))
