"""
Read and validate a scenario file (docs/interface.md §2) into a :class:`Scenario`.

Pure Python (PyYAML + numpy); never imports rclpy. Every field is checked and the
first problem found, walking the file top to bottom, is raised as a
:class:`ScenarioError` whose text is one line ``<field path>: <what is wrong>``,
e.g. ``members[1].start: expected 2 numbers (dimension is 2), got 3``.
Field paths look like ``horizon.steps``, ``members[1].start``, ``kappa[0][2]``,
``ellipsoid.knots[1].shape``; ``yaml`` is used for YAML syntax errors and ``(file)``
for a file that cannot be read, is empty or is not a mapping.

Rules, besides "every key known, every required key present":

* numbers are YAML ints or floats, never booleans, strings or null, and must be
  finite (``.nan``/``.inf`` are rejected). Note that YAML 1.1 reads ``1e-3`` (no
  ``.`` in the mantissa) as a *string*; the error message says to write ``0.001``.
* ``name``: ``[A-Za-z0-9_.-]+`` (it is used as a file name); ``dimension``: 2 or 3;
  ``horizon``: ``theta > t0``, ``steps`` an integer ≥ 1; ``omega > 0``;
  ``min_separation ≥ 0``; ``method``: ``exact`` (default) or ``euler``; ``planner_path``:
  one of ``auto`` (default), ``dense``, ``per_axis``, ``modal``, ``per_axis_modal``, ``uniform``.
* ``members``: at least one mapping ``{name, start, target, beta}``; names are ROS
  names ``[a-z][a-z0-9_]*`` without ``__`` or a trailing ``_``, unique, and not
  ``team`` (reserved for the ``/team/*`` topics); ``start``/``target`` have
  ``dimension`` numbers; ``beta ≥ 0``; optional ``max_speed > 0`` (this member's
  P_i radius, overriding ``safety.max_speed``).
* ``kappa``: an m × m matrix, symmetric (to 1e-12 absolute), zero diagonal, entries
  ≥ 0; or a list of ``[name, name, value]`` pairs (members, two different ones, each
  pair at most once in either order, value ≥ 0; absent pairs are 0; ``[]`` means no
  interaction). It is a pair list when some entry is a list whose first item is a
  string. **Extension** (ours): ``{uniform: value}`` (value ≥ 0) gives every pair the
  same κ; it is the same matrix, held in O(m) memory
  (:func:`team_control.scenario.uniform_kappa_matrix`), so a team of 10 000 never
  spells out (or allocates) 10⁸ entries.
* shapes (Q, M, D matrices) are ``dimension`` × ``dimension``, symmetric to
  1e-12 · max|entry| and positive definite (Cholesky); they are stored exactly
  symmetric, (S + Sᵀ)/2.
* ``ellipsoid.mode: waypoints``: ``knots`` (≥ 1 mapping ``{t, center, shape}``) with
  strictly increasing ``t`` that cover the horizon (first ``t ≤ t0``, last
  ``t ≥ theta``; so in practice at least two knots).
  **Extension** (ours; docs/interface.md §2): a waypoint tube may also give
  ``target_center``, ``target_shape`` and ``sigma`` (all three or none; they become
  ``WaypointTubeSpec.target``, the target set M_σ, for reporting only) and
  ``bounds`` (reported, never enforced).
* ``ellipsoid.mode: optimal``: ``center``, ``shape``, ``target_center``,
  ``target_shape`` and ``sigma > 0`` required; ``A``, ``B``, ``C``, ``T`` optional
  n × n matrices (defaults 0, I, I, 0; ``B`` must be invertible); ``weights``
  optional ``{alpha1, alpha2 > 0; beta1, beta2 ≥ 0; D_center, D_shape}`` (defaults
  1, 1, 0, 0, 100·I, 100·I), where a D is a positive number d (meaning d·I) or an
  SPD matrix; ``bounds`` optional.
* ``ellipsoid.mode: constrained`` (docs/interface.md §2.1): the keys of mode optimal
  (``C`` must be invertible too: the centre path is the transcription's variable) plus
  ``intervals`` (an integer, 1 ≤ intervals ≤ horizon.steps; default min(100, steps)),
  ``volume_measure`` (``frobenius``, the default, or ``trace``), ``min_eig`` (> 0,
  default 0.001, below the smallest eigenvalue of ``shape``) and ``terminal``
  (``hard``, the default, or ``soft``). What no tube can satisfy is refused here with
  the bound's field: Q(t0) = ``shape`` outside λ₋² ≤ [Q, Q] ≤ λ₊² (or the same on
  tr Q), and, with ``terminal: hard``, a target set M_σ that holds no shape within
  those bounds. The spec carries a copy of ``obstacles`` and, with ``safety.filter:
  barrier``, the team's limits (slowest max_speed, m, γ).
* ``bounds``: any of ``mu``, ``upsilon``, ``lambda_minus``, ``lambda_plus``, each
  > 0, and ``lambda_plus > lambda_minus`` when both are given.
* ``obstacles`` (optional, top level, docs/interface.md §2.1): a list of mappings
  ``{name, kind, center, radius | shape, velocity, clearance}``; ``name`` a non-empty
  string of letters, digits, ``_``, ``-`` and ``.``, unique; ``kind`` ``sphere``
  (needs ``radius > 0``, no ``shape``) or ``ellipsoid`` (needs an SPD ``shape``, no
  ``radius``); ``center`` (at t0) and optional ``velocity`` (default 0) have
  ``dimension`` numbers; ``clearance ≥ 0`` (default 0). ``[]`` means none.
* ``flight`` (optional): ``time_scale > 0``, ``length_scale > 0``, ``altitude``
  finite, ``backend`` ``kinematic`` (default) or ``mujoco``, ``quadrotor`` a mapping of
  :class:`team_control.scenario.Quadrotor` fields (each > 0; ``inertia`` three numbers
  > 0, ``timestep`` ≤ 0.002, ``max_tilt`` < π/2); defaults from
  :class:`team_control.scenario.Flight`.
* ``safety`` (optional, docs/interface.md §2.1): a mapping ``{filter, max_speed, rate,
  deadlock}``, all optional: ``filter`` ``barrier`` (the default once the block is
  given) or ``none``; ``max_speed > 0`` (default unbounded); ``0 < rate ≤ 1``
  (default 1); ``deadlock`` ``on_time`` (default), ``roundabout``, ``catch_up``,
  ``right_hand`` or ``none``. With ``filter: barrier`` every member needs a speed limit:
  ``safety.max_speed`` is required unless every member gives its own ``max_speed``. A
  file without the block gets ``Safety()`` (filter ``none``, ``declared`` False); with
  it, ``declared`` is True.
* ``vehicle`` (optional, docs/interface.md §2.1; SI units): a mapping of any of
  ``velocity_time_constant`` (≥ 0 s), ``max_acceleration`` (> 0 m/s², or null: what τ
  and max_speed imply; needs ``velocity_time_constant > 0``), ``command_latency`` and
  ``pose_latency`` (≥ 0 s), ``max_disturbance`` (≥ 0 m/s) and ``max_tracking_error``
  (≥ 0 m, or null: derived). ``members[i].vehicle`` takes the same keys and overrides
  the top-level block key by key for that member; the merged block is checked, with the
  path of the key that set the offending value. Without any block a member's vehicle
  is kinematic (``Vehicle()``, all zeros), except with ``flight.backend: mujoco``:
  there every member's vehicle is derived from ``flight.quadrotor``
  (numerics/safety/quadrotor_vehicle.py) and the keys given replace the derived values; a
  latency is refused (the quadrotors fly in lockstep).

A mapping with the same key twice is rejected (PyYAML would silently keep the
last one); this is the only thing the loader does beyond ``yaml.safe_load``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
import difflib
import math
from pathlib import Path
import re
from typing import Any

import numpy as np
from team_control.contract.names import MEMBER_NAME, RESERVED_MEMBER_NAMES
from team_control.errors import ScenarioError
from team_control.scenario import (Bounds, ConstrainedTubeSpec, DEADLOCK_RULES, Dynamics, Flight,
                                   FLIGHT_BACKENDS, Gusts, Horizon, Knot, Member, METHODS,
                                   Obstacle, OBSTACLE_KINDS, OptimalTubeSpec, PLANNER_PATHS,
                                   Quadrotor, Safety, SAFETY_FILTERS, Scenario, TargetSet,
                                   TeamLimits, TERMINAL_MODES, TubeWeights, uniform_kappa_matrix,
                                   Vehicle, VEHICLE_KEYS, VOLUME_MEASURES, WaypointTubeSpec,
                                   WindSpec)
import yaml

__all__ = ['ScenarioError', 'load_scenario', 'scenario_from_dict', 'scenario_from_text']

MODES = ('waypoints', 'optimal', 'constrained')
OBSTACLE_NAME = re.compile(r'[A-Za-z0-9_.-]+')
DEFAULT_INTERVALS = 100
SCENARIO_NAME = re.compile(r'[A-Za-z0-9_.-]+')
KAPPA_SYMMETRY_TOL = 1e-12
SHAPE_SYMMETRY_RTOL = 1e-12
B_MAX_CONDITION = 1e12


# --------------------------------------------------------------------------- reading

_BASE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
"""libyaml's C parser when PyYAML has it (about 10× faster on a large team's file), else
the pure-Python one; both are the safe loader."""


class _Loader(_BASE_LOADER):  # type: ignore[misc,valid-type]
    """The safe loader (C when present) that rejects a mapping holding the same key twice."""


def _construct_mapping(loader: _Loader, node: yaml.MappingNode,
                       deep: bool = False) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            continue  # the base constructor reports unhashable keys
        if key in seen:
            mark = key_node.start_mark
            raise ScenarioError(
                'yaml', f'line {mark.line + 1}, column {mark.column + 1}: duplicate key {key!r} '
                f'(already given on line {seen[key] + 1})')
        seen[key] = key_node.start_mark.line
    mapping: dict[Any, Any] = yaml.constructor.SafeConstructor.construct_mapping(
        loader, node, deep=deep)
    return mapping


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _parse_yaml(text: str) -> Any:
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - a safe loader
    except yaml.MarkedYAMLError as error:
        where = ''
        mark = error.problem_mark or error.context_mark
        if mark is not None:
            where = f'line {mark.line + 1}, column {mark.column + 1}: '
        what = error.problem or error.context or 'invalid YAML'
        if error.context and error.problem:
            what = f'{error.problem} ({error.context})'
        raise ScenarioError('yaml', f'{where}{what}') from None
    except yaml.YAMLError as error:
        raise ScenarioError('yaml', str(error)) from None


def resolve_scenario_path(path: str | Path) -> Path:
    """Return ``path``, with ``package://<package>/<file>`` resolved through the ament index."""
    text = str(path)
    if not text.startswith('package://'):
        return Path(path)
    package, _, rest = text[len('package://'):].partition('/')
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(package)) / rest
    except (ImportError, LookupError, ValueError):
        raise ScenarioError('(file)', f'cannot resolve {text}: package {package!r} is not in '
                            'the ament index (is AMENT_PREFIX_PATH set?)') from None


def load_scenario(path: str | Path) -> Scenario:
    """
    Read, validate and return the scenario in ``path`` (raises :class:`ScenarioError`).

    ``package://<package>/<file>`` names a file in an installed package's share
    directory, found through the ament index (as ROS params files name them).
    """
    path, text = read_scenario_text(path)
    return scenario_from_text(text, source=path)


def read_yaml_file(path: str | Path) -> tuple[Path, Any]:
    """
    Return the resolved path of a YAML file and what it holds, parsed but not validated.

    The reading of :func:`load_scenario` (``package://``, a mapping holding a key twice
    refused, ScenarioError ``yaml`` / ``(file)``), for files that are not scenarios yet:
    a sweep file, and the base scenario it edits (team_control/sweep).
    """
    path, text = read_scenario_text(path)
    return path, _parse_yaml(text)


def read_scenario_text(path: str | Path) -> tuple[Path, str]:
    """Return the resolved path of a scenario file and its text (raises ScenarioError)."""
    path = resolve_scenario_path(path)
    try:
        return path, path.read_text(encoding='utf-8')
    except UnicodeDecodeError as error:
        raise ScenarioError('(file)',
                            f'not UTF-8 text ({error.reason} at byte {error.start})') from None
    except OSError as error:
        raise ScenarioError('(file)', f'cannot read the file: {error.strerror or error}') from None


def scenario_from_text(text: str, source: str | Path | None = None) -> Scenario:
    """
    Validate the text of a scenario file (e.g. the copy a flight bag keeps).

    The same checks as :func:`load_scenario`, duplicate keys included; ``source`` is
    only recorded in the result.
    """
    data = _parse_yaml(text)
    if data is None:
        raise ScenarioError('(file)', 'the file is empty (expected a scenario mapping with keys '
                            + ', '.join(_TOP_REQUIRED) + ')')
    return scenario_from_dict(data, source=source)


def scenario_from_dict(data: Mapping[str, Any], source: str | Path | None = None) -> Scenario:
    """Validate an already parsed scenario mapping (e.g. from ``yaml.safe_load``)."""
    if not isinstance(data, Mapping):
        raise ScenarioError('(file)', f'expected a mapping of scenario keys at the top level '
                            f'({", ".join(_TOP_REQUIRED)}), got {_kind(data)}')
    top = _top_section(data)
    top.walk()
    vehicle, members = _vehicles(top)
    return Scenario(
        name=top.get('name'),
        dimension=top.get('dimension'),
        horizon=top.get('horizon'),
        omega=top.get('omega'),
        min_separation=top.get('min_separation'),
        members=members,
        vehicle=vehicle,
        kappa=top.get('kappa'),
        ellipsoid=top.get('ellipsoid'),
        flight=top.get('flight', Flight()),
        method=top.get('method', 'exact'),
        safety=top.get('safety', Safety()),
        source=None if source is None else Path(source),
        obstacles=top.get('obstacles', ()),
        planner_path=top.get('planner_path', 'auto'),
        **_world_model(top),
    )


# --------------------------------------------------------------------------- sections

_MISSING = object()
Validator = Callable[[Any, str], Any]


class _Section:
    """
    One mapping of the file: its known fields, validated lazily and in file order.

    ``fields`` maps key → (validator(value, path), description). ``get`` validates a
    key on first use (so a field may depend on another one, e.g. ``members`` on
    ``dimension``); ``walk`` visits the keys in file order, rejecting unknown ones,
    then demands the required keys that were never given.
    """

    def __init__(self, data: Mapping[str, Any], path: str,
                 fields: dict[str, tuple[Validator, str]],
                 required: Iterable[str], context: str = '') -> None:
        self.data = data
        self.path = path
        self.fields = fields
        self.required = tuple(required)
        self.context = context
        self._cache: dict[str, Any] = {}

    def key_path(self, key: Any) -> str:
        name = key if isinstance(key, str) else repr(key)
        return f'{self.path}.{name}' if self.path else str(name)

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, default: Any = _MISSING) -> Any:
        if key in self._cache:
            return self._cache[key]
        if key not in self.data:
            if key in self.required or default is _MISSING:
                raise ScenarioError(self.key_path(key),
                                    f'required key missing ({self.fields[key][1]})')
            return default
        validator = self.fields[key][0]
        value = validator(self.data[key], self.key_path(key))
        self._cache[key] = value
        return value

    def walk(self) -> None:
        for key in self.data:
            if key not in self.fields:
                raise ScenarioError(self.key_path(key), self._unknown(key))
            self.get(key)
        for key in self.required:
            self.get(key)

    def _unknown(self, key: Any) -> str:
        allowed = list(self.fields)
        text = f'unknown key{self.context}'
        if isinstance(key, str):
            lowered = {name.lower(): name for name in allowed}
            close = difflib.get_close_matches(key.lower(), list(lowered), n=1, cutoff=0.6)
            if close:
                text += f" (did you mean '{lowered[close[0]]}'?)"
        else:
            text += f' {key!r}'
        return text + '; expected one of: ' + ', '.join(allowed)


def _mapping(value: Any, path: str, what: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ScenarioError(path, f'expected a mapping {what}, got {_kind(value)}')
    return value


# --------------------------------------------------------------------------- scalars

def _kind(value: Any) -> str:
    """Describe a parsed YAML value in a few words, for error messages."""
    if value is None:
        return 'nothing (null)'
    if isinstance(value, bool):
        return f'the boolean {str(value).lower()}'
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + '...'
        return f'the string {shown!r}'
    if isinstance(value, Mapping):
        return 'a mapping'
    if isinstance(value, list):
        return f'a list of {len(value)}'
    if isinstance(value, (int, float)):
        return repr(value)
    return f'a {type(value).__name__} ({value})'


_YAML11_TEXT_NUMBER = re.compile(r'[-+]?[0-9]+[eE][-+]?[0-9]+')


def _string_hint(value: str) -> str:
    """Explain why a string that looks like a number is not one."""
    try:
        number = float(value)
    except ValueError:
        return ''
    if not math.isfinite(number):
        return ' (numbers must be finite)'
    if _YAML11_TEXT_NUMBER.fullmatch(value.strip()):
        return (f' (YAML reads {value} as text because its mantissa has no "."; '
                f'write {number!r})')
    return ' (a quoted number is text: remove the quotes)'


def _number(value: Any, path: str, role: str = '', expected: str = '') -> float:
    """Return a finite int or float (never a bool or a string) as a float."""
    expected = expected or ('a finite number' + (f' ({role})' if role else ''))
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = _string_hint(value) if isinstance(value, str) else ''
        raise ScenarioError(path, f'expected {expected}, got {_kind(value)}{hint}')
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise ScenarioError(path, f'expected {expected}, got {_kind(value)}')
    return number


def _bounded(gt: float | None = None, ge: float | None = None, role: str = '',
             le: float | None = None) -> Validator:
    """Make a validator of a finite number that is > gt or ≥ ge (and ≤ le if given)."""
    def check(value: Any, path: str) -> float:
        number = _number(value, path, role)
        about = f' ({role})' if role else ''
        if gt is not None and not number > gt:
            raise ScenarioError(path, f'must be > {gt:g}{about}, got {_kind(value)}')
        if ge is not None and not number >= ge:
            raise ScenarioError(path, f'must be ≥ {ge:g}{about}, got {_kind(value)}')
        if le is not None and not number <= le:
            raise ScenarioError(path, f'must be ≤ {le:g}{about}, got {_kind(value)}')
        return number
    return check


def _integer(value: Any, path: str, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        hint = ''
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            hint = f' (write {int(value)} without a decimal point)'
        elif isinstance(value, str):
            hint = _string_hint(value)
        raise ScenarioError(path, f'expected {what}, got {_kind(value)}{hint}')
    return value


def _choice(choices: tuple[str, ...], what: str) -> Validator:
    def check(value: Any, path: str) -> str:
        listed = ', '.join(repr(c) for c in choices)
        if not isinstance(value, str):
            raise ScenarioError(path, f'expected {what}: one of {listed}, got {_kind(value)}')
        if value not in choices:
            close = difflib.get_close_matches(value.lower(), list(choices), n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else ''
            raise ScenarioError(path, f'unknown {what} {value!r}{hint}; expected one of {listed}')
        return value
    return check


# --------------------------------------------------------------------------- arrays

def _vector(value: Any, path: str, n: int, what: str = 'numbers') -> np.ndarray:
    if not isinstance(value, list):
        raise ScenarioError(path, f'expected a list of {n} {what} (dimension is {n}), '
                            f'got {_kind(value)}')
    if len(value) != n:
        raise ScenarioError(path, f'expected {n} {what} (dimension is {n}), got {len(value)}')
    return np.array([_number(x, f'{path}[{i}]') for i, x in enumerate(value)], dtype=float)


def _matrix(value: Any, path: str, n: int) -> np.ndarray:
    expected = f'a {n} x {n} matrix (dimension is {n}), a list of {n} rows of {n} numbers'
    if not isinstance(value, list):
        raise ScenarioError(path, f'expected {expected}, got {_kind(value)}')
    if len(value) != n:
        raise ScenarioError(path, f'expected {expected}, got {len(value)} rows')
    rows = []
    for i, row in enumerate(value):
        row_path = f'{path}[{i}]'
        if not isinstance(row, list):
            raise ScenarioError(row_path, f'expected a row of {n} numbers (dimension is {n}), '
                                f'got {_kind(row)}')
        if len(row) != n:
            raise ScenarioError(row_path, f'expected a row of {n} numbers (dimension is {n}), '
                                f'got {len(row)}')
        rows.append([_number(x, f'{row_path}[{j}]') for j, x in enumerate(row)])
    return np.array(rows, dtype=float)


def _spd(value: Any, path: str, n: int) -> np.ndarray:
    """Check an n × n symmetric positive definite matrix; return it exactly symmetric."""
    S: np.ndarray = _matrix(value, path, n)
    scale = float(np.max(np.abs(S)))
    for i in range(n):
        for j in range(i):
            if abs(S[i, j] - S[j, i]) > SHAPE_SYMMETRY_RTOL * scale:
                raise ScenarioError(
                    f'{path}[{i}][{j}]',
                    f'the matrix must be symmetric: [{i}][{j}] = {float(S[i, j])!r} but '
                    f'[{j}][{i}] = {float(S[j, i])!r}')
    S = (S + S.T) / 2
    try:
        np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(S)
        listed = ', '.join(f'{e:.6g}' for e in eig)
        raise ScenarioError(path, f'must be positive definite, but its smallest eigenvalue is '
                            f'{eig[0]:.6g} (eigenvalues {listed})') from None
    return S


def _spd_or_scalar(value: Any, path: str, n: int) -> np.ndarray:
    """Check a positive number d (meaning d·I) or an n × n SPD matrix."""
    if isinstance(value, list):
        return _spd(value, path, n)
    d = _number(value, path, expected=f'a number d > 0 (meaning d·I) or a {n} x {n} SPD matrix')
    if not d > 0:
        raise ScenarioError(path, f'must be > 0 (a number d means d·I), got {_kind(value)}')
    return d * np.eye(n)


# --------------------------------------------------------------------------- top level

_TOP_REQUIRED = ('name', 'dimension', 'horizon', 'omega', 'min_separation', 'members', 'kappa',
                 'ellipsoid')


def _top_section(data: Mapping[str, Any]) -> _Section:
    """Make the top-level section; its validators reach other top-level fields through it."""
    top: _Section

    def name(value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise ScenarioError(path, f'expected a string, got {_kind(value)}')
        if not SCENARIO_NAME.fullmatch(value) or value in ('.', '..'):
            raise ScenarioError(path, f'{value!r} is not a valid scenario name: use only letters, '
                                'digits, "_", "." and "-" (it is used as a file name)')
        return value

    def dimension(value: Any, path: str) -> int:
        d = _integer(value, path, 'the integer 2 or 3')
        if d not in (2, 3):
            raise ScenarioError(path, f'expected 2 or 3, got {d}')
        return d

    def members(value: Any, path: str) -> tuple[Member, ...]:
        return _members(value, path, top.get('dimension'))

    def kappa(value: Any, path: str) -> np.ndarray:
        return _kappa(value, path, top.get('members'))

    def ellipsoid(value: Any,
                  path: str) -> WaypointTubeSpec | OptimalTubeSpec | ConstrainedTubeSpec:
        return _ellipsoid(value, path, lambda: top.get('dimension'), lambda: top.get('horizon'),
                          lambda: _world(top))

    def obstacles(value: Any, path: str) -> tuple[Obstacle, ...]:
        return _obstacles(value, path, top.get('dimension'))

    def safety(value: Any, path: str) -> Safety:
        return _safety(value, path, lambda: top.get('members'))

    def dynamics(value: Any, path: str) -> Dynamics:
        return _dynamics(value, path, top.get('dimension'), top.get('horizon'))

    def wind(value: Any, path: str) -> WindSpec:
        return _wind(value, path, top.get('dimension'), top.get('horizon'), top.get('members'))

    fields: dict[str, tuple[Validator, str]] = {
        'name': (name, 'the scenario name: letters, digits, "_", "." and "-"'),
        'dimension': (dimension, '2 or 3'),
        'horizon': (_horizon, 'a mapping {t0, theta, steps}'),
        'omega': (_bounded(gt=0, role='the control weight omega'), 'the control weight omega > 0'),
        'min_separation': (_bounded(ge=0, role='the separation gamma'),
                           'the separation gamma ≥ 0 of eq 13'),
        'members': (members, 'a list of {name, start, target, beta}'),
        'kappa': (kappa, 'an m x m matrix, a list of [name, name, value] pairs or '
                  '{uniform: value}'),
        'ellipsoid': (ellipsoid, "a mapping with 'mode: waypoints', 'mode: optimal' or "
                      "'mode: constrained'"),
        'flight': (_flight, 'a mapping {time_scale, length_scale, altitude, backend, '
                   'quadrotor}'),
        'method': (_choice(METHODS, 'method'), ' or '.join(METHODS)),
        'planner_path': (_choice(PLANNER_PATHS, 'planner path'), ', '.join(PLANNER_PATHS)),
        'safety': (safety, 'a mapping {filter, max_speed, rate, deadlock}'),
        'obstacles': (obstacles, 'a list of {name, kind, center, radius or shape, velocity, '
                      'clearance}'),
        'dynamics': (dynamics, "a mapping {A, B, w0}: x_i' = A x_i + B u_i + w0(t)"),
        'wind': (wind, 'a mapping {gusts, field}: wind the controllers do not know'),
        'vehicle': (_vehicle_keys, 'a mapping {' + ', '.join(VEHICLE_KEYS) + '} (SI units)'),
    }
    top = _Section(data, '', fields, _TOP_REQUIRED)
    return top


def _horizon(value: Any, path: str) -> Horizon:
    data = _mapping(value, path, '{t0, theta, steps}')
    section: _Section

    def theta(raw: Any, p: str) -> float:
        number = _number(raw, p, 'the final plan time theta')
        t0 = section.get('t0')
        if not number > t0:
            raise ScenarioError(p, f'must be > t0 = {t0:g}, got {_kind(raw)}')
        return number

    def steps(raw: Any, p: str) -> int:
        k = _integer(raw, p, 'an integer number of control steps ≥ 1')
        if k < 1:
            raise ScenarioError(p, f'must be an integer ≥ 1 (the number of control steps), '
                                f'got {k}')
        return k

    section = _Section(data, path, {
        't0': (lambda raw, p: _number(raw, p, 'the initial plan time t0'),
               'the initial plan time'),
        'theta': (theta, 'the final plan time, > t0'),
        'steps': (steps, 'the number of control steps, an integer ≥ 1'),
    }, ('t0', 'theta', 'steps'))
    section.walk()
    return Horizon(t0=section.get('t0'), theta=section.get('theta'), steps=section.get('steps'))


# --------------------------------------------------------------------------- members

def _member_name(value: Any, path: str, seen: dict[str, int]) -> str:
    if not isinstance(value, str):
        raise ScenarioError(path, f'expected a member name (a string), got {_kind(value)}')
    rule = ('member names are ROS names: a lowercase letter, then lowercase letters, digits '
            'or "_", with no "__" and no trailing "_"')
    if not MEMBER_NAME.fullmatch(value) or '__' in value or value.endswith('_'):
        if value == '':
            why = 'the name is empty'
        elif value.lower() != value and MEMBER_NAME.fullmatch(value.lower()):
            why = f'it has uppercase letters (use {value.lower()!r})'
        elif not value[0].isalpha() or not value[0].islower():
            why = 'it must start with a lowercase letter'
        elif '__' in value:
            why = 'it contains "__"'
        elif value.endswith('_'):
            why = 'it ends with "_"'
        else:
            why = 'it has characters other than a-z, 0-9 and "_"'
        raise ScenarioError(path, f'invalid member name {value!r}: {why}; {rule}')
    if value in RESERVED_MEMBER_NAMES:
        raise ScenarioError(path, f'the member name {value!r} is reserved (the /{value}/* topics)')
    if value in seen:
        raise ScenarioError(path, f'duplicate member name {value!r} '
                            f'(also members[{seen[value]}].name)')
    return value


def _members(value: Any, path: str, n: int) -> tuple[Member, ...]:
    if not isinstance(value, list):
        raise ScenarioError(path, f'expected a list of members {{name, start, target, beta}}, '
                            f'got {_kind(value)}')
    if not value:
        raise ScenarioError(path, 'expected at least one member, got an empty list')
    seen: dict[str, int] = {}
    members = []
    for i, item in enumerate(value):
        item_path = f'{path}[{i}]'
        data = _mapping(item, item_path, '{name, start, target, beta}')
        section = _Section(data, item_path, {
            'name': (lambda raw, p: _member_name(raw, p, seen), 'a ROS name such as uav1'),
            'start': (lambda raw, p: _vector(raw, p, n), f'the initial position, {n} numbers'),
            'target': (lambda raw, p: _vector(raw, p, n), f'the terminal target, {n} numbers'),
            'beta': (_bounded(ge=0, role='the containment weight beta'),
                     'the containment weight beta ≥ 0'),
            'max_speed': (_bounded(gt=0, role="this member's speed limit |u_i| ≤ max_speed"),
                          "this member's speed limit, > 0"),
            'vehicle': (_vehicle_keys, "this member's vehicle keys, overriding the top-level "
                        'vehicle block key by key'),
        }, ('name', 'start', 'target', 'beta'))
        section.walk()
        member = Member(name=section.get('name'), start=section.get('start'),
                        target=section.get('target'), beta=section.get('beta'),
                        max_speed=section.get('max_speed', None))
        section.get('vehicle', None)   # validated here; merged with the top level by _vehicles
        seen[member.name] = i
        members.append(member)
    return tuple(members)


# --------------------------------------------------------------------------- kappa

def _is_pair_list(value: list[Any]) -> bool:
    return not value or any(isinstance(item, list) and item and isinstance(item[0], str)
                            for item in value)


def _kappa(value: Any, path: str, members: tuple[Member, ...]) -> np.ndarray:
    m = len(members)
    expected = (f'a {m} x {m} symmetric matrix with zero diagonal (one row per member), a '
                'list of [name, name, value] pairs or {uniform: value}')
    if isinstance(value, Mapping):
        return _kappa_uniform(value, path, m)
    if not isinstance(value, list):
        raise ScenarioError(path, f'expected {expected}, got {_kind(value)}')
    if _is_pair_list(value):
        return _kappa_pairs(value, path, members)
    if len(value) != m:
        raise ScenarioError(path, f'expected {expected}, got {len(value)} rows for {m} members')
    K = np.zeros((m, m))
    for i, row in enumerate(value):
        row_path = f'{path}[{i}]'
        if not isinstance(row, list) or len(row) != m:
            got = f'{len(row)}' if isinstance(row, list) else _kind(row)
            raise ScenarioError(row_path,
                                f'expected a row of {m} numbers (one per member), got {got}')
        for j, raw in enumerate(row):
            p = f'{row_path}[{j}]'
            x = _number(raw, p)
            if i == j and x != 0:
                raise ScenarioError(p, 'the diagonal of kappa must be 0 (a member does not '
                                    f'interact with itself), got {_kind(raw)}')
            if x < 0:
                raise ScenarioError(p, f'must be ≥ 0, got {_kind(raw)}')
            if j < i and abs(x - K[j, i]) > KAPPA_SYMMETRY_TOL:
                raise ScenarioError(p, f'kappa must be symmetric: kappa[{i}][{j}] = {x!r} but '
                                    f'kappa[{j}][{i}] = {float(K[j, i])!r}')
            K[i, j] = x
    return (K + K.T) / 2


def _kappa_uniform(value: Mapping[str, Any], path: str, m: int) -> np.ndarray:
    """``kappa: {uniform: value}``: every pair the same κ, held in O(m) (uniform_kappa_matrix)."""
    section = _Section(value, path, {
        'uniform': (_bounded(ge=0, role='the weight kappa_ij of every pair'),
                    'the weight kappa_ij ≥ 0 of every pair'),
    }, ('uniform',))
    section.walk()
    return uniform_kappa_matrix(m, section.get('uniform'))


def _kappa_pairs(value: list[Any], path: str, members: tuple[Member, ...]) -> np.ndarray:
    names = [member.name for member in members]
    index = {name: i for i, name in enumerate(names)}
    m = len(names)
    K = np.zeros((m, m))
    given: dict[frozenset[str], int] = {}
    for k, item in enumerate(value):
        p = f'{path}[{k}]'
        if not isinstance(item, list) or len(item) != 3:
            got = f'{len(item)} items' if isinstance(item, list) else _kind(item)
            raise ScenarioError(p, f'expected a pair [name, name, value], got {got}')
        for side in (0, 1):
            who = item[side]
            if not isinstance(who, str):
                raise ScenarioError(f'{p}[{side}]', f'expected a member name, got {_kind(who)}')
            if who not in index:
                close = difflib.get_close_matches(who, names, n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else ''
                raise ScenarioError(f'{p}[{side}]', f'unknown member {who!r}{hint}; members are '
                                    + ', '.join(names))
        a, b = item[0], item[1]
        if a == b:
            raise ScenarioError(f'{p}[1]', f'a pair needs two different members, got {a!r} twice')
        key = frozenset((a, b))
        if key in given:
            raise ScenarioError(p, f'duplicate pair {a}, {b} (already given as '
                                f'{path}[{given[key]}], in either order)')
        given[key] = k
        x = _number(item[2], f'{p}[2]', 'the weight kappa_ij')
        if x < 0:
            raise ScenarioError(f'{p}[2]', f'must be ≥ 0, got {_kind(item[2])}')
        K[index[a], index[b]] = K[index[b], index[a]] = x
    return K


# --------------------------------------------------------------------------- ellipsoid

def _world(top: _Section) -> tuple[tuple[Obstacle, ...], TeamLimits | None]:
    """Return the obstacles and, with a barrier filter, the team's limits (mode constrained)."""
    obstacles = top.get('obstacles', ())
    safety = top.get('safety', Safety())
    if not safety.enabled:
        return obstacles, None
    members = top.get('members')
    speeds = [safety.max_speed if m.max_speed is None else m.max_speed for m in members]
    return obstacles, TeamLimits(max_speed=float(min(speeds)), members=len(members),
                                 gamma=float(top.get('min_separation')))


def _ellipsoid(value: Any, path: str, dimension: Callable[[], int],
               horizon: Callable[[], Horizon],
               world: Callable[[], tuple[tuple[Obstacle, ...], TeamLimits | None]] | None = None,
               ) -> WaypointTubeSpec | OptimalTubeSpec | ConstrainedTubeSpec:
    data = _mapping(value, path, "with 'mode: waypoints', 'mode: optimal' or "
                    "'mode: constrained'")
    listed = ', '.join(repr(mode) for mode in MODES)
    if 'mode' not in data:
        raise ScenarioError(f'{path}.mode', f'required key missing (one of {listed})')
    mode = _choice(MODES, 'mode')(data['mode'], f'{path}.mode')
    n = dimension()
    if mode == 'waypoints':
        return _waypoints(data, path, n, horizon)
    if mode == 'constrained':
        obstacles, team = world() if world is not None else ((), None)
        return _constrained(data, path, n, horizon(), obstacles, team)
    return _optimal(data, path, n)


def _target_fields(n: int) -> dict[str, tuple[Validator, str]]:
    return {
        'target_center': (lambda raw, p: _vector(raw, p, n),
                          f'the target centre m_f, {n} numbers'),
        'target_shape': (lambda raw, p: _spd(raw, p, n), f'the target shape M, {n} x {n} SPD'),
        'sigma': (_bounded(gt=0, role='the target radius sigma'), 'the target radius sigma > 0'),
    }


def _waypoints(data: Mapping[str, Any], path: str, n: int,
               horizon: Callable[[], Horizon]) -> WaypointTubeSpec:
    fields: dict[str, tuple[Validator, str]] = {
        'mode': (lambda raw, p: raw, 'waypoints'),
        'knots': (lambda raw, p: _knots(raw, p, n, horizon()), 'a list of {t, center, shape}'),
        **_target_fields(n),
        'bounds': (_bounds, 'a mapping {mu, upsilon, lambda_minus, lambda_plus}'),
    }
    section = _Section(data, path, fields, ('mode', 'knots'), context=" for mode 'waypoints'")
    section.walk()
    group = ('target_center', 'target_shape', 'sigma')
    present = [key for key in group if section.has(key)]
    target = None
    if present and len(present) < len(group):
        missing = next(key for key in group if not section.has(key))
        raise ScenarioError(section.key_path(missing),
                            f'required when {" and ".join(present)} given: a waypoint tube takes '
                            'target_center, target_shape and sigma together, or none of them')
    if present:
        target = TargetSet(center=section.get('target_center'), shape=section.get('target_shape'),
                           sigma=section.get('sigma'))
    return WaypointTubeSpec(knots=section.get('knots'), target=target,
                            bounds=section.get('bounds', Bounds()))


def _knots(value: Any, path: str, n: int, horizon: Horizon) -> tuple[Knot, ...]:
    if not isinstance(value, list):
        raise ScenarioError(path, 'expected a list of knots {t, center, shape}, '
                            f'got {_kind(value)}')
    if not value:
        raise ScenarioError(path, 'expected at least two knots covering the horizon, '
                            'got an empty list')
    knots: list[Knot] = []
    for i, item in enumerate(value):
        item_path = f'{path}[{i}]'
        data = _mapping(item, item_path, '{t, center, shape}')
        section = _Section(data, item_path, {
            't': (lambda raw, p: _number(raw, p, 'a time'), 'the knot time'),
            'center': (lambda raw, p: _vector(raw, p, n), f'the centre q, {n} numbers'),
            'shape': (lambda raw, p: _spd(raw, p, n), f'the shape Q, {n} x {n} SPD'),
        }, ('t', 'center', 'shape'))
        section.walk()
        knot = Knot(t=section.get('t'), center=section.get('center'), shape=section.get('shape'))
        t_path = f'{item_path}.t'
        if i == 0 and knot.t > horizon.t0:
            raise ScenarioError(t_path, f'the first knot must be at t ≤ t0 = {horizon.t0:g} '
                                f'so that the knots cover the horizon, got {knot.t:g}')
        if i > 0 and not knot.t > knots[-1].t:
            raise ScenarioError(t_path, 'knot times must be strictly increasing: got '
                                f'{knot.t:g} after {path}[{i - 1}].t = {knots[-1].t:g}')
        knots.append(knot)
    if knots[-1].t < horizon.theta:
        if len(knots) == 1:
            raise ScenarioError(path, 'one knot cannot cover the horizon: give at least two, '
                                f'the first at t ≤ t0 = {horizon.t0:g} and the last at '
                                f't ≥ theta = {horizon.theta:g}')
        raise ScenarioError(f'{path}[{len(knots) - 1}].t',
                            f'the last knot must be at t ≥ theta = {horizon.theta:g} so that '
                            f'the knots cover the horizon, got {knots[-1].t:g}')
    return tuple(knots)


def _invertible(value: Any, path: str, n: int) -> np.ndarray:
    B = _matrix(value, path, n)
    rank = int(np.linalg.matrix_rank(B))
    if rank < n or np.linalg.cond(B) > B_MAX_CONDITION:
        raise ScenarioError(path, f'must be invertible, but it is singular (rank {rank} of {n}, '
                            f'condition number {np.linalg.cond(B):.3g})')
    return B


def _optimal_fields(n: int, mode: str) -> dict[str, tuple[Validator, str]]:
    """Return the fields of mode optimal (shared by mode constrained)."""
    def matrix(raw: Any, p: str) -> np.ndarray:
        return _matrix(raw, p, n)

    return {
        'mode': (lambda raw, p: raw, mode),
        'center': (lambda raw, p: _vector(raw, p, n), f'the initial centre q(t0), {n} numbers'),
        'shape': (lambda raw, p: _spd(raw, p, n), f'the initial shape Q(t0), {n} x {n} SPD'),
        **_target_fields(n),
        'A': (matrix, f'a {n} x {n} matrix'),
        'B': (lambda raw, p: _invertible(raw, p, n), f'an invertible {n} x {n} matrix'),
        'C': (matrix, f'a {n} x {n} matrix'),
        'T': (matrix, f'a {n} x {n} matrix'),
        'weights': (lambda raw, p: _weights(raw, p, n),
                    'a mapping {alpha1, alpha2, beta1, beta2, D_center, D_shape}'),
        'bounds': (_bounds, 'a mapping {mu, upsilon, lambda_minus, lambda_plus}'),
    }


_OPTIMAL_REQUIRED = ('mode', 'center', 'shape', 'target_center', 'target_shape', 'sigma')


def _optimal(data: Mapping[str, Any], path: str, n: int) -> OptimalTubeSpec:
    section = _Section(data, path, _optimal_fields(n, 'optimal'), _OPTIMAL_REQUIRED,
                       context=" for mode 'optimal'")
    section.walk()
    I, Z = np.eye(n), np.zeros((n, n))
    return OptimalTubeSpec(
        center=section.get('center'),
        shape=section.get('shape'),
        target=TargetSet(center=section.get('target_center'), shape=section.get('target_shape'),
                         sigma=section.get('sigma')),
        A=section.get('A', Z),
        B=section.get('B', I.copy()),
        C=section.get('C', I.copy()),
        T=section.get('T', Z.copy()),
        weights=section.get('weights', _default_weights(n)),
        bounds=section.get('bounds', Bounds()),
    )


def _constrained(data: Mapping[str, Any], path: str, n: int, horizon: Horizon,
                 obstacles: tuple[Obstacle, ...], team: TeamLimits | None) -> ConstrainedTubeSpec:
    steps = horizon.steps

    def intervals(raw: Any, p: str) -> int:
        k = _integer(raw, p, 'an integer number of transcription intervals ≥ 1')
        if not 1 <= k <= steps:
            raise ScenarioError(p, f'must be an integer in [1, horizon.steps = {steps}] (the '
                                f'transcription nodes lie on the flight grid), got {k}')
        return k

    def min_eig(raw: Any, p: str) -> float:
        value: float = _bounded(gt=0, role='the floor of Q(t) >= min_eig I')(raw, p)
        if section.has('shape'):
            low = float(np.linalg.eigvalsh(section.get('shape'))[0])
            if not value < low:
                raise ScenarioError(p, f'must be below the smallest eigenvalue {low:.6g} of '
                                    f'Q(t0) = shape (Q(t) >= min_eig I from t0 on), got '
                                    f'{_kind(raw)}')
        return value

    fields = _optimal_fields(n, 'constrained')
    fields['C'] = (lambda raw, p: _invertible(raw, p, n), f'an invertible {n} x {n} matrix')
    fields.update({
        'intervals': (intervals, f'transcription intervals, 1 ... {steps}'),
        'volume_measure': (_choice(VOLUME_MEASURES, 'volume measure'),
                           ' or '.join(VOLUME_MEASURES)),
        'min_eig': (min_eig, 'a number > 0 below the smallest eigenvalue of shape'),
        'terminal': (_choice(TERMINAL_MODES, 'terminal condition'), ' or '.join(TERMINAL_MODES)),
    })
    section = _Section(data, path, fields, _OPTIMAL_REQUIRED, context=" for mode 'constrained'")
    section.walk()
    I, Z = np.eye(n), np.zeros((n, n))
    spec = ConstrainedTubeSpec(
        center=section.get('center'),
        shape=section.get('shape'),
        target=TargetSet(center=section.get('target_center'), shape=section.get('target_shape'),
                         sigma=section.get('sigma')),
        A=section.get('A', Z),
        B=section.get('B', I.copy()),
        C=section.get('C', I.copy()),
        T=section.get('T', Z.copy()),
        weights=section.get('weights', _default_weights(n)),
        bounds=section.get('bounds', Bounds()),
        intervals=section.get('intervals', min(DEFAULT_INTERVALS, steps)),
        volume_measure=section.get('volume_measure', 'frobenius'),
        min_eig=section.get('min_eig', 1e-3),
        terminal=section.get('terminal', 'hard'),
        obstacles=tuple(obstacles),
        team=team,
    )
    _feasible_bounds(spec, section)
    return spec


def _feasible_bounds(spec: ConstrainedTubeSpec, section: _Section) -> None:
    """Refuse hard bounds (eqs 6–7) that Q(t0) or, with terminal hard, M_σ cannot meet."""
    b = spec.bounds
    if b.lambda_minus is None and b.lambda_plus is None:
        return
    trace = spec.volume_measure == 'trace'
    what = 'tr Q' if trace else '[Q, Q]^(1/2)'

    def measure(Q: np.ndarray) -> float:
        return float(np.trace(Q)) if trace else float(np.linalg.norm(Q))

    low = -math.inf if b.lambda_minus is None else (
        b.lambda_minus ** 2 if trace else b.lambda_minus)
    high = math.inf if b.lambda_plus is None else (
        b.lambda_plus ** 2 if trace else b.lambda_plus)
    bounds_path = section.key_path('bounds')
    start = measure(spec.shape)
    if start > high or start < low:
        key = 'lambda_plus' if start > high else 'lambda_minus'
        side = 'above' if start > high else 'below'
        limit = high if start > high else low
        raise ScenarioError(f'{bounds_path}.{key}', f'Q(t0) = shape has {what} = {start:.6g}, '
                            f'{side} the hard bound {limit:.6g} of mode constrained (eqs 6-7'
                            f'{", Case 4" if trace else ""}): no tube starts inside the bounds')
    if spec.terminal != 'hard':
        return
    n = spec.shape.shape[0]
    sigma = spec.target.sigma
    reach = math.sqrt(n) * sigma if trace else sigma
    centre = measure(spec.target.shape)
    if centre - reach > high or centre + reach < low:
        key = 'lambda_plus' if centre - reach > high else 'lambda_minus'
        raise ScenarioError(f'{bounds_path}.{key}', f'the target set M_sigma (eq 15) holds only '
                            f'shapes with {what} in [{centre - reach:.6g}, {centre + reach:.6g}], '
                            f'outside the hard bounds [{low:.6g}, {high:.6g}] of mode constrained '
                            f'(terminal: hard): no tube can end in M_sigma')


def _default_weights(n: int) -> TubeWeights:
    return TubeWeights(alpha1=1.0, alpha2=1.0, beta1=0.0, beta2=0.0,
                       D_center=100.0 * np.eye(n), D_shape=100.0 * np.eye(n))


def _weights(value: Any, path: str, n: int) -> TubeWeights:
    data = _mapping(value, path, '{alpha1, alpha2, beta1, beta2, D_center, D_shape}')
    d_what = f'a number d > 0 (meaning d·I) or a {n} x {n} SPD matrix'
    section = _Section(data, path, {
        'alpha1': (_bounded(gt=0, role='the centre control weight alpha1'), 'a number > 0'),
        'alpha2': (_bounded(gt=0, role='the shape control weight alpha2'), 'a number > 0'),
        'beta1': (_bounded(ge=0, role='the weight beta1'), 'a number ≥ 0'),
        'beta2': (_bounded(ge=0, role='the weight beta2'), 'a number ≥ 0'),
        'D_center': (lambda raw, p: _spd_or_scalar(raw, p, n), d_what),
        'D_shape': (lambda raw, p: _spd_or_scalar(raw, p, n), d_what),
    }, ())
    section.walk()
    default = _default_weights(n)
    return TubeWeights(
        alpha1=section.get('alpha1', default.alpha1),
        alpha2=section.get('alpha2', default.alpha2),
        beta1=section.get('beta1', default.beta1),
        beta2=section.get('beta2', default.beta2),
        D_center=section.get('D_center', default.D_center),
        D_shape=section.get('D_shape', default.D_shape),
    )


def _bounds(value: Any, path: str) -> Bounds:
    data = _mapping(value, path, '{mu, upsilon, lambda_minus, lambda_plus}')
    section = _Section(data, path, {
        'mu': (_bounded(gt=0, role='the bound mu on |v|'), 'a number > 0'),
        'upsilon': (_bounded(gt=0, role='the bound upsilon on [V, V]^(1/2)'), 'a number > 0'),
        'lambda_minus': (_bounded(gt=0, role='the lower bound lambda_minus on [Q, Q]^(1/2)'),
                         'a number > 0'),
        'lambda_plus': (_bounded(gt=0, role='the upper bound lambda_plus on [Q, Q]^(1/2)'),
                        'a number > 0'),
    }, ())
    section.walk()
    low, high = section.get('lambda_minus', None), section.get('lambda_plus', None)
    if low is not None and high is not None and not high > low:
        keys = list(data)
        later = max(('lambda_minus', 'lambda_plus'), key=keys.index)
        raise ScenarioError(section.key_path(later), f'lambda_plus must be > lambda_minus, got '
                            f'lambda_minus = {low:g} and lambda_plus = {high:g}')
    return Bounds(mu=section.get('mu', None), upsilon=section.get('upsilon', None),
                  lambda_minus=low, lambda_plus=high)


# --------------------------------------------------------------------------- obstacles

def _obstacles(value: Any, path: str, n: int) -> tuple[Obstacle, ...]:
    what = '{name, kind, center, radius or shape, velocity, clearance}'
    if not isinstance(value, list):
        raise ScenarioError(path, f'expected a list of obstacles {what}, got {_kind(value)}')
    seen: dict[str, int] = {}
    obstacles = []
    for i, item in enumerate(value):
        item_path = f'{path}[{i}]'
        data = _mapping(item, item_path, what)

        def name(raw: Any, p: str) -> str:
            if not isinstance(raw, str) or not OBSTACLE_NAME.fullmatch(raw):
                shown = _kind(raw)
                raise ScenarioError(p, 'expected an obstacle name (letters, digits, "_", "-" '
                                    f'and "."), got {shown}')
            if raw in seen:
                raise ScenarioError(p, f'duplicate obstacle name {raw!r} '
                                    f'(also {path}[{seen[raw]}].name)')
            return raw

        section = _Section(data, item_path, {
            'name': (name, 'a unique name such as radar'),
            'kind': (_choice(OBSTACLE_KINDS, 'obstacle kind'), ' or '.join(OBSTACLE_KINDS)),
            'center': (lambda raw, p: _vector(raw, p, n), f'the centre at t0, {n} numbers'),
            'radius': (_bounded(gt=0, role='the radius of a sphere obstacle'), 'a number > 0'),
            'shape': (lambda raw, p: _spd(raw, p, n), f'the shape, {n} x {n} SPD'),
            'velocity': (lambda raw, p: _vector(raw, p, n), f'the velocity, {n} numbers'),
            'clearance': (_bounded(ge=0, role='the distance the tube keeps from it'),
                          'a number ≥ 0'),
        }, ('name', 'kind', 'center'))
        section.walk()
        kind = section.get('kind')
        needed, other = ('radius', 'shape') if kind == 'sphere' else ('shape', 'radius')
        if section.has(other):
            raise ScenarioError(section.key_path(other), f'a {kind} obstacle takes {needed}, '
                                f'not {other}')
        if not section.has(needed):
            raise ScenarioError(section.key_path(needed), f'required key missing (a {kind} '
                                f'obstacle needs its {needed})')
        obstacle = Obstacle(name=section.get('name'), kind=kind, center=section.get('center'),
                            velocity=section.get('velocity', np.zeros(n)),
                            clearance=section.get('clearance', 0.0),
                            radius=section.get('radius', None), shape=section.get('shape', None))
        seen[obstacle.name] = i
        obstacles.append(obstacle)
    return tuple(obstacles)


# --------------------------------------------------------------------------- flight

def _quadrotor(value: Any, path: str) -> Quadrotor:
    data = _mapping(value, path,
                    '{mass, arm, inertia, max_thrust, ...} (docs/mujoco.md, "MuJoCo")')
    default = Quadrotor()

    def inertia(raw: Any, p: str) -> tuple[float, ...]:
        values = _vector(raw, p, 3, 'numbers [kg m²; body x, y, z]')
        if not np.all(values > 0):
            raise ScenarioError(p, f'every principal inertia must be > 0, got {values.tolist()}')
        return tuple(float(v) for v in values)

    roles = {'mass': 'kg', 'arm': 'm, centre to rotor', 'max_thrust': 'N per rotor',
             'yaw_moment': 'N m per N of thrust', 'motor_time_constant': 's',
             'drag': 'N per m/s', 'velocity_gain': '1/s', 'attitude_gain': '1/s',
             'rate_gain': '1/s', 'altitude_gain': '1/s'}
    fields: dict[str, tuple[Validator, str]] = {
        key: (_bounded(gt=0, role=role), f'> 0 [{role}]') for key, role in roles.items()}
    fields['inertia'] = (inertia, 'three principal inertias > 0 [kg m²]')
    fields['timestep'] = (_bounded(gt=0, le=0.002, role='s, physics step: at least 500 Hz'),
                          'the physics step in (0, 0.002] s')
    fields['max_tilt'] = (_bounded(gt=0, le=1.5, role='rad'), 'the tilt limit in (0, 1.5] rad')
    section = _Section(data, path, fields, ())
    section.walk()
    vehicle = Quadrotor(**{key: section.get(key, getattr(default, key)) for key in fields})
    if not 4.0 * vehicle.max_thrust > 9.81 * vehicle.mass:
        raise ScenarioError(section.key_path('max_thrust'), f'four rotors of '
                            f'{vehicle.max_thrust:g} N cannot hold {vehicle.mass:g} kg up')
    return vehicle


def _flight(value: Any, path: str) -> Flight:
    data = _mapping(value, path, '{time_scale, length_scale, altitude, backend, quadrotor}')
    default = Flight()
    section = _Section(data, path, {
        'time_scale': (_bounded(gt=0, role='seconds of flight per unit of plan time'),
                       'seconds of flight per unit of plan time, > 0'),
        'length_scale': (_bounded(gt=0, role='metres per plan unit'), 'metres per plan unit, > 0'),
        'altitude': (lambda raw, p: _number(raw, p, 'the altitude in metres'),
                     'z in metres when dimension is 2'),
        'backend': (_choice(FLIGHT_BACKENDS, 'flight backend'), ' or '.join(FLIGHT_BACKENDS)),
        'quadrotor': (_quadrotor, 'the vehicle and inner loop of the mujoco backend'),
    }, ())
    section.walk()
    return Flight(time_scale=section.get('time_scale', default.time_scale),
                  length_scale=section.get('length_scale', default.length_scale),
                  altitude=section.get('altitude', default.altitude),
                  backend=section.get('backend', default.backend),
                  quadrotor=section.get('quadrotor', default.quadrotor))


# --------------------------------------------------------------------------- safety

def _safety(value: Any, path: str, members: Callable[[], tuple[Member, ...]]) -> Safety:
    data = _mapping(value, path, '{filter, max_speed, rate, deadlock}')
    filters = ' or '.join(SAFETY_FILTERS)
    section = _Section(data, path, {
        'filter': (_choice(SAFETY_FILTERS, 'safety filter'),
                   f'{filters} (barrier when the safety block is given)'),
        'max_speed': (_bounded(gt=0, role='the speed limit |u_i| ≤ max_speed of eq 12'),
                      'the speed limit of eq 12, > 0'),
        'rate': (_bounded(gt=0, le=1, role='alpha, the share of the separation margin one '
                          'step may spend, in (0, 1]'), 'alpha in (0, 1]'),
        'deadlock': (_choice(DEADLOCK_RULES, 'deadlock rule'), ' or '.join(DEADLOCK_RULES)),
    }, ())
    section.walk()
    default = Safety()
    safety = Safety(filter=section.get('filter', 'barrier'),
                    max_speed=section.get('max_speed', default.max_speed),
                    rate=section.get('rate', default.rate),
                    deadlock=section.get('deadlock', default.deadlock),
                    declared=True)
    if safety.enabled and not section.has('max_speed'):
        unlimited = [f'members[{i}] ({member.name})' for i, member in enumerate(members())
                     if member.max_speed is None]
        if unlimited:
            how = 'filter is barrier'
            if not section.has('filter'):
                how += ' (the default when a safety block is given)'
            verb = 'does' if len(unlimited) == 1 else 'do'
            raise ScenarioError(section.key_path('max_speed'),
                                f'required when {how}, unless every member gives max_speed '
                                f'(the radius of its P_i, eq 12); {", ".join(unlimited)} '
                                f'{verb} not')
    return safety


# --------------------------------------------------------------------------- vehicle

_VEHICLE_ROLES = {
    'velocity_time_constant': ("s, the velocity lag tau of v' = (u - v) / tau", 'ge'),
    'max_acceleration': ('m/s^2, what the vehicle can brake and accelerate with', 'gt'),
    'command_latency': ('s, at most, from publishing a command to the vehicle applying it',
                        'ge'),
    'pose_latency': ('s, at most, from measuring a pose to the controllers receiving it', 'ge'),
    'max_disturbance': ('m/s, at most, what moves the vehicle beside its command', 'ge'),
    'max_tracking_error': ('m, a measured bound of |x - p|', 'ge'),
}
_VEHICLE_NULLABLE = ('max_acceleration', 'max_tracking_error')


def _vehicle_keys(value: Any, path: str) -> dict[str, tuple[float | None, str]]:
    """Validate a ``vehicle`` mapping (top level or a member's): key → (value, its path)."""
    data = _mapping(value, path, '{' + ', '.join(VEHICLE_KEYS) + '} (SI units)')

    def field(key: str) -> Validator:
        role, kind = _VEHICLE_ROLES[key]
        number = _bounded(gt=0, role=role) if kind == 'gt' else _bounded(ge=0, role=role)

        def check(raw: Any, p: str) -> float | None:
            if raw is None and key in _VEHICLE_NULLABLE:
                return None
            checked: float = number(raw, p)
            return checked
        return check

    section = _Section(data, path, {key: (field(key), _VEHICLE_ROLES[key][0])
                                    for key in VEHICLE_KEYS}, ())
    section.walk()
    return {key: (section.get(key), section.key_path(key)) for key in VEHICLE_KEYS
            if section.has(key)}


def _vehicle(keys: Mapping[str, tuple[float | None, str]], mujoco: bool = False) -> Vehicle:
    """
    Return the vehicle of merged keys, checked together (the path of the key at fault).

    ``mujoco``: the keys replace those derived from ``flight.quadrotor`` (τ among them),
    and the quadrotors fly in lockstep: a latency is refused.
    """
    values: dict[str, Any] = {key: value for key, (value, _) in keys.items()}
    vehicle = Vehicle(**values)
    if mujoco:
        for key in ('command_latency', 'pose_latency'):
            if key in keys and values[key]:
                raise ScenarioError(keys[key][1], 'flight.backend mujoco flies the quadrotors '
                                    'in lockstep with their controllers (no latency); the '
                                    'reference tracker of its derived vehicle assumes it')
        return vehicle
    if vehicle.max_acceleration is not None and not vehicle.velocity_time_constant > 0:
        where = keys['max_acceleration'][1]
        raise ScenarioError(where, 'needs velocity_time_constant > 0 (a vehicle that follows '
                            'its command at once, tau = 0, has no acceleration limit to obey)')
    return vehicle


def _vehicles(top: _Section) -> tuple[Vehicle | None, tuple[Member, ...]]:
    """Return the top-level vehicle and the members, each with its merged vehicle."""
    shared = top.get('vehicle', None)
    mujoco = top.get('flight', Flight()).backend == 'mujoco'
    base = _vehicle(shared, mujoco) if shared is not None else None
    members = []
    for i, member in enumerate(top.get('members')):
        raw = top.data['members'][i].get('vehicle')
        own = None if raw is None else _vehicle_keys(raw, f'members[{i}].vehicle')
        if own is None and base is None:
            members.append(member)
            continue
        merged = dict(shared or {})
        merged.update(own or {})
        members.append(Member(name=member.name, start=member.start, target=member.target,
                              beta=member.beta, max_speed=member.max_speed,
                              vehicle=_vehicle(merged, mujoco), vehicle_keys=tuple(merged)))
    return base, tuple(members)


# --------------------------------------------------------------------------- dynamics, wind

MAX_GROWTH = 50.0
"""Largest ‖A‖₂·(θ − t0): e^{A t} (and the Riccati solution with it) must stay representable."""


def _dynamics(value: Any, path: str, n: int, horizon: Horizon) -> Dynamics:
    """``dynamics: {A, B, w0}`` (docs/interface.md §2.1; paper Case 3)."""
    data = _mapping(value, path, "{A, B, w0} of x_i' = A x_i + B u_i + w0(t)")
    span = horizon.theta - horizon.t0

    def matrix_a(raw: Any, p: str) -> np.ndarray:
        A = _matrix(raw, p, n)
        growth = float(np.linalg.norm(A, 2)) * span
        if growth > MAX_GROWTH:
            raise ScenarioError(p, f'‖A‖·(theta − t0) = {growth:.3g} is above {MAX_GROWTH:g}: '
                                'e^(A t) grows too much over the horizon to plan with')
        return A

    section = _Section(data, path, {
        'A': (matrix_a, f'a {n} x {n} matrix (default 0)'),
        'B': (lambda raw, p: _matrix(raw, p, n), f'a {n} x {n} matrix (default I)'),
        'w0': (lambda raw, p: _drift(raw, p, n),
               f'the known drift: {n} numbers, or {{knots: [{{t, value}}, ...]}}'),
    }, ())
    section.walk()
    times, values = section.get('w0', (np.array([horizon.t0]), np.zeros((1, n))))
    return Dynamics(A=section.get('A', np.zeros((n, n))), B=section.get('B', np.eye(n)),
                    w0_times=times, w0_values=values)


def _drift(value: Any, path: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``w0``: n numbers (constant) or ``{knots: [{t, value}, ...]}`` (piecewise linear)."""
    if isinstance(value, list):
        return np.zeros(1), _vector(value, path, n)[None, :]
    data = _mapping(value, path, f'(or a list of {n} numbers) {{knots: [{{t, value}}, ...]}}')

    def knots(raw: Any, p: str) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(raw, list) or not raw:
            raise ScenarioError(p, f'expected a non-empty list of {{t, value}}, got {_kind(raw)}')
        times: list[float] = []
        rows: list[np.ndarray] = []
        for j, item in enumerate(raw):
            knot_path = f'{p}[{j}]'
            knot = _Section(_mapping(item, knot_path, '{t, value}'), knot_path, {
                't': (lambda r, q: _number(r, q, 'the plan time of the knot'), 'plan time'),
                'value': (lambda r, q: _vector(r, q, n), f'w0 at t, {n} numbers'),
            }, ('t', 'value'))
            knot.walk()
            t = knot.get('t')
            if times and not t > times[-1]:
                raise ScenarioError(knot.key_path('t'), f'knot times must increase strictly: '
                                    f'{t:g} after {times[-1]:g}')
            times.append(t)
            rows.append(knot.get('value'))
        return np.array(times, dtype=float), np.array(rows, dtype=float)

    section = _Section(data, path, {
        'knots': (knots, 'a list of {t, value}: w0 linear between, constant outside'),
    }, ('knots',))
    section.walk()
    result: tuple[np.ndarray, np.ndarray] = section.get('knots')
    return result


def _wind(value: Any, path: str, n: int, horizon: Horizon,
          members: tuple[Member, ...]) -> WindSpec:
    """``wind: {gusts, field}`` (docs/interface.md §2.1; paper Case 1)."""
    data = _mapping(value, path, '{gusts, field}')

    def gusts(raw: Any, p: str) -> Gusts:
        section = _Section(_mapping(raw, p, '{intensity, correlation_time, seed, resolution}'),
                           p, {
            'intensity': (_bounded(ge=0, role='the standard deviation of the gusts, plan units '
                                   'per unit plan time'), 'a number ≥ 0'),
            'correlation_time': (_bounded(gt=0, role='plan time'), 'a number > 0 (plan time)'),
            'seed': (lambda r, q: _seed(r, q), 'an integer ≥ 0'),
            'resolution': (_bounded(gt=0, role='the gust lattice spacing, plan time'),
                           'a number > 0 (plan time; default correlation_time / 10)'),
        }, ('intensity', 'correlation_time'))
        section.walk()
        tau = section.get('correlation_time')
        return Gusts(intensity=section.get('intensity'), correlation_time=tau,
                     seed=section.get('seed', 0), resolution=section.get('resolution', tau / 10))

    def field(raw: Any, p: str) -> str:
        from team_control.numerics.world.wind import check_field, resolve_field

        function = resolve_field(raw, p)
        start = members[0].start if members else np.zeros(n)
        check_field(function, start, horizon.t0, p)
        return str(raw)

    section = _Section(data, path, {
        'gusts': (gusts, '{intensity, correlation_time, seed, resolution}'),
        'field': (field, 'an entry point package.module:function of w(x, t) -> n numbers'),
    }, ())
    section.walk()
    return WindSpec(gusts=section.get('gusts', None), field=section.get('field', None))


def _seed(value: Any, path: str) -> int:
    seed = _integer(value, path, 'an integer seed ≥ 0')
    if seed < 0:
        raise ScenarioError(path, f'must be an integer ≥ 0, got {seed}')
    return seed


def _world_model(top: _Section) -> dict[str, Any]:
    """``dynamics`` and ``wind`` (None when absent), checked against the rest of the file."""
    dynamics = top.get('dynamics', None)
    if dynamics is not None and not dynamics.trivial:
        if top.get('safety', Safety()).enabled:
            raise ScenarioError('safety.filter', "barrier predicts x + h u (x' = u) and cannot "
                                'hold eqs 12-14 for dynamics with A ≠ 0, B ≠ I or w0 ≠ 0; use '
                                'filter: none with a dynamics block')
        if top.get('method', 'exact') == 'euler':
            raise ScenarioError('method', "euler integrates x' = u only; use method exact with "
                                'a dynamics block')
    return {'dynamics': dynamics, 'wind': top.get('wind', None)}
