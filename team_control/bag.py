"""
Reading a recorded flight back from its rosbag2 bag (what ``flight_recorder`` writes).

Uses the rosbags library only; never imports rclpy, so ``team-control report BAG`` and
``plot BAG`` work without a running ROS graph. What a bag gives back (:class:`FlightBag`):

* the scenario, re-validated from the text the recorder stored in the bag's custom data
  (``team_control.scenario``), the simulator mode (``team_control.mode``) and the
  version of team_control that recorded it;
* the plan id and method from the label of the /team/tube message, and the predicted
  cost V(t0, X0) from the plan label of /team/tube (``predicted_cost``), if present;
* the trajectory in plan units: ``x[k, i]`` is the position of /<member_i>/pose stamped
  with step k (stamp → step as ``Units.step_of`` of :mod:`team_control.ros.conversions`),
  ``u[k] = (x[k+1] − x[k]) / h_k``, the velocity actually flown (in lockstep the
  command, to rounding);
* the last key/values of the simulator's /diagnostics status, and of every member's
  controller status (name ``…: controller``, hardware id = the member) of the plan
  flown;
* with the safety filter (``safety.filter: barrier``): :attr:`FlightBag.filter_counts`,
  the sum over the controllers of their last status (``filter.active_steps``,
  ``filter.max_deviation``, ``filter.relaxed_steps``, ``filter.qp_failures``; each
  controller sends its totals right after commanding the final step, and the recorder
  waits for them), and :attr:`FlightBag.filter_active`, (steps, m) booleans: True on the
  steps where the filter changed the member's command — the runs in the controller's
  last ``filter.active_runs``, and the steps of any /<member>/cmd_vel_nominal message
  (published with ``publish_nominal``). A controller whose final status is missing
  (killed mid-flight) counts with its last periodic one, and if it has none, with its
  /cmd_vel_nominal messages as its active steps.

A flight that stopped early (Ctrl-C) or lost poses gives the trajectory up to the last
step every member has, with ``complete=False`` and ``problem`` naming the member and
the first step missing; :func:`flight_metrics` still works on it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from team_control.errors import BadInput
from team_control.numerics.safety_filter import FilterCounts
from team_control.numerics.trajectory import Trajectory
from team_control.numerics.tube import Tube
from team_control.ros.conversions import Units
from team_control.ros.names import DIAGNOSTICS, nominal_topic, pose_topic, TEAM_POSES, TUBE
from team_control.ros.wire import decode, header_stamp_ns, pose_array_positions
from team_control.scenario import Scenario
import yaml

CUSTOM_SCENARIO = 'team_control.scenario'
CUSTOM_MODE = 'team_control.mode'
CUSTOM_VERSION = 'team_control.version'
METADATA = 'metadata.yaml'


class FlightBagError(BadInput):
    """A bag that is not a readable team_control flight (exit status 2 on the command line)."""


@dataclass(frozen=True)
class FlightBag:
    """One recorded flight, read back (plan units)."""

    path: Path
    scenario: Scenario
    trajectory: Trajectory
    complete: bool
    problem: str | None
    mode: str | None
    version: str | None
    plan_id: str | None
    method: str | None
    predicted_cost: float | None
    simulator: dict[str, str] = field(default_factory=dict)
    message_counts: dict[str, int] = field(default_factory=dict)
    controllers: dict[str, dict[str, str]] = field(default_factory=dict)
    """Member → key/values of its controller's last /diagnostics status (of the plan flown)."""
    filter_counts: FilterCounts | None = None
    """What the members' filters did (None: the scenario flies without the filter)."""
    filter_active: np.ndarray | None = None
    """(steps flown, m) bool: the steps with a /<member>/cmd_vel_nominal (None: no filter)."""


def is_bag(path: Path) -> bool:
    """Tell whether ``path`` is a rosbag2 bag directory (it holds metadata.yaml)."""
    return path.is_dir() and (path / METADATA).is_file()


def _custom_data(path: Path) -> dict[str, str]:
    """custom_data of the bag's metadata.yaml (rosbags' Reader does not expose it)."""
    try:
        meta = yaml.safe_load((path / METADATA).read_text(encoding='utf-8'))
        info = meta['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as error:
        raise FlightBagError(f'{path}: unreadable {METADATA}: {error}') from None
    return dict(info.get('custom_data') or {})


@contextmanager
def _open_reader(path: Path) -> Iterator[Any]:
    """Open a bag with rosbags, turning its errors into one-line FlightBagErrors."""
    from rosbags.rosbag2 import Reader, ReaderError

    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, OSError) as error:
        raise FlightBagError(f'{path}: cannot open the bag: {error}') from None
    try:
        yield reader
    finally:
        reader.close()


def _status_values(status: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def read_flight(bag_path: str | Path) -> FlightBag:
    """Read the flight recorded in the bag directory ``bag_path``."""
    from team_control.ros.plan_info import PlanInfo, PlanMessageError
    from team_control.scenario_loader import scenario_from_text, ScenarioError

    path = Path(bag_path)
    if not is_bag(path):
        raise FlightBagError(f'{path}: not a rosbag2 bag (no {METADATA}; was the recorder '
                             'killed before it could close the bag?)')
    custom = _custom_data(path)
    text = custom.get(CUSTOM_SCENARIO)
    if text is None:
        raise FlightBagError(f'{path}: the bag holds no scenario (custom data '
                             f'{CUSTOM_SCENARIO!r}): not recorded by flight_recorder')
    try:
        scenario = scenario_from_text(text)
    except ScenarioError as error:
        raise FlightBagError(f'{path}: the scenario stored in the bag is invalid: '
                             f'{error}') from None
    units = Units.of_scenario(scenario)
    names = scenario.names
    pose_topics = {pose_topic(name): i for i, name in enumerate(names)}

    nominal_topics = {nominal_topic(name): i for i, name in enumerate(names)}
    positions: list[dict[int, np.ndarray]] = [{} for _ in names]
    nominal: list[set[int]] = [set() for _ in names]
    info = None
    simulator: dict[str, str] = {}
    controllers: dict[str, dict[str, str]] = {}
    with _open_reader(path) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        # the members' own pose topics when recorded; else (poses:=team) /team/poses
        team = not any(topic in counts for topic in pose_topics)
        wanted = ({TUBE, DIAGNOSTICS} | ({TEAM_POSES} if team else set(pose_topics))
                  | set(nominal_topics))
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection, _, raw in reader.messages(connections=connections):
            topic = connection.topic
            member = pose_topics.get(topic)
            if topic in nominal_topics:
                nominal[nominal_topics[topic]].add(units.step_of_ns(header_stamp_ns(raw)))
            elif member is not None:
                msg = decode(raw, connection.msgtype)
                step = units.step_of(msg.header.stamp)
                positions[member].setdefault(step, units.position(msg.pose))
            elif topic == TEAM_POSES:
                stamp_ns, _, metres = pose_array_positions(raw)
                if len(metres) == len(names):
                    step = units.step_of_ns(stamp_ns)
                    for got, x in zip(positions, units.positions(metres)):
                        got.setdefault(step, x)
            elif topic == TUBE and info is None:
                msg = decode(raw, connection.msgtype)
                try:
                    info, _ = PlanInfo.parse(msg.layout.dim[0].label if msg.layout.dim else '')
                except PlanMessageError as error:
                    raise FlightBagError(f'{path}: {TUBE}: {error}') from None
            elif topic == DIAGNOSTICS:
                for status in decode(raw, connection.msgtype).status:
                    if 'simulator' in status.name:
                        simulator = _status_values(status)
                    elif status.name.endswith(': controller') and status.hardware_id in names:
                        values = _status_values(status)
                        if info is None or values.get('plan_id') in (None, info.plan_id):
                            controllers[status.hardware_id] = values

    try:
        trajectory, problem = _trajectory(scenario, positions)
    except FlightBagError as error:
        raise FlightBagError(f'{path}: {error}') from None
    plan_id = info.plan_id if info is not None else None
    predicted = info.predicted_cost if info is not None else None
    filter_counts = active = None
    if scenario.safety.enabled:
        active = np.zeros((trajectory.steps, len(names)), dtype=bool)
        for i, (name, steps) in enumerate(zip(names, nominal)):
            steps = steps | _active_runs(controllers.get(name, {}).get('filter.active_runs', ''))
            flown = [k for k in steps if 0 <= k < trajectory.steps]
            active[flown, i] = True
        filter_counts = _filter_counts(names, controllers, nominal)
    return FlightBag(path=path, scenario=scenario, trajectory=trajectory,
                     complete=problem is None, problem=problem, mode=custom.get(CUSTOM_MODE),
                     version=custom.get(CUSTOM_VERSION), plan_id=plan_id,
                     method=info.method if info is not None else None,
                     predicted_cost=predicted, simulator=simulator,
                     message_counts=counts, controllers=controllers,
                     filter_counts=filter_counts, filter_active=active)


def _active_runs(text: str) -> set[int]:
    """Return the steps of a controller's ``filter.active_runs`` ('3-7,12-12'; '' for none)."""
    steps: set[int] = set()
    for run in filter(None, text.split(',')):
        try:
            first, last = (int(k) for k in run.split('-'))
        except ValueError:
            raise FlightBagError(f'bad filter.active_runs entry {run!r} in /diagnostics') from None
        steps.update(range(first, last + 1))
    return steps


def _filter_counts(names: tuple[str, ...], controllers: dict[str, dict[str, str]],
                   nominal: list[set[int]]) -> FilterCounts:
    """Sum the controllers' last statuses (a member without one: its nominal commands)."""
    total = FilterCounts()
    for name, steps in zip(names, nominal):
        values = controllers.get(name, {})
        try:
            total += FilterCounts(
                active_steps=int(values.get('filter.active_steps', len(steps))),
                max_deviation=float(values.get('filter.max_deviation', 0.0)),
                relaxed_steps=int(values.get('filter.relaxed_steps', 0)),
                qp_failures=int(values.get('filter.qp_failures', 0)))
        except ValueError as error:
            raise FlightBagError(f"the controller of {name}'s /diagnostics status holds a bad "
                                 f'filter counter: {error}') from None
    return total


def _trajectory(scenario: Scenario,
                positions: list[dict[int, np.ndarray]]) -> tuple[Trajectory, str | None]:
    """Stack the poses of steps 0 … K, K the last step every member has; say what is missing."""
    steps = scenario.horizon.steps
    problem = None
    last = steps
    for name, got in zip(scenario.names, positions):
        missing = next((k for k in range(last + 1) if k not in got), None)
        if missing is not None:
            later = any(k > missing for k in got)
            problem = (f'{name} has no pose for step {missing} of {steps}'
                       + (' (later steps are there: poses were lost)' if later
                          else ' (the recording stopped early)'))
            last = missing - 1
    if last < 1:
        raise FlightBagError(f'no complete step in the bag: {problem}')
    grid = scenario.horizon.grid[:last + 1]
    x = np.array([[got[k] for got in positions] for k in range(last + 1)])
    u = np.diff(x, axis=0) / np.diff(grid)[:, None, None]
    return Trajectory(t=grid.copy(), x=x, u=u, names=scenario.names), problem


def flight_metrics(flight: FlightBag, tube: Tube | None = None) -> dict[str, Any]:
    """
    Return metrics.json of a recorded flight: the keys of ``simulate``, plus the flight's own.

    ``tube``: the scenario's tube, if the caller has built it already.
    """
    from team_control.numerics.metrics import run_metrics
    from team_control.numerics.plan import make_plan, plan_id
    from team_control.numerics.tube import build_tube

    scenario = flight.scenario
    method = flight.method or scenario.method
    if flight.predicted_cost is not None:
        if tube is None:
            tube = build_tube(scenario.ellipsoid, scenario.horizon)
        predicted, source = flight.predicted_cost, 'plan message'
        pid = flight.plan_id
    else:
        plan = make_plan(scenario, method=method)
        tube, predicted, source, pid = plan.tube, plan.predicted_cost, 'recomputed', plan.plan_id
    metrics = run_metrics(flight.trajectory, tube, scenario, predicted, method,
                          flight.plan_id or pid, flight.filter_counts)
    metrics.update({
        'source': 'bag',
        'mode': flight.mode,
        'complete': flight.complete,
        'predicted_cost_source': source,
        'plan_id_matches_scenario': (None if flight.plan_id is None
                                     else flight.plan_id == plan_id(scenario, method)),
    })
    if not flight.complete:
        metrics['problem'] = flight.problem
    if flight.simulator:
        metrics['simulator'] = dict(flight.simulator)
    return metrics
