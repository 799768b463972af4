"""
Run a sweep on Dask and leave its directory (docs/interface.md §3, docs/sweeps.md, "Sweeps").

    DIR/runs/<run>/scenario.yaml    the run's scenario (written before it runs)
    DIR/runs/<run>/metrics.json     what ``simulate`` (or ``fly``) wrote, and the rest of
    DIR/runs/<run>/trajectory.csv   its files (a flight's bag/ and logs/)
    DIR/runs/<run>/run.json         the run's outcome: key, seed, values, status,
                                    exit_code, error, wall_s, host, worker,
                                    blas_threads, ros_domain
    DIR/results.csv, DIR/results.parquet, DIR/figures/*.png

run.json is written last: a run is finished when it is there with the run's key and a
status other than ``failed`` (a run that failed for a reason outside its scenario, a
worker that died or a flight that timed out, runs again next time). A second call on the
same DIR runs only what is not finished; a changed sweep file runs what changed (a run's
id is its key's prefix). Directories of runs no longer in the sweep stay, outside the
table.

The cluster: ``scheduler`` (an address, ``tcp://host:8786``) is a running one whose
workers have team_control installed; otherwise a :class:`distributed.LocalCluster` of
``workers`` processes with one thread each, its scheduler and workers listening on
127.0.0.1 only, no dashboard. Each run is one task; a task that raises (a worker that
died: ``KilledWorker``) is a ``failed`` row, and the sweep goes on.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
import contextlib
from dataclasses import dataclass, field
import json
import logging
import os
from pathlib import Path
import shutil
import time
from typing import Any

from team_control.errors import BadInput
from team_control.sweep.grid import expand, RunSpec
from team_control.sweep.run import FAILED, RunResult, SCENARIO, STATUSES
from team_control.sweep.sweep_file import Sweep
from team_control.sweep.table import columns, metric_columns, write_csv, write_parquet

RUNS = 'runs'
RECORD = 'run.json'
METRICS = 'metrics.json'
CSV = 'results.csv'
PARQUET = 'results.parquet'
FIGURES = 'figures'
LOCALHOST = '127.0.0.1'

Progress = Callable[[RunSpec, dict[str, Any]], None]


@dataclass
class SweepOutcome:
    """What a call did: every row, and how many runs ran now."""

    rows: list[dict[str, Any]]
    columns: list[str]
    ran: int
    seconds: float
    workers: int
    written: list[Path] = field(default_factory=list)

    def counts(self) -> Counter[str]:
        """Return the rows per status."""
        return Counter(str(row['status']) for row in self.rows)


def run_dir(out: Path, spec: RunSpec) -> Path:
    """Return DIR/runs/<run>/."""
    return out / RUNS / spec.run


def finished(out: Path, spec: RunSpec) -> dict[str, Any] | None:
    """Return the record (run.json) of a finished run (module docstring), else None."""
    path = run_dir(out, spec) / RECORD
    try:
        record: dict[str, Any] = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return None
    if record.get('key') != spec.key or record.get('status') not in STATUSES \
            or record.get('status') == FAILED:
        return None
    return record


def prepare(out: Path, spec: RunSpec) -> None:
    """Empty DIR/runs/<run>/ and write the run's scenario.yaml into it."""
    folder = run_dir(out, spec)
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    (folder / SCENARIO).write_text(spec.scenario_text(), encoding='utf-8')


def store(out: Path, spec: RunSpec, result: RunResult) -> dict[str, Any]:
    """Write a finished run's files, then its run.json; return the record."""
    folder = run_dir(out, spec)
    for name, data in result.files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    record = {'run': spec.run, 'key': spec.key, 'kind': spec.kind, 'seed': spec.seed,
              'values': dict(spec.values), 'status': result.status,
              'exit_code': result.exit_code, 'error': result.error, 'wall_s': result.wall_s,
              'host': result.host, 'worker': result.worker, 'blas_threads': result.blas_threads,
              'ros_domain': result.ros_domain}
    (folder / RECORD).write_text(json.dumps(record, indent=2) + '\n', encoding='utf-8')
    return record


def row(out: Path, spec: RunSpec, record: dict[str, Any]) -> dict[str, Any]:
    """Return the table row of a finished run (its metrics read from its metrics.json)."""
    cells: dict[str, Any] = {'run': spec.run, **dict(spec.values), 'seed': spec.seed,
                             'status': record['status'], 'exit_code': record['exit_code'],
                             'error': record['error'], 'wall_s': record['wall_s']}
    path = run_dir(out, spec) / METRICS
    if record['status'] == 'ok' and path.is_file():
        for key, value in metric_columns(json.loads(path.read_text(encoding='utf-8'))).items():
            cells.setdefault(key, value)
    return cells


def check_address(address: str) -> str:
    """Return a scheduler address as Dask takes it (``tcp://host:port``), or raise BadInput."""
    scheme, sep, rest = address.partition('://')
    host, colon, port = rest.rpartition(':')
    if not sep or scheme not in ('tcp', 'tls', 'ws', 'wss', 'inproc', 'ucx') \
            or not (host and colon and port.isdigit()):
        raise BadInput(f'--scheduler: {address!r} is not a scheduler address like '
                       'tcp://host:8786')
    return address


@contextlib.contextmanager
def client(workers: int, scheduler: str | None) -> Iterator[Any]:
    """Yield a Dask client of the running cluster at ``scheduler``, or of a LocalCluster."""
    from distributed import Client, LocalCluster

    for name in ('distributed', 'tornado'):
        logging.getLogger(name).setLevel(logging.ERROR)
    if scheduler is not None:
        address = check_address(scheduler)
        try:
            connected = Client(address, timeout='20s')  # type: ignore[no-untyped-call]
        except (OSError, TimeoutError) as error:
            raise ConnectionError(f'--scheduler {scheduler}: cannot reach the Dask scheduler '
                                  f'({type(error).__name__}: {" ".join(str(error).split())})'
                                  ) from None
        with connected:
            yield connected
        return
    cluster = LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=workers, threads_per_worker=1, processes=True, host=LOCALHOST,
        scheduler_port=0, dashboard_address=f'{LOCALHOST}:0',
        worker_dashboard_address=f'{LOCALHOST}:0', silence_logs=logging.ERROR)
    with cluster, Client(cluster) as local:  # type: ignore[no-untyped-call]
        yield local


def default_workers() -> int:
    """Return one worker per usable core."""
    return len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else \
        (os.cpu_count() or 1)


def _failure(error: BaseException) -> RunResult:
    return RunResult(status=FAILED, exit_code=1, wall_s=0.0,
                     error=f'{type(error).__name__}: {" ".join(str(error).split())}')


def run_sweep(sweep: Sweep, out: Path, workers: int | None = None,
              scheduler: str | None = None, progress: Progress | None = None,
              figures: bool = True) -> SweepOutcome:
    """Run every run of ``sweep`` not finished in ``out``; write the table and the figures."""
    started = time.perf_counter()
    specs = expand(sweep)
    out.mkdir(parents=True, exist_ok=True)
    records = {spec.run: record for spec in specs
               if (record := finished(out, spec)) is not None}
    todo = [spec for spec in specs if spec.run not in records]
    outcome = SweepOutcome(rows=[], columns=[], ran=len(todo), seconds=0.0,
                           workers=workers or default_workers())
    draw = figures and (bool(todo) or not (out / FIGURES).is_dir())
    if todo:
        for spec in todo:
            prepare(out, spec)
        with client(outcome.workers, scheduler) as dask:
            if scheduler is not None:
                outcome.workers = len(dask.scheduler_info(n_workers=-1)['workers'])
            _run(dask, out, todo, records, progress)
            _table(sweep, out, specs, records, outcome)
            if draw:
                _figures(sweep, out, outcome, dask)
    else:
        _table(sweep, out, specs, records, outcome)
        if draw:
            _figures(sweep, out, outcome, None)
    outcome.seconds = time.perf_counter() - started
    return outcome


def run_specs(specs: list[RunSpec], out: Path, workers: int | None = None,
              scheduler: str | None = None, progress: Progress | None = None
              ) -> dict[str, dict[str, Any]]:
    """
    Run every run of ``specs`` not finished in ``out`` on Dask; return every run's record.

    What :func:`run_sweep` does without the table and the figures: for runs built by the
    caller (a bench's generated scenarios) rather than expanded from a sweep file. The
    records are by run id; DIR/runs/<run>/ holds each run's files as in a sweep.
    """
    out.mkdir(parents=True, exist_ok=True)
    records = {spec.run: record for spec in specs
               if (record := finished(out, spec)) is not None}
    todo = [spec for spec in specs if spec.run not in records]
    if todo:
        for spec in todo:
            prepare(out, spec)
        with client(workers or default_workers(), scheduler) as dask:
            _run(dask, out, todo, records, progress)
    return records


def _run(dask: Any, out: Path, todo: list[RunSpec], records: dict[str, dict[str, Any]],
         progress: Progress | None) -> None:
    """Run every run of ``todo`` as a task; store each as it finishes."""
    from distributed import as_completed

    from team_control.sweep.run import run_one

    futures = {dask.submit(run_one, spec, pure=False): spec for spec in todo}
    for future in as_completed(futures):  # type: ignore[no-untyped-call]
        spec = futures.pop(future)
        try:
            result = future.result()
        except Exception as error:  # noqa: BLE001 - a run that fails is a row
            result = _failure(error)
        future.release()
        records[spec.run] = store(out, spec, result)
        if progress is not None:
            progress(spec, records[spec.run])


def _table(sweep: Sweep, out: Path, specs: list[RunSpec], records: dict[str, dict[str, Any]],
           outcome: SweepOutcome) -> None:
    outcome.rows = [row(out, spec, records[spec.run]) for spec in specs]
    outcome.columns = columns(sweep.fields, outcome.rows)
    for name, writer in ((CSV, write_csv), (PARQUET, write_parquet)):
        writer(out / name, outcome.columns, outcome.rows)
        outcome.written.append(out / name)


def _figures(sweep: Sweep, out: Path, outcome: SweepOutcome, dask: Any) -> None:
    """Draw the figures, on the cluster's workers when there is one."""
    from team_control.sweep.figures import figure_names, render, write_figures

    names = figure_names(sweep, outcome.rows)
    if dask is not None and names:
        futures = [dask.submit(render, sweep, outcome.rows, name, pure=False) for name in names]
        pictures = dict(zip(names, dask.gather(futures)))
    else:
        pictures = {name: render(sweep, outcome.rows, name) for name in names}
    outcome.written += write_figures(out / FIGURES, pictures)
