"""
``team-control fly``: every node its own process, a bag, metrics from the bag.

The executables come from a colcon build of this repository into a temporary workspace
(``--symlink-install``, built once per session by the ``installed`` fixture of
conftest.py, with flights.build_install; the colcon
test checks that layout), put first on AMENT_PREFIX_PATH of the ``fly`` subprocesses.
Networking rule: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the session's ROS_DOMAIN_ID
(test/conftest.py) are inherited by every process, except in the capture test: it runs
fly with both unset (fly's own default) and checks that no DDS packet leaves on a
non-loopback interface.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
from pathlib import Path
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from support.flights import (bag_poses, cli, command_steps, Install, interrupt_start_up,
                             killed_member_steps, read_pids, start_cli, stop_bound_steps,
                             stop_process, wait_for_line)
from support.scenario_files import scenario_copy
import yaml

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'

EXECUTABLES = ('ellipsoid_planner', 'uav_controller', 'uav_controllers', 'kinematic_simulator',
               'flight_recorder')


# -- helpers ---------------------------------------------------------------------------


def scheduling(pid: int) -> tuple[set[int], set[int]]:
    """Return the scheduling policies and nice values of every thread of process ``pid``."""
    policies, nices = set(), set()
    for task in Path(f'/proc/{pid}/task').iterdir():
        tid = int(task.name)
        with contextlib.suppress(ProcessLookupError, FileNotFoundError):
            policies.add(os.sched_getscheduler(tid))
            # /proc/TID/stat: field 19 is the nice value (after the parenthesised name)
            nices.add(int((task / 'stat').read_text().rpartition(')')[2].split()[16]))
    return policies, nices


def proc_matches(marker: str, domain_id: str) -> list[str]:
    """Return the processes (not this one, its ancestors) naming ``marker`` or in the domain."""
    mine = set()
    pid = os.getpid()
    while pid > 1:
        mine.add(pid)
        try:
            stat = Path(f'/proc/{pid}/stat').read_text()
        except OSError:
            break
        pid = int(stat.rsplit(')', 1)[1].split()[1])
    found = []
    env_entry = f'ROS_DOMAIN_ID={domain_id}'.encode()
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) in mine:
            continue
        try:
            cmdline = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode(
                errors='replace')
            environ = (entry / 'environ').read_bytes().split(b'\0')
        except OSError:
            continue
        if parent_of(entry) == os.getpid() and 'multiprocessing.' in cmdline:
            continue    # this test process' own helper (a sweep test's resource tracker)
        if marker in cmdline or env_entry in environ:
            found.append(f'{entry.name}: {cmdline[:160]}')
    return found


def parent_of(entry: Path) -> int:
    """Return the parent pid of the process at /proc/PID (0 once it is gone)."""
    try:
        return int((entry / 'stat').read_text().rsplit(')', 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return 0


def plain(value: object) -> object:
    """Return a decoded message as nested dicts/lists of Python scalars (either reader's)."""
    if dataclasses.is_dataclass(value):     # rosbags; ROS 2 constants are UPPER_CASE
        return {field.name: plain(getattr(value, field.name))
                for field in dataclasses.fields(value)
                if field.name != '__msgtype__' and not field.name.isupper()}
    if isinstance(value, SimpleNamespace):              # mcap_ros2: the fields are its slots
        return {name: plain(getattr(value, name)) for name in type(value).__slots__}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, np.ndarray):
        return [plain(item) for item in value.tolist()]
    if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
        return [plain(item) for item in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))       # NaN equal to NaN, -0.0 apart from 0.0
    return value


def mcap_decodes_every_topic(bag: Path) -> dict[str, list]:
    """
    Decode every message of every topic of ``bag`` with mcap + mcap_ros2; return them.

    Each topic decodes from the schema the bag itself carries, and every message equals
    what rosbags decodes (with the Jazzy type store, by type name) from the same record.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores

    store = get_typestore(Stores.ROS2_JAZZY)
    expected: dict[str, list] = {}
    types: dict[str, str] = {}
    with Reader(bag) as reader:
        for connection, _, raw in reader.messages():
            types[connection.topic] = connection.msgtype
            expected.setdefault(connection.topic, []).append(
                store.deserialize_cdr(raw, connection.msgtype))
    (file,) = bag.glob('*.mcap')
    decoded: dict[str, list] = {}
    with file.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for schema, channel, _, msg in reader.iter_decoded_messages():
            assert channel.message_encoding == 'cdr' and schema.encoding == 'ros2msg'
            assert schema.name == types[channel.topic], channel.topic
            decoded.setdefault(channel.topic, []).append(msg)
    assert {c.topic for c in summary.channels.values()} == set(types)
    assert sorted(decoded) == sorted(expected), "topics mcap decodes != the bag's topics"
    for topic, messages in expected.items():
        assert len(decoded[topic]) == len(messages), topic
        for k, (ours, theirs) in enumerate(zip(decoded[topic], messages)):
            assert plain(ours) == plain(theirs), f'{topic} message {k}: mcap != rosbags'
    return decoded


# -- colcon ----------------------------------------------------------------------------


def test_colcon_symlink_install_runs_the_planner(installed, tmp_path):
    """The colcon install has every executable; ellipsoid_planner publishes, then exits 0."""
    print(f'colcon build --symlink-install took {installed.build_seconds:.1f} s')
    for exe in EXECUTABLES:
        assert os.access(installed.lib / exe, os.X_OK), f'{installed.lib / exe} missing'
    log = tmp_path / 'planner.log'
    with open(log, 'wb') as out:
        planner = subprocess.Popen(
            [str(installed.lib / 'ellipsoid_planner'), '--ros-args', '-p',
             f'scenario:={CONFIG / "paper_fig1.yaml"}'], env=installed.env(), stdout=out,
            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_for_line(log, 'published on /team/tube', 60.0, planner)
        os.killpg(planner.pid, signal.SIGINT)
        status = planner.wait(15)
    finally:
        stop_process(planner)
    text = log.read_text()
    assert status == 0, text
    assert 'plan ' in text and 'paper_fig1' in text


@pytest.mark.parametrize('members, said', [
    ('[]', 'parameter members is empty'),
    ('[uav1, Uav2]', "parameter members: 'Uav2' is not a member name"),
    ('[uav1, uav1]', 'parameter members names a member twice'),
    ('[uav1, team]', "parameter members: 'team' is not a member name")])
def test_composed_controllers_refuse_bad_members(installed, members, said):
    """``uav_controllers`` with a bad ``members``: status 2, one error line naming it."""
    done = subprocess.run([str(installed.lib / 'uav_controllers'), '--ros-args', '-p',
                           f'members:={members}'], env=installed.env(), capture_output=True,
                          text=True, timeout=60)
    errors = [line for line in (done.stdout + done.stderr).splitlines() if 'ERROR' in line]
    assert done.returncode == 2, done.stdout + done.stderr
    assert len(errors) == 1 and said in errors[0], errors
    assert 'Traceback' not in done.stderr


# -- lockstep flights equal simulate ------------------------------------------------------


def fly_and_simulate(installed: Install, scenario: Path, out: Path, sim: Path,
                     figures: bool = False) -> tuple[object, object]:
    """Fly and simulate ``scenario``; return the flight read from the bag and simulate's."""
    from team_control.records.bag import read_flight
    from team_control.records.trajectory_csv import read_trajectory_csv

    flown = cli(['fly', scenario, '-o', out] + ([] if figures else ['--no-figures']),
                installed.env())
    print(flown.stdout)
    assert flown.returncode == 0, flown.stdout[-3000:] + flown.stderr[-3000:]
    simulated = cli(['simulate', scenario, '-o', sim, '--no-figures'], installed.env())
    assert simulated.returncode == 0, simulated.stderr
    bag = read_flight(out / 'bag')
    assert bag.complete, bag.problem
    return bag, read_trajectory_csv(sim / 'trajectory.csv')


def test_fly_paper_fig1_equals_simulate(installed, tmp_path):
    """The shipped paper_fig1 flown in lockstep equals ``simulate``; metrics, report, plot."""
    from team_control.numerics.closed_loop import wire_of
    from team_control.numerics.core.wire import from_speed, to_metres
    from team_control.records.trajectory_csv import read_trajectory_csv

    out, sim = tmp_path / 'fly', tmp_path / 'sim'
    bag, reference = fly_and_simulate(installed, CONFIG / 'paper_fig1.yaml', out, sim,
                                      figures=True)
    assert bag.trajectory.x.shape == reference.x.shape == (1001, 3, 2)
    wire = wire_of(bag.scenario)
    dx = float(np.max(np.abs(bag.trajectory.x - wire.seen(reference.x))))
    print(f'paper_fig1: max |Δx| bag vs simulate = {dx:.3g}')
    # the same arithmetic (numerics/core/wire.py): the poses are simulate's positions in metres
    assert np.array_equal(bag.trajectory.x, wire.seen(reference.x))
    written = read_trajectory_csv(out / 'trajectory.csv')
    assert np.array_equal(written.x, bag.trajectory.x)

    # the independent mcap + mcap_ros2 reader decodes every topic of this real bag
    decoded = mcap_decodes_every_topic(out / 'bag')
    names = bag.scenario.names
    scales = bag.scenario.flight
    required = {'/team/tube', '/team/poses', '/clock', '/team/markers', '/diagnostics',
                '/team/flight_start'} | {f'/{name}/{what}' for name in names
                                         for what in ('gains', 'cmd_vel')}
    print(f'mcap decoded {sum(map(len, decoded.values()))} messages on {len(decoded)} topics')
    assert required <= set(decoded), required - set(decoded)
    period_ns = 10_000_000          # time_scale 10 × dt 1/1000
    team = decoded['/team/poses']
    assert len(team) == 1001
    for k, msg in enumerate(team):
        assert msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec == k * period_ns
        xy = np.array([[p.position.x, p.position.y] for p in msg.poses])
        assert np.array_equal(xy, to_metres(reference.x[k], scales.length_scale))
    for i, name in enumerate(names):
        commands = decoded[f'/{name}/cmd_vel']
        assert len(commands) == 1000
        v = np.array([[c.twist.linear.x, c.twist.linear.y] for c in commands])
        assert np.array_equal(from_speed(v, scales.length_scale, scales.time_scale),
                              reference.u[:, i])

    fly_metrics = json.loads((out / 'metrics.json').read_text())
    sim_metrics = json.loads((sim / 'metrics.json').read_text())
    # the keys of `simulate`, those `report` adds for a bag, and the flight's own section
    assert set(fly_metrics) == set(sim_metrics) | {
        'flight', 'source', 'mode', 'complete', 'predicted_cost_source',
        'plan_id_matches_scenario', 'simulator', 'missing_steps'}
    assert fly_metrics['missing_steps'] == {}      # the recorder's check at close
    assert fly_metrics['predicted_cost_source'] == 'plan message'
    assert fly_metrics['plan_id_matches_scenario'] is True
    assert fly_metrics['predicted_cost'] == pytest.approx(sim_metrics['predicted_cost'],
                                                          rel=1e-12)
    assert fly_metrics['plan_id'] == sim_metrics['plan_id']
    assert fly_metrics['closed_loop_cost'] == pytest.approx(sim_metrics['closed_loop_cost'],
                                                            rel=1e-9)
    flight = fly_metrics['flight']
    assert flight['mode'] == 'lockstep' and flight['complete'] is True
    assert flight['flight_wall_s'] > 0 and flight['wall_time_s'] >= flight['flight_wall_s']
    # the timings are the simulator's final status as the bag holds it
    assert bag.flight_status is not None and bag.flight_status.state == 'done'
    assert flight['flight_wall_s'] == bag.flight_status.flying_s
    assert (out / 'scenario.yaml').is_file()
    assert sorted(p.name for p in (out / 'figures').glob('*.png'))

    pids = json.loads((out / 'logs' / 'pids.json').read_text())
    assert set(pids['processes']) == {'flight_recorder', 'ellipsoid_planner', 'controller_uav1',
                                      'controller_uav2', 'controller_uav3',
                                      'kinematic_simulator'}
    for name in pids['processes']:
        assert (out / 'logs' / f'{name}.log').is_file()

    for source in (out, out / 'bag'):
        report = cli(['report', source], installed.env())
        assert report.returncode == 0, report.stderr
        assert 'closed-loop cost J' in report.stdout
    plot = cli(['plot', out / 'bag', '-o', tmp_path / 'plots'], installed.env())
    assert plot.returncode == 0, plot.stderr
    assert list((tmp_path / 'plots').glob('*.png'))


# -- failures and bad input ------------------------------------------------------------


def test_fly_bad_scenario_exits_2_before_any_process(installed, tmp_path):
    """A bad scenario is one error line and status 2; nothing is started or written."""
    bad = tmp_path / 'bad.yaml'
    bad.write_text((CONFIG / 'paper_fig1.yaml').read_text().replace('omega: 0.1',
                                                                    'omega: -0.1'))
    result = cli(['fly', bad, '-o', tmp_path / 'out'], installed.env())
    assert result.returncode == 2, result.stderr
    assert 'omega' in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('value', ['0.001', 'nan'])
def test_fly_refuses_a_command_timeout_below_one_period(tmp_path, capsys, value):
    """``--command-timeout`` below one control period (20 ms here) is exit 2, one line."""
    from team_control.cli import main

    scenario = scenario_copy(tmp_path, CONFIG / 'paper_fig1.yaml', steps=200, time_scale=4.0)
    status = main(['fly', str(scenario), '-o', str(tmp_path / 'out'), '--realtime',
                   '--command-timeout', value])
    err = capsys.readouterr().err.strip()
    assert status == 2, err
    assert len(err.splitlines()) == 1
    assert '--command-timeout must be at least one control period (0.02 s)' in err
    assert not (tmp_path / 'out' / 'bag').exists()


def test_fly_without_executables_exits_1_saying_colcon(tmp_path):
    """No install on AMENT_PREFIX_PATH: one line naming colcon, status 1."""
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix)
    result = cli(['fly', CONFIG / 'paper_fig1.yaml', '-o', tmp_path / 'out'], env)
    assert result.returncode == 1
    assert 'colcon' in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / 'out').exists()


def test_fly_ill_posed_scenario_exits_3_with_the_planner_line(installed, tmp_path):
    """The planner's status 3 (Riccati escape) is passed on with its error; nothing is left."""
    ill = tmp_path / 'ill.yaml'
    ill.write_text(yaml.safe_dump({
        'name': 'ill_posed', 'dimension': 2,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': 200}, 'omega': 0.1,
        'min_separation': 0.01,
        'members': [{'name': 'uav1', 'start': [0.0, 0.0], 'target': [1.0, 1.0], 'beta': 1.0},
                    {'name': 'uav2', 'start': [0.1, 0.0], 'target': [1.1, 1.0], 'beta': 1.0}],
        'kappa': [[0.0, 6.0], [6.0, 0.0]],
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': [0.0, 0.0], 'shape': [[0.25, 0.0], [0.0, 0.25]]},
            {'t': 1.0, 'center': [1.0, 1.0], 'shape': [[0.25, 0.0], [0.0, 0.25]]}]},
        'flight': {'time_scale': 1.0, 'length_scale': 10.0, 'altitude': 50.0}}))
    out = tmp_path / 'out'
    result = cli(['fly', ill, '-o', out], installed.env(), timeout=120)
    assert result.returncode == 3, result.stdout + result.stderr
    assert 'ellipsoid_planner' in result.stderr and 'escape' in result.stderr.lower()
    assert proc_matches(str(tmp_path), os.environ['ROS_DOMAIN_ID']) == []


# -- realtime: a controller lost mid-flight ------------------------------------------------


class GroupMembers:
    """A client of /uav_controllers/set_parameters (the composed controllers) in this process."""

    def __init__(self) -> None:
        """Start a node in its own context; discovery goes on while the flight starts."""
        from rcl_interfaces.srv import SetParameters
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('group_members', context=self.context)
        self.client = self.node.create_client(SetParameters, '/uav_controllers/set_parameters')
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def wait(self, timeout: float) -> None:
        """Wait until the service is there."""
        assert self.client.wait_for_service(timeout_sec=timeout), \
            'no /uav_controllers/set_parameters'

    def set_members(self, members: list[str], timeout: float = 10.0) -> None:
        """Set ``members``: the nodes of the members left out are unloaded."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request(
            parameters=[Parameter('members', value=members).to_parameter_msg()])
        future = self.client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), 'set_parameters did not answer'
        result = future.result().results[0]
        assert result.successful, result.reason

    def close(self) -> None:
        """Shut the context down."""
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.mark.parametrize('deployment', ['separate', 'composed'])
@pytest.mark.realtime
def test_realtime_controller_lost_its_uav_stops_others_finish(installed, tmp_path, deployment):
    """
    One controller goes mid-flight: its UAV stops within command_timeout; the bag is complete.

    Separate processes: SIGKILL to its process. Composed (``--compose``): its node is
    unloaded from the one controller process (``members`` set without it), the other
    nodes of that process fly on. Counted in steps from the bag's stamps (no wall-clock
    window): uav2 moves until its last command's step j is flown and stops within
    command_timeout of flight time after.
    """
    from team_control.records.bag import read_flight

    from team_control.flight.fly import HOLD_PERIODS

    command_timeout = HOLD_PERIODS * 0.02     # fly's default: 3 control periods
    # the LQ alone: with the safety filter the others may stop for good beside the lost
    # member, wherever it stopped (test/flight/test_safety_flight.py has that flight)
    scenario = scenario_copy(tmp_path, CONFIG / 'paper_fig1.yaml', steps=200, time_scale=4.0,
                             safety={'filter': 'none'})
    period_ns = 20_000_000  # time_scale 4 × dt 1/200
    out = tmp_path / 'fly'
    compose = ['--compose'] if deployment == 'composed' else []
    fly = start_cli(['fly', scenario, '-o', out, '--realtime', '--no-figures', *compose],
                    installed.env(), tmp_path / 'fly.log')
    group = GroupMembers() if compose else None
    try:
        pids = read_pids(out)
        if group is not None:       # discovered before the flight starts
            group.wait(60.0)
        wait_for_line(out / 'logs' / 'kinematic_simulator.log', 'step 40/200', 60.0, fly)
        # real time keeps the normal policy (its latency is measured); the recorder gives way
        running = {name: scheduling(pid) for name, pid in pids['processes'].items()}
        if group is not None:
            group.set_members(['uav1', 'uav3'])
        else:
            os.killpg(pids['processes']['controller_uav2'], signal.SIGKILL)
        status = fly.wait(120)
    finally:
        stop_process(fly)
        if group is not None:
            group.close()
    text = (tmp_path / 'fly.log').read_text()
    print(text)
    assert status == 0, text
    if compose:
        assert set(pids['processes']) == {'flight_recorder', 'ellipsoid_planner',
                                          'uav_controllers', 'kinematic_simulator'}
        log = (out / 'logs' / 'uav_controllers.log').read_text()
        assert 'unloaded the controller of uav2' in log
    else:
        assert 'controller_uav2 exited' in text

    flight = read_flight(out / 'bag')
    assert flight.complete, flight.problem        # the final step of every member is in
    assert flight.trajectory.x.shape[0] == 201
    names = flight.scenario.names
    # realtime: stamped S + τ_k, S the flight start on the simulator's wall clock
    assert flight.start_ns > 1e18
    poses = bag_poses(out / 'bag', 'uav2', names)
    assert poses[-1][1] - flight.start_ns == 200 * period_ns
    commanded, stopped = killed_member_steps(out / 'bag', 'uav2', names, flight.start_ns,
                                             period_ns)
    bound = stop_bound_steps(command_timeout, period_ns)
    print(f'uav2: last command for step {commanded}, last move at step {stopped} of 200 '
          f'(at most {bound} steps after: command_timeout {command_timeout} s, '
          f'period {period_ns / 1e9:g} s)')
    # lost mid-flight: 'step 40/200' is logged when step 40's poses are out, and the kill
    # (or the unload) may come before uav2 answers them, not before it answered step 39's
    assert 39 <= commanded < 180
    # never a move later than the timeout allows. Earlier is possible: its last commands
    # may die with their writer (the recorder took them, the simulator had not yet); on a
    # loaded machine the controllers' process may stall for longer than command_timeout
    # (zero velocity, by design) and the commands it then sends in a burst die with the
    # writer it is unloading (seen in CI: stopped at 57, commands in the bag up to 67)
    assert 40 <= stopped <= commanded + bound
    stopped_ns = flight.start_ns + stopped * period_ns
    for name in ('uav1', 'uav3'):    # the others kept flying after uav2 stopped
        late = [p for _, stamp, p in bag_poses(out / 'bag', name, names) if stamp > stopped_ns]
        assert len(late) > 10 and not np.array_equal(late[0], late[-1])
        assert 199 in command_steps(out / 'bag', name, flight.start_ns, period_ns)
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['flight']['mode'] == 'realtime'
    assert metrics['flight']['controllers'] == deployment
    assert metrics['flight']['zero_commands'] > 0
    # the children inherit this process' policy and nice value (a CI runner may set them);
    # the recorder gives way: nice 10 and SCHED_BATCH
    own_policy, own_nice = os.sched_getscheduler(0), os.nice(0)
    for name, (policies, nices) in running.items():
        recorder = name == 'flight_recorder'
        assert policies == {os.SCHED_BATCH if recorder else own_policy}, (name, policies)
        assert nices == {min(own_nice + 10, 19) if recorder else own_nice}, (name, nices)


# -- Ctrl-C ------------------------------------------------------------------------------


@pytest.mark.parametrize('deployment', ['separate', 'composed'])
def test_sigint_to_fly_exits_130_bag_readable_nothing_left(installed, tmp_path, deployment):
    """SIGINT mid-flight: status 130, the bag opens with rosbags, no process of it is left."""
    from rosbags.rosbag2 import Reader

    scenario = scenario_copy(tmp_path, CONFIG / 'paper_fig1.yaml', steps=2000)
    out = tmp_path / 'fly'
    compose = ['--compose'] if deployment == 'composed' else []
    fly = start_cli(['fly', scenario, '-o', out, '--no-figures', *compose], installed.env(),
                    tmp_path / 'fly.log')
    try:
        pids = read_pids(out)
        wait_for_line(out / 'logs' / 'kinematic_simulator.log', 'step 200/2000', 60.0, fly)
        # a lockstep flight is batch work: every thread of every process at SCHED_BATCH
        running = {name: scheduling(pid) for name, pid in pids['processes'].items()}
        os.kill(fly.pid, signal.SIGINT)
        start = time.monotonic()
        status = fly.wait(60)
        stopped_in = time.monotonic() - start
    finally:
        stop_process(fly)
    text = (tmp_path / 'fly.log').read_text()
    print(text, f'fly stopped {stopped_in:.1f} s after SIGINT')
    assert status == 130, text
    for name, (policies, nices) in running.items():
        assert policies == {os.SCHED_BATCH}, (name, policies)
        assert nices == {os.nice(0)}, (name, nices)        # this process' (inherited)
    for name, pid in pids['processes'].items():
        with pytest.raises(ProcessLookupError):
            os.killpg(pid, 0)
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert proc_matches(str(tmp_path), os.environ['ROS_DOMAIN_ID']) == []
    with Reader(out / 'bag') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts.get('/team/poses', 0) > 200, counts     # the recorder's default poses:=team
    assert 'bag closed' in (out / 'logs' / 'flight_recorder.log').read_text()


START_UP_EXIT = 10.0
"""Seconds fly may take to exit after a SIGINT during a flight's start-up (was 21 s at
m = 16 and over a minute at m = 64 on hosts of their own, when no wait acted on it)."""


def test_sigint_during_the_start_up_exits_promptly_nothing_left(installed, tmp_path):
    """SIGINT once every process is started, before the plan is out: 130 within seconds."""
    scenario = scenario_copy(tmp_path, CONFIG / 'paper_fig1.yaml', steps=2000)
    out = tmp_path / 'fly'
    fly = start_cli(['fly', scenario, '-o', out, '--realtime', '--no-figures'],
                    installed.env(), tmp_path / 'fly.log')
    try:
        pids = read_pids(out)
        status, stopped_in = interrupt_start_up(fly, out, tmp_path / 'fly.log')
    finally:
        stop_process(fly)
    assert status == 130, (tmp_path / 'fly.log').read_text()
    assert stopped_in <= START_UP_EXIT
    for name, pid in pids['processes'].items():
        with pytest.raises(ProcessLookupError):
            os.killpg(pid, 0)
    assert proc_matches(str(tmp_path), os.environ['ROS_DOMAIN_ID']) == []


def test_a_second_signal_cuts_the_teardown_graces(tmp_path):
    """stop(): a process that ignores SIGINT gets SIGTERM at once when ``hurry`` says so."""
    from team_control.flight.processes import Child, stop

    def deaf() -> Child:
        code = ('import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); '
                "print('deaf', flush=True); time.sleep(30)")
        child = Child('deaf', [sys.executable, '-c', code], tmp_path / 'deaf.log')
        child.popen = subprocess.Popen(child.argv, start_new_session=True,
                                       stdout=subprocess.PIPE, text=True)
        assert child.popen.stdout is not None and child.popen.stdout.readline() == 'deaf\n'
        return child

    child = deaf()
    start = time.monotonic()
    stop([child], grace=10.0, hurry=lambda: True)
    hurried = time.monotonic() - start
    child = deaf()
    start = time.monotonic()
    stop([child], grace=1.0)
    patient = time.monotonic() - start
    print(f'hurried {hurried:.2f} s, patient {patient:.2f} s')
    assert hurried < 1.0 <= patient < 3.0
    assert not child.group_alive()


# -- no DDS traffic off the machine ---------------------------------------------------------


IFF_UP, IFF_LOOPBACK = 0x1, 0x8
SIOCGIFBRDADDR = 0x8919
PACKET_OUTGOING = 4
PROBE = b'team_control capture probe'   # not RTPS: nobody's DDS takes it for a message
PROBE_PORT = 9   # discard
NETWORK_PROBE = b'RTPS team_control network capture probe'
"""test/flight/test_network_hosts.py's own capture probe (to PROBE_PORT, starting with RTPS on
purpose): another pytest worker may send it while this test captures, so it is not ours."""
PROBE_GROUP = '239.255.0.1'     # the RTPS discovery group, when an interface has no broadcast
NETWORK_VARIABLES = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID', 'ROS_LOCALHOST_ONLY',
                     'ROS_STATIC_PEERS')


def capture_interfaces() -> list[str]:
    """Return the non-loopback interfaces that are up."""
    names = []
    for path in sorted(Path('/sys/class/net').iterdir()):
        try:
            flags = int((path / 'flags').read_text(), 16)
            state = (path / 'operstate').read_text().strip()
        except (OSError, ValueError):
            continue
        if flags & IFF_UP and not flags & IFF_LOOPBACK and state != 'down':
            names.append(path.name)
    return names


def udp_of_frame(frame: bytes) -> tuple[int, int, bytes] | None:
    """Return (source port, destination port, payload) of an Ethernet frame holding UDP."""
    offset, ethertype = 14, struct.unpack_from('!H', frame, 12)[0] if len(frame) >= 14 else 0
    while ethertype in (0x8100, 0x88A8) and len(frame) >= offset + 4:   # VLAN tags
        ethertype = struct.unpack_from('!H', frame, offset + 2)[0]
        offset += 4
    if ethertype == 0x0800 and len(frame) >= offset + 20:
        ihl = (frame[offset] & 0x0F) * 4
        if frame[offset + 9] != 17:
            return None
        offset += ihl
    elif ethertype == 0x86DD and len(frame) >= offset + 40:
        if frame[offset + 6] != 17:
            return None
        offset += 40
    else:
        return None
    if len(frame) < offset + 8:
        return None
    sport, dport = struct.unpack_from('!HH', frame, offset)
    return sport, dport, frame[offset + 8:]


def dds_ports(domain_id: int) -> range:
    """Return the UDP ports of a ROS domain (RTPS: 7400 + 250 d … + 249)."""
    return range(7400 + 250 * domain_id, 7400 + 250 * (domain_id + 1))


class Capture:
    """A raw AF_PACKET capture on some interfaces, in a thread, keeping the UDP it sees."""

    def __init__(self, interfaces: list[str]) -> None:
        """Open one raw socket per interface (PermissionError without CAP_NET_RAW)."""
        self.sockets = []
        for name in interfaces:
            sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
            sock.bind((name, 0))
            sock.settimeout(0.2)
            self.sockets.append((name, sock))
        self.frames = 0
        self.probes = dict.fromkeys(interfaces, 0)
        """Our own probe, seen going out on each interface."""
        self.outgoing: list[tuple[str, int, int, bytes]] = []
        """(interface, source port, destination port, payload head) of outgoing UDP."""
        self.incoming_rtps = 0
        self.stop = threading.Event()
        self.threads = [threading.Thread(target=self.loop, args=(name, sock), daemon=True)
                        for name, sock in self.sockets]

    def __enter__(self) -> Capture:
        """Start capturing."""
        for thread in self.threads:
            thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        """Stop capturing and close the sockets."""
        self.stop.set()
        for thread in self.threads:
            thread.join(2.0)
        for _, sock in self.sockets:
            sock.close()

    def loop(self, name: str, sock: socket.socket) -> None:
        """Receive frames until stopped; keep the UDP ones (and our probes)."""
        while not self.stop.is_set():
            try:
                frame, address = sock.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                return
            self.frames += 1
            udp = udp_of_frame(frame)
            if udp is None:
                continue
            sport, dport, payload = udp
            if address[2] != PACKET_OUTGOING:
                self.incoming_rtps += payload.startswith(b'RTPS')
            elif payload.startswith(PROBE):
                self.probes[name] += 1
            else:
                self.outgoing.append((name, sport, dport, payload[:len(NETWORK_PROBE)]))

    def dds(self, domain_id: int) -> list[str]:
        """Return the outgoing UDP that is DDS: RTPS messages, or to the domain's ports."""
        ports = dds_ports(domain_id)
        return [f'{name}: UDP {sport} -> {dport}, payload {head[:8]!r}'
                for name, sport, dport, head in self.outgoing
                if (head.startswith(b'RTPS') or dport in ports)
                and not (dport == PROBE_PORT and head == NETWORK_PROBE)]


def send_probe(interface: str) -> str:
    """
    Send one UDP packet (payload PROBE, to the discard port) out of ``interface``.

    To its IPv4 broadcast address, else (no broadcast address) to the RTPS discovery
    group through the interface. Returns where it went; fails the test when it cannot
    be sent, naming why (the capture could not be shown to work there).
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            request = struct.pack('256s', interface.encode()[:15])
            target = socket.inet_ntoa(fcntl.ioctl(sock.fileno(), SIOCGIFBRDADDR,
                                                  request)[20:24])
            if target == '0.0.0.0':
                raise OSError('no broadcast address')
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        except OSError:
            target = PROBE_GROUP
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_BINDTODEVICE, interface.encode())
            sock.sendto(PROBE, (target, PROBE_PORT))
        except OSError as error:
            pytest.fail(f'cannot send the capture probe out of {interface} (to {target}): '
                        f'{error}; without it the capture there is unverified')
    return target


def environ_of(pid: int) -> dict[str, str]:
    """Return the environment of process ``pid`` (from /proc)."""
    entries = Path(f'/proc/{pid}/environ').read_bytes().split(b'\0')
    return dict(e.decode(errors='replace').split('=', 1) for e in entries if b'=' in e)


def test_no_dds_packet_leaves_on_non_loopback_interfaces(installed, tmp_path):
    """
    During a fly, a raw capture on every non-loopback interface sees no DDS/RTPS packet.

    fly runs with ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_DOMAIN_ID unset: its own default
    (LOCALHOST, a free domain it reserves) is what keeps DDS on the machine. The capture
    proves it works: a probe it sends out of each interface must be seen there going out.
    It needs an interface that is up and raw sockets (CAP_NET_RAW); without either the
    test fails saying so.
    """
    interfaces = capture_interfaces()
    if not interfaces:
        pytest.fail('no non-loopback network interface is up: the DDS capture needs one to '
                    'watch (see /sys/class/net)')
    try:
        capture = Capture(interfaces)
    except PermissionError:
        pytest.fail('raw AF_PACKET sockets are not permitted: the DDS capture needs '
                    'CAP_NET_RAW (run as root, or setcap cap_net_raw+ep on the Python '
                    f'interpreter {sys.executable})')
    env = installed.env()
    for name in NETWORK_VARIABLES:
        env.pop(name, None)
    scenario = scenario_copy(tmp_path, CONFIG / 'paper_fig1.yaml', steps=300)
    out = tmp_path / 'fly'
    with capture:
        targets = {name: send_probe(name) for name in interfaces}
        deadline = time.monotonic() + 3.0
        while not all(capture.probes.values()) and time.monotonic() < deadline:
            time.sleep(0.05)
        print(f'capture control: probes to {targets}, seen going out {capture.probes}')
        unseen = [name for name, seen in capture.probes.items() if not seen]
        assert not unseen, f'the capture did not see its own probe leave on {unseen}'
        fly = start_cli(['fly', scenario, '-o', out, '--no-figures'], env,
                        tmp_path / 'fly.log')
        try:
            pids = read_pids(out)
            children = {name: environ_of(pid) for name, pid in pids['processes'].items()}
            status = fly.wait(240)
        finally:
            stop_process(fly)
        time.sleep(0.5)
    text = (tmp_path / 'fly.log').read_text()
    assert status == 0, text[-3000:]
    domain = int(pids['domain_id'])
    leaked = capture.dds(domain)
    print(f'captured {capture.frames} frames on {interfaces}, fly in domain {domain}; '
          f'outgoing UDP {len(capture.outgoing)}, of it DDS {len(leaked)}; incoming RTPS '
          f'(other hosts) {capture.incoming_rtps}')
    assert leaked == [], leaked[:5]
    # the default that kept it on the machine is fly's own: every child got it from fly
    for name, environ in children.items():
        assert environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST', name
        assert environ.get('ROS_DOMAIN_ID') == str(domain), name


def test_flight_processes_get_the_fastdds_profile(installed, tmp_path, monkeypatch):
    """
    The flight's processes get the installed config/fastdds.xml.

    Unless a profile file is named already; Fast DDS loads it without an error (a broken
    copy shows what an error looks like).
    """
    from team_control.flight.environment import child_environment, PROFILE_VARIABLES

    for name in PROFILE_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv('AMENT_PREFIX_PATH', installed.env()['AMENT_PREFIX_PATH'])
    profile = Path(child_environment(None, tmp_path)['FASTRTPS_DEFAULT_PROFILES_FILE'])
    assert profile == installed.prefix / 'share' / 'team_control' / 'config' / 'fastdds.xml'
    assert profile.samefile(ROOT / 'config' / 'fastdds.xml')
    for name in PROFILE_VARIABLES:       # the user's own profile is kept, under either name
        monkeypatch.setenv(name, '/elsewhere/profile.xml')
        env = child_environment(None, tmp_path)
        assert env[name] == '/elsewhere/profile.xml'
        assert all(env.get(other) is None for other in PROFILE_VARIABLES if other != name)
        monkeypatch.delenv(name)

    node = ('import rclpy; from std_msgs.msg import Header; rclpy.init(); '
            "n = rclpy.create_node('profile_check'); "
            "n.create_publisher(Header, 'profile_check', 10).publish(Header()); "
            'n.destroy_node(); rclpy.shutdown()')
    broken = tmp_path / 'broken.xml'
    broken.write_text(profile.read_text().replace('heartbeatPeriod>', 'heartbeatPeriodX>'))
    for path, errors in ((profile, False), (broken, True)):
        result = subprocess.run([sys.executable, '-c', node], capture_output=True, text=True,
                                timeout=60, env=installed.env(
                                    FASTRTPS_DEFAULT_PROFILES_FILE=str(path)))
        said = result.stdout + result.stderr        # Fast DDS logs to stdout
        assert result.returncode == 0, said[-2000:]
        assert ('XMLPARSER' in said) == errors, said[-2000:]


def _announcements(installed, profile: Path, domain: int) -> int:
    """
    Count the discovery datagrams a new participant sends in its first 2.8 s.

    Counted on the metatraffic unicast port of participant id 31 (RTPS: 7400 + 250 d + 10 +
    2 · 31), the highest that rmw_fastrtps announces a LOCALHOST participant to, with a UDP
    socket of the test on 127.0.0.1 (no participant of the domain has that id here).
    """
    node = ('import time, rclpy; rclpy.init(); '
            "n = rclpy.create_node('announcement_check'); time.sleep(2.8); "
            'n.destroy_node(); rclpy.shutdown()')
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.bind(('127.0.0.1', 7400 + 250 * domain + 10 + 2 * 31))
        listener.settimeout(0.1)
        process = subprocess.Popen([sys.executable, '-c', node], stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL, env=installed.env(
                                       FASTRTPS_DEFAULT_PROFILES_FILE=str(profile)))
        count = 0
        deadline = time.monotonic() + 60
        while process.poll() is None and time.monotonic() < deadline:
            with contextlib.suppress(TimeoutError):
                count += listener.recv(65536).startswith(b'RTPS')
        process.kill()
        assert process.wait() == 0
    return count


def test_profile_makes_a_new_participant_announce_itself_longer(installed, tmp_path,
                                                                ros_domain):
    """
    With config/fastdds.xml a new participant announces itself ~19 times in its first 2.8 s.

    20 announcements 150 ms apart (the profile) against Fast DDS' 5, 100 ms apart, and the
    next one 3 s later (the same file without its participant profile): a flight's
    participants that lost each other's first announcements while the flight's processes
    started (a UDP buffer overflow on a busy machine) meet again within 150 ms, not 3 s.
    """
    profile = Path(installed.prefix / 'share' / 'team_control' / 'config' / 'fastdds.xml')
    text = profile.read_text()
    default = tmp_path / 'without_participant_profile.xml'
    default.write_text(text[:text.index('  <participant ')]
                       + text[text.index('</participant>') + len('</participant>\n'):])
    assert '<participant' not in default.read_text() and '<publisher' in default.read_text()
    assert _announcements(installed, profile, ros_domain) >= 15
    assert _announcements(installed, default, ros_domain) <= 10


def test_fly_leaves_its_node_when_the_middleware_does_not_let_it_go(tmp_path, monkeypatch):
    """
    A shutdown stuck in the middleware (a Fast DDS deadlock seen once) does not hang fly.

    FlightLink.close gives up after its timeout and says so (abandoned()); the CLI then
    leaves with os._exit(fly's status), where nothing else is stuck it returns normally;
    and fly closes its own node before it stops the flight's processes.
    """
    from team_control import cli
    from team_control.flight import fly as fly_module
    from team_control.flight import link as link_module

    monkeypatch.setattr(link_module, '_ABANDONED', [])
    link = link_module.FlightLink(('uav1',), int(os.environ['ROS_DOMAIN_ID']), [])
    # what fly waits for before it starts late controllers: the nodes its node sees
    import rclpy
    from rclpy.context import Context

    other = Context()
    rclpy.init(context=other, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    node = rclpy.create_node('early_starter', context=other)
    deadline = time.monotonic() + 20.0
    while '/early_starter' not in link.full_node_names() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert {'/early_starter', '/fly'} <= link.full_node_names()
    node.destroy_node()
    other.try_shutdown()
    release = threading.Event()
    shutdown = link.context.try_shutdown
    monkeypatch.setattr(link.context, 'try_shutdown', lambda: release.wait(30.0))
    start = time.monotonic()
    assert link.close(timeout=0.5) is False
    assert time.monotonic() - start < 2.0
    assert link_module.abandoned()
    shutdown()
    release.set()
    link.closer.join(10.0)
    assert not link.closer.is_alive()

    exits: list[int] = []
    monkeypatch.setattr(fly_module, 'fly', lambda options: 4)
    monkeypatch.setattr(os, '_exit', exits.append)
    argv = ['fly', str(CONFIG / 'paper_fig1.yaml'), '-o', str(tmp_path / 'out')]
    assert cli.main(argv) == 4
    assert exits == [4]
    monkeypatch.setattr(link_module, '_ABANDONED', [])
    assert cli.main(argv) == 4
    assert exits == [4]

    calls: list[str] = []
    monkeypatch.setattr(fly_module, 'stop', lambda children, grace=0.0, hurry=None: calls.append(
        f'stop {" ".join(child for child in children)} ({grace:g} s)'))
    for began, graces in ((True, (5, 20)), (False, (1, 1))):
        calls.clear()
        flight = SimpleNamespace(options=SimpleNamespace(external=False), simulator='simulator',
                                 controllers=['uav1'], planner='planner', recorder='recorder',
                                 close_link=lambda: calls.append('close link'),
                                 abandon_link=lambda: calls.append('abandon link'),
                                 flight_began=lambda began=began: began, signals=1)
        fly_module.Flight.shutdown(flight)
        # a flight stopped before it started: short graces, nothing to keep, fly's own node
        # left to the process' end (its destruction may hold the GIL for minutes)
        assert calls == [f'{"close" if began else "abandon"} link',
                         f'stop simulator uav1 planner ({graces[0]} s)',
                         f'stop recorder ({graces[1]} s)']


def test_late_starters_large_separate_flights_and_network_hosts():
    """
    More participants than find each other on one host (32): the controllers start last.

    On network hosts the planner starts last (the team is up before the ground station
    plans, docs/ros-graph.md).

    rmw_fastrtps announces a participant on localhost to participant ids 0–31 only; the
    recorder, the planner and the simulator start first and the controllers once fly's
    node sees those three (then they hold ids below 32, which every controller reaches).
    At m = 40 without it the simulator never saw 10 of the controllers nor the plan
    (bench/README.md, "Flights at scale, fourth pass"); with it the flight flies.
    """
    from team_control.flight import fly as fly_module

    def flight(m: int, compose: bool = False) -> fly_module.Flight:
        new = object.__new__(fly_module.Flight)

        def child(name: str, node: str = '') -> fly_module.Child:
            return fly_module.Child(name, [], Path(f'{name}.log'), node=node)

        new.controllers = ([child('uav_controllers')] if compose else
                           [child(f'controller_uav{i}', f'/uav{i}/uav_controller')
                            for i in range(m)])
        new.recorder, new.planner = child('flight_recorder'), child('ellipsoid_planner')
        new.children = [new.recorder, new.planner, *new.controllers,
                        child('kinematic_simulator')]
        new.network = None
        return new

    assert fly_module.LOCALHOST_PARTICIPANTS == 32
    assert flight(28).late_starters() == []          # 31 processes and fly's node
    big = flight(29)
    assert big.late_starters() == big.controllers
    assert flight(200, compose=True).late_starters() == []

    calls: list[str] = []
    big.options = SimpleNamespace(timeout=10.0, external=False)
    big.started = time.monotonic()
    big.start = lambda child: calls.append(f'start {child.name}')
    big.open_link = lambda: calls.append('link')
    big.wait_for_nodes = lambda children, deadline: calls.append(
        'wait ' + ' '.join(child.node_name for child in children))
    big.write_pids = lambda: calls.append('pids')
    big.supervise = lambda deadline: calls.append('supervise')
    big.shutdown = lambda: calls.append('shutdown')
    big.run()
    first = ['start flight_recorder', 'start ellipsoid_planner', 'start kinematic_simulator',
             'link', 'wait /flight_recorder /ellipsoid_planner /kinematic_simulator']
    assert calls[:5] == first
    assert calls[5:34] == [f'start controller_uav{i}' for i in range(29)]
    assert calls[34:] == ['pids', 'supervise', 'shutdown']

    # on network hosts the planner starts last, once every other node (by its full name)
    # is seen, whatever the team's size
    hosts = flight(3)
    hosts.network = SimpleNamespace(create=lambda interrupted: None, hosts=[], subnet='s',
                                    bridge_ns='b', record=lambda path: None,
                                    discovery_said=lambda: '',
                                    destroy=lambda: calls.append('destroy'))
    hosts.logs = Path('/nonexistent')
    hosts.network_faults = lambda: ''
    assert hosts.late_starters() == [hosts.planner]
    calls.clear()
    for name in ('start', 'open_link', 'write_pids', 'supervise', 'shutdown'):
        setattr(hosts, name, getattr(big, name))
    hosts.options = big.options
    hosts.started = time.monotonic()
    hosts.wait_for_nodes = lambda children, deadline: calls.append(
        'wait ' + ' '.join(child.node_name for child in children))
    hosts.run()
    assert calls == ['start flight_recorder', 'start controller_uav0', 'start controller_uav1',
                     'start controller_uav2', 'start kinematic_simulator', 'link',
                     'wait /flight_recorder /uav0/uav_controller /uav1/uav_controller '
                     '/uav2/uav_controller /kinematic_simulator',
                     'start ellipsoid_planner', 'pids', 'supervise', 'shutdown', 'destroy']


def test_flight_timings_come_from_the_bag_when_fly_missed_the_final_status():
    """The flight's timings: the bag's final status (fly's node may miss the last one)."""
    from types import SimpleNamespace

    from team_control.contract.flight_status import FlightStatus
    from team_control.flight.outputs import flight_section
    from team_control.scenario_loader import load_scenario

    sc = load_scenario(CONFIG / 'paper_fig1.yaml')
    flying = FlightStatus(state='flying', plan_id='p', step=990, steps=1000)
    done = FlightStatus(state='done', plan_id='p', step=1000, steps=1000, flying_s=4.0,
                        waited_s=0.5)
    flight = SimpleNamespace(scenario=sc, flight_time=10.0, env={}, start_ns=0,
                             options=SimpleNamespace(mode='lockstep', pose_source='team',
                                                     compose=False))
    for heard in (None, flying, done):
        flight.status = heard
        section = flight_section(flight, {}, 7.0, recorded=done)
        assert (section['flight_wall_s'], section['waited_for_plan_s']) == (4.0, 0.5)
        assert section['real_time_factor'] == 2.5
    flight.status = flying
    assert 'flight_wall_s' not in flight_section(flight, {}, 7.0, recorded=None)
    flight.status = done       # no status in the bag: what fly heard
    assert flight_section(flight, {}, 7.0, recorded=None)['flight_wall_s'] == 4.0
