"""
Vehicles that lag, wait and switch on their own clocks (docs/safety.md §6).

- the ``vehicle`` block and ``members[i].vehicle`` load, merge key by key and are
  validated (one line, exit 2 through the command line);
- the per-member bounds in plan units (numerics/safety/vehicle_bound.py) are the documented
  formulas; ``plan`` prints them in plan units and metres; a team whose enlarged γ does
  not fit is exit 2 with one line giving the numbers;
- the exact step map of the lag equals the matrix exponential of the linear system
  (scipy), and u = 0 stops the lead point (the braking fallback);
- a kinematic vehicle block (all zeros) flies bit for bit as no block;
- the head-on asynchronous counterexample (docs/safety.md §6): the filter of §2 on
  positions goes below γ on the true paths, the lead-point filter keeps γ; the same with
  a lag and with a latency (each of which the planted bugs of the report break);
- a seeded random property test: lags 0.1–0.5 s, latencies up to 50 ms, phases, m 2–8,
  2-D and 3-D; the exact minimum distance on the TRUE continuous paths is never below γ.
"""

from __future__ import annotations

import json
from pathlib import Path

from hypothesis import event, given, HealthCheck, Phase, settings, strategies as st
import numpy as np
import pytest
from scipy.linalg import expm

from team_control.cli import main
from team_control.errors import ScenarioConflict, ScenarioError
from team_control.numerics.closed_loop import simulate_plan
from team_control.numerics.plan import make_plan
from team_control.numerics.safety.vehicle_bound import member_bound, team_bounds
from team_control.numerics.vehicle_loop import (closest_approach_exact, closest_lead_approach,
                                                flow, phases, simulate_vehicles)
from team_control.scenario import Vehicle
from team_control.scenario_loader import scenario_from_dict
import yaml

CONFIG = Path(__file__).resolve().parents[3] / 'config'
H = 0.01
"""The control period of the head-on pair [plan time] (0.1 s at time_scale 10)."""


def fig1(**extra) -> dict:
    """Return paper_fig1 as a dict, with ``extra`` top-level keys."""
    data = yaml.safe_load((CONFIG / 'paper_fig1.yaml').read_text())
    data.update(extra)
    return data


def head_on(vehicle: dict | None, r: float = 2.0, gamma: float = 0.1, steps: int = 100) -> dict:
    """Return a head-on pair: each member's target is the other's start, a wide still tube."""
    data = {
        'name': 'head_on', 'dimension': 2,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': steps},
        'omega': 0.1, 'min_separation': gamma,
        'members': [{'name': 'a', 'start': [-0.5, 0.0], 'target': [0.5, 0.0], 'beta': 0.0},
                    {'name': 'b', 'start': [0.5, 0.0], 'target': [-0.5, 0.0], 'beta': 0.0}],
        'kappa': [[0, 0], [0, 0]],
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': [0.0, 0.0], 'shape': [[4.0, 0.0], [0.0, 4.0]]},
            {'t': 1.0, 'center': [0.0, 0.0], 'shape': [[4.0, 0.0], [0.0, 4.0]]}]},
        'safety': {'filter': 'barrier', 'max_speed': r, 'rate': 1.0, 'deadlock': 'none'},
        'flight': {'time_scale': 10.0, 'length_scale': 10.0},
    }
    if vehicle is not None:
        data['vehicle'] = vehicle
    return data


# --------------------------------------------------------------------------- the block

def test_block_and_member_override_merge_key_by_key():
    data = fig1(vehicle={'velocity_time_constant': 0.3, 'command_latency': 0.03,
                         'max_tracking_error': None})
    data['members'][1]['vehicle'] = {'velocity_time_constant': 0.1, 'max_acceleration': 5.0}
    sc = scenario_from_dict(data)
    assert sc.vehicle == Vehicle(velocity_time_constant=0.3, command_latency=0.03)
    assert sc.vehicles[0] == sc.vehicles[2] == sc.vehicle
    assert sc.vehicles[1] == Vehicle(velocity_time_constant=0.1, max_acceleration=5.0,
                                     command_latency=0.03)
    assert not sc.kinematic_vehicles


def test_a_member_block_alone_leaves_the_others_kinematic():
    data = fig1()
    data['members'][0]['vehicle'] = {'command_latency': 0.02}
    sc = scenario_from_dict(data)
    assert sc.vehicle is None
    assert sc.vehicles == (Vehicle(command_latency=0.02), Vehicle(), Vehicle())
    assert not sc.kinematic_vehicles


def test_no_block_is_kinematic():
    sc = scenario_from_dict(fig1())
    assert sc.vehicle is None and sc.kinematic_vehicles
    assert all(v == Vehicle() for v in sc.vehicles)
    zeros = scenario_from_dict(fig1(vehicle=dict.fromkeys(
        ('velocity_time_constant', 'command_latency', 'pose_latency', 'max_disturbance'), 0.0)))
    assert zeros.kinematic_vehicles


@pytest.mark.parametrize('where, value, message', [
    ('velocity_time_constant', -0.1, 'vehicle.velocity_time_constant: must be ≥ 0'),
    ('command_latency', '0.03', 'vehicle.command_latency: expected a finite number'),
    ('pose_latency', True, 'vehicle.pose_latency: expected a finite number'),
    ('max_acceleration', 0.0, 'vehicle.max_acceleration: must be > 0'),
    ('max_disturbance', float('nan'), 'vehicle.max_disturbance: expected a finite number'),
    ('max_tracking_eror', 0.1, 'vehicle.max_tracking_eror: unknown key (did you mean '
                               "'max_tracking_error'?)"),
])
def test_bad_values_are_one_line_naming_the_field(where, value, message):
    with pytest.raises(ScenarioError) as error:
        scenario_from_dict(fig1(vehicle={where: value}))
    assert str(error.value).startswith(message)
    assert '\n' not in str(error.value)


def test_member_override_is_checked_merged_with_its_own_path():
    data = fig1(vehicle={'max_acceleration': 4.0})
    with pytest.raises(ScenarioError, match=r'^vehicle\.max_acceleration: needs '
                                            r'velocity_time_constant > 0'):
        scenario_from_dict(data)
    data = fig1(vehicle={'velocity_time_constant': 0.2})
    data['members'][2]['vehicle'] = {'velocity_time_constant': 0.0, 'max_acceleration': 4.0}
    with pytest.raises(ScenarioError, match=r'^members\[2\]\.vehicle\.max_acceleration: '):
        scenario_from_dict(data)
    data['members'][2]['vehicle'] = {'pose_latency': -1}
    with pytest.raises(ScenarioError, match=r'^members\[2\]\.vehicle\.pose_latency: must be'):
        scenario_from_dict(data)


def test_bad_block_is_exit_2_one_line(tmp_path, capsys):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(fig1(vehicle={'command_latency': -0.01})))
    assert main(['plan', str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'vehicle.command_latency: must be ≥ 0' in err


# --------------------------------------------------------------------------- the bounds

def test_member_bound_formulas_in_plan_units():
    vehicle = Vehicle(velocity_time_constant=0.3, max_acceleration=6.0, command_latency=0.03,
                      pose_latency=0.01, max_disturbance=0.5)
    L, T, h, r = 10.0, 10.0, 0.01, 3.0
    b = member_bound(vehicle, r, h, L, T)
    tau = 0.03
    speed = min(r, 0.5 * 6.0 * T * T / L * tau)          # a_max τ / 2 in plan units
    w = 0.5 * T / L
    span = 0.001 + 0.003 + h
    assert b.tau == pytest.approx(tau) and b.speed == pytest.approx(speed)
    assert b.lag == pytest.approx(tau * (speed + w))
    assert b.drift == pytest.approx(w * span)
    assert b.hold == pytest.approx((speed + w) * span)
    assert b.rho == pytest.approx(b.lag + b.drift)
    assert b.bound == pytest.approx(b.rho + b.hold)
    measured = member_bound(Vehicle(velocity_time_constant=0.3, max_tracking_error=0.2),
                            r, h, L, T)
    assert measured.lag == pytest.approx(0.02) and measured.measured


def test_plan_prints_each_bound_in_plan_units_and_metres(tmp_path, capsys):
    path = tmp_path / 'v.yaml'
    path.write_text(yaml.safe_dump(fig1(vehicle={'velocity_time_constant': 0.25,
                                                 'command_latency': 0.03})))
    assert main(['plan', str(path)]) == 0
    out = capsys.readouterr().out
    for name in ('uav1', 'uav2', 'uav3'):
        line = next(line for line in out.splitlines() if line.strip().startswith(name + ':'))
        bound = team_bounds(scenario_from_dict(fig1(vehicle={
            'velocity_time_constant': 0.25, 'command_latency': 0.03})))[0].bound
        assert f'bound {bound:.4g} ({10 * bound:.3g} m)' in line
    assert 'starts apart (eq 13)     ok' in out


def test_a_team_that_no_longer_fits_is_exit_2_with_the_numbers(tmp_path, capsys):
    data = yaml.safe_load((CONFIG / 'crowded_swap.yaml').read_text())
    data['vehicle'] = {'velocity_time_constant': 0.4}
    path = tmp_path / 'crowded.yaml'
    path.write_text(yaml.safe_dump(data))
    assert main(['plan', str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert 'vehicle rho' in err and 'min_separation' in err


# --------------------------------------------------------------------------- the vehicle

def test_flow_is_the_matrix_exponential_of_the_lag():
    rng = np.random.default_rng(4)
    tau, s = 0.03, 0.017
    x0, v0, u = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    # z = [x, v, u]: x' = v, v' = (u − v)/τ, u' = 0
    M = np.zeros((9, 9))
    M[0:3, 3:6] = np.eye(3)
    M[3:6, 3:6] = -np.eye(3) / tau
    M[3:6, 6:9] = np.eye(3) / tau
    z = expm(M * s) @ np.concatenate([x0, v0, u])
    x, v = flow(x0, v0, u, tau, s)
    np.testing.assert_allclose(x, z[0:3], rtol=0, atol=1e-14)
    np.testing.assert_allclose(v, z[3:6], rtol=0, atol=1e-14)


def test_zero_command_stops_the_lead_point_and_x_brakes_towards_it():
    tau = 0.05
    x0, v0 = np.array([0.1, -0.2]), np.array([2.0, 1.0])
    p0 = x0 + tau * v0
    s = np.linspace(0.0, 0.5, 51)
    x, v = flow(x0, v0, np.zeros(2), tau, s)
    np.testing.assert_allclose(x + tau * v, np.broadcast_to(p0, x.shape), atol=1e-15)
    gap = np.linalg.norm(x - p0, axis=1)
    assert np.all(np.diff(gap) <= 0.0) and gap[0] == pytest.approx(tau * np.linalg.norm(v0))


def test_kinematic_vehicle_block_flies_bit_for_bit_as_no_block():
    plain = simulate_plan(make_plan(scenario_from_dict(fig1())))
    zeros = simulate_plan(make_plan(scenario_from_dict(fig1(vehicle={
        'velocity_time_constant': 0.0, 'command_latency': 0.0, 'pose_latency': 0.0}))))
    assert zeros.vehicles is None
    np.testing.assert_array_equal(plain.trajectory.x, zeros.trajectory.x)
    np.testing.assert_array_equal(plain.trajectory.u, zeros.trajectory.u)


def test_phases_are_deterministic_and_within_a_period():
    sc = scenario_from_dict(fig1())
    first, again = phases(sc), phases(sc)
    np.testing.assert_array_equal(first, again)
    assert np.all((first >= 0.0) & (first < sc.horizon.dt)) and len(set(first)) == sc.m


# --------------------------------------------------------------------------- counterexamples

def fly_head_on(vehicle: dict, old: bool, r: float = 2.0, steps: int = 100) -> float:
    """Return the closest approach / γ of the head-on pair, switching half a period apart."""
    sc = scenario_from_dict(head_on(vehicle, r=r, steps=steps))
    h = sc.horizon.dt
    run = simulate_vehicles(make_plan(sc), phase=np.array([0.0, 0.5 * h]), old_filter=old)
    assert run.filter_log is not None
    if not old:
        assert run.filter_log.counts().qp_failures == 0
    return closest_approach_exact(run)[0] / sc.min_separation


def test_asynchronous_head_on_breaks_the_old_filter_and_holds_with_the_new():
    """Poses 0.001 h old and declared so, commands half a period apart (docs/safety.md §6)."""
    vehicle = {'pose_latency': 0.001 * H * 10.0}        # 0.001 h in seconds
    old = fly_head_on(vehicle, old=True)
    assert old < 0.995          # measured 0.9923 (the notes: 0.984 on their pair)
    assert fly_head_on(vehicle, old=False) >= 1.0


def test_head_on_with_a_lag_holds():
    """A 0.5 s lag: the filter of §2 on positions comes to about 0.5 γ."""
    vehicle = {'velocity_time_constant': 0.5}
    assert fly_head_on(vehicle, old=True, r=0.5) < 0.9
    assert fly_head_on(vehicle, old=False, r=0.5) >= 1.0


def test_head_on_with_a_latency_holds():
    """50 ms command latency (two periods of 25 ms), no lag, switching half a period apart."""
    vehicle = {'command_latency': 0.05}
    assert fly_head_on(vehicle, old=True, r=1.0, steps=400) < 1.0
    assert fly_head_on(vehicle, old=False, r=1.0, steps=400) >= 1.0   # measured 1.058


def test_head_on_with_four_periods_of_latency_needs_it_in_both_places():
    """
    100 ms of latency (four periods of 25 ms): 1.066 γ; each half of the latency left out fails.

    The latency enters twice (numerics/safety/lead_team.py): the member's own prediction of its
    lead point at the instant its command takes effect, and δ_ij, how long the other member
    moves unseen. With a short latency either alone has room enough; here, measured, the
    own prediction left out comes to 0.976 γ and the latency left out of δ to 0.963 γ.
    """
    vehicle = {'command_latency': 0.1}
    assert fly_head_on(vehicle, old=False, r=1.0, steps=400) >= 1.0


# --------------------------------------------------------------------------- property

def random_team(rng: np.random.Generator, n: int, m: int, taus: list[float],
                latencies: list[float], pose: float, steps: int, swap: bool) -> dict:
    """
    Return a crossing team in a still ball: starts on a lattice, targets a permutation.

    With ``swap`` every target is the antipode of the start (head-on through the centre)
    and α = 1 (the filter's fastest approach); the lattice spacing leaves the lead points
    γ + ρ_i + ρ_j apart at the start (the team-fit check refuses less).
    """
    gamma = 0.05
    r = float(rng.uniform(0.8, 3.0))
    lag = max(taus) / 10.0 * r                  # τ [s] / time_scale · r
    spacing = 0.25 + 2.0 * lag + 0.05
    side = int(np.ceil(m ** (1.0 / n)))
    cells = np.array(np.meshgrid(*[np.arange(side)] * n, indexing='ij')).reshape(n, -1).T
    starts = (cells[rng.permutation(len(cells))[:m]] - 0.5 * (side - 1)) * spacing
    starts = starts + rng.uniform(-0.02, 0.02, starts.shape)
    targets = -starts if swap else -starts[rng.permutation(m)]
    radius = 0.5 * spacing * side + 0.5
    shape = (radius ** 2 * np.eye(n)).tolist()
    members = []
    for i in range(m):
        members.append({'name': f'uav{i + 1}', 'start': starts[i].tolist(),
                        'target': targets[i].tolist(), 'beta': 0.1,
                        'vehicle': {'velocity_time_constant': taus[i],
                                    'command_latency': latencies[i]}})
    return {
        'name': 'random_vehicles', 'dimension': n,
        'horizon': {'t0': 0.0, 'theta': 1.0, 'steps': steps},
        'omega': float(rng.uniform(0.05, 0.3)), 'min_separation': gamma,
        'members': members, 'kappa': np.zeros((m, m)).tolist(),
        'ellipsoid': {'mode': 'waypoints', 'knots': [
            {'t': 0.0, 'center': [0.0] * n, 'shape': shape},
            {'t': 1.0, 'center': [0.0] * n, 'shape': shape}]},
        'safety': {'filter': 'barrier', 'max_speed': r,
                   'rate': 1.0 if swap else float(rng.uniform(0.3, 1.0)),
                   'deadlock': str(rng.choice(['none', 'right_hand']))},
        'flight': {'time_scale': 10.0, 'length_scale': 10.0},
        'vehicle': {'pose_latency': pose},
    }


@settings(max_examples=20, deadline=None, derandomize=True,
          phases=[Phase.explicit, Phase.reuse, Phase.generate],      # a failure: no shrinking
          suppress_health_check=[HealthCheck.too_slow])
@given(n=st.sampled_from([2, 3]), m=st.integers(2, 8), seed=st.integers(0, 2 ** 32 - 1),
       steps=st.sampled_from([80, 250]), swap=st.booleans(), data=st.data())
def test_random_vehicles_never_come_closer_than_gamma(n, m, seed, steps, swap, data):
    """
    Lag 0.1–0.5 s, latency ≤ 50 ms, pose age ≤ 10 ms, any phases: ≥ γ on the true paths.

    Control periods of 125 ms and 40 ms (time_scale 10 s, 80 or 250 steps); a swap flies
    every member head-on through the centre, α = 1, neighbours half a period apart.
    """
    rng = np.random.default_rng(seed)
    taus = data.draw(st.lists(st.floats(0.1, 0.5), min_size=m, max_size=m))
    # a few values, 0 among them: a latency hides a missing hold term (the planted bug)
    latencies = data.draw(st.lists(st.sampled_from([0.0, 0.01, 0.03, 0.05]), min_size=m,
                                   max_size=m))
    pose = data.draw(st.sampled_from([0.0, 0.001, 0.01]))
    sc = scenario_from_dict(random_team(rng, n, m, taus, latencies, pose, steps, swap))
    h = sc.horizon.dt
    if swap:
        phase = (np.arange(m) % 2) * 0.5 * h
    else:
        phase = np.array(data.draw(st.lists(st.floats(0.0, 0.999), min_size=m, max_size=m))) * h
    run = simulate_vehicles(make_plan(sc), phase=phase)
    closest = closest_approach_exact(run)[0]
    assert closest >= sc.min_separation, (closest, sc.min_separation)
    bounds = team_bounds(sc)
    # the proof's own invariant, exact: lead points keep Γ_ij = γ + ρ_i + ρ_j
    rho = np.array([b.rho for b in bounds])
    need = sc.min_separation + rho[:, None] + rho[None, :]
    gap = closest_lead_approach(run, need)[0]
    assert gap >= 0.0, gap
    assert np.all(run.tracking_error() <= np.array([b.lag for b in bounds]) * (1 + 1e-12))


def test_simulate_writes_the_vehicle_metrics(tmp_path, capsys):
    path = tmp_path / 'lag.yaml'
    path.write_text(yaml.safe_dump(fig1(vehicle={'velocity_time_constant': 0.25})))
    assert main(['simulate', str(path), '-o', str(tmp_path / 'run'), '--no-figures']) == 0
    capsys.readouterr()
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    assert metrics['qp_failures'] == 0 and metrics['separation_ok']
    assert metrics['min_pairwise_distance'] >= 0.05               # measured 0.190
    assert metrics['tracking_bound'] == pytest.approx([0.075] * 3)
    assert 0.0 < metrics['max_tracking_error'] <= 0.075
    assert metrics['closed_loop_cost_exact'] is False


def flight_end(run) -> float:
    """Return the end of the last command's hold (after it the vehicles get u = 0)."""
    return max(float(times[-1]) for times in run.times)


@pytest.mark.parametrize('declared, holds', [(0.3, True), (0.0, False)])
def test_head_on_in_a_wind_pushing_them_together(declared, holds):
    """0.3 m/s of wind the controllers do not know pushes the pair together; lag 0.3 s."""
    sc = scenario_from_dict(head_on({'velocity_time_constant': 0.3, 'max_disturbance': declared},
                                    r=1.0))
    h = sc.horizon.dt
    w = 0.3                                       # 0.3 m/s = 0.3 plan units per unit plan time
    run = simulate_vehicles(make_plan(sc), phase=np.array([0.0, 0.5 * h]),
                            winds=np.array([[w, 0.0], [-w, 0.0]]))
    closest = closest_approach_exact(run, until=flight_end(run))[0] / sc.min_separation
    if holds:
        assert run.filter_log is not None and run.filter_log.counts().qp_failures == 0
        assert closest >= 1.0                     # measured 1.93
    else:
        assert closest < 0.5                      # they are pushed into each other


@settings(max_examples=10, deadline=None, derandomize=True,
          phases=[Phase.explicit, Phase.reuse, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow])
@given(n=st.sampled_from([2, 3]), m=st.integers(2, 8), seed=st.integers(0, 2 ** 32 - 1),
       steps=st.sampled_from([80, 250]), swap=st.booleans(), data=st.data())
def test_random_vehicles_in_a_declared_wind(n, m, seed, steps, swap, data):
    """
    A constant unknown wind per member within the declared max_disturbance (≤ 0.3 m/s).

    The proof covers flights whose QPs were all feasible (a push can make them infeasible,
    docs/safety.md §6): then lead points keep Γ_ij and members γ until the last hold ends.
    """
    rng = np.random.default_rng(seed)
    taus = data.draw(st.lists(st.floats(0.1, 0.5), min_size=m, max_size=m))
    latencies = data.draw(st.lists(st.sampled_from([0.0, 0.01, 0.03, 0.05]), min_size=m,
                                   max_size=m))
    team = random_team(rng, n, m, taus, latencies, 0.001, steps, swap)
    w_max = data.draw(st.floats(0.05, 0.3))
    team['vehicle']['max_disturbance'] = w_max
    sc = scenario_from_dict(team)
    h = sc.horizon.dt
    winds = rng.normal(size=(m, n))
    winds *= w_max * rng.uniform(0.5, 1.0, (m, 1)) / np.linalg.norm(winds, axis=1, keepdims=True)
    phase = (np.arange(m) % 2) * 0.5 * h if swap else rng.uniform(0.0, 1.0, m) * h
    run = simulate_vehicles(make_plan(sc), phase=phase, winds=winds)
    assert run.filter_log is not None
    if run.filter_log.counts().qp_failures:
        event('a QP infeasible under the push (braked, counted)')
        return
    rho = np.array([b.rho for b in team_bounds(sc)])
    need = sc.min_separation + rho[:, None] + rho[None, :]
    assert closest_lead_approach(run, need)[0] >= 0.0
    assert closest_approach_exact(run, until=flight_end(run))[0] >= sc.min_separation


def test_a_tube_too_tight_for_the_lagging_team_is_exit_2_with_the_numbers(tmp_path, capsys):
    """Starts far apart, a tube shrinking to radius 0.25: 4 points fit, lagging vehicles not."""
    data = head_on(None, r=3.0)
    data['members'] = [{'name': f'uav{i + 1}', 'start': start, 'target': [0.0, 0.0], 'beta': 1.0}
                       for i, start in enumerate([[0.5, 0.0], [-0.5, 0.0], [0.0, 0.5],
                                                  [0.0, -0.5]])]
    data['kappa'] = np.zeros((4, 4)).tolist()
    data['ellipsoid']['knots'][0]['shape'] = [[1.0, 0.0], [0.0, 1.0]]
    data['ellipsoid']['knots'][1]['shape'] = [[0.0625, 0.0], [0.0, 0.0625]]
    path = tmp_path / 'kinematic.yaml'
    path.write_text(yaml.safe_dump(data))
    assert main(['plan', str(path)]) == 0
    capsys.readouterr()
    data['vehicle'] = {'velocity_time_constant': 0.5}          # lag = 0.05 · 3 = 0.15
    path.write_text(yaml.safe_dump(data))
    assert main(['plan', str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert ('min_separation: 4 members at mutual distance 0.4 (gamma 0.1 + 2 x vehicle rho '
            '0.15, in the tube shrunk by 0.15) do not fit in the tube at t = 1') in err


def test_simulate_refuses_a_vehicle_block_with_a_kinematic_wind():
    """The kinematic vehicle loop has no unknown wind (mujoco flies a block with one)."""
    data = fig1(vehicle={'velocity_time_constant': 0.2},
                wind={'gusts': {'intensity': 0.2, 'correlation_time': 0.1, 'seed': 7}})
    plan = make_plan(scenario_from_dict(data))
    with pytest.raises(ScenarioConflict, match='^vehicle: simulate flies a vehicle block with '
                                               'flight.backend kinematic only without dynamics '
                                               'or wind blocks'):
        simulate_plan(plan)


def test_fly_refuses_vehicles_its_nodes_do_not_fly(tmp_path, capsys):
    """Simulated ``fly`` of a non-kinematic vehicle block: exit 2, one line, nothing started."""
    path = tmp_path / 'lagging.yaml'
    data = yaml.safe_load((CONFIG / 'paper_fig1.yaml').read_text())
    data['vehicle'] = {'velocity_time_constant': 0.3}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / 'out'
    status = main(['fly', str(path), '-o', str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1, err
    assert "vehicle: the kinematic simulator flies x' = u, not the vehicle" in err[0]
    assert '--external' in err[0]
    assert not out.exists()


# --------------------------------------------------------------------------- command timeout

def starved_head_on(vehicle: dict, r: float, steps: int, timeout: int, window: int,
                    starved: tuple[int, ...], hold: int | None = None,
                    holds_forever: bool = False, every: int = 2) -> np.ndarray:
    """
    Return the closest approach / γ of the head-on pair for every starvation start k0.

    The ``starved`` members' controllers miss ticks k0 … k0 + ``window`` − 1 (a starved
    machine, a paused or cut-off controller) for k0 = 0, ``every``, … up to 70 % of the
    steps; each vehicle holds a command at most ``timeout`` periods, then brakes (u = 0;
    ``holds_forever``: no timeout); the rows allow for ``hold`` periods (None: the
    timeout, as the controllers do). Neighbours switch half a period apart.
    """
    sc = scenario_from_dict(head_on(vehicle, r=r, steps=steps))
    plan = make_plan(sc)
    h = sc.horizon.dt
    out = []
    for k0 in range(0, int(0.7 * steps), every):
        run = simulate_vehicles(plan, phase=np.array([0.0, 0.5 * h]),
                                timeout=None if holds_forever else timeout * h,
                                starved={i: range(k0, k0 + window) for i in starved},
                                hold=(None if hold is None and not holds_forever else
                                      (timeout if hold is None else hold) * h))
        assert run.filter_log is not None and run.filter_log.counts().qp_failures == 0
        out.append(closest_approach_exact(run)[0] / sc.min_separation)
    return np.array(out)


def test_starved_controllers_are_covered_until_their_vehicles_brake():
    """
    Both controllers miss 20 ticks mid-approach, the vehicles brake 5 periods on: γ holds.

    Each vehicle brakes 5 periods after its last command took effect; γ holds on the
    true paths for every starvation start.

    The rows allow for the whole hold the vehicle can apply (H = its timeout), so nobody
    needs to see the lateness. Planted: the rows' hold left at one period (the lateness
    not covered) comes to 0.909 γ; a vehicle without a timeout (it flies its last command
    on) collides. Measured with the timeout in the rows: at least 2.765 γ.
    """
    fixed = starved_head_on({}, 2.0, 100, timeout=5, window=20, starved=(0, 1))
    assert fixed.min() >= 1.0, fixed.min()
    assert starved_head_on({}, 2.0, 100, timeout=5, window=20, starved=(0, 1),
                           hold=1).min() < 0.95
    assert starved_head_on({}, 2.0, 100, timeout=5, window=20, starved=(0, 1),
                           holds_forever=True).min() < 0.5


def test_a_starved_controller_with_latency_is_covered_until_its_vehicle_brakes():
    """
    One controller of a 50 ms-latency pair misses 30 ticks, its vehicle brakes: γ holds.

    25 ms periods; the vehicle brakes 10 periods after the last command took effect; γ
    holds for every starvation start.

    Planted: the rows' hold left at one period comes to 0.967 γ, no timeout at all
    (the rows allowing for 10 periods) to 0.903 γ. Measured with the fix: ≥ 1.380 γ.
    """
    vehicle = {'command_latency': 0.05}
    fixed = starved_head_on(vehicle, 1.0, 400, timeout=10, window=30, starved=(0,), every=8)
    assert fixed.min() >= 1.0, fixed.min()
    assert starved_head_on(vehicle, 1.0, 400, timeout=10, window=30, starved=(0,),
                           hold=1, every=8).min() < 1.0
    assert starved_head_on(vehicle, 1.0, 400, timeout=10, window=30, starved=(0,),
                           holds_forever=True, every=8).min() < 1.0


def test_the_own_prediction_knows_the_vehicle_brakes_at_its_timeout():
    """travel(): a command ends at the next one or its timeout, whichever comes first."""
    from team_control.numerics.safety.lead_team import travel

    times = [0.0, 1.0, 5.0]
    commands = [np.array([1.0]), np.array([2.0]), np.array([4.0])]
    # held on: 1·1 + 2·4 + 4·1 over [0, 6]
    assert travel(times, commands, 0.0, 6.0)[0] == pytest.approx(13.0)
    # timeout 1.5: 1·1 + 2·1.5 + 4·1 (the second command braked at 2.5, zero until 5)
    assert travel(times, commands, 0.0, 6.0, timeout=1.5)[0] == pytest.approx(8.0)
    assert travel(times, commands, 3.0, 6.0, timeout=1.5)[0] == pytest.approx(4.0)


@settings(max_examples=10, deadline=None, derandomize=True,
          phases=[Phase.explicit, Phase.reuse, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow])
@given(n=st.sampled_from([2, 3]), m=st.integers(2, 6), seed=st.integers(0, 2 ** 32 - 1),
       swap=st.booleans(), data=st.data())
def test_random_teams_with_starved_controllers_never_come_closer_than_gamma(n, m, seed, swap,
                                                                            data):
    """
    Random teams whose controllers all miss the same ticks keep γ and Γ_ij on true paths.

    Lags, latencies and phases as above, a command timeout of 2–8 periods, and every
    controller missing the same window of 10–40 ticks (a starved machine).
    """
    rng = np.random.default_rng(seed)
    steps = 80
    taus = data.draw(st.lists(st.floats(0.1, 0.5), min_size=m, max_size=m))
    latencies = data.draw(st.lists(st.sampled_from([0.0, 0.01, 0.03, 0.05]), min_size=m,
                                   max_size=m))
    sc = scenario_from_dict(random_team(rng, n, m, taus, latencies, 0.01, steps, swap))
    h = sc.horizon.dt
    phase = (np.arange(m) % 2) * 0.5 * h if swap else rng.uniform(0.0, h, m)
    timeout = data.draw(st.integers(2, 8)) * h
    # a starved machine: every controller on it misses the same ticks (here: all of them)
    k0, length = data.draw(st.integers(steps // 5, steps // 2)), data.draw(st.integers(10, 40))
    starved = dict.fromkeys(range(m), range(k0, k0 + length))
    run = simulate_vehicles(make_plan(sc), phase=phase, timeout=timeout, starved=starved)
    closest = closest_approach_exact(run)[0]
    event(f'closest/gamma {closest / sc.min_separation:.1f}')
    assert closest >= sc.min_separation, (closest, sc.min_separation)
    rho = np.array([b.rho for b in team_bounds(sc)])
    need = sc.min_separation + rho[:, None] + rho[None, :]
    assert closest_lead_approach(run, need)[0] >= 0.0
