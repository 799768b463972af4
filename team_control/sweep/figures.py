"""
The figures of a sweep: each scalar metric against each varied field (DIR/figures/).

One PNG per metric (every numeric or boolean column of the table that takes more than
one value over the ``ok`` rows and is not a copy of an earlier one, and ``wall_s``),
``<metric>.png``, with one panel per varied field:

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
glance. Each figure is one call of :func:`render` (PNG bytes), so that a sweep's
cluster can draw them in parallel. Only the object-oriented matplotlib API is used
(Agg), as in team_control/records/figures.py.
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
    """Return the columns to draw: numeric (or boolean), not constant, not a copy of another."""
    ok = [row for row in rows if row.get('status') == 'ok']
    skip = {'run', *fields, *FIXED} - {'wall_s'}
    names: list[str] = []
    for row in ok:
        names += [key for key in row if key not in skip and key not in names]
    drawn, seen = [], set()
    for name in names:
        values = tuple(_value(row, name) for row in ok)
        if len(set(values) - {None}) > 1 and values not in seen:   # cost_terms.total = J
            drawn.append(name)
            seen.add(values)
    return drawn


@dataclass
class Line:
    """One line of a panel: the metric at each x, every seed's value (ok runs only)."""

    label: str
    samples: list[list[float]]
    statuses: list[Counter[str]]


def series(rows: Sequence[Mapping[str, Any]], metric: str, field: str,
           vary: Sequence[tuple[str, Sequence[Any]]],
           labels: Mapping[str, str] | None = None) -> list[Line]:
    """
    Return the lines of ``metric`` against ``field``: one per combination of the others.

    ``vary``: the sweep's fields and values, in order. Line i's ``samples[k]`` are the
    metric's values (one per seed) at the field's k-th value, ``statuses[k]`` the
    statuses of every run there. ``labels``: how to name the other fields (else by path).
    """
    values = dict(vary)[field]
    position = {canonical(v): k for k, v in enumerate(values)}
    others = [name for name, _ in vary if name != field]
    lines: dict[str, Line] = {}
    for row in rows:
        label = ', '.join(f'{(labels or {}).get(name, name)} = {_short(row.get(name))}'
                          for name in others)
        line = lines.setdefault(label, Line(label, [[] for _ in values],
                                            [Counter() for _ in values]))
        k = position[canonical(row.get(field))]
        line.statuses[k][str(row.get('status'))] += 1
        value = _value(row, metric) if row.get('status') == 'ok' else None
        if value is not None:
            line.samples[k].append(value)
    return list(lines.values())


def pooled(lines: Sequence[Line]) -> Line:
    """Return every line's samples together (the box plot of a panel with many lines)."""
    out = Line('all', [[] for _ in lines[0].samples], [Counter() for _ in lines[0].samples])
    for line in lines:
        for k, (samples, statuses) in enumerate(zip(line.samples, line.statuses)):
            out.samples[k] += samples
            out.statuses[k] += statuses
    return out


def grid_means(rows: Sequence[Mapping[str, Any]], metric: str,
               vary: Sequence[tuple[str, Sequence[Any]]]) -> tuple[list[list[float | None]],
                                                                   list[list[str]]]:
    """Return the seed mean of ``metric`` on a 2-field grid ([second][first]), and why not."""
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


def _cell(value: float) -> str:
    """Return a heat map cell's number: 3 significant digits, whole numbers from 1000 on."""
    return f'{value:.0f}' if abs(value) >= 1000 else f'{value:.3g}'


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _panel(ax: Any, rows: Sequence[Mapping[str, Any]], metric: str, field: str,
           sweep: Sweep) -> None:
    values = dict(sweep.vary)[field]
    xs = [float(v) for v in values] if _numeric(values) else [float(k) for k in range(len(values))]
    lines = series(rows, metric, field, sweep.vary, sweep.labels)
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
        at = [xs[k] for k in have]
        mean = [math.fsum(line.samples[k]) / len(line.samples[k]) for k in have]
        ax.plot(at, mean, '-o', color=colour, ms=4, label=line.label or None)
        if max(len(line.samples[k]) for k in have) > 1:
            ax.fill_between(at, [min(line.samples[k]) for k in have],
                            [max(line.samples[k]) for k in have], color=colour, alpha=0.2,
                            lw=0)
            ax.plot([xs[k] for k in have for _ in line.samples[k]],
                    [v for k in have for v in line.samples[k]], '.', color=colour, ms=3,
                    alpha=0.7)
    for k, x in enumerate(xs):
        if not any(line.samples[k] for line in lines):
            bad = sum((line.statuses[k] for line in lines), Counter())
            ax.annotate(bad.most_common(1)[0][0] if bad else 'no run', (x, 0.5),
                        xycoords=('data', 'axes fraction'), rotation=90, ha='center',
                        va='center', color='tab:red', fontsize=9,
                        bbox={'fc': 'white', 'ec': 'none', 'alpha': 0.8})
    if not _numeric(values):
        ax.set_xticks(xs, [_short(v) for v in values])
    else:
        ax.set_xticks(xs, [_short(v) for v in values], fontsize=8)
    ax.set_xlabel(sweep.label(field))
    ax.set_ylabel(metric)
    ax.grid(True, alpha=0.3)
    if any(line.label for line in lines) and not boxes:
        ax.legend(fontsize=7, loc='best')


def _heat(ax: Any, rows: Sequence[Mapping[str, Any]], metric: str, sweep: Sweep,
          colorbar: str | None = None) -> None:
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
            text = _cell(value) if np.isfinite(value) else why[j][i]
            ax.text(i, j, text, ha='center', va='center', fontsize=7,
                    color=('white' if np.isfinite(value) and value < middle else
                           'black' if np.isfinite(value) else 'tab:red'))
    ax.set_xticks(range(len(xs)), [_short(v) for v in xs], fontsize=8)
    ax.set_yticks(range(len(ys)), [_short(v) for v in ys], fontsize=8)
    ax.set_xlabel(sweep.label(first))
    ax.set_ylabel(sweep.label(second))
    ax.figure.colorbar(image, ax=ax, fraction=0.08, pad=0.03,
                       label=f'{metric} (seed mean)' if colorbar is None else colorbar)


def _title(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> str:
    ok = sum(1 for row in rows if row.get('status') == 'ok')
    spread = (f'{sweep.seeds} seeds: line the mean, band min–max, a dot per seed'
              if sweep.seeds > 1 else '1 seed')
    return f'sweep {sweep.name}: {ok} of {len(rows)} runs ok ({spread})'


def figure_names(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Return the figures to draw: every metric of :func:`metrics`, then ``summary``."""
    if not sweep.fields:
        return []
    drawn = metrics(rows, sweep.fields)
    return drawn + (['summary'] if any(name in drawn for name in SUMMARY) else [])


def render(sweep: Sweep, rows: Sequence[Mapping[str, Any]], name: str) -> bytes:
    """Return the PNG of one figure of :func:`figure_names` (a task a Dask worker can run)."""
    import io

    from matplotlib.figure import Figure

    fields = sweep.fields
    heat = len(fields) == 2
    if name == 'summary':
        panels: list[tuple[str, str | None]] = [(m, None if heat else fields[0])
                                                for m in SUMMARY
                                                if m in metrics(rows, fields)]
        title = _title(sweep, rows)
    else:
        panels = [(name, field) for field in fields] + ([(name, None)] if heat else [])
        title = f'{name} — {_title(sweep, rows)}'
    columns = min(3, len(panels)) if name == 'summary' else len(panels)
    lines = -(-len(panels) // columns)
    fig = Figure(figsize=(4.8 * columns, 3.6 * lines + 0.5), dpi=DPI)
    fig.subplots_adjust(left=0.3 / columns, right=1 - 0.15 / columns,
                        bottom=0.5 / (3.6 * lines + 0.5), top=1 - 0.55 / (3.6 * lines + 0.5),
                        wspace=0.45, hspace=0.45)
    axes = fig.subplots(lines, columns, squeeze=False).ravel()
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    for ax, (metric, field) in zip(axes, panels):
        if field is None:
            _heat(ax, rows, metric, sweep, colorbar='' if name == 'summary' else None)
        else:
            _panel(ax, rows, metric, field, sweep)
        if name == 'summary':
            ax.set_title(metric, fontsize=9)
    fig.suptitle(title, fontsize=10)
    out = io.BytesIO()
    fig.savefig(out, format='png')
    return out.getvalue()


def file_name(name: str) -> str:
    """Return ``<name>.png``, with anything but letters, digits, ``_.-`` replaced."""
    return re.sub(r'[^A-Za-z0-9_.-]+', '_', name) + '.png'


def write_figures(out: Path, figures: Mapping[str, bytes]) -> list[Path]:
    """Replace DIR/figures/*.png by ``figures`` (name → PNG); return the files."""
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob('*.png'):
        old.unlink()
    written = []
    for name, data in figures.items():
        path = out / file_name(name)
        path.write_bytes(data)
        written.append(path)
    return written
