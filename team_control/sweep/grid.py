"""
The runs of a sweep: every combination of the varied values, each with every seed.

Run k of a grid point is the base scenario (``set`` applied) with the point's values at
their paths, then the seed: ``wind.gusts.seed`` = seed when the scenario has gusts, and
with ``jitter: {start: r}`` each member's start moved by a displacement drawn uniformly
from the ball of radius r (``numpy.random.default_rng(seed)``, members in order). The
jitter depends on the seed only: seed s moves the starts the same way at every grid
point, so a varied field's effect is not mixed with the jitter's (common random numbers).

A run is keyed by the SHA-256 of (what it runs, its seed, its scenario): its id, the
first :data:`ID_LENGTH` hex digits, names its directory DIR/runs/<id>/. The same
scenario and seed in a changed sweep file is the same run; a changed value is a new one.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
import hashlib
import itertools
import math
from typing import Any

import numpy as np
from team_control.sweep.sweep_file import canonical, parse_path, SEED_PATH, set_path, Sweep
import yaml

ID_LENGTH = 10


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: what it runs, its scenario and seed, and where it came from."""

    run: str
    key: str
    kind: str
    seed: int
    values: tuple[tuple[str, Any], ...]
    scenario: dict[str, Any]

    def scenario_text(self) -> str:
        """Return the run's scenario file (YAML; floats written round-trip exact)."""
        text: str = yaml.safe_dump(self.scenario, sort_keys=False, default_flow_style=None,
                                   allow_unicode=True, width=100)
        return text


def jitter(seed: int, radius: float, dimensions: list[int]) -> list[np.ndarray]:
    """Return one displacement per member (``dimensions``: each start's length), |d| ≤ radius."""
    rng = np.random.default_rng(seed)
    out = []
    for n in dimensions:
        direction = rng.standard_normal(max(n, 1))
        norm = float(np.linalg.norm(direction))
        length = radius * float(rng.random()) ** (1.0 / max(n, 1))
        out.append(direction[:n] * (length / norm if norm > 0 else 0.0))
    return out


def _number(value: Any) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def seeded(scenario: dict[str, Any], seed: int, radius: float) -> dict[str, Any]:
    """Return ``scenario`` (a copy) with the seed in its gusts and its starts jittered."""
    out = copy.deepcopy(scenario)
    wind = out.get('wind')
    if isinstance(wind, dict) and isinstance(wind.get('gusts'), dict):
        set_path(out, SEED_PATH, seed)
    members = out.get('members')
    if radius > 0 and isinstance(members, list):
        starts: list[list[Any]] = []
        for member in members:
            start = member.get('start') if isinstance(member, dict) else None
            usable = isinstance(start, list) and all(_number(x) for x in start)
            starts.append(start if usable and isinstance(start, list) else [])
        moves = jitter(seed, radius, [len(start) for start in starts])
        for member, start, move in zip(members, starts, moves):
            if start:
                member['start'] = [float(x) + float(d) for x, d in zip(start, move)]
    return out


def run_key(kind: str, seed: int, scenario: dict[str, Any]) -> str:
    """Return the SHA-256 (hex) of what a run runs, its seed and its scenario."""
    text = canonical({'run': kind, 'seed': seed, 'scenario': scenario})
    return hashlib.sha256(text.encode()).hexdigest()


def expand(sweep: Sweep) -> list[RunSpec]:
    """Return every run of ``sweep``: the grid in file order (last field fastest), seeds inside."""
    paths = [(path, parse_path(path, f'vary.{path}')) for path, _ in sweep.vary]
    runs = []
    for point in itertools.product(*(values for _, values in sweep.vary)):
        scenario = copy.deepcopy(sweep.base)
        for (_, steps), value in zip(paths, point):
            set_path(scenario, steps, copy.deepcopy(value))
        for seed in range(sweep.seeds):
            data = seeded(scenario, seed, sweep.jitter_start)
            key = run_key(sweep.run, seed, data)
            runs.append(RunSpec(run=key[:ID_LENGTH], key=key, kind=sweep.run, seed=seed,
                                values=tuple((path, value) for (path, _), value
                                             in zip(paths, point)),
                                scenario=data))
    return runs
