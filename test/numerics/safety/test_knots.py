"""
Knots off the control grid: containment held and measured at every knot.

A waypoint tube is linear between its knots and kinks at them. The filter held (14) at
each step's midpoint and end only, and metrics.json measured it at the grid times and
midpoints only, so a knot inside a step could leave a member outside between samples
while ``contained_ok`` said true. The reviewer's case (scenario_files.knot_off_grid): a
knot at t = 0.5025 with h = 0.01, the tube narrowing towards it, members held against its
wall. Every level here is measured independently of the package: the tube interpolated
from the scenario's own knots (np.interp, entry by entry), the members on their flown
segments x_k + (t − t_k) u_k, both at 1e-4 spacing (the knot is one of those times).

- without the knot samples (main's filter, planted back) the member reaches level 1.0097
  at the knot, ≤ 1 at every grid time and midpoint: main's metrics said inside; the
  metrics now measure it at the knot, equal to the dense maximum to 1e-9;
- with them the filter holds the whole flight inside (dense maximum ≤ 1), and the
  metrics' maximum is the dense one to 1e-9; the planted bugs (the knot samples left out
  of the filter, or of the metrics) fail these checks;
- the samples themselves: which knots are inside a step, the cone and polish paths of the
  filter with knot samples, relaxation, the vehicle loop's holds, the simulator's watch;
- the metrics between grid points on the path the member flies: a ``dynamics`` model's
  curve, a lagging vehicle's true state (VehicleRun.state);
- a lockstep flight of the reviewer's case equals ``simulate`` bit for bit (the
  controllers build their knot samples from /team/tube by the same numerics); in process,
  a controller's samples hold the knot, shrunk by ρ_i for a lagging vehicle's lead point.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from support.flights import cli
from support.scenario_files import KNOT, knot_off_grid, write_scenario
from team_control.cli import main
from team_control.numerics.closed_loop import ClosedLoop, simulate_plan, wire_of
from team_control.numerics.core.trajectory import Trajectory
from team_control.numerics.evaluation import metrics as metrics_module
from team_control.numerics.evaluation.metrics import run_metrics
from team_control.numerics.plan import make_plan, Plan
from team_control.numerics.safety import filter as safety_filter
from team_control.numerics.safety.filter import (CONTAINMENT_LEVEL, FilterSettings, SafetyFilter,
                                                 tube_steps, TubeStep, whitening)
from team_control.numerics.safety.watch import SafetyWatch
from team_control.numerics.tube.ellipsoid import knots_inside, WaypointTube
from team_control.numerics.vehicle_loop import member_tube
from team_control.scenario import Knot
from team_control.scenario_loader import scenario_from_dict

DENSE = np.arange(10001) * 1e-4
"""0 … 1 at 1e-4 spacing: every grid time (h = 0.01), every midpoint and the knot 0.5025."""
KNOT_STEP = 50
"""The step [0.50, 0.51] that holds the knot."""


def no_knots(t, tube):
    """knot_rows of a tube without knots inside steps: the planted bug (main's samples)."""
    n = tube.dimension
    return np.zeros(0, dtype=int), np.zeros(0), np.zeros((0, n)), np.zeros((0, n, n))


def tube_at(data: dict, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return q(t), Q(t) of a waypoint scenario mapping, entry by entry by np.interp."""
    knots = data['ellipsoid']['knots']
    kt = np.array([k['t'] for k in knots], dtype=float)
    kq = np.array([k['center'] for k in knots], dtype=float)
    kQ = np.array([k['shape'] for k in knots], dtype=float)
    q = np.stack([np.interp(t, kt, kq[:, a]) for a in range(kq.shape[1])], axis=-1)
    Q = np.stack([np.stack([np.interp(t, kt, kQ[:, a, b]) for b in range(kQ.shape[2])],
                           axis=-1) for a in range(kQ.shape[1])], axis=-2)
    return q, Q


def on_segments(trajectory: Trajectory, t: np.ndarray) -> np.ndarray:
    """Return x_i(t) = x_i(t_k) + (t − t_k) u_i[k] (x' = u, the held command): (T, m, n)."""
    grid = trajectory.t
    k = np.clip(np.searchsorted(grid, t, side='right') - 1, 0, trajectory.steps - 1)
    return trajectory.x[k] + (t - grid[k])[:, None, None] * trajectory.u[k]


def levels_at(data: dict, x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Return (x_i − q)ᵀQ⁻¹(x_i − q) at times t (T,) of positions x (T, m, n): (T, m)."""
    q, Q = tube_at(data, t)
    d = x - q[:, None, :]
    return np.einsum('tia,tia->ti', d, np.linalg.solve(Q[:, None], d[..., None])[..., 0])


def dense_maximum(data: dict, trajectory: Trajectory) -> tuple[float, float]:
    """Return (the largest level over the flight at 1e-4 spacing, its time)."""
    levels = levels_at(data, on_segments(trajectory, DENSE), DENSE)
    k, _ = np.unravel_index(int(np.argmax(levels)), levels.shape)
    return float(levels.max()), float(DENSE[k])


def fly(data: dict) -> tuple[ClosedLoop, Plan, dict]:
    """Return ``simulate``'s closed loop of a scenario mapping, its plan and metrics."""
    plan = make_plan(scenario_from_dict(data))
    run = simulate_plan(plan)
    counts = run.filter_log.counts() if run.filter_log is not None else None
    metrics = run_metrics(run.trajectory, plan.tube, plan.scenario, plan.predicted_cost,
                          plan.method, plan.plan_id, counts)
    return run, plan, metrics


def check_containment_held(data: dict, run: ClosedLoop, metrics: dict) -> None:
    """Check the flight stays inside between samples, and metrics.json says what it did."""
    peak, when = dense_maximum(data, run.trajectory)
    print(f'dense maximum level {peak:.10g} at t = {when:.6g}; metrics '
          f'{metrics["max_containment"]:.10g} at t = {metrics["max_containment_time"]:.6g}')
    assert peak <= 1.0, f'a member leaves the tube between samples: level {peak} at t = {when}'
    check_metrics_measure_the_peak(data, run, metrics)


def check_metrics_measure_the_peak(data: dict, run: ClosedLoop, metrics: dict) -> None:
    """metrics.json's max_containment is the dense maximum (it peaks at a sample or a knot)."""
    peak, _ = dense_maximum(data, run.trajectory)
    assert abs(metrics['max_containment'] - peak) <= 1e-9, (metrics['max_containment'], peak)
    assert metrics['contained_ok'] == (peak <= 1.0)


# -- the reviewer's case ------------------------------------------------------------------


def test_without_knot_samples_a_member_leaves_the_tube_between_samples(monkeypatch):
    """
    Main's filter (no knot samples, planted back) leaves a member at level 1.0097 at the knot.

    The level at every grid time and midpoint is ≤ 1, so main's metrics (which measured
    only there) said ``contained_ok: true``; the metrics now measure the knot too.
    """
    monkeypatch.setattr(safety_filter, 'knot_rows', no_knots)
    data = knot_off_grid()
    run, plan, metrics = fly(data)
    peak, when = dense_maximum(data, run.trajectory)
    print(f'without knot samples: dense maximum {peak:.10g} at t = {when:.10g}')
    assert peak > 1.009 and abs(when - KNOT) <= 1e-12          # measured 1.0096615
    t = run.trajectory.t
    samples = np.concatenate([t, 0.5 * (t[:-1] + t[1:])])
    x = np.concatenate([run.trajectory.x, on_segments(run.trajectory, samples[len(t):])])
    assert levels_at(data, x, samples).max() <= 1.0           # main's samples saw nothing
    assert metrics['max_containment'] > 1.009 and not metrics['contained_ok']
    assert metrics['max_containment_time'] == KNOT
    check_metrics_measure_the_peak(data, run, metrics)


def test_the_filter_holds_containment_at_the_knot():
    """With the knot samples the level stays ≤ 1 at every instant; the knot binds the filter."""
    data = knot_off_grid()
    run, plan, metrics = fly(data)
    check_containment_held(data, run, metrics)
    knot = levels_at(data, on_segments(run.trajectory, np.array([KNOT])), np.array([KNOT]))
    assert knot.max() <= CONTAINMENT_LEVEL * (1.0 + 1e-12)
    assert knot.max() >= CONTAINMENT_LEVEL * (1.0 - 1e-9)      # held on the wall there
    log = run.filter_log
    assert log is not None and log.active[KNOT_STEP].any() and not log.relaxed.any()
    assert metrics['containment_relaxed_steps'] == metrics['qp_failures'] == 0


def test_the_containment_check_fails_with_the_knot_samples_left_out(monkeypatch):
    """The planted bug: the filter without its knot samples fails the check above."""
    monkeypatch.setattr(safety_filter, 'knot_rows', no_knots)
    data = knot_off_grid()
    run, _, metrics = fly(data)
    with pytest.raises(AssertionError, match='leaves the tube between samples'):
        check_containment_held(data, run, metrics)


def test_the_metrics_check_fails_with_the_knots_left_out_of_the_metrics(monkeypatch):
    """The planted bug in the metrics: measured without the knots, they miss the peak."""
    monkeypatch.setattr(safety_filter, 'knot_rows', no_knots)
    data = knot_off_grid()
    run, plan, _ = fly(data)
    monkeypatch.setattr(metrics_module, 'knot_rows', no_knots)
    blind = run_metrics(run.trajectory, plan.tube, plan.scenario, plan.predicted_cost,
                        plan.method)
    assert blind['contained_ok'] and blind['max_containment'] <= 1.0     # main's lie
    with pytest.raises(AssertionError):
        check_metrics_measure_the_peak(data, run, blind)


def test_simulate_writes_the_knot_peak_to_metrics_json(tmp_path, monkeypatch):
    """``team-control simulate``: the metrics.json of the reviewer's case, fixed and planted."""
    path = write_scenario(tmp_path, knot_off_grid())
    assert main(['simulate', str(path), '-o', str(tmp_path / 'fixed'), '--no-figures']) == 0
    fixed = json.loads((tmp_path / 'fixed' / 'metrics.json').read_text())
    assert fixed['contained_ok'] and fixed['max_containment'] <= 1.0
    monkeypatch.setattr(safety_filter, 'knot_rows', no_knots)
    assert main(['simulate', str(path), '-o', str(tmp_path / 'main'), '--no-figures']) == 0
    planted = json.loads((tmp_path / 'main' / 'metrics.json').read_text())
    assert not planted['contained_ok'] and planted['max_containment_time'] == KNOT
    assert planted['max_containment'] > 1.009


# -- the samples ----------------------------------------------------------------------------


def test_knots_inside_a_step_and_only_those():
    """Knots on a grid time or a midpoint are sampled already; the others go to their step."""
    grid = np.linspace(0.0, 1.0, 11)
    mids = 0.5 * (grid[:-1] + grid[1:])
    knots = np.array([0.0, 0.2, 0.25, 0.31, 0.33, 0.5025, 0.95, 1.0])
    step, index = knots_inside(grid[:-1], mids, grid[1:], knots)
    assert step.tolist() == [3, 3, 5]
    assert knots[index].tolist() == [0.31, 0.33, 0.5025]
    tube = WaypointTube([Knot(t=float(t), center=(float(t), 0.0), shape=((1.0, 0.0), (0.0, 1.0)))
                         for t in knots], 0.0, 1.0)
    samples = tube_steps(grid, tube)
    assert samples.step(2).knot_offsets is None
    three = samples.step(3)
    assert np.allclose(three.knot_offsets, [0.01, 0.03], rtol=0, atol=1e-15)
    assert np.allclose(three.knot_centers, [[0.31, 0.0], [0.33, 0.0]], rtol=0, atol=1e-15)
    s, centers, whiten = three.samples(0.1)
    assert np.allclose(s, [0.05, 0.1, 0.01, 0.03], rtol=0, atol=1e-15)
    assert centers.shape == (4, 2) and whiten.shape == (4, 2, 2)


def test_member_holds_sample_the_knots_inside_them():
    """The vehicle loop: a hold [e, e + h] with a knot inside samples it at s = knot − e."""
    tube = WaypointTube([Knot(t=t, center=(t, 0.0), shape=((1.0, 0.0), (0.0, 1.0)))
                         for t in (0.0, 0.5025, 1.0)], 0.0, 1.0)
    effect = 0.003 + 0.01 * np.arange(100)          # a phase and a latency: holds off the grid
    samples = member_tube(tube, effect, 0.01, rho=0.1)
    k = int(np.flatnonzero((effect < KNOT) & (KNOT < effect + 0.01))[0])
    step = samples.step(k)
    assert step.knot_offsets is not None and len(step.knot_offsets) == 1
    assert abs(float(step.knot_offsets[0]) - (KNOT - effect[k])) <= 1e-15
    # the tube shrunk by ρ there too: W / (1 − ρ/√λ_min(Q)), Q = I at the knot
    assert np.allclose(step.knot_whiten[0], np.eye(2) / 0.9, rtol=1e-14, atol=0)
    assert sum(samples.step(j).knot_offsets is not None for j in range(100)) == 1


def wall_step() -> tuple[TubeStep, np.ndarray]:
    """Return a step whose tube is wide at its midpoint and end, narrow at a knot inside."""
    wide, narrow = np.diag([4.0, 4.0]), np.diag([1.0, 0.09])
    centers = np.zeros((2, 2))
    step = TubeStep(centers, whitening(np.stack([wide, wide])), np.array([0.02]),
                    np.zeros((1, 2)), whitening(narrow[None]))
    return step, np.array([0.0, 0.2])


@pytest.mark.parametrize('rounds', [None, 0], ids=['cutting-planes', 'conic-and-polish'])
def test_the_filter_keeps_every_knot_sample(monkeypatch, rounds):
    """
    A member at y = 0.2 sent upwards at 10: inside at the midpoint and end, not at the knot.

    The knot (s = 0.02 of h = 0.1, semi-axis 0.3 in y) binds: the answer holds the level
    there at CONTAINMENT_LEVEL, on the cutting planes and (MAX_ROUNDS 0) on the conic path.
    """
    if rounds is not None:
        monkeypatch.setattr(safety_filter, 'MAX_ROUNDS', rounds)
    step, x = wall_step()
    settings = FilterSettings(gamma=0.05, rate=1.0, max_speeds=np.array([20.0]),
                              deadlock='none')
    member = SafetyFilter(0, settings)
    u_lq = np.array([0.0, 10.0])
    assert max(member._containment(x, u_lq, 0.1, TubeStep(step.centers, step.whiten))) <= 1.0
    result = member.command(x[None], u_lq, 0.1, step)
    assert result.active and not result.relaxed and not result.failed
    level = float(np.sum((x + 0.02 * result.u) ** 2 / np.array([1.0, 0.09])))
    assert level <= 1.0 and level >= CONTAINMENT_LEVEL * (1.0 - 1e-8)
    # the closest admissible command: straight up to the wall at the knot, y + 0.02 u = 0.3
    assert np.allclose(result.u, [0.0, (0.3 * np.sqrt(CONTAINMENT_LEVEL) - 0.2) / 0.02],
                       rtol=0, atol=1e-6)


def watched(run, plan: Plan) -> SafetyWatch:
    """Return the simulator's safety watch (SafetyWatch.of_tube) fed the run's every step."""
    trajectory = run.trajectory
    watch = SafetyWatch.of_tube(plan.tube, trajectory.t, plan.scenario.dynamics)
    watch.start(trajectory.x[0])
    h = np.diff(trajectory.t)
    for k in range(trajectory.steps):
        watch.step(k, trajectory.x[k], trajectory.u[k], float(h[k]))
    return watch


def test_relaxed_containment_counts_the_knot():
    """A member outside at the knot, whatever it does: relaxed, and brought in as far as can be."""
    step, _ = wall_step()
    x = np.array([0.0, 0.45])            # the knot's wall is at 0.3: 0.15 away
    settings = FilterSettings(gamma=0.05, rate=1.0, max_speeds=np.array([1.0]), deadlock='none')
    result = SafetyFilter(0, settings).command(x[None], np.zeros(2), 0.1, step)
    assert result.relaxed and not result.failed
    assert result.u[1] < -0.99           # full speed inwards: the knot's level is the worst


def test_the_watch_measures_the_knots(monkeypatch):
    """The simulator's watch (SafetyWatch.of_tube) sees the knot's peak as the metrics do."""
    monkeypatch.setattr(safety_filter, 'knot_rows', no_knots)
    data = knot_off_grid()
    run, plan, metrics = fly(data)
    watch = watched(run, plan)
    assert abs(watch.max_containment - metrics['max_containment']) <= 1e-12
    assert watch.max_containment > 1.009


def test_with_dynamics_the_knot_is_measured_on_the_models_path():
    """
    A ``dynamics`` block (a known drift w0): the knot's level is on the model's curved path.

    metrics.json and the simulator's watch agree, and the metrics' value at the knot is
    the model's position there (the exact step map over s = t_knot − t_k), not the
    straight segment's.
    """
    from team_control.numerics.world.dynamics import LinearModel

    data = knot_off_grid(safety_filter='none', narrow=0.02, reach=0.3)
    data['dynamics'] = {'A': [[0.0, 0.5], [-0.5, 0.0]], 'w0': [0.3, 0.0]}
    run, plan, metrics = fly(data)
    trajectory = run.trajectory
    watch = watched(run, plan)
    assert abs(watch.max_containment - metrics['max_containment']) <= 1e-12
    assert metrics['max_containment_time'] == KNOT
    model = LinearModel(plan.scenario.dynamics)
    k = KNOT_STEP
    phi, gam, delta = model.node_path(trajectory.t, np.array([KNOT]), np.array([k]))
    x = (np.einsum('ab,ib->ia', phi[0], trajectory.x[k])
         + np.einsum('ab,ib->ia', gam[0], trajectory.u[k]) + delta[0])
    at_knot = levels_at(data, x[None], np.array([KNOT]))[0]
    assert abs(metrics['max_containment'] - at_knot.max()) <= 1e-12 * at_knot.max()
    straight = levels_at(data, on_segments(trajectory, np.array([KNOT])), np.array([KNOT]))[0]
    assert abs(straight.max() - at_knot.max()) > 1e-6 * at_knot.max()


def test_a_vehicle_is_measured_at_the_knot_on_its_true_path(tmp_path):
    """
    ``simulate`` with a lagging vehicle: the level at the knot is that of VehicleRun.state.

    The soft problem (filter none) in a tube pinched at the knot: the members pass it
    outside, at their largest level; metrics.json's maximum is at the knot, the level of
    the true state there (not of x_k + s u_k with the computed command, which a lag does
    not follow).
    """
    from team_control.numerics.vehicle_loop import simulate_vehicles

    data = knot_off_grid(safety_filter='none', narrow=0.02, reach=0.3,
                         vehicle={'velocity_time_constant': 0.3, 'command_latency': 0.03})
    path = write_scenario(tmp_path, data)
    assert main(['simulate', str(path), '-o', str(tmp_path / 'run'), '--no-figures']) == 0
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    vehicles = simulate_vehicles(make_plan(scenario_from_dict(data)), filtered=False)
    true = np.array([[vehicles.state(i, KNOT)[0] for i in range(2)]])
    at_knot = levels_at(data, true, np.array([KNOT]))[0]
    print(f'vehicle: metrics {metrics["max_containment"]:.10g} at '
          f'{metrics["max_containment_time"]}, true state at the knot {at_knot.max():.10g}')
    assert metrics['max_containment_time'] == KNOT
    assert abs(metrics['max_containment'] - at_knot.max()) <= 1e-12 * at_knot.max()
    straight = levels_at(data, on_segments(vehicles.trajectory, np.array([KNOT])),
                         np.array([KNOT]))[0]
    assert abs(straight.max() - at_knot.max()) > 1e-3 * at_knot.max()   # the path matters


# -- lockstep flight ----------------------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.kernel
def test_lockstep_fly_of_the_reviewers_case_equals_simulate(installed, tmp_path):
    """
    ``fly`` (lockstep) of the reviewer's case equals ``simulate`` bit for bit.

    The controllers' knot samples come from /team/tube (TubeMessage.filter_steps) and
    ``simulate``'s from the tube (tube_steps), by the same numerics: the knot binds the
    filter on step 50 in both, and the trajectories are identical.
    """
    from team_control.records.bag import read_flight

    data = knot_off_grid()
    path = write_scenario(tmp_path, data)
    run, plan, expected = fly(data)
    out = tmp_path / 'fly'
    start = time.monotonic()
    flown = cli(['fly', path, '-o', out, '--no-figures'], installed.env())
    print(flown.stdout, f'fly took {time.monotonic() - start:.1f} s')
    assert flown.returncode == 0, flown.stdout[-3000:] + flown.stderr[-3000:]
    bag = read_flight(out / 'bag')
    assert bag.complete, bag.problem
    seen = wire_of(plan.scenario).seen(run.trajectory.x)
    assert np.array_equal(bag.trajectory.x, seen)
    assert run.filter_log is not None and run.filter_log.active[KNOT_STEP].any()
    assert np.array_equal(bag.filter_active, run.filter_log.active)
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['contained_ok'] and metrics['max_containment'] <= 1.0
    assert abs(metrics['max_containment'] - expected['max_containment']) <= 1e-9


@pytest.mark.ros
def test_a_controller_takes_the_knot_samples_from_the_tube_message(context, tmp_path):
    """
    A controller's filter samples hold the knot, as ``simulate``'s (in process, no flight).

    Lockstep with kinematic members: step 50's samples are tube_steps' bit for bit, the
    knot among them. Realtime with a lagging vehicle (the lead-point filter): the knot's
    sample is shrunk by ρ_i like the midpoint's and the end's, W / (1 − ρ_i/√λ_min(Q)).
    """
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray
    from team_control.ros.controller_node import UavController
    from team_control.ros.plan_codec import encode_gains, encode_tube

    for lockstep, vehicle in ((True, None), (False, {'velocity_time_constant': 0.2})):
        data = knot_off_grid(vehicle=vehicle)
        plan = make_plan(scenario_from_dict(data))
        name = plan.scenario.names[0]
        node = UavController(namespace=f'/{name}', context=context, parameter_overrides=[
            Parameter('member', value=name), Parameter('lockstep', value=lockstep)])
        try:
            for msg, callback in ((encode_gains(plan, 0), node.on_gains),
                                  (encode_tube(plan), node.on_tube)):
                callback(deserialize_message(serialize_message(msg), Float64MultiArray))
            assert node.core.ready and node.core.seat.samples is not None
            expected = tube_steps(plan.gains.t, plan.tube).step(KNOT_STEP)
            got = node.core.seat.samples.step(KNOT_STEP)
            assert got.knot_offsets is not None and len(got.knot_offsets) == 1
            for field in ('centers', 'whiten', 'knot_offsets', 'knot_centers', 'knot_whiten'):
                assert np.array_equal(getattr(got, field), getattr(expected, field)), field
            if lockstep:
                assert node.core.seat.lead is None
                continue
            assert node.core.seat.lead is not None and node.core.seat.lead_samples is not None
            rho = float(node.core.seat.lead.rho[0])
            _, Q = plan.tube.evaluate(np.array([KNOT]))
            shrink = 1.0 - rho / np.sqrt(np.linalg.eigvalsh(Q[0])[0])
            lead = node.core.seat.lead_samples.step(KNOT_STEP)
            assert rho > 0.0 and np.allclose(lead.knot_whiten[0], got.knot_whiten[0] / shrink,
                                             rtol=1e-14, atol=0)
        finally:
            node.destroy_node()
