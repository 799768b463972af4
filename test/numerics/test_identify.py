"""
``team-control identify``: a vehicle's block recovered from its poses and commands.

* synthetic recordings of the exact model (v' = (u(t − ℓ) − v)/τ, x' = v), generated here
  by the matrix exponential (scipy.linalg.expm), not by the package's flow, with 1 mm of
  pose noise: τ and ℓ back within 10 % (ℓ within 10 % or 1 ms, whichever is larger: 10 %
  of ℓ = 0 is no tolerance), for given and for random (hypothesis) τ, ℓ;
* the planted bug: the latency ignored (held at 0) misses it, and the fit shows it;
* the tracking bound: covers |x − p| of a vehicle that is not first order;
* the command line on bags: one line and exit 2 for a bag without the member, without
  commands, too short;
* a realtime flight of lagging, late stand-in UAVs (test/support/uav_stand_in.py with a lag and a
  latency) through the installed executables (``fly --external``), identified from its bag;
* a lockstep MuJoCo flight's bag (the default quadrotor).
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import time

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from scipy.linalg import expm
from support.flights import cli, start_cli, stop_process
from support.scenario_files import scenario_copy
from team_control.errors import IdentifyError
from team_control.numerics.identify import (fit_vehicle, model_states, Recording, residual_bound,
                                            tracking_bound)
from team_control.scenario_loader import load_scenario, scenario_from_text
import yaml

NOISE = 1e-3
"""Pose noise [m], per axis (normal)."""


@dataclass(frozen=True)
class Truth:
    """A synthetic flight: the recording and the true states at the poses."""

    record: Recording
    x: np.ndarray
    v: np.ndarray


def exact_flight(tau: float, latency: float, seed: int = 0, seconds: float = 4.0,
                 period: float = 0.02, pose_period: float = 0.02, n: int = 2,
                 noise: float = NOISE, accelerate=None) -> Truth:
    """
    Fly the model exactly (expm of [x, v, u]) under random commands; poses at 50 Hz + noise.

    Commands every ``period`` from t = 0.5 s: a random walk of 0.3 m/s per step, clipped
    to ±2 m/s. Poses every ``pose_period`` from t = 0.0031 s to 0.6 s past the last
    command, noise ``noise`` per axis. ``accelerate`` (optional) replaces the lag by
    another velocity law v' = accelerate(u, v) integrated by 1 ms RK4 steps (a vehicle
    that is not first order).
    """
    rng = np.random.default_rng(seed)
    times = 0.5 + np.arange(0.0, seconds, period)
    commands = np.clip(np.cumsum(rng.normal(0.0, 0.3, (len(times), n)), axis=0), -2.0, 2.0)
    generator = np.zeros((3, 3))
    generator[0, 1], generator[1, 1], generator[1, 2] = 1.0, -1.0 / tau, 1.0 / tau

    def hold(x, v, u, s):
        if accelerate is None:
            z = expm(generator * s) @ np.vstack([x, v, u])
            return z[0], z[1]
        steps = max(1, int(np.ceil(s / 1e-3)))
        dt = s / steps
        for _ in range(steps):
            k1x, k1v = v, accelerate(u, v)
            k2x, k2v = v + 0.5 * dt * k1v, accelerate(u, v + 0.5 * dt * k1v)
            k3x, k3v = v + 0.5 * dt * k2v, accelerate(u, v + 0.5 * dt * k2v)
            k4x, k4v = v + dt * k3v, accelerate(u, v + dt * k3v)
            x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
            v = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        return x, v

    pose_times = 0.0031 + np.arange(0.0, times[-1] + 0.6, pose_period)
    events = sorted([(t + latency, 0, k) for k, t in enumerate(times)]
                    + [(t, 1, k) for k, t in enumerate(pose_times)])
    x, v, u, now = np.zeros(n), np.zeros(n), np.zeros(n), 0.0
    xs, vs = np.zeros((len(pose_times), n)), np.zeros((len(pose_times), n))
    for when, kind, k in events:
        x, v = hold(x, v, u, when - now)
        now = when
        if kind == 0:
            u = commands[k]
        else:
            xs[k], vs[k] = x, v
    measured = xs + rng.normal(0.0, noise, xs.shape)
    return Truth(Recording(pose_times, measured, times, commands), xs, vs)


def close(value: float, truth: float, share: float = 0.1, floor: float = 0.0) -> bool:
    """Return whether ``value`` is within ``share`` of ``truth`` (or ``floor``, if larger)."""
    return abs(value - truth) <= max(share * abs(truth), floor)


@pytest.mark.parametrize('tau, latency', [(0.1, 0.0), (0.3, 0.03), (0.5, 0.05), (0.2, 0.012)])
def test_recovers_tau_and_latency_of_the_exact_model(tau, latency):
    """τ and ℓ of an exact recording with 1 mm noise come back within 10 % (ℓ: or 1 ms)."""
    fit = fit_vehicle(exact_flight(tau, latency).record)
    print(f'tau {tau} -> {fit.tau:.5f} (± {fit.tau_error:.2g}), latency {latency} -> '
          f'{fit.latency:.5f} (± {fit.latency_error:.2g}), residual RMS {fit.residual_rms:.2e}')
    assert close(fit.tau, tau)
    assert close(fit.latency, latency, floor=1e-3)
    # the residual is the noise: √2 mm for two axes of 1 mm
    assert fit.residual_rms == pytest.approx(np.sqrt(2) * NOISE, rel=0.15)


@settings(max_examples=12, deadline=None)
@given(tau=st.floats(0.1, 0.5), latency=st.floats(0.0, 0.05), seed=st.integers(0, 2 ** 16),
       n=st.sampled_from([2, 3]))
def test_recovers_random_tau_and_latency(tau, latency, seed, n):
    """Property: any τ ∈ [0.1, 0.5] s, ℓ ∈ [0, 50] ms, 2-D or 3-D: back within 10 % (or 1 ms)."""
    fit = fit_vehicle(exact_flight(tau, latency, seed=seed, n=n).record)
    assert close(fit.tau, tau), (fit.tau, tau)
    assert close(fit.latency, latency, floor=1e-3), (fit.latency, latency)


def test_ignoring_the_latency_misses_it():
    """
    Planted bug: the fit with ℓ held at 0 (the latency ignored) on a 40 ms-late vehicle.

    It cannot explain the poses: its residual is many times the noise, and τ soaks up part
    of the delay (off by more than 10 %); the full fit finds both.
    """
    record = exact_flight(0.3, 0.04, seed=3).record
    right = fit_vehicle(record)
    wrong = fit_vehicle(record, latency=0.0)
    print(f'latency fitted: tau {right.tau:.4f} latency {right.latency:.4f} RMS '
          f'{right.residual_rms:.2e}; latency held at 0: tau {wrong.tau:.4f} RMS '
          f'{wrong.residual_rms:.2e}')
    assert close(right.tau, 0.3) and close(right.latency, 0.04)
    assert wrong.latency == 0.0
    assert not close(wrong.tau, 0.3)
    assert wrong.residual_rms > 4.0 * right.residual_rms


def test_tracking_bound_covers_a_vehicle_that_is_not_first_order():
    """
    The bound τ̂ r + ε covers |x − p| on a vehicle whose velocity loop is not first order.

    The vehicle: v' = k (u − v) with its acceleration limited to 4 m/s² (a tilt limit),
    flown under the random commands (up to 2 m/s, so the limit binds). Its true |x − p|
    at the poses, p the fitted model's lead point (p' = u(t − ℓ)), stays within the
    bound, and ε is well above the noise (the model error is in it): the model's own lag
    at the instant, τ̂|v̂|, does not cover |x − p| everywhere.
    """
    limit = 4.0

    def accelerate(u, v):
        a = 4.0 * (u - v)
        norm = np.linalg.norm(a)
        return a if norm <= limit else a * (limit / norm)

    truth = exact_flight(0.25, 0.0, seed=5, accelerate=accelerate, noise=2e-4,
                         pose_period=0.02)
    record = truth.record
    fit = fit_vehicle(record)
    t, x_hat, v_hat = model_states(record, fit.tau, fit.latency)
    inside = np.isin(record.pose_times, t)
    lead = x_hat + fit.tau * v_hat
    true_gap = np.linalg.norm(truth.x[inside] - lead, axis=1)
    speed = 2.0 * np.sqrt(2)       # the largest command norm the walk allows (±2 per axis)
    bound = tracking_bound(fit, speed)
    print(f'tau {fit.tau:.4f} latency {fit.latency:.4f}; residual RMS {fit.residual_rms:.2e}, '
          f'eps {fit.residual_bound:.4f}; max |x - p| {true_gap.max():.4f}, bound {bound:.4f}')
    assert true_gap.max() <= bound
    assert fit.residual_bound > 10 * 2e-4
    # without the residual the model's lag is not the gap of this vehicle
    assert np.any(true_gap > fit.tau * np.linalg.norm(v_hat, axis=1) + 1e-9)


def test_residual_bound_holds_between_samples():
    """ε of samples of a smooth residual bounds it between them (a sine sampled coarsely)."""
    fine = np.linspace(0.0, 2.0, 20001)
    wave = np.stack([1e-3 * np.sin(7.0 * fine), 1e-3 * np.cos(3.0 * fine)], axis=1)
    coarse = slice(None, None, 500)                        # every 50 ms
    eps = residual_bound(fine[coarse], wave[coarse])
    assert np.linalg.norm(wave, axis=1).max() <= eps
    # and it is not far above the sampled maximum (a gap's rate term only)
    assert eps <= np.linalg.norm(wave[coarse], axis=1).max() + 7.5e-3 * 0.05


def test_errors_say_what_is_wrong():
    """No commands, only zeros, too few poses: IdentifyError (exit 2 on the command line)."""
    good = exact_flight(0.3, 0.02).record
    with pytest.raises(IdentifyError, match='no commands'):
        fit_vehicle(Recording(good.pose_times, good.positions, np.zeros(0), np.zeros((0, 2))))
    with pytest.raises(IdentifyError, match='never commanded'):
        fit_vehicle(Recording(good.pose_times, good.positions, good.command_times,
                              np.zeros_like(good.commands)))
    short = slice(0, 40)
    with pytest.raises(IdentifyError, match='too short'):
        fit_vehicle(Recording(good.pose_times, good.positions, good.command_times[short],
                              good.commands[short]))


LAG = 0.3
"""The stand-ins' velocity time constant [s]."""

LATENCY = 0.03
"""The stand-ins' command latency [s], after each command's arrival."""


def identify(args, env) -> tuple[dict, str]:
    """Run ``team-control identify ARGS``; return its YAML and its text (exit 0 asserted)."""
    result = cli(['identify', *args], env)
    assert result.returncode == 0, result.stderr
    return yaml.safe_load(result.stdout), result.stdout


@dataclass(frozen=True)
class StandInFlight:
    """A realtime flight of lagging stand-ins: its scenario, run directory, what they got."""

    path: object
    out: object
    received: dict


@pytest.fixture(scope='module')
def stand_in_flight(installed, tmp_path_factory) -> StandInFlight:
    """
    Fly paper_fig1 (200 steps of 20 ms: a 4 s flight) with ``fly --external`` on stand-ins.

    The installed planner, controllers and recorder; the stand-ins
    (test/support/uav_stand_in.py with a lag and a latency) apply each command LATENCY after it
    arrives and follow it through their lag LAG.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from support.uav_stand_in import UavStandIn

    tmp_path = tmp_path_factory.mktemp('identify_flight')
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=200, time_scale=4.0)
    sc = load_scenario(path)
    scale, z = sc.flight.length_scale, sc.flight.altitude
    starts = {name: np.array([*(scale * sc.starts[i]), z]) for i, name in enumerate(sc.names)}
    out = tmp_path / 'ext'
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    stand_in = UavStandIn(starts, lag=LAG, latency=LATENCY, context=context)
    executor.add_node(stand_in)
    fly = start_cli(['fly', path, '-o', out, '--external', '--start-now', '--no-figures'],
                    installed.env(), tmp_path / 'fly.log')
    try:
        deadline = time.monotonic() + 120
        while fly.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        status = fly.wait(5)
        received = {name: stand_in.commands(name) for name in sc.names}
    finally:
        stop_process(fly)
        executor.shutdown(timeout_sec=1.0)
        stand_in.destroy_node()
        context.try_shutdown()
    assert status == 0, (tmp_path / 'fly.log').read_text()
    return StandInFlight(path, out, received)


@pytest.mark.realtime
def test_identify_a_realtime_flight_of_lagging_stand_ins(installed, stand_in_flight):
    """
    ``team-control identify`` on the stand-ins' bag (a subprocess): their τ and ℓ.

    Every member's τ within 10 % of the stand-ins' LAG, and ℓ within 10 % of LATENCY of
    the stand-ins' true latency from the time identify holds a command from, its arrival
    at the recorder: LATENCY after the stand-in received it, which is on average the
    measured offset after the recorder did (one machine: under a millisecond idle, a few
    on a loaded machine; the test process spins the stand-ins). The block is
    valid in a scenario (the loader takes it as members[i].vehicle); its pose_latency is
    the largest age of the bag's poses; its max_tracking_error is τ r + ε, r = max_speed
    in m/s, ε (what the model misses) under 5 cm; ``--member`` prints that member's block
    alone, with the same numbers.
    """
    from team_control.records.recorded_motion import read_motion

    path, out = stand_in_flight.path, stand_in_flight.out
    sc = load_scenario(path)
    block, text = identify([out / 'bag'], installed.env())
    print(text)
    motion = read_motion(out / 'bag')
    r = float(sc.max_speeds[0]) * sc.flight.length_scale / sc.flight.time_scale
    for entry in block['members']:
        name, vehicle = entry['name'], entry['vehicle']
        # the stand-in's arrival against the recorder's (one machine: a fraction of a ms)
        mine = motion.members[name]
        bag_received = dict(zip(mine.command_stamps.tolist(), mine.command_received.tolist()))
        offsets = [wall - bag_received[stamp] / 1e9
                   for stamp, wall, _ in stand_in_flight.received[name] if stamp in bag_received]
        true_latency = LATENCY + float(np.mean(offsets))
        print(f'{name}: tau {vehicle["velocity_time_constant"]} (true {LAG}), latency '
              f'{vehicle["command_latency"]} (true {true_latency:.4f} = {LATENCY} after the '
              f'stand-in received the commands, {1e3 * np.mean(offsets):.2f} ms after the '
              f'recorder on average, median {1e3 * np.median(offsets):.2f} ms)')
        assert close(vehicle['velocity_time_constant'], LAG)
        # a loaded machine delays the stand-in's receipt by a varying amount (seen: 0.3-1.6
        # ms idle, 7-9 ms with other suites beside): the latency identify can see from the
        # recorder's receipt then lies within the offsets' spread, to 10 % of LATENCY
        low, high = LATENCY + np.percentile(offsets, [10, 90])
        assert low - 0.1 * LATENCY <= vehicle['command_latency'] <= high + 0.1 * LATENCY
        ages = (mine.pose_received - mine.pose_stamps) / 1e9
        assert vehicle['pose_latency'] == pytest.approx(ages.max(), abs=1e-4)
        tau = vehicle['velocity_time_constant']
        # max_tracking_error = τ r + ε, ε the model's largest position residual (the YAML
        # comment says it): under 5 cm when the flight's poses came on time (RMS under
        # 1 cm); a starved machine publishes late and the residual grows with it
        eps = float(text.split(f'- name: {name}')[1].split('+ eps ')[1].split()[0])
        rms = float(text.split(f'- name: {name}')[1].split('residual RMS ')[1].split()[0])
        assert tau * r <= vehicle['max_tracking_error']
        assert vehicle['max_tracking_error'] == pytest.approx(tau * r + eps, abs=1e-3)  # 4 digits
        assert eps <= 0.05 or rms > 0.01, (eps, rms)
    # paste-able: the members' blocks load as members[i].vehicle
    data = yaml.safe_load(path.read_text())
    for member, entry in zip(data['members'], block['members']):
        assert member['name'] == entry['name']
        member['vehicle'] = entry['vehicle']
    loaded = scenario_from_text(yaml.safe_dump(data))
    assert [v.command_latency for v in loaded.vehicles] == [
        entry['vehicle']['command_latency'] for entry in block['members']]
    # --member: one vehicle: block, the same numbers
    one, _ = identify([out / 'bag', '--member', sc.names[1]], installed.env())
    assert one['vehicle'] == block['members'][1]['vehicle']


def copy_bag(source, target, keep) -> None:
    """
    Write a copy of the bag ``source`` at ``target`` with the messages ``keep`` accepts.

    ``keep(topic, receive time ns)``; the recorder's custom data
    (the scenario, the mode) is copied (rosbags' Writer).
    """
    from rosbags.rosbag2 import Reader, Writer
    from rosbags.rosbag2.enums import StoragePlugin

    meta = yaml.safe_load((source / 'metadata.yaml').read_text())
    custom = meta['rosbag2_bagfile_information'].get('custom_data') or {}
    writer = Writer(target, version=9, storage_plugin=StoragePlugin.MCAP)
    for key, value in custom.items():
        writer.set_custom_data(key, value)
    writer.open()
    with Reader(source) as reader:
        made = {}
        for connection, received, raw in reader.messages():
            if not keep(connection.topic, received):
                continue
            if connection.id not in made:
                made[connection.id] = writer.add_connection(
                    connection.topic, connection.msgtype, msgdef=connection.msgdef.data,
                    rihs01=connection.digest,
                    offered_qos_profiles=connection.ext.offered_qos_profiles)
            writer.write(made[connection.id], received, raw)
    writer.close()


@pytest.mark.realtime
def test_command_line_refuses_what_it_cannot_identify(installed, stand_in_flight, tmp_path):
    """
    Exit 2 with one line naming what is wrong.

    An unknown member, a member without commands (the others still identified with
    --member), a flight too short, a directory that is no bag, a window of 0 s.
    """
    bag = stand_in_flight.out / 'bag'
    env = installed.env()
    quiet = tmp_path / 'quiet'
    copy_bag(bag, quiet, lambda topic, _: topic != '/uav2/cmd_vel')
    short = tmp_path / 'short'
    from team_control.records.recorded_motion import read_motion

    # 0.5 s of the flight: up to half a second after the first command that moves
    first = min(int(m.command_received[np.flatnonzero(np.any(m.commands != 0, axis=1))[0]])
                for m in read_motion(bag).members.values())
    copy_bag(bag, short, lambda _, received: received < first + 0.5e9)
    cases = [([bag, '--member', 'uav9'], "no member 'uav9'"),
             ([quiet], 'uav2: no /uav2/cmd_vel in the bag'),
             ([quiet, '--member', 'uav1'], None),
             ([short], 'too short'),
             ([tmp_path], 'not a bag'),
             ([bag, '--window', '0'], '--window')]
    for args, expected in cases:
        result = cli(['identify', *args], env)
        if expected is None:
            assert result.returncode == 0, result.stderr
            continue
        lines = result.stderr.strip().splitlines()
        print(args[1:], '->', lines)
        assert result.returncode == 2 and len(lines) == 1 and expected in lines[0], result.stderr
        assert 'Traceback' not in result.stderr


def mujoco_flight(installed, tmp_path, **quadrotor) -> tuple[object, object]:
    """Fly paper_fig1 (200 steps of 50 ms) lockstep on MuJoCo quadrotors; (scenario, run dir)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=200, backend='mujoco',
                         **({'quadrotor': quadrotor} if quadrotor else {}))
    out = tmp_path / 'run'
    flown = cli(['fly', path, '-o', out, '--no-figures'], installed.env())
    assert flown.returncode == 0, flown.stdout + flown.stderr
    return path, out


def kinematic_rms(motion) -> float:
    """Return the position residual RMS [m] of the kinematic model x' = u on a member's poses."""
    from team_control.numerics.identify import TAU_MIN
    from team_control.records.vehicle_report import recording

    record = recording(motion, 'stamp')
    t, x, _ = model_states(record, TAU_MIN, 0.0)
    return float(np.sqrt(np.mean(np.sum((record.positions[np.isin(record.pose_times, t)] - x)
                                        ** 2, axis=1))))


def test_identify_mujoco_quadrotors(installed, tmp_path):
    """
    Identify the quadrotors of lockstep MuJoCo flights (installed executables; stamps).

    * A quadrotor flown in the linear range of its inner loop (velocity_gain 2: paper_fig1's
      commands ask at most ~6.9 m/s², about its tilt limit): its velocity loop linearised is
      v' = (K_v + d/m)(u − v) through an attitude loop of mean delay 1/K_R (a type-1 loop of
      velocity constant K_R), so its response to a command has mean delay
      (1 + d/(m K_R)) / (K_v + d/m) = 0.446 s; the first-order fit's τ̂ + ℓ̂ (its own mean
      delay) is within 10 % of that, and the fit explains the poses far better than x' = u.
    * The default quadrotor (velocity_gain 4, tilt-limited at the start): the block printed
      (what docs/safety.md §6 reports); the fit beats x' = u by a factor of 3 or more and
      max_tracking_error covers the |x − p| seen; and that block keeps the flight safe:
      ``simulate`` with it (each member's max_tracking_error as its ρ) holds γ with no QP
      failure, inside the tube, its tracking error within the bound (seen on the shipped
      1000 steps: closest 0.212, γ 0.05; tracking 0.040 within 0.046).
    """
    from team_control.records.recorded_motion import read_motion
    from team_control.scenario import Quadrotor

    vehicle = Quadrotor(velocity_gain=2.0)
    drag = vehicle.drag / vehicle.mass
    expected = (1.0 + drag / vehicle.attitude_gain) / (vehicle.velocity_gain + drag)
    _, slow = mujoco_flight(installed, tmp_path / 'slow', velocity_gain=2.0)
    block, text = identify([slow], installed.env())
    print(text)
    motion = read_motion(slow / 'bag')
    for entry in block['members']:
        v = entry['vehicle']
        delay = v['velocity_time_constant'] + v['command_latency']
        kinematic = kinematic_rms(motion.members[entry['name']])
        print(f"{entry['name']}: tau + l = {delay:.4f} s (linearised cascade {expected:.4f}); "
              f"x' = u residual RMS {kinematic:.4f} m")
        assert close(delay, expected)
        assert 'pose_latency' not in v        # lockstep: not measurable
    fits = [line for line in text.splitlines() if line.strip().startswith('# fit:')]
    rms = [float(line.split('residual RMS ')[1].split()[0]) for line in fits]
    assert all(r < 0.1 * kinematic_rms(motion.members[e['name']])
               for r, e in zip(rms, block['members']))

    _, default = mujoco_flight(installed, tmp_path / 'default')
    block, text = identify([default], installed.env())
    print('the default quadrotor:\n' + text)
    motion = read_motion(default / 'bag')
    fits = [line for line in text.splitlines() if line.strip().startswith('# fit:')]
    for entry, line in zip(block['members'], fits):
        rms = float(line.split('residual RMS ')[1].split()[0])
        seen = float(line.split('|x - p| seen ')[1].split()[0])
        assert rms * 3.0 <= kinematic_rms(motion.members[entry['name']])
        assert entry['vehicle']['max_tracking_error'] >= seen
    # the block keeps that flight safe: its max_tracking_error as each member's ρ (the keys
    # a block gives replace the derived values; mujoco flies in lockstep: no latencies)
    from team_control.cli import main

    path = default.parent / 'paper_fig1_copy.yaml'
    data = yaml.safe_load(path.read_text())
    for member, entry in zip(data['members'], block['members']):
        member['vehicle'] = {'max_tracking_error': entry['vehicle']['max_tracking_error']}
    identified = default.parent / 'identified.yaml'
    identified.write_text(yaml.safe_dump(data, sort_keys=False))
    out = default.parent / 'identified_run'
    assert main(['simulate', str(identified), '-o', str(out), '--no-figures']) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    print('simulate with the identified blocks:', {key: metrics[key] for key in (
        'min_pairwise_distance', 'qp_failures', 'max_containment', 'max_tracking_error',
        'tracking_bound', 'terminal_error')})
    assert metrics['min_pairwise_distance'] >= metrics['min_separation']
    assert metrics['qp_failures'] == 0 and metrics['max_containment'] <= 1.0
    assert metrics['max_tracking_error'] <= min(metrics['tracking_bound'])
