"""diagnostic_msgs/DiagnosticArray from a node's counters (/diagnostics, 1 Hz by default)."""

from __future__ import annotations

from collections.abc import Mapping

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR


def diagnostic_array(name: str, hardware_id: str, level: bytes, message: str,
                     values: Mapping[str, object], stamp: Time) -> DiagnosticArray:
    """Return a one-status DiagnosticArray; values are written with str() (floats with repr)."""
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=hardware_id)
    status.values = [KeyValue(key=str(key), value=repr(value) if isinstance(value, float)
                              else str(value)) for key, value in values.items()]
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status]
    return array
