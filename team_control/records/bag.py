"""
Reading a recorded flight back from its rosbag2 bag (what ``flight_recorder`` writes).

Uses the rosbags library only; never imports rclpy, so ``team-control report BAG`` and
``plot BAG`` work without a running ROS graph. What a bag gives back (:class:`FlightBag`):

* the scenario, re-validated from the text the recorder stored in the bag's custom data
  (``team_control.scenario``), the simulator mode (``team_control.mode``) and the
  version of team_control that recorded it;
* the plan id and method from the label of the /team/tube message, and the predicted
  cost V(t0, X0) from the plan label of /team/tube (``predicted_cost``), if present;
* the flight start S from /team/flight_start (the one of the plan flown; 0 in a bag
  without it);
* the trajectory in plan units: ``x[k, i]`` is the position of /<member_i>/pose stamped
  S + τ_k (stamp → step as ``Units.step_of_ns`` of :mod:`team_control.contract.units`),
  and ``u[k]`` the controls the members applied on step k (:attr:`FlightBag.controls`
  says how they were found, :func:`_applied_controls`): for x' = u (the kinematic
  backend without ``dynamics`` or ``wind``) ``u[k] = (x[k+1] − x[k]) / h_k``, the
  velocity actually flown (in lockstep the command, to rounding); otherwise, in lockstep,
  the /<member>/cmd_vel of step k (what the simulator applied: the first valid command
  stamped τ_k; with the safety filter the filtered one), and in realtime (the simulator
  holds the last command, zero after its timeout) u recovered from the poses by the
  exact step map X_{k+1} = F X_k + G U_k + d_k (docs/math.md §6), U_k = G⁺(X_{k+1} −
  F X_k − d_k). That is exact only with G invertible (B invertible), no unknown wind and
  the kinematic backend; otherwise :attr:`FlightBag.cost_inexact` says why, and the
  metrics say ``closed_loop_cost_exact: false``. Poses stamped off the grid (a real
  UAV's driver publishes at its own rate and clock) are resampled: x[k, i] is the
  linear interpolation of the member's poses at S + τ_k, for the steps within its first
  and last pose (``pose_timing: 'resampled'``);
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
import json
from pathlib import Path
from typing import Any

import numpy as np
from team_control.contract.bag_keys import (CUSTOM_MISSING, CUSTOM_MODE, CUSTOM_SCENARIO,
                                            CUSTOM_VERSION, METADATA)
from team_control.contract.cdr import decode, header_stamp_ns, pose_array_positions
from team_control.contract.flight_status import decode as decode_status, FlightStatus
from team_control.contract.names import (cmd_topic, DIAGNOSTICS, FLIGHT_START, FLIGHT_STATUS,
                                         nominal_topic, pose_topic, TEAM_POSES, TUBE, WORLD_FRAME)
from team_control.contract.units import Units
from team_control.errors import FlightBagError
from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.safety.filter_log import FilterCounts
from team_control.numerics.tube.ellipsoid import Tube
from team_control.numerics.world.dynamics import is_trivial, LinearModel
from team_control.scenario import Dynamics, Scenario
import yaml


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
    start_ns: int = 0
    """The flight start S (ROS time, ns) from /team/flight_start; 0 if the bag has none."""
    missing: dict[str, list[list[int]]] = field(default_factory=dict)
    """What the recorder found missing at close: topic → runs [first, last] of steps."""
    pose_timing: str = 'grid'
    """'grid': every pose stamped on a step; 'resampled': interpolated at the steps."""
    controls: str = 'poses'
    """How ``trajectory.u`` was found: 'poses' (Δx/h, x' = u), 'cmd_vel' (lockstep: the
    commands applied) or 'step map' (recovered from the poses by the model's step map)."""
    cost_inexact: str | None = None
    """Why J of this flight is not the cost of the controls applied (None: it is)."""
    flight_status: FlightStatus | None = None
    """The last /team/flight_status in the bag (the simulator's; None: none recorded)."""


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
def open_reader(path: Path) -> Iterator[Any]:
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


def stored_scenario(path: Path) -> tuple[Scenario, dict[str, str]]:
    """Return the scenario the recorder stored in the bag ``path``, and its custom data."""
    from team_control.errors import ScenarioError
    from team_control.scenario_loader import scenario_from_text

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
    return scenario, custom


def read_flight(bag_path: str | Path) -> FlightBag:
    """Read the flight recorded in the bag directory ``bag_path``."""
    from team_control.contract.plan_info import PlanInfo
    from team_control.errors import PlanMessageError

    path = Path(bag_path)
    scenario, custom = stored_scenario(path)
    units = Units.of_scenario(scenario)
    names = scenario.names
    pose_topics = {pose_topic(name): i for i, name in enumerate(names)}

    nominal_topics = {nominal_topic(name): i for i, name in enumerate(names)}
    # the commands, where the poses do not give the controls (x' = u does not hold)
    cmd_topics = {} if _plain(scenario) else {cmd_topic(name): i for i, name in enumerate(names)}
    commanded: list[list[tuple[int, np.ndarray]]] = [[] for _ in names]
    samples: list[list[tuple[int, np.ndarray]]] = [[] for _ in names]
    nominal_ns: list[list[int]] = [[] for _ in names]
    starts: list[tuple[str, int]] = []
    info = None
    simulator: dict[str, str] = {}
    controllers: dict[str, dict[str, str]] = {}
    last_status: FlightStatus | None = None
    with open_reader(path) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        # the members' own pose topics when recorded; else (poses:=team) /team/poses
        team = not any(topic in counts for topic in pose_topics)
        wanted = ({TUBE, DIAGNOSTICS, FLIGHT_START, FLIGHT_STATUS}
                  | ({TEAM_POSES} if team else set(pose_topics))
                  | set(nominal_topics) | set(cmd_topics))
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection, _, raw in reader.messages(connections=connections):
            topic = connection.topic
            member = pose_topics.get(topic)
            if topic in nominal_topics:
                nominal_ns[nominal_topics[topic]].append(header_stamp_ns(raw))
            elif topic in cmd_topics:
                command = _command(units, raw)
                if command is not None:
                    commanded[cmd_topics[topic]].append(command)
            elif member is not None:
                msg = decode(raw, connection.msgtype)
                samples[member].append((header_stamp_ns(raw), units.position(msg.pose)))
            elif topic == TEAM_POSES:
                stamp_ns, _, metres = pose_array_positions(raw)
                if len(metres) == len(names):
                    for got, x in zip(samples, units.positions(metres)):
                        got.append((stamp_ns, x))
            elif topic == FLIGHT_START:
                msg = decode(raw, connection.msgtype)
                starts.append((msg.frame_id, header_stamp_ns(raw)))
            elif topic == FLIGHT_STATUS:
                try:
                    last_status = decode_status(raw)
                except ValueError:
                    pass        # not the simulator's layout: not a status of this flight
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

    start_ns = _flight_start(starts, info.plan_id if info is not None else None)
    positions, timing = _positions(units, samples, start_ns)
    nominal = [{units.step_of_ns(stamp - start_ns) for stamp in stamps} for stamps in nominal_ns]
    try:
        trajectory, problem = _trajectory(scenario, positions)
    except FlightBagError as error:
        raise FlightBagError(f'{path}: {error}') from None
    controls, inexact = 'poses', None
    if cmd_topics:
        by_step: list[dict[int, np.ndarray]] = [{} for _ in names]
        for got, steps_of in zip(commanded, by_step):
            for stamp, u in got:      # the first valid command of a step (as the simulator)
                steps_of.setdefault(units.step_of_ns(stamp - start_ns), u)
        u, controls, inexact = _applied_controls(scenario, custom.get(CUSTOM_MODE), trajectory,
                                                 by_step)
        trajectory = Trajectory(t=trajectory.t, x=trajectory.x, u=u, names=trajectory.names)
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
                     filter_counts=filter_counts, filter_active=active, start_ns=start_ns,
                     missing=_missing(custom),
                     pose_timing=timing, controls=controls, cost_inexact=inexact,
                     flight_status=last_status)


def _windy(scenario: Scenario) -> bool:
    """Tell whether the scenario has unknown wind (gusts of some intensity, or a field)."""
    wind = scenario.wind
    return wind is not None and (wind.field is not None or (
        wind.gusts is not None and wind.gusts.intensity > 0))


def _plain(scenario: Scenario) -> bool:
    """Tell whether the members are x' = u exactly (kinematic, no dynamics, no unknown wind)."""
    return (scenario.flight.backend == 'kinematic' and is_trivial(scenario.dynamics)
            and not _windy(scenario))


def _command(units: Units, raw: bytes) -> tuple[int, np.ndarray] | None:
    """Return (stamp ns, u) of a /<member>/cmd_vel the simulator would apply (else None)."""
    from team_control.contract.cdr import twist_stamped_linear

    try:
        stamp_ns, frame, linear = twist_stamped_linear(raw)
    except (ValueError, UnicodeDecodeError):
        return None
    u = units.control_of(linear)      # the simulator's own conversion: the same bits
    return (stamp_ns, u) if frame == WORLD_FRAME and np.all(np.isfinite(u)) else None


def _applied_controls(scenario: Scenario, mode: str | None, trajectory: Trajectory,
                      commands: list[dict[int, np.ndarray]]
                      ) -> tuple[np.ndarray, str, str | None]:
    """
    Return (u, how, why not exact) of a flight whose members are not x' = u.

    ``commands``: per member, step → the first valid /<member>/cmd_vel stamped on it.
    Lockstep: the simulator applied exactly these, so u is them ('cmd_vel', exact). Else
    (realtime, external, or a lockstep bag missing a command) u is recovered from the
    poses by the step map (:func:`recover_controls`), exact only as it says.
    """
    steps = trajectory.steps
    lost = None
    if mode == 'lockstep':
        lost = next(((name, k) for k in range(steps)
                     for name, got in zip(scenario.names, commands) if k not in got), None)
        if lost is None:
            u = np.array([[got[k] for got in commands] for k in range(steps)])
            return u.reshape(trajectory.u.shape), 'cmd_vel', None
    u, why = recover_controls(scenario, trajectory.t, trajectory.x)
    if why is not None:
        if lost is not None:
            why = (f'lockstep bag without /{lost[0]}/cmd_vel for step {lost[1]}, so the '
                   f'controls come from the poses, and {why}')
        elif mode == 'realtime':
            why = ('realtime: the simulator holds the last command (zero after its timeout), '
                   'so /<member>/cmd_vel is not what it applied; the controls come from the '
                   f'poses, and {why}')
        else:
            why = (f'{mode or "unknown"} mode: what the members applied is not recorded; '
                   f'the controls come from the poses, and {why}')
    return u, 'step map', why


def recover_controls(scenario: Scenario, grid: np.ndarray, x: np.ndarray
                     ) -> tuple[np.ndarray, str | None]:
    """
    Return the controls that move the poses ``x`` (steps + 1, m, n) by the model's step map.

    x_{k+1} = φ(h_k) x_k + Γ(h_k) u_k + δ_k (docs/math.md §6; A = 0, B = I, w0 = 0
    without ``dynamics``), so u_k = Γ(h_k)⁺ (x_{k+1} − φ(h_k) x_k − δ_k) (least squares
    when Γ is singular). Also returns why these are not the controls applied (None when
    they are): unknown wind moved the members too, Γ is singular (B is), or the backend
    is not the linear model (``mujoco``).
    """
    n = x.shape[-1]
    dynamics = scenario.dynamics
    if dynamics is None or is_trivial(dynamics):
        dynamics = Dynamics(A=np.zeros((n, n)), B=np.eye(n), w0_times=np.zeros(1),
                            w0_values=np.zeros((1, n)))
    model = LinearModel(dynamics)
    h = np.diff(grid)
    phi, gamma = model.step_maps(h)
    rest = (x[1:] - np.einsum('kab,kib->kia', phi, x[:-1])
            - model.drifts(grid)[:, None, :])
    u: np.ndarray = np.einsum('kab,kib->kia', np.linalg.pinv(gamma), rest)
    why = []
    if scenario.flight.backend != 'kinematic':
        why.append(f'the {scenario.flight.backend} backend does not move the members by the '
                   'linear model')
    if _windy(scenario):
        why.append('the unknown wind moved the members too (its part of X_{k+1} is not '
                   'G U_k)')
    if np.linalg.cond(gamma).max(initial=0.0) > SINGULAR:
        why.append('G = Γ(h) is singular (B is): the step map does not determine U '
                   '(least-squares controls)')
    return u, ('; '.join(why) + ': J is not exact') if why else None


SINGULAR = 1e10
"""cond(Γ(h)) above which the step map is taken not to determine the controls."""


def _missing(custom: dict[str, str]) -> dict[str, list[list[int]]]:
    """Return the recorder's check at close (custom data ``team_control.missing``; {})."""
    try:
        missing = json.loads(custom.get(CUSTOM_MISSING, '{}'))
    except ValueError:
        raise FlightBagError(f'bad custom data {CUSTOM_MISSING}: not JSON') from None
    if not isinstance(missing, dict):
        raise FlightBagError(f'bad custom data {CUSTOM_MISSING}: not a mapping')
    return missing


def _flight_start(starts: list[tuple[str, int]], plan_id: str | None) -> int:
    """Return S: the last /team/flight_start of the plan flown (any, if none is; 0: none)."""
    mine = [stamp for frame, stamp in starts if frame == plan_id]
    if mine:
        return mine[-1]
    return starts[-1][1] if starts else 0


def _positions(units: Units, samples: list[list[tuple[int, np.ndarray]]],
               start_ns: int) -> tuple[list[dict[int, np.ndarray]], str]:
    """
    Return each member's position by step, and 'grid' or 'resampled' (module docstring).

    On the grid (every stamp from S on within 1 µs of some S + τ_k) a step keeps its first
    pose; otherwise every member is interpolated at the steps within its first and last
    pose. The simulator stamps no pose before S, save those of a start it moved (a member
    that answered step 0 after S: a new S, step 0 again): on the grid they are left out.
    """
    def on_grid(stamp: int) -> bool:
        step = units.step_of_ns(stamp - start_ns)
        return abs(stamp - start_ns - units.stamp_ns(step)) <= 1000

    flown = [[(stamp, x) for stamp, x in got if stamp >= start_ns - 1000] for got in samples]
    if all(on_grid(stamp) for got in flown for stamp, _ in got):
        positions: list[dict[int, np.ndarray]] = [{} for _ in samples]
        for got, by_step in zip(flown, positions):
            for stamp, x in got:
                by_step.setdefault(units.step_of_ns(stamp - start_ns), x)
        return positions, 'grid'
    grid_ns = start_ns + np.array([units.stamp_ns(k) for k in range(units.steps + 1)])
    positions = []
    for got in samples:
        by_step = {}
        if got:
            got = sorted(got, key=lambda sample: sample[0])
            t = np.array([stamp for stamp, _ in got], dtype=float)
            x = np.array([x for _, x in got])
            inside = np.flatnonzero((grid_ns >= t[0]) & (grid_ns <= t[-1]))
            for k in inside:
                by_step[int(k)] = np.array([np.interp(float(grid_ns[k]), t, x[:, a])
                                            for a in range(x.shape[1])])
        positions.append(by_step)
    return positions, 'resampled'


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
    from team_control.numerics.evaluation.metrics import run_metrics
    from team_control.numerics.plan import make_plan, plan_id
    from team_control.numerics.tube.build import build_tube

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
                          flight.plan_id or pid, flight.filter_counts, flight.cost_inexact)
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
    metrics['missing_steps'] = {topic: sum(b - a + 1 for a, b in runs)
                                for topic, runs in flight.missing.items()}
    if flight.simulator:
        metrics['simulator'] = dict(flight.simulator)
    if scenario.lead_points:
        metrics.update(_tracking(flight))
    return metrics


def _tracking(flight: FlightBag) -> dict[str, Any]:
    """
    Return ``max_tracking_error`` and ``tracking_bound`` of a flight of lagging vehicles.

    What each member's controller measured of its own vehicle (its last /diagnostics:
    ``vehicle.tracking_error``, max τ_i|v_i| over the velocities it received, and
    ``vehicle.tracking_bound``, the lag_i its filter allowed for; docs/safety.md §6), in
    plan units; None for a member whose controller said nothing.
    """
    errors, bounds = [], []
    for name in flight.scenario.names:
        values = flight.controllers.get(name, {})
        error, bound = values.get('vehicle.tracking_error'), values.get('vehicle.tracking_bound')
        errors.append(None if error is None else float(error))
        bounds.append(None if bound is None else float(bound))
    seen = [e for e in errors if e is not None]
    return {'max_tracking_error': max(seen) if seen else None, 'tracking_bound': bounds}
