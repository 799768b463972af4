"""
``team-control fly --network hosts``: the flight on hosts of their own (network namespaces).

Needs root (namespaces, veths, iptables, tc). Outside CI a test without root is skipped; in
CI (``TEAM_CONTROL_CI`` set, as .ci/run does) that skip is a failure.

One realtime flight of a 4-member 2-D scenario at 5 % loss with a 1 s blackout is shared by
the tests of its properties (module fixture): fly exits 0, the bag holds every step, γ is
kept on the recorded poses (exact on the piecewise-linear path), containment ≤ 1; the
traffic on the bridge is unicast UDP between the hosts' addresses; no packet of it is seen
on the machine's real interfaces (tcpdump there, shown to work by a probe it must see);
each process is on its host's namespace with a /dev/shm of its own.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from support.flights import interrupt_start_up, read_pids, start_cli, stop_process, wait_for_line
import yaml

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'
CI_VARIABLE = 'TEAM_CONTROL_CI'
STEPS, TIME_SCALE = 200, 8.0        # 8 s of flight at 25 Hz
BLACKOUT = ('uav2', 3.0, 1.0)
PROBE = b'RTPS team_control network capture probe'
IFF_UP, IFF_LOOPBACK = 0x1, 0x8

pytestmark = pytest.mark.ros


TOOLS = ('ip', 'iptables', 'iptables-restore', 'tc', 'tcpdump')


def require_root() -> None:
    """Skip without root or the tools; in CI (TEAM_CONTROL_CI set) fail instead."""
    import shutil

    missing = [tool for tool in TOOLS if shutil.which(tool) is None]
    if os.geteuid() == 0 and not missing:
        return
    why = ('--network hosts needs root (network namespaces)' if os.geteuid() != 0 else
           f'--network hosts needs {", ".join(missing)} (apt-get install iproute2 iptables '
           'tcpdump)')
    if os.environ.get(CI_VARIABLE):
        pytest.fail(f'{why}, and {CI_VARIABLE} is set (CI): these tests must run, not be '
                    'skipped')
    pytest.skip(why)


def test_a_skip_for_want_of_root_is_a_failure_in_ci(monkeypatch):
    """Without root: skipped outside CI, failed with TEAM_CONTROL_CI set (as .ci/run sets)."""
    monkeypatch.setattr(os, 'geteuid', lambda: 1000)
    monkeypatch.delenv(CI_VARIABLE, raising=False)
    with pytest.raises(pytest.skip.Exception):
        require_root()
    monkeypatch.setenv(CI_VARIABLE, '1')
    with pytest.raises(pytest.fail.Exception, match='must run, not be skipped'):
        require_root()
    assert f'export {CI_VARIABLE}=1' in (ROOT / '.ci' / 'run').read_text()


def team4(directory: Path, steps: int = STEPS, time_scale: float = TIME_SCALE) -> Path:
    """Write a 4-member 2-D scenario: paper_fig1 and a fourth member (``uav4``)."""
    data = yaml.safe_load((CONFIG / 'paper_fig1.yaml').read_text())
    data['name'] = 'team4_2d'
    data['members'].append({'name': 'uav4', 'start': [0.35, 0.3], 'target': [0.85, 1.25],
                            'beta': 5.86})
    data['kappa'] = [row + [1.12] for row in data['kappa']] + [[1.12, 1.12, 1.12, 0.0]]
    data['horizon']['steps'] = steps
    data['flight']['time_scale'] = time_scale
    path = directory / 'team4_2d.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def ring(directory: Path, m: int) -> Path:
    """Write an m-member 2-D team on a ring in paper_fig1's tube, LQ only (no filter)."""
    data = yaml.safe_load((CONFIG / 'paper_fig1.yaml').read_text())
    data['name'] = f'ring{m}_2d'
    angles = 2 * np.pi * np.arange(m) / m
    data['members'] = [{'name': f'uav{i + 1}',
                        'start': [float(0.17 + 0.3 * np.cos(a)), float(0.17 + 0.3 * np.sin(a))],
                        'target': [float(1.0 - 0.3 * np.cos(a)), float(1.0 - 0.3 * np.sin(a))],
                        'beta': 5.87} for i, a in enumerate(angles)]
    data['kappa'] = [[0.0 if i == j else 1.12 for j in range(m)] for i in range(m)]
    data['safety'] = {'filter': 'none'}
    path = directory / f'ring{m}_2d.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def namespaces() -> list[str]:
    """Return the machine's named network namespaces."""
    out = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def real_interfaces() -> list[str]:
    """Return this (the machine's) namespace's interfaces that are up, loopback aside."""
    names = []
    for path in sorted(Path('/sys/class/net').iterdir()):
        try:
            flags = int((path / 'flags').read_text(), 16)
        except (OSError, ValueError):
            continue
        if flags & IFF_UP and not flags & IFF_LOOPBACK:
            names.append(path.name)
    return names


def broadcast_of(interface: str) -> str | None:
    """Return the IPv4 broadcast address of ``interface`` (None: it has none)."""
    out = subprocess.run(['ip', '-4', '-o', 'addr', 'show', 'dev', interface],
                         capture_output=True, text=True).stdout.split()
    return out[out.index('brd') + 1] if 'brd' in out else None


def capture_filter(domain: int) -> str:
    """
    Return the tcpdump filter of the flight's traffic on a real interface (outgoing).

    Any packet from or to the flight's subnet, any UDP datagram that is RTPS (its payload
    starts with ``RTPS``), any UDP to or from the ports of the flight's ROS domain. The
    machine's own traffic (ssh, DNS, another domain's nothing) is not counted.
    """
    from team_control.flight.network_hosts import SUBNET

    low = 7400 + 250 * domain
    return (f'net {SUBNET}.0/24 or (udp and (udp[8:4] = 0x52545053 or '
            f'portrange {low}-{low + 249}))')


class Tcpdump:
    """tcpdump -nn -l in a namespace (or the machine's), its lines to a file."""

    def __init__(self, argv: list[str], out: Path, netns: str | None = None) -> None:
        """Start it; wait until it listens."""
        prefix = ['ip', 'netns', 'exec', netns] if netns else []
        self.out = out
        self.err = out.with_suffix('.err')
        with open(out, 'wb') as log, open(self.err, 'wb') as err:
            self.process = subprocess.Popen([*prefix, 'tcpdump', '-nn', '-l', *argv],
                                            stdout=log, stderr=err)
        deadline = time.monotonic() + 10.0
        while b'listening on' not in self.err.read_bytes():
            if time.monotonic() > deadline or self.process.poll() is not None:
                pytest.fail(f'tcpdump did not start: {self.err.read_text()}')
            time.sleep(0.02)

    def lines(self) -> list[str]:
        """Return the packets captured so far, one line each."""
        return [line for line in self.out.read_text(errors='replace').splitlines() if line]

    def stop(self) -> None:
        """Stop it (SIGINT: it flushes); return once it is gone."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)


def send_probe(interface: str) -> str:
    """Send one UDP datagram with PROBE out of ``interface`` (its broadcast, discard port)."""
    target = broadcast_of(interface)
    if target is None:
        pytest.fail(f'{interface} has no IPv4 broadcast address: the capture probe cannot be '
                    'sent, the capture there is unverified')
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_BINDTODEVICE, interface.encode())
        sock.sendto(PROBE, (target, 9))
    return target


def is_probe(line: str, target: str) -> bool:
    """Return whether a tcpdump line is our probe going out."""
    return f'> {target}.9: UDP, length {len(PROBE)}' in line


def process_view(pid: int) -> dict:
    """Return what a process sees: its network namespace, its /dev/shm and its mounts there."""
    shm = [line.split() for line in Path(f'/proc/{pid}/mountinfo').read_text().splitlines()
           if line.split()[4] == '/dev/shm']
    stat = Path(f'/proc/{pid}/stat').read_text()
    return {'netns': os.stat(f'/proc/{pid}/ns/net').st_ino,
            'shm_dev': os.stat(f'/proc/{pid}/root/dev/shm').st_dev,
            'shm_source': shm[-1][shm[-1].index('-') + 2] if shm else None,
            # field 22 of /proc/PID/stat: the start time, clock ticks after boot
            'started': int(stat[stat.rindex(')') + 2:].split()[19])}


def fly_network(installed, directory: Path, *args: str, capture: bool = False) -> dict:
    """Fly team4 with ``--network hosts ARGS`` in real time; return what was seen."""
    scenario = team4(directory)
    out = directory / 'fly'
    env = installed.env()
    domain = int(env['ROS_DOMAIN_ID'])
    real, bridge, targets = None, None, {}
    if capture:
        interfaces = real_interfaces()
        if not interfaces:
            pytest.fail('no real interface is up: nothing to prove the flight stays off')
        real = [Tcpdump(['-i', name, '-Q', 'out', capture_filter(domain)],
                        directory / f'real_{name}.txt') for name in interfaces]
    fly = start_cli(['fly', scenario, '-o', out, '--realtime', '--no-figures',
                     '--network', 'hosts', *args], env, directory / 'fly.log')
    views: dict[str, dict] = {}
    try:
        if capture:
            bridge_ns = f'tcn{fly.pid}-br'
            deadline = time.monotonic() + 30.0
            while bridge_ns not in namespaces() or subprocess.run(
                    ['ip', '-n', bridge_ns, 'link', 'show', 'br0'],
                    capture_output=True).returncode != 0:
                assert fly.poll() is None, (directory / 'fly.log').read_text()
                assert time.monotonic() < deadline, f'no namespace {bridge_ns}'
                time.sleep(0.02)
            # the bridge is made before any host (and any process): it sees every packet
            bridge = Tcpdump(['-i', 'br0', '-U', '-q'], directory / 'bridge.txt', netns=bridge_ns)
        pids = read_pids(out)
        counters: dict[str, tuple[int, int]] = {}
        if capture:
            wait_for_line(out / 'logs' / 'kinematic_simulator.log', 'step ', 60.0, fly)
            views = {name: process_view(pid) for name, pid in pids['processes'].items()}
            targets = {name: send_probe(name) for name in real_interfaces()}
            while fly.poll() is None:         # the last reading before the namespaces go
                counters.update(drop_counters(f'tcn{fly.pid}-u0'))
                time.sleep(0.5)
        status = fly.wait(240)
    finally:
        stop_process(fly)
        for dump in [*(real or []), *([bridge] if bridge else [])]:
            dump.stop()
    text = (directory / 'fly.log').read_text()
    print(text)
    return {'status': status, 'out': out, 'text': text, 'pids': pids, 'fly_pid': fly.pid,
            'real': real, 'bridge': bridge, 'targets': targets, 'views': views,
            'domain': domain, 'counters': counters}


def drop_counters(netns: str) -> dict[str, tuple[int, int]]:
    """Return {'in': (dropped, received), 'out': (dropped, sent)} of a host's eth0 (or {})."""
    rules = subprocess.run(['ip', 'netns', 'exec', netns, 'iptables', '-w', '-L', '-v', '-n',
                            '-x'], capture_output=True, text=True).stdout
    stats = subprocess.run(['ip', '-n', netns, '-s', '-j', 'link', 'show', 'eth0'],
                           capture_output=True, text=True).stdout
    try:
        link = json.loads(stats)[0]['stats64']
    except (ValueError, IndexError, KeyError):
        return {}
    dropped, chain = {}, None
    for line in rules.splitlines():
        if line.startswith('Chain '):
            chain = line.split()[1]
        elif 'statistic' in line and chain in ('INPUT', 'OUTPUT'):
            dropped[chain] = int(line.split()[0])
    if set(dropped) != {'INPUT', 'OUTPUT'}:
        return {}
    return {'in': (dropped['INPUT'], int(link['rx']['packets'])),
            'out': (dropped['OUTPUT'], int(link['tx']['packets']) + dropped['OUTPUT'])}


@pytest.fixture(scope='module')
def lossy(installed, tmp_path_factory) -> dict:
    """Fly in real time at 5 % loss with ``uav2`` cut off from 3 s to 4 s, captured."""
    require_root()
    member, start, duration = BLACKOUT
    return fly_network(installed, tmp_path_factory.mktemp('lossy'), '--loss', '0.05',
                       '--blackout', f'{member}:{start:g}:{duration:g}', capture=True)


def check_safety(flown: dict) -> dict:
    """Assert exit 0, every step in the bag, γ and containment on it; return metrics.json."""
    from team_control.numerics.evaluation.metrics import containment
    from team_control.numerics.safety.watch import closest_over_steps
    from team_control.numerics.tube.build import build_tube
    from team_control.records.bag import read_flight

    assert flown['status'] == 0, flown['text'][-3000:]
    flight = read_flight(flown['out'] / 'bag')
    assert flight.complete, flight.problem
    assert flight.pose_timing == 'grid'
    trajectory = flight.trajectory
    assert trajectory.x.shape == (STEPS + 1, 4, 2)
    assert flight.message_counts.get('/team/poses', 0) >= STEPS + 1
    sc = flight.scenario
    # γ on the straight segments between the recorded poses, every pair, every step
    distance, i, j, step, s = closest_over_steps(trajectory.x, trajectory.u, trajectory.t)
    print(f'closest pair {sc.names[i]}-{sc.names[j]} at step {step} + {s:.3g}: '
          f'{distance:.6g} (γ {sc.min_separation:g})')
    assert distance >= sc.min_separation
    _, level = containment(trajectory, build_tube(sc.ellipsoid, sc.horizon))
    metrics = json.loads((flown['out'] / 'metrics.json').read_text())
    relaxed = metrics['containment_relaxed_steps']
    print(f'max containment {level.max():.6g}, relaxed member-steps {relaxed}; terminal '
          f'error {np.round(metrics["terminal_error"], 4).tolist()}')
    if relaxed == 0:
        assert level.max() <= 1.0 + 1e-9
    assert abs(metrics['min_pairwise_distance'] - distance) <= 1e-12
    return metrics


@pytest.mark.realtime
def test_lossy_flight_with_a_blackout_keeps_gamma_and_the_tube(lossy):
    """5 % loss, uav2 cut off 1 s: exit 0, the bag complete, γ and containment kept."""
    check_safety(lossy)
    network = json.loads((lossy['out'] / 'logs' / 'network.json').read_text())
    member, start, duration = BLACKOUT
    events = network['events']
    print(events)
    said = [(e['member'], e['what']) for e in events]
    assert said == [(member, 'cut off'), (member, 'joined')]
    # applied at its flight time (a few ms; fly's thread may wake late on a busy machine)
    assert start <= events[0]['applied_s'] <= start + 0.25
    assert start + duration <= events[1]['applied_s'] <= start + duration + 0.25
    assert network['loss'] == 0.05
    # the loss: uav1's link dropped about 5 % each way (binomial: within 4 sigma)
    for way, (dropped, packets) in lossy['counters'].items():
        share, sigma = dropped / packets, (0.05 * 0.95 / packets) ** 0.5
        print(f'uav1 {way}: {dropped} of {packets} dropped ({share:.2%})')
        assert packets > 500 and abs(share - 0.05) <= 4 * sigma
    assert set(lossy['counters']) == {'in', 'out'}
    # the blackout: uav2's commands stopped reaching the simulator's host for its window
    gap, at = longest_gap(lossy['out'] / 'bag', f'/{member}/cmd_vel')
    print(f'{member}: longest gap between commands received {gap:.3f} s, from {at:.3f} s')
    assert gap >= 0.8 * duration
    assert start - 0.5 <= at <= start + 0.5
    # the others saw it go: its poses stopped reaching them
    log = (lossy['out'] / 'logs' / 'controller_uav1.log').read_text()
    assert f'{member} lost' in log


def longest_gap(bag: Path, topic: str) -> tuple[float, float]:
    """Return the longest gap [s] between two receipts of ``topic`` in flight, and its start."""
    from rosbags.rosbag2 import Reader
    from team_control.records.bag import read_flight

    start_ns = read_flight(bag).start_ns
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        times = np.array([t for _, t, _ in reader.messages(connections=connections)])
    times = times[times >= start_ns]         # in flight (before it, the step-0 wait)
    gaps = np.diff(times)
    k = int(np.argmax(gaps))
    return gaps[k] / 1e9, (times[k] - start_ns) / 1e9


@pytest.mark.realtime
def test_traffic_is_unicast_udp_between_the_hosts(lossy):
    """On the bridge: only UDP between the hosts' addresses (and ARP); no multicast at all."""
    from team_control.flight.network_hosts import SUBNET

    lines = lossy['bridge'].lines()
    hosts = {host['address'] for host in json.loads(
        (lossy['out'] / 'logs' / 'network.json').read_text())['hosts'].values()}
    ip = [line for line in lines if ' IP ' in line]
    udp = [line for line in ip if ': UDP, length' in line]
    other = [line for line in ip if ': UDP, length' not in line and ': ICMP ' not in line]
    group = [line for line in ip if ' > 22' in line or ' > 23' in line or '.255.' in line]
    print(f'bridge: {len(lines)} packets, {len(udp)} UDP, {len(ip) - len(udp)} other IP; '
          f'e.g. {udp[:2]}')
    assert len(udp) > 1000       # the whole flight went over it
    assert other == [], other[:5]
    ends = {(line.split()[2].rsplit('.', 1)[0], line.split()[4].rsplit('.', 1)[0])
            for line in udp}
    assert {address for pair in ends for address in pair} <= hosts, ends
    icmp = [line for line in ip if ': ICMP ' in line]   # port unreachables between hosts
    assert all(line.split()[2] in hosts and line.split()[4].rstrip(':') in hosts
               for line in icmp), icmp[:3]
    assert SUBNET.startswith('10.')
    assert group == []


@pytest.mark.realtime
def test_no_packet_leaves_on_the_real_interfaces(lossy):
    """Count 0 packets of the flight on every real interface (tcpdump); it saw its probe."""
    seen = {}
    for dump in lossy['real']:
        name = dump.out.stem.removeprefix('real_')
        target = lossy['targets'][name]
        lines = dump.lines()
        probes = [line for line in lines if is_probe(line, target)]
        leaked = [line for line in lines if not is_probe(line, target)]
        seen[name] = (len(probes), len(leaked))
        assert probes, f'the capture on {name} did not see its own probe to {target}'
        assert leaked == [], leaked[:5]
    print(f'real interfaces (probe seen, flight packets): {seen}; filter '
          f'{capture_filter(lossy["domain"])!r}')


@pytest.mark.realtime
def test_every_process_on_its_own_host_with_its_own_shm(lossy):
    """Controllers, planner, simulator+recorder: their namespaces; no shared /dev/shm."""
    views = lossy['views']
    own = os.stat('/proc/self/ns/net').st_ino
    names = ['controller_uav1', 'controller_uav2', 'controller_uav3', 'controller_uav4',
             'ellipsoid_planner']
    assert set(views) == {*names, 'kinematic_simulator', 'flight_recorder'}
    netns = {name: views[name]['netns'] for name in views}
    assert own not in netns.values()
    assert len({netns[name] for name in names} | {netns['kinematic_simulator']}) == 6
    assert netns['flight_recorder'] == netns['kinematic_simulator']
    devices = [view['shm_dev'] for view in views.values()]
    assert len(set(devices)) == len(devices), views
    assert os.stat('/dev/shm').st_dev not in devices
    assert all(view['shm_source'] == 'team_control_shm' for view in views.values()), views


def test_the_team_discovered_through_the_flight_s_server(lossy):
    """Fly says where discovery goes; the server ran on the simulator's host, as a SERVER."""
    from team_control.flight.network_hosts import DISCOVERY_PORT

    network = json.loads((lossy['out'] / 'logs' / 'network.json').read_text())
    server = f"{network['hosts']['sim']['address']}:{DISCOVERY_PORT}"
    assert network['discovery'] == f'server {server}'
    assert f'discovery server at {server}' in (lossy['out'].parent / 'fly.log').read_text()
    said = (lossy['out'] / 'logs' / 'discovery_server.log').read_text()
    assert 'Participant Type:   SERVER' in said and f'UDPv4:[{server.replace(":", "]:")}' in said


@pytest.mark.realtime
def test_the_planner_starts_once_the_team_is_up(lossy):
    """The planner's process starts after every other one, once fly's node saw them."""
    views = lossy['views']
    planner = views['ellipsoid_planner']['started']
    others = {name: view['started'] for name, view in views.items()
              if name != 'ellipsoid_planner'}
    assert all(planner > started for started in others.values()), (planner, others)
    assert 'the planner starts once the 6 other processes are up' in lossy['text']


@pytest.mark.realtime
def test_nothing_is_left_after_the_flight(lossy):
    """No namespace of the flight, no process of it."""
    assert not [name for name in namespaces() if name.startswith(f'tcn{lossy["fly_pid"]}-')]
    for pid in lossy['pids']['processes'].values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.realtime
def test_twenty_percent_loss_keeps_gamma(installed, tmp_path):
    """20 % loss on every UAV link: γ and containment kept; the terminal error given."""
    require_root()
    flown = fly_network(installed, tmp_path, '--loss', '0.2')
    metrics = check_safety(flown)
    assert 'terminal error' in flown['text'] or metrics['terminal_error']
    print(f'20 % loss: terminal error {metrics["terminal_error"]}, zero commands '
          f'{metrics["flight"]["zero_commands"]}')


def test_lockstep_over_lossy_thin_links_gives_j_equal_v(installed, tmp_path):
    """Lockstep (LQ only) over hosts at 5 % loss and 2 Mbit/s: J = V(t0, X0) to 1e-9."""
    require_root()
    data = yaml.safe_load(team4(tmp_path, steps=100).read_text())
    data['safety'] = {'filter': 'none'}
    scenario = tmp_path / 'team4_lq.yaml'
    scenario.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / 'fly'
    result = subprocess.run([sys.executable, '-m', 'team_control.cli', 'fly', str(scenario),
                             '-o', str(out), '--no-figures', '--network', 'hosts', '--loss',
                             '0.05', '--bandwidth', '2mbit'], env=installed.env(),
                            capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    metrics = json.loads((out / 'metrics.json').read_text())
    gap = metrics['closed_loop_cost'] - metrics['predicted_cost']
    print(f'lockstep over lossy hosts: J - V = {gap:.3g}')
    assert abs(gap) <= 1e-9 * max(1.0, abs(metrics['predicted_cost']))
    assert metrics['flight']['mode'] == 'lockstep'
    # every process read its profile (the planner's paced writers among them) without an
    # error of Fast DDS (an XML it cannot parse, a shared-memory segment it cannot open)
    errors = [line for log in sorted((out / 'logs').glob('*.log'))
              for line in log.read_text(errors='replace').splitlines() if ' Error] ' in line]
    assert not errors, errors[:5]


def root_state() -> tuple[str, str, str]:
    """Return the machine's own links, iptables rules and traffic-control qdiscs."""
    def out(*argv: str) -> str:
        return subprocess.run(argv, capture_output=True, text=True).stdout

    links = '\n'.join(sorted(line.split('@')[0] for line in out('ip', '-o', 'link').splitlines()
                             if ':' in line))
    return links, out('iptables-save').replace('\n#', '\n'), out('tc', 'qdisc', 'show')


@pytest.mark.realtime
def test_sigint_mid_flight_leaves_nothing(installed, tmp_path):
    """SIGINT to fly mid-flight: status 130, no namespace, veth, rule or process left."""
    require_root()
    before = root_state()
    scenario = team4(tmp_path)
    out = tmp_path / 'fly'
    fly = start_cli(['fly', scenario, '-o', out, '--realtime', '--no-figures', '--network',
                     'hosts', '--loss', '0.05', '--bandwidth', '2mbit'], installed.env(),
                    tmp_path / 'fly.log')
    try:
        pids = read_pids(out)
        wait_for_line(out / 'logs' / 'kinematic_simulator.log', 'step ', 60.0, fly)
        mine = [name for name in namespaces() if name.startswith(f'tcn{fly.pid}-')]
        assert len(mine) == 7, mine           # 6 hosts and the bridge
        os.kill(fly.pid, signal.SIGINT)
        status = fly.wait(60)
    finally:
        stop_process(fly)
    print((tmp_path / 'fly.log').read_text())
    assert status == 130
    assert [name for name in namespaces() if name.startswith(f'tcn{fly.pid}-')] == []
    for pid in pids['processes'].values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    links, rules, qdiscs = root_state()
    assert links == before[0]
    assert [r for r in rules.splitlines() if 'statistic' in r or 'DROP' in r] == \
        [r for r in before[1].splitlines() if 'statistic' in r or 'DROP' in r]
    assert 'tbf' not in qdiscs or qdiscs == before[2]


@pytest.mark.parametrize('moment, members, within', [
    ('making the hosts', 16, 3.0),          # was 21 s: every host made, every process started
    ('every process started', 4, 10.0),
])
def test_sigint_during_the_start_up_exits_promptly_leaves_nothing(installed, tmp_path, moment,
                                                                  members, within):
    """SIGINT before the plan is out: status 130 within seconds; no namespace, veth, rule."""
    require_root()
    before = root_state()
    out = tmp_path / 'fly'
    scenario = team4(tmp_path) if members == 4 else ring(tmp_path, members)
    fly = start_cli(['fly', scenario, '-o', out, '--realtime', '--no-figures',
                     '--network', 'hosts', '--loss', '0.05', '--bandwidth', '2mbit'],
                    installed.env(), tmp_path / 'fly.log')
    pids: dict = {}
    try:
        if moment == 'making the hosts':
            deadline = time.monotonic() + 30.0
            while not [n for n in namespaces() if n.startswith(f'tcn{fly.pid}-')]:
                assert fly.poll() is None and time.monotonic() < deadline
                time.sleep(0.01)
        else:
            pids = read_pids(out)
        status, stopped_in = interrupt_start_up(fly, out, tmp_path / 'fly.log')
    finally:
        stop_process(fly)
    assert status == 130
    assert stopped_in <= within
    assert [name for name in namespaces() if name.startswith(f'tcn{fly.pid}-')] == []
    for pid in pids.get('processes', {}).values():
        with pytest.raises(ProcessLookupError):
            os.killpg(pid, 0)
    links, rules, qdiscs = root_state()
    assert links == before[0]
    assert [r for r in rules.splitlines() if 'statistic' in r or 'DROP' in r] == \
        [r for r in before[1].splitlines() if 'statistic' in r or 'DROP' in r]
    assert 'tbf' not in qdiscs or qdiscs == before[2]


def test_stale_namespaces_of_a_dead_fly_are_removed():
    """A fly killed outright leaves its namespaces: the next flight's start removes them."""
    require_root()
    from team_control.flight import network_hosts
    from team_control.flight.network_hosts import Faults, NetworkHosts

    dead = subprocess.Popen(['true'])
    dead.wait()
    hosts = NetworkHosts(('uav1', 'uav2'), Faults(loss=0.1, bandwidth='1mbit'),
                         Path('/tmp') / f'tcn_stale_{os.getpid()}', pid=dead.pid)
    try:
        hosts.create()
        made = [name for name in namespaces() if name.startswith(f'tcn{dead.pid}-')]
        assert len(made) == 5
        hosts.created = []                      # as if its fly had been SIGKILLed
        removed = network_hosts.clean_stale()
        assert sorted(removed) == sorted(made)
        assert not [name for name in namespaces() if name.startswith(f'tcn{dead.pid}-')]
    finally:
        for name in namespaces():
            if name.startswith(f'tcn{dead.pid}-'):
                network_hosts.delete_namespace(name)


def test_every_host_reaches_every_other_past_the_kernel_s_neighbour_limit(tmp_path):
    """
    33 hosts (30 members) that all send to all: every datagram arrives, none needs ARP.

    The kernel's neighbour table is shared by every namespace and holds 1 024 entries
    learnt by ARP (net.ipv4.neigh.default.gc_thresh3, by default): 33² of them overflow
    it, and the hosts that come last cannot resolve anyone (m = 64 never got its plan).
    Each host has every other as a permanent neighbour instead (its right MAC address),
    which the limit does not count, and learns none by ARP: each host sends one datagram
    to every other, and receives one from each. The discovery server runs on the
    simulator's host and goes with its namespace.
    """
    require_root()
    from team_control.flight import network_hosts
    from team_control.flight.network_hosts import Faults, NetworkHosts

    members = tuple(f'uav{i}' for i in range(30))
    hosts = NetworkHosts(members, Faults(), tmp_path / 'network')
    try:
        hosts.create()
        assert hosts.server is not None and hosts.server.poll() is None
        others = {h.netns: [o.address for o in hosts.hosts if o is not h] for h in hosts.hosts}
        send = ('import socket, sys\n'
                's = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n'
                'for a in sys.argv[1:]:\n'
                '    s.sendto(b"team_control neighbour probe", (a, 9))\n')
        for netns, addresses in others.items():
            neighbours = subprocess.run(['ip', '-n', netns, 'neigh', 'show', 'dev', 'eth0'],
                                        capture_output=True, text=True, check=True).stdout
            assert sorted(line.split()[0] for line in neighbours.splitlines()
                          if 'PERMANENT' in line) == sorted(addresses)
            subprocess.run(['ip', 'netns', 'exec', netns, sys.executable, '-S', '-c', send,
                            *addresses], check=True, timeout=30)
        for host in hosts.hosts:
            snmp = subprocess.run(['ip', 'netns', 'exec', host.netns, 'cat', '/proc/net/snmp'],
                                  capture_output=True, text=True, check=True).stdout
            names, values = [line.split()[1:] for line in snmp.splitlines()
                             if line.startswith('Udp:')]
            udp = dict(zip(names, map(int, values)))
            sent = len(others[host.netns])      # the server on the simulator's may send too
            assert (udp['OutDatagrams'] >= sent if host.role == network_hosts.SIM_HOST
                    else udp['OutDatagrams'] == sent), (host.netns, udp)
            assert udp['SndbufErrors'] == 0, (host.netns, udp)
            # and every other host's datagram arrived (to port 9, where nothing listens)
            assert udp['NoPorts'] == sent, (host.netns, udp)
            learnt = subprocess.run(['ip', '-n', host.netns, 'neigh', 'show', 'nud', 'all'],
                                    capture_output=True, text=True, check=True).stdout
            assert all('PERMANENT' in line for line in learnt.splitlines()), learnt
    finally:
        hosts.destroy()
    assert not [n for n in namespaces() if n.startswith(f'{network_hosts.PREFIX}{os.getpid()}-')]
    assert hosts.server.poll() is not None


@pytest.mark.parametrize('args, said', [
    (['--compose'], '--compose and --network hosts exclude each other'),
    (['--blackout', 'uav2:1:1'], '--blackout needs --realtime'),
    (['--realtime', '--blackout', 'uav9:1:1'], "'uav9' is not a member"),
    (['--realtime', '--loss', '1.5'], '--loss must be a share in [0, 1)'),
    (['--realtime', '--bandwidth', 'fast'], '--bandwidth must be a tc rate'),
])
def test_refused_arguments_exit_2_in_one_line(tmp_path, args, said):
    """What --network hosts cannot do: exit 2, one line, nothing started."""
    result = subprocess.run([sys.executable, '-m', 'team_control.cli', 'fly',
                             str(team4(tmp_path)), '-o', str(tmp_path / 'fly'), '--network',
                             'hosts', *args], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and said in lines[0], lines
    assert not (tmp_path / 'fly' / 'logs').exists()


def test_faults_without_network_hosts_are_refused(tmp_path):
    """--loss without --network hosts: exit 2, one line."""
    result = subprocess.run([sys.executable, '-m', 'team_control.cli', 'fly',
                             str(team4(tmp_path)), '-o', str(tmp_path / 'fly'), '--loss', '0.1'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        'team-control: error: --loss, --blackout and --bandwidth need --network hosts']


def test_without_root_exit_2_in_one_line(tmp_path):
    """As an unprivileged user: exit 2, one line saying it needs root."""
    if os.geteuid() != 0:
        command: list[str] = []
    elif subprocess.run(['which', 'setpriv'], capture_output=True).returncode == 0:
        command = ['setpriv', '--reuid=65534', '--regid=65534', '--clear-groups',
                   '--inh-caps=-all', '--bounding-set=-all']
    else:
        pytest.skip('no setpriv to drop root')
    import tempfile

    with tempfile.TemporaryDirectory(prefix='team_control_') as where:   # nobody reads it
        directory = Path(where)
        directory.chmod(0o777)
        result = subprocess.run([*command, sys.executable, '-m', 'team_control.cli', 'fly',
                                 str(team4(directory)), '-o', str(directory / 'fly'),
                                 '--realtime', '--network', 'hosts'], capture_output=True,
                                text=True, timeout=120, env=dict(os.environ, HOME=where))
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'needs root' in lines[0], lines


def test_tc_rates_in_bytes_per_second():
    """tc(8)'s units: bit (and a bare number) bits per second, bps bytes per second."""
    from team_control.flight.network_hosts import rate_bytes

    assert rate_bytes('2mbit') == 250_000.0
    assert rate_bytes('500kbit') == 62_500.0
    assert rate_bytes('1.5mbps') == 1_500_000.0
    assert rate_bytes('8000') == 1000.0
    assert rate_bytes('1gbit') == 125_000_000.0


def test_the_planner_paces_each_plan_message_to_a_thin_link(tmp_path):
    """
    With --bandwidth the planner's plan writers go through flow controllers.

    They publish at PACE_SHARE of a link; every other process, and every process without
    --bandwidth, keeps the package's synchronous writers. The profile is one Fast DDS
    reads: checked by the thin-link lockstep flight (no XML error in any log).
    """
    import xml.etree.ElementTree as ET

    from team_control.contract.names import gains_topic, TUBE
    from team_control.flight import network_hosts as nh

    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}

    def profile(faults, role):
        hosts = nh.NetworkHosts(('uav1', 'uav2', 'uav3'), faults, tmp_path / role, pid=1)
        import atexit
        atexit.unregister(hosts.destroy)
        return ET.parse(hosts.profile(hosts.host(role))).getroot()

    root = profile(nh.Faults(bandwidth='2mbit'), nh.PLAN_HOST)
    controllers = {c.findtext('f:name', namespaces=ns): c for c in
                   root.iterfind('.//f:flow_controller_descriptor', ns)}
    writers = {w.get('profile_name'): w for w in root.iterfind('f:data_writer', ns)
               if w.findtext('f:qos/f:publishMode/f:kind', namespaces=ns) == 'ASYNCHRONOUS'}
    assert set(writers) == {TUBE, *(gains_topic(m) for m in ('uav1', 'uav2', 'uav3'))}
    for writer in writers.values():
        mode = writer.find('f:qos/f:publishMode', ns)
        assert mode.findtext('f:kind', namespaces=ns) == 'ASYNCHRONOUS'
        controller = controllers[mode.findtext('f:flow_controller_name', namespaces=ns)]
        per_period = int(controller.findtext('f:max_bytes_per_period', namespaces=ns))
        period = int(controller.findtext('f:period_ms', namespaces=ns))
        assert per_period * 1000 / period == pytest.approx(nh.PACE_SHARE * 250_000, rel=1e-3)
    assert len(controllers) == len(writers)
    for faults, role in ((nh.Faults(bandwidth='2mbit'), 'u0'), (nh.Faults(), nh.PLAN_HOST)):
        root = profile(faults, role)
        assert root.find('.//f:flow_controller_descriptor', ns) is None
        assert all(w.findtext('f:qos/f:publishMode/f:kind', namespaces=ns) == 'SYNCHRONOUS'
                   for w in root.iterfind('f:data_writer', ns))
        default = root.find('f:publisher/f:qos/f:publishMode/f:kind', ns)
        assert default.text == 'SYNCHRONOUS'
    assert 'RMW_FASTRTPS_USE_QOS_FROM_XML=1' in nh.SHM_WRAPPER


def test_every_host_discovers_through_the_flight_s_discovery_server(tmp_path):
    """
    Every process is a client of one discovery server on the simulator's host.

    The simulator's host (simulator, recorder, fly's node: they read the whole graph) holds
    super clients, every other host plain clients, all pointed at the server's address and
    port; the server's own profile is a SERVER there. The flight's own topics heartbeat
    every FAST_HEARTBEAT_MS, every other writer (the graph's) every DEFAULT_HEARTBEAT_MS.
    That Fast DDS reads these profiles and finds the team through the server is what the
    flights of this file show.
    """
    import atexit
    import xml.etree.ElementTree as ET

    from team_control.contract.names import cmd_topic, gains_topic, TEAM_POSES
    from team_control.flight import network_hosts as nh

    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    hosts = nh.NetworkHosts(('uav1', 'uav2'), nh.Faults(), tmp_path, pid=1)
    atexit.unregister(hosts.destroy)
    server = hosts.host(nh.SIM_HOST).address

    def period_ms(writer):
        times = writer.find('f:times/f:heartbeatPeriod', ns)
        return (1000 * int(times.findtext('f:sec', namespaces=ns))
                + int(times.findtext('f:nanosec', namespaces=ns)) // 1_000_000)

    for role, kind in ((nh.SIM_HOST, 'SUPER_CLIENT'), (nh.PLAN_HOST, 'CLIENT'),
                       ('uav2', 'CLIENT')):
        root = ET.parse(hosts.profile(hosts.host(role))).getroot()
        config = root.find('.//f:discovery_config', ns)
        assert config.findtext('f:discoveryProtocol', namespaces=ns) == kind
        remote = config.find('f:discoveryServersList/f:RemoteServer', ns)
        assert remote.get('prefix') == nh.DISCOVERY_PREFIX
        locator = remote.find('.//f:udpv4', ns)
        assert locator.findtext('f:address', namespaces=ns) == server
        assert int(locator.findtext('f:port', namespaces=ns)) == nh.DISCOVERY_PORT
        fast = {w.get('profile_name'): period_ms(w) for w in root.iterfind('f:data_writer', ns)}
        assert {cmd_topic('uav2'), gains_topic('uav2'), TEAM_POSES} <= set(fast)
        # a UAV's host names its own member's topics only; the others every member's
        assert (cmd_topic('uav1') in fast) == (role != 'uav2')
        assert set(fast.values()) == {nh.FAST_HEARTBEAT_MS}
        assert period_ms(root.find('f:publisher', ns)) == nh.DEFAULT_HEARTBEAT_MS
    root = ET.fromstring(nh.discovery_server_xml(server))
    rtps = root.find('f:participant/f:rtps', ns)
    assert rtps.findtext('f:prefix', namespaces=ns) == nh.DISCOVERY_PREFIX
    assert rtps.findtext('.//f:discoveryProtocol', namespaces=ns) == 'SERVER'
    locator = rtps.find('.//f:metatrafficUnicastLocatorList//f:udpv4', ns)
    assert (locator.findtext('f:address', namespaces=ns),
            int(locator.findtext('f:port', namespaces=ns))) == (server, nh.DISCOVERY_PORT)
