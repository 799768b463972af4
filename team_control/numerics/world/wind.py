"""
Wind the controllers do not know (paper Case 1): seeded gusts and an optional field w(x, t).

The simulator backends add it to each member's motion (the kinematic one as
x_i' = A x_i + B u_i + w0(t) + w_i(x_i, t), numerics/world/team_model.py). Nothing of it enters
the team LQ: a mean wind the team should compensate belongs in ``dynamics.w0``.

Gusts (``wind.gusts``). Each member and axis has its own Ornstein–Uhlenbeck component g
with stationary standard deviation σ (``intensity``) and correlation time τ, sampled
exactly on a lattice t_j = t0 + j ρ (ρ = ``resolution``, anchored at t0):

    g_0 ~ N(0, σ²),   g_{j+1} = a g_j + σ √(1 − a²) ξ_j,   a = e^{−ρ/τ},   ξ_j ~ N(0, I),

so Cov(g_j, g_{j+l}) = σ² a^l = σ² e^{−|t_{j+l} − t_j|/τ}, the OU covariance, exactly at the
lattice points; g is held constant on [t_j, t_{j+1}). The lattice does not depend on the
control step, so the gusts a flight sees are the same function of t whatever its step
size, and the same ``seed`` gives the same gusts (the normal draws come from one
``numpy.random.Generator`` in fixed chunks of :data:`CHUNK` lattice points). Held
piecewise constant, the gusts let the kinematic backend integrate exactly (a step is cut
at the lattice points).

Field (``wind.field``): ``package.module:function`` with function(x, t) -> n numbers
[plan units per unit plan time], x one member's position (n,), t plan time; resolved with
importlib (:func:`resolve_field`; a bad entry point is a ScenarioError on ``wind.field``).
"""

from __future__ import annotations

from collections.abc import Callable
import importlib
import math
import re

import numpy as np

from team_control.errors import ScenarioError
from team_control.scenario import Gusts, Scenario

CHUNK = 1024
"""Lattice points drawn per call to the generator (fixed, so the stream is reproducible)."""

ENTRY_POINT = re.compile(r'[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*'
                         r':[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*')
"""``package.module:function`` (the function may be an attribute path, ``module:obj.f``)."""

Field = Callable[[np.ndarray, float], np.ndarray]
"""w(x, t): one member's position (n,) and plan time → wind (n,)."""


def resolve_field(entry: str, path: str = 'wind.field') -> Field:
    """
    Import ``package.module:function`` and return the function (ScenarioError naming ``path``).

    The module is imported with importlib.import_module; the part after ``:`` is looked
    up attribute by attribute and must be callable.

    Parameters
    ----------
    entry : str
        ``package.module:function`` (the function may be an attribute path).
    path : str, optional
        The scenario field the errors name.

    Returns
    -------
    Field
        w(x, t): one member's position x (n,) [plan units] and plan time t → the
        target's value as a float array [plan units / plan time; world] (its shape is
        not checked here: :func:`check_field`).

    Raises
    ------
    ScenarioError
        ``entry`` is not an entry point, its module does not import, it has no such
        attribute, or the attribute is not callable.

    """
    if not isinstance(entry, str) or not ENTRY_POINT.fullmatch(entry):
        raise ScenarioError(path, f'expected an entry point package.module:function, got '
                            f'{entry!r}')
    module_name, _, attribute = entry.partition(':')
    try:
        target: object = importlib.import_module(module_name)
    except Exception as error:  # noqa: BLE001 - any import failure is the user's input
        raise ScenarioError(path, f'cannot import module {module_name!r} of {entry!r}: '
                            f'{type(error).__name__}: {error}') from None
    for name in attribute.split('.'):
        if not hasattr(target, name):
            raise ScenarioError(path, f'module {module_name!r} has no attribute {attribute!r} '
                                f'(entry point {entry!r})')
        target = getattr(target, name)
    if not callable(target):
        raise ScenarioError(path, f'{entry!r} is not callable (expected a function w(x, t))')

    def field(x: np.ndarray, t: float) -> np.ndarray:
        return np.asarray(target(x, t), dtype=float)

    return field


def check_field(field: Field, x: np.ndarray, t: float, path: str = 'wind.field') -> None:
    """
    Call ``field`` once at (x, t): ScenarioError naming ``path`` unless n finite numbers.

    Parameters
    ----------
    field : Field
        w(x, t), as :func:`resolve_field` returns it.
    x : numpy.ndarray
        One member's position, shape (n,) [plan units].
    t : float
        The plan time [plan time].
    path : str, optional
        The scenario field the errors name.

    Raises
    ------
    ScenarioError
        ``field`` raises, or returns anything but n finite numbers (shape (n,)).

    """
    n = len(x)
    try:
        value = field(np.array(x, dtype=float), float(t))
    except Exception as error:  # noqa: BLE001 - the user's function failing is bad input
        raise ScenarioError(path, f'w(x, t) raised {type(error).__name__}: {error} at '
                            f'x = {list(map(float, x))}, t = {t:g}') from None
    if value.shape != (n,) or not np.all(np.isfinite(value)):
        raise ScenarioError(path, f'w(x, t) must return {n} finite numbers (dimension is {n}), '
                            f'got {value.tolist()!r} at t = {t:g}')


class GustProcess:
    """The held OU gusts of the module docstring for m members in n dimensions."""

    def __init__(self, gusts: Gusts, m: int, n: int, t0: float) -> None:
        """Start the lattice at ``t0``; nothing is drawn until asked for."""
        self.sigma = float(gusts.intensity)
        self.tau = float(gusts.correlation_time)
        self.rho = float(gusts.resolution)
        self.t0 = float(t0)
        self.shape = (m, n)
        self.a = math.exp(-self.rho / self.tau)
        self.b = self.sigma * math.sqrt(max(0.0, 1.0 - self.a * self.a))
        self._rng = np.random.default_rng(int(gusts.seed))
        self._values = np.empty((0, m, n))

    def _extend(self, index: int) -> None:
        while len(self._values) <= index:
            xi = self._rng.standard_normal((CHUNK, *self.shape))
            out = np.empty_like(xi)
            if len(self._values) == 0:
                previous = None
            else:
                previous = self._values[-1]
            for j in range(CHUNK):
                if previous is None:
                    out[j] = self.sigma * xi[j]
                else:
                    out[j] = self.a * previous + self.b * xi[j]
                previous = out[j]
            self._values = np.concatenate([self._values, out])

    def index(self, t: float) -> int:
        """Return the lattice piece holding t: ⌊(t − t0)/ρ⌋ (0 before t0)."""
        return max(0, int(math.floor((float(t) - self.t0) / self.rho)))

    def at_index(self, j: int) -> np.ndarray:
        """Return the gusts on lattice piece j: (m, n)."""
        self._extend(j)
        value: np.ndarray = self._values[j]
        return value

    def __call__(self, t: float) -> np.ndarray:
        """Return the gusts at plan time t (held on each lattice piece): (m, n)."""
        return self.at_index(self.index(t))

    def cuts(self, a: float, b: float) -> np.ndarray:
        """Lattice points strictly inside (a, b), where the held gusts jump."""
        first = math.floor((a - self.t0) / self.rho) + 1
        last = math.ceil((b - self.t0) / self.rho) - 1
        points = self.t0 + self.rho * np.arange(first, last + 1)
        inside: np.ndarray = points[(points > a) & (points < b)]
        return inside


class Wind:
    """
    The scenario's unknown wind: ``wind(positions (m, n), t) -> (m, n)``.

    Gusts (held OU per member, or none) plus the field w(x_i, t) per member (or none).
    Plan units per unit plan time, world frame. ``cuts(a, b)`` gives the times in (a, b)
    where the gusts jump (a backend that integrates exactly cuts its step there).
    """

    def __init__(self, m: int, n: int, t0: float, gusts: Gusts | None = None,
                 field: Field | None = None) -> None:
        """Wind for m members in n dimensions from t0."""
        self.m, self.n = m, n
        self.gusts = (GustProcess(gusts, m, n, t0)
                      if gusts is not None and gusts.intensity > 0 else None)
        self.field = field

    def gust(self, t: float) -> np.ndarray:
        """Return the gusts alone at t: (m, n) (zeros without gusts)."""
        if self.gusts is None:
            return np.zeros((self.m, self.n))
        return self.gusts(t)

    def field_at(self, positions: np.ndarray, t: float) -> np.ndarray:
        """Return the field alone, w(x_i, t) for every member: (m, n) (zeros without one)."""
        out = np.zeros((self.m, self.n))
        if self.field is not None:
            for i, x in enumerate(np.asarray(positions, dtype=float).reshape(self.m, self.n)):
                out[i] = self.field(x, float(t))
        return out

    def __call__(self, positions: np.ndarray, t: float) -> np.ndarray:
        """Return the wind on every member at plan time t: gusts + field, (m, n)."""
        total: np.ndarray = self.gust(t) + self.field_at(positions, t)
        return total

    def cuts(self, a: float, b: float) -> np.ndarray:
        """Return the times strictly inside (a, b) where the gusts jump (none without gusts)."""
        if self.gusts is None:
            return np.empty(0)
        return self.gusts.cuts(a, b)


def wind_of(scenario: Scenario) -> Wind | None:
    """
    Return the scenario's unknown wind, or None when it has none (no block, or an empty one).

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario; its ``wind`` block, m, dimension and t0 are used.

    Returns
    -------
    Wind or None
        ``wind(positions (m, n), t)`` → (m, n) [plan units / plan time; world], gusts
        from t0 plus the field; None without a block, or with no field and no gusts of
        positive intensity.

    Raises
    ------
    ScenarioError
        The ``wind.field`` entry point cannot be resolved (:func:`resolve_field`).

    """
    spec = scenario.wind
    if spec is None or (spec.field is None
                        and (spec.gusts is None or spec.gusts.intensity == 0)):
        return None
    field = resolve_field(spec.field) if spec.field is not None else None
    return Wind(scenario.m, scenario.dimension, scenario.horizon.t0, spec.gusts, field)
