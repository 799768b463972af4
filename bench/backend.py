"""
The mujoco backend's cost against the kinematic one, in process and in a lockstep flight.

    python bench/backend.py [--m 16] [--steps 1000] [--repeat 3] [--no-fly]
                            [--quiet-wait 60] [--keep DIR]

The scenario is bench/flight.py's 2-D family (m members on a circle in the moving
circle tube; 1 000 steps over a 10 s flight: a 10 ms control period, so the quadrotors
take 5 physics steps of 2 ms per control step, 500 Hz). Two measurements, each for the
``kinematic`` and the ``mujoco`` backend in the same run, the machine quiet first
(other processes below 0.3 cores, at most ``--quiet-wait`` s):

- **in process**: ``simulate``'s closed loop (numerics/closed_loop.py, no filter), the
  backend's ``step`` timed alone; × real time = flight seconds / seconds spent in
  ``step``, and µs per member-step = step time / (m · steps) (for mujoco: per member and
  control step, i.e. 5 physics steps with the inner loop); the best of ``--repeat``.
- **lockstep flight**: ``team-control fly --no-figures`` (every node its own process,
  address space capped at 4 GiB); × real time from metrics.json
  (``flight.flight_wall_s``, the flight portion), or, when writing the metrics fails,
  from the simulator's 'flight complete: … s wall' log line (said on stderr).

Prints the machine (bench/_machine.py ``describe``) and a markdown table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

from _machine import describe, wait_for_quiet
from flight import bench_scenario
import numpy as np
from team_control.numerics.closed_loop import simulate_team
from team_control.numerics.plan import make_plan
from team_control.numerics.world.team_model import team_model
from team_control.scenario_loader import scenario_from_dict
import yaml

QUIET_CORES = 0.3
MEMORY_CAP = 4 << 30
BACKENDS = ('kinematic', 'mujoco')


class Timed:
    """A team model whose ``step`` is timed (perf_counter), the rest passed through."""

    def __init__(self, model) -> None:
        """Wrap ``model``."""
        self.model = model
        self.seconds = 0.0

    @property
    def positions(self) -> np.ndarray:
        """Return the wrapped model's positions."""
        return self.model.positions

    def step(self, commands: np.ndarray, dt: float) -> np.ndarray:
        """Time the wrapped step."""
        start = time.perf_counter()
        out = self.model.step(commands, dt)
        self.seconds += time.perf_counter() - start
        return out


def scenario_dict(m: int, steps: int, backend: str) -> dict:
    """bench/flight.py's scenario with ``flight.backend``."""
    data = bench_scenario(m, steps)
    data['flight']['backend'] = backend
    return data


def in_process(m: int, steps: int, repeat: int, quiet_wait: float) -> dict[str, float]:
    """Return the best step time [s] of each backend over ``repeat`` closed loops."""
    out = {}
    for backend in BACKENDS:
        sc = scenario_from_dict(scenario_dict(m, steps, backend))
        plan = make_plan(sc)
        best = math.inf
        for _ in range(repeat):
            wait_for_quiet(quiet_wait, QUIET_CORES)
            model = Timed(team_model(sc.starts, backend, t0=sc.horizon.t0,
                                     **sc.flight.backend_options(sc.horizon.t0)))
            simulate_team(plan.gains, sc.starts, sc.names, model=model)
            best = min(best, model.seconds)
        out[backend] = best
        print(f'bench: in process, {backend}: {best:.4f} s in step', file=sys.stderr)
    return out


def lockstep(m: int, steps: int, workdir: Path, quiet_wait: float) -> dict[str, float]:
    """Return each backend's lockstep flight wall time [s] (the flight portion)."""
    out = {}
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    for backend in BACKENDS:
        path = workdir / f'{backend}.yaml'
        path.write_text(yaml.safe_dump(scenario_dict(m, steps, backend), sort_keys=False))
        wait_for_quiet(quiet_wait, QUIET_CORES)
        result = subprocess.run([sys.executable, '-m', 'team_control.cli', 'fly', str(path),
                                 '-o', str(workdir / backend), '--no-figures'], env=env,
                                capture_output=True, text=True, preexec_fn=_memory_cap)
        try:
            metrics = json.loads((workdir / backend / 'metrics.json').read_text())
            out[backend] = float(metrics['flight']['flight_wall_s'])
        except (OSError, ValueError, KeyError):
            # the metrics failed (status, stderr below): the simulator's own count
            out[backend] = simulator_wall(workdir / backend / 'logs' / 'kinematic_simulator.log')
            print(f'bench: fly {backend} exited {result.returncode} '
                  f'({(result.stdout + result.stderr)[-300:]!r}); flight wall time from the '
                  f'simulator log', file=sys.stderr)
        print(f'bench: lockstep fly, {backend}: {out[backend]:.2f} s', file=sys.stderr)
    return out


def _memory_cap() -> None:
    """Cap a flight's address space at MEMORY_CAP bytes (the machine is shared)."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


def simulator_wall(log: Path) -> float:
    """Return the wall seconds of 'flight complete: N steps in X s wall' (nan if absent)."""
    try:
        text = log.read_text(errors='replace')
    except OSError:
        return math.nan
    found = re.findall(r'flight complete: \d+ steps in ([0-9.]+) s wall', text)
    return float(found[-1]) if found else math.nan


def main(argv: list[str] | None = None) -> int:
    """Run the bench and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--m', type=int, default=16)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--no-fly', action='store_true', help='skip the lockstep flights')
    parser.add_argument('--quiet-wait', type=float, default=60.0)
    parser.add_argument('--keep', metavar='DIR', help='keep the flights in DIR')
    args = parser.parse_args(argv)
    flight_s = bench_scenario(args.m, args.steps)['flight']['time_scale']
    print(f'- machine: {describe()}')
    print(f'- m = {args.m}, {args.steps} steps, {flight_s:g} s of flight, '
          f'{time.strftime("%Y-%m-%d %H:%M")}')
    steps = in_process(args.m, args.steps, args.repeat, args.quiet_wait)
    flown: dict[str, float] = {}
    if not args.no_fly:
        if args.keep:
            Path(args.keep).mkdir(parents=True, exist_ok=True)
            flown = lockstep(args.m, args.steps, Path(args.keep), args.quiet_wait)
        else:
            with tempfile.TemporaryDirectory() as tmp:
                flown = lockstep(args.m, args.steps, Path(tmp), args.quiet_wait)
    print()
    print('| backend | step time [s] | × real time (in process) | µs per member-step | '
          'ratio to kinematic | lockstep fly × real time | fly ratio to kinematic |')
    print('|---|---:|---:|---:|---:|---:|---:|')
    for backend in BACKENDS:
        seconds = steps[backend]
        fly_wall = flown.get(backend, math.nan)
        print(f'| {backend} | {seconds:.4f} | {flight_s / seconds:.1f} | '
              f'{seconds / (args.m * args.steps) * 1e6:.2f} | '
              f'{seconds / steps["kinematic"]:.0f} | {flight_s / fly_wall:.2f} | '
              f'{fly_wall / flown.get("kinematic", math.nan):.2f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
