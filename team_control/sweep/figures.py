"""
The figures of a sweep: each scalar metric against each varied field (DIR/figures/).

One PNG per metric (every numeric or boolean column of the table that takes more than
one value over the ``ok`` rows, and ``wall_s``), ``<metric>.png``, with one panel per
varied field:

- x: the field's values in the sweep file's order (on a numeric axis when they are all
  numbers);
- one line per combination of the other fields' values (at most :data:`MAX_LINES`;
  more are pooled into one box plot per x), through the mean over the seeds, the band
  from the smallest to the largest seed's value, a dot per seed: the seeds' spread;
- a value of x without an ``ok`` run names the status its runs had (``bad input``,
  ``ill-posed``) along the bottom of the panel.

With two varied fields a last panel shows the seed mean over the whole grid as a
heat map, the value written in each cell, and a cell without an ``ok`` run says why.
``summary.png`` puts the main metrics side by side (:data:`SUMMARY`): the study at a
glance. Only the object-oriented matplotlib API is used (Agg), as in
team_control/records/figures.py.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math
from pathlib import Path
import re
from typing import Any

from team_control.sweep.sweep_file import canonical, Sweep
from team_control.sweep.table import FIXED

MAX_LINES = 6
DPI = 110
SUMMARY = ('closed_loop_cost', 'min_pairwise_distance', 'terminal_error_max',
           'max_containment', 'filter_active_steps', 'stall_time_max')
"""The panels of summary.png, those of them the table has and that vary."""


def _value(row: Mapping[str, Any], metric: str) -> float | None:
    value = row.get(metric)
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, (int, float)) and math.isfinite(value):
        return float(value)
    return None


def metrics(rows: Sequence[Mapping[str, Any]], fields: Sequence[str]) -> list[str]:
    """The columns drawn: numeric (or boolean) over the ok rows, more than one value."""
    ok = [row for row in rows if row.get('status') == 'ok']
    skip = {'run', *fields, *FIXED} - {'wall_s'}
    names: list[str] = []
    for row in ok:
        names += [key for key in row if key not in skip and key not in names]
    drawn = []
    for name in names:
        values = {_value(row, name) for row in ok} - {None}
        if len(values) > 1:
            drawn.append(name)
    return drawn


@dataclass
class Line:
    """One line of a panel: the metric at each x, every seed's value (ok runs only)."""

    label: str
    samples: list[list[float]]
    statuses: list[Counter[str]]


def series(rows: Sequence[Mapping[str, Any]], metric: str, field: str,
           vary: Sequence[tuple[str, Sequence[Any]]]) -> list[Line]:
    """
    The lines of ``metric`` against ``field``: one per combination of the other fields.

    ``vary``: the sweep's fields and values, in order. Line i's ``samples[k]`` are the
    metric's values (one per seed) at the field's k-th value, ``statuses[k]`` the
    statuses of every run there.
    """
    values = dict(vary)[field]
    position = {canonical(v): k for k, v in enumerate(values)}
    others = [name for name, _ in vary if name != field]
    lines: dict[str, Line] = {}
    for row in rows:
        label = ', '.join(f'{name} = {_short(row.get(name))}' for name in others)
        line = lines.setdefault(label, Line(label, [[] for _ in values],
                                            [Counter() for _ in values]))
        k = position[canonical(row.get(field))]
        line.statuses[k][str(row.get('status'))] += 1
        value = _value(row, metric) if row.get('status') == 'ok' else None
        if value is not None:
            line.samples[k].append(value)
    return list(lines.values())


def pooled(lines: Sequence[Line]) -> Line:
    """Every line's samples together (the box plot of a panel with many lines)."""
    out = Line('all', [[] for _ in lines[0].samples], [Counter() for _ in lines[0].samples])
    for line in lines:
        for k, (samples, statuses) in enumerate(zip(line.samples, line.statuses)):
            out.samples[k] += samples
            out.statuses[k] += statuses
    return out


def grid_means(rows: Sequence[Mapping[str, Any]], metric: str,
               vary: Sequence[tuple[str, Sequence[Any]]]) -> tuple[list[list[float | None]],
                                                                   list[list[str]]]:
    """The seed mean of ``metric`` on a 2-field grid [second field][first field], and why not."""
    (first, xs), (second, ys) = vary[0], vary[1]
    at: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        at.setdefault((canonical(row.get(first)), canonical(row.get(second))), []).append(row)
    means: list[list[float | None]] = []
    why: list[list[str]] = []
    for y in ys:
        means.append([])
        why.append([])
        for x in xs:
            cell = at.get((canonical(x), canonical(y)), [])
            found = [v for r in cell if r.get('status') == 'ok'
                     and (v := _value(r, metric)) is not None]
            means[-1].append(math.fsum(found) / len(found) if found else None)
            bad = Counter(str(r.get('status')) for r in cell if r.get('status') != 'ok')
            why[-1].append(bad.most_common(1)[0][0] if bad and not found else '')
    return means, why


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:.4g}'
    return str(value)


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _panel(ax: Any, rows: Sequence[Mapping[str, Any]], metric: str, field: str,
           sweep: Sweep) -> None:
    values = dict(sweep.vary)[field]
    xs = [float(v) for v in values] if _numeric(values) else list(range(len(values)))
    lines = series(rows, metric, field, sweep.vary)
    boxes = len(lines) > MAX_LINES
    if boxes:
        lines = [pooled(lines)]
    colours = [f'C{i % 10}' for i in range(len(lines))]
    for line, colour in zip(lines, colours):
        have = [k for k, s in enumerate(line.samples) if s]
        if not have:
            continue
        if boxes:
            width = 0.5 * min((b - a for a, b in zip(xs, xs[1:])), default=1.0)
            ax.boxplot([line.samples[k] for k in have], positions=[xs[k] for k in have],
                       widths=width, manage_ticks=False)
            continue
        x = [xs[k] for k in have]
        mean = [math.fsum(line.samples[k]) / len(line.samples[k]) for k in have]
        ax.plot(x, mean, '-o', color=colour, ms=4, label=line.label or None)
        if max(len(line.samples[k]) for k in have) > 1:
            ax.fill_between(x, [min(line.samples[k]) for k in have],
                            [max(line.samples[k]) for k in have], color=colour, alpha=0.2,
                            lw=0)
            for k in have:
                ax.plot([xs[k]] * len(line.samples[k]), line.samples[k], '.', color=colour,
                        ms=3, alpha=0.7)
    for k, x in enumerate(xs):
        if not any(line.samples[k] for line in lines):
            bad = sum((line.statuses[k] for line in lines), Counter())
            ax.annotate(bad.most_common(1)[0][0] if bad else 'no run', (x, 0.02),
                        xycoords=('data', 'axes fraction'), rotation=90, ha='center',
                        va='bottom', color='tab:red', fontsize=8)
    if not _numeric(values):
        ax.set_xticks(xs, [_short(v) for v in values])
    else:
        ax.set_xticks(xs, [_short(v) for v in values], fontsize=8)
    ax.set_xlabel(sweep.label(field))
    ax.set_ylabel(metric)
    ax.grid(True, alpha=0.3)
    if any(line.label for line in lines) and not boxes:
        ax.legend(fontsize=7, loc='best')


def _heat(ax: Any, rows: Sequence[Mapping[str, Any]], metric: str, sweep: Sweep) -> None:
    import numpy as np

    (first, xs), (second, ys) = sweep.vary[0], sweep.vary[1]
    means, why = grid_means(rows, metric, sweep.vary)
    grid = np.array([[np.nan if v is None else v for v in line] for line in means])
    image = ax.imshow(np.ma.masked_invalid(grid), origin='lower', aspect='auto',
                      cmap='viridis')
    ax.set_facecolor('0.85')
    finite = grid[np.isfinite(grid)]
    middle = float(np.mean([finite.min(), finite.max()])) if finite.size else 0.0
    for j in range(len(ys)):
        for i in range(len(xs)):
            value = grid[j, i]
            text = f'{value:.3g}' if np.isfinite(value) else why[j][i]
            ax.text(i, j, text, ha='center', va='center', fontsize=7,
                    color=('white' if np.isfinite(value) and value < middle else
                           'black' if np.isfinite(value) else 'tab:red'))
    ax.set_xticks(range(len(xs)), [_short(v) for v in xs], fontsize=8)
    ax.set_yticks(range(len(ys)), [_short(v) for v in ys], fontsize=8)
    ax.set_xlabel(sweep.label(first))
    ax.set_ylabel(sweep.label(second))
    ax.figure.colorbar(image, ax=ax, label=f'{metric} (seed mean)')


def _file_name(metric: str) -> str:
    return re.sub(r'[^A-Za-z0-9_.-]+', '_', metric) + '.png'


def draw_sweep_figures(sweep: Sweep, rows: Sequence[Mapping[str, Any]],
                       out: Path) -> list[Path]:
    """Draw every metric's figure and summary.png into ``out``; return the files."""
    from matplotlib.figure import Figure

    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob('*.png'):
        old.unlink()
    fields = sweep.fields
    if not fields:
        return []
    ok = sum(1 for row in rows if row.get('status') == 'ok')
    spread = (f'{sweep.seeds} seeds: line the mean, band min–max' if sweep.seeds > 1
              else '1 seed')
    heat = len(fields) == 2
    written = []
    drawn = metrics(rows, fields)
    for metric in drawn:
        panels = len(fields) + (1 if heat else 0)
        fig = Figure(figsize=(4.6 * panels, 3.8), dpi=DPI, layout='constrained')
        axes = fig.subplots(1, panels, squeeze=False)[0]
        for ax, field in zip(axes, fields):
            _panel(ax, rows, metric, field, sweep)
        if heat:
            _heat(axes[-1], rows, metric, sweep)
        fig.suptitle(f'{metric} — sweep {sweep.name} ({ok} of {len(rows)} runs ok; {spread})',
                     fontsize=10)
        path = out / _file_name(metric)
        fig.savefig(path)
        written.append(path)
    summary = [name for name in SUMMARY if name in drawn]
    if summary:
        fig = Figure(figsize=(4.2 * len(summary), 3.8), dpi=DPI, layout='constrained')
        axes = fig.subplots(1, len(summary), squeeze=False)[0]
        for ax, metric in zip(axes, summary):
            if heat:
                _heat(ax, rows, metric, sweep)
                ax.set_title(metric, fontsize=9)
            else:
                _panel(ax, rows, metric, fields[0], sweep)
        fig.suptitle(f'sweep {sweep.name}: {ok} of {len(rows)} runs ok ({spread})', fontsize=10)
        path = out / 'summary.png'
        fig.savefig(path)
        written.append(path)
    return written
