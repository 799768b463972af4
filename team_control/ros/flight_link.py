"""
What ``team-control fly --external`` needs of the ROS graph, from its own process.

A small node in a private context (the same domain and networking rule as the flight's
processes): it watches every member's /<member>/pose (best effort, as drivers publish,
with the flight's remaps), follows /team/flight_start, and calls /team/start and
/team/stop of the planner. ``fly`` polls it between its looks at the processes; it is
spun by one executor in a background thread.
"""

from __future__ import annotations

import threading

from geometry_msgs.msg import PoseStamped
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from team_control.ros import topics
from team_control.ros.conversions import nanoseconds


class FlightLink:
    """The node of ``fly --external`` (see the module docstring)."""

    def __init__(self, members: tuple[str, ...], domain_id: int, remaps: list[str],
                 pose_qos: str = 'sensor_data') -> None:
        """Start the node in a context of ``domain_id`` with ``remaps`` ('from:=to')."""
        args = ['--ros-args', *[part for rule in remaps for part in ('-r', rule)]]
        self.context = Context()
        rclpy.init(args=args, context=self.context, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = Node('fly_external', context=self.context)
        self.members = members
        self.seen: set[str] = set()
        self.start: tuple[str, int] | None = None
        self.lock = threading.Lock()
        qos = topics.pose_qos(pose_qos)
        self.pose_subs = [self.node.create_subscription(
            PoseStamped, topics.pose_topic(name), lambda msg, name=name: self._pose(name), qos)
            for name in members]
        self.start_sub = self.node.create_subscription(Header, topics.FLIGHT_START, self._start,
                                                       topics.LATCHED)
        self.start_client = self.node.create_client(Trigger, topics.START_SERVICE)
        self.stop_client = self.node.create_client(Trigger, topics.STOP_SERVICE)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        """Spin until the context shuts down."""
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:   # noqa: B902 - the context went away under the executor
            pass

    def _pose(self, name: str) -> None:
        with self.lock:
            self.seen.add(name)

    def _start(self, msg: Header) -> None:
        with self.lock:
            self.start = (msg.frame_id, nanoseconds(msg.stamp))

    def missing_poses(self) -> list[str]:
        """Return the members whose pose has not been seen yet."""
        with self.lock:
            return [name for name in self.members if name not in self.seen]

    def flight_start(self) -> tuple[str, int] | None:
        """Return (plan id, S in ns) of /team/flight_start, once it is in."""
        with self.lock:
            return self.start

    def now_ns(self) -> int:
        """Return this node's ROS time (ns)."""
        return self.node.get_clock().now().nanoseconds

    def call(self, which: str, timeout: float = 5.0) -> tuple[bool, str]:
        """Call /team/start or /team/stop ('start', 'stop'); return (success, message)."""
        client = self.start_client if which == 'start' else self.stop_client
        if not client.wait_for_service(timeout_sec=timeout):
            return False, f'no {client.srv_name} service within {timeout:g} s'
        done = threading.Event()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout) or future.result() is None:
            return False, f'{client.srv_name} did not answer within {timeout:g} s'
        return bool(future.result().success), str(future.result().message)

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self.context.try_shutdown()
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
