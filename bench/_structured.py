"""
Scenario families with team structure for bench/planner.py ``--structured``.

n = 3, 1 000 steps over [0, 1], ω = 0.1, members start inside the first ellipsoid and
aim inside the last one (as bench/_scenarios.py). Families:

generic    the rotating tube of bench/_scenarios.py, β ~ U(3, 6): the dense path.
axes       fixed principal axes: Q(t) = R diag(a(t)) Rᵀ with one tilted R, semi-axes
           stretching between five knots; β ~ U(3, 6): per_axis.
equal      the rotating tube, all β = 4.5: modal.
both       fixed axes and all β = 4.5: per_axis_modal.
uniform    the rotating tube, all β = 4.5, uniform κ: uniform.

κ (except uniform) couples each member to its 3 neighbours on each side of a ring with
seeded weights (a pair list: O(m) lines of YAML); every κ is scaled so that
λ_max(L_κ) = 0.5 β_min / max_t λ_max(Q(t)), so W(t) ⪰ 0 (bench/_scenarios.py). For
uniform κ the non-zero Laplacian eigenvalue is κ m, so κ = 0.5 β / (m max λ_max(Q)):
the κ·m scaling of docs/paper-notes.md §11; it is held in O(m) and written as
``kappa: {uniform: κ}``.
"""

from __future__ import annotations

from pathlib import Path

from _scenarios import _inside, _rotation, N_DIM, OMEGA, SEED, STEPS, tube_knots
import numpy as np

from team_control.scenario import (Horizon, Knot, Member, Scenario, uniform_kappa_matrix,
                                   WaypointTubeSpec)

FAMILIES = ('generic', 'axes', 'equal', 'both', 'uniform')
EQUAL_BETA = 4.5
NEIGHBOURS = 3


def fixed_axes_knots() -> list[Knot]:
    """Five knots with one constant tilted frame R: moving, stretching, not turning."""
    R = _rotation(np.array([1.0, 0.4, 0.7]), 0.8)
    out = []
    for knot, semi in zip(tube_knots(), [[0.6, 0.25, 0.15], [0.7, 0.3, 0.15], [0.9, 0.25, 0.2],
                                         [0.8, 0.35, 0.15], [0.6, 0.4, 0.25]]):
        Q = R @ np.diag(np.square(semi)) @ R.T
        out.append(Knot(knot.t, knot.center, 0.5 * (Q + Q.T)))
    return out


def ring_pairs(m: int, rng: np.random.Generator) -> np.ndarray:
    """Return κ of a ring: member i coupled to i ± 1 … i ± NEIGHBOURS, weights U(0.5, 1)."""
    kappa = np.zeros((m, m))
    for offset in range(1, min(NEIGHBOURS, (m - 1) // 2) + 1):
        i = np.arange(m)
        j = (i + offset) % m
        w = rng.uniform(0.5, 1.0, size=m)
        kappa[i, j] = w
        kappa[j, i] = w
    return kappa


def make_structured(family: str, m: int, steps: int = STEPS) -> Scenario:
    """Build the scenario of ``family`` with ``m`` members (deterministic)."""
    rng = np.random.default_rng([SEED, m, FAMILIES.index(family)])
    knots = fixed_axes_knots() if family in ('axes', 'both') else tube_knots()
    equal = family in ('equal', 'both', 'uniform')
    betas = np.full(m, EQUAL_BETA) if equal else rng.uniform(3.0, 6.0, size=m)
    starts = _inside(rng, knots[0].center, knots[0].shape, m, 0.8)
    targets = _inside(rng, knots[-1].center, knots[-1].shape, m, 0.8)
    lam_Q = max(float(np.linalg.eigvalsh(knot.shape)[-1]) for knot in knots)
    if family == 'uniform':
        kappa = uniform_kappa_matrix(m, 0.5 * betas.min() / lam_Q / m)   # O(m), never m × m
    else:
        kappa = ring_pairs(m, rng)
        L = np.diag(kappa.sum(axis=1)) - kappa
        lam_L = float(np.linalg.eigvalsh(L)[-1])
        kappa *= 0.5 * betas.min() / lam_Q / lam_L
    members = tuple(Member(f'uav{i + 1}', starts[i], targets[i], float(betas[i]))
                    for i in range(m))
    return Scenario(name=f'bench_{family}_m{m}', dimension=N_DIM,
                    horizon=Horizon(0.0, 1.0, steps), omega=OMEGA, min_separation=0.0,
                    members=members, kappa=kappa, ellipsoid=WaypointTubeSpec(tuple(knots)))


def write_yaml(sc: Scenario, path: Path) -> Path:
    """Write ``sc`` as a scenario file (κ as ``{uniform: ..}`` or a pair list of its non-zeros)."""
    r = repr
    lines = [f'name: {sc.name}', f'dimension: {sc.dimension}',
             f'horizon: {{t0: {r(sc.horizon.t0)}, theta: {r(sc.horizon.theta)}, '
             f'steps: {sc.horizon.steps}}}', f'omega: {r(sc.omega)}',
             f'min_separation: {r(sc.min_separation)}', 'members:']
    for mem in sc.members:
        lines.append(f'  - {{name: {mem.name}, start: {[float(v) for v in mem.start]}, '
                     f'target: {[float(v) for v in mem.target]}, beta: {r(mem.beta)}}}')
    if sc.kappa_uniform is not None and sc.kappa_uniform != 0:
        lines.append(f'kappa: {{uniform: {r(sc.kappa_uniform)}}}')
    else:
        i, j = np.nonzero(np.triu(sc.kappa, 1))
        lines.append('kappa:' + ('' if len(i) else ' []'))
        names = sc.names
        lines += [f'  - [{names[a]}, {names[b]}, {r(float(sc.kappa[a, b]))}]'
                  for a, b in zip(i, j)]
    lines += ['ellipsoid:', '  mode: waypoints', '  knots:']
    for knot in sc.ellipsoid.knots:
        lines.append(f'    - {{t: {r(knot.t)}, center: {[float(v) for v in knot.center]}, '
                     f'shape: {[[float(v) for v in row] for row in knot.shape]}}}')
    path.write_text('\n'.join(lines) + '\n')
    return path
