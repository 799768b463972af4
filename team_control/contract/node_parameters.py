"""
Every node's ROS parameters, one declarative table each: name, type, default, meaning, check.

The nodes declare and check their parameters from these tables (ros/parameters.py: a
ParameterDescriptor with the description, ``read_only`` where set) and docs/interface.md's
parameter tables are written from them (:func:`markdown`; a test compares). A check
returns what is wrong with a value (the rest of the node's one-line error ``parameter
NAME …``), or None. Checks that need more than the value (a scenario's control period)
stay with their node.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable

from team_control.contract.names import MODES, POSE_QOS, POSE_SOURCES, WORLD_FRAME

Check = Callable[[Any], 'str | None']

DEFAULT_COMMAND_TIMEOUT = 0.1
"""Seconds: the controllers' default ``command_timeout``, the simulator's default too."""


@dataclass(frozen=True)
class Parameter:
    """One ROS parameter of a node."""

    name: str
    kind: type
    """bool, int, float, str or list (of strings)."""
    default: object
    """The declared default (None: no default, the parameter must be given)."""
    description: str
    read_only: bool = False
    check: Check | None = None
    shown: str | None = None
    """How the docs show the default, when not the value itself (e.g. 'the namespace')."""

    def problem(self, value: object) -> str | None:
        """Return what is wrong with ``value`` (None: fine, or no check)."""
        return None if self.check is None else self.check(value)


def one_of(choices: tuple[str, ...]) -> Check:
    """Check: the value is one of ``choices``."""
    def check(value: Any) -> str | None:
        return None if value in choices else f'must be one of {choices}, got {value!r}'
    return check


def at_least_zero(value: Any) -> str | None:
    """Check: a number of seconds ≥ 0."""
    return None if float(value) >= 0.0 else f'must be >= 0 seconds, got {float(value)!r}'


def above_zero(value: Any) -> str | None:
    """Check: a number of seconds > 0."""
    return None if float(value) > 0.0 else f'must be > 0 seconds, got {float(value)!r}'


def finite_above_zero(value: Any) -> str | None:
    """Check: a finite number of seconds > 0."""
    seconds = float(value)
    if seconds > 0.0 and math.isfinite(seconds):
        return None
    return f'must be a finite number of seconds > 0, got {seconds!r}'


def not_empty(hint: str) -> Check:
    """Check: a non-empty string (the error says ``hint``)."""
    def check(value: Any) -> str | None:
        return None if value else f'is empty: {hint}'
    return check


def batch(value: Any) -> str | None:
    """Check: the recorder's batch period in [0, 0.1] s."""
    seconds = float(value)
    return None if 0.0 <= seconds <= 0.1 else f'must be in [0, 0.1] seconds, got {seconds!r}'


DIAGNOSTICS_PERIOD = Parameter('diagnostics_period', float, 1.0,
                               'seconds between /diagnostics messages')
SCENARIO = Parameter('scenario', str, '', 'scenario YAML file (docs/interface.md §2)',
                     read_only=True, check=not_empty('give -p scenario:=FILE.yaml'))

CONTROLLER = (
    Parameter('member', str, '', "this member's name in the plan, e.g. uav2 (default: the "
              'namespace)', read_only=True, shown='the namespace'),
    Parameter('pose_source', str, 'members', "'members': every /<name>/pose; 'team': the "
              "simulator's /team/poses", read_only=True, check=one_of(POSE_SOURCES)),
    Parameter('pose_qos', str, 'sensor_data', "/<name>/pose subscriptions: 'sensor_data' "
              '(best effort, as UAV drivers publish; matches reliable publishers too) or '
              "'reliable'", read_only=True, check=one_of(POSE_QOS)),
    Parameter('pose_frame', str, WORLD_FRAME, "frame_id the poses must have (e.g. 'map' for "
              'MAVROS); the commands are published in it too', read_only=True,
              check=not_empty('give the frame of the poses')),
    Parameter('lockstep', bool, False, "command step k only once every member's pose of "
              'step k has arrived (the simulator in lockstep); false: command at the control '
              "period on this node's clock from the newest pose of every member"),
    Parameter('lost_timeout', float, 0.5, 'realtime: seconds without a new pose after which '
              'a member is lost (its own controller commands zero velocity; the others keep '
              'gamma from its last position, inflated by max_speed times its age)',
              read_only=True, check=above_zero),
    Parameter('hover_before_start', bool, False, 'realtime: publish zero velocity at the '
              'control period while waiting for the flight start (drivers such as PX4 '
              'offboard want a setpoint stream before they switch mode)', read_only=True),
    Parameter('pose_age_bound', float, 0.0, 'seconds (flight time): the least age the '
              "safety filter allows for each member's pose (lockstep: the age of every pose, "
              '0 by default). Realtime: the actual age of each pose counts if larger, the '
              'hold (command_timeout) is always added, and a bound below a vehicle '
              "block's pose_latency is raised to it (one warning)", read_only=True,
              check=at_least_zero),
    Parameter('command_timeout', float, DEFAULT_COMMAND_TIMEOUT, 'realtime: seconds (flight '
              'time) the vehicle holds one command at most, from the instant it takes '
              'effect; then the vehicle itself commands zero velocity until the next one '
              '(the simulator: its own command_timeout; PX4: the offboard loss timeout; '
              "MAVROS: the driver's setpoint timeout). The safety filter covers every "
              'command for this long, so a controller that stops commanding stays safe. '
              'Must be > 0; below one control period the filter allows one period (one '
              'warning)', read_only=True, check=finite_above_zero),
    Parameter('publish_nominal', bool, False, 'also publish the LQ command on '
              '/<member>/cmd_vel_nominal on the steps where the safety filter changed it '
              '(one more message on those steps; the active steps are in /diagnostics '
              'filter.active_runs anyway)', read_only=True),
    DIAGNOSTICS_PERIOD,
)
"""``uav_controller`` (and every node ``uav_controllers`` hosts)."""

CONTROLLER_GROUP = (
    Parameter('members', list, None, 'the members whose controllers this process hosts, '
              'e.g. "[uav1, uav2]"; settable at run time: a member removed has its node '
              'destroyed, a member added gets one', shown='required'),
    Parameter('node_services', bool, False, 'give each hosted controller node its own '
              'parameter and type description services (14 more DDS endpoints per member, '
              'which every other process of the graph must discover before the flight '
              'starts)', read_only=True),
)
"""``uav_controllers``: the host node (every other ``-p`` goes to each hosted controller)."""

PLANNER = (
    SCENARIO,
    Parameter('method', str, '', "'exact' or 'euler'; empty: the scenario's method",
              read_only=True, shown="the scenario's"),
    DIAGNOSTICS_PERIOD,
    Parameter('start_lead', float, 1.0, 'seconds from a /team/start call to the flight start '
              'it fixes (time for the start to reach every controller)', read_only=True,
              check=at_least_zero),
)
"""``ellipsoid_planner``."""

SIMULATOR = (
    SCENARIO,
    Parameter('mode', str, 'lockstep', "'lockstep' (deterministic) or 'realtime' (fixed rate "
              'on wall time)', read_only=True, check=one_of(MODES)),
    Parameter('command_timeout', float, DEFAULT_COMMAND_TIMEOUT, 'realtime: seconds of flight '
              'time a command is held at most, from the step it first flies (whole steps, '
              'at least one control period); then zero velocity until the next command. '
              'Give the controllers the same value (their command_timeout)', read_only=True),
    Parameter('resend_period', float, 0.5, 'lockstep: seconds without all commands before '
              'the poses are sent again'),
    Parameter('stall_timeout', float, 30.0, 'lockstep: seconds without a missing command '
              'before the flight stops'),
    Parameter('start_timeout', float, 60.0, 'seconds to wait for controllers, the plan and '
              'subscribers without progress before giving up: whatever of them comes in '
              'starts the count again (a large team on a small machine comes up slowly)'),
    Parameter('wait_for_subscribers', list, [''], 'node names that must subscribe to /clock '
              'and /team/poses, and say matched: True on /diagnostics (every publisher they '
              "record matched), before the flight starts, e.g. ['flight_recorder']",
              shown='none'),
    Parameter('wait_for_status_readers', list, [''], 'node names that must subscribe to '
              "/team/flight_status before the flight starts, e.g. ['fly'] (team-control "
              "fly's own node, which follows the flight by it)", shown='none'),
    Parameter('wait_for_controllers', bool, False, "also wait until every member's "
              'controller says on /diagnostics that it holds the plan of /team/tube (its '
              'status "<node>: controller", hardware_id the member, value plan_id; fly sets '
              'it)', read_only=True),
    Parameter('wait_for_member_poses', bool, False, 'those nodes must also subscribe to '
              'every /<member>/pose'),
    Parameter('marker_period', float, 0.1, 'seconds of flight time between /team/markers '
              'updates'),
    DIAGNOSTICS_PERIOD,
    Parameter('exit_at_end', bool, True, 'exit (status 0) once the final poses are published'),
    Parameter('start_time', float, 0.0, 'lockstep: the flight start S on /clock [s]; step k '
              'is stamped S + time_scale·(t_k − t0)', read_only=True),
    Parameter('start_lead', float, 1.0, 'realtime: the flight starts this many seconds after '
              'the controllers are there (its step-0 poses go out at once, so every member '
              'answers step 0 before it; if one does not, the start moves)', read_only=True),
)
"""``kinematic_simulator``."""

RECORDER = (
    Parameter('scenario', str, '', 'scenario YAML file (docs/interface.md §2): the members to '
              'record; its text is stored in the bag', read_only=True,
              check=not_empty('give -p scenario:=FILE.yaml')),
    Parameter('output', str, '', 'bag directory to create (must not exist)', read_only=True,
              check=not_empty('give -p output:=BAG_DIR')),
    Parameter('stop_at_end', bool, True, "close the bag and exit once every member's final "
              'pose (step `steps`) is recorded', read_only=True),
    Parameter('mode', str, 'lockstep', "mode stored in the bag: the simulator's ('lockstep', "
              "'realtime') or 'external' (real UAVs)", read_only=True),
    Parameter('poses', str, 'members', "'members': record every /<member>/pose; 'team': only "
              '/team/poses (the same positions, one message per step)', read_only=True,
              check=one_of(POSE_SOURCES)),
    Parameter('pose_qos', str, 'reliable', "/<member>/pose subscriptions: 'reliable' (the "
              "simulator) or 'sensor_data' (best effort, as UAV drivers publish)",
              read_only=True, check=one_of(POSE_QOS)),
    Parameter('batch_period', float, 0.005, 'seconds the recorder lets messages gather '
              'between two looks (they queue in DDS, depth 100 per topic); waking once per '
              'message costs CPU the flight needs. 0: take each message as it comes',
              read_only=True, check=batch),
)
"""``flight_recorder``."""

NODES: dict[str, tuple[Parameter, ...]] = {
    'uav_controller': CONTROLLER, 'uav_controllers': CONTROLLER_GROUP,
    'ellipsoid_planner': PLANNER, 'kinematic_simulator': SIMULATOR,
    'flight_recorder': RECORDER}
"""Each executable's table, in the order docs/interface.md lists them."""


KIND_NAMES = {bool: 'bool', int: 'integer', float: 'float', str: 'string', list: 'string list'}
"""How the docs name each parameter type."""


def shown_default(parameter: Parameter) -> str:
    """Return how the docs show a parameter's default."""
    if parameter.shown is not None:
        return parameter.shown
    value = parameter.default
    if isinstance(value, bool):
        return f'`{str(value).lower()}`'
    if isinstance(value, str):
        return f'`{value}`' if value else "`''`"
    return f'`{value!r}`'


def markdown() -> str:
    """Return docs/interface.md's parameter tables (one per executable), as Markdown."""
    out = []
    for node, table in NODES.items():
        out += [f'#### `{node}`', '', '| parameter | type | default | read only | meaning |',
                '|---|---|---|---|---|']
        for p in table:
            kind = KIND_NAMES[p.kind]
            meaning = p.description.replace('|', '\\|')
            out.append(f'| `{p.name}` | {kind} | {shown_default(p)} | '
                       f'{"yes" if p.read_only else "no"} | {meaning} |')
        out.append('')
    return '\n'.join(out).rstrip() + '\n'


if __name__ == '__main__':
    print(markdown(), end='')
