"""The ROS nodes in one process, through team_control.testing (launch-free)."""

from __future__ import annotations

from pathlib import Path
import time

from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
import numpy as np
import pytest
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from support.scenario_files import offline, scenario_copy
from team_control.numerics.core.wire import from_speed
from team_control.ros import topics
from team_control.ros.stamps import time_msg
from team_control.testing import team_flight
import yaml

pytestmark = pytest.mark.ros

CONFIG = Path(__file__).resolve().parents[2] / 'config'


@pytest.mark.kernel
@pytest.mark.parametrize('lean', [False, True], ids=['executor', 'lean_loop'])
def test_lockstep_in_process_equals_simulate(tmp_path, lean):
    """The harness flies paper_fig1 (200 steps, its filter on) as ``simulate``, bit for bit."""
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=200)
    with team_flight(path, lean=lean) as flight:
        flown = flight.fly(timeout=60)
    expected, _ = offline(path)
    assert flown.x.shape == expected.x.shape
    assert np.array_equal(flown.x, expected.x)
    assert np.array_equal(flown.u, expected.u)


def test_controllers_on_member_pose_topics_in_3d(tmp_path):
    """
    pose_source 'members' (m² deliveries, as with real UAVs) flies the 3-D scenario too.

    The LQ alone (``safety: none``): this is the pose transport; the 3-D flight with the
    filter through processes is in test/flight/test_safety_flight.py.
    """
    path = scenario_copy(tmp_path, 'swarm3d.yaml', steps=60, safety={'filter': 'none'})
    with team_flight(path, pose_source='members') as flight:
        flown = flight.fly(timeout=90)
    expected, _ = offline(path)
    assert np.array_equal(flown.x, expected.x)


def test_controller_before_planner_waits_and_late_controller_joins(tmp_path, capfd):
    """
    Start a controller before the planner and another one late.

    Before the plan the early controller is sent poses and another member's gains on its
    own gains topic: it takes no plan, commands nothing and says it is waiting for the
    plan once, however many poses come. The simulator waits for the controller that
    joins late; the flight is still exactly the offline one.
    """
    from team_control.ros.plan_codec import encode_gains

    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=100)
    expected, plan = offline(path)
    with team_flight(path, start=False) as flight:
        early = flight.start_controller('uav1')
        listener = flight.add(CommandListener(flight, plan.scenario.names))
        meddler = flight.add(Node('meddler', context=flight.context))
        foreign = meddler.create_publisher(Float64MultiArray, topics.gains_topic('uav1'),
                                           topics.LATCHED)
        foreign.publish(encode_gains(plan, plan.scenario.names.index('uav2')))
        poses = meddler.create_publisher(PoseArray, topics.TEAM_POSES, topics.STATE)
        for _ in range(5):
            msg = PoseArray()
            msg.header.frame_id = topics.WORLD_FRAME
            msg.header.stamp = time_msg(0)
            msg.poses = [PoseStamped().pose for _ in plan.scenario.names]
            poses.publish(msg)
            flight.spin_until(lambda: False, timeout=0.1)
        flight.spin_until(lambda: early.core.dropped['bad_plan'] >= 1
                          and early.core.dropped['before_plan'] >= 5, timeout=5.0)
        dropped = early.core.dropped
        assert dropped['bad_plan'] == 1, dict(dropped)          # uav2's gains refused
        assert dropped['before_plan'] == 5, dict(dropped)       # every pose, unused
        assert early.core.plan is None and early.core.book is None
        assert early.core.commands == 0 and listener.received == []
        flight.remove(meddler)
        flight.start_planner()
        assert flight.spin_until(lambda: early.core.plan is not None, timeout=10)
        assert early.core.plan.member == 'uav1' and early.core.plan.info.plan_id == plan.plan_id
        flight.start_controller('uav2')
        sim = flight.start_simulator()
        flight.spin_until(lambda: False, timeout=1.0)
        assert not sim.started, 'the simulator must wait for the third controller'
        late = flight.start_controller('uav3')
        flown = flight.fly(timeout=60)
        assert late.core.plan is not None and late.core.commands == 100
    assert np.array_equal(flown.x, expected.x)
    err = capfd.readouterr().err
    # the constructor's line, then the one said when poses come before the plan: once
    assert err.count('controller of uav1: waiting for the plan') == 1
    # (the late uav3 may say it too: /team/poses can reach it before its gains)
    assert err.count('[uav1.uav_controller]: poses arrive but no plan yet') == 1, err
    assert err.count('ignoring gains of uav2 on my topic') == 1


class CommandListener(Node):
    """Records every /<member>/cmd_vel of ``names``: (member, stamp ns, (vx, vy, vz), frame)."""

    def __init__(self, flight, names) -> None:
        """Subscribe (reliable, as the simulator) to the command topic of every member."""
        super().__init__('command_listener', context=flight.context)
        self.received: list[tuple[str, int, tuple[float, float, float], str]] = []
        for name in names:
            self.create_subscription(TwistStamped, topics.cmd_topic(name),
                                     lambda msg, name=name: self.take(name, msg), topics.STATE)

    def take(self, name: str, msg: TwistStamped) -> None:
        """Keep one command."""
        v = msg.twist.linear
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.received.append((name, stamp, (v.x, v.y, v.z), msg.header.frame_id))

    def of(self, name: str, since: int = 0) -> dict[int, np.ndarray]:
        """Return stamp ns → velocity (m/s) of ``name``'s commands (from message ``since``)."""
        out: dict[int, np.ndarray] = {}
        for member, stamp, v, _ in self.received[since:]:
            if member == name:
                assert stamp not in out or np.array_equal(out[stamp], v), 'two commands differ'
                out[stamp] = np.array(v)
        return out


def test_cmd_vel_is_in_metres_per_second_at_other_scales(tmp_path):
    """
    time_scale 4, length_scale 2.5: /<member>/cmd_vel = u · 2.5 / 4 m/s, stamped 4·(t_k − t0) s.

    u is ``simulate``'s control in plan units (every shipped config has both scales 10,
    where a unit bug in the command cannot show).
    """
    time_scale, length_scale = 4.0, 2.5
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=100, time_scale=time_scale,
                         length_scale=length_scale)
    expected, _ = offline(path)
    names = expected.names
    with team_flight(path) as flight:
        listener = flight.add(CommandListener(flight, names))
        flown = flight.fly(timeout=60)
        flight.spin_until(lambda: len(listener.received) >= 3 * 100, timeout=5.0)
    assert np.array_equal(flown.x, expected.x)
    assert {frame for *_, frame in listener.received} == {topics.WORLD_FRAME}
    stamps = [int(round(time_scale * (t - expected.t[0]) * 1e9)) for t in expected.t[:-1]]
    for i, name in enumerate(names):
        commands = listener.of(name)
        assert sorted(commands) == stamps, name
        metres_per_second = np.array([commands[s] for s in stamps])
        assert np.abs(metres_per_second[:, 2]).max() == 0.0
        u = expected.u[:, i, :]
        assert np.abs(u).max() > 0.1
        # bit for bit, as the flight equals simulate (a unit error is a factor, e.g. 2.56)
        assert np.array_equal(from_speed(metres_per_second[:, :2], length_scale, time_scale), u)


def second_roster(directory, steps: int):
    """
    Write a scenario with another roster and grid than paper_fig1: uav2 and uav4 only.

    uav4 flies uav3's data of paper_fig1; ``steps`` steps over the same horizon.
    """
    data = yaml.safe_load((CONFIG / 'paper_fig1.yaml').read_text())
    members = {m['name']: m for m in data['members']}
    data['name'] = 'paper_fig1_uav2_uav4'
    data['members'] = [members['uav2'], dict(members['uav3'], name='uav4')]
    data['kappa'] = [[0.0, 1.10], [1.10, 0.0]]
    data['horizon']['steps'] = steps
    path = directory / 'second.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.mark.parametrize('lean', [False, True], ids=['executor', 'lean_loop'])
def test_planner_restart_mid_flight_with_another_roster_and_grid(tmp_path, lean):
    """
    Restart the planner mid-flight with another roster (uav2, uav4) and grid (60 steps).

    ``lean_loop``: spun as the executables spin (the lean wait set of every node, the
    others' messages in the executor's turn).

    What must happen:
    - the controller of uav2 (in both rosters) takes the new plan whole (plan id, roster,
      grid; the old flight's start refused) and sends no command on the old flight;
      uav1 and uav3 (not in the new roster) keep the old plan;
    - the old simulator refuses the new plan (another roster) and flies on no step: it
      waits for uav2, and what it flew up to there is the old plan's offline flight;
    - a simulator of the new scenario and uav4's controller fly the new plan, exactly
      its offline closed loop (nothing of the old plan in it).
    """
    # the lean loop flies ~10x faster: a longer first flight, so that it is still flying
    # when the new plan comes
    steps = 1000 if lean else 100
    first = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=steps)
    second = second_roster(tmp_path, steps=60)
    expected_a, plan_a = offline(first)
    expected_b, plan_b = offline(second)
    assert plan_a.plan_id != plan_b.plan_id
    with team_flight(first, start=False, lean=lean) as flight:
        flight.start_planner()
        controllers = {name: flight.start_controller(name) for name in ('uav1', 'uav2', 'uav3')}
        listener = flight.add(CommandListener(flight, ('uav1', 'uav2', 'uav3', 'uav4')))
        old = flight.start_simulator()
        assert flight.spin_until(lambda: old.step >= 30, timeout=30)
        assert {c.core.plan.info.plan_id for c in controllers.values()} == {plan_a.plan_id}

        flight.start_planner(second)                      # mid-flight
        uav2 = controllers['uav2']
        assert flight.spin_until(lambda: uav2.core.plan.info.plan_id == plan_b.plan_id
                                 and uav2.core.ready, timeout=10)
        switched_at, commands_at_switch = len(listener.received), uav2.core.commands
        flight.spin_until(lambda: False, timeout=1.5)     # > the simulator's resend_period
        stalled_at = old.step
        flight.spin_until(lambda: False, timeout=1.0)
        assert 30 <= stalled_at == old.step < steps, 'the old simulator must not fly on'
        assert old.plan_id == plan_a.plan_id
        # uav2: the new plan whole, and nothing commanded on the old flight since
        assert uav2.core.book.roster == ('uav2', 'uav4') and uav2.core.units.steps == 60
        assert uav2.core.plan.gains.steps == 60
        assert np.array_equal(uav2.core.plan.gains.t, plan_b.gains.t)
        assert uav2.core.start_ns is None and uav2.core.dropped['other_plan_start'] >= 1
        # nothing sent since; commands on their way when the plan switched may still come,
        # none of them for a step the old simulator did not fly past
        assert uav2.core.commands == commands_at_switch
        stalled_stamp = old.start_ns + old.units.stamp_ns(stalled_at)
        assert all(stamp < stalled_stamp for stamp in listener.of('uav2', since=switched_at))
        for name in ('uav1', 'uav3'):
            assert controllers[name].core.plan.info.plan_id == plan_a.plan_id
        flown_a = old.trajectory()
        assert flown_a.x.shape[0] == stalled_at + 1
        assert np.array_equal(flown_a.x, expected_a.x[:stalled_at + 1])

        flight.remove(old)
        flight.scenario = second
        new = flight.start_simulator()
        flight.start_controller('uav4')
        flown_b = flight.fly(timeout=60)
        assert new.plan_id == plan_b.plan_id
        for name in ('uav1', 'uav3'):     # they refused the new flight's start
            assert controllers[name].core.dropped['other_plan_start'] >= 1
    assert flown_b.x.shape == expected_b.x.shape == (61, 2, 2)
    assert np.array_equal(flown_b.x, expected_b.x)
    assert np.array_equal(flown_b.u, expected_b.u)


def test_bad_poses_are_dropped_counted_and_never_used(tmp_path):
    """
    Inject NaN and wrong-frame poses on /uav2/pose and a team message with an extra member.

    They are dropped and counted by every controller; the flight is unchanged.
    """
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=100)
    with team_flight(path, pose_source='members') as flight:
        injector = flight.add(bad_pose_injector(flight))
        flown = flight.fly(timeout=60)
        counts = {name: dict(c.core.dropped) for name, c in flight.controllers.items()}
        assert injector.sent > 0
    expected, _ = offline(path)
    assert np.array_equal(flown.x, expected.x)
    for name, dropped in counts.items():
        assert dropped.get('not_finite', 0) >= 1, (name, dropped)
        assert dropped.get('wrong_frame', 0) >= 1, (name, dropped)


def test_bad_team_poses_are_dropped_counted_and_never_used(tmp_path):
    """
    Inject /team/poses with an extra member, with NaN and with ±inf (the PoseArray path).

    The NaN and inf messages have the plan's roster, the world frame and the stamp of the
    simulator's next step, so they come before that step's real poses: every controller
    drops and counts them (unknown_member, not_finite); the flight is unchanged.
    """
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=100)
    with team_flight(path, pose_source='team') as flight:
        injector = flight.add(bad_pose_injector(flight, team=True))
        flown = flight.fly(timeout=180)    # 100 lockstep steps; ~10 s idle, 60 s seen at load 12
        counts = [dict(c.core.dropped) for c in flight.controllers.values()]
        assert injector.sent > 0
    expected, _ = offline(path)
    assert np.array_equal(flown.x, expected.x)
    assert np.array_equal(flown.u, expected.u)
    assert all(c.get('unknown_member', 0) >= 1 for c in counts), counts
    # three non-finite messages (NaN, +inf, -inf) per injection
    assert all(c.get('not_finite', 0) >= 3 for c in counts), counts


def bad_pose_injector(flight, team: bool = False) -> Node:
    """Return a node that keeps publishing bad poses while the flight runs."""
    node = Node('bad_pose_injector', context=flight.context)
    node.sent = 0
    pose_pub = node.create_publisher(PoseStamped, topics.pose_topic('uav2'), topics.STATE)
    team_pub = node.create_publisher(PoseArray, topics.TEAM_POSES, topics.STATE)

    def team_message(stamp, members: int, bad: tuple[int, str, float] | None = None):
        msg = PoseArray()
        msg.header.frame_id = topics.WORLD_FRAME
        msg.header.stamp = stamp
        msg.poses = [PoseStamped().pose for _ in range(members)]
        if bad is not None:
            member, axis, value = bad
            setattr(msg.poses[member].position, axis, value)
        return msg

    def inject() -> None:
        sim = flight.simulator
        if sim is None or not sim.started or sim.finished:
            return
        stamp = time_msg(sim.units.stamp_ns(sim.step))
        if team:
            m = len(sim.scenario.names)
            team_pub.publish(team_message(stamp, m + 1))
            ahead = time_msg(sim.units.stamp_ns(min(sim.step + 1, sim.units.steps)))
            for bad in ((0, 'x', float('nan')), (m - 1, 'y', float('inf')),
                        (1, 'x', float('-inf'))):
                team_pub.publish(team_message(ahead, m, bad))
        else:
            nan = PoseStamped()
            nan.header.frame_id = topics.WORLD_FRAME
            nan.header.stamp = stamp
            nan.pose.position.x = float('nan')
            pose_pub.publish(nan)
            wrong = PoseStamped()
            wrong.header.frame_id = 'map'
            wrong.header.stamp = stamp
            pose_pub.publish(wrong)
        node.sent += 1

    node.create_timer(0.01, inject)
    return node


def test_harness_forgets_a_removed_node(tmp_path):
    """flight.remove() drops the node from planner/controllers/simulator, not only the executor."""
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=20)
    with team_flight(path, start=False) as flight:
        flight.start_planner()
        flight.start_controller('uav1')
        simulator = flight.start_simulator()
        flight.remove(flight.controllers['uav1'])
        flight.remove(simulator)
        flight.remove(flight.planner)
        assert flight.controllers == {} and flight.nodes == []
        assert flight.simulator is None and flight.planner is None
        with pytest.raises(RuntimeError, match='start_simulator'):
            flight.fly(timeout=1.0)


def test_simulator_start_timeout_counts_from_the_last_progress(tmp_path):
    """
    ``start_timeout``: the simulator gives up after that long without progress.

    A team that comes up slowly — each controller sooner than the timeout after the one
    before, all of them later than it — flies; a team of which nothing more comes gives
    up after the timeout, saying what is missing.
    """
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=50)
    with team_flight(path, start=False) as flight:
        flight.start_planner()
        simulator = flight.start_simulator(start_timeout=1.5)
        began = time.monotonic()
        for name in ('uav1', 'uav2', 'uav3'):
            flight.spin_until(lambda: False, timeout=1.0)
            assert not simulator.started and flight.context.ok()
            flight.start_controller(name)
        flown = flight.fly(timeout=60)
        assert simulator.started_wall - began > 3.0      # twice start_timeout
    assert flown.x.shape[0] == 51

    with team_flight(path, start=False) as flight:
        flight.start_planner()
        flight.start_controller('uav1')
        began = time.monotonic()            # before the simulator's own clock of the wait
        simulator = flight.start_simulator(start_timeout=1.0)
        flight.spin_until(lambda: not flight.context.ok(), timeout=30.0)
        waited = time.monotonic() - began
        assert simulator.exit_status == 1 and not simulator.started
        assert 1.0 < waited < 5.0, waited
        said = simulator.last_missing
    assert said == {'uav2', 'uav3'}, said


def test_simulator_waits_for_its_status_readers(tmp_path):
    """``wait_for_status_readers``: no step 0 before that node reads /team/flight_status."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.node import Node

    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=50)
    with team_flight(path, start=False) as flight:
        flight.start_planner()
        for name in ('uav1', 'uav2', 'uav3'):
            flight.start_controller(name)
        simulator = flight.start_simulator(wait_for_status_readers=['late_reader'])
        flight.spin_until(lambda: False, timeout=2.0)
        assert not simulator.started and simulator.step == 0
        assert simulator._missing() == [f'late_reader on {topics.FLIGHT_STATUS}']
        reader = flight.add(Node('late_reader', context=flight.context))
        reader.create_subscription(DiagnosticStatus, topics.FLIGHT_STATUS, lambda msg: None,
                                   topics.LATCHED)
        flown = flight.fly(timeout=60)
    assert flown.x.shape[0] == 51


def test_a_realtime_simulator_refuses_a_command_timeout_below_one_period(tmp_path):
    """
    A command_timeout below one control period is exit 2 with one line (realtime only).

    How the simulator holds a command for command_timeout (whole steps, then zero) is
    test/rig/test_simulator_core.py's, on a fake clock; this is the node's refusal.
    """
    from team_control.ros.node_main import NodeExit
    from team_control.scenario_loader import load_scenario

    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=60, safety={'filter': 'none'})
    sc = load_scenario(path)
    period = round(sc.flight.time_scale * sc.horizon.dt * 1e9) / 1e9     # whole ns, as stamped
    with team_flight(path, start=False) as flight:
        with pytest.raises(NodeExit, match=r'^parameter command_timeout must be at least one '
                                           r'control period') as error:
            flight.start_simulator(mode='realtime', command_timeout=0.5 * period)
        assert '\n' not in str(error.value) and error.value.status == 2
        held = flight.start_simulator(mode='realtime', command_timeout=3 * period).core.held
        assert held.hold_steps == 3
        assert flight.start_simulator(command_timeout=0.5 * period).core.held.hold_steps == 1


@pytest.mark.realtime
def test_realtime_controller_rows_allow_for_its_command_timeout(tmp_path, capfd):
    """
    ``command_timeout``: a realtime controller's rows hold every command that long.

    H = command_timeout (plan time), whether or not a tick was ever late; its own
    prediction ends each command there. Below one control period the rows allow one
    period (one warning line); 0 or less is exit 2 with one line; lockstep keeps one
    period. /diagnostics shows the value.
    """
    from team_control.ros.node_main import NodeExit
    from team_control.scenario_loader import load_scenario

    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=50)
    sc = load_scenario(path)
    period = sc.flight.time_scale * sc.horizon.dt
    with team_flight(path, start=False) as flight:
        flight.start_planner()
        three = flight.start_controller('uav1', lockstep=False, pose_source='members',
                                        command_timeout=3 * period)
        short = flight.start_controller('uav2', lockstep=False, pose_source='members',
                                        command_timeout=0.25 * period)
        lockstep = flight.start_controller('uav3', command_timeout=3 * period)
        assert flight.spin_until(lambda: all(c.core.ready for c in (three, short, lockstep)), 30)
        assert three.core.hold() == pytest.approx(3 * sc.horizon.dt, rel=1e-12)
        assert three.core.seat.vehicle_timeout == pytest.approx(3 * sc.horizon.dt, rel=1e-12)
        assert short.core.hold() == sc.horizon.dt
        assert short.core.seat.vehicle_timeout == pytest.approx(0.25 * sc.horizon.dt, rel=1e-12)
        assert lockstep.core.hold() == sc.horizon.dt
        for bad in (0.0, -1.0, float('inf')):
            with pytest.raises(NodeExit, match=r'^parameter command_timeout must be a finite '
                                               r'number of seconds > 0') as error:
                flight.start_controller('uav3', lockstep=False, command_timeout=bad)
            assert '\n' not in str(error.value)
    err = capfd.readouterr().err
    warned = [line for line in err.splitlines() if 'is below the control period' in line]
    assert len(warned) == 1 and '[uav2.uav_controller]' in warned[0], warned


@pytest.mark.parametrize('steps', [50, 1000])
def test_a_late_reader_gets_the_plan_and_only_a_small_message_is_sent_again(tmp_path, steps):
    """
    A reader of /team/tube that matches after the planner published still gets the plan.

    The planner publishes a plan message again when a reader matches only if it is at
    most REPUBLISH_MAX_BYTES before packing: a copy of a large one would restart its
    transfer to every reader (docs/interface.md). 50 steps: the tube is 101 rows of 7 floats
    (5.7 kB), sent again; 1000 steps: 2001 rows (112 kB), never sent again, and it still
    arrives (through the writer's heartbeat), packed.
    """
    from team_control.ros.planner_node import REPUBLISH_MAX_BYTES

    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=steps)
    with team_flight(path, start=False) as flight:
        planner = flight.start_planner()
        flight.spin_until(lambda: False, timeout=0.5)
        size = planner.plan_bytes[0]        # before packing (1000 steps: 112 kB, 11 kB packed)
        got: list[Float64MultiArray] = []
        reader = flight.add(Node('late_reader', context=flight.context))
        reader.create_subscription(Float64MultiArray, topics.TUBE, got.append, topics.LATCHED)
        assert flight.spin_until(lambda: got, timeout=10.0)
        flight.spin_until(lambda: False, timeout=2 * 0.25 + 0.2)
        assert got[-1].data.tobytes() == planner.plan_msgs[0].data.tobytes()
        assert got[-1].layout.dim[1].label.startswith('packed:') == (steps == 1000)
        small = size <= REPUBLISH_MAX_BYTES
        assert small == (steps == 50), size
        assert (planner.republished >= 1) == small, planner.republished


SLOW_START = """
import time
from team_control.ros.node_main import run


def slow():
    print('starting', flush=True)
    end = time.monotonic() + 60.0
    while time.monotonic() < end:         # a node computing while it starts (the planner)
        time.sleep(0.05)
    raise SystemExit(7)


run(slow, 'slow_start')
"""


@pytest.mark.parametrize('signum', ['SIGINT', 'SIGTERM'])
def test_a_node_still_starting_stops_at_its_first_signal(signum):
    """A node being made exits (status 0) at its first SIGINT or SIGTERM, not once it is up."""
    import os
    import signal
    import subprocess
    import sys

    process = subprocess.Popen([sys.executable, '-c', SLOW_START], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        assert process.stdout is not None and process.stdout.readline().strip() == 'starting'
        start = time.monotonic()
        os.kill(process.pid, getattr(signal, signum))
        status = process.wait(10.0)
        took = time.monotonic() - start
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    print(f'{signum}: exited {status} after {took:.2f} s')
    assert status == 0 and took < 5.0
