"""
The team on a network (``fly --network hosts``): loss, a blackout, a thin link.

    sudo python bench/network.py [--cases loss0,loss1,loss5,loss20,blackout,2mbit]
                                 [--plan-ms 4,16,64] [--plan-rate 2mbit]
                                 [--plan-baseline-ms 4,16] [--plan-peers-ms 4,16] [--keep DIR]

Flight cases: a realtime flight of a 4-member 2-D team (config/paper_fig1.yaml and a fourth
member, 200 steps of 40 ms: an 8 s flight, as test/flight/test_network_hosts.py flies) with every
controller, the planner and the simulator on hosts of their own, at 0, 1, 5 and 20 % loss
on every UAV host's link, with ``uav2`` cut off from 3 s to 4 s of flight (no loss), and
with every UAV link limited to 2 Mbit/s (no loss). For each: the closest pair on the
simulator's true poses (metrics.json ``min_pairwise_distance``: exact on the
piecewise-linear path, from the bag), the largest terminal error, the commands lost
(member-steps with no command stamped on them in the bag, which the recorder writes on the
simulator's host; and the simulator's ticks that found no command of their step,
``missed_deadlines``, and that flew zero velocity for a command older than
``command_timeout``), the largest pose age a controller's rows used (``max_pose_age_s``
on /diagnostics) and the plan distribution time (below). The baseline is the same flight
without ``--network`` (one host, shared memory), flown in the same run.

Plan cases (``--plan-ms``): the time from the planner's start to every controller holding
its plan (its 'taking plan' log line), over ``--plan-rate`` links, for a 3-D team of m
members and 1 000 steps (bench/flight.py's circle team lifted to 3-D): fly starts, the bench
waits for every controller's line, then stops fly (SIGINT; the flight itself is not
flown). The planner's start is its process' start time (/proc); the time from its
'published on' line to the last 'taking plan' (the network's share) and its own computing
time (its 'computed in' figure) are given apart: on a loaded machine most of the rest is
the processes' start-up. The message sizes are those of the plan computed here, as the
planner publishes them (packed: team_control/ros/plan_codec.py) and as they were before
(``--plan-baseline-ms``, default 4 and 16: the same flight with a planner that publishes
them unpacked, every axis of a per_axis K sent, flown in the same run just before; its
executables are this checkout's, the planner's packing switched off in a wrapper, see
:func:`unpacked_prefix`). Discovery goes through the flight's discovery server; the same
case is also flown as before it (``--plan-peers-ms``, default 4 and 16: every participant
announcing itself to every host, ``network_hosts.DISCOVERY = 'peers'`` in fly's process,
PEERS_FLY), in the same run just before. The load average is given with each row.
Needs root. A markdown table goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'bench'))
sys.path.insert(0, str(ROOT / 'test'))

FLIGHT_CASES = {
    'loss0': [], 'loss1': ['--loss', '0.01'], 'loss5': ['--loss', '0.05'],
    'loss20': ['--loss', '0.2'], 'blackout': ['--blackout', 'uav2:3:1'],
    '2mbit': ['--bandwidth', '2mbit'],
}
TAKING = re.compile(r'^\[INFO\] \[(?P<t>[0-9.]+)\] .*taking plan ')
TAKING_TIME = re.compile(r'^\[INFO\] \[(?P<t>[0-9.]+)\] ')
COMPUTED = re.compile(r'computed in (?P<s>[0-9.]+) s')
TICK = os.sysconf('SC_CLK_TCK')
PLAN_TIMEOUT = 600.0
"""Seconds a plan case may take (fly's --timeout and the bench's wait)."""


def environment() -> dict[str, str]:
    """Return the children's environment: the worktree's install, localhost discovery."""
    env = dict(os.environ)
    prefixes = [str(ROOT / 'install' / 'team_control'), sys.prefix]
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(60 + os.getpid() % 30))
    return env


def team4(directory: Path) -> Path:
    """Write the 4-member 2-D scenario of test/flight/test_network_hosts.py; return its path."""
    sys.path.insert(0, str(ROOT / 'test' / 'flight'))
    from test_network_hosts import team4 as make

    return make(directory)


def team3d(m: int, directory: Path, steps: int = 1000) -> Path:
    """bench/flight.py's circle team, in 3-D (z = ±0.05 alternating; a ball tube)."""
    from flight import bench_scenario

    data = bench_scenario(m, steps)
    data['name'] = f'bench_network_m{m}'
    data['dimension'] = 3
    for i, member in enumerate(data['members']):
        z = 0.05 if i % 2 else -0.05
        member['start'] = [*member['start'], z]
        member['target'] = [*member['target'], -z]
    shape = [[0.25, 0.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.0, 0.25]]
    for knot in data['ellipsoid']['knots']:
        knot['center'] = [*knot['center'], 0.0]
        knot['shape'] = shape
    path = directory / f'team3d_m{m}.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def message_sizes(scenario: Path, packed: bool = True) -> tuple[float, float]:
    """Return the largest gains message and the tube message of ``scenario``'s plan [MB]."""
    from team_control.numerics.plan import make_plan
    from team_control.ros import plan_codec
    from team_control.scenario_loader import load_scenario

    plan = make_plan(load_scenario(scenario))
    compact = plan_codec.one_axis_for_all
    if not packed:
        plan_codec.one_axis_for_all = lambda kind, arrays: arrays
    try:
        pack = plan_codec.pack if packed else (lambda msg: msg)
        gains = max(len(pack(plan_codec.encode_gains(plan, i)).data)
                    for i in range(plan.scenario.m))
        tube = len(pack(plan_codec.encode_tube(plan)).data)
    finally:
        plan_codec.one_axis_for_all = compact
    return 8 * gains / 1e6, 8 * tube / 1e6


UNPACKED_PLANNER = """#!{python}
# bench/network.py's baseline: this checkout's planner, its plan messages as they were
# before packing (every axis of a per_axis K, no compression)
import sys

from team_control.ros import plan_codec, planner_node

plan_codec.one_axis_for_all = lambda kind, arrays: arrays
planner_node.pack = lambda msg: msg
sys.exit(planner_node.main())
"""


def unpacked_prefix(work: Path) -> Path:
    """
    Return an install prefix whose planner publishes unpacked plan messages.

    Its ``lib/team_control`` links every executable of this checkout's install but the
    planner, a wrapper that switches the packing off (UNPACKED_PLANNER); its ament index
    names the package, so that ``fly`` (first on AMENT_PREFIX_PATH) takes it.
    """
    real = ROOT / 'install' / 'team_control'
    prefix = work / 'unpacked_prefix'
    lib = prefix / 'lib' / 'team_control'
    lib.mkdir(parents=True, exist_ok=True)
    for exe in (real / 'lib' / 'team_control').iterdir():
        if exe.name != 'ellipsoid_planner':
            (lib / exe.name).symlink_to(exe.resolve())
    planner = lib / 'ellipsoid_planner'
    planner.write_text(UNPACKED_PLANNER.format(python=sys.executable))
    planner.chmod(0o755)
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True, exist_ok=True)
    (index / 'team_control').write_text('')
    (prefix / 'share' / 'team_control').symlink_to((real / 'share' / 'team_control').resolve())
    return prefix


def published_at(logs: Path) -> float | None:
    """Return the planner's 'published on' log time (ROS time, s), if it logged it."""
    path = logs / 'ellipsoid_planner.log'
    if path.is_file():
        for line in path.read_text(errors='replace').splitlines():
            match = TAKING_TIME.match(line)
            if match and 'published on' in line:
                return float(match['t'])
    return None


def process_start(pid: int) -> float | None:
    """Return the wall time (s) process ``pid`` started at (None once gone)."""
    try:
        rest = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        uptime = float(Path('/proc/uptime').read_text().split()[0])
    except (OSError, ValueError):
        return None
    return time.time() - (uptime - int(rest[19]) / TICK)


def taking_times(logs: Path, names: list[str]) -> dict[str, float]:
    """Return each controller's 'taking plan' log time (ROS time, s) found so far."""
    found = {}
    for name in names:
        path = logs / f'controller_{name}.log'
        if not path.is_file():
            continue
        for line in path.read_text(errors='replace').splitlines():
            match = TAKING.match(line)
            if match:
                found[name] = float(match['t'])
                break
    return found


PEERS_FLY = ('import sys; from team_control.flight import network_hosts; '
             "network_hosts.DISCOVERY = 'peers'; from team_control.cli import main; "
             'sys.exit(main(sys.argv[1:]))')
"""``python -c`` of the baseline's fly: this checkout's, its hosts discovering each other as
before the discovery server (every participant announcing itself to every host)."""


def fly(scenario: Path, out: Path, args: list[str], env: dict[str, str], stop_when_held: bool
        = False, timeout: float = 600.0, discovery: str = 'server') -> dict:
    """Run ``team-control fly``; return its status, output, plan timings and outputs."""
    from team_control.scenario_loader import load_scenario

    names = list(load_scenario(scenario).names)
    log = out.parent / f'{out.name}.log'
    command = ([sys.executable, '-c', PEERS_FLY] if discovery == 'peers'
               else [sys.executable, '-m', 'team_control.cli'])
    with open(log, 'wb') as stream:
        process = subprocess.Popen([*command, 'fly',
                                    str(scenario), '-o', str(out), '--no-figures', *args],
                                   env=env, stdout=stream, stderr=subprocess.STDOUT,
                                   start_new_session=True)
    planner_start = None
    held: dict[str, float] = {}
    deadline = time.monotonic() + timeout
    while process.poll() is None and time.monotonic() < deadline:
        pids = out / 'logs' / 'pids.json'
        if planner_start is None and pids.is_file():
            try:
                pid = json.loads(pids.read_text())['processes']['ellipsoid_planner']
                planner_start = process_start(pid)
            except (ValueError, KeyError):
                pass
        held = taking_times(out / 'logs', names)
        if stop_when_held and len(held) == len(names):
            os.killpg(process.pid, signal.SIGINT)
            break
        time.sleep(0.1)
    try:
        status = process.wait(max(1.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGINT)
        try:
            status = process.wait(60)
        except subprocess.TimeoutExpired:      # a second Ctrl-C: fly cuts its graces
            os.killpg(process.pid, signal.SIGINT)
            status = process.wait(60)
    held = taking_times(out / 'logs', names)
    planner_log = out / 'logs' / 'ellipsoid_planner.log'
    computed = COMPUTED.search(planner_log.read_text(errors='replace')) \
        if planner_log.is_file() else None
    result = {'status': status, 'text': log.read_text(errors='replace'), 'members': names,
              'plan_s': (max(held.values()) - planner_start
                         if planner_start and len(held) == len(names) else math.nan),
              'planner_compute_s': float(computed['s']) if computed else math.nan}
    published = published_at(out / 'logs')
    result['published_s'] = (max(held.values()) - published
                             if published and len(held) == len(names) else math.nan)
    metrics = out / 'metrics.json'
    if metrics.is_file():
        result['metrics'] = json.loads(metrics.read_text())
    return result


def commands_lost(out: Path) -> tuple[int, int, int]:
    """
    Return (commands sent, of them never received, member-steps with no command at all).

    Sent: the controllers' ``commands`` on their final /diagnostics (right after the final
    step is commanded). Received: the /<member>/cmd_vel stamped on a step of the flight in
    the bag, which the recorder writes on the simulator's host. A controller that a busy
    machine kept from a step's tick commands the next one instead: those steps have no
    command whatever the network (the third figure).
    """
    from support.flights import command_steps
    from team_control.records.bag import read_flight

    flight = read_flight(out / 'bag')
    sc = flight.scenario
    period_ns = int(round(sc.flight.time_scale * sc.horizon.dt * 1e9))
    steps = sc.horizon.steps
    sent = received = uncommanded = 0
    for name in sc.names:
        seen = [k for k in command_steps(out / 'bag', name, flight.start_ns, period_ns)
                if 0 <= k < steps]
        sent += int(float(flight.controllers.get(name, {}).get('commands', 0)))
        received += len(seen)
        uncommanded += steps - len(set(seen))
    return sent, sent - received, uncommanded


def max_pose_age(out: Path) -> float:
    """Return the largest pose age [s] a controller's rows used (its last /diagnostics)."""
    from team_control.records.bag import read_flight

    ages = [float(values.get('max_pose_age_s', 'nan'))
            for values in read_flight(out / 'bag').controllers.values()]
    return max(ages) if ages else math.nan


def flight_row(name: str, flown: dict) -> str:
    """Return one markdown row of a flight case."""
    if flown['status'] != 0 or 'metrics' not in flown:
        return f'| {name} | failed (status {flown["status"]}) | | | | | | |'
    metrics = flown['metrics']
    out = Path(flown['out'])
    sent, lost, uncommanded = commands_lost(out)
    section = metrics['flight']
    return (f'| {name} | {metrics["min_pairwise_distance"]:.4f} | '
            f'{max(metrics["terminal_error"]):.4f} | {lost} of {sent} ({uncommanded}) | '
            f'{section["missed_deadlines"]} / {section["zero_commands"]} | '
            f'{max_pose_age(out):.3f} | {flown["plan_s"]:.2f} | '
            f'{section.get("real_time_factor", math.nan):.2f} |')


def main() -> int:
    """Run the cases; print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--cases', default=','.join(FLIGHT_CASES))
    parser.add_argument('--plan-ms', default='4,16,64')
    parser.add_argument('--plan-rate', default='2mbit')
    parser.add_argument('--plan-baseline-ms', default='4,16',
                        help='the m whose plan case is also flown with unpacked plan messages')
    parser.add_argument('--plan-peers-ms', default='4,16',
                        help='the m whose plan case is also flown with the hosts discovering '
                             'each other without the discovery server')
    parser.add_argument('--no-baseline', action='store_true')
    parser.add_argument('--keep', type=Path)
    args = parser.parse_args()
    if os.geteuid() != 0:
        print('bench/network.py: needs root (fly --network hosts)', file=sys.stderr)
        return 2
    env = environment()
    work = Path(tempfile.mkdtemp(prefix='bench_network_'))
    try:
        scenario = team4(work)
        cases = [c for c in args.cases.split(',') if c]
        if cases:
            print('| case | closest pair (γ 0.05) | terminal error (max) | commands lost of sent '
                  '(steps not commanded) | '
                  'missed / zero ticks | largest pose age used [s] | plan distribution [s] '
                  '| real-time factor |')
            print('|---|---|---|---|---|---|---|---|')
        if cases and not args.no_baseline:
            flown = fly(scenario, work / 'baseline', ['--realtime'], env)
            flown['out'] = work / 'baseline'
            print(flight_row('one host (no --network)', flown), flush=True)
        for name in cases:
            out = work / name
            flown = fly(scenario, out, ['--realtime', '--network', 'hosts',
                                        *FLIGHT_CASES[name]], env)
            flown['out'] = out
            print(flight_row(name, flown), flush=True)
        ms = [int(m) for m in args.plan_ms.split(',') if m]
        baseline_ms = {int(m) for m in args.plan_baseline_ms.split(',') if m}
        peers_ms = {int(m) for m in args.plan_peers_ms.split(',') if m}
        if ms:
            print(f'\n| m (3-D, 1000 steps) | plan messages, discovery | plan distribution over '
                  f'{args.plan_rate} [s] | of it after the publication [s] | the planner '
                  'computing [s] | gains per member / tube [MB] | load average (1 min) |')
            print('|---|---|---|---|---|---|---|')
        unpacked_env = None
        for m in ms:
            scenario = team3d(m, work)
            # fly's own timeout (10 x the 10 s flight + 60 s) is shorter than a large
            # team's start-up on a busy machine (m = 64: over 160 s): the bench's instead
            hosts = ['--realtime', '--network', 'hosts', '--bandwidth', args.plan_rate,
                     '--timeout', f'{PLAN_TIMEOUT:g}']
            runs = [('unpacked, server', False, 'server')] if m in baseline_ms else []
            if m in peers_ms:
                runs.append(('packed, peers (before)', True, 'peers'))
            for name, packed, discovery in [*runs, ('packed, server', True, 'server')]:
                flight_env = env
                if not packed:
                    if unpacked_env is None:
                        unpacked_env = dict(env)
                        unpacked_env['AMENT_PREFIX_PATH'] = os.pathsep.join(
                            [str(unpacked_prefix(work)), env['AMENT_PREFIX_PATH']])
                    flight_env = unpacked_env
                out = work / f'plan_m{m}_{"packed" if packed else "unpacked"}_{discovery}'
                flown = fly(scenario, out, hosts, flight_env, stop_when_held=True,
                            timeout=PLAN_TIMEOUT, discovery=discovery)
                load = os.getloadavg()[0]
                gains, tube = message_sizes(scenario, packed)
                print(f'| {m} | {name} | {flown["plan_s"]:.2f} | {flown["published_s"]:.2f} | '
                      f'{flown["planner_compute_s"]:.2f} | {gains:.3f} / {tube:.3f} | '
                      f'{load:.1f} |', flush=True)
    finally:
        if args.keep:
            shutil.copytree(work, args.keep, dirs_exist_ok=True)
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
