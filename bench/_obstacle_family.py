"""
Seeded families of obstacle placements for mode constrained (bench/obstacles.py, the tests).

A team of 3 flies its tube (radius 0.3 at both ends) from the origin to (4, 0[, 0]) in
one unit of plan time, |v| <= mu. Feasible placements (each by construction: every
obstacle at least 0.9 from the start and the target, every gap between two obstacles at
least 0.45 wide, a way through shorter than mu allows):

* ``on_line``: 1-3 spheres centred exactly on the straight line (radius 0.15-0.5 alone,
  0.15-0.3 with others);
* ``near_line``: 1-5 spheres of radius 0.1-0.3 within 0.4 of it;
* ``walls``: a wall of 4 touching spheres across the line with one gap of 0.6-0.9 at a
  random place (going around its ends is longer than the timing allows);
* ``moving``: 1-2 spheres crossing the line at 1.5-3 units per unit time, at t 0.3-0.7.

Infeasible placements (:func:`infeasible`) are walls without a wide enough gap, one
obstacle too large to go around at |v| <= mu, and obstacles on the start or the target.
"""

from __future__ import annotations

import copy

import numpy as np

KINDS = ('on_line', 'near_line', 'walls', 'moving')
PER_KIND = {'on_line': 7, 'near_line': 7, 'walls': 6, 'moving': 5}
"""Placements per kind and dimension: 25 per dimension, 50 in all."""


def base(n: int, steps: int = 100, intervals: int = 25, mu: float = 6.0) -> dict:
    """Return the scenario (a dict, as its YAML) without obstacles, n = 2 or 3."""
    z = [0.0] if n == 3 else []
    starts = [[-0.1, 0.1] + z, [0.1, 0.1] + z, [0.0, -0.1] + ([0.05] if n == 3 else [])]
    return {
        'name': f'family_{n}d', 'dimension': n,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': steps},
        'omega': 0.1, 'min_separation': 0.05,
        'members': [{'name': f'uav{k + 1}', 'start': s,
                     'target': [s[0] + 4.0] + s[1:], 'beta': 5.0}
                    for k, s in enumerate(starts)],
        'kappa': [[0, 0.5, 0.5], [0.5, 0, 0.5], [0.5, 0.5, 0]],
        'ellipsoid': {
            'mode': 'constrained', 'center': [0.0] * n,
            'shape': (0.09 * np.eye(n)).tolist(), 'target_center': [4.0] + [0.0] * (n - 1),
            'target_shape': (0.09 * np.eye(n)).tolist(), 'sigma': 0.05,
            'weights': {'alpha1': 1.0, 'alpha2': 1.0, 'beta1': 0.0, 'beta2': 0.0,
                        'D_center': 100.0, 'D_shape': 100.0},
            'bounds': {'mu': mu, 'upsilon': 3.0, 'lambda_minus': 0.05, 'lambda_plus': 0.5},
            'intervals': intervals, 'min_eig': 0.001, 'terminal': 'hard'},
        'safety': {'filter': 'barrier', 'max_speed': 10.0, 'rate': 1.0},
        'flight': {'time_scale': 10.0, 'length_scale': 10.0, 'altitude': 50.0},
    }


def _sphere(name: str, c, r: float, velocity=None, clearance: float = 0.05) -> dict:
    out = {'name': name, 'kind': 'sphere', 'center': [float(x) for x in c], 'radius': float(r),
           'clearance': clearance}
    if velocity is not None:
        out['velocity'] = [float(x) for x in velocity]
    return out


def _point(n: int, x: float, lateral: np.ndarray) -> np.ndarray:
    return np.concatenate([[x], lateral[:n - 1]])


def _apart(spheres: list[tuple[np.ndarray, float]], c: np.ndarray, r: float,
           gap: float = 0.45) -> bool:
    return all(np.linalg.norm(c - d) - r - s >= gap for d, s in spheres)


def placement(kind: str, n: int, rng: np.random.Generator) -> list[dict]:
    """Return the obstacles of one feasible placement of ``kind`` in dimension n."""
    out: list[dict] = []
    if kind in ('on_line', 'near_line'):
        count = int(rng.integers(1, 4 if kind == 'on_line' else 6))
        placed: list[tuple[np.ndarray, float]] = []
        tries = 0
        while len(placed) < count:
            tries += 1
            if tries > 500:                  # no room left: start again
                placed, tries = [], 0
            top = 0.5 if count == 1 else 0.3
            r = float(rng.uniform(0.15, top) if kind == 'on_line' else rng.uniform(0.1, 0.3))
            lateral = (np.zeros(2) if kind == 'on_line'
                       else rng.uniform(-0.4, 0.4, size=2))
            x = float(rng.uniform(0.9 + r, 3.1 - r))
            c = _point(n, x, lateral)
            if _apart(placed, c, r):
                placed.append((c, r))
        out = [_sphere(f'rock{k + 1}', c, r) for k, (c, r) in enumerate(placed)]
    elif kind == 'walls':
        r, width = 0.35, float(rng.uniform(0.6, 0.9))
        g = float(rng.uniform(-0.5, 0.5))
        step = 2 * r
        ys = [g + width / 2 + r, g + width / 2 + r + step,
              g - width / 2 - r, g - width / 2 - r - step]
        x = float(rng.uniform(1.7, 2.3))
        out = [_sphere(f'wall{k + 1}', _point(n, x, np.array([y, 0.0])), r)
               for k, y in enumerate(ys)]
    elif kind == 'moving':
        count = int(rng.integers(1, 3))
        xs = rng.permutation([1.4, 2.6])[:count]
        for k, x in enumerate(xs):
            speed = float(rng.uniform(1.5, 3.0))
            when = float(rng.uniform(0.3, 0.7))
            side = float(rng.choice([-1.0, 1.0]))
            lateral = np.array([-side * speed * when, 0.0])
            v = np.array([side * speed, 0.0])
            if n == 3 and rng.random() < 0.5:
                lateral, v = lateral[::-1].copy(), v[::-1].copy()
            out.append(_sphere(f'plane{k + 1}', _point(n, float(x), lateral),
                               float(rng.uniform(0.15, 0.3)),
                               velocity=np.concatenate([[0.0], v[:n - 1]])))
    else:
        raise ValueError(kind)
    return out


def feasible(seed: int = 0, steps: int = 100, intervals: int = 25) -> list[tuple[str, dict]]:
    """Return the 50 feasible placements: (label, scenario dict), seeded."""
    rng = np.random.default_rng(seed)
    out = []
    for n in (2, 3):
        for kind in KINDS:
            for k in range(PER_KIND[kind]):
                data = copy.deepcopy(base(n, steps, intervals))
                data['obstacles'] = placement(kind, n, rng)
                label = f'{n}d-{kind}-{k}'
                data['name'] = label.replace('-', '_')
                out.append((label, data))
    return out


def infeasible(steps: int = 100, intervals: int = 25) -> list[tuple[str, dict, str]]:
    """Return the infeasible placements: (label, scenario dict, a blocking obstacle's name)."""
    out = []
    for n in (2, 3):
        def wall(gap: float, mu: float = 5.0) -> dict:
            data = base(n, steps, intervals, mu=mu)
            r = 0.35
            ys = [gap / 2 + r + k * 2 * r for k in range(4)]
            ys += [-y for y in ys]
            data['obstacles'] = [_sphere(f'wall{k + 1}', _point(n, 2.0, np.array([y, 0.0])), r)
                                 for k, y in enumerate(ys)]
            return data

        cases: list[tuple[str, dict, str]] = []
        if n == 2:
            cases += [('2d-wall-closed', wall(0.0), 'wall1'),
                      ('2d-wall-gap-0.05', wall(0.05), 'wall1'),
                      ('2d-wall-gap-0.1', wall(0.1), 'wall1')]
            flat = base(n, steps, intervals, mu=5.0)
            flat['obstacles'] = [{'name': 'ridge', 'kind': 'ellipsoid', 'center': [2.0, 0.3],
                                  'shape': [[0.04, 0.0], [0.0, 4.0]], 'clearance': 0.05}]
            cases.append(('2d-ridge', flat, 'ridge'))
        else:
            grid = base(n, steps, intervals, mu=4.5)
            grid['obstacles'] = [_sphere(f'ball{3 * i + j + 1}',
                                         [2.0, 1.0 * (i - 1), 1.0 * (j - 1)],
                                         0.75) for i in range(3) for j in range(3)]
            cases.append(('3d-grid-closed', grid, 'ball5'))
            disc = base(n, steps, intervals, mu=4.5)
            disc['obstacles'] = [{'name': 'disc', 'kind': 'ellipsoid', 'center': [2.0, 0.0, 0.0],
                                  'shape': np.diag([0.04, 4.0, 4.0]).tolist(),
                                  'clearance': 0.05}]
            cases.append(('3d-disc', disc, 'disc'))
        big = base(n, steps, intervals, mu=5.0)
        big['obstacles'] = [{'name': 'mountain', 'kind': 'ellipsoid',
                             'center': _point(n, 2.0, np.zeros(2)).tolist(),
                             'shape': np.diag([1.44] + [4.84] * (n - 1)).tolist(),
                             'clearance': 0.05}]
        cases.append((f'{n}d-mountain', big, 'mountain'))
        on_target = base(n, steps, intervals)
        on_target['obstacles'] = [_sphere('hangar', _point(n, 4.0, np.zeros(2)), 0.2)]
        cases.append((f'{n}d-on-target', on_target, 'hangar'))
        arriving = base(n, steps, intervals)
        arriving['obstacles'] = [_sphere('tanker', _point(n, 4.0, np.array([-2.0, 0.0])), 0.2,
                                         velocity=_point(n, 0.0, np.array([2.0, 0.0])))]
        cases.append((f'{n}d-onto-target', arriving, 'tanker'))
        on_start = base(n, steps, intervals)
        on_start['obstacles'] = [_sphere('tower', _point(n, 0.3, np.array([0.3, 0.0])), 0.1)]
        cases.append((f'{n}d-on-start', on_start, 'tower'))
        for label, data, name in cases:
            data['name'] = label.replace('-', '_').replace('.', '')
            out.append((label, data, name))
    return out
