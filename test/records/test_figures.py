"""Figures of a run (paper Figures 1a/b/c, 4, 5 analogues) on synthetic records."""

from __future__ import annotations

from dataclasses import replace
import json
import re

from matplotlib import image
from matplotlib.collections import PolyCollection
from matplotlib.patches import Circle
import numpy as np
import pytest

from team_control.numerics.core.trajectory import RunRecord, Trajectory, TubeSamples
from team_control.numerics.evaluation.metrics import closest_approach
from team_control.records.figures import (_fig1a_2d, _fig1a_3d, _fig4, active_intervals,
                                          draw_figures, ellipse_boundary, ellipsoid_surface,
                                          FIGURE_NAMES, GID_CLOSEST, GID_FILTER_SPAN,
                                          GID_FILTER_STRIP, GID_GAMMA, GID_MINIMUM, GID_PAIR,
                                          GID_SEPARATION_CIRCLE, GID_SNAPSHOT_MARKER,
                                          pair_distance_curves, pairwise_distances, positions_at,
                                          SEPARATION_SNAPSHOTS, spd_sqrt, tube_at)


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


# ------------------------------------------------------------- separation and filter


def _with_states(record: RunRecord, x: np.ndarray) -> RunRecord:
    """``record`` with states ``x`` and the controls that fly them exactly."""
    t = record.trajectory.t
    u = np.diff(x, axis=0) / np.diff(t)[:, None, None]
    return replace(record, trajectory=Trajectory(t, x, u, record.trajectory.names))


def _hidden_pair_record(steps: int = 120) -> RunRecord:
    """uav2 exactly midway between uav1 and uav3: |x1 − x2| ≡ |x2 − x3| (curves coincide)."""
    rec = synthetic_record(2, 3, steps=steps)
    x = np.array(rec.trajectory.x)
    x[:, 2] = 2.0 * x[:, 1] - x[:, 0]
    return _with_states(rec, x)


def _pair_minimum(traj: Trajectory, i: int, j: int) -> float:
    """Return one pair's exact minimum distance (metrics.closest_approach on the two)."""
    two = Trajectory(traj.t, traj.x[:, [i, j]], traj.u[:, [i, j]], (traj.names[i], traj.names[j]))
    return closest_approach(two)[0]


def _number_after(prefix: str, text: str) -> float:
    match = re.search(re.escape(prefix) + r'\s*([-+0-9.eE]+)', text)
    assert match, (prefix, text)
    return float(match.group(1))


def _legend_texts(fig) -> list[str]:
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def test_fig4_every_pair_has_its_own_visible_line():
    rec = _hidden_pair_record()
    traj = rec.trajectory
    _, d = pairwise_distances(traj)
    np.testing.assert_allclose(d[:, 0], d[:, 2], rtol=1e-12)  # uav1–uav2 ≡ uav2–uav3
    fig = _fig4(rec)
    ax, ax_log = fig.axes
    assert ax_log.get_yscale() == 'log'
    names = ['uav1–uav2', 'uav1–uav3', 'uav2–uav3']
    for a in (ax, ax_log):
        lines = [ln for ln in a.get_lines() if ln.get_gid() == GID_PAIR]
        assert len(lines) == 3
        styles = {(tuple(ln.get_color()), ln.get_linestyle()) for ln in lines}
        assert len({c for c, _ in styles}) == 3 and len({s for _, s in styles}) == 3
        # thinner lines are drawn above wider ones
        widths = [ln.get_linewidth() for ln in sorted(lines, key=lambda ln: ln.get_zorder())]
        assert widths == sorted(widths, reverse=True) and len(set(widths)) == 3
        for ln, (i, j) in zip(lines, [(0, 1), (0, 2), (1, 2)]):
            # true data: the curve holds the grid distances unchanged (no offset)
            tt, dd = ln.get_data()
            on_grid = np.isin(tt, traj.t)
            np.testing.assert_array_equal(tt[on_grid], traj.t)
            np.testing.assert_allclose(dd[on_grid], np.linalg.norm(
                traj.x[:, i] - traj.x[:, j], axis=-1), rtol=0, atol=1e-15)
    labels = [ln.get_label() for ln in ax.get_lines() if ln.get_gid() == GID_PAIR]
    for label, name, (i, j) in zip(labels, names, [(0, 1), (0, 2), (1, 2)]):
        assert label.startswith(name)
        assert _number_after('min', label) == pytest.approx(_pair_minimum(traj, i, j),
                                                            rel=1e-3)
    legend = _legend_texts(fig)
    assert sum(text.startswith(names[1]) for text in legend) == 1
    assert any(text.startswith('γ = 0.05') for text in legend)
    assert any(abs(ln.get_ydata()[0] - 0.05) < 1e-15 for ln in ax.get_lines()
               if ln.get_gid() == GID_GAMMA and len(ln.get_ydata()) == 2)  # the γ line


def test_pair_distance_curves_hold_the_exact_minimum_inside_a_step():
    t = np.linspace(0.0, 1.0, 4)  # 0, 1/3, 2/3, 1: the crossing at t = 1/2 is mid-step
    x = np.stack([np.stack([t, np.full_like(t, 0.01)], axis=1),
                  np.stack([1.0 - t, np.zeros_like(t)], axis=1)], axis=1)
    traj = Trajectory(t, x, np.diff(x, axis=0) / np.diff(t)[:, None, None], ('a', 'b'))
    pairs, curves = pair_distance_curves(traj)
    assert pairs == [(0, 1)]
    tt, dd = curves[0]
    assert np.all(np.diff(tt) >= 0)
    k = int(np.argmin(dd))
    assert tt[k] == pytest.approx(0.5) and dd[k] == pytest.approx(0.01, abs=1e-15)
    assert dd[k] == pytest.approx(closest_approach(traj)[0], abs=1e-15)
    assert pairwise_distances(traj)[1].min() > 0.3  # sampled on the grid it is missed


def _filter_record():
    rec = synthetic_record(2, 3, steps=40)
    flags = np.zeros((40, 3), dtype=bool)
    flags[3:8, 0] = True
    flags[6:11, 1] = True      # overlaps member 0: one merged interval [t3, t11]
    flags[20, 2] = True
    flags[30:, 2] = True       # runs to the end: [t30, t40]
    return replace(rec, filter_active=flags)


def _span_extents(ax, gid=GID_FILTER_SPAN):
    spans = [p for p in ax.patches if p.get_gid() == gid]
    return sorted((p.get_x(), p.get_x() + p.get_width()) for p in spans)


def test_active_intervals_merge_contiguous_steps():
    t = np.arange(7.0)
    assert active_intervals(t, [True, True, False, True, False, True]) == [
        (0.0, 2.0), (3.0, 4.0), (5.0, 6.0)]
    assert active_intervals(t, np.zeros(6, bool)) == []


def test_fig4_shades_where_the_safety_filter_acted():
    rec = _filter_record()
    t = rec.trajectory.t
    fig = _fig4(rec)
    ax, ax_log, ax_filter = fig.axes
    expected = [(t[3], t[11]), (t[20], t[21]), (t[30], t[40])]
    for a in (ax, ax_log, ax_filter):
        np.testing.assert_allclose(_span_extents(a), expected, rtol=0, atol=1e-15)
    legend = _legend_texts(fig)
    assert legend.count('safety filter active (21 member-steps)') == 1
    # per member strip: exactly that member's active steps
    strips = [c for c in ax_filter.collections if c.get_gid() == GID_FILTER_STRIP]
    assert all(isinstance(c, PolyCollection) for c in strips)
    got = {}
    for c in strips:
        for path in c.get_paths():
            v = path.vertices
            row = int(round(v[:, 1].mean()))
            got.setdefault(row, []).append((v[:, 0].min(), v[:, 0].max()))
    want = {0: [(t[3], t[8])], 1: [(t[6], t[11])], 2: [(t[20], t[21]), (t[30], t[40])]}
    assert sorted(got) == sorted(want)
    for row, spans in want.items():
        np.testing.assert_allclose(sorted(got[row]), spans, rtol=0, atol=1e-15)


def test_fig4_filter_that_never_acted_and_bad_shape():
    rec = _filter_record()
    fig = _fig4(replace(rec, filter_active=np.zeros((40, 3), dtype=bool)))
    assert all(_span_extents(a) == [] for a in fig.axes)
    assert 'safety filter active (0 member-steps)' in _legend_texts(fig)
    with pytest.raises(ValueError, match='filter_active'):
        _fig4(replace(rec, filter_active=np.zeros((41, 3), dtype=bool)))


def test_fig4_without_filter_record_has_no_shading():
    rec = _filter_record()
    fig = _fig4(replace(rec, filter_active=None))
    assert len(fig.axes) == 2
    for a in fig.axes:
        assert [p for p in a.patches if p.get_gid() in (GID_FILTER_SPAN, GID_FILTER_STRIP)] == []
        assert [c for c in a.collections if c.get_gid() == GID_FILTER_STRIP] == []
    assert not any('safety filter' in text for text in _legend_texts(fig))


def test_draw_figures_with_filter_record(tmp_path):
    flags = _filter_record().filter_active
    for n in (2, 3):
        rec = replace(synthetic_record(n, 3, steps=40), filter_active=flags)
        for p in draw_figures(rec, tmp_path / f'n{n}'):
            _check_png(p)


def _positions(traj: Trajectory, tk: float) -> np.ndarray:
    """x_i(tk) by linear interpolation of the states (independent of the module)."""
    return np.array([[np.interp(tk, traj.t, traj.x[:, i, a]) for a in range(traj.n)]
                     for i in range(traj.m)])


def test_fig1a_2d_draws_gamma_half_circles_and_the_closest_approach():
    rec = _hidden_pair_record(steps=90)
    traj = rec.trajectory
    gamma = rec.min_separation
    d_min, (ci, cj), t_min = closest_approach(traj)
    times = np.linspace(traj.t[0], traj.t[-1], SEPARATION_SNAPSHOTS)
    assert np.min(np.abs(times - t_min)) > 1e-6  # so the closest time is an extra snapshot
    times = np.sort(np.append(times, t_min))
    assert 6 <= SEPARATION_SNAPSHOTS <= 8

    fig = _fig1a_2d(rec)
    ax3, plan = fig.axes
    circles = [ln for ln in ax3.lines if ln.get_gid() == GID_SEPARATION_CIRCLE]
    assert len(circles) == traj.m * len(times)
    by_time: dict[int, list[np.ndarray]] = {}
    for ln in circles:
        cx, cy, cz = (np.asarray(v, dtype=float) for v in ln.get_data_3d())
        k = int(np.argmin(np.abs(times - cz[0])))
        np.testing.assert_allclose(cz, times[k], rtol=0, atol=1e-12)
        centre = np.array([0.5 * (cx.max() + cx.min()), 0.5 * (cy.max() + cy.min())])
        np.testing.assert_allclose(np.hypot(cx - centre[0], cy - centre[1]), gamma / 2,
                                   rtol=1e-9)
        by_time.setdefault(k, []).append(centre)
    assert sorted(by_time) == list(range(len(times)))
    for k, centres in by_time.items():
        want = _positions(traj, times[k])
        np.testing.assert_allclose(sorted(map(tuple, centres)), sorted(map(tuple, want)),
                                   atol=1e-9)

    # the closest pair: a segment of the right length at t_min, annotated with d_min
    seg = [ln for ln in ax3.lines if ln.get_gid() == GID_CLOSEST]
    assert len(seg) == 1
    sx, sy, sz = (np.asarray(v, dtype=float) for v in seg[0].get_data_3d())
    assert np.hypot(sx[1] - sx[0], sy[1] - sy[0]) == pytest.approx(d_min, rel=1e-9)
    np.testing.assert_allclose(sz, t_min)
    texts = [tx.get_text() for tx in ax3.texts if tx.get_gid() == GID_CLOSEST]
    assert len(texts) == 1
    assert _number_after('closest approach', texts[0]) == pytest.approx(d_min, rel=1e-3)
    assert f'{traj.names[ci]}–{traj.names[cj]}' in texts[0]

    # the plan view at the closest approach: true circles of radius γ/2 around each member
    discs = [p for p in plan.patches if p.get_gid() == GID_SEPARATION_CIRCLE]
    assert len(discs) == traj.m and all(isinstance(p, Circle) for p in discs)
    assert all(p.get_radius() == gamma / 2 for p in discs)
    np.testing.assert_allclose([p.center for p in discs], _positions(traj, t_min), atol=1e-9)
    note = [tx.get_text() for tx in plan.texts if tx.get_gid() == GID_CLOSEST]
    assert len(note) == 1 and float(note[0].split()[0]) == pytest.approx(d_min, rel=1e-3)


def test_fig1a_3d_marks_snapshots_and_the_closest_approach():
    rec = synthetic_record(3, 4, steps=80)
    traj = rec.trajectory
    d_min, (ci, cj), t_min = closest_approach(traj)
    times = np.linspace(traj.t[0], traj.t[-1], SEPARATION_SNAPSHOTS)
    if np.min(np.abs(times - t_min)) > 1e-12:
        times = np.sort(np.append(times, t_min))
    fig = _fig1a_3d(rec)
    ax = fig.axes[0]
    markers = [ln for ln in ax.lines if ln.get_gid() == GID_SNAPSHOT_MARKER]
    assert len(markers) == traj.m
    for i, ln in enumerate(markers):
        xs, ys, zs = ln.get_data_3d()
        want = np.array([_positions(traj, tk)[i] for tk in times])
        np.testing.assert_allclose(np.stack([xs, ys, zs], axis=1), want, atol=1e-9)
    seg = [ln for ln in ax.lines if ln.get_gid() == GID_CLOSEST]
    assert len(seg) == 1
    pts = np.stack([np.asarray(v, dtype=float) for v in seg[0].get_data_3d()], axis=1)
    assert np.linalg.norm(pts[1] - pts[0]) == pytest.approx(d_min, rel=1e-9)
    texts = [tx.get_text() for tx in ax.texts if tx.get_gid() == GID_CLOSEST]
    assert len(texts) == 1
    assert _number_after('closest approach', texts[0]) == pytest.approx(d_min, rel=1e-3)
    assert f'{traj.names[ci]}–{traj.names[cj]}' in texts[0]


def test_single_member_has_no_closest_approach():
    rec = synthetic_record(2, 1, steps=20)
    fig = _fig1a_2d(rec)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert len([ln for ln in ax.lines if ln.get_gid() == GID_SEPARATION_CIRCLE]) == \
        SEPARATION_SNAPSHOTS
    assert [tx for tx in ax.texts if tx.get_gid() == GID_CLOSEST] == []
    assert [ln for ln in _fig4(rec).axes[0].get_lines() if ln.get_gid() == GID_PAIR] == []


# -- Figure 4: the true closest distance against γ -------------------------------------------


def _capture_fig4(monkeypatch) -> list:
    """Make draw_figures keep the Figure 4 it draws (returned list, filled on each call)."""
    from team_control.records import figures

    drawn: list = []
    build = figures._fig4

    def keep(record):
        fig = build(record)
        drawn.append((record, fig))
        return fig
    monkeypatch.setattr(figures, '_fig4', keep)
    return drawn


def _marker(fig, gid=GID_MINIMUM) -> tuple[float, float]:
    """Return (t, d) of the closest-approach marker of Figure 4's first panel."""
    (line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == gid]
    tt, dd = line.get_data()
    return float(tt[0]), float(dd[0])


def _plotted_minimum(fig) -> float:
    """Return the least distance of every pair's curve in Figure 4's first panel."""
    return min(float(np.min(ln.get_ydata())) for ln in fig.axes[0].get_lines()
               if ln.get_gid() == GID_PAIR)


def _vehicle_scenario(tmp_path):
    """paper_fig1 with 200 steps and a lagging, late vehicle (docs/safety.md §6)."""
    from pathlib import Path

    import yaml

    config = Path(__file__).resolve().parents[2] / 'config'
    data = yaml.safe_load((config / 'paper_fig1.yaml').read_text())
    data['horizon']['steps'] = 200
    data['vehicle'] = {'velocity_time_constant': 0.25, 'command_latency': 0.03,
                       'pose_latency': 0.01}
    path = tmp_path / 'fig1_lag.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_fig4_of_a_vehicle_flight_is_the_true_closest_distance(tmp_path, monkeypatch):
    """
    ``simulate`` with a ``vehicle`` block: Figure 4 is drawn on the TRUE continuous paths.

    Its marked minimum is metrics.json's ``min_pairwise_distance`` and ``_time`` (the exact
    closest approach, ``closest_approach_exact``), no curve goes below it, and the curves
    are the distances of the vehicles' true states (VehicleRun.state) at times between the
    control steps, DENSE_PER_STEP per step — not the straight segments of the computed
    commands, whose minimum differs.
    """
    from team_control.cli import main
    from team_control.numerics.closed_loop import simulate_plan
    from team_control.numerics.plan import make_plan
    from team_control.records.figures import DENSE_PER_STEP
    from team_control.scenario_loader import load_scenario

    drawn = _capture_fig4(monkeypatch)
    scenario = _vehicle_scenario(tmp_path)
    assert main(['simulate', str(scenario), '-o', str(tmp_path / 'run')]) == 0
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    (record, fig), = drawn
    t_min, d_min = _marker(fig)
    print(f'vehicle flight: plotted minimum {d_min!r} at t = {t_min!r}; metrics '
          f"{metrics['min_pairwise_distance']!r} at {metrics['min_pairwise_time']!r}")
    assert d_min == metrics['min_pairwise_distance'] and t_min == metrics['min_pairwise_time']
    assert metrics['min_pairwise_distance'] >= metrics['min_separation']
    assert _plotted_minimum(fig) == d_min
    names = record.trajectory.names
    assert metrics['min_pairwise_pair'] == [names[i] for i in record.closest[1:3]]
    assert 'TRUE continuous paths' in fig._suptitle.get_text()
    assert _marker(fig, GID_GAMMA)[1] == metrics['min_separation']
    # the curves: true states between the control steps (an independent evaluation)
    run = simulate_plan(make_plan(load_scenario(scenario)))
    line = [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == GID_PAIR][0]
    tt, dd = line.get_data()
    steps = record.trajectory.steps
    assert len(tt) >= DENSE_PER_STEP * steps
    for k in np.linspace(0, len(tt) - 1, 25).astype(int):
        a, b = run.vehicles.state(0, float(tt[k]))[0], run.vehicles.state(1, float(tt[k]))[0]
        assert abs(dd[k] - float(np.linalg.norm(a - b))) <= 1e-12
    # the straight segments x_k + s u_k of the computed commands (the figure before): not the
    # flight, which lags behind its commands
    inside = tt <= record.trajectory.t[-1]
    seg = positions_at(record.trajectory, tt[inside])
    straight = np.linalg.norm(seg[:, 0] - seg[:, 1], axis=-1)
    assert float(np.max(np.abs(straight - dd[inside]))) > 1e-3
    # ``plot DIR`` later: trajectory.csv holds the true positions at the control steps only;
    # Figure 4 is then drawn on the chords between them, and says so
    from team_control.records.run_dir import read_record

    replot = _fig4(read_record(tmp_path / 'run'))
    assert 'control steps only' in replot._suptitle.get_text().replace('\n', ' ')
    x = record.trajectory.x
    chords = Trajectory(record.trajectory.t, x, np.diff(x, axis=0) / np.diff(
        record.trajectory.t)[:, None, None], names)
    exact = min(float(np.min(d)) for _, d in pair_distance_curves(chords)[1])
    assert abs(_marker(replot)[1] - exact) <= 1e-12 and _marker(replot)[1] >= d_min - 1e-3


def test_fig4_of_a_kinematic_run_is_the_exact_minimum_of_metrics(tmp_path, monkeypatch):
    """``simulate`` without a vehicle block: the exact minimum on the straight paths x' = u."""
    from support.scenario_files import knot_off_grid, write_scenario
    from team_control.cli import main

    drawn = _capture_fig4(monkeypatch)
    scenario = write_scenario(tmp_path, knot_off_grid())
    assert main(['simulate', str(scenario), '-o', str(tmp_path / 'run')]) == 0
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    (record, fig), = drawn
    assert record.path is None
    t_min, d_min = _marker(fig)
    assert d_min == metrics['min_pairwise_distance'] == _plotted_minimum(fig)
    assert t_min == metrics['min_pairwise_time']
    assert "straight paths x' = u" in fig._suptitle.get_text()


@pytest.mark.parametrize('dynamics', [False, True], ids=['kinematic', 'dynamics'])
def test_fig4_of_a_bag_says_it_is_the_recorded_poses(tmp_path, dynamics):
    """
    ``plot BAG``: Figure 4 of what the bag holds, and the title says so.

    A synthetic bag (test_bag_dynamics.write_bag) of a realtime flight: without dynamics
    the straight chords between the recorded poses, with the Case 3 model its paths from
    each recorded pose; the marked minimum is the bag's metrics ``min_pairwise_distance``.
    """
    from support.synthetic_bags import held_flight, scenario_text, write_bag
    from team_control.records.bag import flight_metrics, read_flight
    from team_control.records.run_dir import read_record

    text = scenario_text(wind=False, dynamics=dynamics)
    x, _, commands = held_flight(text)
    write_bag(tmp_path / 'bag', text, 'lockstep' if dynamics else 'realtime', x, commands)
    metrics = flight_metrics(read_flight(tmp_path / 'bag'))
    record = read_record(tmp_path / 'bag')
    fig = _fig4(record)
    title = fig._suptitle.get_text().replace('\n', ' ')
    assert 'recorded poses of the bag' in title
    assert ("model's paths" in title) == dynamics
    t_min, d_min = _marker(fig)
    assert d_min == metrics['min_pairwise_distance'] and t_min == metrics['min_pairwise_time']
    assert _plotted_minimum(fig) >= d_min
