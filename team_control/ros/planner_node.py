"""
Executable ``ellipsoid_planner``: plans the tube and the team gains, publishes them latched.

    ros2 run team_control ellipsoid_planner --ros-args -p scenario:=config/paper_fig1.yaml

Publishes /team/tube and /<member>/gains once (reliable, transient local, depth 1: a
controller started later still gets them), the planned tube on /team/markers, and its
status on /diagnostics. A bad scenario file exits with status 2, an ill-posed one
(Riccati escape) with status 3 — one log line each, no gains published.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from team_control.errors import BadInput
from team_control.numerics.plan import make_plan, Plan
from team_control.numerics.wellposed import IllPosedError
from team_control.ros import topics
from team_control.ros.conversions import Units
from team_control.ros.diagnostics import diagnostic_array, OK, WARN
from team_control.ros.markers import plan_markers
from team_control.ros.node_main import NodeExit, run
from team_control.ros.plan_codec import encode_gains, encode_tube
from team_control.scenario_loader import load_scenario, ScenarioError
from visualization_msgs.msg import MarkerArray


class EllipsoidPlanner(Node):
    """Plans once from the ``scenario`` parameter and publishes the plan, latched."""

    def __init__(self, **kwargs) -> None:
        """Declare parameters, plan, publish."""
        super().__init__('ellipsoid_planner', **kwargs)
        self.declare_parameter('scenario', '', ParameterDescriptor(
            description='scenario YAML file (interfaces.md §2)', read_only=True))
        self.declare_parameter('method', '', ParameterDescriptor(
            description="'exact' or 'euler'; empty: the scenario's method", read_only=True))
        self.declare_parameter('diagnostics_period', 1.0, ParameterDescriptor(
            description='seconds between /diagnostics messages'))
        path = self.get_parameter('scenario').value
        if not path:
            raise NodeExit(2, 'parameter scenario is empty: give -p scenario:=FILE.yaml')
        try:
            scenario = load_scenario(path)
        except ScenarioError as error:
            raise NodeExit(2, f'{path}: {error}') from None
        method = self.get_parameter('method').value or None
        start = time.perf_counter()
        try:
            self.plan: Plan = make_plan(scenario, method=method)
        except IllPosedError as error:
            raise NodeExit(3, f'{path}: {error}') from None
        except BadInput as error:
            raise NodeExit(2, f'{path}: {error}') from None
        elapsed = time.perf_counter() - start

        self.tube_pub = self.create_publisher(Float64MultiArray, topics.TUBE, topics.LATCHED)
        self.gains_pubs = [self.create_publisher(Float64MultiArray, topics.gains_topic(name),
                                                 topics.LATCHED) for name in scenario.names]
        self.markers_pub = self.create_publisher(MarkerArray, topics.MARKERS, topics.MARKERS_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.DIAGNOSTICS_QOS)
        self.tube_pub.publish(encode_tube(self.plan))
        for index, pub in enumerate(self.gains_pubs):
            pub.publish(encode_gains(self.plan, index))
        units = Units.of_scenario(scenario)
        q, Q = self.plan.tube.evaluate(self.plan.gains.t)
        self.markers_pub.publish(plan_markers(units, self.plan.gains.t, q, Q, scenario.targets,
                                              self.get_clock().now().to_msg()))
        self.get_logger().info(
            f'plan {self.plan.plan_id} of {scenario.name}: {scenario.m} members, '
            f'{scenario.horizon.steps} steps, method {self.plan.method}, '
            f'V(t0, X0) = {self.plan.predicted_cost:.9g}, computed in {elapsed:.2f} s; '
            f'published on {topics.TUBE} and /<member>/gains')
        self.create_timer(self.get_parameter('diagnostics_period').value, self.publish_diagnostics)
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        """Publish the plan's status: id, predicted cost, tube checks."""
        report = self.plan.tube_report
        values = {'plan_id': self.plan.plan_id, 'scenario': self.plan.scenario.name,
                  'method': self.plan.method, 'predicted_cost': self.plan.predicted_cost,
                  'tube_checks_ok': report.ok}
        for check in report.checks:
            if check.given:
                values[f'tube.{check.name}.margin'] = check.margin
        level = OK if report.ok else WARN
        message = 'plan published' if report.ok else 'plan published; a tube check fails'
        self.diag_pub.publish(diagnostic_array(f'{self.get_name()}: plan', 'team', level, message,
                                               values, self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    """Run the planner until shut down (Ctrl-C)."""
    run(EllipsoidPlanner, 'ellipsoid_planner', args)


if __name__ == '__main__':
    main()
