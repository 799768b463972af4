"""
The figures of a run or flight: analogues of Dang et al. 2022, Figures 1a/b/c, 4 and 5.

:func:`draw_figures` writes four PNGs into a directory:

``fig1a_states.png``
    Figure 1a (n = 2): the members' paths x_i(t) in 3-D axes with time vertical, inside
    the tube drawn as ellipse outlines E(q(t), Q(t)); the targets m_i at t = θ.
    For n = 3 a Figure 5-like view: paths in (x, y, z) and the ellipsoid at
    t = t0 + (0, 0.40, 0.85, 1.00)·(θ − t0).
``fig1b_controls.png``
    Figure 1b: the piecewise-constant controls u_i(t) (n = 2: 3-D, time vertical;
    n = 3: u_x, u_y, u_z against t).
``fig1c_control_norms.png``
    Figure 1c: |u_i(t)| against t.
``fig4_distances.png``
    Figure 4: pairwise distances |x_i(t) − x_j(t)| against t with the minimum
    separation γ.

Everything is in plan units. Only the object-oriented matplotlib API is used
(``matplotlib.figure.Figure`` rendered by Agg), so no pyplot state is created or leaked.
"""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d import Axes3D  # also registers the '3d' projection
import numpy as np

from team_control.numerics.trajectory import RunRecord, Trajectory, TubeSamples

DPI = 120
"""Resolution of every PNG."""
TUBE_OUTLINES = 16
"""Number of evenly spaced tube outlines in the n = 2 state figure."""
SNAPSHOT_FRACTIONS = (0.0, 0.40, 0.85, 1.0)
"""Horizon fractions of the ellipsoid snapshots for n = 3 (paper Figure 5)."""
MAX_COLOURED_PAIRS = 10
"""Above this many pairs only the closest ones get a colour and a label (Figure 4)."""
HIGHLIGHTED_PAIRS = 3
"""How many closest pairs are highlighted when there are too many pairs."""

FIGURE_NAMES = ('fig1a_states.png', 'fig1b_controls.png', 'fig1c_control_norms.png',
                'fig4_distances.png')
"""File names written by :func:`draw_figures`, in the order it returns them."""

_AXES = ('x', 'y', 'z')
_UNIT = 'plan units'


# --------------------------------------------------------------------------- geometry

def spd_sqrt(Q: np.ndarray) -> np.ndarray:
    """Symmetric square root S = Q^{1/2} (S = Sᵀ, S S = Q) of an SPD matrix, via eigh."""
    Q = np.asarray(Q, dtype=float)
    w, v = np.linalg.eigh(0.5 * (Q + Q.T))
    if w[0] <= 0.0:
        raise ValueError(f'shape matrix is not positive definite (eigenvalues {w})')
    return (v * np.sqrt(w)) @ v.T


def ellipse_boundary(q: np.ndarray, Q: np.ndarray, num: int = 96) -> np.ndarray:
    """
    ``num`` points q + Q^{1/2}[cos φ, sin φ] on the boundary of E(q, Q), shape (num, 2).

    φ runs over [0, 2π] with both ends included, so the outline closes.
    """
    phi = np.linspace(0.0, 2.0 * np.pi, num)
    z = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return np.asarray(q, dtype=float) + z @ spd_sqrt(Q).T


def ellipsoid_surface(q: np.ndarray, Q: np.ndarray, n_lon: int = 24,
                      n_lat: int = 13) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid X, Y, Z (each (n_lat, n_lon)) on the boundary of the 3-D ellipsoid E(q, Q)."""
    lon = np.linspace(0.0, 2.0 * np.pi, n_lon)
    lat = np.linspace(0.0, np.pi, n_lat)
    z = np.stack([np.outer(np.sin(lat), np.cos(lon)), np.outer(np.sin(lat), np.sin(lon)),
                  np.outer(np.cos(lat), np.ones_like(lon))], axis=-1)
    p = np.asarray(q, dtype=float) + z @ spd_sqrt(Q).T
    return p[..., 0], p[..., 1], p[..., 2]


def tube_at(tube: TubeSamples, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return q and Q at ``times`` (shapes (T, n), (T, n, n)), linear between the tube's samples.

    Times outside the samples take the end values. A convex combination of SPD
    matrices is SPD, so the interpolated shapes stay valid.
    """
    times = np.atleast_1d(np.asarray(times, dtype=float))
    ts = np.asarray(tube.t, dtype=float)
    q = np.asarray(tube.q, dtype=float)
    Q = np.asarray(tube.Q, dtype=float)
    n = q.shape[1]
    qi = np.stack([np.interp(times, ts, q[:, a]) for a in range(n)], axis=1)
    flat = Q.reshape(len(ts), n * n)
    Qi = np.stack([np.interp(times, ts, flat[:, e]) for e in range(n * n)], axis=1)
    Qi = Qi.reshape(len(times), n, n)
    return qi, 0.5 * (Qi + np.swapaxes(Qi, 1, 2))


def pairwise_distances(trajectory: Trajectory) -> tuple[list[tuple[int, int]], np.ndarray]:
    """All pairs i < j and |x_i(t_k) − x_j(t_k)|, shape (steps + 1, number of pairs)."""
    m = trajectory.m
    pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
    x = np.asarray(trajectory.x, dtype=float)
    if not pairs:
        return pairs, np.zeros((len(trajectory.t), 0))
    i, j = np.array(pairs).T
    return pairs, np.linalg.norm(x[:, i] - x[:, j], axis=-1)


def member_colours(m: int) -> list[tuple[float, float, float, float]]:
    """One distinct colour per member (tab10, tab20 for up to 20, then a smooth map)."""
    if m <= 10:
        cmap = colormaps['tab10']
        return [cmap(i) for i in range(m)]
    if m <= 20:
        cmap = colormaps['tab20']
        return [cmap(i) for i in range(m)]
    cmap = colormaps['turbo']
    return [cmap(v) for v in np.linspace(0.05, 0.95, m)]


def _steps(t: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-constant curve: ``values[k]`` held on [t_k, t_k+1) (for plot, not stairs)."""
    tt = np.repeat(t, 2)[1:-1]
    vv = np.repeat(values, 2, axis=0)
    return tt, vv


# --------------------------------------------------------------------------- figures

def _new_figure(width: float, height: float) -> Figure:
    """Create a pyplot-free figure with constrained layout (legends outside do not clip)."""
    return Figure(figsize=(width, height), dpi=DPI, layout='constrained')


def _legend_outside(fig: Figure, handles_from: Axes, ncol: int = 1,
                    extra: tuple[Line2D, ...] = ()) -> None:
    """
    Add a legend to ``fig``.

    The legend of ``handles_from`` (plus ``extra`` handles) right of the axes, off the data.
    """
    handles, labels = handles_from.get_legend_handles_labels()
    handles = list(handles) + list(extra)
    labels = list(labels) + [h.get_label() for h in extra]
    fig.legend(handles, labels, loc='outside right center', fontsize=9, ncol=ncol,
               frameon=False)


def _marker_proxies(target_label: str) -> tuple[Line2D, Line2D]:
    """Neutral legend entries for the start and target markers (drawn in member colours)."""
    start = Line2D([], [], ls='', marker='o', ms=6, mfc='white', mec='k', label='start x_i(t0)')
    target = Line2D([], [], ls='', marker='*', ms=12, mfc='white', mec='k', label=target_label)
    return start, target


def _tidy_3d(ax: Axes3D) -> None:
    """Fewer ticks on the 3-D axes so that tick labels do not run into each other."""
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(nbins=5))
    ax.tick_params(labelsize=9, pad=1)


def _legend_columns(count: int) -> int:
    """One legend column unless there are too many entries for the figure height."""
    return 1 if count <= 24 else 2


def _square_limits(points: np.ndarray, pad: float = 0.05) -> list[tuple[float, float]]:
    """Per-axis limits with a common span (equal scale on every axis of ``points``)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = float(np.max(hi - lo)) * (1.0 + 2.0 * pad) or 1.0
    mid = 0.5 * (lo + hi)
    return [(float(c - span / 2), float(c + span / 2)) for c in mid]


def _fig1a_2d(record: RunRecord) -> Figure:
    traj = record.trajectory
    t, x = np.asarray(traj.t), np.asarray(traj.x)
    t0, theta = float(t[0]), float(t[-1])
    colours = member_colours(traj.m)
    fig = _new_figure(9.0, 7.0)
    ax = fig.add_subplot(projection='3d')

    # The tube: thin grey outlines at evenly spaced times, generators joining them,
    # the outlines at t0 and θ emphasised, and the centre path q(t).
    times = np.linspace(t0, theta, TUBE_OUTLINES)
    qs, Qs = tube_at(record.tube, times)
    rings = np.stack([ellipse_boundary(qk, Qk) for qk, Qk in zip(qs, Qs)])  # (T, num, 2)
    for k in range(1, len(times) - 1):
        ax.plot(rings[k, :, 0], rings[k, :, 1], times[k], color='0.55', lw=0.6, alpha=0.8)
    gen = np.linspace(0, rings.shape[1] - 1, 9)[:-1].astype(int)
    for g in gen:
        ax.plot(rings[:, g, 0], rings[:, g, 1], times, color='0.7', lw=0.5, alpha=0.8)
    for k, label in ((0, f'tube E(q, Q) at t0 = {t0:g}'), (-1, f'tube at θ = {theta:g}')):
        ax.plot(rings[k, :, 0], rings[k, :, 1], times[k], color='0.15',
                lw=1.6, ls='-' if k == 0 else '--', label=label)
    qc, _ = tube_at(record.tube, t)
    ax.plot(qc[:, 0], qc[:, 1], t, color='0.4', lw=1.0, ls=':', label='tube centre q(t)')

    for i, name in enumerate(traj.names):
        ax.plot(x[:, i, 0], x[:, i, 1], t, color=colours[i], lw=2.0, label=name)
    ax.scatter(x[0, :, 0], x[0, :, 1], np.full(traj.m, t0), c=colours, s=30,
               marker='o', edgecolors='k', linewidths=0.5, depthshade=False)
    targets = np.asarray(record.targets, dtype=float)
    ax.scatter(targets[:, 0], targets[:, 1], np.full(traj.m, theta), c=colours, s=140,
               marker='*', edgecolors='k', linewidths=0.6, depthshade=False)

    pts = np.concatenate([x[:, :, :2].reshape(-1, 2), rings.reshape(-1, 2), targets[:, :2]])
    (xl, yl) = _square_limits(pts)
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    ax.set_zlim(t0, theta)
    ax.set_box_aspect((1.0, 1.0, 1.25), zoom=1.0)
    ax.set_xlabel(f'x ({_UNIT})')
    ax.set_ylabel(f'y ({_UNIT})')
    ax.set_zlabel(f't ({_UNIT})')
    _tidy_3d(ax)
    ax.view_init(elev=18, azim=-55)
    ax.set_title(f'Figure 1a analogue — member states x_i(t) in the tube\n{record.name}',
                 fontsize=12)
    _legend_outside(fig, ax, ncol=_legend_columns(traj.m + 5),
                    extra=_marker_proxies('target m_i at t = θ'))
    return fig


def _fig1a_3d(record: RunRecord) -> Figure:
    traj = record.trajectory
    t, x = np.asarray(traj.t), np.asarray(traj.x)
    t0, theta = float(t[0]), float(t[-1])
    colours = member_colours(traj.m)
    fig = _new_figure(9.0, 7.0)
    ax = fig.add_subplot(projection='3d')

    snap_t = t0 + np.asarray(SNAPSHOT_FRACTIONS) * (theta - t0)
    qs, Qs = tube_at(record.tube, snap_t)
    shades = colormaps['cividis'](np.linspace(0.0, 0.8, len(snap_t)))
    surf_pts = []
    snaps: list[Line2D] = []
    for k, (tk, qk, Qk) in enumerate(zip(snap_t, qs, Qs)):
        X, Y, Z = ellipsoid_surface(qk, Qk)
        surf_pts.append(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1))
        ax.plot_wireframe(X, Y, Z, color=shades[k], lw=0.5, alpha=0.45)
        snaps.append(Line2D([], [], color=shades[k], lw=1.5, label=f'ellipsoid at t = {tk:.2f}'))
    qc, _ = tube_at(record.tube, t)
    ax.plot(qc[:, 0], qc[:, 1], qc[:, 2], color='0.4', lw=1.0, ls=':', label='tube centre q(t)')

    for i, name in enumerate(traj.names):
        ax.plot(x[:, i, 0], x[:, i, 1], x[:, i, 2], color=colours[i], lw=2.0, label=name)
    ax.scatter(x[0, :, 0], x[0, :, 1], x[0, :, 2], c=colours, s=30, marker='o',
               edgecolors='k', linewidths=0.5, depthshade=False)
    targets = np.asarray(record.targets, dtype=float)
    ax.scatter(targets[:, 0], targets[:, 1], targets[:, 2], c=colours, s=140, marker='*',
               edgecolors='k', linewidths=0.6, depthshade=False)

    pts = np.concatenate([x.reshape(-1, 3), targets, *surf_pts])
    xl, yl, zl = _square_limits(pts)
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    ax.set_zlim(*zl)
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=1.0)
    ax.set_xlabel(f'x ({_UNIT})')
    ax.set_ylabel(f'y ({_UNIT})')
    ax.set_zlabel(f'z ({_UNIT})')
    _tidy_3d(ax)
    ax.view_init(elev=22, azim=-55)
    ax.set_title('Figure 1a / Figure 5 analogue — member paths in the ellipsoid\n'
                 f'{record.name}', fontsize=12)
    _legend_outside(fig, ax, ncol=_legend_columns(traj.m + len(snap_t) + 3),
                    extra=(*snaps, *_marker_proxies('target m_i')))
    return fig


def _fig1b_2d(record: RunRecord) -> Figure:
    traj = record.trajectory
    t, u = np.asarray(traj.t), np.asarray(traj.u)
    colours = member_colours(traj.m)
    fig = _new_figure(9.0, 7.0)
    ax = fig.add_subplot(projection='3d')
    for i, name in enumerate(traj.names):
        tt, uu = _steps(t, u[:, i])
        ax.plot(uu[:, 0], uu[:, 1], tt, color=colours[i], lw=1.6, label=name)
        if len(u):
            ax.scatter([u[0, i, 0]], [u[0, i, 1]], [t[0]], color=colours[i], s=25,
                       edgecolors='k', linewidths=0.5, depthshade=False)
    ax.set_zlim(float(t[0]), float(t[-1]))
    ax.set_box_aspect((1.0, 1.0, 1.25), zoom=0.92)
    ax.set_xlabel(f'u_x ({_UNIT} / time)')
    ax.set_ylabel(f'u_y ({_UNIT} / time)')
    ax.set_zlabel(f't ({_UNIT})')
    _tidy_3d(ax)
    ax.view_init(elev=18, azim=-55)
    ax.set_title('Figure 1b analogue — controls u_i(t), piecewise constant\n'
                 f'{record.name}', fontsize=12)
    _legend_outside(fig, ax, ncol=_legend_columns(traj.m))
    return fig


def _fig1b_3d(record: RunRecord) -> Figure:
    traj = record.trajectory
    t, u = np.asarray(traj.t), np.asarray(traj.u)
    colours = member_colours(traj.m)
    fig = _new_figure(9.0, 7.5)
    axes = fig.subplots(3, 1, sharex=True)
    for a, ax in enumerate(axes):
        for i, name in enumerate(traj.names):
            ax.stairs(u[:, i, a], t, color=colours[i], lw=1.3, label=name, baseline=None)
        ax.axhline(0.0, color='0.6', lw=0.6)
        ax.set_ylabel(f'u_{_AXES[a]}\n({_UNIT} / plan time)')
        ax.grid(True, lw=0.4, alpha=0.5)
    axes[-1].set_xlabel(f't ({_UNIT})')
    axes[-1].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle('Figure 1b analogue — controls u_i(t), piecewise constant\n'
                 f'{record.name}', fontsize=12)
    _legend_outside(fig, axes[0], ncol=_legend_columns(traj.m))
    return fig


def _fig1c(record: RunRecord) -> Figure:
    traj = record.trajectory
    t, u = np.asarray(traj.t), np.asarray(traj.u)
    colours = member_colours(traj.m)
    fig = _new_figure(9.0, 5.5)
    ax = fig.add_subplot()
    norms = np.linalg.norm(u, axis=-1)
    for i, name in enumerate(traj.names):
        ax.stairs(norms[:, i], t, color=colours[i], lw=1.4, label=name, baseline=None)
    ax.set_xlim(float(t[0]), float(t[-1]))
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel(f't ({_UNIT})')
    ax.set_ylabel(f'|u_i(t)| ({_UNIT} / plan time)')
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.set_title(f'Figure 1c analogue — control norms |u_i(t)|\n{record.name}', fontsize=12)
    _legend_outside(fig, ax, ncol=_legend_columns(traj.m))
    return fig


def _fig4(record: RunRecord) -> Figure:
    traj = record.trajectory
    t = np.asarray(traj.t)
    pairs, d = pairwise_distances(traj)
    names = traj.names
    gamma = float(record.min_separation)
    fig = _new_figure(9.0, 5.5)
    ax = fig.add_subplot()
    label = [f'{names[i]}–{names[j]}' for i, j in pairs]
    if len(pairs) <= MAX_COLOURED_PAIRS:
        cmap = colormaps['tab10']
        for p in range(len(pairs)):
            ax.plot(t, d[:, p], color=cmap(p), lw=1.5, label=label[p])
    else:
        segs = np.stack([np.broadcast_to(t, d.T.shape), d.T], axis=-1)
        ax.add_collection(LineCollection(segs, colors='0.65', linewidths=0.5,
                                         label=f'all {len(pairs)} pairs'))
        closest = np.argsort(d.min(axis=0), kind='stable')[:HIGHLIGHTED_PAIRS]
        for rank, p in enumerate(closest):
            ax.plot(t, d[:, p], color=colormaps['tab10'](rank), lw=1.8,
                    label=f'{label[p]} (closest #{rank + 1})')
    if len(pairs):
        k, p = np.unravel_index(int(np.argmin(d)), d.shape)
        ax.plot([t[k]], [d[k, p]], 'o', color='k', ms=5, mfc='none',
                label=f'closest approach {d[k, p]:.3g}\n({label[p]}, t = {t[k]:.3g})')
    ax.axhline(gamma, color='red', ls='--', lw=1.5, label=f'γ = {gamma:g}')
    top = max(float(d.max()) if d.size else 0.0, gamma)
    ax.set_xlim(float(t[0]), float(t[-1]))
    ax.set_ylim(0.0, 1.05 * top or 1.0)
    ax.set_xlabel(f't ({_UNIT})')
    ax.set_ylabel(f'|x_i(t) − x_j(t)| ({_UNIT})')
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.set_title('Figure 4 analogue — distances between members, minimum separation γ\n'
                 f'{record.name}', fontsize=12)
    _legend_outside(fig, ax)
    return fig


def draw_figures(record: RunRecord, out_dir: str | os.PathLike[str]) -> list[Path]:
    """
    Draw the four figures of ``record`` into ``out_dir`` (created if missing).

    Returns the paths written, in the order of :data:`FIGURE_NAMES`.
    """
    n = record.trajectory.n
    if n not in (2, 3):
        raise ValueError(f'figures need dimension 2 or 3, got {n}')
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    builders = ((_fig1a_2d, _fig1b_2d) if n == 2 else (_fig1a_3d, _fig1b_3d)) + (_fig1c, _fig4)
    paths = []
    for name, build in zip(FIGURE_NAMES, builders):
        fig = build(record)
        path = out / name
        fig.savefig(path, dpi=DPI)
        paths.append(path)
    return paths
