"""
Executable ``ellipsoid_planner``: plans the tube and the team gains, publishes them latched.

    ros2 run team_control ellipsoid_planner --ros-args -p scenario:=config/paper_fig1.yaml

Publishes /team/tube and /<member>/gains (reliable, transient local, depth 1: a
controller started later still gets them; each is published again when a new reader
matches, so that reader need not wait for the writer's next heartbeat), the planned tube
on /team/markers, and its status on /diagnostics. The plan messages go out packed
(:func:`team_control.ros.plan_codec.pack`: lossless, a fifth of the bytes of a 3-D plan),
and their writers exist before the plan is computed, so that the controllers' discovery
of them (reliable endpoint discovery: seconds over a thin link) overlaps the computing.

**Start and stop** (real flights; a simulator publishes its own start). The services
exist once the plan is published:

* ``/team/start`` (std_srvs/Trigger) fixes the flight's start S = now + ``start_lead``
  on this node's clock and publishes it latched on /team/flight_start (std_msgs/Header:
  stamp S, frame_id the plan id); every controller maps pose stamps to steps from S.
  A second start is refused (``success: false``, the start already fixed is in the
  message), as is a start after a stop.
* ``/team/stop`` (std_srvs/Trigger) publishes /team/stopped latched (stamp: now, frame_id:
  the plan id): every controller commands zero velocity at once and for good, also one
  that starts later. A stop before the start is a stop too (the flight never starts); a
  second stop answers ``success: true`` ("already stopped").

A bad scenario file exits with status 2, an ill-posed one
(Riccati escape) with status 3 — one log line each, no gains published.
"""

from __future__ import annotations

from collections.abc import Callable
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.timer import Timer
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger
from team_control.contract.node_parameters import PLANNER
from team_control.contract.units import Units
from team_control.errors import InputError
from team_control.errors import NoSolution
from team_control.errors import ScenarioError
from team_control.numerics.plan import make_plan, Plan
from team_control.ros import topics
from team_control.ros.diagnostics import diagnostic_array, OK, WARN
from team_control.ros.markers import plan_markers
from team_control.ros.node_main import NodeExit, run
from team_control.ros.parameters import declare
from team_control.ros.plan_codec import encode_gains, encode_tube, pack
from team_control.ros.stamps import time_msg
from team_control.ros.typed_node import TypedNode
from team_control.scenario_loader import load_scenario
from visualization_msgs.msg import MarkerArray


REPUBLISH_AFTER = 0.25
"""Seconds after a new reader matched before its plan message goes out a second time."""

REPUBLISH_MAX_BYTES = 65536
"""Largest plan message [bytes of data, before packing: the rule does not change with the
compression] published again when a reader matches. A new copy
of a latched message (depth 1) replaces the copy in flight to every reader of its topic,
so the transfer of a large one starts over each time a reader matches: over 2 Mbit/s links
(m = 16, 3-D, 1 000 steps: a 0.2 MB tube and 0.4 MB gains per member) one UAV host
received the plan three times over, in part, before the copy that stayed. A larger message
reaches a late reader through its writer's heartbeat instead (every 100 ms in the
package's Fast DDS profile, config/fastdds.xml)."""


class EllipsoidPlanner(TypedNode):
    """Plans once from the ``scenario`` parameter and publishes the plan, latched."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, plan, publish."""
        super().__init__('ellipsoid_planner', **kwargs)
        params = declare(self, PLANNER)
        self.start_lead = float(params['start_lead'])
        path = str(params['scenario'])
        try:
            scenario = load_scenario(path)
        except ScenarioError as error:
            raise NodeExit(2, f'{path}: {error}') from None
        method = str(params['method']) or None
        self.republished = 0
        self.again: set[int] = set()
        self.again_timer: Timer | None = None
        # the plan's writers before the plan: the controllers discover them (reliable
        # endpoint discovery, over a thin link seconds) while it is computed
        self.tube_pub, *self.gains_pubs = [
            self.create_publisher(Float64MultiArray, topic, topics.LATCHED,
                                  event_callbacks=PublisherEventCallbacks(
                                      matched=self._matched_callback(k)))
            for k, topic in enumerate([topics.TUBE, *map(topics.gains_topic, scenario.names)])]
        start = time.perf_counter()
        try:
            self.plan: Plan = make_plan(scenario, method=method)
        except NoSolution as error:     # an ill-posed LQ, no constrained tube: as the CLI's 3
            raise NodeExit(3, f'{path}: {error}') from None
        except InputError as error:     # a scenario the numerics refuse: as the CLI's 2
            raise NodeExit(2, f'{path}: {error}') from None
        elapsed = time.perf_counter() - start

        encoded = [encode_tube(self.plan)] + [encode_gains(self.plan, index)
                                              for index in range(scenario.m)]
        self.plan_bytes = [8 * len(msg.data) for msg in encoded]
        """Each plan message's data before packing [bytes] (what REPUBLISH_MAX_BYTES bounds)."""
        self.plan_msgs = [pack(msg) for msg in encoded]
        self.markers_pub = self.create_publisher(MarkerArray, topics.MARKERS, topics.MARKERS_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.DIAGNOSTICS_QOS)
        for pub, msg in zip((self.tube_pub, *self.gains_pubs), self.plan_msgs):
            pub.publish(msg)
        units = Units.of_scenario(scenario)
        q, Q = self.plan.tube.evaluate(self.plan.gains.t)
        self.markers_pub.publish(plan_markers(units, self.plan.gains.t, q, Q, scenario.targets,
                                              self.get_clock().now().to_msg()))
        self.get_logger().info(
            f'plan {self.plan.plan_id} of {scenario.name}: {scenario.m} members, '
            f'{scenario.horizon.steps} steps, method {self.plan.method}, '
            f'V(t0, X0) = {self.plan.predicted_cost:.9g}, computed in {elapsed:.2f} s; '
            f'published on {topics.TUBE} and /<member>/gains')
        self.start_ns: int | None = None
        self.stopped_ns: int | None = None
        self.start_pub = self.create_publisher(Header, topics.FLIGHT_START, topics.LATCHED)
        self.stop_pub = self.create_publisher(Header, topics.STOPPED, topics.LATCHED)
        self.create_service(Trigger, topics.START_SERVICE, self.on_start)
        self.create_service(Trigger, topics.STOP_SERVICE, self.on_stop)
        self.create_timer(self.get_parameter('diagnostics_period').value, self.publish_diagnostics)
        self.publish_diagnostics()

    def on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """/team/start: fix the start at now + start_lead, once (see the module docstring)."""
        plan_id = self.plan.plan_id
        if self.stopped_ns is not None:
            response.success = False
            response.message = (f'refused: the team was stopped (/team/stop) at '
                                f'{self.stopped_ns / 1e9:.3f} s; a stopped team does not start '
                                'again (restart the planner)')
        elif self.start_ns is not None:
            response.success = False
            response.message = (f'refused: plan {plan_id} already starts at '
                                f'{self.start_ns / 1e9:.3f} s (ROS time); one start per plan')
        else:
            self.start_ns = self.get_clock().now().nanoseconds + int(round(self.start_lead * 1e9))
            self.start_pub.publish(Header(stamp=time_msg(self.start_ns), frame_id=plan_id))
            response.success = True
            response.message = (f'plan {plan_id} starts at {self.start_ns / 1e9:.3f} s (ROS '
                                f'time), in {self.start_lead:g} s')
        # one call site per severity (rclpy refuses two severities from one line)
        if response.success:
            self.get_logger().info(f'{topics.START_SERVICE}: {response.message}')
        else:
            self.get_logger().warning(f'{topics.START_SERVICE}: {response.message}')
        return response

    def on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """/team/stop: publish /team/stopped, latched: zero velocity for good."""
        response.success = True
        if self.stopped_ns is not None:
            response.message = f'already stopped at {self.stopped_ns / 1e9:.3f} s'
            return response
        self.stopped_ns = self.get_clock().now().nanoseconds
        self.stop_pub.publish(Header(stamp=time_msg(self.stopped_ns), frame_id=self.plan.plan_id))
        response.message = (f'team stopped at {self.stopped_ns / 1e9:.3f} s: every controller '
                            'commands zero velocity, for good')
        self.get_logger().warning(f'{topics.STOP_SERVICE}: {response.message}')
        return response

    def _matched_callback(self, k: int) -> Callable[[QoSPublisherMatchedInfo], None]:
        """Return the matched-event callback of plan message ``k``'s publisher."""
        return lambda info: self.on_matched(k, info)

    def on_matched(self, k: int, info: QoSPublisherMatchedInfo) -> None:
        """
        Publish plan message ``k`` (0: the tube, 1 + i: member i's gains) again to a new reader.

        A latched message reaches a reader that matches later through the writer's
        heartbeat (every 3 s with Fast DDS' defaults), and a late reader of a large gains
        message waited for it at start-up; published again when the writer sees the
        reader, it goes out at once — and once more REPUBLISH_AFTER later, for a reader
        that had not yet seen the writer when the first copy came (discovery is not
        symmetric). Readers that have it already take the same plan id and ignore it.
        Only a message of at most REPUBLISH_MAX_BYTES is sent again.
        """
        small = self.plan_bytes[k] <= REPUBLISH_MAX_BYTES
        if info.current_count_change > 0 and small:
            self.republish(k)
            self.again.add(k)
            if self.again_timer is None:
                self.again_timer = self.create_timer(REPUBLISH_AFTER, self.republish_again)

    def republish(self, k: int) -> None:
        """Publish plan message ``k`` again (counted in /diagnostics ``republished``)."""
        self.republished += 1
        (self.tube_pub, *self.gains_pubs)[k].publish(self.plan_msgs[k])

    def republish_again(self) -> None:
        """Send the second copy to the readers matched since the last tick (on_matched)."""
        again, self.again = sorted(self.again), set()
        for k in again:
            self.republish(k)
        if not again and self.again_timer is not None:
            self.destroy_timer(self.again_timer)
            self.again_timer = None

    def publish_diagnostics(self) -> None:
        """Publish the plan's status: id, predicted cost, tube checks."""
        report = self.plan.tube_report
        values = {'plan_id': self.plan.plan_id, 'scenario': self.plan.scenario.name,
                  'method': self.plan.method, 'predicted_cost': self.plan.predicted_cost,
                  'tube_checks_ok': report.ok,
                  'flight_start_ns': self.start_ns if self.start_ns is not None else '',
                  'stopped': self.stopped_ns is not None,
                  'republished': self.republished}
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
