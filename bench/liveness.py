"""
The jam rate of the safety filter's deadlock rules over many random swaps.

    python bench/liveness.py [--quick] [--workers W | --scheduler ADDRESS] [-o DIR]
                             [--seeds S] [--ms 4,8,16,32]
                             [--families antipodal,permutation,crossing,dense]
                             [--rules on_time,roundabout,catch_up,none] [--rerun RULES]
                             [--witness] [--json FILE]

Every case is one seeded scenario (γ = 0.1, max_speed 3, rate 1, horizon [0, 1] in 500
steps, ω = 0.1, β = 1, no cohesion), flown by ``team-control simulate`` with
``safety.filter: none`` (the LQ) and with the filter under each deadlock rule in
``--rules`` (default ``on_time``, the default rule: the roundabout with the catch-up aim
of numerics/safety/catch_up.py for members behind their LQ shadow, then ``roundabout``,
``catch_up`` and ``none``; ``right_hand`` on request): one run of the sweep engine each
(team_control/sweep, on Dask workers), the same scenario file but for its safety block
(the gains do not depend on the filter, and ``filter: none`` reads neither ``max_speed``
nor ``deadlock``). The LQ runs first: the filtered runs' max_speed is max(3, 1.5 × the
LQ's peak speed), since the LQ has no speed limit and peaks above 3 in moving tubes and
dense packs (a member that cannot follow the LQ even alone cannot be asked to arrive as it
does). Families,
each in 2-D and 3-D, in a stationary tube (a ball centred at 0) and a moving one (the
same ball translating by 1 along x over the horizon; the targets move with it), for
m = 4, 8, 16, 32:

antipodal    members on a circle (2-D) or a Fibonacci sphere (3-D) of radius ρ, each aiming
             at its antipode; starts and targets each moved by noise of radius σ ~
             U(0, 0.05) (uniform in the ball), both drawn until 1.05 γ apart (2-D: ρ
             large enough for neighbours 1.2 γ + 2σ apart).
permutation  starts drawn uniformly in the ball of radius 0.8 R, at least 1.2 γ apart (R
             0.6, or more so that their discs of radius 0.6 γ fill at most 30 % of it,
             20 % in 3-D); the targets are the starts in a random order.
crossing     two blocks of m/2 members (rows of ⌈√(m/2)⌉ or a square grid in 3-D, 1.5 γ
             apart) on opposite sides of the centre along two directions at an angle
             U(60°, 180°); each block crosses to the far side of its own direction.
dense        m members packed in a ball whose packing bound (team_fit.packing_capacity)
             is m / f, f ~ U(0.5, 0.8), spread as widely as fits, at least 1.05 γ apart
             (a pack at exactly γ has every contact at b_ij = 0, where the filter's
             halves forbid even a common translation): m points of the hexagonal / FCC
             lattice placement of numerics/safety/fit.py at spacing 1.2, 1.15, 1.1 or
             1.05 γ if one holds them, else a packing found by minimising the overlaps
             at 1.05 γ and spread further (the radius grown by 3 % until one is found:
             in 3-D the Steiner bound is far above the densest packings of a small ball,
             and the share flown is lower); the targets a random permutation of the
             starts.

A run **arrives** under a rule when its max terminal error is at most the LQ's + 0.05; it
**stalls** when some member's ``stall_time`` (evaluation/stall.py) is > 0 (and for long when
it is ≥ 0.25, a quarter of the horizon); its **price** is
J / J_LQ (``closed_loop_cost`` against the LQ's). Every filtered run is also checked for
γ kept (the exact closest approach of metrics.json) and counts its relaxed containment
steps and QP failures. Runs go to the sweep engine (:func:`team_control.sweep.runner.
run_specs`: a Dask LocalCluster of ``--workers`` processes or the cluster at
``--scheduler``, one BLAS thread per run), their files under ``-o DIR``/runs/<run>/
(keyed by the run's scenario: a second call on DIR runs only what is missing; ``--rerun``
names rules whose runs are run again after a change of their code). Tables go to stdout
(markdown), progress to stderr; ``--json FILE`` keeps every row, ``--from-json FILE``
prints the tables of such a file again.

``--witness`` also asks, for every case, whether *any* controller can arrive: a centralised
witness (bench/_witness.py: one joint piecewise-linear flight of the team found by CasADi
+ IPOPT, then checked exactly for γ, the tube, the speed limit and arrival within the
LQ's error + SLACK). The tables then gain the share of cases witnessed and each rule's
arrival share among the witnessed cases. Witnesses are cached in DIR/witness/<key>.json
(keyed by the case, its speed limit and allowed error, and the witness's settings), run
on a process pool of ``--workers`` (with ``--finished-only`` only those in DIR are read:
the cases without one are left out of the witness tables).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
from pathlib import Path
import statistics
import sys
import tempfile
import time

import numpy as np
from team_control.sweep.grid import RunSpec

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

FAMILIES = ('antipodal', 'permutation', 'crossing', 'dense')
RULES = ('on_time', 'roundabout', 'catch_up', 'none')
MS = (4, 8, 16, 32)
GAMMA = 0.1
MAX_SPEED = 3.0
STEPS = 500
RADIUS = 0.6
"""The tube's radius unless a family needs more room (antipodal m = 32, crossing)."""
SPEED_ROOM = 1.5
"""The filtered runs' max_speed is at least SPEED_ROOM × the LQ's peak speed (and MAX_SPEED):
the LQ (filter none) has no speed limit, and a member that cannot even follow it alone
cannot be asked to arrive as it does; the room is what a detour needs."""
SLACK = 0.05
"""A run arrives when its max terminal error is at most the LQ's + SLACK."""
NOISE = 0.05
MOVE = 1.0
"""How far the moving tube translates (along x) over the horizon."""
LONG_STALL = 0.25
"""A stall at least this long (a quarter of the horizon) counts as a jam that held."""
SEEDS = 4
QUICK_SEEDS = 1
QUICK_MS = (4, 8, 16)


# ---------------------------------------------------------------------------- scenarios

def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.standard_normal(n)
    return v / np.linalg.norm(v)


def _in_ball(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    """Return a point uniform in the ball of ``radius``."""
    return _unit(rng, n) * radius * rng.uniform() ** (1.0 / n)


def _apart(points: np.ndarray, distance: float) -> bool:
    """Return whether every pair of ``points`` (k, n) is at least ``distance`` apart."""
    d = points[:, None, :] - points[None, :, :]
    dist = np.sqrt((d * d).sum(axis=2)) + np.eye(len(points)) * 1e9
    return bool(dist.min() >= distance)


def _sphere(m: int) -> np.ndarray:
    """Return m points of a Fibonacci sphere (unit radius), (m, 3)."""
    k = np.arange(m) + 0.5
    z = 1.0 - 2.0 * k / m
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    rho = np.sqrt(1.0 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


def antipodal(rng: np.random.Generator, n: int, m: int) -> tuple[np.ndarray, np.ndarray, float]:
    """
    Return starts, targets and tube radius of the antipodal family.

    Noise of radius σ ~ U(0, NOISE) moves each start and target; in 2-D the circle is
    large enough that neighbours stay 1.2 γ apart after it (ρ ≥ (1.2 γ + 2σ) / (2 sin(π/m))),
    and both the starts and the targets are drawn until they are 1.05 γ apart (targets
    closer than γ cannot all be reached).
    """
    sigma = rng.uniform(0.0, NOISE)
    if n == 2:
        a = 2.0 * math.pi * np.arange(m) / m + rng.uniform(0.0, 2.0 * math.pi / m)
        unit = np.stack([np.cos(a), np.sin(a)], axis=1)
        rho = max(0.4, (1.2 * GAMMA + 2.0 * sigma) / (2.0 * math.sin(math.pi / m)))
    else:
        R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
        unit = _sphere(m) @ R.T
        rho = 0.4
    radius = max(RADIUS, rho + 2.0 * NOISE + 0.02)
    for _ in range(1000):
        starts = rho * unit + np.array([_in_ball(rng, n, sigma) for _ in range(m)])
        targets = -rho * unit + np.array([_in_ball(rng, n, sigma) for _ in range(m)])
        if _apart(starts, 1.05 * GAMMA) and _apart(targets, 1.05 * GAMMA):
            return starts, targets, radius
    raise RuntimeError('antipodal: no starts and targets apart')


def permutation(rng: np.random.Generator, n: int, m: int
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """Return starts, targets and tube radius of the random-permutation family."""
    # room: the members' discs (balls) of radius 0.6 γ fill at most 30 % (20 %) of the
    # ball of radius 0.8 R the starts are drawn in
    fill = 0.3 if n == 2 else 0.2
    radius = max(RADIUS, (m * (0.6 * GAMMA) ** n / fill) ** (1.0 / n) / 0.8)
    for _ in range(100):
        points: list[np.ndarray] = []
        for _ in range(100 * m):
            p = _in_ball(rng, n, 0.8 * radius)
            if all(np.linalg.norm(p - q) >= 1.2 * GAMMA for q in points):
                points.append(p)
                if len(points) == m:
                    starts = np.array(points)
                    return starts, starts[rng.permutation(m)], radius
    raise RuntimeError('permutation: no starts apart')


def _block(count: int, n: int, across: np.ndarray, spacing: float) -> np.ndarray:
    """``count`` points in rows (2-D) or a square grid (3-D) perpendicular to ``across``."""
    if n == 2:
        side = np.array([-across[1], across[0]])
        width = math.ceil(math.sqrt(count))
        out = []
        for k in range(count):
            row, col = divmod(k, width)
            out.append((col - (width - 1) / 2.0) * spacing * side - row * spacing * across)
        return np.array(out)
    basis = np.linalg.svd(across[None, :])[2][1:]      # two unit vectors ⊥ across
    width = math.ceil(math.sqrt(count))
    out = []
    for k in range(count):
        row, col = divmod(k, width)
        out.append((col - (width - 1) / 2.0) * spacing * basis[0]
                   + (row - (width - 1) / 2.0) * spacing * basis[1])
    return np.array(out)


def crossing(rng: np.random.Generator, n: int, m: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Return starts, targets and tube radius of the crossing family (two blocks)."""
    spacing = 1.5 * GAMMA
    half = m // 2
    for _ in range(1000):
        d1 = _unit(rng, n)
        angle = math.radians(rng.uniform(60.0, 180.0))
        other = _unit(rng, n)
        other -= (other @ d1) * d1
        other /= np.linalg.norm(other)
        d2 = math.cos(angle) * d1 + math.sin(angle) * other
        starts, targets = [], []
        for d, count in ((d1, half), (d2, m - half)):
            shape = _block(count, n, d, spacing)
            shape = shape - shape.mean(axis=0)
            along = shape @ d
            reach = 0.3 + 0.5 * float(along.max() - along.min())
            starts.append(shape - reach * d)
            targets.append(shape + reach * d)
        starts, targets = np.concatenate(starts), np.concatenate(targets)
        if _apart(starts, 1.05 * GAMMA) and _apart(targets, 1.05 * GAMMA):
            ends = np.concatenate([starts, targets])
            radius = max(RADIUS, float(np.max(np.linalg.norm(ends, axis=1))) + 0.05)
            return starts, targets, radius
    raise RuntimeError('crossing: no starts apart')


def _radius_for(capacity: float, n: int) -> float:
    """Return the ball radius whose packing bound (team_fit.packing_capacity) is ``capacity``."""
    from team_control.numerics.geometry.packing import packing_capacity

    lo, hi = 0.0, 10.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if packing_capacity(mid * mid * np.eye(n), GAMMA)[0] < capacity:
            lo = mid
        else:
            hi = mid
    return hi


SPREADS = (1.2, 1.15, 1.1, 1.05)
"""The spacings (× γ) a dense pack is spread to, widest first: the widest that fits."""


def packing(rng: np.random.Generator, n: int, m: int, radius: float, tries: int = 4
            ) -> np.ndarray | None:
    """
    Return m points spread in the ball of ``radius`` at mutual distance ≥ 1.05 γ, or None.

    The hexagonal / FCC lattice placement of numerics/safety/fit.py at the widest spacing
    of SPREADS that holds m points (m of them at random); else minimise the squared
    overlaps Σ (g − |x_a − x_b|)⁺² + Σ (|x_a| − (radius − 1e-6))⁺² at g = 1.05 γ (L-BFGS,
    ``tries`` random starts), accept a placement that meets both bounds, and spread it:
    the same minimisation from it at g = 1.1 γ, 1.15 γ, … (SPREADS), kept while it still
    meets them. A pack at spacing exactly γ would hold every neighbour pair at
    b_ij = 0, where the filter's halves forbid the pair any common motion along its
    axis: the pack could not even translate with a moving tube.
    """
    from team_control.numerics.geometry.packing import lattice_placement

    for spread in SPREADS:
        points = lattice_placement(radius * radius * np.eye(n) * (1.0 - 1e-6),
                                   spread * GAMMA, m)
        if len(points) >= m:
            return points[rng.choice(len(points), m, replace=False)]
    found = None
    for _ in range(tries):
        start = np.array([_in_ball(rng, n, radius) for _ in range(m)])
        found = _overlap_packing(start, radius, SPREADS[-1] * GAMMA)
        if found is not None:
            break
    if found is None:
        return None
    for spread in sorted(SPREADS):
        wider = _overlap_packing(found, radius, spread * GAMMA)
        if wider is None:
            break
        found = wider
    return found


def _overlap_packing(start: np.ndarray, radius: float, spacing: float) -> np.ndarray | None:
    """Return the overlap minimum from ``start`` (m, n) if its points are spacing/1.001 apart."""
    from scipy.optimize import minimize

    m, n = start.shape
    g = 1.001 * spacing
    wall = radius - 1e-6
    upper = np.triu(np.ones((m, m), dtype=bool), 1)

    def energy(flat: np.ndarray) -> tuple[float, np.ndarray]:
        x = flat.reshape(m, n)
        d = x[:, None, :] - x[None, :, :]
        dist = np.sqrt((d * d).sum(axis=2)) + np.eye(m)
        over = np.where(upper | upper.T, np.maximum(g - dist, 0.0), 0.0)
        grad = -2.0 * ((over / dist)[:, :, None] * d).sum(axis=1)
        norm = np.sqrt((x * x).sum(axis=1))
        out = np.maximum(norm - wall, 0.0)
        grad += 2.0 * (out / np.maximum(norm, 1e-12))[:, None] * x
        return float(0.5 * (over ** 2).sum() + (out ** 2).sum()), grad.ravel()

    result = minimize(energy, start.ravel(), jac=True, method='L-BFGS-B',
                      options={'maxiter': 2000, 'gtol': 1e-12, 'ftol': 1e-15})
    x = result.x.reshape(m, n)
    if _apart(x, max(spacing / 1.001, 1.001 * GAMMA)) and \
            np.all(np.linalg.norm(x, axis=1) <= radius * (1 - 1e-7)):
        return x
    return None


def dense(rng: np.random.Generator, n: int, m: int) -> tuple[np.ndarray, np.ndarray, float]:
    """
    Return starts, targets and tube radius of the dense-pack family.

    The share f ~ U(0.5, 0.8) of the packing bound asked for, the pack spread as widely
    as fits (:func:`packing`); where no placement is found at that radius (3-D: the
    Steiner bound is far above the densest packings of a small ball), the radius grows
    by 3 % until one is: the share flown is then lower (in 3-D 0.35–0.50; bench/README.md).
    """
    share = rng.uniform(0.5, 0.8)
    radius = _radius_for(m / share, n)
    for _ in range(200):
        points = packing(rng, n, m, radius)
        if points is not None:
            return points, points[rng.permutation(m)], radius
        radius *= 1.03
    raise RuntimeError('dense: no placement')


GENERATORS = {'antipodal': antipodal, 'permutation': permutation, 'crossing': crossing,
              'dense': dense}


@dataclasses.dataclass(frozen=True)
class Case:
    """One run of the bench: a family, the dimension, the tube, m and the seed's index."""

    family: str
    n: int
    moving: bool
    m: int
    index: int

    @property
    def label(self) -> str:
        """Return e.g. ``antipodal 2-D stationary m=8 #3``."""
        tube = 'moving' if self.moving else 'stationary'
        return f'{self.family} {self.n}-D {tube} m={self.m} #{self.index}'


@functools.lru_cache(maxsize=None)
def generated(case: Case) -> tuple[np.ndarray, np.ndarray, float]:
    """Return the starts, targets and tube radius of ``case`` (seeded by its fields; cached)."""
    rng = np.random.default_rng([FAMILIES.index(case.family), case.n, int(case.moving),
                                 case.m, case.index])
    return GENERATORS[case.family](rng, case.n, case.m)


def scenario_data(case: Case, rule: str = RULES[0], max_speed: float = MAX_SPEED) -> dict:
    """Return the scenario mapping of ``case`` (seeded by its fields) flown with ``rule``."""
    starts, targets, radius = generated(case)
    n = case.n
    move = np.zeros(n)
    if case.moving:
        move[0] = MOVE
    shape = (radius * radius * np.eye(n)).tolist()
    members = [{'name': f'uav{i + 1}', 'start': starts[i].tolist(),
                'target': (targets[i] + move).tolist(), 'beta': 1.0} for i in range(case.m)]
    return {
        'name': f'liveness_{case.family}', 'dimension': n,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': STEPS},
        'omega': 0.1, 'min_separation': GAMMA, 'members': members, 'kappa': [],
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': [0.0] * n, 'shape': shape},
            {'t': 1.0, 'center': move.tolist(), 'shape': shape}]},
        'safety': {'filter': 'barrier', 'max_speed': max_speed, 'rate': 1.0, 'deadlock': rule},
        'flight': {'time_scale': 10.0, 'length_scale': 10.0, 'altitude': 50.0},
    }


# ---------------------------------------------------------------------------- runs

LQ = 'lq'
"""The rule name of a case's LQ run (``safety.filter: none``)."""
LQ_RULE = 'catch_up'
"""The ``deadlock`` written in the LQ run's file: ``filter: none`` reads it not (its
trajectory is the same under any rule), and it stays what it was so that the LQ runs of a
DIR keep their keys when the default rule changes."""


def speed_for(lq_peak: float) -> float:
    """Return the speed limit of a case whose LQ peaks at ``lq_peak``: max(3, 1.5 × it)."""
    return max(MAX_SPEED, SPEED_ROOM * lq_peak)


def spec(case: Case, rule: str, max_speed: float = MAX_SPEED) -> RunSpec:
    """Return the sweep run of ``case`` flown with ``rule`` (``lq``: the filter off)."""
    from team_control.sweep.grid import ID_LENGTH, run_key

    data = scenario_data(case, LQ_RULE if rule == LQ else rule, max_speed)
    if rule == LQ:
        data['safety']['filter'] = 'none'
    key = run_key('simulate', case.index, data)
    values = tuple(dataclasses.asdict(case).items()) + (('rule', rule),)
    return RunSpec(run=key[:ID_LENGTH], key=key, kind='simulate', seed=case.index,
                   values=values, scenario=data)


def numbers(out: Path, record: dict) -> dict:
    """Return the numbers the tables use from a finished run's record and metrics.json."""
    if record['status'] != 'ok':
        raise RuntimeError(f"run {record['run']} {record['values']}: {record['status']}: "
                           f"{record['error']}")
    metrics = json.loads((out / 'runs' / record['run'] / 'metrics.json').read_text())
    return {'error': max(metrics['terminal_error']), 'stall': max(metrics['stall_time']),
            'cost': metrics['closed_loop_cost'], 'closest': metrics['min_pairwise_distance'],
            'relaxed': metrics['containment_relaxed_steps'],
            'failures': metrics['qp_failures'], 'peak': metrics['max_speed_used'],
            'seconds': record['wall_s']}


def run_all(todo: list[Case], rules: tuple[str, ...], out: Path, workers: int | None,
            scheduler: str | None, rerun: tuple[str, ...] = (), finished_only: bool = False
            ) -> list[dict]:
    """
    Run every case as the LQ and under every rule through the sweep engine; the rows.

    Each (case, rule) is one run of ``team-control simulate`` on a Dask worker
    (team_control/sweep: a LocalCluster of ``workers`` processes, or the running cluster
    at ``scheduler``), its files under ``out``/runs/<run>/, keyed by its scenario: a
    second call on the same ``out`` runs only what is missing. ``rerun``: rules whose
    finished runs are run again (the code of a rule changed, not its scenario).
    ``finished_only``: run nothing; the rows of the cases whose runs are all finished.
    """
    from team_control.sweep.runner import finished, RECORD, RUNS, run_specs

    start = time.time()
    done = [0]

    def progress(one: RunSpec, record: dict) -> None:
        done[0] += 1
        values = dict(one.values)
        label = Case(**{k: values[k] for k in ('family', 'n', 'moving', 'm', 'index')}).label
        print(f"[{done[0]} {time.time() - start:.0f} s] {label} {values['rule']}: "
              f"{record['status']}", file=sys.stderr, flush=True)

    def run(specs: dict) -> dict:
        if finished_only:
            return {one.run: record for one in specs.values()
                    if (record := finished(out, one)) is not None}
        for (case, rule), one in specs.items():
            if rule in rerun:
                (out / RUNS / one.run / RECORD).unlink(missing_ok=True)
        return run_specs(list(specs.values()), out, workers, scheduler, progress)

    # the LQ first: its peak speed sets the filtered runs' limit (speed_for)
    lq_specs = {(case, LQ): spec(case, LQ) for case in todo}
    records = run(lq_specs)
    todo = [case for case in todo if lq_specs[case, LQ].run in records]
    lq = {case: numbers(out, records[lq_specs[case, LQ].run]) for case in todo}
    specs = {(case, rule): spec(case, rule, speed_for(lq[case]['peak']))
             for case in todo for rule in rules}
    records = run(specs)
    rows = []
    for case in todo:
        if not all(specs[case, rule].run in records for rule in rules):
            continue
        row: dict = {'case': dataclasses.asdict(case), LQ: lq[case],
                     'max_speed': speed_for(lq[case]['peak'])}
        for rule in rules:
            row[rule] = numbers(out, records[specs[case, rule].run])
        rows.append(row)
    return rows


WITNESS = 'witness'
"""The key of a row's witness (bench/_witness.py), when ``--witness`` asked for it."""


def _witness_key(case: Case, speed: float, reach: float) -> str:
    """Return the cache key of a case's witness: the case, its limits, the settings."""
    import hashlib

    import _witness

    settings = {k: getattr(_witness, k) for k in (
        'KNOTS', 'SUBSAMPLES', 'GAMMA_MARGIN', 'SPEED_MARGIN', 'CONTAIN_MARGIN',
        'ERROR_MARGIN', 'MAX_ITER', 'MAX_SECONDS', 'REFINED_SUBSAMPLES')}
    text = json.dumps([dataclasses.asdict(case), repr(speed), repr(reach), settings],
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _witness_of(job: tuple[Case, float, float]) -> dict:
    """Return the witness of one (case, speed limit, allowed error) as a dict (a pool job)."""
    from _witness import witness

    case, speed, reach = job
    starts, targets, radius = generated(case)
    move = np.zeros(case.n)
    if case.moving:
        move[0] = MOVE
    return witness(starts, targets + move, radius, move, speed, reach, GAMMA,
                   seed=case.index).as_dict()


def add_witnesses(rows: list[dict], out: Path, workers: int, cached_only: bool = False
                  ) -> None:
    """
    Add every row's centralised witness (bench/_witness.py) under WITNESS, cached in ``out``.

    The witness must keep the filtered runs' speed limit and end within the LQ's max
    terminal error + SLACK. Missing ones run on a process pool of ``workers`` (none with
    ``cached_only``: those rows are left without WITNESS, out of the witness tables).
    """
    from concurrent.futures import as_completed, ProcessPoolExecutor

    folder = out / 'witness'
    folder.mkdir(parents=True, exist_ok=True)
    todo = {}
    for row in rows:
        case = Case(**row['case'])
        reach = row[LQ]['error'] + SLACK
        path = folder / f"{_witness_key(case, row['max_speed'], reach)}.json"
        if path.exists():
            row[WITNESS] = json.loads(path.read_text())
        elif not cached_only:
            todo[path] = (row, (case, row['max_speed'], reach))
    start = time.time()
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        order = sorted(todo, key=lambda path: todo[path][1][0].m)    # the quick ones first
        futures = {pool.submit(_witness_of, todo[path][1]): path for path in order}
        for k, future in enumerate(as_completed(futures)):
            path = futures[future]
            row, (case, _, _) = todo[path]
            row[WITNESS] = future.result()
            path.write_text(json.dumps(row[WITNESS]))
            print(f'[witness {k + 1}/{len(todo)} {time.time() - start:.0f} s] {case.label}: '
                  f"{row[WITNESS]['status']} ({row[WITNESS]['seconds']:.0f} s)",
                  file=sys.stderr, flush=True)


def cases(families: tuple[str, ...], ms: tuple[int, ...], seeds: int) -> list[Case]:
    """Return every case: family × dimension × tube × m × seed, the largest m first."""
    out = [Case(f, n, moving, m, k) for m in sorted(ms, reverse=True) for f in families
           for n in (2, 3) for moving in (False, True) for k in range(seeds)]
    return out


# ---------------------------------------------------------------------------- tables

def arrived(row: dict, rule: str) -> bool:
    """Return whether ``rule``'s run arrived: max terminal error ≤ the LQ's + SLACK."""
    return row[rule]['error'] <= row['lq']['error'] + SLACK


def _share(values: list[bool]) -> str:
    return f'{100.0 * sum(values) / len(values):.1f} %' if values else '–'


def tables(rows: list[dict], rules: tuple[str, ...], by: tuple[str, ...]) -> list[str]:
    """Return a markdown table of ``rows`` grouped by the case fields ``by``."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        key = tuple(row['case'][k] for k in by)
        groups.setdefault(key, []).append(row)
    head = ' | '.join(by) + ' | cases | ' + ' | '.join(
        f'{rule}: arrive / stall / stall ≥ {LONG_STALL:g} / J price' for rule in rules)
    lines = ['| ' + head + ' |', '|' + '---|' * (len(by) + 1 + len(rules))]
    for key in sorted(groups):
        group = groups[key]
        cells = []
        for rule in rules:
            price = statistics.median(r[rule]['cost'] / r['lq']['cost'] for r in group)
            arrive = _share([arrived(r, rule) for r in group])
            stall = _share([r[rule]['stall'] > 0.0 for r in group])
            long = _share([r[rule]['stall'] >= LONG_STALL for r in group])
            cells.append(f'{arrive} / {stall} / {long} / {price:.3f}')
        names = [('3-D' if v == 3 else '2-D') if k == 'n' else
                 ('moving' if v else 'stationary') if k == 'moving' else str(v)
                 for k, v in zip(by, key)]
        lines.append('| ' + ' | '.join(names) + f' | {len(group)} | ' + ' | '.join(cells) + ' |')
    return lines


def witness_tables(rows: list[dict], rules: tuple[str, ...], by: tuple[str, ...]
                   ) -> list[str]:
    """Return a markdown table: the share witnessed, each rule's arrival among those."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        if WITNESS in row:
            groups.setdefault(tuple(row['case'][k] for k in by), []).append(row)
    head = ' | '.join(by) + ' | cases | witnessed | ' + ' | '.join(
        f'{rule}: arrive / arrive among witnessed' for rule in rules)
    lines = ['| ' + head + ' |', '|' + '---|' * (len(by) + 2 + len(rules))]
    for key in sorted(groups):
        group = groups[key]
        seen = [r for r in group if r[WITNESS]['found']]
        cells = [f'{_share([arrived(r, rule) for r in group])} / '
                 f'{_share([arrived(r, rule) for r in seen])}' for rule in rules]
        names = [('3-D' if v == 3 else '2-D') if k == 'n' else
                 ('moving' if v else 'stationary') if k == 'moving' else str(v)
                 for k, v in zip(by, key)]
        lines.append('| ' + ' | '.join(names) + f' | {len(group)} | '
                     + _share([r[WITNESS]['found'] for r in group]) + ' | '
                     + ' | '.join(cells) + ' |')
    return lines


def witness_lines(rows: list[dict]) -> list[str]:
    """Return one line per reason a witness was not found, and the witnesses' times."""
    found = [r[WITNESS] for r in rows if WITNESS in r]
    if not found:
        return []
    import re

    reasons: dict[str, int] = {}
    for w in found:
        if not w['found']:
            why = re.sub(r' \(.*?\)', '', w['status'])     # without the figures
            reasons[why] = reasons.get(why, 0) + 1
    out = [f"- {sum(w['found'] for w in found)} of {len(found)} cases witnessed; median "
           f"search {statistics.median(w['seconds'] for w in found):.1f} s, longest "
           f"{max(w['seconds'] for w in found):.0f} s; closest approach of the witnesses "
           f"{min((w['closest'] for w in found if w['found']), default=math.nan):.6f}"]
    out += [f'- not witnessed ({count}): {why}' for why, count in sorted(reasons.items())]
    return out


def safety_lines(rows: list[dict], rules: tuple[str, ...]) -> list[str]:
    """Return one line per rule: γ kept on every run, relaxed steps, QP failures."""
    out = []
    for rule in rules:
        closest = min(r[rule]['closest'] for r in rows)
        relaxed = sum(r[rule]['relaxed'] for r in rows)
        with_relaxed = sum(r[rule]['relaxed'] > 0 for r in rows)
        failures = sum(r[rule]['failures'] for r in rows)
        seconds = statistics.median(r[rule]['seconds'] for r in rows)
        out.append(f'- {rule}: closest approach over all runs {closest:.6f} (γ {GAMMA}: '
                   f"{'kept' if closest >= GAMMA else 'BROKEN'}), containment relaxed on "
                   f'{relaxed} member-steps in {with_relaxed} runs, {failures} QP failures, '
                   f'median simulate {seconds:.2f} s')
    return out


def failures_lines(rows: list[dict], rule: str, limit: int = 20) -> list[str]:
    """Return the runs that did not arrive under ``rule`` (at most ``limit``)."""
    bad = [r for r in rows if not arrived(r, rule)]
    out = []
    for r in bad[:limit]:
        case = Case(**r['case'])
        out.append(f"- {case.label}: max terminal error {r[rule]['error']:.3f} "
                   f"(LQ {r['lq']['error']:.3f}), longest stall {r[rule]['stall']:.3f}")
    if len(bad) > limit:
        out.append(f'- … and {len(bad) - limit} more')
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the bench; tables to stdout, progress to stderr."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true',
                        help=f'one seed per case, m = {", ".join(map(str, QUICK_MS))}')
    parser.add_argument('--workers', type=int, default=2,
                        help='Dask workers of the local cluster (default 2)')
    parser.add_argument('--scheduler', default=None,
                        help='a running Dask scheduler (tcp://host:8786) instead')
    parser.add_argument('-o', '--out', type=Path, default=None,
                        help='the sweep directory (runs/<run>/; default a temporary one); '
                             'a second call on it runs only what is missing')
    parser.add_argument('--finished-only', action='store_true',
                        help='run nothing: the tables of the cases finished in --out '
                             '(with --witness: of the witnesses found there)')
    parser.add_argument('--rerun', default='',
                        help='rules whose runs in --out are run again (their code changed)')
    parser.add_argument('--seeds', type=int, default=None,
                        help=f'runs per family × dimension × tube × m (default {SEEDS})')
    parser.add_argument('--ms', default=None, help='member counts (default 4,8,16,32)')
    parser.add_argument('--families', default=','.join(FAMILIES))
    parser.add_argument('--rules', default=','.join(RULES))
    parser.add_argument('--witness', action='store_true',
                        help='also look for a centralised witness of every case '
                             '(bench/_witness.py; cached in DIR/witness/)')
    parser.add_argument('--json', type=Path, default=None, help='also write every row here')
    parser.add_argument('--from-json', type=Path, default=None,
                        help='print the tables of the rows a run wrote with --json (no runs)')
    args = parser.parse_args(argv)
    seeds = args.seeds or (QUICK_SEEDS if args.quick else SEEDS)
    ms = (tuple(int(v) for v in args.ms.split(',')) if args.ms
          else QUICK_MS if args.quick else MS)
    families = tuple(args.families.split(','))
    rules = tuple(args.rules.split(','))
    if args.from_json is not None:
        saved = json.loads(args.from_json.read_text())
        print('\n'.join(report(saved['rows'], rules, saved['header'])))
        return 0
    todo = cases(families, ms, seeds)
    for var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ[var] = '1'
    from planner import machine_lines

    machine = machine_lines(dict(os.environ))
    start = time.time()
    print(f'liveness: {len(todo)} cases × (LQ + {len(rules)} rules) through the sweep engine',
          file=sys.stderr, flush=True)
    rerun = tuple(r for r in args.rerun.split(',') if r)
    if args.out is None:
        with tempfile.TemporaryDirectory(prefix='liveness-') as tmp:
            rows = run_all(todo, rules, Path(tmp), args.workers, args.scheduler)
    else:
        rows = run_all(todo, rules, args.out, args.workers, args.scheduler, rerun,
                       args.finished_only)
    if args.witness:
        with tempfile.TemporaryDirectory(prefix='witness-') as tmp:
            add_witnesses(rows, args.out or Path(tmp), args.workers, args.finished_only)
    where = args.scheduler or f'{args.workers} local Dask workers'
    rows.sort(key=lambda r: tuple(r['case'].values()))
    header = [f'# bench/liveness.py: {len(rows)} cases, {time.time() - start:.0f} s on '
              f'{where} (team_control/sweep)', ''] + machine + ['']
    if args.json is not None:
        args.json.write_text(json.dumps({'header': header, 'rows': rows}))
    print('\n'.join(report(rows, rules, header)))
    return 0


def report(rows: list[dict], rules: tuple[str, ...], header: list[str]) -> list[str]:
    """Return the markdown report of ``rows``: the header, then the tables."""
    out = list(header)
    out += [f'Each run: LQ + {", ".join(rules)}; arrive: max terminal error ≤ that of the LQ + '
            f'{SLACK:g}; stall: the stall_time of some member > 0; stall ≥ {LONG_STALL:g}: at '
            f'least a quarter of the horizon; J price: median of J / J_LQ.', '']
    out += ['## Per family', ''] + tables(rows, rules, ('family',)) + ['']
    out += ['## Per family, dimension and tube', '']
    out += tables(rows, rules, ('family', 'n', 'moving')) + ['']
    out += ['## Per family and m', ''] + tables(rows, rules, ('family', 'm')) + ['']
    if any(WITNESS in r for r in rows):
        out += ['## Witnessed (a centralised flight that arrives exists)', '']
        out += witness_tables(rows, rules, ('family',)) + ['']
        out += witness_tables(rows, rules, ('family', 'n', 'moving')) + ['']
        out += witness_tables(rows, rules, ('family', 'm')) + ['']
        out += witness_lines(rows) + ['']
    out += ['## Safety', ''] + safety_lines(rows, rules) + ['']
    out += [f'## Runs that did not arrive under {rules[0]}', '']
    out += failures_lines(rows, rules[0]) or ['- none']
    return out


if __name__ == '__main__':
    sys.exit(main())
