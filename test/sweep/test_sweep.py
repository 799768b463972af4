"""
team-control sweep (docs/interface.md, "Sweeps"; docs/sweeps.md, "Sweeps").

The sweep's reference study: the paper's Figure-3 team at 200 steps over
safety.rate ∈ {0.5, 1.0, 1.5} (1.5 is outside (0, 1]: bad input) × members[0].beta ∈
{4, 6}, two seeds with a start jitter of 0.01 — twelve runs on a local cluster of two
workers, once per module. The table is checked against the scenario files the runs
used, against ``team-control simulate`` run by hand on them, and against the same sweep
through a real ``dask scheduler`` with two ``dask worker`` processes.
"""

from __future__ import annotations

import contextlib
import csv
from dataclasses import dataclass
import io
import itertools
import json
import os
from pathlib import Path
import shutil
import socket
import subprocess
import sys

import numpy as np
import pytest
from team_control import cli
import yaml

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'
RATES = (0.5, 1.0, 1.5)
BETAS = (4.0, 6.0)
SEEDS = 2
JITTER = 0.01
LOCALHOST = '127.0.0.1'


def base_scenario(steps: int) -> dict:
    """Return config/paper_fig3.yaml with ``steps`` control steps."""
    data = yaml.safe_load((CONFIG / 'paper_fig3.yaml').read_text())
    data['horizon']['steps'] = steps
    return data


def write_sweep(folder: Path, rates=RATES, run: str = 'simulate', steps: int = 200,
                vary: dict | None = None, **extra) -> Path:
    """Write base.yaml and sweep.yaml into ``folder``; return the sweep file."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / 'base.yaml').write_text(yaml.safe_dump(base_scenario(steps), sort_keys=False))
    if vary is None:
        vary = {'safety.rate': list(rates), 'members[0].beta': list(BETAS)}
    sweep = {'scenario': 'base.yaml', 'run': run, 'vary': vary, 'seeds': SEEDS,
             'jitter': {'start': JITTER}, **extra}
    path = folder / 'sweep.yaml'
    path.write_text(yaml.safe_dump(sweep, sort_keys=False))
    return path


def read_rows(out: Path) -> list[dict[str, str]]:
    """Return results.csv as text cells."""
    with (out / 'results.csv').open(newline='') as fh:
        return list(csv.DictReader(fh))


def listening(pids: list[int], kind: str = 'inet') -> set[str]:
    """Return the IP addresses of every socket of these processes and their children."""
    import psutil

    found = set()
    for pid in pids:
        try:
            top = psutil.Process(pid)
            for process in [top, *top.children(recursive=True)]:
                for conn in process.net_connections(kind):
                    found.add(conn.laddr.ip)
                    if conn.raddr:
                        found.add(conn.raddr.ip)
        except psutil.NoSuchProcess:
            continue
    return found


@dataclass
class Study:
    """The module's local sweep."""

    sweep: Path
    out: Path
    ips: set[str]
    ran: int


@pytest.fixture(scope='module')
def study(tmp_path_factory) -> Study:
    """Run the 12-run sweep on a LocalCluster of 2 workers (sockets sampled meanwhile)."""
    from team_control.sweep.runner import run_sweep
    from team_control.sweep.sweep_file import load_sweep

    folder = tmp_path_factory.mktemp('study')
    path = write_sweep(folder)
    ips: set[str] = set()

    def watch(spec, record) -> None:
        # TCP (Dask's transport): this pytest process may hold the UDP sockets of a DDS
        # participant of an earlier test file; its children are the cluster's workers
        ips.update(listening([os.getpid()], 'tcp'))

    outcome = run_sweep(load_sweep(path), folder / 'out', workers=2, progress=watch)
    return Study(path, folder / 'out', ips, outcome.ran)


def test_twelve_rows_four_of_them_bad_input(study):
    """3 × 2 × 2 seeds = 12 rows; rate 1.5 is 'bad input' (exit 2, the field named)."""
    rows = read_rows(study.out)
    assert study.ran == 12
    assert len(rows) == 12
    assert list(rows[0])[:8] == ['run', 'safety.rate', 'members[0].beta', 'seed', 'status',
                                 'exit_code', 'error', 'wall_s']
    assert sorted((float(r['safety.rate']), float(r['members[0].beta']), int(r['seed']))
                  for r in rows) == sorted(itertools.product(RATES, BETAS, range(SEEDS)))
    assert len({r['run'] for r in rows}) == 12
    for r in rows:
        if float(r['safety.rate']) == 1.5:
            assert (r['status'], r['exit_code']) == ('bad input', '2'), r
            assert r['error'].startswith('safety.rate: '), r['error']
            assert '1.5' in r['error'] and '\n' not in r['error']
            assert r['closed_loop_cost'] == '', 'a bad run has no metrics'
        else:
            assert (r['status'], r['exit_code'], r['error']) == ('ok', '0', ''), r
            assert float(r['wall_s']) > 0
    assert sum(r['status'] == 'bad input' for r in rows) == 4


def test_each_run_flew_its_rows_values_with_the_seeds_jitter(study):
    """scenario.yaml: the row's rate and beta, the base elsewhere; starts moved ≤ 0.01 by seed."""
    base = base_scenario(200)
    moves: dict[int, list[np.ndarray]] = {}
    for r in read_rows(study.out):
        used = yaml.safe_load((study.out / 'runs' / r['run'] / 'scenario.yaml').read_text())
        assert used['safety']['rate'] == float(r['safety.rate'])
        assert used['members'][0]['beta'] == float(r['members[0].beta'])
        move = np.array([np.subtract(m['start'], b['start'])
                         for m, b in zip(used['members'], base['members'])])
        assert 0 < np.linalg.norm(move, axis=1).min()
        assert np.linalg.norm(move, axis=1).max() <= JITTER
        moves.setdefault(int(r['seed']), []).append(move)
        used['safety']['rate'] = base['safety']['rate']
        used['members'][0]['beta'] = base['members'][0]['beta']
        for m, b in zip(used['members'], base['members']):
            m['start'] = b['start']
        assert used == base, 'nothing else changed'
    for seed, seen in moves.items():
        assert all(np.array_equal(seen[0], other) for other in seen), 'same seed, same jitter'
    assert not np.array_equal(moves[0][0], moves[1][0])


def test_rows_rerun_by_hand_with_simulate_are_the_same_bit_for_bit(study, tmp_path):
    """
    ``team-control simulate runs/<run>/scenario.yaml -o OUT`` (BLAS on 2 threads) = the row.

    The command line's main() in two fresh processes (four rows each, to spare seven
    interpreter start-ups), with OpenBLAS on two threads where the workers had one.
    """
    rows = [r for r in read_rows(study.out) if r['status'] == 'ok']
    env = dict(os.environ, OPENBLAS_NUM_THREADS='2')
    pending = [(r, tmp_path / r['run']) for r in rows]
    code = ('import sys\nfrom team_control.cli import main\nargs = sys.argv[1:]\n'
            'sys.exit(max(main(["simulate", s, "-o", o, "--no-figures"])\n'
            '             for s, o in zip(args[::2], args[1::2])))')
    processes = [subprocess.Popen(
        [sys.executable, '-c', code,
         *(str(x) for r, out in half for x in (study.out / 'runs' / r['run'] / 'scenario.yaml',
                                               out))],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for half in (pending[::2], pending[1::2])]
    for process in processes:
        _, err = process.communicate(timeout=300)
        assert process.returncode == 0, err
    assert len(pending) == 8
    for r, out in pending:
        run = study.out / 'runs' / r['run']
        mine = json.loads((out / 'metrics.json').read_text())
        assert json.loads((run / 'metrics.json').read_text()) == mine
        assert (run / 'trajectory.csv').read_bytes() == (out / 'trajectory.csv').read_bytes()
        # the table's cells are those metrics: every scalar as written, per-member max, mean
        for key, value in mine.items():
            if value is None or isinstance(value, str):
                assert r[key] == (value or ''), key
            elif isinstance(value, bool):
                assert r[key] == ('true' if value else 'false'), key
            elif isinstance(value, (int, float)):
                assert float(r[key]) == value, key
        for key in ('closed_loop_cost', 'predicted_cost', 'min_pairwise_distance',
                    'max_containment', 'filter_active_steps'):
            assert float(r[key]) == mine[key], key
        assert r['separation_ok'] == ('true' if mine['separation_ok'] else 'false')
        assert float(r['terminal_error_max']) == max(mine['terminal_error'])
        assert float(r['terminal_error_mean']) == pytest.approx(
            sum(mine['terminal_error']) / 3, rel=1e-15)
        assert float(r['cost_terms.cohesion']) == mine['cost_terms']['cohesion']


def test_the_parquet_file_holds_the_same_table(study):
    """results.parquet: the CSV's columns and values, typed."""
    import pyarrow.parquet as pq

    table = pq.read_table(study.out / 'results.parquet')
    rows = read_rows(study.out)
    assert table.column_names == list(rows[0])
    assert str(table.schema.field('closed_loop_cost').type) == 'double'
    assert str(table.schema.field('exit_code').type) == 'int64'
    assert str(table.schema.field('separation_ok').type) == 'bool'
    for got, want in zip(table.to_pylist(), rows):
        for key, text in want.items():
            value = got[key]
            if value is None:
                assert text == '', key
            elif isinstance(value, bool):
                assert text == ('true' if value else 'false'), key
            elif isinstance(value, (int, float)):
                assert float(text) == value, key
            else:
                assert text == value, key


def test_the_local_cluster_listens_on_localhost_and_runs_blas_on_one_thread(study):
    """Every TCP socket of the sweep's process and its workers is 127.0.0.1; BLAS 1 thread."""
    assert LOCALHOST in study.ips and study.ips <= {LOCALHOST}, study.ips
    for record in (study.out / 'runs').glob('*/run.json'):
        threads = json.loads(record.read_text())['blas_threads']
        assert threads and set(threads.values()) == {1}, threads


def test_the_figures_show_each_metric_against_each_field(study):
    """figures/<metric>.png and summary.png; the panels' data are the table's."""
    from team_control.sweep.figures import series

    figures = study.out / 'figures'
    names = {p.stem for p in figures.glob('*.png')}
    assert {'summary', 'closed_loop_cost', 'min_pairwise_distance', 'terminal_error_max',
            'wall_s'} <= names
    assert 'steps' not in names and 'cost_terms.total' not in names, 'constants, copies'
    for path in figures.glob('*.png'):
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    rows = read_rows(study.out)
    typed = [{**r, 'safety.rate': float(r['safety.rate']),
              'members[0].beta': float(r['members[0].beta']),
              'closed_loop_cost': float(r['closed_loop_cost']) if r['closed_loop_cost'] else None}
             for r in rows]
    vary = [('safety.rate', list(RATES)), ('members[0].beta', list(BETAS))]
    lines = series(typed, 'closed_loop_cost', 'safety.rate', vary)
    assert [line.label for line in lines] == ['members[0].beta = 4', 'members[0].beta = 6']
    for line, beta in zip(lines, BETAS):
        for k, rate in enumerate(RATES):
            want = sorted(r['closed_loop_cost'] for r in typed
                          if r['safety.rate'] == rate and r['members[0].beta'] == beta
                          and r['status'] == 'ok')
            assert sorted(line.samples[k]) == want
            assert len(want) == (0 if rate == 1.5 else SEEDS)
        assert line.statuses[2] == {'bad input': SEEDS}


def test_a_second_call_runs_what_is_not_finished_only(study, tmp_path):
    """Nothing again; then a changed value and a failed run: only those 4 + 1 run."""
    out = tmp_path / 'out'
    shutil.copytree(study.out, out)
    stamps = {p.parent.name: p.stat().st_mtime_ns for p in out.glob('runs/*/run.json')}
    before = (out / 'results.csv').read_bytes()
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert cli.main(['sweep', str(study.sweep), '-o', str(out), '--no-figures']) == 0
    assert 'nothing to run, all 12 were finished' in text.getvalue(), text.getvalue()
    assert (out / 'results.csv').read_bytes() == before
    assert {p.parent.name: p.stat().st_mtime_ns for p in out.glob('runs/*/run.json')} == stamps

    rows = read_rows(out)
    failed = next(r['run'] for r in rows if r['status'] == 'ok' and r['safety.rate'] == '1.0')
    record = out / 'runs' / failed / 'run.json'
    record.write_text(json.dumps({**json.loads(record.read_text()), 'status': 'failed',
                                  'exit_code': 1}))
    stamps = {p.parent.name: p.stat().st_mtime_ns for p in out.glob('runs/*/run.json')}
    changed = write_sweep(tmp_path / 'changed', rates=(0.75, 1.0, 1.5))
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert cli.main(['sweep', str(changed), '-o', str(out), '--no-figures',
                         '--workers', '2']) == 0
    assert '; 5 ran now on 2 workers (7 were finished before); ' in text.getvalue(), \
        text.getvalue()
    rows = read_rows(out)
    assert len(rows) == 12 and sorted({float(r['safety.rate']) for r in rows}) == [0.75, 1, 1.5]
    again = {p.parent.name: p.stat().st_mtime_ns for p in out.glob('runs/*/run.json')}
    kept = {r['run'] for r in rows if r['safety.rate'] != '0.75'} - {failed}
    assert len(kept) == 7 and all(again[run] == stamps[run] for run in kept)
    assert again[failed] != stamps[failed]
    assert all(r['status'] == 'ok' for r in rows if r['safety.rate'] != '1.5')


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOCALHOST, 0))
        return int(s.getsockname()[1])


@pytest.fixture
def dask_cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1 (the guide's commands)."""
    dask = Path(sys.executable).with_name('dask')
    port = _free_port()
    address = f'tcp://{LOCALHOST}:{port}'
    web = ['--no-dashboard', '--dashboard-address', f'{LOCALHOST}:0']
    logs = [open(tmp_path / f'{name}.log', 'w') for name in ('scheduler', 'w1', 'w2')]
    processes = [subprocess.Popen([str(dask), 'scheduler', '--host', LOCALHOST, '--port',
                                   str(port), *web], stdout=logs[0], stderr=logs[0])]
    try:
        for log in logs[1:]:
            processes.append(subprocess.Popen(
                [str(dask), 'worker', address, '--host', LOCALHOST, '--nthreads', '1', *web],
                stdout=log, stderr=log))
        from distributed import Client

        with Client(address, timeout='60s') as client:
            client.wait_for_workers(2, timeout=90)
            workers = set(client.scheduler_info(n_workers=-1)['workers'])
        yield address, workers, [p.pid for p in processes]
    finally:
        # the workers first (they say goodbye to the scheduler), then the scheduler
        for group in (processes[1:], processes[:1]):
            for process in group:
                process.terminate()
            for process in group:
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()
        for log in logs:
            log.close()


def test_a_real_scheduler_and_two_dask_workers_give_the_same_table(study, dask_cluster,
                                                                   tmp_path):
    """--scheduler tcp://127.0.0.1:PORT: the same rows (but wall_s), both workers used."""
    address, workers, pids = dask_cluster
    out = tmp_path / 'out'
    assert cli.main(['sweep', str(study.sweep), '-o', str(out), '--scheduler', address,
                     '--no-figures']) == 0
    ips = listening(pids)
    local, remote = read_rows(study.out), read_rows(out)
    assert len(remote) == 12
    assert list(local[0]) == list(remote[0])
    for a, b in zip(local, remote):
        assert {k: v for k, v in a.items() if k != 'wall_s'} == \
            {k: v for k, v in b.items() if k != 'wall_s'}
        for name in ('metrics.json', 'trajectory.csv', 'scenario.yaml'):
            here, there = study.out / 'runs' / a['run'] / name, out / 'runs' / b['run'] / name
            assert here.is_file() == there.is_file()
            if here.is_file():
                assert here.read_bytes() == there.read_bytes()
    used = {json.loads(p.read_text())['worker'] for p in out.glob('runs/*/run.json')}
    assert used == workers and len(workers) == 2
    assert LOCALHOST in ips and ips <= {LOCALHOST}, ips


@pytest.mark.parametrize('change, field', [
    ({'varry': {}}, "varry: unknown key (did you mean 'vary'?)"),
    ({'vary': {'members[3].beta': [1.0]}}, 'vary.members[3].beta: members has 3 entries'),
    ({'vary': {'safety.rate.x': [1.0]}}, 'vary.safety.rate.x: safety.rate is a number'),
    ({'vary': {'safety.rate': 0.5}}, 'vary.safety.rate: expected a non-empty list'),
    ({'vary': {'safety.rate': [0.5, 0.5]}}, 'vary.safety.rate[1]: 0.5 is given twice'),
    ({'vary': {'wind.gusts.seed': [1, 2]}}, 'vary.wind.gusts.seed: the seed of wind.gusts'),
    ({'vary': {'safety': [{}], 'safety.rate': [1.0]}}, 'vary.safety.rate: lies inside safety'),
    ({'seeds': 0}, 'seeds: expected an integer ≥ 1'),
    ({'jitter': {'start': -0.1}}, 'jitter.start: expected a number ≥ 0'),
    ({'jitter': {'starts': 0.1}}, "jitter.starts: unknown key (did you mean 'start'?)"),
    ({'run': 'flight'}, 'run: expected one of simulate, fly'),
    ({'scenario': 'missing.yaml'}, 'scenario: '),
    ({'labels': {'safety.gamma': 'x'}}, 'labels.safety.gamma: not a field of vary'),
])
def test_a_bad_sweep_file_is_one_line_naming_the_field(tmp_path, capsys, change, field):
    """Exit 2, one line on stderr: the sweep file, the field and what is wrong; no run."""
    path = write_sweep(tmp_path)
    data = {**yaml.safe_load(path.read_text()), **change}
    path.write_text(yaml.safe_dump(data))
    assert cli.main(['sweep', str(path), '-o', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith(f'team-control: error: {path}: {field}'), err
    assert not (tmp_path / 'out').exists()


def test_an_ill_posed_run_is_a_row_with_exit_code_3(tmp_path):
    """κ = 10 on every pair: the Riccati solution escapes; the row says where (exit 3)."""
    from team_control.sweep.grid import expand
    from team_control.sweep.run import run_one
    from team_control.sweep.sweep_file import load_sweep

    path = write_sweep(tmp_path, set={'kappa': {'uniform': 10.0}})
    spec = expand(load_sweep(path))[2]
    result = run_one(spec)
    assert (result.status, result.exit_code) == ('ill-posed', 3)
    assert result.error.startswith('ill-posed: the team gains Riccati solution escapes at t = ')
    assert 'metrics.json' not in result.files


@pytest.mark.ros
def test_run_fly_flies_each_run_in_its_own_domain_as_simulate_does(tmp_path):
    """run: fly, 2 flights at once: two domains (neither the session's), lockstep = simulate."""
    from team_control.numerics.closed_loop import wire_of
    from team_control.records.trajectory_csv import read_trajectory_csv
    from team_control.scenario_loader import load_scenario as sweep_scenario_file
    from team_control.sweep.grid import expand
    from team_control.sweep.run import run_one
    from team_control.sweep.runner import run_sweep
    from team_control.sweep.sweep_file import load_sweep

    def sweep_scenario(folder):
        return sweep_scenario_file(folder / 'scenario.yaml')

    sweep = load_sweep(write_sweep(tmp_path, vary={'safety.rate': [1.0]}, run='fly', steps=40))
    outcome = run_sweep(sweep, tmp_path / 'out', workers=2, figures=False)
    assert [row['status'] for row in outcome.rows] == ['ok'] * 2, outcome.rows
    domains = []
    for spec in expand(sweep):
        folder = tmp_path / 'out' / 'runs' / spec.run
        metrics = json.loads((folder / 'metrics.json').read_text())
        record = json.loads((folder / 'run.json').read_text())
        assert metrics['flight']['domain_id'] == str(record['ros_domain'])
        domains.append(record['ros_domain'])
        assert (folder / 'bag' / 'metadata.yaml').is_file()
        alone = run_one(type(spec)(**{**spec.__dict__, 'kind': 'simulate'}))
        assert alone.status == 'ok'
        sim = tmp_path / 'alone' / spec.run
        sim.mkdir(parents=True)
        (sim / 'trajectory.csv').write_bytes(alone.files['trajectory.csv'])
        flown = read_trajectory_csv(folder / 'trajectory.csv')
        # lockstep: the poses are simulate's positions in metres and back (test/flight/test_fly.py)
        assert np.array_equal(flown.x, wire_of(sweep_scenario(folder)).seen(
            read_trajectory_csv(sim / 'trajectory.csv').x))
        simulated = json.loads(alone.files['metrics.json'])
        for key in ('closed_loop_cost', 'min_pairwise_distance', 'max_containment'):
            assert metrics[key] == pytest.approx(simulated[key], rel=1e-9, abs=1e-12), key
    assert len(set(domains)) == 2 and str(os.environ['ROS_DOMAIN_ID']) not in map(str, domains)


def test_the_shipped_kappa_study_holds_the_papers_figure_3_run():
    """config/sweeps/paper_fig3_kappa.yaml: 6 × 6 × 2 runs; at (1.03, 1.05), paper_fig3's κ."""
    from team_control.scenario_loader import load_scenario, scenario_from_dict
    from team_control.sweep.grid import expand
    from team_control.sweep.sweep_file import load_sweep

    sweep = load_sweep(CONFIG / 'sweeps' / 'paper_fig3_kappa.yaml')
    runs = expand(sweep)
    assert len(runs) == 72 and len({run.run for run in runs}) == 72
    assert sweep.label('kappa[0][2]').startswith('κ12')
    paper = load_scenario(CONFIG / 'paper_fig3.yaml')
    paper_point = {'kappa[0][2]': 1.03, 'kappa[1][2]': 1.05}
    point = [run for run in runs if dict(run.values) == paper_point]
    assert [run.seed for run in point] == [0, 1]
    for run in point:
        used = scenario_from_dict(yaml.safe_load(run.scenario_text()))
        assert np.array_equal(used.kappa, paper.kappa)
        assert 0 < np.abs(used.starts - paper.starts).max() <= 0.01


def test_the_seed_is_the_gusts_seed_and_a_base_without_wind_gets_none(tmp_path):
    """wind.gusts.seed = the run's seed; without a wind block the seed only moves the starts."""
    from team_control.sweep.grid import expand
    from team_control.sweep.sweep_file import load_sweep

    gusty = write_sweep(tmp_path / 'gusty', vary={'safety.rate': [0.5]},
                        set={'wind': {'gusts': {'intensity': 0.2, 'correlation_time': 0.1,
                                                'seed': 99}}, 'safety.filter': 'none'})
    runs = expand(load_sweep(gusty))
    assert [(run.seed, run.scenario['wind']['gusts']['seed']) for run in runs] == [(0, 0), (1, 1)]
    assert runs[0].scenario['wind']['gusts']['intensity'] == 0.2
    calm = expand(load_sweep(write_sweep(tmp_path / 'calm', vary={'safety.rate': [0.5]})))
    assert all('wind' not in run.scenario for run in calm)


def test_the_documented_sweep_files_are_what_ships_and_what_loads():
    """docs/sweeps.md shows config/sweeps/paper_fig3_kappa.yaml; interface.md's example parses."""
    import re

    from team_control.sweep.sweep_file import KEYS

    guide = (ROOT / 'docs' / 'sweeps.md').read_text()
    section = guide[guide.index('# Sweeps'):]
    shown = yaml.safe_load(re.search(r'```yaml\n(.*?)```', section, re.S).group(1))
    assert shown == yaml.safe_load((CONFIG / 'sweeps' / 'paper_fig3_kappa.yaml').read_text())
    interface = (ROOT / 'docs' / 'interface.md').read_text()
    part = interface[interface.index('### Sweeps'):]
    example = yaml.safe_load(re.search(r'```yaml\n(.*?)```', part, re.S).group(1))
    assert set(example) == set(KEYS)


def test_runs_built_by_a_caller_run_once_and_fly_their_scenarios(tmp_path):
    """
    ``run_specs``: runs a caller built (a bench's generated scenarios), not a sweep file.

    Two scenarios (paper_fig3 at two rates) on one local worker: each record is 'ok', its
    metrics.json is what ``simulate`` gives for its scenario.yaml by hand; a second call on
    the same directory runs nothing (the progress callback is not called).
    """
    from team_control.sweep.grid import ID_LENGTH, run_key, RunSpec
    from team_control.sweep.runner import run_specs

    specs = []
    for rate in (0.5, 1.0):
        data = base_scenario(60)
        data['safety']['rate'] = rate
        key = run_key('simulate', 0, data)
        specs.append(RunSpec(run=key[:ID_LENGTH], key=key, kind='simulate', seed=0,
                             values=(('safety.rate', rate),), scenario=data))
    seen: list[str] = []
    records = run_specs(specs, tmp_path / 'out', workers=1,
                        progress=lambda spec, record: seen.append(spec.run))
    assert sorted(seen) == sorted(spec.run for spec in specs)
    costs = []
    for spec in specs:
        assert records[spec.run]['status'] == 'ok', records[spec.run]['error']
        assert records[spec.run]['key'] == spec.key
        run = tmp_path / 'out' / 'runs' / spec.run
        by_hand = tmp_path / f'hand-{spec.run}'
        assert cli.main(['simulate', str(run / 'scenario.yaml'), '-o', str(by_hand),
                         '--no-figures']) == 0
        mine = json.loads((run / 'metrics.json').read_text())
        assert mine == json.loads((by_hand / 'metrics.json').read_text())
        costs.append(mine['closed_loop_cost'])
    assert costs[0] != costs[1]          # the two scenarios were flown, not one twice
    seen.clear()
    again = run_specs(specs, tmp_path / 'out', workers=1,
                      progress=lambda spec, record: seen.append(spec.run))
    assert not seen and set(again) == {spec.run for spec in specs}
