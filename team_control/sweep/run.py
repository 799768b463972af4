"""
One run of a sweep: (scenario, seed) → status, exit code, error line, its files.

A pure function of its :class:`~team_control.sweep.grid.RunSpec`, run on a Dask worker:
it writes the run's scenario.yaml into a fresh temporary directory and runs there exactly
what a user types,

- ``run: simulate``: ``team-control simulate scenario.yaml -o . --no-figures``, in the
  worker's process (:func:`team_control.cli.main`; its output captured, so a worker
  prints nothing), one run at a time per process;
- ``run: fly``: ``team-control fly scenario.yaml -o . --no-figures`` as a child process
  with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID`` of its own
  (reserved with domain_coordinator for the flight, as ``fly`` and the test session do:
  team_control/flight/environment.py), whatever the worker's environment says, so
  parallel flights never hear each other;

then returns every file the command wrote (metrics.json, trajectory.csv; a flight's
bag/ and logs/ too) as bytes: the sweep writes them under DIR/runs/<run>/, which the
workers need not see (a cluster without a shared file system works the same).

BLAS and OpenMP run on one thread inside a run (:class:`OneThreadEach`; a Dask nanny also
starts its workers with ``OPENBLAS_NUM_THREADS=1``), so N workers use N cores.

Status from the exit code (docs/interface.md, "Exit status"): 0 ``ok``, 2 ``bad
input``, 3 ``ill-posed``, anything else ``failed``; ``error`` is the command's one error
line without its ``team-control: error: <file>:`` prefix.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
import io
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time

from team_control.sweep.grid import RunSpec

STATUS = {0: 'ok', 2: 'bad input', 3: 'ill-posed'}
FAILED = 'failed'
STATUSES = ('ok', 'bad input', 'ill-posed', FAILED)
SCENARIO = 'scenario.yaml'

_one_at_a_time = threading.Lock()
"""``simulate`` runs in the worker's process with its output redirected: one at a time."""


@dataclass
class RunResult:
    """What one run gives back: its row's status columns and the files it wrote."""

    status: str
    exit_code: int
    error: str
    wall_s: float
    files: dict[str, bytes] = field(default_factory=dict)
    host: str = ''
    worker: str = ''
    blas_threads: dict[str, int] = field(default_factory=dict)
    ros_domain: int | None = None


def status_of(code: int) -> str:
    """Return the row status of an exit code."""
    return STATUS.get(code, FAILED)


def error_line(stderr: str, scenario: Path) -> str:
    """Return the command's one error line, without ``team-control: [error: ]<scenario>: ``."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    mine = [line for line in lines if line.startswith('team-control:')]
    if not mine:
        return lines[-1] if lines else ''
    line = mine[-1][len('team-control:'):].strip()
    line = line.removeprefix('error:').strip()
    for prefix in (str(scenario), SCENARIO):
        if line.startswith(prefix + ':'):
            line = line[len(prefix) + 1:].strip()
    return line


def _files(folder: Path) -> dict[str, bytes]:
    """Return every file below ``folder`` but the scenario, by relative path."""
    return {path.relative_to(folder).as_posix(): path.read_bytes()
            for path in sorted(folder.rglob('*'))
            if path.is_file() and path.relative_to(folder).as_posix() != SCENARIO}


def _simulate(scenario: Path, out: Path) -> tuple[int, str]:
    from team_control import cli

    stdout, stderr = io.StringIO(), io.StringIO()
    with _one_at_a_time, contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            code = cli.main(['simulate', str(scenario), '-o', str(out), '--no-figures'])
        except SystemExit as exit_:     # argparse
            code = exit_.code if isinstance(exit_.code, int) else 1
    return code, stderr.getvalue()


def fly_environment(domain: int) -> dict[str, str]:
    """Return the environment of a ``run: fly`` flight: localhost discovery, its own domain."""
    env = dict(os.environ)
    env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': str(domain),
                'OPENBLAS_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1',
                'PYTHONUNBUFFERED': '1'})
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


def _fly(scenario: Path, out: Path, result: RunResult) -> tuple[int, str]:
    from team_control.flight.environment import free_domain

    with free_domain() as domain:
        result.ros_domain = int(domain)
        done = subprocess.run([sys.executable, '-m', 'team_control.cli', 'fly', str(scenario),
                               '-o', str(out), '--no-figures'],
                              env=fly_environment(int(domain)), stdin=subprocess.DEVNULL,
                              capture_output=True, text=True, check=False)
    return done.returncode, done.stderr


def _worker() -> str:
    """Return the address of the Dask worker running this, or '' outside one."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return ''


def run_one(spec: RunSpec) -> RunResult:
    """Run ``spec`` (see the module docstring); never raises for a run that fails."""
    import platform

    import numpy  # noqa: F401  (load the BLAS pools before limiting them)
    import scipy.linalg  # noqa: F401
    from team_control.numerics.core.blas_threads import OneThreadEach

    result = RunResult(status=FAILED, exit_code=1, error='', wall_s=0.0,
                       host=platform.node(), worker=_worker())
    with tempfile.TemporaryDirectory(prefix=f'team-control-sweep-{spec.run}-') as tmp:
        folder = Path(tmp)
        scenario = folder / SCENARIO
        scenario.write_text(spec.scenario_text(), encoding='utf-8')
        start = time.perf_counter()
        with OneThreadEach() as limit:
            result.blas_threads = limit.threads
            try:
                if spec.kind == 'fly':
                    code, stderr = _fly(scenario, folder, result)
                else:
                    code, stderr = _simulate(scenario, folder)
            except Exception as error:  # noqa: BLE001 - a run that fails is a row
                code, stderr = 1, f'team-control: error: {type(error).__name__}: {error}'
        result.wall_s = time.perf_counter() - start
        result.exit_code = int(code)
        result.status = status_of(result.exit_code)
        result.error = '' if code == 0 else error_line(stderr, scenario)
        result.files = _files(folder)
    return result
