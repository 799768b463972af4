"""builtin_interfaces/Time for the rclpy messages (markers, diagnostics) of the nodes."""

from builtin_interfaces.msg import Time


def time_msg(nanoseconds: int) -> Time:
    """Return the builtin_interfaces/Time of an integer number of nanoseconds."""
    return Time(sec=int(nanoseconds // 1_000_000_000), nanosec=int(nanoseconds % 1_000_000_000))
