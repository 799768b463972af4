"""
A recorder process and a player of a flight's messages, for the recorder's tests.

The player publishes a synthetic flight (plan, poses, commands, status) step by step; the
recorder is the installed ``flight_recorder`` as a process of its own.
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

STEPS = 20


RECORDER = [sys.executable, '-m', 'team_control.ros.recorder_node', '--ros-args']


class Recorder:
    """flight_recorder as a subprocess."""

    def __init__(self, scenario: Path, output: Path, **params) -> None:
        """Start it with ``-p scenario:=… -p output:=…`` and ``params``."""
        args = ([f'scenario:={scenario}'] if scenario else []) + [f'output:={output}'] + [
            f'{key}:={str(value).lower() if isinstance(value, bool) else value}'
            for key, value in params.items()]
        command = RECORDER + [item for arg in args for item in ('-p', arg)]
        self.output = output
        self.process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)

    def wait(self, timeout: float = 20.0) -> tuple[int, str]:
        """Wait for the exit; return (status, output)."""
        try:
            out, _ = self.process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            out, _ = self.process.communicate()
            pytest.fail(f'flight_recorder did not exit within {timeout} s:\n{out}')
        return self.process.returncode, out

    def kill(self) -> None:
        """Kill it if it still runs."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()


class Player:
    """In-process publisher of a flight: own Context, node and executor."""

    def __init__(self, plan, trajectory, domain: int, finals: bool = True) -> None:
        """Create the node and every publisher of docs/interface.md §4."""
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64MultiArray
        from team_control.ros import topics
        from visualization_msgs.msg import MarkerArray

        def deep(profile: QoSProfile) -> QoSProfile:
            # same policies as the registry, a history long enough for a whole test flight
            return QoSProfile(depth=100, history=profile.history,
                              reliability=profile.reliability, durability=profile.durability)

        from team_control.numerics.closed_loop import simulate_plan

        self.plan, self.trajectory = plan, trajectory
        self.log = simulate_plan(plan).filter_log     # what each member's filter did
        self.finals = finals
        self.names = plan.scenario.names
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node('flight_player', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        pub = self.node.create_publisher
        self.tube = pub(Float64MultiArray, topics.TUBE, topics.LATCHED)
        self.gains = [pub(Float64MultiArray, topics.gains_topic(n), topics.LATCHED)
                      for n in self.names]
        self.poses = [pub(PoseStamped, topics.pose_topic(n), deep(topics.STATE))
                      for n in self.names]
        self.cmds = [pub(TwistStamped, topics.cmd_topic(n), deep(topics.STATE))
                     for n in self.names]
        self.nominal = [pub(TwistStamped, topics.nominal_topic(n), deep(topics.STATE))
                        for n in self.names]
        self.team = pub(PoseArray, topics.TEAM_POSES, deep(topics.STATE))
        self.clock = pub(Clock, topics.CLOCK, deep(topics.CLOCK_QOS))
        self.markers = pub(MarkerArray, topics.MARKERS, topics.MARKERS_QOS)
        self.diagnostics = pub(DiagnosticArray, topics.DIAGNOSTICS, deep(topics.DIAGNOSTICS_QOS))
        self.state = self.poses + self.cmds + self.nominal + [self.team, self.clock,
                                                              self.diagnostics]

    @property
    def publishers(self) -> list:
        """Every publisher."""
        return [self.tube, *self.gains, self.markers, *self.state]

    def wait_for_recorder(self, timeout: float = 20.0) -> None:
        """Wait until every publisher is matched with the recorder's subscription."""
        deadline = time.monotonic() + timeout
        while any(p.get_subscription_count() == 0 for p in self.publishers):
            assert time.monotonic() < deadline, 'the recorder never subscribed'
            self.executor.spin_once(timeout_sec=0.05)
        self.executor.spin_once(timeout_sec=0.2)  # let the reader side match too

    def publish_plan(self) -> None:
        """Publish the tube, the gains and one MarkerArray (all latched)."""
        from team_control.ros.plan_codec import encode_gains, encode_tube
        from visualization_msgs.msg import Marker, MarkerArray

        self.tube.publish(encode_tube(self.plan))
        for index, pub in enumerate(self.gains):
            pub.publish(encode_gains(self.plan, index))
        marker = Marker(ns='tube', id=0, type=Marker.SPHERE, action=Marker.ADD)
        marker.header.frame_id = 'world'
        marker.scale.x = marker.scale.y = marker.scale.z = 1.0
        self.markers.publish(MarkerArray(markers=[marker]))

    def publish_planner_status(self) -> None:
        """Publish the planner's /diagnostics: plan id and predicted cost."""
        self.diagnostics.publish(self.diagnostic('ellipsoid_planner: plan', {
            'plan_id': self.plan.plan_id, 'predicted_cost': repr(self.plan.predicted_cost)}))

    def diagnostic(self, name: str, values: dict[str, str], hardware_id: str = 'team'):
        """Return a one-status DiagnosticArray."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        status = DiagnosticStatus(name=name, hardware_id=hardware_id, message='ok',
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        return DiagnosticArray(status=[status])

    def controller_status(self, i: int) -> dict[str, str]:
        """Return member ``i``'s final controller status: the filter's totals of the flight."""
        log = self.log
        return {'member': self.names[i], 'plan_id': self.plan.plan_id, 'final': 'True',
                'filter.active_steps': str(int(log.active[:, i].sum())),
                'filter.max_deviation': repr(float(log.deviation[:, i].max())),
                'filter.relaxed_steps': str(int(log.relaxed[:, i].sum())),
                'filter.qp_failures': str(int(log.failed[:, i].sum())),
                'filter.solve_us.median': '12.5', 'filter.solve_us.p99': '40.0',
                'filter.solve_us.max': '55.0'}

    def publish_steps(self, steps: range) -> None:
        """Publish /clock, poses, /team/poses and commands of ``steps`` (CDR, as the nodes do)."""
        from team_control.contract import cdr
        from team_control.contract.units import Units

        from team_control.numerics.lq.gains import feedback

        units = Units.of_scenario(self.plan.scenario)
        x, u = self.trajectory.x, self.trajectory.u
        gains = self.plan.gains
        for k in steps:
            stamp_ns = units.stamp_ns(k)
            self.clock.publish(cdr.encode(cdr.clock(stamp_ns)))
            for i, pub in enumerate(self.poses):
                pub.publish(cdr.encode(units.pose(x[k, i], stamp_ns)))
            metres = np.array([units.metres(xi) for xi in x[k]])
            self.team.publish(cdr.encode(cdr.pose_array(stamp_ns, 'world', metres)))
            if k < len(u):
                lq = feedback(gains.K[k], gains.k[k], x[k].ravel()).reshape(u[k].shape)
                for i, pub in enumerate(self.cmds):
                    pub.publish(cdr.encode(units.command(u[k, i], cdr.stamp(stamp_ns))))
                    if self.log.active[k, i]:
                        self.nominal[i].publish(cdr.encode(units.command(
                            lq[i], cdr.stamp(stamp_ns))))
            if k == STEPS - 1 and self.finals:
                for i, name in enumerate(self.names):
                    self.diagnostics.publish(self.diagnostic(
                        f'/{name}/uav_controller: controller', self.controller_status(i), name))
            if k == STEPS:
                self.diagnostics.publish(self.diagnostic('kinematic_simulator: simulator', {
                    'mode': 'lockstep', 'step': str(k), 'missed_deadlines': '0'}))

    def wait_acked(self, timeout: float = 10.0) -> None:
        """Block until the recorder's readers acknowledged everything published."""
        from rclpy.duration import Duration

        for pub in self.publishers:
            assert pub.wait_for_all_acked(Duration(seconds=timeout)), f'{pub.topic} not acked'

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.executor.shutdown(timeout_sec=0.0)
        self.node.destroy_node()
        self.context.try_shutdown()
