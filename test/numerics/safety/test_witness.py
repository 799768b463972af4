"""
bench/_witness.py: the centralised witness of bench/liveness.py (is a case solvable at all?).

* A swap that only a turn solves: two members at ±γ/2 + ε in a ball of radius γ/2 + 2ε
  exchange places (a rigid half turn about the centre keeps them γ apart; straight lines
  would meet): found, and its answer re-checked here independently of the witness's own
  check, by sampling the chords densely (γ, the ball, the speed, arrival).
* A transposition that no flight can make: three members in a disc just large enough for
  an equilateral triangle at γ (its only motions keep the triangle, so the order of the
  members around it is fixed), two of them asked to exchange places: not found. A witness
  that trusted its sampled pair rows, or the half-γ homotopy stage, would claim it.
* A head-on straight-line swap is rejected by the exact check (γ broken between knots).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
import sys

import numpy as np

_SPEC = importlib.util.spec_from_file_location(
    'witness', Path(__file__).resolve().parents[3] / 'bench' / '_witness.py')
assert _SPEC is not None and _SPEC.loader is not None
witness_module = importlib.util.module_from_spec(_SPEC)
sys.modules['witness'] = witness_module
_SPEC.loader.exec_module(witness_module)

GAMMA = 0.1


def sampled_checks(x: np.ndarray, starts: np.ndarray, targets: np.ndarray, radius: float,
                   speed: float, reach: float) -> None:
    """Check a knot path (K + 1, m, n) on dense samples of its chords."""
    s = np.linspace(0.0, 1.0, 201)[:, None, None, None]
    chords = (1.0 - s) * x[None, :-1] + s * x[None, 1:]          # (S, K, m, n)
    points = chords.reshape(-1, x.shape[1], x.shape[2])
    d = np.linalg.norm(points[:, :, None] - points[:, None, :], axis=3)
    d += np.eye(x.shape[1]) * 1e9
    assert d.min() >= GAMMA * (1.0 - 1e-9)
    assert np.linalg.norm(points, axis=2).max() <= radius * (1.0 + 1e-12)
    h = 1.0 / (len(x) - 1)
    assert np.linalg.norm(np.diff(x, axis=0), axis=2).max() / h <= speed * (1.0 + 1e-12)
    assert np.allclose(x[0], starts)
    assert np.linalg.norm(x[-1] - targets, axis=1).max() <= reach


def test_half_turn_swap_found_and_checked() -> None:
    eps = 0.002
    starts = np.array([[GAMMA / 2 + eps, 0.0], [-GAMMA / 2 - eps, 0.0]])
    targets = starts[::-1].copy()
    radius = GAMMA / 2 + 2 * eps
    found = witness_module.witness(starts, targets, radius, np.zeros(2), 3.0, 0.01, GAMMA)
    assert found.found, found
    assert found.closest >= GAMMA
    sampled_checks(found.path, starts, targets, radius, 3.0, 0.01)


def test_transposition_of_a_tight_triangle_not_found() -> None:
    side = GAMMA * 1.01
    radius = side / math.sqrt(3.0) * 1.01
    angles = np.array([90.0, 210.0, 330.0]) * math.pi / 180.0
    starts = side / math.sqrt(3.0) * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    targets = starts[[1, 0, 2]]
    found = witness_module.witness(starts, targets, radius, np.zeros(2), 3.0, 0.02, GAMMA)
    assert not found.found, found


def test_head_on_lines_rejected() -> None:
    starts = np.array([[0.3, 0.0], [-0.3, 0.0]])
    targets = starts[::-1].copy()
    t = np.linspace(0.0, 1.0, witness_module.KNOTS + 1)[:, None, None]
    line = (1.0 - t) * starts + t * targets
    ok, why, closest, _ = witness_module._check(line, starts, targets, np.zeros((26, 2)),
                                                0.6, 3.0, 0.01, GAMMA)
    assert not ok and why.startswith('gamma broken') and closest < 1e-9
