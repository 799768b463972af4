"""
flight_recorder (a real subprocess) and team_control.records.bag, against an in-process publisher.

The publisher is a node of its own rclpy Context that plays a flight of paper_fig1 at
20 steps: the plan (tube and gains, latched), then for every step the members' poses
(stamped with the step's flight time), their commands (and the LQ command on
/<member>/cmd_vel_nominal where the safety filter changed it), /team/poses and /clock,
plus a MarkerArray and the planner's, simulator's and controllers' /diagnostics (the
controllers' final status with the filter's totals). The flown trajectory is
``simulate``'s closed loop (with paper_fig1's filter), so the bag's metrics can be
checked against the plan and the filter log.

Signals are tested for real: the recorder runs as ``python -m
team_control.ros.recorder_node``. "Every message acknowledged before the signal is in
the bag" is made deterministic with ``Publisher.wait_for_all_acked``: once it returns,
the recorder's reader holds every message, and SIGINT/SIGTERM is sent at once, with no
sleep; the recorder must then drain its queues before it closes the bag.
"""

from __future__ import annotations

import json
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from support.recorder_player import Player, Recorder, STEPS
from support.scenario_files import offline, scenario_copy
from team_control.records.figures import FIGURE_NAMES
import yaml

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'

pytestmark = pytest.mark.ros


# --------------------------------------------------------------------------- fixtures

@pytest.fixture(scope='module')
def scenario_file(tmp_path_factory) -> Path:
    """config/paper_fig1.yaml with 20 steps (the data of reference.paper_fig1(steps=20))."""
    return scenario_copy(tmp_path_factory.mktemp('scenario'), 'paper_fig1.yaml', steps=STEPS)


@pytest.fixture(scope='module')
def flight(scenario_file):
    """Plan the scenario and fly it offline (what the publisher plays)."""
    trajectory, plan = offline(scenario_file)
    return plan, trajectory


@pytest.fixture
def player(ros_domain, flight):
    """Start a Player; shut it down after the test."""
    plan, trajectory = flight
    p = Player(plan, trajectory, ros_domain)
    yield p
    p.close()


def record(player: Player, scenario: Path, output: Path, steps: range, stop: int | None = None,
           **params) -> tuple[int, str]:
    """
    Record ``steps`` of the flight; then either wait for the exit or send signal ``stop``.

    The plan is published before the recorder starts: it must get it as a late joiner.
    """
    player.publish_plan()
    recorder = Recorder(scenario, output, **params)
    try:
        player.wait_for_recorder()
        player.publish_planner_status()
        player.publish_steps(steps)
        player.wait_acked()
        if stop is not None:
            recorder.process.send_signal(stop)
        return recorder.wait()
    finally:
        recorder.kill()


@pytest.fixture(scope='module')
def full_bag(ros_domain, flight, scenario_file, tmp_path_factory
             ) -> tuple[Path, str, int, int, Player]:
    """Record a whole flight with stop_at_end (the recorder exits by itself); and its player."""
    plan, trajectory = flight
    p = Player(plan, trajectory, ros_domain)
    try:
        out = tmp_path_factory.mktemp('full') / 'bag'
        start = time.time_ns()
        status, log = record(p, scenario_file, out, range(STEPS + 1))
        end = time.time_ns()
    finally:
        p.close()
    assert status == 0, log
    assert 'final poses of every member recorded' in log
    assert 'final diagnostics of every controller recorded' in log
    return out, log, start, end, p


# --------------------------------------------------------------------------- helpers

def bag_contents(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Topic → [(timestamp, raw CDR)] with rosbags."""
    from rosbags.rosbag2 import Reader

    out: dict[str, list[tuple[int, bytes]]] = {}
    with Reader(path) as reader:
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append((timestamp, raw))
    return out


def mcap_decoded(path: Path, topics: list[str]) -> dict[str, list]:
    """Topic → decoded messages, with the independent mcap + mcap_ros2 reader."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (file,) = path.glob('*.mcap')
    out: dict[str, list] = {}
    with file.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages(topics=topics):
            out.setdefault(channel.topic, []).append(decoded)
    return out


def expected_counts(player: Player, steps: int) -> dict[str, int]:
    """Messages per topic for steps 0 … ``steps`` − 1 (all of them: steps = STEPS + 1)."""
    names = player.names
    finals = len(names) if steps >= STEPS and player.finals else 0
    counts = {'/team/tube': 1, '/team/markers': 1, '/team/poses': steps, '/clock': steps,
              '/diagnostics': 1 + (steps == STEPS + 1) + finals}
    for i, name in enumerate(names):
        counts[f'/{name}/gains'] = 1
        counts[f'/{name}/pose'] = steps
        counts[f'/{name}/cmd_vel'] = min(steps, STEPS)
        nominal = int(player.log.active[:min(steps, STEPS), i].sum())
        if nominal:     # a topic is in the bag from its first message on
            counts[f'/{name}/cmd_vel_nominal'] = nominal
    return counts


def team_control(*args: str) -> subprocess.CompletedProcess:
    """Run the team-control command line."""
    return subprocess.run([sys.executable, '-m', 'team_control.cli', *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


# --------------------------------------------------------------------------- tests

def test_bag_layout_with_rosbags(full_bag, flight, scenario_file):
    """Topics, types, counts, version 9, MCAP, latched QoS and custom data as recorded."""
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader

    path, log, start, end, player = full_bag
    plan, _ = flight
    names = plan.scenario.names
    expected = expected_counts(player, STEPS + 1)
    # 17 + /team/flight_start, /team/stopped, /team/flight_status
    assert 'recording 20 topics to' in log
    assert f'bag closed: {sum(expected.values())} messages' in log
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['custom_data']['team_control.scenario'] == scenario_file.read_text()
    assert meta['custom_data']['team_control.mode'] == 'lockstep'
    types = {'/team/tube': 'std_msgs/msg/Float64MultiArray',
             '/team/poses': 'geometry_msgs/msg/PoseArray', '/clock': 'rosgraph_msgs/msg/Clock',
             '/team/markers': 'visualization_msgs/msg/MarkerArray',
             '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}
    for name in names:
        types.update({f'/{name}/gains': 'std_msgs/msg/Float64MultiArray',
                      f'/{name}/pose': 'geometry_msgs/msg/PoseStamped',
                      f'/{name}/cmd_vel': 'geometry_msgs/msg/TwistStamped',
                      f'/{name}/cmd_vel_nominal': 'geometry_msgs/msg/TwistStamped'})
    with Reader(path) as reader:
        assert {t: info.msgtype for t, info in reader.topics.items()} == types
        assert {t: info.msgcount for t, info in reader.topics.items()} == expected
        for connection in reader.connections:
            qos = connection.ext.offered_qos_profiles
            assert qos, connection.topic
            if connection.topic in ('/team/tube', '/team/markers') or connection.topic.endswith(
                    '/gains'):
                assert all(q.durability == QosDurability.TRANSIENT_LOCAL for q in qos)
            assert all(q.reliability == QosReliability.RELIABLE for q in qos)
    contents = bag_contents(path)
    # bag timestamps: the recorder's (wall) clock at reception, not the flight's /clock
    stamps = [stamp for messages in contents.values() for stamp, _ in messages]
    assert start <= min(stamps) <= max(stamps) <= end
    assert contents[f'/{names[0]}/pose'][0][1][:4] == b'\x00\x01\x00\x00'  # CDR, little end.


def test_bag_decodes_with_mcap_reader(full_bag, flight):
    """The independent mcap + mcap_ros2 reader decodes poses and gains to the published values."""
    from team_control.contract.units import Units
    from team_control.ros.plan_codec import encode_gains

    path = full_bag[0]
    plan, trajectory = flight
    names = plan.scenario.names
    units = Units.of_scenario(plan.scenario)
    decoded = mcap_decoded(path, [f'/{names[1]}/pose', f'/{names[1]}/gains'])
    poses = decoded[f'/{names[1]}/pose']
    assert len(poses) == STEPS + 1
    for k, msg in enumerate(poses):
        assert (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec) == units.stamp_ns(k)
        assert msg.header.frame_id == 'world'
        assert [msg.pose.position.x, msg.pose.position.y] == (
            units.length_scale * trajectory.x[k, 1]).tolist()
        assert msg.pose.position.z == plan.scenario.flight.altitude
    (gains,) = decoded[f'/{names[1]}/gains']
    sent = encode_gains(plan, 1)
    assert [d.label for d in gains.layout.dim] == [d.label for d in sent.layout.dim]
    assert [d.size for d in gains.layout.dim] == [d.size for d in sent.layout.dim]
    assert np.array_equal(np.asarray(gains.data), np.asarray(sent.data))


def test_read_flight_equals_published(full_bag, flight):
    """read_flight gives back trajectory, plan id, cost, mode, diagnostics and filter counts."""
    from team_control.records.bag import flight_metrics, read_flight

    path, player = full_bag[0], full_bag[4]
    plan, trajectory = flight
    got = read_flight(path)
    assert got.complete and got.problem is None
    assert got.scenario.names == plan.scenario.names
    assert got.plan_id == plan.plan_id and got.method == plan.method
    assert got.predicted_cost == plan.predicted_cost
    assert got.mode == 'lockstep'
    assert got.simulator == {'mode': 'lockstep', 'step': str(STEPS), 'missed_deadlines': '0'}
    assert np.array_equal(got.trajectory.t, trajectory.t)
    assert np.abs(got.trajectory.x - trajectory.x).max() <= 1e-12
    assert np.abs(got.trajectory.u - trajectory.u).max() <= 1e-9
    # the filter: counts summed over the controllers' final statuses, active steps from
    # /<member>/cmd_vel_nominal
    assert got.filter_counts == player.log.counts() and got.filter_counts.active_steps > 0
    assert np.array_equal(got.filter_active, player.log.active)
    assert set(got.controllers) == set(plan.scenario.names)
    metrics = flight_metrics(got)
    assert metrics['steps'] == STEPS and metrics['complete'] is True
    assert metrics['plan_id_matches_scenario'] is True
    assert metrics['safety_filter'] == 'barrier'
    counts = player.log.counts()
    assert (metrics['filter_active_steps'], metrics['max_filter_deviation'],
            metrics['containment_relaxed_steps'], metrics['qp_failures']) == (
        counts.active_steps, counts.max_deviation, counts.relaxed_steps, counts.qp_failures)


def test_recorder_waits_for_the_controllers_final_status_at_most_2_s(
        ros_domain, flight, scenario_file, tmp_path):
    """Without the controllers' final statuses the recorder still closes, 2 s after the poses."""
    from team_control.records.bag import read_flight

    plan, trajectory = flight
    player = Player(plan, trajectory, ros_domain, finals=False)
    try:
        player.publish_plan()
        recorder = Recorder(scenario_file, tmp_path / 'bag')
        try:
            player.wait_for_recorder()
            player.publish_steps(range(STEPS + 1))
            finished = time.monotonic()
            status, log = recorder.wait()
            waited = time.monotonic() - finished
        finally:
            recorder.kill()
    finally:
        player.close()
    assert status == 0, log
    assert 'no final diagnostics from the controller of uav1, uav2, uav3 within 2 s' in log
    assert 2.0 <= waited <= 10.0, waited
    got = read_flight(tmp_path / 'bag')
    assert got.complete and got.controllers == {}
    # no status: each member's active steps are its /cmd_vel_nominal messages
    assert got.filter_counts.active_steps == int(player.log.active.sum())
    assert got.filter_counts.qp_failures == 0


def test_reading_a_bag_needs_no_ros_message_packages(full_bag, flight):
    """read_flight + flight_metrics in a fresh interpreter: rclpy and messages stay unloaded."""
    plan, _ = flight
    code = ('import sys\n'
            'from team_control.records.bag import flight_metrics, read_flight\n'
            f'metrics = flight_metrics(read_flight({str(full_bag[0])!r}))\n'
            "print(metrics['plan_id'], sorted(k for k in sys.modules if k.split('.')[0] in "
            "('rclpy', 'rosidl_runtime_py', 'std_msgs', 'geometry_msgs')))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [plan.plan_id, '[]'], out.stdout


def test_report_and_plot_on_the_bag(full_bag, tmp_path, flight):
    """`team-control report BAG` prints the metrics; `plot BAG -o DIR` writes four figures."""
    path = full_bag[0]
    plan, _ = flight
    result = team_control('report', str(path))
    assert result.returncode == 0, result.stderr
    assert 'predicted cost V(t0, X0)' in result.stdout and 'INCOMPLETE' not in result.stdout
    assert f'{plan.predicted_cost:.12g}' in result.stdout
    result = team_control('plot', str(path), '-o', str(tmp_path / 'figures'))
    assert result.returncode == 0, result.stderr
    for name in FIGURE_NAMES:
        assert (tmp_path / 'figures' / name).stat().st_size > 0
    # a `fly` run directory that holds only bag/ is read through its bag
    shutil.copytree(path, tmp_path / 'run' / 'bag')
    result = team_control('report', '--json', str(tmp_path / 'run'))
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)['predicted_cost'] == plan.predicted_cost


@pytest.mark.parametrize('stop', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_mid_recording_keeps_everything(player, scenario_file, tmp_path, stop):
    """A signal mid-flight: exit 0, a valid bag with every acknowledged message, report works."""
    from team_control.records.bag import read_flight

    flown = 10
    out = tmp_path / 'bag'
    status, log = record(player, scenario_file, out, range(flown), stop=stop,
                         stop_at_end=False, mode='realtime')
    assert status == 0, log
    assert f'{stop.name}: stopping' in log and 'bag closed: ' in log
    names = player.names
    counts = {topic: len(messages) for topic, messages in bag_contents(out).items()}
    assert counts == expected_counts(player, flown)
    decoded = mcap_decoded(out, [f'/{names[0]}/pose'])
    assert len(decoded[f'/{names[0]}/pose']) == flown
    got = read_flight(out)
    assert not got.complete and got.mode == 'realtime'
    assert got.problem == f'{names[0]} has no pose for step {flown} of {STEPS} ' \
                          '(the recording stopped early)'
    assert got.trajectory.steps == flown - 1
    assert np.abs(got.trajectory.x - player.trajectory.x[:flown]).max() <= 1e-12
    if stop != signal.SIGINT:
        return
    result = team_control('report', str(out))
    assert result.returncode == 0, result.stderr
    assert 'INCOMPLETE flight (9 steps flown)' in result.stdout


def test_drain_writes_what_is_still_queued(player, ros_domain, scenario_file, tmp_path):
    """
    What the middleware acknowledged but the executor never handed over is written on stop.

    The recorder node runs in-process and is never spun while the player publishes, so
    every message waits in its subscriptions' queues (one topic 300 deep);
    drain() and close() must put all of them in the bag.
    """
    from geometry_msgs.msg import PoseStamped
    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile
    from team_control.ros import recorder_node, topics

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = recorder_node.FlightRecorder(context=context, parameter_overrides=[
        Parameter('scenario', value=str(scenario_file)),
        Parameter('output', value=str(tmp_path / 'bag'))])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        burst = 300
        state = topics.STATE
        extra = player.node.create_publisher(
            PoseStamped, topics.pose_topic(player.names[0]),
            QoSProfile(depth=burst, history=state.history, reliability=state.reliability,
                       durability=state.durability))
        player.wait_for_recorder()
        player.publish_plan()
        player.publish_planner_status()
        player.publish_steps(range(3))
        for k in range(burst):
            msg = PoseStamped()
            msg.header.frame_id = 'world'
            msg.pose.position.x = float(k)
            extra.publish(msg)
        player.wait_acked()
        assert extra.wait_for_all_acked(Duration(seconds=10.0))
        recorder_node.drain(executor, node)
        node.close()
    finally:
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        context.try_shutdown()
    counts = {topic: len(messages) for topic, messages in bag_contents(tmp_path / 'bag').items()}
    expected = expected_counts(player, 3)
    expected[topics.pose_topic(player.names[0])] += burst
    assert counts == expected


def test_bad_parameters_exit_2(ros_domain, scenario_file, tmp_path):
    """No scenario, an unreadable one, an existing output: one error line, exit status 2."""
    for scenario, output, what in [('', tmp_path / 'a', 'parameter scenario is empty'),
                                   (tmp_path / 'missing.yaml', tmp_path / 'b',
                                    'cannot read the scenario'),
                                   (scenario_file, tmp_path, 'exists already')]:
        recorder = Recorder(scenario, output)
        status, log = recorder.wait()
        assert status == 2, log
        errors = [line for line in log.splitlines() if '[ERROR]' in line]
        assert len(errors) == 1 and what in errors[0], log
    assert not (tmp_path / 'a').exists() and not (tmp_path / 'b').exists()


def write_pose_bag(path: Path, scenario_file: Path, trajectory, skip: set[tuple[int, int]]):
    """Write a bag of poses with rosbags alone (no ROS graph), leaving out (step, member)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    from team_control.contract.units import Units
    from team_control.records.bag import CUSTOM_SCENARIO
    from team_control.scenario_loader import load_scenario

    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    scenario = load_scenario(scenario_file)
    units = Units.of_scenario(scenario)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.set_custom_data(CUSTOM_SCENARIO, scenario_file.read_text())
        connections = [writer.add_connection(f'/{name}/pose', 'geometry_msgs/msg/PoseStamped',
                                             typestore=store) for name in scenario.names]
        for k in range(trajectory.steps + 1):
            sec, nanosec = divmod(units.stamp_ns(k), 10**9)
            for i, connection in enumerate(connections):
                if (k, i) in skip:
                    continue
                x, y = units.length_scale * trajectory.x[k, i]
                msg = types['geometry_msgs/msg/PoseStamped'](
                    header=types['std_msgs/msg/Header'](
                        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
                        frame_id='world'),
                    pose=types['geometry_msgs/msg/Pose'](
                        position=types['geometry_msgs/msg/Point'](x=x, y=y, z=50.0),
                        orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0,
                                                                          w=1.0)))
                writer.write(connection, k, store.serialize_cdr(msg, msg.__msgtype__))


def test_read_flight_names_a_lost_pose(scenario_file, flight, tmp_path):
    """A pose lost mid-flight: the trajectory stops before it and the problem names it."""
    from team_control.errors import FlightBagError
    from team_control.records.bag import flight_metrics, read_flight

    plan, trajectory = flight
    write_pose_bag(tmp_path / 'lost', scenario_file, trajectory, skip={(7, 2)})
    got = read_flight(tmp_path / 'lost')
    assert not got.complete and got.trajectory.steps == 6
    assert got.problem == ('uav3 has no pose for step 7 of 20 '
                           '(later steps are there: poses were lost)')
    assert got.plan_id is None and got.predicted_cost is None and got.mode is None
    metrics = flight_metrics(got)  # no plan in the bag: the cost is recomputed
    assert metrics['predicted_cost'] == plan.predicted_cost
    assert metrics['predicted_cost_source'] == 'recomputed' and metrics['complete'] is False
    write_pose_bag(tmp_path / 'none', scenario_file, trajectory, skip={(0, 1)})
    with pytest.raises(FlightBagError, match='no complete step in the bag: uav2 has no pose '
                                             'for step 0'):
        read_flight(tmp_path / 'none')
    with pytest.raises(FlightBagError, match='not a rosbag2 bag'):
        read_flight(tmp_path)


def test_reading_a_bag_does_not_import_rclpy(scenario_file, flight, tmp_path):
    """report/plot of a bag need no ROS graph: team_control.records.bag never imports rclpy."""
    write_pose_bag(tmp_path / 'bag', scenario_file, flight[1], skip=set())
    code = ('import sys; from pathlib import Path; from team_control.records import run_dir; '
            f'run_dir.read_metrics(Path({str(tmp_path / "bag")!r})); '
            f'run_dir.read_record(Path({str(tmp_path / "bag")!r})); '
            "print('rclpy' in sys.modules)")
    result = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == 'False'
