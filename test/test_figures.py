"""Figures of a run (paper Figures 1a/b/c, 4, 5 analogues) on synthetic records."""

from __future__ import annotations


from matplotlib import image
import numpy as np
import pytest

from team_control.figures import (
    draw_figures,
    ellipse_boundary,
    ellipsoid_surface,
    FIGURE_NAMES,
    pairwise_distances,
    spd_sqrt,
    tube_at,
)
from team_control.numerics.trajectory import RunRecord, Trajectory, TubeSamples


def _rotation(n: int, seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((n, n)))
    return q


def synthetic_record(n: int, m: int, steps: int, tube_samples: int = 51) -> RunRecord:
    """
    Members circling the centre of a rotated, stretched ellipsoid moving on a line.

    x_i(t) = q(t) + Q(t)^{1/2} r_i z_i(t) with r_i < 1, so every member stays inside;
    controls are the exact finite differences of the sampled states.
    """
    t0, theta = 0.0, 1.0
    t = np.linspace(t0, theta, steps + 1)
    q0, q1 = np.full(n, 1.0 / 6.0), np.ones(n)
    R = _rotation(n, 7)
    axes0 = np.array([0.5, 0.3, 0.4][:n])
    axes1 = np.array([0.35, 0.25, 0.3][:n])

    def tube(tt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = (tt - t0) / (theta - t0)
        q = q0 + s[:, None] * (q1 - q0)
        ax = (1 - s)[:, None] * axes0 + s[:, None] * axes1
        Q = np.einsum('ij,tj,kj->tik', R, ax ** 2, R)
        return q, Q

    q, Q = tube(t)
    S = np.stack([spd_sqrt(Qk) for Qk in Q])
    rng = np.random.default_rng(n * 10 + m)
    radius = rng.uniform(0.3, 0.8, m)
    phase = rng.uniform(0, 2 * np.pi, m)
    turns = rng.uniform(0.5, 1.5, m)
    ang = phase[None, :] + 2 * np.pi * turns[None, :] * ((t - t0) / (theta - t0))[:, None]
    z = np.stack([np.cos(ang), np.sin(ang)] + ([0.5 * np.sin(2 * ang)] if n == 3 else []),
                 axis=-1)
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = q[:, None, :] + np.einsum('tab,tib->tia', S, radius[None, :, None] * z)
    u = np.diff(x, axis=0) / np.diff(t)[:, None, None]
    ts = np.linspace(t0, theta, tube_samples)
    qs, Qs = tube(ts)
    names = tuple(f'uav{i + 1}' for i in range(m))
    targets = x[-1] + 0.02
    return RunRecord(name=f'synthetic_{n}d_m{m}', trajectory=Trajectory(t, x, u, names),
                     tube=TubeSamples(ts, qs, Qs), targets=targets, min_separation=0.05)


def _check_png(path) -> None:
    assert path.is_file()
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    img = image.imread(path)
    h, w = img.shape[:2]
    assert 400 <= h <= 2000 and 400 <= w <= 2000
    assert float(np.var(img[..., :3])) > 0.0


@pytest.mark.parametrize(('n', 'm'), [(2, 3), (3, 3), (2, 8), (3, 6)])
def test_draw_figures_writes_four_pngs(tmp_path, n, m):
    record = synthetic_record(n, m, steps=200)
    paths = draw_figures(record, tmp_path / 'figures')
    assert [p.name for p in paths] == list(FIGURE_NAMES)
    for p in paths:
        _check_png(p)


def test_many_pairs_and_a_single_member(tmp_path):
    for p in draw_figures(synthetic_record(2, 12, steps=100, tube_samples=2), tmp_path / 'a'):
        _check_png(p)
    for p in draw_figures(synthetic_record(3, 1, steps=50), tmp_path / 'b'):
        _check_png(p)


def test_ellipse_boundary_lies_on_the_ellipse():
    R = _rotation(2, 3)
    Q = R @ np.diag([4.0, 0.01]) @ R.T
    q = np.array([0.3, -1.7])
    p = ellipse_boundary(q, Q, num=257)
    d = p - q
    level = np.einsum('ki,ij,kj->k', d, np.linalg.inv(Q), d)
    assert np.max(np.abs(level - 1.0)) < 1e-12
    np.testing.assert_allclose(p[0], p[-1], atol=1e-15)  # closed outline


def test_ellipsoid_surface_lies_on_the_ellipsoid():
    R = _rotation(3, 4)
    Q = R @ np.diag([2.0, 0.5, 0.05]) @ R.T
    q = np.array([1.0, 2.0, 3.0])
    X, Y, Z = ellipsoid_surface(q, Q)
    d = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1) - q
    level = np.einsum('ki,ij,kj->k', d, np.linalg.inv(Q), d)
    assert np.max(np.abs(level - 1.0)) < 1e-12


def test_spd_sqrt_is_symmetric_square_root():
    R = _rotation(3, 5)
    Q = R @ np.diag([9.0, 1.0, 1e-4]) @ R.T
    S = spd_sqrt(Q)
    np.testing.assert_allclose(S, S.T, atol=1e-15)
    np.testing.assert_allclose(S @ S, Q, atol=1e-13)
    with pytest.raises(ValueError, match='positive definite'):
        spd_sqrt(np.diag([1.0, -1.0]))


def test_tube_at_interpolates_linearly():
    tube = TubeSamples(t=np.array([0.0, 1.0]), q=np.array([[0.0, 0.0], [2.0, 4.0]]),
                       Q=np.array([np.eye(2), 3 * np.eye(2)]))
    q, Q = tube_at(tube, np.array([0.25, -1.0, 2.0]))
    np.testing.assert_allclose(q, [[0.5, 1.0], [0.0, 0.0], [2.0, 4.0]])
    np.testing.assert_allclose(Q[0], 1.5 * np.eye(2))


def test_pairwise_distances():
    x = np.array([[[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]]])
    traj = Trajectory(np.array([0.0]), x, np.zeros((0, 3, 2)), ('a', 'b', 'c'))
    pairs, d = pairwise_distances(traj)
    assert pairs == [(0, 1), (0, 2), (1, 2)]
    np.testing.assert_allclose(d, [[5.0, 1.0, np.hypot(3.0, 3.0)]])


def test_no_pyplot_state_is_left_behind(tmp_path):
    import sys

    draw_figures(synthetic_record(2, 2, steps=20), tmp_path)
    pyplot = sys.modules.get('matplotlib.pyplot')
    assert pyplot is None or pyplot.get_fignums() == []


def test_rejects_other_dimensions(tmp_path):
    rec = synthetic_record(2, 2, steps=5)
    traj = rec.trajectory
    bad = Trajectory(traj.t, np.zeros((6, 2, 1)), np.zeros((5, 2, 1)), traj.names)
    with pytest.raises(ValueError, match='dimension'):
        draw_figures(RunRecord(rec.name, bad, rec.tube, rec.targets, 0.05), tmp_path)
