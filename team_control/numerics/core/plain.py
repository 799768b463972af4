"""The plain form of scenario values: what a digest of a scenario or a spec hashes."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from team_control.scenario import uniform_kappa_value

LARGE_ARRAY = 100_000
"""Arrays with more elements than this (a large team's κ) are hashed by their bytes."""


def plain_form(value: object) -> object:
    """
    JSON-able form of scenario values (arrays to nested lists, exact float repr).

    Large arrays become the SHA-256 of their float64 bytes (κ at m = 10 000 has 10⁸
    entries), a large uniform κ held in O(m) (``kappa: {uniform: ..}``) its shape and
    value; ``planner_path: auto`` and absent ``dynamics`` / ``wind`` blocks are left out,
    so the ids of plans from files without them are unchanged.

    Parameters
    ----------
    value : object
        A scenario value: an array, a dataclass (a spec, a scenario), a list or tuple of
        them, or a scalar / string (returned as is). A dataclass's ``source`` field is
        left out.

    Returns
    -------
    object
        Nested dicts, lists and scalars (``json.dumps``-able with ``default=str``): an
        array of at most LARGE_ARRAY elements as nested lists, a larger one as
        ``{'shape', 'sha256'}`` or, for a uniform κ, ``{'shape', 'uniform'}``; a dataclass
        as a dict of its fields by name.

    """
    if isinstance(value, np.ndarray):
        uniform = uniform_kappa_value(value, dense=False) if value.size > LARGE_ARRAY else None
        if uniform is not None:   # kappa: {uniform: ..} held in O(m): its value, not 10⁸ bytes
            return {'shape': list(value.shape), 'uniform': uniform}
        if value.size > LARGE_ARRAY:
            data = np.ascontiguousarray(value, dtype=np.float64)
            return {'shape': list(value.shape), 'sha256': hashlib.sha256(data.data).hexdigest()}
        return value.tolist()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain_form(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name != 'source'
                and not (f.name == 'planner_path' and getattr(value, f.name) == 'auto')
                and not (f.name in ('dynamics', 'wind') and getattr(value, f.name) is None)}
    if isinstance(value, (list, tuple)):
        return [plain_form(v) for v in value]
    return value
