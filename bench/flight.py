"""
Time whole flights through ``team-control fly``, both deployments, against their floor.

    python bench/flight.py [--ms 3,16,64] [--steps 1000] [--pairs 5]
                           [--deployments separate,composed]
                           [--realtime-ms 4,8,10,12,16,24,32] [--no-realtime] [--members]
                           [--env NAME=VALUE] [--keep DIR]

Deployments: ``separate`` (one ``uav_controller`` process per member, ``fly``'s default)
and ``composed`` (``fly --compose``: every controller node in one ``uav_controllers``
process). Lockstep cases: m = 3, 16, 64 members, 2-D, 1 000 steps, a 10 s flight
(time_scale 10, control period 10 ms), poses from /team/poses (``--members``: m = 16 with
every /<member>/pose as well: m² pose deliveries per step instead of m). At m = 16 (the
goals' case) each deployment flies ``--pairs`` times (default 5), in interleaved pairs
(separate, composed; composed, separate; …): the goal lines give the median speed and the
median of the pairs' ratios, with every pair's (on this project's VM one run of each is
not a measurement of their ratio: see PAIRS). The floor of every
case is ``team-control simulate --no-figures`` of the same scenario (the same numerics,
no middleware), timed in the same run as a whole process and, in a process of its own,
its closed loop alone (``simulate_plan``: what a flight does from step 0 to the end): the
table gives the whole ``fly`` over the whole ``simulate``, and the flight portion over
the closed loop — the ROS overhead against its floor. Realtime: for each deployment, m is
raised through ``--realtime-ms`` at 50 Hz (500 steps of 20 ms, the same 10 s flight) until a flight
misses a deadline twice (an m that misses one is flown once more: a single stall of the
host, a tick 10–30 ms late now and then on this VM, is not the rate's limit); the largest
m that held 50 Hz with 0 missed deadlines (and 0 late ticks) in a run is reported, with
the pose → command latency of every run. The composed m = GOAL_REALTIME_M (the goal's
case) is flown even when the sweep stopped below it; its goal is judged on its first
run, never on a retry.

The scenarios are written by the bench, in the style of config/paper_fig1.yaml: the
same moving circular tube (centre from the starts' centroid to the targets', Q = 0.25 I),
ω = 0.1, β ≈ 5.86, members on a circle of radius 0.3 inside it, κ ≈ 1.1 on a ring
(on the triangle for m = 3). Well-posed by the sufficient condition W(t) ⪰ 0:
λ_max(L_κ) ≤ 4 · 1.15 < min β / λ_max(Q) = 23.4.

For every case the bench waits until the machine is quiet (other processes below 0.3
cores, at most ``--quiet-wait`` s), times a fixed pure-Python loop (``probe``, ms: the
host's speed at that moment), runs ``fly --no-figures``, and samples /proc every
0.25 s: the CPU time of each process of the flight (DIR/logs/pids.json) and of the whole
machine. It reports the flight portion (from the simulator's last 'step 0/N' log line to
'flight complete'; metrics.json's ``flight.flight_wall_s``) as flight time over wall time,
the whole ``fly`` command split into start-up (fly's start to step 0) and the time after
the flight, the cores each role used during the flight portion and the cores other
processes used meanwhile (``background``: a run with background > 0.3 is contended),
and the context switches per control step of every thread of the flight's processes,
voluntary (a thread that waits: a wake-up) and involuntary (a thread preempted while it
could run). Realtime: missed deadlines and the pose → command latency (median, p99) from the
simulator's final /diagnostics. A markdown table goes to stdout, progress to stderr. Run
directories go to a temporary directory (``--keep DIR`` keeps them).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from _machine import cpu_counters, probe_ms, wait_for_quiet
import yaml

FLIGHT_SECONDS = 10.0
GOAL_SPEED_M = 16
GOAL_SPEED = 2.0
"""Composed lockstep m = 16: ≥ 2× real time, and ≥ 2× the separate deployment's speed."""
GOAL_LARGE_M = 64
GOAL_LARGE_SPEED = 0.5
GOAL_STARTUP_S = 4.0
GOAL_REALTIME_M = 10
GOAL_P99_MS = 5.0
DEPLOYMENTS = ('separate', 'composed')
PAIRS = 5
"""Lockstep m = GOAL_SPEED_M: runs of each deployment, in interleaved pairs. One run of
each is not a measurement of their ratio here: the same flight, back to back, ran 4.0×
and 5.9× real time, and the same pure-Python loop on the idle VM 1× to 2× its best time
(bench/README, "fifth pass"); the goals use the median over the pairs."""
QUIET_CORES = 0.3
SAMPLE = 0.25
SWITCHES_EVERY = 2
"""Context switches are read every 2nd sample: a file per thread, ~300 at m = 16 separate
(~6 ms, ~1 % of a core at this rate)."""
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


def process_switches(pid: int) -> tuple[int, int] | None:
    """
    Return the (voluntary, involuntary) context switches of every thread of ``pid``.

    Summed over /proc/PID/task/*/status (None once the process is gone). A thread that
    ended since the last look takes its switches with it: rare during a flight.
    """
    try:
        tasks = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return None
    voluntary = involuntary = 0
    for task in tasks:
        try:
            with open(f'/proc/{pid}/task/{task}/status') as stream:
                for line in stream:
                    if line.startswith('voluntary_ctxt_switches'):
                        voluntary += int(line.split()[1])
                    elif line.startswith('nonvoluntary_ctxt_switches'):
                        involuntary += int(line.split()[1])
        except OSError:
            continue
    return voluntary, involuntary


@dataclass
class Sample:
    """One look at the machine and the flight's processes."""

    wall: float
    busy: float
    cpu: dict[str, float]
    switches: dict[str, tuple[int, int]] | None = None
    """Every SWITCHES_EVERY-th sample: context switches of each process (process_switches)."""


@dataclass
class Case:
    """One bench case and its results."""

    label: str
    m: int
    steps: int
    pose_source: str = 'team'
    realtime: bool = False
    deployment: str = 'separate'
    floor_seconds: float = math.nan
    """``simulate --no-figures`` of the same scenario, whole process (s)."""
    floor_loop_seconds: float = math.nan
    """The offline closed loop alone (``simulate_plan``, in a process of its own) (s)."""
    status: int | None = None
    fly_seconds: float = math.nan
    flight: dict = field(default_factory=dict)
    cores: dict[str, float] = field(default_factory=dict)
    switches_per_step: tuple[float, float] = (math.nan, math.nan)
    """Context switches per control step during the flight portion, every thread of every
    process of the flight: (voluntary, involuntary). An involuntary one is a thread
    preempted while it could run: on two cores, the cost of more runnable threads than
    cores at the moments a step's chain (poses → commands → poses) needs one."""
    background: float = math.nan
    quiet_before: float = math.nan
    probe: float = math.nan
    """_machine.probe_ms() right before the flight: the host's speed at that moment."""
    pair: int = 0
    """The m = GOAL_SPEED_M lockstep runs: which interleaved pair (1, 2, ...; 0: not paired)."""
    retry: bool = False
    """A realtime case flown again after its first run missed a deadline (main)."""
    in_sweep: bool = True
    """False: the goal's realtime case, flown after the sweep stopped below it."""
    startup: float = math.nan
    after: float = math.nan
    error: str = ''

    @property
    def period_ms(self) -> float:
        """Return the control period in ms."""
        return 1e3 * FLIGHT_SECONDS / self.steps


def role(name: str) -> str:
    """Return the role of a process named in pids.json."""
    return 'controllers' if 'controller' in name else {
        'kinematic_simulator': 'simulator', 'flight_recorder': 'recorder',
        'ellipsoid_planner': 'planner'}.get(name, name)


def run_case(case: Case, workdir: Path, env: dict[str, str], quiet_wait: float) -> None:
    """Fly one case and fill in its results."""
    scenario = workdir / f'{case.label}.yaml'
    scenario.write_text(yaml.safe_dump(bench_scenario(case.m, case.steps), sort_keys=False))
    out = workdir / case.label
    case.quiet_before = wait_for_quiet(quiet_wait, QUIET_CORES)
    case.probe = probe_ms()
    args = [sys.executable, '-m', 'team_control.cli', 'fly', str(scenario), '-o', str(out),
            '--no-figures', '--pose-source', case.pose_source]
    if case.realtime:
        args.append('--realtime')
    if case.deployment == 'composed':
        args.append('--compose')
    print(f'bench: {case.label} (m = {case.m}, {case.steps} steps, '
          f'{"realtime" if case.realtime else "lockstep"}, poses {case.pose_source}, '
          f'{case.deployment}; machine at {case.quiet_before:.2f} cores before, probe '
          f'{case.probe:.1f} ms)',
          file=sys.stderr, flush=True)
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
            switches = None
            if pids and len(samples) % SWITCHES_EVERY == 0:
                read = {name: process_switches(pid) for name, pid in pids.items()}
                switches = {k: v for k, v in read.items() if v is not None}
            samples.append(Sample(time.time(), cpu_counters()[0],
                                  {k: v for k, v in cpu.items() if v is not None}, switches))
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
    counted = [s for s in window if s.switches]
    flight_wall = case.flight.get('flight_wall_s', math.nan)
    if len(counted) >= 2 and flight_wall > 0:
        first, last = counted[0], counted[-1]
        steps = case.steps * (last.wall - first.wall) / flight_wall
        both = [name for name in last.switches if name in first.switches]
        case.switches_per_step = tuple(
            sum(last.switches[name][j] - first.switches[name][j] for name in both) / steps
            for j in (0, 1))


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


LOOP_ONLY = """
import json, sys, time
from team_control.numerics.closed_loop import simulate_plan
from team_control.numerics.plan import make_plan
from team_control.scenario_loader import load_scenario
plan = make_plan(load_scenario(sys.argv[1]))
start = time.perf_counter()
simulate_plan(plan)
print(json.dumps({'loop_s': time.perf_counter() - start}))
"""
"""The floor's closed loop alone: what a flight's portion from step 0 to the end does."""


def run_floor(case: Case, workdir: Path, env: dict[str, str], quiet_wait: float,
              floors: dict[tuple[int, int], tuple[float, float]]) -> None:
    """Time ``simulate --no-figures`` and its closed loop once per (m, steps)."""
    key = (case.m, case.steps)
    if key not in floors:
        scenario = workdir / f'floor_m{case.m}_{case.steps}.yaml'
        scenario.write_text(yaml.safe_dump(bench_scenario(case.m, case.steps), sort_keys=False))
        wait_for_quiet(quiet_wait, QUIET_CORES)
        start = time.monotonic()
        done = subprocess.run([sys.executable, '-m', 'team_control.cli', 'simulate',
                               str(scenario), '-o', str(workdir / f'floor_m{case.m}'),
                               '--no-figures'], env=env, capture_output=True, text=True)
        whole = time.monotonic() - start if done.returncode == 0 else math.nan
        loop = subprocess.run([sys.executable, '-c', LOOP_ONLY, str(scenario)], env=env,
                              capture_output=True, text=True)
        loop_s = json.loads(loop.stdout)['loop_s'] if loop.returncode == 0 else math.nan
        floors[key] = (whole, loop_s)
        print(f'bench: floor m = {case.m}: simulate took {whole:.2f} s, its closed loop '
              f'{loop_s:.3f} s', file=sys.stderr, flush=True)
    case.floor_seconds, case.floor_loop_seconds = floors[key]


# ---------------------------------------------------------------------------- report

def table(cases: list[Case]) -> list[str]:
    """Return the markdown table of the lockstep and realtime cases."""
    lines = ['| case | m | controllers | mode | steps × period | flight portion (s) | '
             '× real time | floor: simulate, its loop (s) | fly / simulate, flight / loop | '
             'whole fly (s): start-up + after | cores: sim / ctl (all) / rec | background | '
             'probe (ms) | context switches per step: voluntary / involuntary | '
             'missed deadlines | latency median / p99 (ms) |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for case in cases:
        mode = 'realtime' if case.realtime else 'lockstep'
        if case.status != 0:
            lines.append(f'| {case.label} | {case.m} | {case.deployment} | {mode} | | FAILED '
                         f'(status {case.status}) | | | | {case.fly_seconds:.1f} | | | '
                         f'{case.probe:.1f} | | | |')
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
        floor = (f'{case.floor_seconds:.2f}, {case.floor_loop_seconds:.3f} | '
                 f'{case.fly_seconds / case.floor_seconds:.1f}×, '
                 f'{wall / case.floor_loop_seconds:.0f}×' if not case.realtime else ' | ')
        lines.append(
            f'| {case.label} | {case.m} | {case.deployment} | {mode} | {case.steps} × '
            f'{case.period_ms:g} ms | {wall:.2f} | {FLIGHT_SECONDS / wall:.2f}× | {floor} | '
            f'{case.fly_seconds:.1f}: {case.startup:.1f} + {case.after:.1f} | {cores} | '
            f'{case.background:.2f} | {case.probe:.1f} | {case.switches_per_step[0]:.1f} / '
            f'{case.switches_per_step[1]:.1f} | {realtime[0]} | {realtime[1]} |')
    return lines


def speed(case: Case | None) -> float:
    """Return a lockstep case's × real time (0 if it failed or is missing)."""
    if case is None or case.status != 0:
        return 0.0
    return FLIGHT_SECONDS / case.flight.get('flight_wall_s', math.inf)


def held(case: Case) -> bool:
    """Return whether a realtime case held its rate: no missed deadline, no late tick."""
    return case.status == 0 and (case.flight.get('missed_deadlines', 0)
                                 + case.flight.get('late_ticks', 0)) == 0


def spread(values: list[float], unit: str = '×') -> str:
    """Return ' (median of N runs, min–max)' for more than one value, else ''."""
    if len(values) < 2:
        return ''
    gap = '' if unit == '×' else ' '
    return f' (median of {len(values)} runs, {min(values):.2f}–{max(values):.2f}{gap}{unit})'


def met(ok: bool) -> str:
    """MET or NOT MET."""
    return 'MET' if ok else 'NOT MET'


def goals(cases: list[Case]) -> list[str]:
    """Return the goal lines (MET / NOT MET)."""
    lines = []

    def lockstep(m: int, deployment: str) -> list[Case]:
        return [c for c in cases if not c.realtime and c.m == m and c.pose_source == 'team'
                and c.deployment == deployment]

    composed, separate = lockstep(GOAL_SPEED_M, 'composed'), lockstep(GOAL_SPEED_M, 'separate')
    if composed:
        speeds = [speed(c) for c in composed]
        fast = statistics.median(speeds)
        lines.append(f'- composed lockstep m = {GOAL_SPEED_M}: {fast:.2f}× '
                     f'real time{spread(speeds)}, goal ≥ {GOAL_SPEED:g}×: '
                     f'{met(fast >= GOAL_SPEED)}')
        pairs = {c.pair: [c] for c in composed}
        for c in separate:
            pairs.setdefault(c.pair, []).append(c)
        ratios = [speed(a) / speed(b) if speed(b) else math.inf
                  for a, b in (pair for pair in pairs.values() if len(pair) == 2)]
        if ratios:
            median = statistics.median(ratios)
            each = ', '.join(f'{r:.2f}×' for r in ratios)
            lines.append(f'- composed / separate at m = {GOAL_SPEED_M}: {median:.2f}× '
                         + (f'(median of {len(ratios)} interleaved pairs: {each}; ≥ 2× in '
                            f'{sum(r >= 2.0 for r in ratios)}) ' if len(ratios) > 1 else '')
                         + f'(separate {statistics.median(speed(c) for c in separate):.2f}× '
                         f'real time), goal ≥ 2×: {met(median >= 2.0)}')
        startups = [c.startup for c in composed]
        startup = statistics.median(startups)
        lines.append(f'- start-up (fly to step 0), composed m = {GOAL_SPEED_M}: '
                     f'{startup:.1f} s{spread(startups, "s")}, goal ≤ '
                     f'{GOAL_STARTUP_S:g} s: {met(startup <= GOAL_STARTUP_S)}')
    large = next(iter(lockstep(GOAL_LARGE_M, 'composed')), None)
    if large is not None:
        lines.append(f'- composed lockstep m = {GOAL_LARGE_M}: {speed(large):.2f}× real time, '
                     f'goal ≥ {GOAL_LARGE_SPEED:g}×: {met(speed(large) >= GOAL_LARGE_SPEED)}')
    for deployment in DEPLOYMENTS:
        sweep = [c for c in cases if c.realtime and c.deployment == deployment]
        if not sweep:
            continue
        swept = [c for c in sweep if c.in_sweep]
        good = [c.m for c in swept if held(c)]
        tried = ', '.join(f'{c.m} again' if c.retry else str(c.m) for c in swept)
        lines.append(f'- realtime 50 Hz, {deployment}: largest m with 0 missed deadlines: '
                     f'{max(good) if good else "none"} (tried {tried})')
        target = next((c for c in sweep if c.m == GOAL_REALTIME_M and not c.retry), None)
        if target is None or deployment != 'composed':
            continue
        p99 = target.flight.get('latency_ms', {}).get('p99', math.inf)
        lines.append(f'- realtime m = {GOAL_REALTIME_M}, composed: missed deadlines '
                     f'{target.flight.get("missed_deadlines", "?")}, late ticks '
                     f'{target.flight.get("late_ticks", "?")}, goal 0: {met(held(target))}; '
                     f'latency p99 {p99:.2f} ms, goal ≤ {GOAL_P99_MS:g} ms: '
                     f'{met(p99 <= GOAL_P99_MS)}')
    contended = [c.label for c in cases if c.background > QUIET_CORES]
    if contended:
        lines.append(f'- contended runs (other processes > {QUIET_CORES} cores meanwhile): '
                     f'{", ".join(contended)}')
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the cases and print the table."""
    from _machine import describe

    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--ms', default='3,16,64', help='lockstep member counts (default 3,16,64)')
    parser.add_argument('--steps', type=int, default=1000, help='lockstep steps (default 1000)')
    parser.add_argument('--pairs', type=int, default=PAIRS,
                        help=f'lockstep m = {GOAL_SPEED_M}: fly both deployments this many times, '
                             f'in interleaved pairs; the goals use the medians (default {PAIRS})')
    parser.add_argument('--deployments', default=','.join(DEPLOYMENTS),
                        help='separate, composed or both (default both)')
    parser.add_argument('--members', action='store_true',
                        help='also m = 16 with pose_source members')
    parser.add_argument('--no-realtime', action='store_true', help='skip the realtime sweep')
    parser.add_argument('--realtime-ms', default='4,8,10,12,16,24,32',
                        help='realtime member counts, tried in order until one misses a '
                             'deadline in two runs (default 4,8,10,12,16,24,32)')
    parser.add_argument('--realtime-hz', type=float, default=50.0)
    parser.add_argument('--env', action='append', default=[], metavar='NAME=VALUE',
                        help='set an environment variable for fly and its nodes (repeatable)')
    parser.add_argument('--quiet-wait', type=float, default=60.0,
                        help='seconds to wait at most for a quiet machine before each case')
    parser.add_argument('--keep', metavar='DIR', help='keep the run directories in DIR')
    args = parser.parse_args(argv)

    deployments = [d for d in args.deployments.split(',') if d]
    bad = [d for d in deployments if d not in DEPLOYMENTS]
    if bad:
        parser.error(f'--deployments: unknown {bad[0]!r} (separate, composed)')
    ms = [int(m) for m in args.ms.split(',') if m]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get(
        'ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'))
    for item in args.env:
        name, _, value = item.partition('=')
        env[name] = value
    workdir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='bench_flight_'))
    workdir.mkdir(parents=True, exist_ok=True)
    cases: list[Case] = []
    floors: dict[tuple[int, int], tuple[float, float]] = {}
    try:
        for m in ms:
            runs = max(1, args.pairs) if m == GOAL_SPEED_M else 1
            for pair in range(1, runs + 1):
                # ABBA: a drift of the host's speed over the pairs favours neither
                for deployment in deployments if pair % 2 else deployments[::-1]:
                    label = f'lockstep_m{m}_{deployment}' + (f'_{pair}' if runs > 1 else '')
                    case = Case(label, m, args.steps, deployment=deployment,
                                pair=pair if runs > 1 else 0)
                    run_floor(case, workdir, env, args.quiet_wait, floors)
                    run_case(case, workdir, env, args.quiet_wait)
                    cases.append(case)
        if args.members:
            for deployment in deployments:
                case = Case(f'lockstep_m{GOAL_SPEED_M}_members_{deployment}', GOAL_SPEED_M,
                            args.steps, pose_source='members', deployment=deployment)
                run_floor(case, workdir, env, args.quiet_wait, floors)
                run_case(case, workdir, env, args.quiet_wait)
                cases.append(case)
        if not args.no_realtime:
            steps = int(round(FLIGHT_SECONDS * args.realtime_hz))
            sweep_ms = [int(m) for m in args.realtime_ms.split(',') if m]

            def fly_realtime(m: int, deployment: str, suffix: str = '', **fields) -> Case:
                case = Case(f'realtime_m{m}_{deployment}{suffix}', m, steps, realtime=True,
                            deployment=deployment, **fields)
                run_case(case, workdir, env, args.quiet_wait)
                cases.append(case)
                return case

            for deployment in deployments:
                for m in sweep_ms:
                    # a miss: once more (see the module docstring)
                    if (not held(fly_realtime(m, deployment))
                            and not held(fly_realtime(m, deployment, '_again', retry=True))):
                        break
                if (deployment == 'composed' and GOAL_REALTIME_M in sweep_ms
                        and not any(c.realtime and c.deployment == deployment
                                    and c.m == GOAL_REALTIME_M for c in cases)):
                    fly_realtime(GOAL_REALTIME_M, deployment, in_sweep=False)
        for case in cases:
            if case.error:
                print(f'bench: {case.label} failed:\n{case.error}', file=sys.stderr)
    finally:
        if not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    extra = f'; {" ".join(args.env)}' if args.env else ''
    print(f'Flights through `team-control fly` on {describe()} (flight {FLIGHT_SECONDS:g} s'
          f'{extra})\n')
    print('\n'.join(table(cases)))
    print()
    print('\n'.join(goals(cases)))
    return 0 if all(case.status == 0 for case in cases) else 1


if __name__ == '__main__':
    sys.exit(main())
