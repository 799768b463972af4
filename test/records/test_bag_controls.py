"""
The controls of a flight whose members are not x' = u (records/bag.py, docs/math.md §6.1).

Synthetic bags (written with rosbags, no ROS) of flights of the Case 3 model with the
realtime simulator's rule (a member's last command held, zero after the timeout), and
the lockstep one; then a real lockstep ``fly`` of config/case3_drift.yaml against
``simulate``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support.flights import cli
from support.scenario_files import scenario_copy
from support.synthetic_bags import held_flight, scenario_text, STEPS, write_bag
from team_control.contract.units import Units
from team_control.numerics.closed_loop import wire_of
from team_control.numerics.evaluation.cost import team_cost
from team_control.numerics.tube.build import build_tube
from team_control.numerics.world.team_model import KinematicTeam
from team_control.numerics.world.wind import wind_of
from team_control.records.bag import flight_metrics, read_flight
from team_control.scenario_loader import scenario_from_text

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def true_cost(text: str, flight, u: np.ndarray) -> float:
    """Return J of the flight's poses with the controls ``u`` (what was applied)."""
    sc = flight.scenario
    t = flight.trajectory
    tube = build_tube(sc.ellipsoid, sc.horizon)
    moved = type(t)(t=t.t, x=t.x, u=u, names=t.names)
    return team_cost(moved, tube, sc.omega, sc.betas, sc.kappa, sc.targets,
                     dynamics=sc.dynamics).total


def test_realtime_controls_come_from_the_step_map(tmp_path):
    """
    Realtime, Case 3 without unknown wind (B invertible): u is recovered exactly.

    The recorded cmd_vel is not what was applied (late commands held, old ones zeroed,
    late arrivals recorded anyway), nor is Δx/h (x' ≠ u): the step map gives the applied
    controls to 1e-10 and J equals J of the applied controls to 1e-12 relative.
    """
    text = scenario_text(wind=False)
    x, applied, commands = held_flight(text)
    write_bag(tmp_path / 'bag', text, 'realtime', x, commands)
    flight = read_flight(tmp_path / 'bag')
    error = np.abs(flight.trajectory.u - applied).max()
    assert error <= 1e-10
    assert flight.complete and flight.controls == 'step map' and flight.cost_inexact is None
    metrics = flight_metrics(flight)
    exact = true_cost(text, flight, applied)
    poses = true_cost(text, flight, np.diff(flight.trajectory.x, axis=0)
                      / np.diff(flight.trajectory.t)[:, None, None])
    print(f'realtime, no wind: |u − applied| ≤ {error:.2g}; J {metrics["closed_loop_cost"]:.12g}'
          f' vs J of the applied {exact:.12g}; with u = Δx/h it would be {poses:.12g}')
    assert metrics['closed_loop_cost_exact'] is True
    assert metrics['closed_loop_cost_inexact_reason'] is None
    assert metrics['closed_loop_cost'] == pytest.approx(exact, rel=1e-12)
    assert abs(poses - exact) > 1e-3 * exact       # the old rule was wrong here


@pytest.mark.parametrize('case, words', [
    ('wind', 'unknown wind'),
    ('singular', 'singular'),
])
def test_realtime_inexact_controls_are_said(tmp_path, case, words):
    """Unknown wind or a singular B: metrics say J is not exact, and why (report, fly too)."""
    from team_control.flight.outputs import cost_line
    from team_control.records.run_dir import format_metrics

    text = (scenario_text(wind=True) if case == 'wind'
            else scenario_text(wind=False, B=[[1.0, 0.5], [2.0, 1.0]]))
    x, applied, commands = held_flight(text, seed=1)
    write_bag(tmp_path / 'bag', text, 'realtime', x, commands)
    flight = read_flight(tmp_path / 'bag')
    assert flight.controls == 'step map'
    assert flight.cost_inexact is not None and words in flight.cost_inexact
    assert 'realtime' in flight.cost_inexact
    metrics = flight_metrics(flight)
    assert metrics['closed_loop_cost_exact'] is False
    assert words in metrics['closed_loop_cost_inexact_reason']
    assert any('NOT EXACT' in line for line in format_metrics(metrics))
    assert 'NOT EXACT' in cost_line(metrics) and words in cost_line(metrics)   # fly's line
    assert 'NOT EXACT' not in cost_line(dict(metrics, closed_loop_cost_exact=True))


def test_lockstep_controls_are_the_commands(tmp_path):
    """
    Lockstep: u is the recorded cmd_vel of each step, bit for bit what the simulator took.

    With unknown wind (the step map cannot give it); a command missing from the bag falls
    back to the step map and says so.
    """
    text = scenario_text(wind=True)
    sc = scenario_from_text(text)
    rng = np.random.default_rng(2)
    commands = [{k: rng.normal(size=2) for k in range(STEPS)} for _ in sc.names]
    units = Units.of_scenario(sc)
    applied = np.array([[units.control_of(units.velocity(got[k])) for got in commands]
                        for k in range(STEPS)])
    team = KinematicTeam(sc.starts, dynamics=sc.dynamics, wind=wind_of(sc), t0=sc.horizon.t0)
    h = np.diff(sc.horizon.grid)
    x = np.array([sc.starts] + [team.step(applied[k], float(h[k])).copy()
                                for k in range(STEPS)])
    write_bag(tmp_path / 'bag', text, 'lockstep', x, commands)
    flight = read_flight(tmp_path / 'bag')
    assert flight.controls == 'cmd_vel' and flight.cost_inexact is None
    assert np.array_equal(flight.trajectory.u, applied)
    assert flight_metrics(flight)['closed_loop_cost_exact'] is True

    del commands[1][7]
    write_bag(tmp_path / 'lost', text, 'lockstep', x, commands)
    flight = read_flight(tmp_path / 'lost')
    assert flight.controls == 'step map'
    assert f'/{sc.names[1]}/cmd_vel for step 7' in flight.cost_inexact


def test_plain_kinematic_flight_keeps_the_pose_differences(tmp_path):
    """Without dynamics or wind (x' = u): u = Δx/h exactly as before, whatever the commands."""
    text = scenario_text(wind=False, dynamics=False)
    x, applied, commands = held_flight(text)
    write_bag(tmp_path / 'bag', text, 'realtime', x, commands)
    flight = read_flight(tmp_path / 'bag')
    t = flight.trajectory
    assert flight.controls == 'poses' and flight.cost_inexact is None
    assert np.array_equal(t.u, np.diff(t.x, axis=0) / np.diff(t.t)[:, None, None])


def test_a_moved_start_leaves_its_step_0_poses_out_of_the_grid(tmp_path):
    """
    A start the simulator moved (a member answered step 0 after S) is not a resampling.

    The bag holds a first /team/flight_start, its step-0 poses, then the flown S 13.3 ms
    later (not a whole number of periods) and the flight's poses from S on: the positions
    assert np.allclose(flight.trajectory.x, x, rtol=0.0, atol=1e-12)     # metres and back
    made every member 'resampled' (seen in a realtime flight at 20 % loss).
    """
    text = scenario_text(wind=False, dynamics=False)
    x, _, commands = held_flight(text)
    write_bag(tmp_path / 'bag', text, 'realtime', x, commands, moved_ns=13_333_333)
    flight = read_flight(tmp_path / 'bag')
    assert flight.complete, flight.problem
    assert flight.pose_timing == 'grid'
    assert np.allclose(flight.trajectory.x, x, rtol=0.0, atol=1e-12)   # metres and back


@pytest.mark.ros
def test_lockstep_fly_case3_equals_simulate(installed, tmp_path):
    """
    config/case3_drift.yaml (200 steps; dynamics and gusts) flown in lockstep = simulate.

    Positions and controls bit for bit (the nodes and simulate do the same arithmetic), J the
    same, and the watch's separation and containment on the curved paths the same.
    """
    from team_control.records.trajectory_csv import read_trajectory_csv

    scenario = scenario_copy(tmp_path, 'case3_drift.yaml', steps=200)
    out, sim = tmp_path / 'fly', tmp_path / 'sim'
    flown = cli(['fly', scenario, '-o', out, '--no-figures'], installed.env())
    assert flown.returncode == 0, flown.stdout[-3000:] + flown.stderr[-3000:]
    simulated = cli(['simulate', scenario, '-o', sim, '--no-figures'], installed.env())
    assert simulated.returncode == 0, simulated.stderr
    bag = read_flight(out / 'bag')
    assert bag.complete
    reference = read_trajectory_csv(sim / 'trajectory.csv')
    written = read_trajectory_csv(out / 'trajectory.csv')
    seen = wire_of(bag.scenario).seen(reference.x)
    dx = float(np.abs(bag.trajectory.x - seen).max())
    du = float(np.abs(bag.trajectory.u - reference.u).max())
    assert np.array_equal(written.u, bag.trajectory.u)
    fly_metrics = json.loads((out / 'metrics.json').read_text())
    sim_metrics = json.loads((sim / 'metrics.json').read_text())
    J, V = fly_metrics['closed_loop_cost'], sim_metrics['closed_loop_cost']
    print(f'case3_drift (200 steps): |Δx| {dx:.3g}, |Δu| {du:.3g}, J fly {J:.12g}, '
          f'simulate {V:.12g}')
    # the same arithmetic (numerics/core/wire.py): bit for bit. J of the flight is computed from
    # the bag's positions (read back from metres, each within an ulp of simulate's): a sum
    # of O(steps·m) terms, each off by a few ulps, so 1e-9 relative is 1e6 times its rounding
    assert np.array_equal(bag.trajectory.x, seen)
    assert np.array_equal(bag.trajectory.u, reference.u)
    assert J == pytest.approx(V, rel=1e-9)
    assert bag.controls == 'cmd_vel' and fly_metrics['closed_loop_cost_exact'] is True
    for key in ('min_pairwise_distance', 'max_containment'):
        assert fly_metrics[key] == pytest.approx(sim_metrics[key], rel=1e-9)
