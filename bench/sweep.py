"""
Time ``team-control sweep`` with 1 and 2 local workers, and a resumed sweep, in one run.

    python bench/sweep.py [--pairs 2] [--seeds 4] [--steps 1000] [--quiet-wait 60]
                          [--keep DIR]

The study: config/paper_fig3.yaml (``--steps`` control steps) over safety.rate ∈ {0.25,
0.5, 0.75, 1.0} × members[0].beta ∈ {4, 6}, ``--seeds`` seeds with a start jitter of
0.01 — 8 × seeds runs of ``simulate`` (32 by default), each about half a second of one
core: the cluster's start and the figures are then a small part, as in a real study.
Every timed call is the whole command in a fresh process, as a user runs it, into a fresh
directory: the local cluster's start, the runs, the table and the figures, and the
cluster's close (``--workers 1`` and ``--workers 2``). The two are timed in ``--pairs``
interleaved pairs (1, 2; 2, 1; …), each pair's ratio t(2 workers) / t(1 worker) reported,
and the goal judged on their median: at most 0.75 on a 2-core machine. Then the same
sweep is called again on the directory of the last 2-worker run: the resume, which finds
every run finished, over that first call (goal: at most 0.25). The 1- and 2-worker tables
are compared (every column but wall_s): the same rows.

Contention: before each timed call the bench waits (at most ``--quiet-wait`` s) until the
other processes of the machine use less than 0.3 cores, and it reports the cores they
used *during* the call (/proc/stat's busy time less the call's own, from getrusage of
its waited-for process tree, over its wall time): a call with more than 0.3 was
contended, and so is a ratio that involves one. The table also gives the cores the
sweep itself used (its process tree's CPU time over its wall time): 2 workers on a
quiet 2-core machine use close to 2. Markdown to stdout, progress to stderr.
"""

from __future__ import annotations

import argparse
import csv
import os
from pathlib import Path
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from _machine import cpu_counters, probe_ms, wait_for_quiet
from planner import machine_lines
import yaml

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CONTENDED = 0.3
GOAL_SPEEDUP = 0.75
GOAL_RESUME = 0.25


def write_study(folder: Path, seeds: int, steps: int) -> Path:
    """Write the base scenario and the sweep file; return the sweep file."""
    base = yaml.safe_load((ROOT / 'config' / 'paper_fig3.yaml').read_text())
    base['horizon']['steps'] = steps
    (folder / 'base.yaml').write_text(yaml.safe_dump(base, sort_keys=False))
    sweep = {'scenario': 'base.yaml', 'run': 'simulate',
             'vary': {'safety.rate': [0.25, 0.5, 0.75, 1.0], 'members[0].beta': [4.0, 6.0]},
             'seeds': seeds, 'jitter': {'start': 0.01}}
    path = folder / 'bench_sweep.yaml'
    path.write_text(yaml.safe_dump(sweep, sort_keys=False))
    return path


def children_cpu() -> float:
    """CPU seconds of every waited-for descendant so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_sweep(sweep: Path, out: Path, args: list[str], quiet_wait: float) -> dict:
    """Run ``team-control sweep`` once in a fresh process; its wall time and the contention."""
    before = wait_for_quiet(quiet_wait, CONTENDED) if quiet_wait > 0 else float('nan')
    probe = probe_ms()
    busy0, _ = cpu_counters()
    cpu0 = children_cpu()
    start = time.perf_counter()
    done = subprocess.run([sys.executable, '-m', 'team_control.cli', 'sweep', str(sweep),
                           '-o', str(out), *args], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    cpu = children_cpu() - cpu0
    busy1, _ = cpu_counters()
    if done.returncode != 0:
        raise SystemExit(f'sweep failed ({done.returncode}): {done.stderr[-2000:]}')
    others = max(0.0, (busy1 - busy0 - cpu) / wall)
    summary = done.stdout.splitlines()[0] if done.stdout else ''
    return {'wall': wall, 'cpu': cpu, 'others': others, 'before': before, 'probe': probe,
            'summary': summary}


def table(out: Path) -> list[dict[str, str]]:
    """results.csv without wall_s."""
    with (out / 'results.csv').open(newline='') as fh:
        return [{k: v for k, v in row.items() if k != 'wall_s'} for row in csv.DictReader(fh)]


def main() -> int:
    """Run the bench; print the report."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--pairs', type=int, default=2, help='interleaved 1/2-worker pairs')
    parser.add_argument('--seeds', type=int, default=4, help='seeds per grid point (8 points)')
    parser.add_argument('--steps', type=int, default=1000, help='control steps of each run')
    parser.add_argument('--quiet-wait', type=float, default=60.0, metavar='S',
                        help='wait at most S s before each timed call for < 0.3 cores of '
                             'other processes (0: do not wait)')
    parser.add_argument('--keep', metavar='DIR', help='keep the sweep directories here')
    args = parser.parse_args()

    env = {k: v for k, v in os.environ.items() if k.endswith('_NUM_THREADS')}
    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='bench-sweep-'))
    folder.mkdir(parents=True, exist_ok=True)
    sweep = write_study(folder, args.seeds, args.steps)
    runs = 8 * args.seeds
    results: dict[int, list[dict]] = {1: [], 2: []}
    last: dict[int, Path] = {}
    started = time.perf_counter()
    for pair in range(args.pairs):
        for workers in ((1, 2) if pair % 2 == 0 else (2, 1)):
            out = folder / f'w{workers}_p{pair}'
            shutil.rmtree(out, ignore_errors=True)
            res = timed_sweep(sweep, out, ['--workers', str(workers)], args.quiet_wait)
            results[workers].append(res)
            last[workers] = out
            sys.stderr.write(f'pair {pair + 1}, {workers} worker(s): {res["wall"]:.2f} s, '
                             f'other processes {res["before"]:.2f} before / '
                             f'{res["others"]:.2f} during (cores); {res["summary"]}\n')
    resume = timed_sweep(sweep, last[2], ['--workers', '2'], args.quiet_wait)
    sys.stderr.write(f'resume: {resume["wall"]:.2f} s; {resume["summary"]}\n')
    same = table(last[1]) == table(last[2])

    print('## bench/sweep.py\n')
    print('\n'.join(machine_lines(env)))
    print(f'- study: config/paper_fig3.yaml at {args.steps} steps, 4 rates × 2 betas × '
          f'{args.seeds} seeds = {runs} runs of simulate, start jitter 0.01\n')
    print("| pair | 1 worker (s) | 2 workers (s) | ratio 2/1 | the sweep's cores 1 / 2 "
          '| others during 1 / 2 (cores) | probe 1 / 2 (ms) |')
    print('|---|---|---|---|---|---|---|')
    ratios = []
    for k, (one, two) in enumerate(zip(results[1], results[2])):
        ratio = two['wall'] / one['wall']
        ratios.append(ratio)
        flag = ' (contended)' if max(one['others'], two['others']) > CONTENDED else ''
        print(f'| {k + 1} | {one["wall"]:.2f} | {two["wall"]:.2f} | {ratio:.3f}{flag} | '
              f'{one["cpu"] / one["wall"]:.2f} / {two["cpu"] / two["wall"]:.2f} | '
              f'{one["others"]:.2f} / {two["others"]:.2f} | {one["probe"]:.1f} / '
              f'{two["probe"]:.1f} |')
    median = statistics.median(ratios)
    contended = any(r['others'] > CONTENDED for r in results[1] + results[2])
    first = results[2][-1]['wall']
    resumed = resume['wall'] / first
    print(f'\n- 2 workers / 1 worker, median of {len(ratios)} pairs: **{median:.3f}** (goal ≤ '
          f'{GOAL_SPEEDUP}: {"met" if median <= GOAL_SPEEDUP else "NOT met"})'
          + ('; measured CONTENDED (other processes > 0.3 cores during a call)'
             if contended else ''))
    print(f'- resume (every run finished) {resume["wall"]:.2f} s over the 2-worker call that '
          f'ran them {first:.2f} s: **{resumed:.3f}** (goal ≤ {GOAL_RESUME}: '
          f'{"met" if resumed <= GOAL_RESUME else "NOT met"}); others during it '
          f'{resume["others"]:.2f} cores')
    print(f'- the 1- and 2-worker tables (all columns but wall_s): '
          f'{"the same" if same else "DIFFERENT"}')
    print(f'\n(total bench wall time {time.perf_counter() - started:.0f} s)')
    if not args.keep:
        shutil.rmtree(folder, ignore_errors=True)
    return 0 if same else 1


if __name__ == '__main__':
    sys.exit(main())
