"""rclpy's ``Node`` with the annotations rclpy leaves out, so that nodes type-check strictly."""

from __future__ import annotations

from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.node import Node


class TypedNode(Node):
    """A ``Node`` whose ``get_logger`` and ``destroy_node`` carry their types (same behaviour)."""

    exit_status: int = 0
    """The process's exit status once the node has stopped (node_main.finish sets it)."""

    def get_logger(self) -> RcutilsLogger:
        """Return the node's logger (rclpy's ``Node.get_logger``)."""
        # rclpy 7 leaves Node.get_logger unannotated (it returns an RcutilsLogger)
        logger: RcutilsLogger = super().get_logger()  # type: ignore[no-untyped-call]
        return logger

    def log(self, level: str, text: str) -> None:
        """Log ``text`` at ``level`` ('error', 'warning', else info): what the cores call."""
        # one call site per severity: rclpy keys a logger's context on the caller's line and
        # refuses another severity from the same line ("Logger severity cannot be changed")
        logger = self.get_logger()
        if level == 'error':
            logger.error(text)
        elif level == 'warning':
            logger.warning(text)
        else:
            logger.info(text)

    def destroy_node(self) -> None:
        """Destroy the node's entities (rclpy's ``Node.destroy_node``)."""
        # rclpy 7 leaves Node.destroy_node unannotated (it returns None)
        super().destroy_node()  # type: ignore[no-untyped-call]
