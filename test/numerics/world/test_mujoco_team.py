"""
The mujoco backend: quadrotors in MuJoCo under the inner loop (numerics/world/mujoco_team.py).

Bounds are those of docs/mujoco.md, "MuJoCo" for the default vehicle (flight.quadrotor defaults)
at the shipped scales (length_scale 10 m, time_scale 10 s: 1 plan unit per unit plan
time is 1 m/s; a control step of dt = 0.001 plan time is 10 ms).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support.scenario_files import CONFIG, scenario_copy
from team_control.contract.units import Units
from team_control.errors import ScenarioError
from team_control.numerics.closed_loop import simulate_plan, simulate_team, wire_of
from team_control.numerics.evaluation.metrics import run_metrics
from team_control.numerics.plan import make_plan
from team_control.numerics.safety.filter import TeamSafety
from team_control.numerics.safety.tracking_margin import inflated_safety, RECOMMENDED
from team_control.numerics.world.mujoco_team import MujocoTeam, physics_steps
from team_control.numerics.world.team_model import team_model
from team_control.scenario import Dynamics, Flight
from team_control.scenario_loader import load_scenario
from team_control.testing import team_flight

FLIGHT = Flight(backend='mujoco')
DT = 0.001                      # plan time: 10 ms of flight
HOVER_DRIFT_M = 1e-6            # docs/mujoco.md: hover, zero command, 3 s: |z − altitude| bound
RISE_TIME_S = (0.25, 0.45)      # docs/mujoco.md: 10–90 % rise time of a 2 m/s velocity step
OVERSHOOT = 0.05                # docs/mujoco.md: overshoot of that step, relative
SETTLED_S, SETTLED = 1.0, 0.01  # docs/mujoco.md: within 1 % of the step after 1 s


def body_z(quaternions: np.ndarray) -> np.ndarray:
    """Body z axes (m, 3) [world] of quaternions (m, 4) [x, y, z, w]."""
    x, y, z, w = quaternions.T
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)


def test_hover_holds_altitude_with_thrust_equal_to_weight():
    """Zero command for 3 s: every member stays at its start, thrust = weight."""
    starts = np.array([[0.0, 0.5], [0.5, 0.0], [0.3, 0.3]])
    team = MujocoTeam(starts, flight=FLIGHT)
    z = []
    for _ in range(300):
        team.step(np.zeros((3, 2)), DT)
        z.append(team.data.qpos.reshape(3, 7)[:, 2].copy())
    assert np.max(np.abs(np.array(z) - FLIGHT.altitude)) < HOVER_DRIFT_M
    assert np.max(np.abs(team.positions - starts)) < 1e-9
    thrust = team.data.actuator_force.reshape(3, 4).sum(axis=1)
    np.testing.assert_allclose(thrust, FLIGHT.quadrotor.mass * 9.81, rtol=1e-9)
    np.testing.assert_allclose(body_z(team.orientations), [[0.0, 0.0, 1.0]] * 3, atol=1e-9)


def test_hover_in_3d_holds_height_on_the_velocity_loop_alone():
    """In 3-D (no altitude hold) a zero velocity command keeps the member put (1 µm)."""
    team = MujocoTeam(np.array([[0.0, 0.0, 2.0]]), flight=FLIGHT)
    for _ in range(300):
        team.step(np.zeros((1, 3)), DT)
    assert np.max(np.abs(team.positions - [[0.0, 0.0, 2.0]])) < 1e-7


def velocity_step(speed: float = 2.0, seconds: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Fly a velocity step of ``speed`` m/s along x from hover; (times [s], v_x [m/s])."""
    team = MujocoTeam(np.zeros((1, 2)), flight=FLIGHT)
    command = np.array([[speed * FLIGHT.time_scale / FLIGHT.length_scale, 0.0]])
    times, vx = [], []
    for k in range(int(round(seconds / (FLIGHT.time_scale * DT)))):
        team.step(command, DT)
        times.append(team.physics_time)
        vx.append(team.data.qvel[0])
    return np.array(times), np.array(vx)


def test_velocity_step_response_is_within_the_documented_bounds():
    """2 m/s step: 10–90 % rise time, overshoot and settling as docs/mujoco.md, "MuJoCo" says."""
    t, v = velocity_step(2.0)
    rise = t[np.argmax(v >= 1.8)] - t[np.argmax(v >= 0.2)]
    assert RISE_TIME_S[0] <= rise <= RISE_TIME_S[1], rise
    assert v.max() <= 2.0 * (1.0 + OVERSHOOT), v.max()
    assert np.all(np.abs(v[t >= SETTLED_S] - 2.0) <= 2.0 * SETTLED), v[t >= SETTLED_S].min()


def test_the_attitude_tilts_into_an_acceleration():
    """Accelerating along +x tilts body z towards +x (pitch), along +y towards +y (roll)."""
    team = MujocoTeam(np.zeros((2, 2)), flight=FLIGHT)
    tilts = []
    for _ in range(30):                       # 0.3 s into a 2 m/s step
        team.step(np.array([[2.0, 0.0], [0.0, 2.0]]), DT)
        tilts.append(body_z(team.orientations))
    tilt = np.array(tilts)[10]                # 0.1 s in: accelerating
    assert tilt[0, 0] > 0.2 and abs(tilt[0, 1]) < 1e-9      # pitched forward about +y
    assert tilt[1, 1] > 0.2 and abs(tilt[1, 0]) < 1e-9      # rolled towards +y
    quats = team.orientations
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, rtol=1e-12)


def test_chattering_commands_never_tip_a_quadrotor_over():
    """
    3-D commands jumping between 0 and 3 m/s in random directions every 50 ms: tilt stays bounded.

    What a safety filter near its barriers sends. The rotor mixing gives roll and pitch
    priority over yaw (numerics/world/quadrotor_control.py, step 5); clipping A⁻¹(T, τ) instead
    let the weak yaw axis take the rotors and tipped 12 of these 40 members past 1.2 rad
    (up to 2.5 rad: upside down). Tilt limit 0.6 rad, seen 0.64 with the priorities.
    """
    rng = np.random.default_rng(0)
    flight = Flight(backend='mujoco', time_scale=1.0, length_scale=1.0)
    team = MujocoTeam(np.zeros((40, 3)), flight=flight)
    worst = np.zeros(40)
    command = np.zeros((40, 3))
    for k in range(400):
        if k % 5 == 0:
            d = rng.normal(size=(40, 3))
            d /= np.linalg.norm(d, axis=1)[:, None]
            command = np.where(rng.random((40, 1)) < 0.5, 0.0, 3.0) * d
        team.step(command, 0.01)
        worst = np.maximum(worst, np.arccos(np.clip(team._xmat[:, 2, 2], -1.0, 1.0)))
    assert worst.max() <= flight.quadrotor.max_tilt + 0.1, worst.max()


def test_two_runs_are_bit_identical():
    """The same commands give the same positions, attitudes and clock, bit for bit."""
    rng = np.random.default_rng(3)
    starts = rng.uniform(-1.0, 1.0, (5, 3))
    commands = rng.normal(size=(200, 5, 3))
    runs = []
    for _ in range(2):
        team = MujocoTeam(starts, flight=FLIGHT)
        out = [np.concatenate([team.step(c, DT), team.orientations], axis=1) for c in commands]
        runs.append((np.array(out), team.physics_time))
    assert np.array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


def test_physics_clock_is_the_flight_clock():
    """After step k MuJoCo's time is τ_k (the /clock stamp) to the nanosecond; ≥ 500 Hz."""
    sc = load_scenario(scenario_copy_path())
    units = Units.of_scenario(sc)
    team = MujocoTeam(sc.starts, flight=sc.flight)
    assert physics_steps(units.period_ns / 1e9, sc.flight.quadrotor.timestep) == 5
    for k in range(1, 101):
        team.step(np.zeros((sc.m, 2)), sc.horizon.dt)
        assert int(round(team.physics_time * 1e9)) == units.stamp_ns(k)
    assert team.model.opt.timestep <= 0.002


def scenario_copy_path(directory=None, steps: int | None = None):
    """config/paper_fig1.yaml with ``flight.backend: mujoco`` (in ``directory`` if given)."""
    from pathlib import Path
    import tempfile

    directory = Path(directory or tempfile.mkdtemp(prefix='mujoco_team_'))
    return scenario_copy(directory, 'paper_fig1.yaml', steps=steps, backend='mujoco')


@pytest.mark.ros
def test_a_lockstep_flight_flies_the_quadrotors_as_simulate_bit_for_bit(tmp_path):
    """
    A lockstep flight of a mujoco scenario equals ``simulate``, bit for bit, twice.

    ``simulate`` flies the quadrotors' derived vehicle: the lead-point filter on each
    member's tracked reference (numerics/quadrotor_loop.py); the controllers run the same
    tick (numerics/safety/lead_team.py ``lead_tick``) from the simulator's poses and
    /<member>/velocity, with the constants the planner derived (the label's ``tracked=``).
    The filter on positions (what the controllers flew before) is another flight.
    """
    path = scenario_copy_path(tmp_path, steps=200)
    sc = load_scenario(path)
    assert sc.flight.backend == 'mujoco'
    assert sc.vehicles[0].frame_acceleration > 0.0          # it flies in the tube frame
    plan = make_plan(sc)
    team = team_model(sc.starts, 'mujoco', t0=sc.horizon.t0,
                      **sc.flight.backend_options(sc.horizon.t0))
    on_positions = simulate_team(plan.gains, sc.starts, sc.names, TeamSafety.of_plan(plan),
                                 model=team, wire=wire_of(sc)).trajectory
    derived = simulate_plan(plan).trajectory
    assert np.abs(on_positions.x - derived.x).max() > 1e-3     # another filter
    flown = []
    for _ in range(2):
        with team_flight(path) as flight:
            flown.append(flight.fly(timeout=120.0))
    assert np.array_equal(flown[0].x, flown[1].x)
    print('fly vs simulate: max |Δx| =', float(np.abs(flown[0].x - derived.x).max()))
    assert np.array_equal(flown[0].x, derived.x)


def test_wind_acts_as_drag_against_the_air_velocity():
    """Constant wind, zero command: the steady drift is drag·w / (mass·K_v + drag)."""
    wind_ms = np.array([2.0, 0.0])

    def wind(positions, t):
        return np.tile(wind_ms * FLIGHT.time_scale / FLIGHT.length_scale, (len(positions), 1))

    team = MujocoTeam(np.zeros((1, 2)), flight=FLIGHT, wind=wind)
    for _ in range(500):
        team.step(np.zeros((1, 2)), DT)
    q = FLIGHT.quadrotor
    expected = q.drag * wind_ms[0] / (q.mass * q.velocity_gain + q.drag)
    assert team.data.qvel[0] == pytest.approx(expected, rel=1e-3)


def test_the_factory_builds_it_and_refuses_known_dynamics():
    """team_model(..., 'mujoco', flight=...) is a MujocoTeam; A ≠ 0 is a ScenarioError."""
    starts = np.zeros((2, 2))
    assert isinstance(team_model(starts, 'mujoco', **FLIGHT.backend_options()), MujocoTeam)
    drift = Dynamics(A=-np.eye(2), B=np.eye(2), w0_times=np.zeros(1), w0_values=np.zeros((1, 2)))
    with pytest.raises(ScenarioError, match='flight.backend'):
        team_model(starts, 'mujoco', dynamics=drift, **FLIGHT.backend_options())


def test_the_backend_field_is_validated(tmp_path):
    """A misspelt backend or an impossible vehicle is one ScenarioError naming the field."""
    with pytest.raises(ScenarioError, match=r'^flight\.backend: unknown flight backend'):
        load_scenario(scenario_copy(tmp_path, 'paper_fig1.yaml', backend='mujuco'))
    with pytest.raises(ScenarioError, match=r'^flight\.quadrotor\.max_thrust:'):
        load_scenario(scenario_copy(tmp_path, 'paper_fig1.yaml', backend='mujoco',
                                    quadrotor={'mass': 5.0}))


@pytest.mark.parametrize('name', ['paper_fig1', 'paper_fig3'])
def test_the_recommended_inflation_keeps_eqs_13_and_14_for_the_quadrotors(name):
    """
    With Δ, α = RECOMMENDED the quadrotors keep γ and stay inside the tube.

    The scenario's own filter (Δ = 0, α = 1) does not: the quadrotors cannot stop within
    one control step, pairs come closer than γ (docs/mujoco.md, "MuJoCo", bench/gap.py).
    """
    sc = load_scenario(CONFIG / f'{name}.yaml')
    plan = make_plan(sc)
    flight = dataclasses.replace(sc.flight, backend='mujoco')
    results = {}
    for label, safety in (('plain', inflated_safety(plan, 0.0)),
                          ('inflated', inflated_safety(plan, *RECOMMENDED))):
        team = MujocoTeam(sc.starts, flight=flight, t0=sc.horizon.t0)
        run = simulate_team(plan.gains, sc.starts, sc.names, safety, model=team)
        results[label] = run_metrics(run.trajectory, plan.tube, sc, plan.predicted_cost,
                                     plan.method)
    assert results['plain']['min_pairwise_distance'] < sc.min_separation
    assert results['inflated']['min_pairwise_distance'] >= sc.min_separation
    assert results['inflated']['max_containment'] <= 1.0
