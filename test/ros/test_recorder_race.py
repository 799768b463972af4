"""
The recorder never loses the start of a flight: step 0 waits until it matched every publisher.

The race (seen as bags with 542 of 1000 /m1/cmd_vel): the simulator waited for the
recorder only on /clock and /team/poses, so a recorder that had not yet matched a
controller's /cmd_vel missed the first steps, silently. Here the recorder is a separate
process, and the last controller joins the simulator's process after it: the simulator
sees that controller's publisher at once, the recorder only after DDS discovery; a
lockstep flight of 4 ms steps then goes out as fast as it can.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys
import time

import pytest
from support.scenario_files import scenario_copy
from team_control.contract.bag_keys import CUSTOM_MISSING
from team_control.records.bag import read_flight
from team_control.testing import team_flight
import yaml

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
STEPS = 400


def recorder(scenario: Path, output: Path, *args: str) -> subprocess.Popen:
    """Start flight_recorder as its own process (stop_at_end: it exits after the flight)."""
    return subprocess.Popen([sys.executable, '-m', 'team_control.ros.recorder_node', '--ros-args',
                             '-p', f'scenario:={scenario}', '-p', f'output:={output}',
                             '-p', 'poses:=team', *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def cmd_steps(bag: Path, names) -> dict[str, int]:
    """Return the number of distinct /<member>/cmd_vel stamps in the bag, per member."""
    from rosbags.rosbag2 import Reader
    from team_control.contract.cdr import header_stamp_ns

    out = {name: set() for name in names}
    with Reader(bag) as reader:
        wanted = [c for c in reader.connections if c.topic.endswith('/cmd_vel')]
        for connection, _, raw in reader.messages(connections=wanted):
            out[connection.topic.split('/')[1]].add(header_stamp_ns(raw))
    return {name: len(stamps) for name, stamps in out.items()}


def test_a_late_recorder_gets_every_step_of_every_member(tmp_path):
    """Every /cmd_vel of steps 0 … N − 1 and every pose are in the bag; the check says so."""
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=STEPS, time_scale=1.6)
    bag = tmp_path / 'bag'
    with team_flight(path, start=False) as flight:
        planner = flight.start_planner()
        names = planner.plan.scenario.names
        for name in names[:-1]:
            flight.start_controller(name)
        sim = flight.start_simulator(wait_for_subscribers=['flight_recorder'])
        process = recorder(path, bag)
        try:
            # the recorder is up, subscribed to everything; the last controller comes now:
            # the simulator (same process) sees its publisher at once, the recorder only
            # after discovery
            flight.spin_until(lambda: 'flight_recorder' in sim.get_node_names(), timeout=30)
            flight.spin_until(lambda: False, timeout=1.0)
            assert not sim.started, 'the simulator must wait for the last controller'
            flight.start_controller(names[-1])
            assert flight.spin_until(lambda: sim.finished, timeout=90)
            deadline = time.monotonic() + 30
            while process.poll() is None and time.monotonic() < deadline:
                flight.executor.spin_once(timeout_sec=0.05)   # the final statuses
            out, _ = process.communicate(timeout=10)
        finally:
            if process.poll() is None:
                process.kill()
    print(out)
    assert process.returncode == 0, out
    assert 'every publisher of the flight is matched' in out
    assert cmd_steps(bag, names) == {name: STEPS for name in names}
    record = read_flight(bag)
    assert record.complete and record.missing == {}
    custom = yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']
    assert json.loads(custom[CUSTOM_MISSING]) == {}


def test_no_step_goes_out_before_the_recorder_matched_every_publisher(tmp_path):
    """
    The race made permanent: the recorder cannot match /uav3/cmd_vel (remapped away).

    Every controller is there and the recorder subscribes to /clock and /team/poses (all
    the old check looked at), but it says ``matched: False`` (unmatched /uav3/cmd_vel):
    the simulator must not send step 0. Without the check the flight would run and the
    bag would miss every /uav3/cmd_vel.
    """
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=40)
    with team_flight(path) as flight:
        sim = flight.simulator
        flight.remove(sim)
        sim = flight.start_simulator(wait_for_subscribers=['flight_recorder'])
        process = recorder(path, tmp_path / 'bag', '-r', '/uav3/cmd_vel:=/nowhere')
        try:
            assert flight.spin_until(lambda: 'flight_recorder' in sim.get_node_names(), 30)
            assert flight.spin_until(
                lambda: not [m for m in sim._missing() if 'match every publisher' not in m],
                timeout=30), sim._missing()
            flight.spin_until(lambda: False, timeout=3.0)
            assert not sim.started
            assert sim._missing() == ['flight_recorder to match every publisher']
        finally:
            process.send_signal(2)
            out, _ = process.communicate(timeout=20)
            print(out)
    print(out)
    assert 'every publisher of the flight is matched' not in out


def test_the_check_at_close_names_what_is_missing(ros_domain, tmp_path):
    """
    Steps that never reach the bag are logged, kept in its custom data, shown by report.

    A player (test/ros/test_recorder.py) publishes a 20-step flight but sends /uav3/cmd_vel of
    steps 5 … 9 elsewhere.
    """
    from geometry_msgs.msg import TwistStamped
    from support.recorder_player import Player, Recorder, STEPS as PLAYER_STEPS
    from support.scenario_files import offline
    from team_control.records.bag import flight_metrics
    from team_control.records.run_dir import format_metrics

    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=PLAYER_STEPS)
    trajectory, plan = offline(path)
    player = Player(plan, trajectory, ros_domain)
    bag = tmp_path / 'bag'
    try:
        player.publish_plan()
        process = Recorder(path, bag)
        try:
            player.wait_for_recorder()
            player.publish_planner_status()
            player.publish_steps(range(5))
            recorded = player.cmds[2]
            player.cmds[2] = player.node.create_publisher(TwistStamped, '/elsewhere', 10)
            player.publish_steps(range(5, 10))
            player.cmds[2] = recorded
            player.publish_steps(range(10, PLAYER_STEPS + 1))
            player.wait_acked()
            status, out = process.wait()
        finally:
            process.kill()
    finally:
        player.close()
    assert status == 0, out
    assert '/uav3/cmd_vel: 5 steps missing from the bag (steps 5-9)' in out
    custom = yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']
    assert json.loads(custom[CUSTOM_MISSING]) == {'/uav3/cmd_vel': [[5, 9]]}
    record = read_flight(bag)
    assert record.missing == {'/uav3/cmd_vel': [[5, 9]]}
    metrics = flight_metrics(record)
    assert metrics['missing_steps'] == {'/uav3/cmd_vel': 5}
    assert any('MISSING from the bag' in line and '/uav3/cmd_vel 5 steps' in line
               for line in format_metrics(metrics))
