"""
The sweep file (docs/interface.md, "Sweeps"), read and checked.

.. code-block:: yaml

    scenario: base.yaml          # the base scenario, relative to the sweep file
    run: simulate                # simulate (default) | fly
    vary:                        # a grid: every combination of the values, in file order
      safety.rate: [0.25, 0.5, 1.0]
      members[0].beta: [1.0, 2.0]
    seeds: 3                     # each grid point with seeds 0..2
    jitter: {start: 0.01}        # each member's start moved by up to this, per seed
    set:                         # ours: changes to the base made before the grid's
      kappa: [[uav1, uav2, 1.03], [uav1, uav3, 1.05], [uav2, uav3, 1.0]]
    labels:                      # ours: how the figures name a varied field
      kappa[0][2]: κ12

A field path is the scenario loader's (``members[1].start``, ``kappa[0][2]``,
``wind.gusts.intensity``): keys joined by dots, list indices in brackets. Every path of
``vary`` and ``set`` must lead into the base scenario (``set`` applied first: a varied
path may lead into what ``set`` gave, not replace it): a list index that is not there, a
key below a number, or a path inside another varied one is refused here, once, and not
as a failed row per run. A key that is not in the base is added (``wind.gusts.seed``
needs no ``wind`` block in the base); whether the result is a valid scenario is the
scenario loader's to say, run by run (a row ``bad input``). The seed of ``wind.gusts``
is the run's and cannot be varied or set.

Every problem is a :class:`~team_control.errors.ScenarioError` naming the field of the
sweep file (``vary.members[5].beta: ...``): one line, exit status 2.
"""

from __future__ import annotations

from collections.abc import Mapping
import copy
from dataclasses import dataclass, field
import difflib
import json
import math
from pathlib import Path
import re
from typing import Any

from team_control.errors import ScenarioError

RUN_KINDS = ('simulate', 'fly')
"""What each run is: the offline closed loop, or a flight of every node as a process."""

KEYS = ('scenario', 'run', 'vary', 'seeds', 'jitter', 'set', 'labels')
SEED_PATH: tuple[str | int, ...] = ('wind', 'gusts', 'seed')
"""The run's seed goes here when the scenario has gusts."""

Step = str | int
_PATH = re.compile(r'[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*)*')
_STEP = re.compile(r'([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]')


@dataclass(frozen=True)
class Sweep:
    """A checked sweep file: the base scenario (with ``set`` applied) and the grid."""

    source: Path
    scenario: Path
    base: dict[str, Any]
    run: str = 'simulate'
    vary: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    seeds: int = 1
    jitter_start: float = 0.0
    labels: dict[str, str] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """Return the sweep's name: its file's stem."""
        return self.source.stem

    @property
    def fields(self) -> tuple[str, ...]:
        """Return the varied field paths, in file order."""
        return tuple(path for path, _ in self.vary)

    def label(self, path: str) -> str:
        """Return how the figures name a varied field (``labels``, else its path)."""
        return self.labels.get(path, path)


def parse_path(text: str, where: str) -> tuple[Step, ...]:
    """Split ``members[0].beta`` into ('members', 0, 'beta'); ScenarioError at ``where``."""
    if not _PATH.fullmatch(text):
        raise ScenarioError(where, f'{text!r} is not a field path (keys joined by dots, list '
                                   'indices in brackets, e.g. members[0].beta, kappa[0][2])')
    return tuple(match.group(1) if match.group(1) else int(match.group(2))
                 for match in _STEP.finditer(text))


def path_text(steps: tuple[Step, ...]) -> str:
    """Write ('members', 0, 'beta') as ``members[0].beta``."""
    out = ''
    for step in steps:
        out += f'[{step}]' if isinstance(step, int) else (f'.{step}' if out else step)
    return out


def check_path(data: Any, steps: tuple[Step, ...], where: str) -> None:
    """Refuse a path that cannot lead into ``data`` (a missing index, a key below a number)."""
    node = data
    for k, step in enumerate(steps):
        here = path_text(steps[:k]) or 'the scenario'
        if isinstance(step, int):
            if not isinstance(node, list):
                raise ScenarioError(where, f'{here} is {_kind(node)}, not a list: no [{step}]')
            if step >= len(node):
                raise ScenarioError(where, f'{here} has {len(node)} entries: no [{step}]')
            node = node[step]
        else:
            if node is None:
                return          # an absent block: set_path creates it
            if not isinstance(node, Mapping):
                raise ScenarioError(where, f'{here} is {_kind(node)}, not a mapping: no '
                                           f'key {step!r}')
            if step not in node:
                if any(isinstance(rest, int) for rest in steps[k + 1:]):
                    raise ScenarioError(where, f'{here} has no key {step!r}, so no list '
                                               'below it to index')
                return
            node = node[step]


def set_path(data: dict[str, Any], steps: tuple[Step, ...], value: Any) -> None:
    """Set ``value`` at ``steps`` in ``data`` (in place), adding the mappings on the way."""
    node: Any = data
    for step, after in zip(steps[:-1], steps[1:]):
        if isinstance(step, str) and node.get(step) is None:
            node[step] = {}
        node = node[step]
        if isinstance(after, str) and node is None:
            raise ScenarioError(path_text(steps), 'no mapping to set a key in')
    node[steps[-1]] = value


def _kind(value: Any) -> str:
    if value is None:
        return 'null'
    if isinstance(value, bool):
        return 'a boolean'
    if isinstance(value, (int, float)):
        return f'a number ({value!r})'
    if isinstance(value, str):
        return f'a string ({value!r})'
    if isinstance(value, list):
        return 'a list'
    if isinstance(value, Mapping):
        return 'a mapping'
    return type(value).__name__


def _unknown(key: Any, where: str, allowed: tuple[str, ...]) -> ScenarioError:
    text = 'unknown key'
    if isinstance(key, str):
        close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
        if close:
            text += f" (did you mean '{close[0]}'?)"
    return ScenarioError(f'{where}{key}', text + '; expected one of: ' + ', '.join(allowed))


def canonical(value: Any) -> str:
    """JSON text of a YAML value, the same for equal values (keys sorted)."""
    return json.dumps(value, sort_keys=True, separators=(',', ':'), default=str)


def _seeds(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ScenarioError('seeds', f'expected an integer ≥ 1 (seeds 0 .. seeds−1 of each '
                                     f'grid point), got {_kind(value)}')
    return value


def _jitter(value: Any) -> float:
    if not isinstance(value, Mapping):
        raise ScenarioError('jitter', 'expected a mapping {start: distance}, got '
                                      f'{_kind(value)}')
    for key in value:
        if key != 'start':
            raise _unknown(key, 'jitter.', ('start',))
    if 'start' not in value:
        raise ScenarioError('jitter.start', 'required key missing (the largest distance a '
                                            "member's start moves, plan units)")
    start = value['start']
    if (isinstance(start, bool) or not isinstance(start, (int, float))
            or not math.isfinite(start) or start < 0):
        raise ScenarioError('jitter.start', f'expected a number ≥ 0 (plan units), got '
                                            f'{_kind(start)}')
    return float(start)


def _paths(value: Any, where: str) -> dict[str, tuple[Step, ...]]:
    if not isinstance(value, Mapping):
        raise ScenarioError(where, f'expected a mapping of field paths, got {_kind(value)}')
    out = {}
    for key in value:
        if not isinstance(key, str):
            raise ScenarioError(f'{where}.{key!r}', 'a field path is a string')
        out[key] = parse_path(key, f'{where}.{key}')
    return out


def _nested(steps: dict[str, tuple[Step, ...]], where: str) -> None:
    """Refuse a path that lies inside another (``safety`` and ``safety.rate``)."""
    for a, first in steps.items():
        for b, second in steps.items():
            if a != b and second[:len(first)] == first:
                raise ScenarioError(f'{where}.{b}', f'lies inside {a}, which is also given')


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file (ScenarioError naming the sweep file's field)."""
    from team_control.scenario_loader import read_yaml_file

    source, data = read_yaml_file(path)
    if not isinstance(data, Mapping):
        raise ScenarioError('(file)', f'expected a mapping with keys {", ".join(KEYS)}, got '
                                      f'{_kind(data)}')
    for key in data:
        if key not in KEYS:
            raise _unknown(key, '', KEYS)
    if 'scenario' not in data:
        raise ScenarioError('scenario', 'required key missing (the base scenario file, '
                                        'relative to the sweep file)')
    name = data['scenario']
    if not isinstance(name, str) or not name:
        raise ScenarioError('scenario', f'expected a file name, got {_kind(name)}')
    scenario = Path(name) if name.startswith('package://') or Path(name).is_absolute() \
        else source.parent / name
    try:
        scenario_path, base = read_yaml_file(scenario)
    except ScenarioError as error:
        raise ScenarioError('scenario', f'{scenario}: {error}') from None
    if not isinstance(base, dict):
        raise ScenarioError('scenario', f'{scenario}: expected a scenario mapping, got '
                                        f'{_kind(base)}')
    run = data.get('run', 'simulate')
    if run not in RUN_KINDS:
        raise ScenarioError('run', f'expected one of {", ".join(RUN_KINDS)}, got {_kind(run)}')

    base = copy.deepcopy(base)
    changes = _paths(data.get('set') or {}, 'set')
    _nested(changes, 'set')
    for key, steps in changes.items():
        _no_seed(steps, f'set.{key}')
        check_path(base, steps, f'set.{key}')
        set_path(base, steps, copy.deepcopy(data['set'][key]))

    raw_vary = data.get('vary') or {}
    varied = _paths(raw_vary, 'vary')
    _nested(varied, 'vary')
    vary = []
    for key, steps in varied.items():
        where = f'vary.{key}'
        _no_seed(steps, where)
        for other, other_steps in changes.items():
            if other_steps[:len(steps)] == steps:      # vary would undo set (inside: fine)
                raise ScenarioError(where, f'replaces set.{other}: vary it instead')
        check_path(base, steps, where)
        values = raw_vary[key]
        if not isinstance(values, list) or not values:
            raise ScenarioError(where, f'expected a non-empty list of values, got {_kind(values)}')
        seen: dict[str, int] = {}
        for i, value in enumerate(values):
            text = canonical(value)
            if text in seen:
                raise ScenarioError(f'{where}[{i}]',
                                    f'{text} is given twice (also [{seen[text]}])')
            seen[text] = i
        vary.append((key, tuple(values)))

    labels = data.get('labels') or {}
    if not isinstance(labels, Mapping):
        raise ScenarioError('labels', f'expected a mapping of varied field → text, got '
                                      f'{_kind(labels)}')
    for key, text in labels.items():
        if key not in varied:
            raise ScenarioError(f'labels.{key}', 'not a field of vary')
        if not isinstance(text, str):
            raise ScenarioError(f'labels.{key}', f'expected a text, got {_kind(text)}')

    return Sweep(source=source, scenario=scenario_path, base=base, run=run, vary=tuple(vary),
                 seeds=_seeds(data.get('seeds', 1)),
                 jitter_start=_jitter(data['jitter']) if data.get('jitter') is not None else 0.0,
                 labels=dict(labels))


def _no_seed(steps: tuple[Step, ...], where: str) -> None:
    if steps[:len(SEED_PATH)] == SEED_PATH:
        raise ScenarioError(where, "the seed of wind.gusts is the run's (seeds: 0 .. seeds−1)")
