"""The ROS nodes in one process, through team_control.testing (launch-free)."""

from __future__ import annotations

from geometry_msgs.msg import PoseArray, PoseStamped
import numpy as np
import pytest
from rclpy.node import Node
from scenario_files import offline, scenario_copy
from team_control.ros import topics
from team_control.ros.stamps import time_msg
from team_control.testing import team_flight

pytestmark = pytest.mark.ros


def test_lockstep_in_process_equals_simulate(tmp_path):
    """The harness flies paper_fig1 (200 steps, its safety filter on) exactly as ``simulate``."""
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=200)
    with team_flight(path) as flight:
        flown = flight.fly(timeout=60)
    expected, _ = offline(path)
    assert flown.x.shape == expected.x.shape
    assert np.abs(flown.x - expected.x).max() <= 1e-9
    assert np.abs(flown.u - expected.u).max() <= 1e-9


def test_controllers_on_member_pose_topics_in_3d(tmp_path):
    """
    pose_source 'members' (m² deliveries, as with real UAVs) flies the 3-D scenario too.

    The LQ alone (``safety: none``): this is the pose transport; the 3-D flight with the
    filter, and why it is not equal to 1e-9, is in test_safety_flight.py.
    """
    path = scenario_copy(tmp_path, 'swarm3d.yaml', steps=60, safety={'filter': 'none'})
    with team_flight(path, pose_source='members') as flight:
        flown = flight.fly(timeout=90)
    expected, _ = offline(path)
    assert np.abs(flown.x - expected.x).max() <= 1e-9


def test_controller_before_planner_waits_and_late_controller_joins(tmp_path, capfd):
    """
    Start a controller before the planner and another one late.

    The early controller waits (saying so once); the simulator waits for the controller
    that joins late; the flight is still exactly the offline one.
    """
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=100)
    with team_flight(path, start=False) as flight:
        early = flight.start_controller('uav1')
        flight.spin_until(lambda: False, timeout=0.5)
        assert early.plan is None
        flight.start_planner()
        assert flight.spin_until(lambda: early.plan is not None, timeout=10)
        flight.start_controller('uav2')
        sim = flight.start_simulator()
        flight.spin_until(lambda: False, timeout=1.0)
        assert not sim.started, 'the simulator must wait for the third controller'
        late = flight.start_controller('uav3')
        flown = flight.fly(timeout=60)
        assert late.plan is not None and late.commands == 100
    expected, _ = offline(path)
    assert np.abs(flown.x - expected.x).max() <= 1e-9
    err = capfd.readouterr().err
    assert err.count('controller of uav1: waiting for the plan') == 1


def test_planner_restart_with_a_new_plan_is_taken_whole(tmp_path):
    """
    Restart the planner with another scenario.

    Every controller switches to the new plan id, and the flight equals the new
    scenario's offline closed loop (nothing of the old).
    """
    first = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=100)
    second_dir = tmp_path / 'second'
    second_dir.mkdir()
    second = scenario_copy(second_dir, 'paper_fig3.yaml', steps=100)
    _, plan_a = offline(first)
    expected, plan_b = offline(second)
    assert plan_a.plan_id != plan_b.plan_id
    with team_flight(first, start=False) as flight:
        flight.start_planner()
        controllers = [flight.start_controller(name) for name in ('uav1', 'uav2', 'uav3')]
        assert flight.spin_until(lambda: all(c.plan is not None for c in controllers), 10)
        assert {c.plan.info.plan_id for c in controllers} == {plan_a.plan_id}
        flight.start_planner(second)
        assert flight.spin_until(lambda: all(c.plan.info.plan_id == plan_b.plan_id
                                             for c in controllers), 10)
        flight.scenario = second
        flight.start_simulator()
        flown = flight.fly(timeout=60)
    assert np.abs(flown.x - expected.x).max() <= 1e-9


def test_bad_poses_are_dropped_counted_and_never_used(tmp_path):
    """
    Inject NaN and wrong-frame poses on /uav2/pose and a team message with an extra member.

    They are dropped and counted by every controller; the flight is unchanged.
    """
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=100)
    with team_flight(path, pose_source='members') as flight:
        injector = flight.add(bad_pose_injector(flight))
        flown = flight.fly(timeout=60)
        counts = {name: dict(c.dropped) for name, c in flight.controllers.items()}
        assert injector.sent > 0
    expected, _ = offline(path)
    assert np.abs(flown.x - expected.x).max() <= 1e-9
    for name, dropped in counts.items():
        assert dropped.get('not_finite', 0) >= 1, (name, dropped)
        assert dropped.get('wrong_frame', 0) >= 1, (name, dropped)


def test_team_poses_with_an_unknown_member_are_dropped(tmp_path):
    """A /team/poses message whose members do not match the plan is dropped, counted."""
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=50)
    with team_flight(path, pose_source='team') as flight:
        injector = flight.add(bad_pose_injector(flight, team=True))
        flown = flight.fly(timeout=60)
        counts = [dict(c.dropped) for c in flight.controllers.values()]
        assert injector.sent > 0
    expected, _ = offline(path)
    assert np.abs(flown.x - expected.x).max() <= 1e-9
    assert all(c.get('unknown_member', 0) >= 1 for c in counts), counts


def bad_pose_injector(flight, team: bool = False) -> Node:
    """Return a node that keeps publishing bad poses while the flight runs."""
    node = Node('bad_pose_injector', context=flight.context)
    node.sent = 0
    pose_pub = node.create_publisher(PoseStamped, topics.pose_topic('uav2'), topics.STATE)
    team_pub = node.create_publisher(PoseArray, topics.TEAM_POSES, topics.STATE)

    def inject() -> None:
        sim = flight.simulator
        if sim is None or not sim.started or sim.finished:
            return
        stamp = time_msg(sim.units.stamp_ns(sim.step))
        if team:
            msg = PoseArray()
            msg.header.frame_id = topics.WORLD_FRAME
            msg.header.stamp = stamp
            msg.poses = [PoseStamped().pose for _ in range(len(sim.scenario.names) + 1)]
            team_pub.publish(msg)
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
