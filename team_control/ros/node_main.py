"""The common main() of the team_control executables: init, spin, clean shutdown, exit status."""

from __future__ import annotations

from collections.abc import Callable
import gc
import sys
from typing import NoReturn

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from team_control.ros.hot_loop import spin_hot


class NodeExit(Exception):
    """Raised while a node starts: stop with ``status`` after one error log line."""

    def __init__(self, status: int, message: str) -> None:
        """Record the exit status and the message."""
        super().__init__(message)
        self.status = status


def finish(node: Node, status: int = 0) -> None:
    """Stop spinning ``node``'s context from inside a callback; main() exits with ``status``."""
    node.exit_status = status
    node.context.try_shutdown()


def run(factory: Callable[[], Node], name: str, args: list[str] | None = None) -> NoReturn:
    """
    Create the node with ``factory``, spin it until shutdown, exit with its status.

    A node with a ``hot_subscriptions()`` method is spun by
    :func:`team_control.ros.hot_loop.spin_hot` (its per-step subscriptions on a lean wait
    set), any other by the executor. Ctrl-C and SIGTERM (rclpy's signal handlers) shut
    the context down; the node's ``close()`` (if any) runs before the process exits.
    """
    rclpy.init(args=args)
    try:
        node = factory()
    except NodeExit as error:
        rclpy.logging.get_logger(name).error(str(error))
        rclpy.try_shutdown()
        sys.exit(error.status)
    except KeyboardInterrupt:       # Ctrl-C while starting: a normal shutdown
        rclpy.try_shutdown()
        sys.exit(0)
    executor = SingleThreadedExecutor()
    try:
        executor.add_node(node)
        # the node's start-up objects never need collecting: keep the collector off them
        gc.collect()
        gc.freeze()
        hot = getattr(node, 'hot_subscriptions', None)
        if hot is None:
            executor.spin()
        else:
            spin_hot(executor, node, hot)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        close = getattr(node, 'close', None)
        if close is not None:
            close()
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(getattr(node, 'exit_status', 0))
