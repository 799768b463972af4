"""
Time whole flights through ``team-control fly`` (every node its own process).

    python bench/flight.py [--ms 3,8,16] [--steps 1000] [--no-members] [--no-realtime]
                           [--env NAME=VALUE] [--keep DIR]

Lockstep cases: m = 3, 8, 16 members, 2-D, 1 000 steps, a 10 s flight (time_scale 10,
control period 10 ms), poses from /team/poses; and m = 16 with every /<member>/pose
(``--pose-source members``: m² pose deliveries per step instead of m). Realtime case:
m = 10 at 50 Hz (500 steps of 20 ms, the same 10 s flight).

The scenarios are written by the bench, in the style of config/paper_fig1.yaml: the
same moving circular tube (centre from the starts' centroid to the targets', Q = 0.25 I),
ω = 0.1, β ≈ 5.86, members on a circle of radius 0.3 inside it, κ ≈ 1.1 on a ring
(on the triangle for m = 3). Well-posed by the sufficient condition W(t) ⪰ 0:
λ_max(L_κ) ≤ 4 · 1.15 < min β / λ_max(Q) = 23.4.

For every case the bench waits until the machine is quiet (other processes below 0.3
cores, at most ``--quiet-wait`` s), runs ``fly --no-figures``, and samples /proc every
0.25 s: the CPU time of each process of the flight (DIR/logs/pids.json) and of the whole
machine. It reports the flight portion (from the simulator's last 'step 0/N' log line, i.e.
'flight starts' plus the wait for the controllers' plan, to 'flight complete'; metrics.json's
``flight.flight_wall_s``) as flight time over wall time, the whole ``fly`` command
(split into the time before the flight portion and after it), the cores each role used
during the flight portion and the
cores other processes used meanwhile (``background``: a run with background > 0.3 is
contended). Realtime: missed deadlines and the pose → command latency (median, p99)
from the simulator's final /diagnostics. A markdown table goes to stdout, progress to
stderr. Run directories go to a temporary directory (``--keep DIR`` keeps them).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

from _machine import cpu_counters, wait_for_quiet
import yaml

FLIGHT_SECONDS = 10.0
GOAL_SPEED_M = 16
GOAL_SPEED = 2.0
GOAL_P99_MS = 5.0
QUIET_CORES = 0.3
SAMPLE = 0.25
TICK = os.sysconf('SC_CLK_TCK')


# ---------------------------------------------------------------------------- scenarios

def bench_scenario(m: int, steps: int, flight_seconds: float = FLIGHT_SECONDS) -> dict:
    """Return the bench's 2-D scenario with ``m`` members (see the module docstring)."""
    start_c, target_c = [1.0 / 6.0, 1.0 / 6.0], [1.0, 1.0]
    members = []
    for i in range(m):
        a = 2.0 * math.pi * i / m + 0.25
        b = a + math.pi / m
        members.append({
            'name': f'uav{i + 1}',
            'start': [round(start_c[0] + 0.3 * math.cos(a), 6),
                      round(start_c[1] + 0.3 * math.sin(a), 6)],
            'target': [round(target_c[0] + 0.3 * math.cos(b), 6),
                       round(target_c[1] + 0.3 * math.sin(b), 6)],
            'beta': round(5.85 + 0.01 * (i % 3), 2)})
    names = [member['name'] for member in members]
    pairs = [(i, (i + 1) % m) for i in range(m)] if m > 2 else [(0, 1)]
    kappa = [[names[i], names[j], round(1.1 + 0.05 * ((i % 3) - 1), 2)] for i, j in pairs]
    shape = [[0.25, 0.0], [0.0, 0.25]]
    return {
        'name': f'bench_flight_m{m}',
        'dimension': 2,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': steps},
        'omega': 0.1,
        'min_separation': 0.05,
        'members': members,
        'kappa': kappa,
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': start_c, 'shape': shape},
            {'t': 1.0, 'center': target_c, 'shape': shape}]},
        'flight': {'time_scale': flight_seconds, 'length_scale': 10.0, 'altitude': 50.0},
    }


# ---------------------------------------------------------------------------- /proc

def process_cpu(pid: int) -> float | None:
    """Return utime + stime of ``pid`` in seconds (None once it is gone)."""
    try:
        with open(f'/proc/{pid}/stat') as stream:
            rest = stream.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(rest[11]) + int(rest[12])) / TICK


@dataclass
class Sample:
    """One look at the machine and the flight's processes."""

    wall: float
    busy: float
    cpu: dict[str, float]


@dataclass
class Case:
    """One bench case and its results."""

    label: str
    m: int
    steps: int
    pose_source: str = 'team'
    realtime: bool = False
    status: int | None = None
    fly_seconds: float = math.nan
    flight: dict = field(default_factory=dict)
    cores: dict[str, float] = field(default_factory=dict)
    background: float = math.nan
    quiet_before: float = math.nan
    startup: float = math.nan
    after: float = math.nan
    error: str = ''

    @property
    def period_ms(self) -> float:
        """Return the control period in ms."""
        return 1e3 * FLIGHT_SECONDS / self.steps


def role(name: str) -> str:
    """Return the role of a process named in pids.json."""
    return 'controllers' if name.startswith('controller_') else {
        'kinematic_simulator': 'simulator', 'flight_recorder': 'recorder',
        'ellipsoid_planner': 'planner'}.get(name, name)


def run_case(case: Case, workdir: Path, env: dict[str, str], quiet_wait: float) -> None:
    """Fly one case and fill in its results."""
    scenario = workdir / f'{case.label}.yaml'
    scenario.write_text(yaml.safe_dump(bench_scenario(case.m, case.steps), sort_keys=False))
    out = workdir / case.label
    case.quiet_before = wait_for_quiet(quiet_wait, QUIET_CORES)
    args = [sys.executable, '-m', 'team_control.cli', 'fly', str(scenario), '-o', str(out),
            '--no-figures', '--pose-source', case.pose_source]
    if case.realtime:
        args.append('--realtime')
    print(f'bench: {case.label} (m = {case.m}, {case.steps} steps, '
          f'{"realtime" if case.realtime else "lockstep"}, poses {case.pose_source}; machine '
          f'at {case.quiet_before:.2f} cores before)', file=sys.stderr, flush=True)
    samples: list[Sample] = []
    pids: dict[str, int] = {}
    start, start_wall = time.monotonic(), time.time()
    with open(workdir / f'{case.label}.out', 'wb') as log:
        fly = subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT)
        while fly.poll() is None:
            if 'kinematic_simulator' not in pids:
                try:
                    pids = json.loads((out / 'logs' / 'pids.json').read_text())['processes']
                except (OSError, ValueError, KeyError):
                    pids = {}
            cpu = {name: process_cpu(pid) for name, pid in pids.items()}
            samples.append(Sample(time.time(), cpu_counters()[0],
                                  {k: v for k, v in cpu.items() if v is not None}))
            time.sleep(SAMPLE)
    case.fly_seconds = time.monotonic() - start
    end_wall = time.time()
    case.status = fly.returncode
    if case.status != 0:
        case.error = (workdir / f'{case.label}.out').read_text(errors='replace')[-600:]
        return
    metrics = json.loads((out / 'metrics.json').read_text())
    case.flight = metrics['flight']
    flight_start, flight_end = _flight_window(out / 'logs' / 'kinematic_simulator.log')
    case.startup = flight_start - start_wall
    case.after = end_wall - flight_end
    window = [s for s in samples if flight_start <= s.wall <= flight_end]
    if len(window) >= 2:
        first, last = window[0], window[-1]
        span = last.wall - first.wall
        totals: dict[str, float] = {}
        for name in last.cpu:
            if name in first.cpu:
                totals[role(name)] = totals.get(role(name), 0.0) + last.cpu[name] - first.cpu[name]
        case.cores = {name: value / span for name, value in totals.items()}
        case.background = (last.busy - first.busy) / span - sum(case.cores.values())


def _flight_window(log: Path) -> tuple[float, float]:
    """
    Return the wall times of the last 'step 0/N' line and of the 'flight complete' line.

    In lockstep the simulator sends step 0 again until every controller has the plan; the
    last time is the one the controllers answered (``fly`` measures from it too).
    """
    from team_control.flight.processes import parse_log_line

    start = end = math.nan
    for line in log.read_text(errors='replace').splitlines():
        parsed = parse_log_line(line)
        if parsed is None:
            continue
        _, stamp, message = parsed
        if message.startswith('step 0/'):
            start = stamp
        elif message.startswith('flight complete'):
            end = stamp
    return start, end


# ---------------------------------------------------------------------------- report

def table(cases: list[Case]) -> list[str]:
    """Return the markdown table of the lockstep and realtime cases."""
    lines = ['| case | m | poses | mode | steps × period | flight portion (s) | '
             '× real time | whole fly (s): before + after | cores: sim / ctl (all) / rec | '
             'background | missed deadlines | latency median / p99 (ms) |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for case in cases:
        if case.status != 0:
            lines.append(f'| {case.label} | {case.m} | {case.pose_source} | '
                         f'{"realtime" if case.realtime else "lockstep"} | | FAILED '
                         f'(status {case.status}) | | {case.fly_seconds:.1f} | | | | |')
            continue
        f = case.flight
        wall = f.get('flight_wall_s', math.nan)
        c = case.cores
        cores = (f'{c.get("simulator", math.nan):.2f} / {c.get("controllers", math.nan):.2f} / '
                 f'{c.get("recorder", math.nan):.2f}')
        latency = f.get('latency_ms', {})
        realtime = (f'{f.get("missed_deadlines", 0)} (late ticks {f.get("late_ticks", 0)})',
                    f'{latency.get("median", math.nan):.2f} / {latency.get("p99", math.nan):.2f}'
                    ) if case.realtime else ('', '')
        lines.append(
            f'| {case.label} | {case.m} | {case.pose_source} | '
            f'{"realtime" if case.realtime else "lockstep"} | {case.steps} × '
            f'{case.period_ms:g} ms | {wall:.2f} | {FLIGHT_SECONDS / wall:.2f}× | '
            f'{case.fly_seconds:.1f}: {case.startup:.1f} + {case.after:.1f} | {cores} | '
            f'{case.background:.2f} | {realtime[0]} | '
            f'{realtime[1]} |')
    return lines


def goals(cases: list[Case]) -> list[str]:
    """Return the goal lines (MET / NOT MET)."""
    lines = []
    speed = [c for c in cases if not c.realtime and c.m == GOAL_SPEED_M
             and c.pose_source == 'team']
    for case in speed:
        wall = case.flight.get('flight_wall_s', math.inf) if case.status == 0 else math.inf
        ratio = FLIGHT_SECONDS / wall
        lines.append(f'- lockstep m = {case.m}: {ratio:.2f}× real time, goal ≥ {GOAL_SPEED:g}×: '
                     f'{"MET" if ratio >= GOAL_SPEED else "NOT MET"}')
    for case in [c for c in cases if c.realtime]:
        if case.status != 0:
            lines.append(f'- realtime m = {case.m}: FAILED (status {case.status})')
            continue
        missed = case.flight.get('missed_deadlines', 0) + case.flight.get('late_ticks', 0)
        p99 = case.flight.get('latency_ms', {}).get('p99', math.inf)
        lines.append(f'- realtime m = {case.m} at {1e3 / case.period_ms:g} Hz: missed deadlines '
                     f'{case.flight.get("missed_deadlines", 0)}, late ticks '
                     f'{case.flight.get("late_ticks", 0)}, goal 0: '
                     f'{"MET" if missed == 0 else "NOT MET"}')
        lines.append(f'- realtime m = {case.m}: pose → command latency p99 {p99:.2f} ms, goal ≤ '
                     f'{GOAL_P99_MS:g} ms: {"MET" if p99 <= GOAL_P99_MS else "NOT MET"}')
    contended = [c.label for c in cases if c.background > QUIET_CORES]
    if contended:
        lines.append(f'- contended runs (other processes > {QUIET_CORES} cores meanwhile): '
                     f'{", ".join(contended)}')
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the cases and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--ms', default='3,8,16', help='lockstep member counts (default 3,8,16)')
    parser.add_argument('--steps', type=int, default=1000, help='lockstep steps (default 1000)')
    parser.add_argument('--no-members', action='store_true',
                        help='skip m = 16 with pose_source members')
    parser.add_argument('--no-realtime', action='store_true', help='skip the realtime case')
    parser.add_argument('--realtime-m', type=int, default=10)
    parser.add_argument('--realtime-hz', type=float, default=50.0)
    parser.add_argument('--env', action='append', default=[], metavar='NAME=VALUE',
                        help='set an environment variable for fly and its nodes (repeatable)')
    parser.add_argument('--quiet-wait', type=float, default=60.0,
                        help='seconds to wait at most for a quiet machine before each case')
    parser.add_argument('--keep', metavar='DIR', help='keep the run directories in DIR')
    args = parser.parse_args(argv)

    ms = [int(m) for m in args.ms.split(',') if m]
    cases = [Case(f'lockstep_m{m}', m, args.steps) for m in ms]
    if not args.no_members:
        cases.append(Case(f'lockstep_m{GOAL_SPEED_M}_members', GOAL_SPEED_M, args.steps,
                          pose_source='members'))
    if not args.no_realtime:
        cases.append(Case(f'realtime_m{args.realtime_m}', args.realtime_m,
                          int(round(FLIGHT_SECONDS * args.realtime_hz)), realtime=True))
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get(
        'ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'))
    for item in args.env:
        name, _, value = item.partition('=')
        env[name] = value
    workdir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='bench_flight_'))
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        for case in cases:
            run_case(case, workdir, env, args.quiet_wait)
            if case.error:
                print(f'bench: {case.label} failed:\n{case.error}', file=sys.stderr)
    finally:
        if not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    extra = f'; {" ".join(args.env)}' if args.env else ''
    print(f'Flights through `team-control fly` ({os.cpu_count()} cores; flight '
          f'{FLIGHT_SECONDS:g} s{extra})\n')
    print('\n'.join(table(cases)))
    print()
    print('\n'.join(goals(cases)))
    return 0 if all(case.status == 0 for case in cases) else 1


if __name__ == '__main__':
    sys.exit(main())
