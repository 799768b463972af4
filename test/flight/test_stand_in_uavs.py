"""
Flying UAVs that are not the package's simulator: the start, the stop, hover, lost tracking.

The UAVs are :mod:`uav_stand_in` (written apart from the package: best-effort poses
stamped with the ROS clock at 50 Hz, cmd_vel held from its arrival for at most
``command_timeout`` — then zero velocity, as a driver's setpoint timeout — paths
integrated exactly). The controllers are given the same ``command_timeout`` (``fly``'s
default: HOLD_PERIODS control periods).
The planner and the controllers are the executables' node classes in one process
(team_control.testing), and, in the last test, the colcon-installed executables
started by ``team-control fly --external``.

Scenario: paper_fig1 (its safety filter on: γ = 0.05, max_speed 3) with 200 steps of
20 ms (time_scale 4: a 4 s flight, 10 m per plan unit).
"""

from __future__ import annotations

from contextlib import contextmanager
import json
import time

import numpy as np
import pytest
from rclpy.node import Node
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from support.flights import start_cli, stop_process
from support.scenario_files import scenario_copy
from support.uav_stand_in import POSE_RATE, UavStandIn
from team_control.flight.fly import HOLD_PERIODS
from team_control.numerics.closed_loop import simulate_plan
from team_control.numerics.plan import make_plan
from team_control.ros import topics
from team_control.scenario_loader import load_scenario
from team_control.testing import team_flight

pytestmark = [pytest.mark.ros, pytest.mark.realtime]
"""Every flight here is of stand-in UAVs on the wall clock."""

STEPS = 200
TIME_SCALE = 4.0
FLIGHT_S = TIME_SCALE * 1.0
PERIOD_S = FLIGHT_S / STEPS
COMMAND_TIMEOUT = HOLD_PERIODS * PERIOD_S
"""Seconds the stand-ins hold a command at most (and the controllers allow for): fly's
default, 3 periods of 20 ms."""
TERMINAL_TOLERANCE = 0.01
"""
Plan units (10 m each) between the stand-ins' terminal positions and ``simulate``'s, LQ alone.

A realtime flight is the sampled-data loop with every command late by the pose age and the
latency (a few ms of 20 ms steps), and on a starved machine some steps skipped (the
controller commands the step due); the feedback corrects most of it: measured 0.003 idle,
0.004 with two busy processes on the two cores.
"""

AGE_PERIODS = (1.0, 2.0, 4.0)
"""
Pose ages (control periods) of the offline references of the filtered flights.

With the filter, paper_fig1 is a jam (the filter acts on most member-steps) whose outcome
depends on how old the poses the filters allow for are, and on when each member switches: a
realtime controller runs the lead-point filter of docs/safety.md §6 (asynchronous
switching, the hold of the command timeout, each pose's actual age), which for kinematic
vehicles is numerics/vehicle_loop.py with ``pose_latency`` the age and the same timeout.
Offline, with phases drawn at random and the hold of one period, ages of 1, 4 and 8 periods
end with largest terminal errors of 0.26, 0.61 and 0.62, and 12 periods freezes the team
(1.33); the hold of 3 periods takes the first to 0.285. Terminal positions are then no
reference: the team's largest terminal error must be no worse than the largest of the
offline runs over these ages and the largest age the flight's filters actually allowed for
(a loaded machine makes poses older). A team that does not arrive is far above it (at the
start: 1.46). ARRIVAL_SLACK on top: late ticks on a loaded machine change the jam's outcome
too (seen: 0.63 against 0.605).
"""

ARRIVAL_SLACK = 0.05
"""Plan units allowed above the worst offline run (AGE_PERIODS)."""

POSE_PERIOD = 1.0 / POSE_RATE
"""Seconds between the stand-ins' rounds of poses (UavStandIn's default rate)."""

MIN_COMMANDED = 0.7
"""
Share of the steps with a pose that each member's commands must cover.

A realtime controller commands step k when a pose stamped in [S + τ_k, S + τ_k+1) comes
in (or its tick finds the step due): on a starved machine the stand-ins publish late and
skip rounds, and then the controllers cannot command those steps either. So the steps
that count are those in which the stand-ins published (idle: all 200; two test suites on
two cores: 89 commanded of 200). Seen: every step with a pose commanded, idle and loaded;
0.75–0.80 of them with a load average of 10 on the two cores (helpers' benches beside the
suite); a controller that stops commanding, or stamps for the wrong steps, covers far fewer.
"""


def resample_bounds(pose_stamps_ns: list[int], times_s: np.ndarray, speed: float) -> np.ndarray:
    """
    Return, per step, how far the bag's resampled pose may be from the stand-ins' path.

    The bag interpolates each member's poses linearly at S + τ_k; the stand-ins' poses are
    exactly where they were at their stamps (uav_stand_in), and their paths are straight
    between commands, at speeds up to r = ``speed`` [plan units per unit plan time]. The
    linear interpolant of such a path over a gap Δt between two poses is off by at most
    (2r/time_scale)·Δt/4 (the velocity's range inside the ball, times Δt/4). Δt_k is the gap
    between the poses around S + τ_k, as published: 20 ms on time (0.0075 plan units), more
    where a loaded machine published late. A resampling shifted by one control step is
    ~0.015 off where they fly fast.
    """
    stamps = np.asarray(sorted(pose_stamps_ns), dtype=float) / 1e9
    after = np.clip(np.searchsorted(stamps, times_s), 1, len(stamps) - 1)
    gaps = stamps[after] - stamps[after - 1]
    return speed * gaps / (2.0 * TIME_SCALE) + 1e-9


def terminal_gap(sc, terminal: np.ndarray) -> float:
    """Return max |Δ| between the LQ-alone flight's terminal positions and ``simulate``'s."""
    reference = simulate_plan(make_plan(sc)).trajectory.x[-1]
    return float(np.abs(terminal - reference).max())


def worst_offline_error(sc, max_age: float) -> float:
    """
    Return the largest terminal error |x_i(θ) − target_i| of the offline runs (AGE_PERIODS).

    ``max_age`` [plan time] the largest age the flight's filters allowed for: run too. Each
    age with the default phases and two drawn at random (seeded), and the controllers'
    hold: vehicles that brake at COMMAND_TIMEOUT, rows that allow for it.
    """
    from dataclasses import replace

    from team_control.numerics.vehicle_loop import simulate_vehicles
    from team_control.scenario import Vehicle

    h = sc.horizon.dt
    ages = sorted({*(k * h for k in AGE_PERIODS), float(max_age)})
    rng = np.random.default_rng(7)
    worst = 0.0
    for age in ages:
        vehicle = Vehicle(pose_latency=age * sc.flight.time_scale)
        plan = make_plan(replace(sc, members=tuple(replace(member, vehicle=vehicle)
                                                   for member in sc.members)))
        for phase in (None, rng.uniform(0, h, sc.m), rng.uniform(0, h, sc.m)):
            x = simulate_vehicles(plan, phase=phase,
                                  timeout=COMMAND_TIMEOUT / sc.flight.time_scale).trajectory.x[-1]
            worst = max(worst, float(np.linalg.norm(x - sc.targets, axis=1).max()))
    return worst


APART = 1.0
"""
Share of γ the stand-ins' true closest approach must keep with the filter: all of it.

The realtime controllers run the lead-point filter (docs/safety.md §6), whose rows hold
eqs 13 for the TRUE positions whatever instants each member switches at, with each pose's
actual age and the longest hold the stand-in applies (its command timeout: a late or
missing tick is covered until the stand-in brakes on its own); the stand-ins apply each
command when it arrives, on their own clocks (a latency of ~1 ms, not declared: within
the rows' room). So a starved machine (late holds) needs no allowance any more: seen
0.145-0.172 with a load average of 16 on the two cores, 0-7 commands per flight not
replaced in time, and a controller paused for 25 periods. Before
the rows allowed for the timeout (and the stand-ins had none), seen 0.072-0.095 (γ 0.05)
idle, and 0.036 and once 0.0016 on a starved machine; the LQ alone 1.2e-4.
"""


def assert_separated(sc, separation: float, late_holds: int) -> None:
    """Assert the stand-ins' true closest approach is at least APART·γ (see APART)."""
    print(f"min separation on the stand-ins' paths {separation:.4g} (γ = {sc.min_separation}); "
          f'commands not replaced within the timeout (the stand-in braked): {late_holds}')
    assert separation >= APART * sc.min_separation


def assert_arrives(sc, terminal: np.ndarray, safety: str, max_age: float = 0.0,
                   starved: bool = False) -> None:
    """
    Assert the terminal positions are simulate's (LQ alone), or as good as offline (filter).

    ``max_age`` [plan time]: the largest pose age the flight's filters allowed for;
    ``starved``: the machine skipped rounds of poses (more than the one at an edge of
    the flight) or ticked late (then twice the tolerance: seen 0.014 with 137 of 200
    rounds published, load 5 on two cores, and 0.0109 with 196 of 200 in a CI run).
    """
    scale = 2.0 if starved else 1.0
    if safety == 'none':
        error = terminal_gap(sc, terminal)
        print(f'terminal positions vs simulate: max |Δ| = {error:.3g} plan units '
              f'(tolerance {scale * TERMINAL_TOLERANCE})')
        assert error <= scale * TERMINAL_TOLERANCE
        return
    errors = np.linalg.norm(terminal - sc.targets, axis=1)
    worst = worst_offline_error(sc, max_age)
    print(f'terminal errors {np.round(errors, 3)}; the largest offline over ages {AGE_PERIODS} '
          f"periods and {max_age / sc.horizon.dt:.2f} (the flight's largest): {worst:.3f}")
    assert errors.max() <= worst + scale * ARRIVAL_SLACK


def scenario(tmp_path, safety: str = 'barrier'):
    """Return the paper_fig1 copy of the module docstring (``safety='none'``: the LQ alone)."""
    return scenario_copy(tmp_path, 'paper_fig1.yaml', steps=STEPS, time_scale=TIME_SCALE,
                         **({'safety': {'filter': 'none'}} if safety == 'none' else {}))


def starts_m(path) -> dict[str, np.ndarray]:
    """Every member's start in metres (z = the flight altitude)."""
    sc = load_scenario(path)
    scale, z = sc.flight.length_scale, sc.flight.altitude
    return {name: np.array([*(scale * sc.starts[i]), z]) for i, name in enumerate(sc.names)}


class Caller(Node):
    """Calls /team/start and /team/stop as a user would (``ros2 service call``)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('caller', **kwargs)
        self.clients_ = {which: self.create_client(Trigger, f'/team/{which}')
                         for which in ('start', 'stop')}
        self.start_pub = self.create_publisher(Header, topics.FLIGHT_START, topics.LATCHED)

    def call(self, flight, which: str) -> Trigger.Response:
        client = self.clients_[which]
        assert flight.spin_until(client.service_is_ready, timeout=10)
        future = client.call_async(Trigger.Request())
        assert flight.spin_until(future.done, timeout=10)
        return future.result()


def team(tmp_path, path, **controller):
    """Planner and a realtime controller per member, poses as drivers publish them."""
    flight_cm = team_flight(path, start=False)
    flight = flight_cm.__enter__()
    planner = flight.start_planner()
    for name in planner.plan.scenario.names:
        flight.start_controller(name, lockstep=False, pose_source='members',
                                pose_qos='sensor_data',
                                **{'command_timeout': COMMAND_TIMEOUT, **controller})
    return flight_cm, flight, planner


def plan_units(path, x_m: np.ndarray) -> np.ndarray:
    """Metres (..., 3) to plan units (..., 2)."""
    return x_m[..., :2] / load_scenario(path).flight.length_scale


def pairwise_min(x: np.ndarray) -> float:
    """Return the minimum over samples and pairs of |x_i − x_j|, x (k, m, n)."""
    d = x[:, :, None, :] - x[:, None, :, :]
    dist = np.sqrt((d ** 2).sum(-1))
    m = x.shape[1]
    return float(dist[:, np.triu_indices(m, 1)[0], np.triu_indices(m, 1)[1]].min())


def at(t: np.ndarray, x: np.ndarray, when: float) -> np.ndarray:
    """Linear interpolation of the path x (k, m, n) at wall time ``when``."""
    return np.stack([[np.interp(when, t, x[:, i, a]) for a in range(x.shape[2])]
                     for i in range(x.shape[1])])


def posed_steps(pose_stamps_ns: list[int], start_ns: int, period_ns: float) -> set[int]:
    """Return the steps 0 … STEPS−1 in which the stand-ins published a round of poses."""
    steps = {int((stamp - start_ns) // period_ns) for stamp in pose_stamps_ns}
    return {k for k in steps if 0 <= k < STEPS}


def commanded_steps(commands, start_ns: int, period_ns: float) -> set[int]:
    """Return the steps 0 … STEPS−1 for which a command stamped S + τ_k arrived."""
    steps = {int(round((stamp - start_ns) / period_ns)) for stamp, _, _ in commands}
    return {k for k in steps if 0 <= k < STEPS}


@pytest.mark.parametrize('safety', ['none', 'barrier'])
def test_stand_in_team_flies_hovers_and_stops(tmp_path, safety):
    """
    Started by /team/start, the team flies the stand-ins as ``simulate`` flies the plan.

    Every member is commanded on most steps with poses; the terminal positions are within
    TERMINAL_TOLERANCE of simulate's; the stand-ins' own paths (200 Hz) keep γ; after the
    horizon the controllers keep sending zero velocity (hover) and the stand-ins stay put;
    /team/stop makes every command zero from then on. The LQ alone (``safety: none``)
    collapses the team (docs/paper-notes.md §9): γ is checked with the filter only.
    """
    path = scenario(tmp_path, safety)
    cm, flight, planner = team(tmp_path, path)
    try:
        stand_in = flight.add(UavStandIn(starts_m(path), context=flight.context,
                                         timeout=COMMAND_TIMEOUT))
        caller = flight.add(Caller(context=flight.context))
        names = planner.plan.scenario.names
        # the controllers see the poses before the start and do not command
        flight.spin_until(lambda: False, timeout=1.0)
        assert all(not stand_in.commands(name) for name in names)
        response = caller.call(flight, 'start')
        assert response.success, response.message
        start_ns = planner.start_ns
        assert flight.spin_until(lambda: all(c.core.start_ns == start_ns
                                             for c in flight.controllers.values()), 5)
        end_wall = start_ns / 1e9 + FLIGHT_S
        flight.spin_until(lambda: time.time() > end_wall + 1.0, timeout=FLIGHT_S + 10)
        hover_until = time.time()
        response = caller.call(flight, 'stop')
        assert response.success
        stopped_wall = time.time()
        flight.spin_until(lambda: False, timeout=0.5)
        t, x_m = stand_in.paths()
        published = stand_in.published()
        statuses = dict(flight.controllers)
        max_age = max(c.core.stats.max_margin for c in statuses.values())
    finally:
        cm.__exit__(None, None, None)

    sc = load_scenario(path)
    period_ns = TIME_SCALE * sc.horizon.dt * 1e9
    for name in names:
        got = commanded_steps(stand_in.commands(name), start_ns, period_ns)
        posed = posed_steps(published, start_ns, period_ns)
        print(f'{name}: commanded on {len(got)}/{STEPS} steps, {len(posed)} with poses')
        assert len(got & posed) >= MIN_COMMANDED * len(posed) and len(posed) >= STEPS / 4
    x = plan_units(path, x_m)
    starved = (len(posed_steps(published, start_ns, period_ns)) < STEPS - 1
               or any(c.core.stats.late_holds for c in statuses.values()))
    assert_arrives(sc, at(t, x, end_wall), safety, max_age, starved)
    flying = (t >= start_ns / 1e9) & (t <= stopped_wall)
    separation = pairwise_min(x[flying])
    if safety == 'barrier':
        assert_separated(sc, separation, sum(c.core.stats.late_holds for c in statuses.values()))
    else:
        print(f"min separation on the stand-ins' paths {separation:.4g} (the LQ alone)")
    # hover: zero velocity commands stamped after the horizon, still coming, and nobody
    # moves once the last nonzero command (late on a starved machine) is over: replaced
    # by a zero, or braked COMMAND_TIMEOUT after it took effect, whichever comes first
    end_ns = start_ns + STEPS * period_ns
    settled = end_wall + 0.1
    for name in names:
        commands = stand_in.commands(name)
        after = [v for stamp, wall, v in commands if stamp >= end_ns and wall < hover_until]
        assert len(after) >= 0.5 / (period_ns / 1e9), f'{name}: no hover stream'
        assert all(np.all(v == 0.0) for v in after), f'{name}: a nonzero hover command'
        settled = max([settled] + [wall + COMMAND_TIMEOUT + 0.005 for _, wall, v in commands
                                   if np.any(v != 0.0)])
    assert settled < hover_until - 0.5, (settled - end_wall, hover_until - end_wall)
    hovering = (t > settled) & (t < hover_until)
    assert np.ptp(x[hovering], axis=0).max() < 1e-12
    # stop: only zeros after it, the controllers say so
    for name in names:
        late = [v for _, wall, v in stand_in.commands(name) if wall > stopped_wall + 0.05]
        assert late and all(np.all(v == 0.0) for v in late)
        assert statuses[name].core.stopped


@pytest.mark.parametrize('safety', ['none', 'barrier'])
def test_lost_member_commands_zero_and_the_others_keep_gamma(tmp_path, safety):
    """
    One stand-in stops publishing poses mid-flight (its driver fails, it keeps flying).

    After lost_timeout its own controller commands zero velocity; the other controllers
    mark it lost (diagnostics) and keep γ from it, inflated by r_j times its age; the
    stand-ins' true paths keep γ (with the filter; the LQ alone collapses the team, and
    there the zero command is the controller's own doing, not the filter's empty set).
    """
    path = scenario(tmp_path, safety)
    lost_timeout = 0.3
    cm, flight, planner = team(tmp_path, path, lost_timeout=lost_timeout)
    try:
        stand_in = flight.add(UavStandIn(starts_m(path), context=flight.context,
                                         timeout=COMMAND_TIMEOUT))
        caller = flight.add(Caller(context=flight.context))
        flight.spin_until(lambda: False, timeout=0.5)
        assert caller.call(flight, 'start').success
        start_ns = planner.start_ns
        lost_at = start_ns / 1e9 + 0.4 * FLIGHT_S
        flight.spin_until(lambda: time.time() > lost_at, timeout=10)
        stand_in.silence('uav2')
        silenced = time.time()
        flight.spin_until(lambda: time.time() > start_ns / 1e9 + FLIGHT_S + 0.5, timeout=10)
        controllers = dict(flight.controllers)
        for controller in controllers.values():
            controller.publish_diagnostics()
        lost = {name: list(c.core.lost) for name, c in controllers.items()}
        late_holds = sum(c.core.stats.late_holds for c in controllers.values())
        t, x_m = stand_in.paths()
        commands = {name: stand_in.commands(name) for name in controllers}
    finally:
        cm.__exit__(None, None, None)
    sc = load_scenario(path)
    index = sc.names.index('uav2')
    assert all(flags[index] for flags in lost.values()), lost
    # its controller's switch to zero for good, by arrival: after its last moving command
    # only zeros, and that within a second of lost_timeout (a loaded machine makes it late:
    # the controller watches at its ticks, and commands queue); with the LQ alone (never
    # exactly zero in flight) not before lost_timeout either (the filter may stop a member)
    after = [(wall, v) for _, wall, v in commands['uav2'] if wall > silenced]
    moving = [j for j, (_, v) in enumerate(after) if np.any(v != 0.0)]
    first = moving[-1] + 1 if moving else 0
    assert first < len(after), 'uav2 never commanded zero'
    switched = after[first][0] - silenced
    print(f'uav2 commanded zero for good {switched:.3f} s after its poses stopped '
          f'(lost_timeout {lost_timeout} s)')
    assert switched <= lost_timeout + 1.0
    if safety == 'none':
        assert switched >= lost_timeout - POSE_PERIOD
    x = plan_units(path, x_m)
    flying = t >= start_ns / 1e9
    separation = pairwise_min(x[flying])
    print(f'with uav2 lost ({safety}):')
    if safety == 'barrier':
        assert_separated(sc, separation, late_holds)
    else:
        print(f"min separation on the stand-ins' paths {separation:.4g} (the LQ alone)")


def test_start_and_stop_edge_cases(tmp_path):
    """
    The documented outcomes (docs/real-uavs.md, "Flying real UAVs").

    * a start before the controllers have the plan: they keep it and obey it when the
      plan comes; a start for another plan id is refused (counted, logged);
    * a second start: refused (``success: false``), the first start stands;
    * a stop before the start: accepted; the start after it is refused; the controllers
      send zero velocity only.
    """
    path = scenario(tmp_path)
    with team_flight(path, start=False) as flight:
        planner = flight.start_planner()
        caller = flight.add(Caller(context=flight.context))
        first = caller.call(flight, 'start')
        assert first.success, first.message
        second = caller.call(flight, 'start')
        assert not second.success and 'already starts' in second.message
        late = flight.start_controller('uav1', lockstep=False, pose_source='members')
        assert flight.spin_until(lambda: late.core.start_ns == planner.start_ns, timeout=10)
        # a start of another plan: refused, the plan's own start stands
        caller.start_pub.publish(Header(stamp=first_stamp(planner), frame_id='0123456789abcdef'))
        assert flight.spin_until(lambda: late.core.dropped['other_plan_start'] == 1, timeout=5)
        assert late.core.start_ns == planner.start_ns

    with team_flight(path, start=False) as flight:
        planner = flight.start_planner()
        caller = flight.add(Caller(context=flight.context))
        for name in planner.plan.scenario.names:
            flight.start_controller(name, lockstep=False, pose_source='members',
                                    pose_qos='sensor_data')
        stand_in = flight.add(UavStandIn(starts_m(path), context=flight.context,
                                         timeout=COMMAND_TIMEOUT))
        assert caller.call(flight, 'stop').success
        refused = caller.call(flight, 'start')
        assert not refused.success and 'stopped' in refused.message
        flight.spin_until(lambda: False, timeout=1.0)
        names = planner.plan.scenario.names
        assert all(c.core.stopped and c.core.start_ns is None for c in flight.controllers.values())
        for name in names:
            got = stand_in.commands(name)
            assert got and all(np.all(v == 0.0) for _, _, v in got)
        t, x = stand_in.paths()
        assert np.ptp(x, axis=0).max() == 0.0


def first_stamp(planner):
    """Return the planner's start as a builtin_interfaces/Time."""
    from team_control.ros.stamps import time_msg

    return time_msg(planner.start_ns)


def test_fly_external_flies_the_stand_ins(installed, tmp_path):
    """
    ``team-control fly --external --start-now``: the installed executables fly the stand-ins.

    fly waits for every member's pose, calls /team/start, records the bag (its off-grid
    poses resampled at the steps), stops the team after the horizon and writes the same
    outputs as a simulated flight.
    """
    path = scenario(tmp_path)
    out = tmp_path / 'ext'
    with external_flight(installed, tmp_path, path, timeout=COMMAND_TIMEOUT) as (stand_in, fly,
                                                                                 spin):
        status = fly_to_the_end(fly, spin, 120, 0.02)
        t, x_m = stand_in.paths()
        commands = {name: stand_in.commands(name) for name in stand_in.members}
        published = stand_in.published()
    text = (tmp_path / 'fly.log').read_text()
    print(text)
    assert status == 0, text
    assert 'poses of every member are in' in text
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['flight']['mode'] == 'external'
    start_ns = metrics['flight']['flight_start_ns']
    sc = load_scenario(path)
    period_ns = TIME_SCALE * sc.horizon.dt * 1e9
    for name, got in commands.items():
        posed = posed_steps(published, start_ns, period_ns)
        assert len(commanded_steps(got, start_ns, period_ns) & posed) >= MIN_COMMANDED * len(posed)
        assert len(posed) >= STEPS / 4
    x = plan_units(path, x_m)
    max_age = max(metrics['flight']['filter_max_age'].values())
    starved = (len(posed_steps(published, start_ns, period_ns)) < STEPS - 1
               or bool(metrics['flight'].get('filter_late_holds')))
    assert_arrives(sc, at(t, x, start_ns / 1e9 + FLIGHT_S), 'barrier', max_age, starved)
    separation = pairwise_min(x[t >= start_ns / 1e9])
    assert_separated(sc, separation, sum(metrics['flight'].get('filter_late_holds', {}).values()))
    # the bag: complete, resampled at the steps, the same end as the stand-ins' paths
    from team_control.records.bag import read_flight

    record = read_flight(out / 'bag')
    assert record.complete, record.problem
    assert record.pose_timing == 'resampled' and record.start_ns == start_ns
    # every step: the bag's resampled poses are where the stand-ins were at S + τ_k (their
    # own 200 Hz paths; a one-step shift would be ~0.01 off where they fly fast)
    stamps = start_ns / 1e9 + TIME_SCALE * (record.trajectory.t - sc.horizon.t0)
    gaps = np.array([np.abs(record.trajectory.x[k] - at(t, x, stamps[k])).max()
                     for k in range(len(stamps))])
    bounds = resample_bounds(published, stamps, float(sc.max_speeds.max()))
    print(f"bag (resampled) vs the stand-ins' own paths: max |Δ| = {gaps.max():.3g} (bound "
          f'{bounds[gaps.argmax()]:.3g} there; bounds {bounds.min():.3g}-{bounds.max():.3g})')
    assert np.all(gaps <= bounds)
    # the bag's own closest approach (its resampled poses): the stand-ins' true one, up to
    # the resampling of both members of the pair
    assert metrics['min_pairwise_distance'] >= separation - 2 * float(bounds.max())
    assert metrics['steps'] == STEPS


@contextmanager
def external_flight(installed, tmp_path, path, **stand_in_options):
    """
    Run ``fly PATH -o tmp_path/ext --external --start-now`` over stand-ins of its members.

    Yields (stand_in, fly process, spin_once); on leaving, stops fly and the stand-ins.
    ``stand_in_options`` go to :class:`UavStandIn` (lag, latency, timeout).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    stand_in = UavStandIn(starts_m(path), context=context, **stand_in_options)
    executor.add_node(stand_in)
    fly = start_cli(['fly', path, '-o', tmp_path / 'ext', '--external', '--start-now',
                     '--no-figures'], installed.env(), tmp_path / 'fly.log')
    try:
        yield stand_in, fly, executor.spin_once
    finally:
        stop_process(fly)
        executor.shutdown(timeout_sec=1.0)
        stand_in.destroy_node()
        context.try_shutdown()


def fly_to_the_end(fly, spin, seconds: float, step: float, each=None) -> int:
    """Spin the stand-ins (``step`` s at a time, then ``each()``) until fly exits; its status."""
    deadline = time.monotonic() + seconds
    while fly.poll() is None and time.monotonic() < deadline:
        spin(timeout_sec=step)
        if each is not None:
            each()
    return fly.wait(5)


def controller_pid(out, member: str, timeout: float = 60.0) -> int:
    """Return the process id of ``member``'s controller from fly's DIR/logs/pids.json."""
    path = out / 'logs' / 'pids.json'
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            return int(json.loads(path.read_text())['processes'][f'controller_{member}'])
        except (OSError, ValueError, KeyError):
            time.sleep(0.05)
    pytest.fail(f'{path} does not list controller_{member} after {timeout} s')


PAUSE_S = 0.5
"""Seconds the paused controller stops commanding: 25 periods, 8 command timeouts."""


def test_a_paused_controller_s_stand_in_brakes_and_gamma_holds(installed, tmp_path):
    """
    ``fly --external``: uav2's controller process is stopped (SIGSTOP) for PAUSE_S mid-flight.

    A starved machine, a crashed or cut-off controller as the vehicle sees it: no
    command comes. Its stand-in holds the last one COMMAND_TIMEOUT after it took effect,
    then brakes (zero velocity; kinematic: it stands still) until the controller, resumed
    (SIGCONT), commands again; the others fly on. The rows allow for that hold without
    having seen any lateness, so the true paths keep γ; the resumed controller counts the
    gap (``filter_late_holds``). With the stand-in's timeout removed (it flies its last
    command on) the guarantee is gone: that is the offline tests' planted case
    (test/numerics/safety/test_vehicle_bound.py), not repeated here.
    """
    import os
    import signal

    path = scenario(tmp_path)
    out = tmp_path / 'ext'
    paused = resumed = None
    with external_flight(installed, tmp_path, path, timeout=COMMAND_TIMEOUT) as (stand_in, fly,
                                                                                 spin):
        pid = controller_pid(out, 'uav2')

        def pause_and_resume() -> None:
            nonlocal paused, resumed
            if paused is None:
                moving = [wall for _, wall, v in stand_in.commands('uav2') if np.any(v != 0.0)]
                if moving and time.time() > moving[0] + 0.4 * FLIGHT_S:
                    os.killpg(pid, signal.SIGSTOP)
                    paused = time.time()
            elif resumed is None and time.time() > paused + PAUSE_S:
                os.killpg(pid, signal.SIGCONT)
                resumed = time.time()
        try:
            status = fly_to_the_end(fly, spin, 120, 0.01, pause_and_resume)
        finally:
            if paused is not None and resumed is None:
                os.killpg(pid, signal.SIGCONT)
        t, x_m = stand_in.paths()
        commands = stand_in.commands('uav2')
        brakes = stand_in.brakes('uav2')
        standstills = stand_in.standstills('uav2')
    text = (tmp_path / 'fly.log').read_text()
    assert status == 0, text
    assert paused is not None and resumed is not None
    metrics = json.loads((out / 'metrics.json').read_text())
    start_ns = metrics['flight']['flight_start_ns']
    # the stand-in braked in the pause, COMMAND_TIMEOUT after the last command it got
    # before it (commands already on their way may still come in just after SIGSTOP)
    before = [wall for _, wall, _ in commands if wall < paused + PAUSE_S]
    during = [b for b in brakes if paused <= b <= paused + PAUSE_S]
    into = [round(b - paused, 3) for b in during]
    print(f'uav2 paused {PAUSE_S} s; its stand-in braked {into} s into the pause (timeout '
          f'{COMMAND_TIMEOUT:g} s)')
    assert during, (brakes, paused)
    last = max(wall for wall in before if wall < during[0])
    assert during[0] - last == pytest.approx(COMMAND_TIMEOUT, abs=0.01)
    # it stood still from that brake until a command after the resume took effect (the
    # brake's own record: path samples need the test process awake through the pause)
    stood = [s for s in standstills if s[0] == during[0]]
    assert stood, (standstills, during)
    _, at_brake, released, at_release = stood[0]
    assert released >= resumed - 0.005, (released - paused, resumed - paused)
    assert np.array_equal(at_brake, at_release), (at_brake, at_release)
    x = plan_units(path, x_m)
    # γ on the true paths, however late the ticks
    sc = load_scenario(path)
    separation = pairwise_min(x[t >= start_ns / 1e9])
    late = metrics['flight'].get('filter_late_holds', {})
    assert_separated(sc, separation, sum(late.values()))
    assert late.get('uav2', 0) >= 1, late
    assert metrics['qp_failures'] == 0


LAGGING = [(0.1, 0.05, None), (0.5, 0.03, 4.0)]
"""(velocity lag [s], command latency [s], max acceleration [m/s²] or None) of the stand-ins."""


def lagging_scenario(tmp_path, lag: float, latency: float, accel: float | None):
    """paper_fig1 (200 steps of 50 ms, a 10 s flight) with the stand-ins' vehicle declared."""
    import yaml

    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=STEPS)
    data = yaml.safe_load(path.read_text())
    data['vehicle'] = {'velocity_time_constant': lag, 'command_latency': latency,
                       'pose_latency': 0.01, **({'max_acceleration': accel} if accel else {})}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def worst_offline_vehicles(sc, max_age: float) -> float:
    """
    Return the largest terminal error of the offline vehicle loop of ``sc`` (its block).

    Pose ages: the declared one and ``max_age`` [plan time], the largest the flight's
    filters allowed for; phases: the default and two drawn at random (seeded); the hold of
    fly's default command timeout (HOLD_PERIODS periods), as the controllers allow for.
    """
    from dataclasses import replace

    from team_control.numerics.vehicle_loop import simulate_vehicles

    rng = np.random.default_rng(11)
    worst = 0.0
    for age in sorted({sc.vehicles[0].pose_latency, max_age * sc.flight.time_scale}):
        members = tuple(replace(member, vehicle=replace(member.vehicle, pose_latency=age))
                        for member in sc.members)
        plan = make_plan(replace(sc, members=members))
        for phase in (None, *(rng.uniform(0, sc.horizon.dt, sc.m) for _ in range(2))):
            x = simulate_vehicles(plan, phase=phase,
                                  timeout=HOLD_PERIODS * sc.horizon.dt).trajectory.x[-1]
            worst = max(worst, float(np.linalg.norm(x - sc.targets, axis=1).max()))
    return worst


@pytest.mark.parametrize('lag, latency, accel', LAGGING, ids=['lag0.1-50ms', 'lag0.5-30ms-a4'])
def test_fly_external_keeps_gamma_for_lagging_late_stand_ins(installed, tmp_path, lag, latency,
                                                             accel):
    """
    Lagging vehicles in real time: the installed executables fly stand-ins that lag and wait.

    The stand-ins follow each command through a first-order velocity lag, apply it
    ``latency`` after it arrives, on their own clocks (asynchronously), and publish their
    true velocity; the scenario declares that vehicle. The true paths (the stand-ins' own
    exact flow, sampled at 200 Hz; between samples a pair closes at most 2 r · 2.5 ms)
    keep γ; no QP fails; every controller's own tracking error |x − p| = τ|v| stays
    within its bound (no WARN); the team ends as well as the offline vehicle loop
    (numerics/vehicle_loop.py) of the same block at the ages the flight saw, to 0.05 (a
    jam's outcome depends on the phases). The stand-ins brake 3 periods after a command
    took effect (fly's default command timeout, which the rows allow for). Seen: closest
    0.218-0.225 and 0.189-0.191 (γ 0.05), load average 16 on the two cores; terminal errors
    0.31/0.48/0.27 and 0.15/0.60/0.63 against at most 0.81 and 0.62 offline — the price
    of the bounds (the kinematic flight: 0.17/0.26/0.11).
    """
    path = lagging_scenario(tmp_path, lag, latency, accel)
    sc = load_scenario(path)
    out = tmp_path / 'ext'
    # fly's default command timeout: 3 periods of 50 ms, from when a command took effect
    timeout = HOLD_PERIODS * sc.flight.time_scale * sc.horizon.dt
    with external_flight(installed, tmp_path, path, lag=lag, latency=latency,
                         timeout=timeout) as (stand_in, fly, spin):
        status = fly_to_the_end(fly, spin, 180, 0.02)
        t, x_m = stand_in.paths()
    text = (tmp_path / 'fly.log').read_text()
    assert status == 0, text
    metrics = json.loads((out / 'metrics.json').read_text())
    start_ns = metrics['flight']['flight_start_ns']
    x = plan_units(path, x_m)
    flying = t >= start_ns / 1e9
    between = 2 * float(sc.max_speeds.max()) * (0.5 / 200.0) / sc.flight.time_scale
    separation = pairwise_min(x[flying]) - between
    late = sum(metrics['flight'].get('filter_late_holds', {}).values())
    print(f"closest on the stand-ins' true paths ≥ {separation:.4g} (γ {sc.min_separation}); "
          f'commands not replaced within the timeout (the stand-in braked): {late}')
    assert separation >= APART * sc.min_separation
    assert metrics['qp_failures'] == 0
    tracking = metrics['flight']['vehicle_tracking']
    print('tracking', tracking)
    assert set(tracking) == set(sc.names)
    assert all(v['outside'] == 0 and v['error'] <= v['bound'] * 1.05 + 1e-6
               for v in tracking.values())
    assert metrics['max_tracking_error'] <= max(metrics['tracking_bound']) * 1.05 + 1e-6
    from team_control.records.bag import read_flight

    counts = read_flight(out / 'bag').message_counts
    assert all(counts.get(f'/{name}/velocity', 0) > 0 for name in sc.names), counts
    max_age = max(metrics['flight']['filter_max_age'].values())
    errors = np.linalg.norm(at(t, x, start_ns / 1e9 + sc.flight.time_scale) - sc.targets, axis=1)
    worst = worst_offline_vehicles(sc, max_age)
    print(f'terminal errors {np.round(errors, 3)}; offline vehicle loop at most {worst:.3f}')
    assert errors.max() <= worst + (2.0 if late else 1.0) * ARRIVAL_SLACK
