"""
The figures of a run or flight: analogues of Dang et al. 2022, Figures 1a/b/c, 4 and 5.

:func:`draw_figures` writes four PNGs into a directory:

``fig1a_states.png``
    Figure 1a (n = 2): the members' paths x_i(t) in 3-D axes with time vertical, inside
    the tube drawn as ellipse outlines E(q(t), Q(t)); the targets m_i at t = θ. At
    :data:`SEPARATION_SNAPSHOTS` evenly spaced times and at the closest approach every
    member carries a circle of radius γ/2 (two circles are disjoint exactly when the
    members are at least γ apart); the closest pair is joined by a segment labelled with
    its distance, and a plan-view panel shows the discs at the closest approach.
    For n = 3 a Figure 5-like view: paths in (x, y, z) and the ellipsoid at
    t = t0 + (0, 0.40, 0.85, 1.00)·(θ − t0), small markers at the same snapshot times
    and the closest-approach segment.
``fig1b_controls.png``
    Figure 1b: the piecewise-constant controls u_i(t) (n = 2: 3-D, time vertical;
    n = 3: u_x, u_y, u_z against t).
``fig1c_control_norms.png``
    Figure 1c: |u_i(t)| against t.
``fig4_distances.png``
    Figure 4: pairwise distances |x_i(t) − x_j(t)| against t with the minimum
    separation γ, linear and (second panel) logarithmic. Every pair has its own colour,
    line style and width (wider lines below, so coincident curves stay visible) and its
    minimum in the legend. The curves are the true distances, never offset: on the
    piecewise-linear paths x_k + s u_k (each step's interior minimum included, exact), or,
    where the record knows the continuous path (``RunRecord.path``: a vehicle flight's
    TRUE paths, a dynamics model's), that path sampled :data:`DENSE_PER_STEP` times per
    step with the exact closest approach (``RunRecord.closest``, metrics.json's
    ``min_pairwise_distance``) on the closest pair's curve; the closest approach is
    marked with its value and time, γ drawn, and the title says what the distances are
    measured on (``RunRecord.source``: e.g. a bag's recorded poses). Where the record
    says when the safety filter acted, those intervals are shaded and a strip per member
    shows which member it was.

Everything is in plan units. Only the object-oriented matplotlib API is used
(``matplotlib.figure.Figure`` rendered by Agg), so no pyplot state is created or leaked.
"""

from __future__ import annotations

import os
from pathlib import Path
import textwrap
from typing import Any

from matplotlib import colormaps
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch
from matplotlib.ticker import LogLocator, MaxNLocator
from mpl_toolkits.mplot3d import Axes3D  # also registers the '3d' projection
import numpy as np

from team_control.numerics.core.trajectory import RunRecord, Trajectory, TubeSamples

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
DENSE_PER_STEP = 16
"""Samples per control step of Figure 4's curves on a continuous path (RunRecord.path)."""
SEPARATION_SNAPSHOTS = 7
"""Evenly spaced times (t0 and θ included) of the γ/2 circles / markers in Figure 1a."""
PAIR_LINESTYLES = ('-', '--', ':', '-.')
"""Line styles cycled over the pairs of Figure 4 (with distinct colours and widths)."""
FILTER_COLOUR = '#e0b400'
"""Colour of the safety-filter shading in Figure 4."""
GID_FILTER_SPAN = 'safety-filter-span'
GID_FILTER_STRIP = 'safety-filter-strip'
GID_SEPARATION_CIRCLE = 'separation-circle'
GID_SNAPSHOT_MARKER = 'snapshot-marker'
GID_CLOSEST = 'closest-approach'
GID_PAIR = 'pair-distance'
GID_MINIMUM = 'closest-approach-marker'
GID_GAMMA = 'min-separation'
"""Artist gids (``Artist.get_gid``) by which tests and readers find the overlays."""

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
    root: np.ndarray = (v * np.sqrt(w)) @ v.T
    return root


def ellipse_boundary(q: np.ndarray, Q: np.ndarray, num: int = 96) -> np.ndarray:
    """
    ``num`` points q + Q^{1/2}[cos φ, sin φ] on the boundary of E(q, Q), shape (num, 2).

    φ runs over [0, 2π] with both ends included, so the outline closes.
    """
    phi = np.linspace(0.0, 2.0 * np.pi, num)
    z = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    points: np.ndarray = np.asarray(q, dtype=float) + z @ spd_sqrt(Q).T
    return points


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


def positions_at(trajectory: Trajectory, times: np.ndarray) -> np.ndarray:
    """
    Return x_i(t) at ``times`` on the piecewise-linear paths, shape (T, m, n).

    On [t_k, t_k+1) the state is x_i(t_k) + (t − t_k)·u_i[k] (the Trajectory model);
    t ≤ t0 gives x(t0) and t ≥ θ gives x(θ).
    """
    t = np.asarray(trajectory.t, dtype=float)
    x = np.asarray(trajectory.x, dtype=float)
    times = np.atleast_1d(np.asarray(times, dtype=float))
    if trajectory.steps == 0:
        return np.repeat(x[:1], len(times), axis=0)
    u = np.asarray(trajectory.u, dtype=float)
    k = np.clip(np.searchsorted(t, times, side='right') - 1, 0, trajectory.steps - 1)
    s = np.clip(times - t[k], 0.0, None)
    p: np.ndarray = x[k] + s[:, None, None] * u[k]
    p[times >= t[-1]] = x[-1]
    return p


def pair_distance_curves(trajectory: Trajectory) -> tuple[list[tuple[int, int]],
                                                          list[tuple[np.ndarray, np.ndarray]]]:
    """
    Every pair i < j and its distance curve (times, |x_i − x_j|) on the piecewise-linear paths.

    The curve has the grid times and, on every step whose relative motion d0 + s·e
    comes closest strictly inside the step, that exact minimum at s* = −d0·e / |e|²;
    so the curve's minimum is the pair's true minimum (as ``closest_approach`` in
    metrics.json), not the sampled one, and nothing is interpolated or offset.
    """
    pairs, d_grid = pairwise_distances(trajectory)
    t = np.asarray(trajectory.t, dtype=float)
    if not pairs or trajectory.steps == 0:
        return pairs, [(t, d_grid[:, p]) for p in range(len(pairs))]
    x = np.asarray(trajectory.x, dtype=float)
    u = np.asarray(trajectory.u, dtype=float)
    i, j = np.array(pairs).T
    d0 = x[:-1, i] - x[:-1, j]
    e = u[:, i] - u[:, j]
    ee = np.einsum('kpa,kpa->kp', e, e)
    de = np.einsum('kpa,kpa->kp', d0, e)
    with np.errstate(invalid='ignore', divide='ignore'):
        s = np.where(ee > 0.0, -de / ee, 0.0)
    inside = (s > 0.0) & (s < np.diff(t)[:, None])
    d_star = np.linalg.norm(d0 + np.where(inside, s, 0.0)[:, :, None] * e, axis=-1)
    curves = []
    for p in range(len(pairs)):
        ks = inside[:, p]
        tt = np.concatenate([t, t[:-1][ks] + s[ks, p]])
        dd = np.concatenate([d_grid[:, p], d_star[ks, p]])
        order = np.argsort(tt, kind='stable')
        curves.append((tt[order], dd[order]))
    return pairs, curves


def dense_times(t: np.ndarray, per_step: int = DENSE_PER_STEP, until: float | None = None
                ) -> np.ndarray:
    """
    Return the grid times and ``per_step`` − 1 evenly spaced times inside every step.

    ``until`` beyond the last grid time extends the samples at the last step's spacing
    up to it (a vehicle flight's closest approach can come after θ, while it brakes).
    """
    t = np.asarray(t, dtype=float)
    frac = np.arange(per_step) / per_step
    inner = (t[:-1, None] + np.diff(t)[:, None] * frac[None, :]).ravel()
    parts = [inner, t[-1:]]
    if until is not None and until > t[-1] and len(t) > 1:
        spacing = float(t[-1] - t[-2]) / per_step
        parts.append(t[-1] + spacing * np.arange(1, int(np.ceil((until - t[-1]) / spacing)) + 1))
    return np.concatenate(parts)


Closest = tuple[float, tuple[int, int], float]
"""A closest approach: (distance, (i, j), time)."""


def record_distance_curves(record: RunRecord) -> tuple[list[tuple[int, int]],
                                                       list[tuple[np.ndarray, np.ndarray]],
                                                       Closest | None]:
    """
    Every pair i < j, its distance curve (times, |x_i − x_j|) and the closest approach.

    Without ``record.path``: :func:`pair_distance_curves` (exact on the straight
    segments) and the least of their minima. With it: |x_i(t) − x_j(t)| on the path at
    :func:`dense_times`, the closest pair's curve also through ``record.closest`` (the
    exact minimum, then the one returned; None: the least sample).
    """
    traj = record.trajectory
    if record.path is None:
        pairs, curves = pair_distance_curves(traj)
        return pairs, curves, _closest_of(pairs, curves)
    m = traj.m
    pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
    if not pairs:
        return pairs, [], None
    until = record.closest[3] if record.closest is not None else None
    times = dense_times(traj.t, until=until)
    x = record.path(times)
    i, j = np.array(pairs).T
    d = np.linalg.norm(x[:, i] - x[:, j], axis=-1)
    curves = [(times, d[:, p]) for p in range(len(pairs))]
    if record.closest is None:
        return pairs, curves, _closest_of(pairs, curves)
    dist, a, b, when = record.closest
    p = pairs.index((min(a, b), max(a, b)))
    tt = np.append(times, when)
    order = np.argsort(tt, kind='stable')
    curves[p] = (tt[order], np.append(d[:, p], dist)[order])
    return pairs, curves, (float(dist), pairs[p], float(when))


def _closest_of(pairs: list[tuple[int, int]], curves: list[tuple[np.ndarray, np.ndarray]]
                ) -> Closest | None:
    """Return (distance, pair, time) of the least point of the curves (None: no pair)."""
    if not pairs:
        return None
    dmin, tmin = pair_minima(curves)
    p = int(np.argmin(dmin))
    return float(dmin[p]), pairs[p], float(tmin[p])


def pair_minima(curves: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Each curve's minimum and its (first) time, shapes (number of pairs,)."""
    dmin = np.array([float(np.min(d)) for _, d in curves])
    tmin = np.array([float(tt[int(np.argmin(d))]) for tt, d in curves])
    return dmin, tmin


def active_intervals(t: np.ndarray, active: np.ndarray) -> list[tuple[float, float]]:
    """
    Time intervals [t_a, t_b] of the contiguous runs of True in ``active`` (one per step).

    ``active[k]`` flags the step [t_k, t_k+1); adjacent flagged steps merge into one
    interval.
    """
    a = np.concatenate([[0], np.asarray(active, dtype=bool).astype(int), [0]])
    edges = np.flatnonzero(np.diff(a))
    return [(float(t[k0]), float(t[k1])) for k0, k1 in zip(edges[::2], edges[1::2])]


def _filter_flags(record: RunRecord) -> np.ndarray | None:
    """``record.filter_active`` as a bool array (steps, m), checked; None when absent."""
    if record.filter_active is None:
        return None
    flags = np.asarray(record.filter_active, dtype=bool)
    want = (record.trajectory.steps, record.trajectory.m)
    if flags.shape != want:
        raise ValueError(f'filter_active has shape {flags.shape}, expected (steps, m) = {want}')
    return flags


def _closest(record: RunRecord) -> tuple[float, tuple[int, int], float] | None:
    """Closest approach (distance, (i, j), time) over all pairs; None with fewer than 2."""
    pairs, curves = pair_distance_curves(record.trajectory)
    if not pairs:
        return None
    dmin, tmin = pair_minima(curves)
    p = int(np.argmin(dmin))
    return float(dmin[p]), pairs[p], float(tmin[p])


def _snapshot_times(record: RunRecord,
                    closest: tuple[float, tuple[int, int], float] | None) -> np.ndarray:
    """:data:`SEPARATION_SNAPSHOTS` evenly spaced times and the closest approach, sorted."""
    t = np.asarray(record.trajectory.t, dtype=float)
    times = np.linspace(float(t[0]), float(t[-1]), SEPARATION_SNAPSHOTS)
    if closest is not None and not np.any(np.isclose(times, closest[2], rtol=0.0,
                                                     atol=1e-12 * (1.0 + abs(closest[2])))):
        times = np.sort(np.append(times, closest[2]))
    return times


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
                    extra: tuple[Artist, ...] = ()) -> None:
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


def _closest_label(record: RunRecord, closest: tuple[float, tuple[int, int], float]) -> str:
    """'closest approach d (a–b, t = …)' with the comparison to γ."""
    d, (i, j), tc = closest
    gamma = float(record.min_separation)
    names = record.trajectory.names
    relation = '<' if d < gamma else '≥'
    return (f'closest approach {d:.4g} {relation} γ = {gamma:g}\n'
            f'({names[i]}–{names[j]}, t = {tc:.4g})')


def _separation_proxy(record: RunRecord, count: int, circles: bool) -> Line2D:
    """Legend entry for the γ/2 circles (n = 2) or the snapshot markers (n = 3)."""
    gamma = float(record.min_separation)
    if circles:
        return Line2D([], [], ls='', marker='o', ms=9, mfc='none', mec='k', mew=0.8,
                      label=f'circle of radius γ/2 = {gamma / 2:g} around each member\n'
                            f'at {count} times (disjoint ⇔ distance ≥ γ)')
    return Line2D([], [], ls='', marker='o', ms=4, mfc='0.6', mec='k', mew=0.3,
                  label=f'x_i at {count} times\n(evenly spaced, and closest approach)')


def _separation_circles_time_vertical(ax: Axes3D, record: RunRecord, times: np.ndarray,
                                      colours: list[Any]) -> None:
    """Circles of radius γ/2 around every member at ``times`` (n = 2, time vertical)."""
    radius = 0.5 * float(record.min_separation)
    phi = np.linspace(0.0, 2.0 * np.pi, 65)
    ring = radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    for tk, pk in zip(times, positions_at(record.trajectory, times)):
        for i, c in enumerate(pk):
            ax.plot(c[0] + ring[:, 0], c[1] + ring[:, 1], np.full(len(phi), tk),
                    color=colours[i], lw=1.0, gid=GID_SEPARATION_CIRCLE)


def _snapshot_markers(ax: Axes3D, record: RunRecord, times: np.ndarray,
                      colours: list[Any]) -> None:
    """Small markers at every member's position at ``times`` (n = 3)."""
    p = positions_at(record.trajectory, times)
    for i in range(record.trajectory.m):
        ax.plot(p[:, i, 0], p[:, i, 1], p[:, i, 2], ls='', marker='o', ms=4, mfc=colours[i],
                mec='k', mew=0.3, gid=GID_SNAPSHOT_MARKER)


def _closest_segment(ax: Axes3D, record: RunRecord,
                     closest: tuple[float, tuple[int, int], float]) -> None:
    """Join the closest pair by a segment at the closest time, annotated with the distance."""
    d, (i, j), tc = closest
    p = positions_at(record.trajectory, np.array([tc]))[0]
    a, b = p[i], p[j]
    if record.trajectory.n == 2:
        a, b = np.append(a, tc), np.append(b, tc)
    label = _closest_label(record, closest)
    ax.plot([a[0], b[0]], [a[1], b[1]], [a[2], b[2]], color='k', lw=1.8,
            marker='x', ms=5, gid=GID_CLOSEST, label=label)
    mid = 0.5 * (a + b)
    ax.text(mid[0], mid[1], mid[2], '  ' + label, fontsize=8, ha='left', va='bottom',
            gid=GID_CLOSEST, zorder=10,
            bbox={'boxstyle': 'round,pad=0.2', 'fc': 'white', 'ec': '0.5', 'lw': 0.5,
                  'alpha': 0.85})


def _closest_plan_view(ax: Axes, record: RunRecord,
                       closest: tuple[float, tuple[int, int], float], colours: list[Any]) -> None:
    """
    Plan view (x, y) around the closest approach: every member's disc of radius γ/2 then.

    Equal scale on both axes, so the discs are true circles; two discs overlap exactly
    when the members are closer than γ.
    """
    traj = record.trajectory
    x = np.asarray(traj.x, dtype=float)
    d, (i, j), tc = closest
    gamma = float(record.min_separation)
    p = positions_at(traj, np.array([tc]))[0]
    centre = 0.5 * (p[i] + p[j])
    half = max(2.0 * gamma, 0.6 * d + gamma)
    # Coincident circles stay visible: wider outlines below, a line style per member.
    widths = np.linspace(4.0, 1.5, traj.m) if traj.m > 1 else np.array([1.5])
    for k, name in enumerate(traj.names):
        ax.plot(x[:, k, 0], x[:, k, 1], color=colours[k], lw=0.9, alpha=0.6, zorder=2.0)
        ax.add_patch(Circle(tuple(p[k]), 0.5 * gamma, facecolor=(*colours[k][:3], 0.06),
                            edgecolor=colours[k], lw=float(widths[k]),
                            ls=PAIR_LINESTYLES[k % len(PAIR_LINESTYLES)],
                            zorder=3.0 + 0.01 * k, gid=GID_SEPARATION_CIRCLE))
        ax.plot([p[k, 0]], [p[k, 1]], 'o', color=colours[k], ms=3, zorder=4.0)
    ax.plot([p[i, 0], p[j, 0]], [p[i, 1], p[j, 1]], color='k', lw=1.4, gid=GID_CLOSEST)
    ax.annotate(f'{d:.4g}\n({traj.names[i]}–{traj.names[j]})', xy=tuple(centre),
                xytext=(0.5, 0.93), textcoords='axes fraction', ha='center', va='top',
                fontsize=9, gid=GID_CLOSEST,
                arrowprops={'arrowstyle': '->', 'color': 'k', 'lw': 0.8},
                bbox={'boxstyle': 'round,pad=0.2', 'fc': 'white', 'ec': '0.5', 'lw': 0.5})
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect('equal', adjustable='box')
    ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
    ax.yaxis.set_major_locator(MaxNLocator(nbins=4))
    ax.tick_params(labelsize=8)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.set_xlabel(f'x ({_UNIT})')
    ax.set_ylabel(f'y ({_UNIT})')
    ax.set_title(f'plan view at the closest approach, t = {tc:.4g}\n'
                 'circles of radius γ/2: overlap ⇔ distance < γ', fontsize=9)


def _fig1a_2d(record: RunRecord) -> Figure:
    traj = record.trajectory
    t, x = np.asarray(traj.t), np.asarray(traj.x)
    t0, theta = float(t[0]), float(t[-1])
    colours = member_colours(traj.m)
    closest = _closest(record)
    if closest is None:
        fig = _new_figure(9.0, 7.0)
        ax = fig.add_subplot(projection='3d')
    else:
        fig = _new_figure(14.0, 7.0)
        grid = fig.add_gridspec(1, 2, width_ratios=(2.1, 1.0))
        ax = fig.add_subplot(grid[0], projection='3d')
        _closest_plan_view(fig.add_subplot(grid[1]), record, closest, colours)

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
    snap_t = _snapshot_times(record, closest)
    _separation_circles_time_vertical(ax, record, snap_t, colours)
    if closest is not None:
        _closest_segment(ax, record, closest)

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
    _legend_outside(fig, ax, ncol=_legend_columns(traj.m + 7),
                    extra=(*_marker_proxies('target m_i at t = θ'),
                           _separation_proxy(record, len(snap_t), circles=True)))
    return fig


def _fig1a_3d(record: RunRecord) -> Figure:
    traj = record.trajectory
    t, x = np.asarray(traj.t), np.asarray(traj.x)
    t0, theta = float(t[0]), float(t[-1])
    colours = member_colours(traj.m)
    fig = _new_figure(10.0, 7.5)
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
    closest = _closest(record)
    times = _snapshot_times(record, closest)
    _snapshot_markers(ax, record, times, colours)
    if closest is not None:
        _closest_segment(ax, record, closest)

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
    _legend_outside(fig, ax, ncol=_legend_columns(traj.m + len(snap_t) + 5),
                    extra=(*snaps, *_marker_proxies('target m_i'),
                           _separation_proxy(record, len(times), circles=False)))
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


def _pair_styles(count: int) -> list[dict[str, Any]]:
    """
    Colour, line style, width and z-order of each of ``count`` highlighted pairs.

    Colours (tab10) and line styles (cycling solid, dashed, dotted, dash-dot) differ
    from pair to pair; the widths decrease and the z-order rises, so thinner lines are
    drawn on top of wider ones and curves that coincide stay visible as a coloured
    core inside a coloured rim.
    """
    widths = np.linspace(3.6, 1.2, count) if count > 1 else np.array([2.0])
    cmap = colormaps['tab10']
    return [{'color': cmap(p % 10), 'ls': PAIR_LINESTYLES[p % len(PAIR_LINESTYLES)],
             'lw': float(widths[p]), 'zorder': 3.0 + 0.01 * p} for p in range(count)]


def _filter_panel(ax: Axes, record: RunRecord, flags: np.ndarray) -> None:
    """One strip per member: the steps on which the safety filter changed its command."""
    t = np.asarray(record.trajectory.t, dtype=float)
    m = record.trajectory.m
    for i in range(m):
        spans = [(a, b - a) for a, b in active_intervals(t, flags[:, i])]
        if spans:
            ax.broken_barh(spans, (i - 0.4, 0.8), facecolors=FILTER_COLOUR, edgecolors='none',
                           gid=GID_FILTER_STRIP)
    ax.set_ylim(m - 0.5, -0.5)
    ax.set_yticks(range(m))
    ax.set_yticklabels([f'{name} ({int(flags[:, i].sum())})'
                        for i, name in enumerate(record.trajectory.names)], fontsize=8)
    ax.set_ylabel('filter', fontsize=9)
    ax.grid(True, axis='x', lw=0.4, alpha=0.5)


def _fig4(record: RunRecord) -> Figure:
    traj = record.trajectory
    t = np.asarray(traj.t, dtype=float)
    pairs, curves, closest = record_distance_curves(record)
    names = traj.names
    gamma = float(record.min_separation)
    flags = _filter_flags(record)
    label = [f'{names[i]}–{names[j]}' for i, j in pairs]
    dmin, tmin = pair_minima(curves) if pairs else (np.zeros(0), np.zeros(0))

    if flags is None:
        fig = _new_figure(10.0, 7.5)
        ax, ax_log = fig.subplots(2, 1, sharex=True, height_ratios=(3.0, 2.0))
        panels: tuple[Axes, ...] = (ax, ax_log)
    else:
        strip = 0.25 + 0.14 * traj.m
        fig = _new_figure(10.0, 7.5 + strip)
        ax, ax_log, ax_filter = fig.subplots(3, 1, sharex=True,
                                             height_ratios=(3.0, 2.0, strip))
        panels = (ax, ax_log, ax_filter)

    if len(pairs) <= MAX_COLOURED_PAIRS:
        shown = list(range(len(pairs)))
        texts = [f'{label[p]}: min {dmin[p]:.4g} at t = {tmin[p]:.3g}' for p in shown]
    else:
        shown = [int(p) for p in np.argsort(dmin, kind='stable')[:HIGHLIGHTED_PAIRS]]
        texts = [f'{label[p]} (closest #{r + 1}): min {dmin[p]:.4g} at t = {tmin[p]:.3g}'
                 for r, p in enumerate(shown)]
        for a in (ax, ax_log):
            a.add_collection(LineCollection(
                [np.stack(c, axis=1) for c in curves], colors='0.7', linewidths=0.5,
                zorder=2.0, label=f'all {len(pairs)} pairs (min {dmin.min():.4g})'
                if a is ax else None))
    for style, p, text in zip(_pair_styles(len(shown)), shown, texts):
        for a in (ax, ax_log):
            a.plot(*curves[p], label=text if a is ax else None, gid=GID_PAIR, **style)

    if closest is not None:
        d_c, pair_c, t_c = closest
        c = pairs.index(pair_c)
        relation = '<' if d_c < gamma else '≥'
        for a in (ax, ax_log):
            a.plot([t_c], [d_c], 'o', color='k', ms=7, mfc='none', mew=1.2, zorder=5.0,
                   gid=GID_MINIMUM,
                   label=f'closest approach {d_c:.6g} {relation} γ\n({label[c]}, t = {t_c:.6g})'
                   if a is ax else None)
            a.annotate(f'{d_c:.4g} at t = {t_c:.4g}', (t_c, d_c), xytext=(-6, -14),
                       textcoords='offset points', fontsize=8, ha='right')
    for a in (ax, ax_log):
        a.axhline(gamma, color='red', ls='--', lw=1.5, zorder=4.0, gid=GID_GAMMA,
                  label=f'γ = {gamma:g}' if a is ax else None)

    extra: tuple[Artist, ...] = ()
    if flags is not None:
        intervals = active_intervals(t, np.asarray(flags.any(axis=1)))
        for a in panels:
            for lo, hi in intervals:
                a.axvspan(lo, hi, color=FILTER_COLOUR, alpha=0.18, lw=0, zorder=0.5,
                          gid=GID_FILTER_SPAN)
        extra = (Patch(facecolor=FILTER_COLOUR, alpha=0.35, edgecolor='none',
                       label=f'safety filter active ({int(flags.sum())} member-steps)'),)
        _filter_panel(ax_filter, record, flags)

    top = max([float(d.max()) for _, d in curves] + [gamma])
    ax.set_ylim(0.0, 1.05 * top or 1.0)
    positive = [float(d[d > 0].min()) for _, d in curves if np.any(d > 0)]
    ax_log.set_yscale('log')
    ax_log.set_ylim(min(positive + [gamma]) / 3.0, 2.0 * top)
    ax_log.yaxis.set_major_locator(LogLocator(base=10.0, numticks=12))
    end = max([float(t[-1])] + [float(tt[-1]) for tt, _ in curves])
    ax.set_xlim(float(t[0]), end)
    panels[-1].set_xlabel(f't ({_UNIT})')
    ax.set_ylabel(f'|x_i(t) − x_j(t)| ({_UNIT})')
    ax_log.set_ylabel('same, log scale')
    for a in (ax, ax_log):
        a.grid(True, lw=0.4, alpha=0.5)
    ax_log.grid(True, which='minor', lw=0.3, alpha=0.3)
    measured = record.source or "the straight paths x' = u between control steps (exact)"
    if record.path is not None:
        measured += f'; {DENSE_PER_STEP} samples per control step'
    fig.suptitle('Figure 4 analogue — distances between members, minimum separation γ\n'
                 + textwrap.fill(f'{record.name}: distances on {measured}', 100), fontsize=11)
    _legend_outside(fig, ax, extra=extra)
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


# ----------------------------------------------------------- the gap: dynamic against kinematic

TOP_VIEW_OUTLINES = 6
"""Tube outlines (evenly spaced in time) of :func:`top_view_figure`."""


def top_view_figure(record: RunRecord, reference: Trajectory | None = None,
                    title: str | None = None) -> Figure:
    """
    Return a top view of a flight in the style of the paper's Figures 5–6.

    The x–y plane (plan units; in 3-D the tube's shadow, the ellipse of Q's x–y block):
    the tube outlines at :data:`TOP_VIEW_OUTLINES` times shaded from light to dark, the
    centre path, every member's path (solid) with its start (circle) and target (star),
    and ``reference`` (e.g. the kinematic flight of the same plan) dashed in the same
    colours. bench/gap.py writes it for the mujoco flights.
    """
    traj = record.trajectory
    t, x = np.asarray(traj.t), np.asarray(traj.x)
    colours = member_colours(traj.m)
    fig = _new_figure(8.0, 7.5)
    ax = fig.add_subplot()
    times = np.linspace(float(t[0]), float(t[-1]), TOP_VIEW_OUTLINES)
    qs, Qs = tube_at(record.tube, times)
    rings = []
    for k, (qk, Qk) in enumerate(zip(qs, Qs)):
        ring = ellipse_boundary(np.asarray(qk)[:2], np.asarray(Qk)[:2, :2])
        rings.append(ring)
        shade = 0.8 - 0.6 * k / max(1, len(times) - 1)
        ax.plot(ring[:, 0], ring[:, 1], color=str(shade), lw=1.2,
                label=f'tube at t = {times[k]:.3g}')
    qc, _ = tube_at(record.tube, t)
    ax.plot(qc[:, 0], qc[:, 1], color='0.4', lw=1.0, ls=':', label='tube centre q(t)')
    for i, name in enumerate(traj.names):
        ax.plot(x[:, i, 0], x[:, i, 1], color=colours[i], lw=1.8, label=name)
        if reference is not None:
            ref = np.asarray(reference.x)
            ax.plot(ref[:, i, 0], ref[:, i, 1], color=colours[i], lw=1.0, ls='--')
    ax.scatter(x[0, :, 0], x[0, :, 1], c=colours, s=36, marker='o', edgecolors='k',
               linewidths=0.5, zorder=3)
    targets = np.asarray(record.targets, dtype=float)
    ax.scatter(targets[:, 0], targets[:, 1], c=colours, s=150, marker='*', edgecolors='k',
               linewidths=0.6, zorder=3)
    pts = np.concatenate([x[:, :, :2].reshape(-1, 2), np.concatenate(rings), targets[:, :2]])
    (xl, yl) = _square_limits(pts)
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    ax.set_aspect('equal')
    ax.set_xlabel(f'x ({_UNIT})')
    ax.set_ylabel(f'y ({_UNIT})')
    ax.grid(True, lw=0.4, alpha=0.5)
    extra: tuple[Artist, ...] = _marker_proxies('target m_i')
    if reference is not None:
        extra += (Line2D([], [], color='0.3', lw=1.0, ls='--', label='reference (dashed)'),)
    ax.set_title(title or f'top view — {record.name}', fontsize=12)
    _legend_outside(fig, ax, ncol=_legend_columns(traj.m + TOP_VIEW_OUTLINES + 3), extra=extra)
    return fig


def gap_figure(dynamic: Trajectory, kinematic: Trajectory, min_separation: float,
               title: str | None = None) -> Figure:
    """
    Return the kinematic-vs-dynamic gap over time: |x_i^dyn(t) − x_i^kin(t)| per member.

    Both trajectories on the same grid (plan units); the maximum over the members is
    drawn thick, with γ (``min_separation``) for scale. bench/gap.py writes it.
    """
    t = np.asarray(dynamic.t)
    gap = np.linalg.norm(np.asarray(dynamic.x) - np.asarray(kinematic.x), axis=2)
    colours = member_colours(dynamic.m)
    fig = _new_figure(9.0, 4.8)
    ax = fig.add_subplot()
    for i, name in enumerate(dynamic.names):
        ax.plot(t, gap[:, i], color=colours[i], lw=1.0, label=name)
    ax.plot(t, gap.max(axis=1), color='k', lw=2.0, label='max over members')
    ax.axhline(min_separation, color='tab:red', lw=1.0, ls='--', label=f'γ = {min_separation:g}')
    ax.set_xlabel(f't ({_UNIT})')
    ax.set_ylabel(f'position gap ({_UNIT})')
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.set_title(title or 'kinematic vs dynamic: position gap', fontsize=12)
    _legend_outside(fig, ax, ncol=_legend_columns(dynamic.m + 2))
    return fig
