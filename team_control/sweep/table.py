"""
results.csv and results.parquet: one row per run (docs/interface.md, "Sweeps").

Columns, in this order: ``run``, each varied field by its path, ``seed``, ``status``
(``ok``, ``bad input``, ``ill-posed``, ``failed``), ``exit_code``, ``error``, ``wall_s``,
then what the run's metrics.json holds, in its order, read from DIR/runs/<run>/:

- every scalar key (number, boolean, string, null) as is;
- ``<key>_max`` and ``<key>_mean`` of each list of numbers (the per-member lists:
  ``terminal_error``, ``max_speed``, ``stall_time``, …) and of each mapping member →
  number (``tube_entry_time``); a null in it (a member never inside, no speed limit)
  makes both null;
- the scalars of other mappings by dotted name (``cost_terms.control``,
  ``flight.domain_id``), recursively;
- nothing else (``terminal_positions``, ``members``, ``min_pairwise_pair``: see
  metrics.json).

A run without metrics.json (not ``ok``) leaves those cells empty. The CSV writes floats
round-trip exact (``repr``), booleans ``true``/``false``, null as an empty cell, a
non-scalar varied value as JSON; the parquet file (pyarrow) types each column: bool,
int64, float64 or string (a column of mixed kinds: JSON text).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
import csv
import json
import math
from pathlib import Path
from typing import Any

FIXED = ('seed', 'status', 'exit_code', 'error', 'wall_s')


def _scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _stats(values: Sequence[Any]) -> tuple[float | None, float | None]:
    if not values or any(v is None for v in values):
        return None, None
    floats = [float(v) for v in values]
    return max(floats), math.fsum(floats) / len(floats)


def metric_columns(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Return the table's cells of one metrics.json (see the module docstring)."""
    members = set(metrics.get('members') or ())
    out: dict[str, Any] = {}

    def add(prefix: str, value: Any) -> None:
        if _scalar(value):
            out[prefix] = value
        elif isinstance(value, list):
            if value and all(v is None or _number(v) for v in value):
                out[f'{prefix}_max'], out[f'{prefix}_mean'] = _stats(value)
        elif isinstance(value, Mapping):
            if (members and set(value) == members
                    and all(v is None or _number(v) for v in value.values())):
                out[f'{prefix}_max'], out[f'{prefix}_mean'] = _stats(list(value.values()))
                return
            for key, item in value.items():
                add(f'{prefix}.{key}', item)

    for key, value in metrics.items():
        add(str(key), value)
    return out


def columns(fields: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """Return ``run``, the fields, FIXED, then every other key of ``rows`` in first-seen order."""
    head = ['run', *fields, *FIXED]
    seen = dict.fromkeys(head)
    for row in rows:
        for key in row:
            seen.setdefault(key)
    return list(seen)


def _cell(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (int, str)):
        return str(value)
    return json.dumps(value, separators=(', ', ': '))


def write_csv(path: Path, names: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """Write the table as CSV (see the module docstring)."""
    with path.open('w', newline='', encoding='utf-8') as fh:
        writer = csv.writer(fh, lineterminator='\n')
        writer.writerow(names)
        for row in rows:
            writer.writerow([_cell(row.get(name)) for name in names])


def column_type(values: Sequence[Any]) -> str:
    """Return ``bool``, ``int64``, ``float64``, ``string`` or ``json`` for a column."""
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return 'bool'
    if present and all(_number(v) for v in present):
        return 'int64' if all(isinstance(v, int) for v in present) else 'float64'
    if all(isinstance(v, str) for v in present):
        return 'string'
    return 'json'


def write_parquet(path: Path, names: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """Write the table as parquet with pyarrow, each column typed (module docstring)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays, fields = [], []
    for name in names:
        values = [row.get(name) for row in rows]
        kind = column_type(values)
        if kind == 'json':
            values = [None if v is None else json.dumps(v) for v in values]
            kind = 'string'
        elif kind == 'float64':
            values = [None if v is None else float(v) for v in values]
        arrow_type = {'bool': pa.bool_(), 'int64': pa.int64(), 'float64': pa.float64(),
                      'string': pa.string()}[kind]
        arrays.append(pa.array(values, type=arrow_type))
        fields.append(pa.field(name, arrow_type))
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), path)


def read_csv(path: Path) -> list[dict[str, str]]:
    """Return the rows of a results.csv as text cells (for scripts and tests)."""
    with path.open(newline='', encoding='utf-8') as fh:
        return list(csv.DictReader(fh))
