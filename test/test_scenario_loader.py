"""The scenario loader: valid files, malformed files (in process and via the CLI), config/."""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from team_control.errors import ScenarioError
from team_control.scenario import Flight, OptimalTubeSpec, Safety, WaypointTubeSpec
from team_control.scenario_loader import load_scenario, scenario_from_dict
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
CONFIG_FILES = sorted(p for p in CONFIG.glob('*.yaml') if not p.name.endswith('.params.yaml'))

# A valid 2-D waypoint scenario (the Figure-1 data, three knots) ...
WAYPOINTS = """\
name: base
dimension: 2
horizon: {t0: 0.0, theta: 1.0, steps: 100}
omega: 0.1
min_separation: 0.05
members:
  - {name: uav1, start: [0.0, 0.5], target: [0.75, 0.75], beta: 5.87}
  - {name: uav2, start: [0.5, 0.0], target: [1.25, 1.25], beta: 5.88}
  - {name: uav3, start: [0.0, 0.0], target: [1.0, 1.0], beta: 5.85}
kappa:
  [[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]]
ellipsoid:
  mode: waypoints
  knots:
    - {t: 0.0, center: [0.1667, 0.1667], shape: [[0.25, 0], [0, 0.25]]}
    - {t: 0.5, center: [0.6, 0.6], shape: [[0.3, 0.05], [0.05, 0.2]]}
    - {t: 1.0, center: [1.0, 1.0], shape: [[0.25, 0], [0, 0.25]]}
flight:
  time_scale: 10.0
  length_scale: 10.0
  altitude: 50.0
"""

# ... the same with kappa as a pair list ...
PAIRS = WAYPOINTS.replace(
    'kappa:\n  [[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]]\n',
    'kappa:\n  - [uav1, uav2, 1.13]\n  - [uav3, uav1, 1.15]\n  - [uav2, uav3, 1.10]\n',
)

# ... and a valid 2-D optimal-tube scenario with every optional key.
OPTIMAL = """\
name: base_optimal
dimension: 2
horizon: {t0: 0.0, theta: 2.0, steps: 50}
omega: 0.1
min_separation: 0.05
members:
  - {name: uav1, start: [0.0, 0.2], target: [2.0, 1.2], beta: 4.0}
  - {name: uav2, start: [0.2, 0.0], target: [2.2, 1.0], beta: 5.0}
kappa: [[0, 0.2], [0.2, 0]]
ellipsoid:
  mode: optimal
  center: [0.1, 0.1]
  shape: [[0.25, 0.0], [0.0, 0.16]]
  target_center: [2.1, 1.1]
  target_shape: [[0.4, 0.1], [0.1, 0.2]]
  sigma: 0.2
  A: [[0.0, -0.6], [0.6, 0.0]]
  B: [[1.0, 0.0], [0.0, 1.0]]
  C: [[1.0, 0.0], [0.0, 1.0]]
  T: [[0.0, -0.5], [0.5, 0.0]]
  weights: {alpha1: 1.0, alpha2: 2.0, beta1: 0.0, beta2: 0.5,
            D_center: 100, D_shape: [[50, 0], [0, 80]]}
  bounds: {mu: 2.0, upsilon: 0.5, lambda_minus: 0.3, lambda_plus: 0.8}
method: euler
"""


def mutate(base: str, old: str, new: str) -> str:
    """Return ``base`` with the single occurrence of ``old`` replaced by ``new``."""
    assert base.count(old) == 1, f'{old!r} occurs {base.count(old)} times in the base text'
    return base.replace(old, new)


W, P, OPT = WAYPOINTS, PAIRS, OPTIMAL
MEMBER1 = '{name: uav2, start: [0.5, 0.0], target: [1.25, 1.25], beta: 5.88}'

# ... and the waypoint scenario with a full safety block (docs/interface.md §2.1) and one
# member overriding its speed limit.
SAFETY_BLOCK = """\
safety:
  filter: barrier
  max_speed: 3.0
  rate: 0.5
  deadlock: right_hand
"""
SAFE = mutate(W, 'beta: 5.88}', 'beta: 5.88, max_speed: 1.5}') + SAFETY_BLOCK
KNOT1 = '{t: 0.5, center: [0.6, 0.6], shape: [[0.3, 0.05], [0.05, 0.2]]}'

# (id, file text, the field the error must name)
MALFORMED = [
    # missing keys, top level and nested
    ('missing-name', mutate(W, 'name: base\n', ''), 'name'),
    ('missing-ellipsoid', W[:W.index('ellipsoid:')] + W[W.index('flight:'):], 'ellipsoid'),
    ('missing-horizon-steps', mutate(W, ', steps: 100}', '}'), 'horizon.steps'),
    (
        'missing-member-beta',
        mutate(W, 'target: [1.25, 1.25], beta: 5.88', 'target: [1.25, 1.25]'),
        'members[1].beta',
    ),
    (
        'missing-knot-shape',
        mutate(W, ', shape: [[0.3, 0.05], [0.05, 0.2]]', ''),
        'ellipsoid.knots[1].shape',
    ),
    ('missing-mode', mutate(W, '  mode: waypoints\n', ''), 'ellipsoid.mode'),
    (
        'missing-optimal-target-shape',
        mutate(OPT, '  target_shape: [[0.4, 0.1], [0.1, 0.2]]\n', ''),
        'ellipsoid.target_shape',
    ),
    (
        'partial-waypoint-target',
        mutate(
            W,
            '  mode: waypoints\n',
            '  mode: waypoints\n  target_center: [1.0, 1.0]\n  sigma: 0.1\n',
        ),
        'ellipsoid.target_shape',
    ),
    # wrong sizes and shapes
    (
        'start-3-numbers',
        mutate(W, 'start: [0.5, 0.0]', 'start: [0.5, 0.0, 1.0]'),
        'members[1].start',
    ),
    ('target-not-a-list', mutate(W, 'target: [1.0, 1.0]', 'target: 1.0'), 'members[2].target'),
    (
        'center-1-number',
        mutate(W, 'center: [0.6, 0.6]', 'center: [0.6]'),
        'ellipsoid.knots[1].center',
    ),
    (
        'shape-3-rows',
        mutate(W, '[[0.3, 0.05], [0.05, 0.2]]', '[[0.3, 0.05], [0.05, 0.2], [0, 0]]'),
        'ellipsoid.knots[1].shape',
    ),
    (
        'shape-row-length',
        mutate(W, '[[0.3, 0.05], [0.05, 0.2]]', '[[0.3, 0.05], [0.05, 0.2, 0]]'),
        'ellipsoid.knots[1].shape[1]',
    ),
    (
        'shape-not-symmetric',
        mutate(W, '[[0.3, 0.05], [0.05, 0.2]]', '[[0.3, 0.05], [0.06, 0.2]]'),
        'ellipsoid.knots[1].shape[1][0]',
    ),
    (
        'shape-indefinite',
        mutate(W, '[[0.3, 0.05], [0.05, 0.2]]', '[[0.3, 0.5], [0.5, 0.2]]'),
        'ellipsoid.knots[1].shape',
    ),
    (
        'shape-negative-definite',
        mutate(OPT, 'shape: [[0.25, 0.0], [0.0, 0.16]]', 'shape: [[-0.25, 0.0], [0.0, -0.16]]'),
        'ellipsoid.shape',
    ),
    # scalars out of range
    ('omega-negative', mutate(W, 'omega: 0.1', 'omega: -0.1'), 'omega'),
    ('omega-zero', mutate(W, 'omega: 0.1', 'omega: 0'), 'omega'),
    ('beta-negative', mutate(W, 'beta: 5.85', 'beta: -5.85'), 'members[2].beta'),
    (
        'min-separation-negative',
        mutate(W, 'min_separation: 0.05', 'min_separation: -0.05'),
        'min_separation',
    ),
    ('steps-zero', mutate(W, 'steps: 100', 'steps: 0'), 'horizon.steps'),
    ('steps-negative', mutate(W, 'steps: 100', 'steps: -5'), 'horizon.steps'),
    ('steps-fraction', mutate(W, 'steps: 100', 'steps: 10.5'), 'horizon.steps'),
    ('steps-float', mutate(W, 'steps: 100', 'steps: 100.0'), 'horizon.steps'),
    ('theta-equals-t0', mutate(W, 'theta: 1.0', 'theta: 0.0'), 'horizon.theta'),
    ('theta-before-t0', mutate(W, 't0: 0.0, theta: 1.0', 't0: 2.0, theta: 1.0'), 'horizon.theta'),
    ('dimension-4', mutate(W, 'dimension: 2', 'dimension: 4'), 'dimension'),
    ('dimension-float', mutate(W, 'dimension: 2', 'dimension: 2.0'), 'dimension'),
    ('sigma-zero-optimal', mutate(OPT, 'sigma: 0.2', 'sigma: 0.0'), 'ellipsoid.sigma'),
    ('sigma-negative-optimal', mutate(OPT, 'sigma: 0.2', 'sigma: -0.2'), 'ellipsoid.sigma'),
    (
        'lambda-plus-below-minus',
        mutate(OPT, 'lambda_plus: 0.8', 'lambda_plus: 0.2'),
        'ellipsoid.bounds.lambda_plus',
    ),
    (
        'lambda-plus-equals-minus',
        mutate(OPT, 'lambda_plus: 0.8', 'lambda_plus: 0.3'),
        'ellipsoid.bounds.lambda_plus',
    ),
    ('bounds-mu-negative', mutate(OPT, 'mu: 2.0', 'mu: -2.0'), 'ellipsoid.bounds.mu'),
    ('weights-alpha1-zero', mutate(OPT, 'alpha1: 1.0', 'alpha1: 0'), 'ellipsoid.weights.alpha1'),
    (
        'weights-beta2-negative',
        mutate(OPT, 'beta2: 0.5', 'beta2: -0.5'),
        'ellipsoid.weights.beta2',
    ),
    (
        'weights-D-center-zero',
        mutate(OPT, 'D_center: 100', 'D_center: 0'),
        'ellipsoid.weights.D_center',
    ),
    (
        'weights-D-shape-indefinite',
        mutate(OPT, '[[50, 0], [0, 80]]', '[[50, 0], [0, -80]]'),
        'ellipsoid.weights.D_shape',
    ),
    (
        'B-singular',
        mutate(OPT, 'B: [[1.0, 0.0], [0.0, 1.0]]', 'B: [[1.0, 2.0], [0.5, 1.0]]'),
        'ellipsoid.B',
    ),
    (
        'flight-time-scale-zero',
        mutate(W, 'time_scale: 10.0', 'time_scale: 0'),
        'flight.time_scale',
    ),
    # knots
    ('knot-times-not-increasing', mutate(W, '{t: 0.5,', '{t: 0.0,'), 'ellipsoid.knots[1].t'),
    ('knot-times-decreasing', mutate(W, '{t: 1.0,', '{t: 0.4,'), 'ellipsoid.knots[2].t'),
    ('knots-end-before-theta', mutate(W, '{t: 1.0,', '{t: 0.9,'), 'ellipsoid.knots[2].t'),
    ('knots-start-after-t0', mutate(W, '{t: 0.0,', '{t: 0.1,'), 'ellipsoid.knots[0].t'),
    (
        'single-knot',
        mutate(
            W,
            f'    - {KNOT1}\n    - {{t: 1.0, center: [1.0, 1.0], '
            'shape: [[0.25, 0], [0, 0.25]]}\n',
            '',
        ),
        'ellipsoid.knots',
    ),
    # members
    (
        'members-empty',
        W[:W.index('members:')] + 'members: []\nkappa: []\n' + W[W.index('ellipsoid:'):],
        'members',
    ),
    (
        'member-not-a-mapping',
        mutate(W, MEMBER1, '[uav2, [0.5, 0.0], [1.25, 1.25], 5.88]'),
        'members[1]',
    ),
    ('member-duplicate-name', mutate(W, 'name: uav2', 'name: uav1'), 'members[1].name'),
    ('member-name-uppercase', mutate(W, 'name: uav1', 'name: UAV1'), 'members[0].name'),
    ('member-name-leading-digit', mutate(W, 'name: uav3', 'name: 3uav'), 'members[2].name'),
    ('member-name-double-underscore', mutate(W, 'name: uav3', 'name: uav__3'), 'members[2].name'),
    ('member-name-trailing-underscore', mutate(W, 'name: uav3', 'name: uav3_'), 'members[2].name'),
    ('member-name-reserved-team', mutate(W, 'name: uav3', 'name: team'), 'members[2].name'),
    ('member-name-number', mutate(W, 'name: uav3', 'name: 3'), 'members[2].name'),
    # kappa
    ('kappa-not-symmetric', mutate(W, '[1.13, 0, 1.10]', '[1.2, 0, 1.10]'), 'kappa[1][0]'),
    ('kappa-negative', mutate(W, '[[0, 1.13, 1.15]', '[[0, 1.13, -1.15]'), 'kappa[0][2]'),
    ('kappa-nonzero-diagonal', mutate(W, '[1.13, 0, 1.10]', '[1.13, 0.5, 1.10]'), 'kappa[1][1]'),
    ('kappa-wrong-rows', mutate(W, ', [1.15, 1.10, 0]]', ']'), 'kappa'),
    ('kappa-string-entry', mutate(W, '[[0, 1.13, 1.15]', "[[0, '1.13', 1.15]"), 'kappa[0][1]'),
    (
        'kappa-pair-unknown-member',
        mutate(P, '[uav3, uav1, 1.15]', '[uav3, uav9, 1.15]'),
        'kappa[1][1]',
    ),
    (
        'kappa-pair-same-member',
        mutate(P, '[uav3, uav1, 1.15]', '[uav3, uav3, 1.15]'),
        'kappa[1][1]',
    ),
    (
        'kappa-pair-duplicate-reversed',
        mutate(P, '[uav2, uav3, 1.10]', '[uav1, uav3, 1.10]'),
        'kappa[2]',
    ),
    ('kappa-pair-negative', mutate(P, '[uav2, uav3, 1.10]', '[uav2, uav3, -1.10]'), 'kappa[2][2]'),
    ('kappa-pair-two-items', mutate(P, '[uav2, uav3, 1.10]', '[uav2, uav3]'), 'kappa[2]'),
    # modes, keys, methods
    ('unknown-mode', mutate(W, 'mode: waypoints', 'mode: spline'), 'ellipsoid.mode'),
    ('unknown-top-key-typo', mutate(W, 'omega: 0.1', 'omgea: 0.1'), 'omgea'),
    ('unknown-nested-key-typo', mutate(W, 'theta: 1.0', 'theat: 1.0'), 'horizon.theat'),
    ('unknown-member-key-typo', mutate(W, 'beta: 5.87', 'betta: 5.87'), 'members[0].betta'),
    (
        'optimal-key-in-waypoints',
        mutate(W, '  mode: waypoints\n', '  mode: waypoints\n  A: [[0, 0], [0, 0]]\n'),
        'ellipsoid.A',
    ),
    ('unknown-method', W + 'method: rk4\n', 'method'),
    ('scenario-name-with-space', mutate(W, 'name: base', "name: 'my scenario'"), 'name'),
    # YAML and file level
    ('yaml-syntax-error', mutate(W, 'omega: 0.1\n', 'omega: [0.1\n'), 'yaml'),
    (
        'yaml-bad-indentation',
        mutate(W, '  mode: waypoints\n', '  mode: waypoints\n knots: 1\n'),
        'yaml',
    ),
    ('yaml-duplicate-key', W + 'omega: 0.2\n', 'yaml'),
    ('empty-file', '', '(file)'),
    ('only-comments', '# nothing here\n', '(file)'),
    ('list-not-mapping', '- name: base\n- dimension: 2\n', '(file)'),
    ('scalar-not-mapping', 'hello\n', '(file)'),
    # number types
    ('bool-for-number', mutate(W, 'omega: 0.1', 'omega: true'), 'omega'),
    ('string-for-number', mutate(W, 'omega: 0.1', "omega: 'fast'"), 'omega'),
    ('exponent-without-dot', mutate(W, 'omega: 0.1', 'omega: 1e-1'), 'omega'),
    ('null-for-number', mutate(W, 'beta: 5.87', 'beta: null'), 'members[0].beta'),
    ('nan', mutate(W, 'target: [0.75, 0.75]', 'target: [0.75, .nan]'), 'members[0].target[1]'),
    ('inf', mutate(W, 'theta: 1.0', 'theta: .inf'), 'horizon.theta'),
    (
        'nan-in-shape',
        mutate(OPT, '[[0.4, 0.1], [0.1, 0.2]]', '[[0.4, 0.1], [0.1, .nan]]'),
        'ellipsoid.target_shape[1][1]',
    ),
    # the safety block and members[i].max_speed
    ('safety-not-a-mapping', W + 'safety: barrier\n', 'safety'),
    ('safety-null', W + 'safety:\n', 'safety'),
    ('safety-list', W + 'safety: [barrier, 3.0]\n', 'safety'),
    ('safety-filter-unknown', mutate(SAFE, 'filter: barrier', 'filter: cbf'), 'safety.filter'),
    ('safety-filter-typo', mutate(SAFE, 'filter: barrier', 'filter: barier'), 'safety.filter'),
    (
        'safety-filter-yaml-boolean',
        mutate(SAFE, 'filter: barrier', 'filter: off'),
        'safety.filter',
    ),
    ('safety-filter-null', mutate(SAFE, 'filter: barrier', 'filter: null'), 'safety.filter'),
    (
        'safety-deadlock-unknown',
        mutate(SAFE, 'deadlock: right_hand', 'deadlock: left_hand'),
        'safety.deadlock',
    ),
    (
        'safety-deadlock-number',
        mutate(SAFE, 'deadlock: right_hand', 'deadlock: 1'),
        'safety.deadlock',
    ),
    (
        'safety-unknown-key-typo',
        mutate(SAFE, '  max_speed: 3.0', '  max_sped: 3.0'),
        'safety.max_sped',
    ),
    (
        'safety-key-of-other-block',
        mutate(SAFE, '  rate: 0.5\n', '  rate: 0.5\n  gamma: 0.05\n'),
        'safety.gamma',
    ),
    ('safety-max-speed-zero', mutate(SAFE, 'max_speed: 3.0', 'max_speed: 0'), 'safety.max_speed'),
    (
        'safety-max-speed-negative',
        mutate(SAFE, 'max_speed: 3.0', 'max_speed: -3.0'),
        'safety.max_speed',
    ),
    (
        'safety-max-speed-inf',
        mutate(SAFE, 'max_speed: 3.0', 'max_speed: .inf'),
        'safety.max_speed',
    ),
    (
        'safety-max-speed-nan',
        mutate(SAFE, 'max_speed: 3.0', 'max_speed: .nan'),
        'safety.max_speed',
    ),
    (
        'safety-max-speed-string',
        mutate(SAFE, 'max_speed: 3.0', "max_speed: '3.0'"),
        'safety.max_speed',
    ),
    (
        'safety-max-speed-bool',
        mutate(SAFE, 'max_speed: 3.0', 'max_speed: true'),
        'safety.max_speed',
    ),
    (
        'safety-max-speed-list',
        mutate(SAFE, 'max_speed: 3.0', 'max_speed: [3.0, 3.0]'),
        'safety.max_speed',
    ),
    ('safety-rate-zero', mutate(SAFE, 'rate: 0.5', 'rate: 0'), 'safety.rate'),
    ('safety-rate-above-one', mutate(SAFE, 'rate: 0.5', 'rate: 1.5'), 'safety.rate'),
    ('safety-rate-negative', mutate(SAFE, 'rate: 0.5', 'rate: -0.5'), 'safety.rate'),
    ('safety-rate-exponent-without-dot', mutate(SAFE, 'rate: 0.5', 'rate: 5e-1'), 'safety.rate'),
    ('safety-rate-bool', mutate(SAFE, 'rate: 0.5', 'rate: yes'), 'safety.rate'),
    (
        'safety-barrier-without-max-speed',
        mutate(SAFE, '  max_speed: 3.0\n', ''),
        'safety.max_speed',
    ),
    ('safety-empty-block-means-barrier', W + 'safety: {}\n', 'safety.max_speed'),
    (
        'safety-barrier-some-members-unlimited',
        mutate(mutate(SAFE, '  max_speed: 3.0\n', ''), 'beta: 5.87}', 'beta: 5.87, max_speed: 2}'),
        'safety.max_speed',
    ),
    ('safety-duplicate-key', SAFE + '  rate: 0.7\n', 'yaml'),
    (
        'member-max-speed-zero',
        mutate(SAFE, 'max_speed: 1.5}', 'max_speed: 0}'),
        'members[1].max_speed',
    ),
    (
        'member-max-speed-negative',
        mutate(SAFE, 'max_speed: 1.5}', 'max_speed: -1.5}'),
        'members[1].max_speed',
    ),
    (
        'member-max-speed-inf',
        mutate(SAFE, 'max_speed: 1.5}', 'max_speed: .inf}'),
        'members[1].max_speed',
    ),
    (
        'member-max-speed-string',
        mutate(SAFE, 'max_speed: 1.5}', 'max_speed: fast}'),
        'members[1].max_speed',
    ),
    (
        'member-max-speed-null',
        mutate(SAFE, 'max_speed: 1.5}', 'max_speed: null}'),
        'members[1].max_speed',
    ),
    (
        'member-max-speed-bool',
        mutate(SAFE, 'max_speed: 1.5}', 'max_speed: false}'),
        'members[1].max_speed',
    ),
    (
        'member-max-speed-typo',
        mutate(SAFE, 'max_speed: 1.5}', 'maxspeed: 1.5}'),
        'members[1].maxspeed',
    ),
]
MALFORMED_IDS = [case[0] for case in MALFORMED]
assert len(set(MALFORMED_IDS)) == len(MALFORMED_IDS)


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f'{name}.yaml'
    path.write_text(text, encoding='utf-8')
    return path


# --------------------------------------------------------------------------- valid files


def test_base_texts_are_valid(tmp_path):
    for name, text in (('w', W), ('p', P), ('o', OPT), ('s', SAFE)):
        load_scenario(write(tmp_path, name, text))


def test_waypoint_values(tmp_path):
    path = write(tmp_path, 'base', W)
    sc = load_scenario(path)
    assert sc.source == path
    assert sc.name == 'base' and sc.dimension == 2 and sc.m == 3
    assert (sc.horizon.t0, sc.horizon.theta, sc.horizon.steps) == (0.0, 1.0, 100)
    assert sc.horizon.dt == pytest.approx(0.01)
    assert sc.omega == 0.1 and sc.min_separation == 0.05
    assert sc.names == ('uav1', 'uav2', 'uav3')
    np.testing.assert_array_equal(sc.starts, [[0, 0.5], [0.5, 0], [0, 0]])
    np.testing.assert_array_equal(sc.targets, [[0.75, 0.75], [1.25, 1.25], [1, 1]])
    np.testing.assert_array_equal(sc.betas, [5.87, 5.88, 5.85])
    np.testing.assert_array_equal(sc.kappa, [[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]])
    assert sc.kappa.dtype == float and sc.kappa.shape == (3, 3)
    tube = sc.ellipsoid
    assert isinstance(tube, WaypointTubeSpec) and tube.mode == 'waypoints'
    assert [k.t for k in tube.knots] == [0.0, 0.5, 1.0]
    np.testing.assert_array_equal(tube.knots[1].shape, [[0.3, 0.05], [0.05, 0.2]])
    assert tube.knots[1].center.shape == (2,) and tube.knots[1].shape.shape == (2, 2)
    assert tube.target is None
    assert (
        tube.bounds.mu,
        tube.bounds.upsilon,
        tube.bounds.lambda_minus,
        tube.bounds.lambda_plus,
    ) == (None,) * 4
    assert sc.flight == Flight(10.0, 10.0, 50.0)
    assert sc.method == 'exact'
    for member in sc.members:
        assert member.start.dtype == float and member.start.shape == (2,)


def test_kappa_pair_form_equals_matrix_form():
    matrix = scenario_from_dict(yaml.safe_load(W)).kappa
    pairs = scenario_from_dict(yaml.safe_load(P)).kappa
    np.testing.assert_array_equal(matrix, pairs)


def test_kappa_pairs_absent_are_zero_and_empty_list_is_no_interaction():
    text = mutate(P, '  - [uav3, uav1, 1.15]\n', '')
    K = scenario_from_dict(yaml.safe_load(text)).kappa
    np.testing.assert_array_equal(K, [[0, 1.13, 0], [1.13, 0, 1.10], [0, 1.10, 0]])
    text = W.replace(
        'kappa:\n  [[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]]\n', 'kappa: []\n'
    )
    np.testing.assert_array_equal(scenario_from_dict(yaml.safe_load(text)).kappa, np.zeros((3, 3)))


def test_kappa_symmetric_to_1e12_is_accepted_and_symmetrised():
    data = yaml.safe_load(W)
    data['kappa'][1][0] = 1.13 + 5e-13
    K = scenario_from_dict(data).kappa
    np.testing.assert_array_equal(K, K.T)
    assert K[0, 1] == pytest.approx(1.13, abs=1e-12)
    data['kappa'][1][0] = 1.13 + 5e-12
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data)
    assert err.value.field == 'kappa[1][0]'


def test_shapes_are_symmetrised_exactly():
    data = yaml.safe_load(W)
    data['ellipsoid']['knots'][1]['shape'] = [[0.3, 0.05], [0.05 + 1e-15, 0.2]]
    shape = scenario_from_dict(data).ellipsoid.knots[1].shape
    np.testing.assert_array_equal(shape, shape.T)
    data['ellipsoid']['knots'][1]['shape'] = [[0.3, 0.05], [0.05 + 1e-9, 0.2]]
    with pytest.raises(ScenarioError, match='symmetric'):
        scenario_from_dict(data)


def test_defaults_flight_and_method():
    data = yaml.safe_load(W)
    del data['flight']
    sc = scenario_from_dict(data)
    assert sc.flight == Flight() and sc.method == 'exact' and sc.source is None
    data['flight'] = {'altitude': 20}
    assert scenario_from_dict(data).flight == Flight(altitude=20.0)


def test_optimal_values():
    sc = scenario_from_dict(yaml.safe_load(OPT), source='x.yaml')
    assert sc.source == Path('x.yaml') and sc.method == 'euler'
    tube = sc.ellipsoid
    assert isinstance(tube, OptimalTubeSpec) and tube.mode == 'optimal'
    np.testing.assert_array_equal(tube.center, [0.1, 0.1])
    np.testing.assert_array_equal(tube.target.shape, [[0.4, 0.1], [0.1, 0.2]])
    assert tube.target.sigma == 0.2
    np.testing.assert_array_equal(tube.A, [[0, -0.6], [0.6, 0]])
    np.testing.assert_array_equal(tube.T, [[0, -0.5], [0.5, 0]])
    w = tube.weights
    assert (w.alpha1, w.alpha2, w.beta1, w.beta2) == (1.0, 2.0, 0.0, 0.5)
    np.testing.assert_array_equal(w.D_center, 100 * np.eye(2))
    np.testing.assert_array_equal(w.D_shape, [[50, 0], [0, 80]])
    assert (
        tube.bounds.mu,
        tube.bounds.upsilon,
        tube.bounds.lambda_minus,
        tube.bounds.lambda_plus,
    ) == (2.0, 0.5, 0.3, 0.8)


def test_optimal_defaults():
    data = yaml.safe_load(OPT)
    for key in ('A', 'B', 'C', 'T', 'weights', 'bounds'):
        del data['ellipsoid'][key]
    tube = scenario_from_dict(data).ellipsoid
    np.testing.assert_array_equal(tube.A, np.zeros((2, 2)))
    np.testing.assert_array_equal(tube.B, np.eye(2))
    np.testing.assert_array_equal(tube.C, np.eye(2))
    np.testing.assert_array_equal(tube.T, np.zeros((2, 2)))
    w = tube.weights
    assert (w.alpha1, w.alpha2, w.beta1, w.beta2) == (1.0, 1.0, 0.0, 0.0)
    np.testing.assert_array_equal(w.D_center, 100 * np.eye(2))
    np.testing.assert_array_equal(w.D_shape, 100 * np.eye(2))
    assert tube.bounds.mu is None and tube.bounds.lambda_plus is None
    data['ellipsoid']['weights'] = {'D_shape': 7}
    w = scenario_from_dict(data).ellipsoid.weights
    np.testing.assert_array_equal(w.D_shape, 7 * np.eye(2))
    assert w.alpha1 == 1.0


def test_waypoint_extension_target_and_bounds():
    text = mutate(
        W,
        '  mode: waypoints\n',
        '  mode: waypoints\n  target_center: [1.0, 1.0]\n'
        '  target_shape: [[0.2, 0], [0, 0.2]]\n  sigma: 0.1\n  bounds: {mu: 3}\n',
    )
    tube = scenario_from_dict(yaml.safe_load(text)).ellipsoid
    np.testing.assert_array_equal(tube.target.center, [1, 1])
    assert tube.target.sigma == 0.1 and tube.bounds.mu == 3.0 and tube.bounds.upsilon is None


def test_knots_may_extend_beyond_the_horizon():
    text = mutate(W, '{t: 0.0,', '{t: -1.0,')
    text = mutate(text, '{t: 1.0,', '{t: 2.0,')
    assert [k.t for k in scenario_from_dict(yaml.safe_load(text)).ellipsoid.knots] == [
        -1.0,
        0.5,
        2.0,
    ]


def test_safety_absent_means_filter_none_undeclared():
    sc = scenario_from_dict(yaml.safe_load(W))
    assert sc.safety == Safety()
    assert sc.safety.filter == 'none' and not sc.safety.enabled and not sc.safety.declared
    assert all(member.max_speed is None for member in sc.members)
    np.testing.assert_array_equal(sc.max_speeds, [np.inf] * 3)
    sc = scenario_from_dict(yaml.safe_load(OPT))
    assert sc.safety == Safety() and not sc.safety.declared


def test_safety_full_block_and_member_override():
    sc = scenario_from_dict(yaml.safe_load(SAFE))
    assert sc.safety == Safety(filter='barrier', max_speed=3.0, rate=0.5, deadlock='right_hand',
                               declared=True)
    assert sc.safety.enabled
    assert [member.max_speed for member in sc.members] == [None, 1.5, None]
    assert sc.max_speeds.dtype == float and sc.max_speeds.shape == (3,)
    np.testing.assert_array_equal(sc.max_speeds, [3.0, 1.5, 3.0])
    text = mutate(SAFE, 'deadlock: right_hand', 'deadlock: none')
    assert scenario_from_dict(yaml.safe_load(text)).safety.deadlock == 'none'


def test_safety_block_defaults():
    """Once the block is given: filter barrier, rate 1, deadlock on_time, declared."""
    sc = scenario_from_dict(yaml.safe_load(W + 'safety: {max_speed: 2}\n'))
    assert sc.safety == Safety(filter='barrier', max_speed=2.0, rate=1.0, deadlock='on_time',
                               declared=True)
    assert isinstance(sc.safety.max_speed, float)
    np.testing.assert_array_equal(sc.max_speeds, [2.0] * 3)


def test_safety_filter_none_needs_no_speed_limit():
    sc = scenario_from_dict(yaml.safe_load(W + 'safety: {filter: none}\n'))
    assert sc.safety.declared and not sc.safety.enabled and sc.safety.filter == 'none'
    assert sc.safety.max_speed == np.inf
    np.testing.assert_array_equal(sc.max_speeds, [np.inf] * 3)
    # a member may still give its own limit
    text = mutate(W, 'beta: 5.85}', 'beta: 5.85, max_speed: 0.5}') + 'safety: {filter: none}\n'
    np.testing.assert_array_equal(scenario_from_dict(yaml.safe_load(text)).max_speeds,
                                  [np.inf, np.inf, 0.5])


def test_safety_barrier_with_every_member_limited_needs_no_block_limit():
    text = mutate(W, 'beta: 5.87}', 'beta: 5.87, max_speed: 1}')
    text = mutate(text, 'beta: 5.88}', 'beta: 5.88, max_speed: 2.5}')
    text = mutate(text, 'beta: 5.85}', 'beta: 5.85, max_speed: 0.25}')
    sc = scenario_from_dict(yaml.safe_load(text + 'safety: {filter: barrier}\n'))
    assert sc.safety.enabled and sc.safety.max_speed == np.inf
    np.testing.assert_array_equal(sc.max_speeds, [1.0, 2.5, 0.25])


def test_safety_rate_bounds_are_inclusive_at_one():
    for rate, expected in (('1', 1.0), ('1.0', 1.0), ('0.001', 0.001)):
        text = mutate(SAFE, 'rate: 0.5', f'rate: {rate}')
        assert scenario_from_dict(yaml.safe_load(text)).safety.rate == expected


def test_safety_block_may_come_before_members():
    """The barrier check reads the members lazily, wherever the block is in the file."""
    members = mutate(W, 'beta: 5.88}', 'beta: 5.88, max_speed: 1.5}')
    text = 'safety: {max_speed: 3.0, rate: 0.25}\n' + members
    sc = scenario_from_dict(yaml.safe_load(text))
    np.testing.assert_array_equal(sc.max_speeds, [3.0, 1.5, 3.0])
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(yaml.safe_load('safety: {}\n' + W))
    assert err.value.field == 'safety.max_speed'


@pytest.mark.parametrize(
    ('text', 'expected'),
    [
        (mutate(SAFE, '  max_speed: 3.0', '  max_sped: 3.0'), "did you mean 'max_speed'?"),
        (mutate(SAFE, 'filter: barrier', 'filter: barier'), "did you mean 'barrier'?"),
        (
            mutate(SAFE, 'deadlock: right_hand', 'deadlock: righthand'),
            "did you mean 'right_hand'?",
        ),
        (mutate(SAFE, 'filter: barrier', 'filter: off'), 'got the boolean false'),
        (mutate(SAFE, 'rate: 0.5', 'rate: 1.5'), 'must be ≤ 1'),
        (mutate(SAFE, 'rate: 0.5', 'rate: 0'), 'must be > 0'),
        (mutate(SAFE, 'max_speed: 1.5}', 'max_speed: 0}'), 'must be > 0'),
        (W + 'safety: 3\n', 'expected a mapping {filter, max_speed, rate, deadlock}, got 3'),
        (
            mutate(SAFE, '  max_speed: 3.0\n', ''),
            'required when filter is barrier, unless every member gives max_speed '
            '(the radius of its P_i, eq 12); members[0] (uav1), members[2] (uav3) do not',
        ),
        (
            W + 'safety: {}\n',
            'required when filter is barrier (the default when a safety block is given)',
        ),
    ],
)
def test_safety_messages_are_helpful(text, expected):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(yaml.safe_load(text))
    assert expected in str(err.value)


def test_missing_file():
    with pytest.raises(ScenarioError) as err:
        load_scenario('/nonexistent/scenario.yaml')
    assert err.value.field == '(file)'
    assert 'No such file' in str(err.value)


def test_not_utf8(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_bytes(b'name: \xff\xfe\n')
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert err.value.field == '(file)'


def test_error_text_is_one_line_field_then_message():
    err = ScenarioError('members[1].start', 'expected 2 numbers\n(dimension is 2), got 3')
    assert str(err) == 'members[1].start: expected 2 numbers (dimension is 2), got 3'
    assert err.field == 'members[1].start' and '\n' not in str(err)


@pytest.mark.parametrize(
    ('old', 'new', 'expected'),
    [
        (
            'start: [0.5, 0.0]',
            'start: [0.5, 0.0, 1.0]',
            'members[1].start: expected 2 numbers (dimension is 2), got 3',
        ),
        ('omega: 0.1', 'omgea: 0.1', "did you mean 'omega'?"),
        ('mode: waypoints', 'mode: optimum', "did you mean 'optimal'?"),
        ('name: uav1', 'name: UAV1', "use 'uav1'"),
        ('omega: 0.1', 'omega: 1e-1', 'write 0.1'),
        ('name: uav2', 'name: uav1', 'also members[0].name'),
    ],
)
def test_messages_are_helpful(tmp_path, old, new, expected):
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, 'case', mutate(W, old, new)))
    assert expected in str(err.value)


def test_pairs_unknown_member_hint():
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(yaml.safe_load(mutate(P, '[uav3, uav1, 1.15]', '[uav3, uav11, 1.15]')))
    assert 'uav11' in err.value.message and 'uav1, uav2, uav3' in err.value.message


def test_first_problem_in_file_order_is_reported():
    text = mutate(W, 'omega: 0.1', 'omega: -1')
    text = mutate(text, 'beta: 5.85', 'beta: -1')
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(yaml.safe_load(text))
    assert err.value.field == 'omega'


# --------------------------------------------------------------------------- malformed files


def test_enough_malformed_cases():
    assert len(MALFORMED) >= 25


@pytest.mark.parametrize(('name', 'text', 'field'), MALFORMED, ids=MALFORMED_IDS)
def test_malformed_in_process(tmp_path, name, text, field):
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, name, text))
    error = err.value
    assert error.field == field, str(error)
    assert str(error) == f'{field}: {error.message}'
    assert '\n' not in str(error) and error.message


def assert_one_error_line(path: Path, field: str, status: int, stdout: str, stderr: str) -> None:
    """``plan`` on a malformed file: status 2, one stderr line naming the field and the file."""
    assert status == 2, stderr
    assert 'Traceback' not in stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert f'{field}: ' in lines[0]
    assert str(path) in lines[0]
    assert stdout == ''


@pytest.mark.parametrize(('name', 'text', 'field'), MALFORMED, ids=MALFORMED_IDS)
def test_malformed_cli(tmp_path, capsys, name, text, field):
    """``team-control plan`` (the CLI's main, in process) on every malformed file."""
    from team_control import cli

    path = write(tmp_path, name, text)
    status = cli.main(['plan', str(path)])
    out = capsys.readouterr()
    assert_one_error_line(path, field, status, out.out, out.err)


CLI_PROCESSES = ('missing-name', 'shape-indefinite', 'yaml-syntax-error', 'empty-file',
                 'kappa-string-entry', 'safety-max-speed-nan')
"""A handful of kinds (a missing key, a bad matrix, YAML that does not parse, nothing at all,
a wrong type, a NaN) also through a real ``python -m team_control.cli`` process."""


@pytest.mark.parametrize('name', CLI_PROCESSES)
def test_malformed_cli_process(tmp_path, name):
    """The same as a process: exit 2, one line, no traceback, nothing on stdout."""
    _, text, field = next(case for case in MALFORMED if case[0] == name)
    path = write(tmp_path, name, text)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    done = subprocess.run([sys.executable, '-m', 'team_control.cli', 'plan', str(path)],
                          capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert_one_error_line(path, field, done.returncode, done.stdout, done.stderr)


# --------------------------------------------------------------------------- shipped files


@pytest.mark.parametrize('path', CONFIG_FILES, ids=[p.name for p in CONFIG_FILES])
def test_shipped_config_loads(path):
    sc = load_scenario(path)
    assert sc.name == path.stem
    text = path.read_text(encoding='utf-8')
    assert text.startswith('# '), 'every shipped file starts with a comment block'
    assert text.splitlines()[1].startswith('#')


def test_shipped_files_present():
    names = {p.stem for p in CONFIG_FILES}
    assert {'paper_fig1', 'paper_fig2', 'paper_fig3', 'swarm3d', 'swarm3d_optimal'} <= names
    assert any(load_scenario(p).dimension == 3 and load_scenario(p).m >= 6 for p in CONFIG_FILES)


PAPER_KAPPA_12 = np.array([[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]])
PAPER_KAPPA_3 = np.array([[0, 1.03, 1.05], [1.03, 0, 1.00], [1.05, 1.00, 0]])


@pytest.mark.parametrize(
    ('stem', 'starts', 'kappa'),
    [
        ('paper_fig1', [[0, 0.5], [0.5, 0], [0, 0]], PAPER_KAPPA_12),
        ('paper_fig2', [[0, 1.5], [2, 0], [0, 0]], PAPER_KAPPA_12),
        ('paper_fig3', [[0, 0.5], [0.5, 0], [0, 0]], PAPER_KAPPA_3),
    ],
)
def test_paper_scenarios(stem, starts, kappa):
    sc = load_scenario(CONFIG / f'{stem}.yaml')
    assert sc.dimension == 2 and sc.names == ('uav1', 'uav2', 'uav3')
    np.testing.assert_array_equal(sc.starts, starts)
    np.testing.assert_array_equal(sc.targets, [[0.75, 0.75], [1.25, 1.25], [1, 1]])
    np.testing.assert_array_equal(sc.betas, [5.87, 5.88, 5.85])
    np.testing.assert_array_equal(sc.kappa, kappa)
    assert sc.omega == 0.1 and sc.min_separation == 0.05
    assert (sc.horizon.t0, sc.horizon.theta, sc.horizon.steps) == (0.0, 1.0, 1000)
    assert sc.flight == Flight(10.0, 10.0, 50.0)
    tube = sc.ellipsoid
    assert tube.mode == 'waypoints' and [k.t for k in tube.knots] == [0.0, 1.0]
    # the same chosen tube in all three: centroid of the Figure-1 starts -> centroid of the targets
    np.testing.assert_allclose(tube.knots[0].center, [1 / 6, 1 / 6], rtol=1e-15)
    np.testing.assert_array_equal(tube.knots[1].center, [1, 1])
    for knot in tube.knots:
        np.testing.assert_array_equal(knot.shape, 0.25 * np.eye(2))
    assert 'does NOT publish' in (CONFIG / f'{stem}.yaml').read_text()


def _containment(points, center, shape):
    d = np.asarray(points) - center
    return np.einsum('ij,ij->i', d, np.linalg.solve(shape, d.T).T)


def _min_distance(points):
    points = np.asarray(points)
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return d[np.triu_indices(len(points), 1)].min()


def _laplacian(K):
    return np.diag(K.sum(axis=1)) - K


def test_swarm3d_sufficient_condition():
    """W(t) ⪰ 0 for all t with ≥ 20 % margin: λ_max(L_κ) ≤ 0.8 · min β / max_t λ_max(Q(t))."""
    sc = load_scenario(CONFIG / 'swarm3d.yaml')
    knots = sc.ellipsoid.knots
    knot_t = np.array([k.t for k in knots])
    knot_Q = np.array([k.shape for k in knots])
    t = np.linspace(sc.horizon.t0, sc.horizon.theta, 4001)
    Q = np.empty((len(t), 3, 3))
    for a in range(3):
        for b in range(3):
            Q[:, a, b] = np.interp(t, knot_t, knot_Q[:, a, b])
    eig = np.linalg.eigvalsh(Q)
    assert eig[:, 0].min() > 0
    max_lambda_Q = max(eig[:, -1].max(), np.linalg.eigvalsh(knot_Q)[:, -1].max())
    lambda_L = np.linalg.eigvalsh(_laplacian(sc.kappa))[-1]
    bound = sc.betas.min() / max_lambda_Q
    assert lambda_L <= 0.8 * bound, (lambda_L, bound)
    # and directly: the smallest eigenvalue of W(t) on the grid is positive
    L = _laplacian(sc.kappa)
    for Qt in Q[::100]:
        Wt = np.kron(np.diag(sc.betas), np.linalg.inv(Qt)) - np.kron(L, np.eye(3))
        assert np.linalg.eigvalsh(Wt)[0] > 0


def test_swarm3d_geometry():
    sc = load_scenario(CONFIG / 'swarm3d.yaml')
    assert sc.dimension == 3 and sc.m == 8
    assert sc.names == tuple(f'uav{i}' for i in range(1, 9))
    assert (sc.horizon.t0, sc.horizon.theta, sc.horizon.steps) == (0.0, 2.0, 1000)
    assert sc.min_separation == 0.05
    assert 3 <= sc.betas.min() < sc.betas.max() <= 6 and len(set(sc.betas)) > 4
    raw = yaml.safe_load((CONFIG / 'swarm3d.yaml').read_text())
    assert all(
        isinstance(p, list) and isinstance(p[0], str) for p in raw['kappa']
    ), 'pair-list kappa'
    knots = sc.ellipsoid.knots
    assert sc.ellipsoid.mode == 'waypoints' and 4 <= len(knots) <= 5
    assert knots[0].t == 0.0 and knots[-1].t == 2.0
    first, last = knots[0], knots[-1]
    assert _containment(sc.starts, first.center, first.shape).max() < 1
    assert _containment(sc.targets, last.center, last.shape).max() < 1
    assert _min_distance(sc.starts) >= 0.1 and _min_distance(sc.targets) >= 0.1
    # the centre path turns
    centers = np.array([k.center for k in knots])
    steps = np.diff(centers, axis=0)
    steps /= np.linalg.norm(steps, axis=1)[:, None]
    assert np.degrees(np.arccos(np.clip(steps[0] @ steps[-1], -1, 1))) > 45
    # the shapes are non-diagonal, rotate and stretch
    for k in knots:
        assert np.abs(k.shape - np.diag(np.diag(k.shape))).max() > 1e-3
    vals, vecs = zip(*(np.linalg.eigh(k.shape) for k in knots))
    assert abs(vecs[0][:, -1] @ vecs[-1][:, -1]) < 0.9  # the major axis turns
    assert np.ptp([v[-1] for v in vals]) > 0.05  # the major semi-axis changes


def test_swarm3d_optimal_geometry():
    sc = load_scenario(CONFIG / 'swarm3d_optimal.yaml')
    tube = sc.ellipsoid
    assert sc.dimension == 3 and sc.m == 6 and tube.mode == 'optimal'
    assert (sc.horizon.t0, sc.horizon.theta, sc.horizon.steps) == (0.0, 2.0, 1000)
    np.testing.assert_allclose(tube.center, sc.starts.mean(axis=0), atol=1e-4)
    assert 1.8 <= np.linalg.norm(tube.target.center - tube.center) <= 2.2
    np.testing.assert_array_equal(tube.T, -tube.T.T)
    assert tube.T[1, 0] == pytest.approx(0.5)
    np.testing.assert_array_equal(tube.A, -tube.A.T)
    eig = np.linalg.eigvalsh(tube.target.shape)
    assert 2 <= eig[-1] / eig[0] <= 3
    w = tube.weights
    assert (w.alpha1, w.alpha2, w.beta1, w.beta2) == (1.0, 1.0, 0.0, 0.0)
    np.testing.assert_array_equal(w.D_center, 100 * np.eye(3))
    np.testing.assert_array_equal(w.D_shape, 100 * np.eye(3))
    assert tube.target.sigma == 0.2
    b = tube.bounds
    assert None not in (b.mu, b.upsilon, b.lambda_minus, b.lambda_plus)
    assert b.lambda_minus < np.linalg.norm(tube.shape) < b.lambda_plus
    assert b.lambda_minus < np.linalg.norm(tube.target.shape) < b.lambda_plus
    raw = yaml.safe_load((CONFIG / 'swarm3d_optimal.yaml').read_text())
    assert isinstance(raw['kappa'][0][0], (int, float)), 'matrix-form kappa'
    assert _containment(sc.starts, tube.center, tube.shape).max() < 1
    assert _containment(sc.targets, tube.target.center, tube.target.shape).max() < 1
    assert _min_distance(sc.starts) >= 0.1 and _min_distance(sc.targets) >= 0.1
    lambda_L = np.linalg.eigvalsh(_laplacian(sc.kappa))[-1]
    for shape in (tube.shape, tube.target.shape):
        assert lambda_L <= 0.5 * sc.betas.min() / np.linalg.eigvalsh(shape)[-1]


# --------------------------------------------------------------------------- fuzzing

def _paths(node, prefix=()):
    """Every (path, value) inside a parsed YAML tree."""
    yield prefix, node
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _paths(value, prefix + (i,))


def _replaced(tree, path, value):
    if not path:
        return value
    copy = dict(tree) if isinstance(tree, dict) else list(tree)
    copy[path[0]] = _replaced(tree[path[0]], path[1:], value)
    return copy


_LEAVES = st.one_of(
    st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(allow_nan=True),
    st.text(max_size=5), st.sampled_from(['uav1', 'waypoints', 'optimal', '1e3', 'team']))
_VALUES = st.recursive(
    _LEAVES, lambda inner: st.lists(inner, max_size=4)
    | st.dictionaries(st.sampled_from(['t', 'mode', 'mu', 'x', 'name']), inner, max_size=3),
    max_leaves=8)
_TREES = [yaml.safe_load(text) for text in (WAYPOINTS, PAIRS, OPTIMAL, SAFE)]


@settings(max_examples=300, deadline=None)
@given(which=st.integers(0, len(_TREES) - 1), index=st.integers(0, 10**6), value=_VALUES)
def test_any_replacement_gives_a_scenario_or_a_scenario_error(which, index, value):
    tree = _TREES[which]
    paths = [path for path, _ in _paths(tree)]
    mutated = _replaced(tree, paths[index % len(paths)], value)
    try:
        scenario_from_dict(mutated)
    except ScenarioError as error:
        assert error.field and error.message and '\n' not in str(error)


def test_package_url_resolves_through_the_ament_index():
    """package://team_control/config/X.yaml is the installed copy of config/X.yaml."""
    from team_control.numerics.plan import plan_id

    via_index = load_scenario('package://team_control/config/paper_fig1.yaml')
    direct = load_scenario(CONFIG / 'paper_fig1.yaml')
    assert via_index.source.parts[-4:] == ('share', 'team_control', 'config', 'paper_fig1.yaml')
    assert plan_id(via_index, 'exact') == plan_id(direct, 'exact')
    with pytest.raises(ScenarioError, match="package 'no_such_package' is not in the ament index"):
        load_scenario('package://no_such_package/config/x.yaml')
