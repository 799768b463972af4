"""
trajectory.csv: a team trajectory as text (docs/interface.md §3).

Header ``t,<name>_x,<name>_y[,<name>_z],<name>_ux,<name>_uy[,<name>_uz],...``:
members in order, for each member its state columns then its control columns.
Plan units, steps + 1 rows; row k holds the state at t_k and the control applied
on [t_k, t_k+1); the last row (t = θ) leaves the control cells empty.

Floats are written with ``repr`` (the shortest text that reads back to the same
double), so ``read_trajectory_csv(write_trajectory_csv(traj))`` is bit-exact.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from team_control.numerics.core.trajectory import Trajectory

_AXES = ('x', 'y', 'z')
_FORBIDDEN = frozenset(',"\r\n')


def member_columns(name: str, n: int) -> list[str]:
    """Return the 2n column names of one member: its state columns, then its control columns."""
    return [f'{name}_{a}' for a in _AXES[:n]] + [f'{name}_u{a}' for a in _AXES[:n]]


def trajectory_header(names: tuple[str, ...] | list[str], n: int) -> list[str]:
    """Return the full header row for members ``names`` in dimension ``n``."""
    if n not in (2, 3):
        raise ValueError(f'dimension must be 2 or 3, got {n}')
    header = ['t']
    for name in names:
        header += member_columns(name, n)
    return header


def _check_trajectory(trajectory: Trajectory) -> None:
    """Raise ValueError if ``trajectory`` cannot be written as specified."""
    t, x, u = np.asarray(trajectory.t), np.asarray(trajectory.x), np.asarray(trajectory.u)
    if t.ndim != 1 or len(t) < 1:
        raise ValueError(f'trajectory.t must be a non-empty 1-D array, got shape {t.shape}')
    if x.ndim != 3 or x.shape[0] != len(t):
        raise ValueError(f'trajectory.x must have shape (steps + 1, m, n) = ({len(t)}, m, n), '
                         f'got {x.shape}')
    m, n = x.shape[1], x.shape[2]
    if n not in (2, 3):
        raise ValueError(f'dimension must be 2 or 3, got {n}')
    if u.shape != (len(t) - 1, m, n):
        raise ValueError(f'trajectory.u must have shape {(len(t) - 1, m, n)}, got {u.shape}')
    names = tuple(trajectory.names)
    if len(names) != m:
        raise ValueError(f'{len(names)} names for {m} members')
    if len(set(names)) != m:
        raise ValueError(f'member names are not unique: {names}')
    for name in names:
        if not name or _FORBIDDEN.intersection(name):
            raise ValueError(f'member name {name!r} cannot be a CSV column prefix')


def write_trajectory_csv(path: str | os.PathLike[str], trajectory: Trajectory) -> None:
    """Write ``trajectory`` to ``path`` in the trajectory.csv format."""
    _check_trajectory(trajectory)
    t = np.asarray(trajectory.t, dtype=float)
    x = np.asarray(trajectory.x, dtype=float)
    u = np.asarray(trajectory.u, dtype=float)
    steps, m, n = len(t) - 1, x.shape[1], x.shape[2]
    # One table of every cell (row k: t_k, then per member n state and n control cells),
    # each float written by repr in one pass; the last row's control cells stay empty.
    table = np.empty((steps + 1, m, 2 * n))
    table[:, :, :n] = x
    table[:-1, :, n:] = u
    table[-1, :, n:] = 0.0
    cells = list(map(float.__repr__, table.reshape(steps + 1, -1).ravel().tolist()))
    width = 2 * n * m
    for i in range(m):
        first = steps * width + 2 * n * i + n
        cells[first:first + n] = [''] * n
    times = list(map(float.__repr__, t.tolist()))
    lines = [','.join(trajectory_header(trajectory.names, n))]
    lines += [','.join([times[k]] + cells[k * width:(k + 1) * width]) for k in range(steps + 1)]
    Path(path).write_text('\n'.join(lines) + '\n', encoding='utf-8')


def _parse_header(header: list[str]) -> tuple[tuple[str, ...], int]:
    """Member names and dimension from a header row; ValueError if it is malformed."""
    if not header or header[0] != 't':
        first = header[0] if header else ''
        raise ValueError(f'trajectory.csv header must start with column "t", got {first!r}')
    rest = header[1:]
    if not rest:
        raise ValueError('trajectory.csv header has no member columns after "t"')
    # n = 3 exactly when the third member column is <name>_z (for n = 2 it is <name>_ux).
    n = 3 if len(rest) >= 3 and rest[2].endswith('_z') else 2
    width = 2 * n
    if len(rest) % width:
        raise ValueError(f'trajectory.csv header has {len(rest)} member columns, '
                         f'not a multiple of {width} (n = {n}: '
                         f'{", ".join(member_columns("<name>", n))})')
    names: list[str] = []
    for i in range(0, len(rest), width):
        block = rest[i:i + width]
        if not block[0].endswith('_x') or len(block[0]) <= 2:
            raise ValueError(f'trajectory.csv header column {i + 2} is {block[0]!r}; '
                             f'expected "<name>_x" (member {len(names) + 1}\'s first column)')
        name = block[0][:-2]
        expected = member_columns(name, n)
        for j, (got, want) in enumerate(zip(block, expected)):
            if got != want:
                raise ValueError(f'trajectory.csv header column {i + j + 2} is {got!r}; '
                                 f'expected {want!r} (member {name!r}, n = {n})')
        if name in names:
            raise ValueError(f'trajectory.csv header names member {name!r} twice')
        names.append(name)
    return tuple(names), n


def read_trajectory_csv(path: str | os.PathLike[str]) -> Trajectory:
    """
    Read a trajectory.csv written by :func:`write_trajectory_csv` (or anyone else).

    Validates the header and every row; raises ValueError naming the line and the
    problem. Member names and the dimension are inferred from the header.
    """
    with open(path, newline='', encoding='utf-8') as f:
        rows = [row for row in csv.reader(f) if row]
    if not rows:
        raise ValueError(f'{path}: empty trajectory.csv (no header)')
    try:
        names, n = _parse_header([c.strip() for c in rows[0]])
    except ValueError as err:
        raise ValueError(f'{path}: {err}') from None
    data = rows[1:]
    if not data:
        raise ValueError(f'{path}: trajectory.csv has a header but no rows')
    m, width = len(names), 1 + 2 * n * len(names)
    steps = len(data) - 1
    t = np.empty(steps + 1)
    x = np.empty((steps + 1, m, n))
    u = np.empty((steps, m, n))
    for k, row in enumerate(data):
        line = k + 2
        if len(row) != width:
            raise ValueError(f'{path}: line {line} has {len(row)} cells, expected {width}')
        last = k == steps
        try:
            t[k] = float(row[0])
            for i in range(m):
                base = 1 + 2 * n * i
                x[k, i] = [float(c) for c in row[base:base + n]]
                ctrl = row[base + n:base + 2 * n]
                if last:
                    if any(c.strip() for c in ctrl):
                        raise ValueError(f'the last row (t = θ) must leave the control cells '
                                         f'empty, member {names[i]!r} has {ctrl}')
                else:
                    u[k, i] = [float(c) for c in ctrl]
        except ValueError as err:
            raise ValueError(f'{path}: line {line}: {err}') from None
    if steps and not np.all(np.diff(t) > 0):
        bad = int(np.argmax(~(np.diff(t) > 0)))
        raise ValueError(f'{path}: line {bad + 3}: time {t[bad + 1]!r} does not increase '
                         f'(previous {t[bad]!r})')
    return Trajectory(t=t, x=x, u=u, names=names)
