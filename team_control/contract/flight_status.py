"""
/team/flight_status: the simulator's state of the flight, what ``fly`` follows.

A ``diagnostic_msgs/msg/DiagnosticStatus`` (a standard interface, so ``ros2 topic echo``
shows it), latched (reliable, transient local, depth 1), published on every change of
state and every STATUS_EVERY-th of the steps:

    level        OK (0) | ERROR (2) when ``failed``
    name         'flight_status'
    message      the state: 'waiting' | 'flying' | 'done' | 'failed'
    hardware_id  the plan id ('' before the plan is known)
    values       step, steps, mode, start_ns (S of /team/flight_start), flying_s (wall
                 seconds from the last publication of step 0 to now, or to the end),
                 waited_s (wall seconds the simulator waited before step 0 went out
                 for the last time), reason (why ``failed``), min_separation,
                 max_containment

The bytes are the CDR rclpy sends (rosbags' serialiser, as for the other per-step
messages); :func:`decode` reads them back, in a node, in ``fly`` or from a bag.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from team_control.contract.cdr import TYPESTORE

STATES = ('waiting', 'flying', 'done', 'failed')
"""The states of a flight, in the order they come."""

NAME = 'flight_status'
MSGTYPE = 'diagnostic_msgs/msg/DiagnosticStatus'
STATUS_EVERY = 100
"""A status goes out at least every steps // STATUS_EVERY steps (and on every change)."""

_Status = TYPESTORE.types[MSGTYPE]
_KeyValue = TYPESTORE.types['diagnostic_msgs/msg/KeyValue']


@dataclass(frozen=True)
class FlightStatus:
    """One /team/flight_status message (see the module docstring)."""

    state: str
    plan_id: str
    step: int
    steps: int
    mode: str = ''
    start_ns: int = 0
    flying_s: float = 0.0
    waited_s: float = 0.0
    reason: str = ''
    extra: dict[str, str] = field(default_factory=dict)
    """Other values (min_separation, max_containment, ...), as text."""

    def __post_init__(self) -> None:
        """Refuse a state that is not one of STATES."""
        if self.state not in STATES:
            raise ValueError(f'flight status state {self.state!r} is not one of {STATES}')


def encode(status: FlightStatus) -> bytes:
    """Return the CDR bytes of ``status`` (a DiagnosticStatus)."""
    values = {'step': str(status.step), 'steps': str(status.steps), 'mode': status.mode,
              'start_ns': str(status.start_ns), 'flying_s': repr(float(status.flying_s)),
              'waited_s': repr(float(status.waited_s)), 'reason': status.reason,
              **status.extra}
    msg = _Status(level=2 if status.state == 'failed' else 0, name=NAME,
                  message=status.state, hardware_id=status.plan_id,
                  values=[_KeyValue(key=k, value=v) for k, v in values.items()])
    return bytes(TYPESTORE.serialize_cdr(msg, MSGTYPE))


def decode(raw: bytes) -> FlightStatus:
    """Read a /team/flight_status message; ValueError if it does not follow the layout."""
    msg: Any = TYPESTORE.deserialize_cdr(raw, MSGTYPE)
    if msg.name != NAME:
        raise ValueError(f'not a flight status: name {msg.name!r}')
    values = {kv.key: kv.value for kv in msg.values}
    known = ('step', 'steps', 'mode', 'start_ns', 'flying_s', 'waited_s', 'reason')
    try:
        return FlightStatus(state=msg.message, plan_id=msg.hardware_id,
                            step=int(values.get('step', -1)), steps=int(values.get('steps', 0)),
                            mode=values.get('mode', ''), start_ns=int(values.get('start_ns', 0)),
                            flying_s=float(values.get('flying_s', 0.0)),
                            waited_s=float(values.get('waited_s', 0.0)),
                            reason=values.get('reason', ''),
                            extra={k: v for k, v in values.items() if k not in known})
    except (TypeError, ValueError) as error:
        raise ValueError(f'bad flight status: {error}') from None
