"""
How ``team-control fly`` follows a flight: by messages, from its own node.

A small node in a private context (the same domain and networking rule as the flight's
processes, the flight's remaps): it reads the controllers' /diagnostics (which of them
hold the plan), the simulator's /team/flight_status and /team/flight_start, and, for
``--external``, watches every member's /<member>/pose (best effort, as drivers publish)
and calls /team/start and /team/stop of the planner. ``fly`` polls it between its looks
at the processes; one executor spins it in a background thread.
"""

from __future__ import annotations

from collections.abc import Callable
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from team_control.contract import flight_status
from team_control.contract.names import LINK_NODE
from team_control.contract.units import nanoseconds
from team_control.ros import topics


CLOSE_TIMEOUT = 10.0
"""Seconds :meth:`FlightLink.close` waits for the middleware to let the node go."""

_ABANDONED: list[FlightLink] = []


def abandoned() -> bool:
    """
    Return whether a FlightLink of this process could not be closed (FlightLink.close).

    The process must then end with ``os._exit`` once its output is flushed: at a normal
    exit the middleware's destructors wait for the locks its stuck threads hold.
    """
    return bool(_ABANDONED)


class FlightLink:
    """fly's node (see the module docstring)."""

    def __init__(self, members: tuple[str, ...], domain_id: int, remaps: list[str],
                 watch_poses: bool = False, pose_qos: str = 'sensor_data') -> None:
        """Start the node in a context of ``domain_id`` with ``remaps`` ('from:=to')."""
        args = ['--ros-args', *[part for rule in remaps for part in ('-r', rule)]]
        self.context = Context()
        rclpy.init(args=args, context=self.context, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = Node(LINK_NODE, context=self.context)
        self.members = members
        self.seen: set[str] = set()
        self.start: tuple[str, int] | None = None
        self.status: flight_status.FlightStatus | None = None
        self.holding_plan: set[str] = set()
        self.recorder_matched = False
        self.lock = threading.Lock()
        self.closer: threading.Thread | None = None
        qos = topics.pose_qos(pose_qos)
        self.pose_subs = [self.node.create_subscription(
            PoseStamped, topics.pose_topic(name), self._pose_callback(name), qos)
            for name in (members if watch_poses else ())]
        self.status_sub = self.node.create_subscription(
            DiagnosticStatus, topics.FLIGHT_STATUS, self._status, topics.LATCHED, raw=True)
        self.diag_sub = self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                                      self._diagnostics, topics.DIAGNOSTICS_QOS)
        self.start_sub = self.node.create_subscription(Header, topics.FLIGHT_START, self._start,
                                                       topics.LATCHED)
        self.start_client = self.node.create_client(Trigger, topics.START_SERVICE)
        self.stop_client = self.node.create_client(Trigger, topics.STOP_SERVICE)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        """Spin until the context shuts down."""
        try:
            while self.context.ok() and not self.stopping.is_set():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:   # noqa: B902 - the context went away under the executor
            pass

    def _pose_callback(self, name: str) -> Callable[[PoseStamped], None]:
        """Return the callback of ``name``'s pose subscription (the pose itself unread)."""
        return lambda msg: self._pose(name)

    def _pose(self, name: str) -> None:
        with self.lock:
            self.seen.add(name)

    def _start(self, msg: Header) -> None:
        with self.lock:
            self.start = (msg.frame_id, nanoseconds(msg.stamp))

    def _status(self, raw: bytes) -> None:
        try:
            status = flight_status.decode(raw)
        except ValueError:
            return
        with self.lock:
            self.status = status

    def _diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(': recorder'):
                with self.lock:
                    self.recorder_matched = any(kv.key == 'matched' and kv.value == 'True'
                                                for kv in status.values)
                continue
            if not status.name.endswith(': controller') or status.hardware_id not in self.members:
                continue
            values = {kv.key: kv.value for kv in status.values}
            holds = bool(values.get('plan_id')) and not status.message.startswith(
                ('waiting for the plan', 'waiting for the tube'))
            with self.lock:
                if holds:
                    self.holding_plan.add(status.hardware_id)
                else:
                    self.holding_plan.discard(status.hardware_id)

    def recorder_ready(self) -> bool:
        """Return whether the recorder said it matched every publisher of the flight."""
        with self.lock:
            return self.recorder_matched

    def full_node_names(self) -> set[str]:
        """Return the full names of the nodes this node has discovered (itself included)."""
        return {f'{namespace.rstrip("/")}/{name}'
                for name, namespace in self.node.get_node_names_and_namespaces()}

    def controllers_waiting(self) -> list[str]:
        """Return the members whose controller has not said it holds the plan."""
        with self.lock:
            return [name for name in self.members if name not in self.holding_plan]

    def flight_status(self) -> flight_status.FlightStatus | None:
        """Return the latest status of the simulator (None before the first)."""
        with self.lock:
            return self.status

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

    def close(self, timeout: float = CLOSE_TIMEOUT) -> bool:
        """
        Stop spinning and shut the context down; False if that did not end in ``timeout`` s.

        Fast DDS 2.14 can deadlock in a participant while remote endpoints go away: its
        receive thread holds the discovery mutex and waits for the event thread, which
        waits for that mutex (seen once here, in this node, after 64 controller processes
        stopped together: fly hung for good in ``try_shutdown``). The shutdown then stays
        in a daemon thread, and the process must leave without running the middleware's
        destructors, which would wait for the same locks (:func:`abandoned`).
        """
        self.closer = threading.Thread(target=self._close, name='link_close', daemon=True)
        self.closer.start()
        self.closer.join(timeout)
        if self.closer.is_alive():
            _ABANDONED.append(self)
            return False
        return True

    def abandon(self) -> None:
        """
        Stop spinning and leave the node to the process' end (:func:`abandoned`: os._exit).

        Destroying a node calls into the middleware with the GIL held: when Fast DDS blocks
        there (its event thread busy announcing to 66 hosts on a starved machine: minutes)
        no other thread of fly runs, not even to see :meth:`close`'s timeout. A flight
        stopped before it started has nothing of its node to keep: fly leaves it.
        """
        self.stopping.set()
        self.thread.join(timeout=1.0)
        _ABANDONED.append(self)

    def _close(self) -> None:
        """Shut the context down, end the spin thread, destroy the node."""
        self.context.try_shutdown()
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
