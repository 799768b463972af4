"""
The one main() of the team_control executables: init, spin, signals, clean shutdown, status.

Every executable is ``run(NodeClass, name)``. SIGINT (Ctrl-C) and SIGTERM are handled
here, not by rclpy (whose handlers shut the context down at once, losing what is still
queued): the first asks the node to stop — the spin loop ends within ``spin_period``
seconds (a node attribute; default SPIN_PERIOD) — and a second one interrupts; while the
node is being made the first one interrupts (:class:`StopSignal`). A node may define:

* ``hot_subscriptions()``: its per-step subscriptions, spun on a lean wait set
  (:func:`team_control.ros.hot_loop.spin_hot`); otherwise the executor spins it;
* ``spin_batch``: seconds the lean loop lets messages gather between two turns (the
  recorder's ``batch_period``);
* ``hosted_nodes()``: the nodes it hosts in this process besides itself (the composed
  controllers, :mod:`team_control.ros.controller_group`): their timers are served by the
  same loop; the host adds them to the executor itself (``node.executor``);
* ``after_messages()``: called by the lean loop after the messages of each turn (the
  composed controllers publish the commands of the turn);
* ``should_stop()``: True once it is done (the recorder, at the end of a flight);
* ``drain(executor)``: work after the loop and before closing (the recorder writes what
  is still queued);
* ``close()``: runs before the process exits (the recorder closes its bag);
* ``exit_status``: the process's exit status (:func:`finish` sets it).
"""

from __future__ import annotations

from collections.abc import Callable
import gc
import signal
import sys
from typing import NoReturn

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown
from team_control.errors import TeamControlError
from team_control.ros.hot_loop import spin_hot
from team_control.ros.typed_node import TypedNode

SPIN_PERIOD = 0.5
"""Seconds the loop waits at most: how soon a stop signal is acted on."""

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class NodeExit(TeamControlError):
    """Raised while a node starts: stop with ``status`` after one error log line."""

    def __init__(self, status: int, message: str) -> None:
        """Record the exit status and the message."""
        super().__init__(message)
        self.status = status


class StopSignal:
    """
    SIGINT/SIGTERM handler: the first signal asks to stop, a second one interrupts.

    While the node is being made (``starting``) the first signal interrupts too: there is
    nothing queued to keep yet, and a node that computes (the planner's plan) or waits for
    a starved machine while it starts would otherwise stop only once it is up.
    """

    def __init__(self) -> None:
        """No signal yet."""
        self.signal: int | None = None
        self.starting = True

    def __call__(self, signum: int, frame: object) -> None:
        """Note the first signal; raise KeyboardInterrupt on the second, or while starting."""
        first = self.signal is None
        if first:
            self.signal = signum
        if self.starting or not first:
            raise KeyboardInterrupt


def finish(node: TypedNode, status: int = 0) -> None:
    """Stop spinning ``node``'s context from inside a callback; main() exits with ``status``."""
    node.exit_status = status
    node.context.try_shutdown()


def run(factory: Callable[[], Node], name: str, args: list[str] | None = None) -> NoReturn:
    """Create the node with ``factory``, spin it until it stops, exit with its status."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopSignal()
    for signum in STOP_SIGNALS:
        signal.signal(signum, stop)
    try:
        node = factory()
        stop.starting = False
    except NodeExit as error:
        rclpy.logging.get_logger(name).error(str(error))
        try_shutdown()
        sys.exit(error.status)
    except KeyboardInterrupt:       # a signal while starting
        try_shutdown()
        sys.exit(0)
    if stop.signal is not None:     # a signal at the very end of the start: a normal shutdown
        node.destroy_node()
        try_shutdown()
        sys.exit(0)
    executor = SingleThreadedExecutor()
    node_done = getattr(node, 'should_stop', None)

    def should_stop() -> bool:
        return stop.signal is not None or (node_done is not None and node_done())

    try:
        executor.add_node(node)
        # the node's start-up objects never need collecting: keep the collector off them
        gc.collect()
        gc.freeze()
        period = getattr(node, 'spin_period', SPIN_PERIOD)
        hot = getattr(node, 'hot_subscriptions', None)
        if hot is None:
            while node.context.ok() and not should_stop():
                executor.spin_once(timeout_sec=period)
        else:
            hosted = getattr(node, 'hosted_nodes', None)
            spin_hot(executor, node, hot, period=period, should_stop=should_stop,
                     nodes=None if hosted is None else lambda: [node, *hosted()],
                     batch=getattr(node, 'spin_batch', 0.0),
                     after_messages=getattr(node, 'after_messages', None))
        if stop.signal is not None:
            node.get_logger().info(f'{signal.Signals(stop.signal).name}: stopping')
        drain = getattr(node, 'drain', None)
        if drain is not None and node.context.ok():
            drain(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for signum in STOP_SIGNALS:     # a further signal must not cut the closing short
            signal.signal(signum, signal.SIG_IGN)
        close = getattr(node, 'close', None)
        if close is not None:
            close()
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        try_shutdown()
    sys.exit(getattr(node, 'exit_status', 0))
