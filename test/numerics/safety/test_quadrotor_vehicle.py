"""
MuJoCo knows its vehicle (docs/safety.md §6, numerics/safety/quadrotor_vehicle.py).

- the vehicle derived from ``flight.quadrotor``: τ, the tilt-limited acceleration, the
  speed limit and the velocity ball are the documented formulas; ``plan`` prints them
  with the characterised bounds; a block's keys replace derived values; a latency is
  refused (the quadrotors fly in lockstep);
- the bounds hold on MuJoCo for commands the characterisation did not fly (other seeds
  and shapes, in 2-D and 3-D, in still air and in winds within the declared one), and
  without the velocity ball they do not (it is what keeps the quadrotor within them);
- the QP's fallback u = 0 is the braking the proof assumes: the reference stops, the
  quadrotor brakes onto it within its bounds, in a declared wind too (and without the
  tracker the wind carries it off);
- paper_fig1 as shipped with ``flight: {backend: mujoco}`` added: ``simulate`` keeps γ
  on the states at every physics step with no QP failure, inside the tube, within the
  bounds, and the team arrives; in declared gusts too; swarm3d's tube moves faster than
  the quadrotors can brake from: exit 2 with the numbers.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import re

import numpy as np
import pytest
from team_control.cli import main
from team_control.errors import ScenarioError
from team_control.numerics.geometry.balls import into_ball, into_balls
from team_control.numerics.safety.filter import SafetyFilter
from team_control.numerics.safety.lead_team import lead_tick, LeadTeam
from team_control.numerics.safety.quadrotor_vehicle import limits
from team_control.numerics.safety.vehicle_bound import MemberBound, team_bounds
from team_control.numerics.world.mujoco_team import MujocoTeam
from team_control.scenario import Flight, Quadrotor
from team_control.scenario_loader import scenario_from_dict
import yaml

CONFIG = Path(__file__).resolve().parents[3] / 'config'
QUAD = Quadrotor()
G = 9.81


def shipped(name: str, **extra) -> dict:
    """Return config/<name>.yaml with ``flight.backend: mujoco`` and ``extra`` top-level keys."""
    data = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    data['flight']['backend'] = 'mujoco'
    data.update(extra)
    return data


def write(tmp_path: Path, data: dict) -> Path:
    """Write a scenario mapping to a file."""
    path = tmp_path / f'{data["name"]}_mujoco.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# --------------------------------------------------------------------------- the derivation

def test_the_default_quadrotor_is_derived_as_documented(tmp_path, capsys):
    """
    The default quadrotor's numbers in the tube frame are the documented formulas.

    τ = 1/(K_v + c/m), a = g tan(0.6); A = a/16, top = min(3, a m/(4c)),
    β = (a − (c/m) top − K_v τ A)/K_v, r = min(3, 0.9 β); plan says so.
    """
    sc = scenario_from_dict(shipped('paper_fig1'))
    assert not sc.kinematic_vehicles
    vehicle = sc.vehicles[0]
    tau = 1.0 / (4.0 + 0.3 / 1.0)
    accel = G * math.tan(0.6)
    frame = accel / 16.0
    top = min(3.0, accel / 4.0 / 0.3)                             # 3: the file's max_speed
    ball = (accel - 0.3 * top - 4.0 * tau * frame) / 4.0          # 1.355 m/s
    speed = min(3.0, 0.9 * ball)                                  # 1.220 m/s
    assert vehicle.velocity_time_constant == pytest.approx(tau, rel=1e-12)
    assert vehicle.max_acceleration == pytest.approx(accel, rel=1e-12)
    assert vehicle.frame_acceleration == pytest.approx(frame, rel=1e-12)
    assert vehicle.top_speed == pytest.approx(top, rel=1e-12)
    assert vehicle.velocity_ball == pytest.approx(ball, rel=1e-12)
    assert vehicle.speed_limit == pytest.approx(speed, rel=1e-12)
    assert vehicle.reference_gain == pytest.approx(1.0 / tau, rel=1e-12)   # k = 1/τ
    assert vehicle.command_latency == vehicle.pose_latency == 0.0
    # the characterised bounds: at least the linear loop's worst case (ℓ1 gain of x − q
    # is τ per m/s), at most the 1.6 m a reversal at 3 m/s costs without the ball
    assert tau * speed < vehicle.max_tracking_error < 1.0
    assert 0.2 < vehicle.lead_stray < 1.0
    bound = team_bounds(sc)[0]                                     # plan units: / 10
    assert bound.speed == pytest.approx(speed, rel=1e-12)
    assert bound.top == pytest.approx(top, rel=1e-12)
    assert bound.frame == pytest.approx(frame * 10.0 / 10.0 * 10.0, rel=1e-12)   # T²/L
    assert bound.lag == pytest.approx(vehicle.max_tracking_error / 10.0, rel=1e-12)
    assert bound.stray == pytest.approx(vehicle.lead_stray / 10.0, rel=1e-12)
    assert bound.gain == pytest.approx(10.0 / tau)
    assert bound.disturbance == 0.0 and bound.rho == bound.lag     # the wind is inside ρ
    assert main(['plan', str(write(tmp_path, shipped('paper_fig1')))]) == 0
    out = capsys.readouterr().out
    assert 'tau = 1/(velocity_gain + drag/mass) = 0.2326 s' in out
    assert (f'speed limit relative to the frame min(max_speed 3, 0.9 x ball) = {speed:.4g} m/s'
            in out)
    assert f'lead point within {bound.stray:.4g} ({vehicle.lead_stray:.3g} m) of it' in out


def test_a_team_that_starts_outside_its_tube_flies_without_a_frame():
    """Figure 2 starts outside: r = min(3, a τ), β = (a − (c/m) r)/K_v, as before the frame."""
    sc = scenario_from_dict(shipped('paper_fig2'))
    vehicle = sc.vehicles[0]
    tau = 1.0 / (4.0 + 0.3 / 1.0)
    accel = G * math.tan(0.6)
    assert vehicle.frame_acceleration == 0.0 and vehicle.top_speed == math.inf
    assert vehicle.speed_limit == pytest.approx(min(3.0, accel * tau), rel=1e-12)
    assert vehicle.velocity_ball == pytest.approx((accel - 0.3 * accel * tau) / 4.0, rel=1e-12)
    assert team_bounds(sc)[0].frame == 0.0


def test_block_keys_replace_derived_values_and_latencies_are_refused():
    """``vehicle: {max_tracking_error}`` replaces ρ; a latency is one line naming the key."""
    sc = scenario_from_dict(shipped('paper_fig1', vehicle={'max_tracking_error': 0.9}))
    assert [v.max_tracking_error for v in sc.vehicles] == [0.9] * 3
    assert team_bounds(sc)[0].lag == pytest.approx(0.09)
    data = shipped('paper_fig1')
    data['members'][1]['vehicle'] = {'command_latency': 0.02}
    with pytest.raises(ScenarioError, match=r'^members\[1\]\.vehicle\.command_latency: '
                                            'flight.backend mujoco flies the quadrotors in '
                                            'lockstep'):
        scenario_from_dict(data)


# --------------------------------------------------------------------------- the bounds

def fly_commands(n: int, period: float, wind: float, seed: int, ball: bool = True,
                 gain: float | None = None, members: int = 40, seconds: float = 6.0,
                 frame: bool = False, framed_point: bool = True
                 ) -> tuple[float, float, float, float]:
    """
    Fly random commands within the derived speed limit as members do (ball, tracker).

    The commands are not the characterisation's: each member holds a command for an
    exponentially distributed time (mean 0.01–0.5 s), then jumps to a new one — the
    reverse of the last (a third of them), r in a random direction, or a random speed
    in a random direction; winds within ``wind`` [m/s] jump likewise (mean 0.3 s).
    Returns (max |p − q|, max |x − q|, E, ρ) [m] over members and physics steps.

    ``frame``: the commands are relative to a tube frame the characterisation did not
    fly — f(t) = F (sin(A t/F), 1 − cos(A t/F)) / √2 (3-D: and the same on z), its
    acceleration A, F = 3 m/s — flown as lead_tick flies it (p = x + τ (v − f), the ball
    about v − f − k (q − p), |f + ũ| ≤ 3, τ ḟ fed forward); ``framed_point`` False
    plants the bug of a tracker that takes the lead point p = x + τ v as in still air.
    """
    found = limits(QUAD, 3.0, period, n, wind)
    gain = found.gain if gain is None else gain
    rng = np.random.default_rng(seed)
    flight = Flight(time_scale=1.0, length_scale=1.0, backend='mujoco', quadrotor=QUAD)
    air = np.zeros((members, n))
    team = MujocoTeam(np.zeros((members, n)), flight=flight,
                      wind=(lambda positions, t: air) if wind else None)
    team.record = True
    r, tau = found.speed, found.tau
    mean = np.geomspace(0.01, 0.5, members)
    kind = np.arange(members) % 3
    u = np.zeros((members, n))
    u[:, 0] = r
    q = np.zeros((members, n))
    due = rng.exponential(mean)
    gusts = rng.exponential(0.3, members)
    stray = error = 0.0
    for k in range(int(seconds / period)):
        t = k * period
        jump = t >= due
        d = rng.normal(size=(members, n))
        d /= np.linalg.norm(d, axis=1)[:, None]
        new = np.where((kind == 0)[:, None], -u, np.where((kind == 1)[:, None], r * d,
                                                          r * rng.random((members, 1)) * d))
        u = np.where(jump[:, None], new, u)
        due = np.where(jump, t + rng.exponential(mean), due)
        if wind:
            blow = t >= gusts
            g = rng.normal(size=(members, n))
            g *= (wind * rng.random(members) / np.linalg.norm(g, axis=1))[:, None]
            air[:] = np.where(blow[:, None], g, air)
            gusts = np.where(blow, t + rng.exponential(0.3, members), gusts)
        f, ahead = frame_at(t, n, found) if frame else 0.0, (
            frame_at(t + period, n, found) if frame else 0.0)
        p = team.positions + tau * (team.velocities - (f if framed_point else 0.0))
        pull = gain * (q - p)
        sent = into_balls(u, team.velocities - f - pull, found.ball) if ball else u
        if frame:
            sent = f + into_balls(sent, -np.broadcast_to(f, sent.shape), found.top)
        team.substeps.clear()
        team.step(sent + pull + tau * (ahead - f) / period, period)
        sub = len(team.substeps)
        for j, (xs, vs) in enumerate(team.substeps, start=1):
            qs = q + (j * period / sub) * sent
            fs = f + (j / sub) * (ahead - f)
            stray = max(stray, float(np.linalg.norm(xs + tau * (vs - fs) - qs, axis=1).max()))
            error = max(error, float(np.linalg.norm(xs - qs, axis=1).max()))
        q = q + period * sent
    return stray, error, found.stray, found.error


def frame_at(t: float, n: int, found) -> np.ndarray:
    """
    Return fly_commands' frame velocity f(t) (n,) [m/s]: a circle through 0, |f| ≤ 3.

    f = (F/2) (sin(w t) e1 + (1 − cos(w t)) e2), F = 3 m/s, w = 2A/F: |f'| = A exactly;
    e1 = x (3-D: (x + z)/√2), e2 = y.
    """
    F = 3.0
    w = 2.0 * found.frame / F
    e1, e2 = np.zeros(n), np.zeros(n)
    e1[0], e2[1] = 1.0, 1.0
    if n == 3:
        e1[2] = 1.0
        e1 /= math.sqrt(2.0)
    return 0.5 * F * (math.sin(w * t) * e1 + (1.0 - math.cos(w * t)) * e2)


@pytest.mark.parametrize('n, period, wind', [(2, 0.01, 0.0), (2, 0.01, 1.5), (3, 0.02, 0.0)])
def test_other_commands_and_winds_stay_within_the_derived_bounds(n, period, wind):
    """Random commands and winds the characterisation did not fly: |p − q| ≤ E, |x − q| ≤ ρ."""
    stray, error, E, rho = fly_commands(n, period, wind, seed=11)
    assert stray <= E, (stray, E)
    assert error <= rho, (error, rho)


@pytest.mark.parametrize('n, period, wind', [(2, 0.01, 0.0), (3, 0.02, 0.0), (2, 0.01, 1.5)])
def test_in_a_moving_frame_commands_and_winds_stay_within_the_derived_bounds(n, period, wind):
    """
    Relative commands in a tube frame the characterisation did not fly: within E and ρ.

    The frame turns a full circle at up to 3 m/s with the acceleration A the bounds are
    for; the tracker's point is the lead point relative to the frame, x + τ (v − f).
    """
    stray, error, E, rho = fly_commands(n, period, wind, seed=12, frame=True, seconds=8.0)
    assert stray <= E, (stray, E)
    assert error <= rho, (error, rho)


def test_a_tracker_that_ignores_the_frame_leaves_its_bounds():
    """Planted: the tracker's point x + τ v (not x + τ (v − f)): the τ f offset breaks E."""
    stray, error, E, rho = fly_commands(2, 0.01, 0.0, seed=12, frame=True, seconds=8.0,
                                        framed_point=False)
    assert stray > E, (stray, E)


def test_without_the_velocity_ball_the_quadrotor_leaves_its_bounds():
    """The same commands sent unscaled: the tilt saturates and the lead point falls behind."""
    stray, error, E, rho = fly_commands(2, 0.01, 0.0, seed=11, ball=False)
    assert stray > E, (stray, E)


@pytest.mark.parametrize('n, period', [(2, 0.01), (3, 0.02)])
def test_a_tracker_as_fast_as_the_velocity_loop_keeps_the_bounds_near_the_lag(n, period):
    """
    A tracker k = 1/τ keeps the characterised bounds near τ r, the lag's cruise |x − p|.

    The stray a command step leaves on the lead point decays within τ; with a soft
    tracker (k = 1/s, an earlier default) it piles up while the commands chatter:
    E = 0.73 m, ρ = 0.69 m (2-D, 2.0 and 1.9 τ r) and 2.2 m, 2.0 m (3-D, 7 τ r). The
    bound of |x − q| can be no less than the cruise offset τ r (any tracker of the lead
    point shows it), and stays within 1.4 τ r (2-D: 0.40 m, 0.49 m) and 4 τ r (3-D:
    1.1 m, 0.99 m).
    """
    found = limits(QUAD, 3.0, period, n, frame=False)
    lag = found.tau * found.speed
    assert lag < found.error <= (1.4 if n == 2 else 4.0) * lag, (found.error, lag)
    assert found.stray <= (1.2 if n == 2 else 4.0) * lag, (found.stray, lag)
    assert found.gain == pytest.approx(1.0 / found.tau)


@pytest.mark.parametrize('wind', [0.0, 1.5])
def test_the_fallback_stops_the_reference_and_the_quadrotor_brakes_onto_it(wind):
    """
    After 2 s at the speed limit, u = 0: q stops, |p − q| ≤ E and |x − q| ≤ ρ, v → 0.

    In a steady wind (declared) against the motion too; without the tracker (k = 0) the
    same wind carries the quadrotor off its stopped reference, beyond E.
    """
    found = limits(QUAD, 3.0, 0.01, 2, wind)
    flight = Flight(time_scale=1.0, length_scale=1.0, backend='mujoco', quadrotor=QUAD)
    air = np.array([[-wind, 0.0], [-wind, 0.0]])
    team = MujocoTeam(np.zeros((2, 2)), flight=flight, wind=lambda positions, t: air)
    gains = np.array([found.gain, 0.0])
    q = np.zeros((2, 2))
    stray, error, tilt = np.zeros(2), np.zeros(2), 0.0
    for k in range(1500):
        u = np.array([[found.speed, 0.0]] * 2) if k < 200 else np.zeros((2, 2))
        p = team.positions + found.tau * team.velocities
        pull = gains[:, None] * (q - p)
        u = into_balls(u, team.velocities - pull, found.ball)
        team.step(u + pull, 0.01)
        q = q + 0.01 * u
        if k == 199:
            stopped = q.copy()
        p = team.positions + found.tau * team.velocities
        stray = np.maximum(stray, np.linalg.norm(p - q, axis=1))
        error = np.maximum(error, np.linalg.norm(team.positions - q, axis=1))
        tilt = max(tilt, float(np.arccos(team._xmat[0, 2, 2])))
    assert np.array_equal(q, stopped) and q[0, 0] > 1.9 * found.speed   # u = 0: q stops
    assert stray[0] <= found.stray and error[0] <= found.error
    assert np.linalg.norm(team.velocities[0]) < 0.05           # at rest on its reference
    assert tilt <= QUAD.max_tilt + 0.05                        # it braked within its tilt
    if wind:
        assert stray[1] > found.stray                          # no tracker: blown off


def test_into_ball_scales_towards_zero_and_keeps_convex_rows():
    """The largest s ≤ 1 that puts s u in the ball; a convex row holding at 0 and u holds."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        u, centre = rng.normal(size=2) * 2.0, rng.normal(size=2)
        radius = float(np.linalg.norm(centre)) + rng.random()      # 0 inside the ball
        out = into_ball(u, centre, radius)
        s = float(out @ u / (u @ u))
        assert np.allclose(out, s * u) and 0.0 <= s <= 1.0
        assert np.linalg.norm(out - centre) <= radius * (1.0 + 1e-12)
        if s < 1.0:                                                # the largest such s
            assert np.linalg.norm((s + 1e-6) * u - centre) > radius
        A, c = rng.normal(size=2), abs(rng.normal())
        b = max(float(A @ u + c * np.linalg.norm(u)), 0.0)
        assert A @ out + c * np.linalg.norm(out) <= b + 1e-12


def test_a_tracked_tick_sends_the_reference_tracker_command():
    """lead_tick: row i is q_i; u in the ball about v − k(q − p); sent u + k(q − p); q += h u."""
    tracked = MemberBound(tau=0.02, speed=1.5, disturbance=0.0, pose_age=0.0, latency=0.0,
                          hold_time=0.01, lag=0.05, measured=True, stray=0.02, gain=10.0,
                          ball=1.2)
    lead = LeadTeam.of((tracked, tracked), 0.05, 0.01)
    X = np.array([[0.0, 0.0], [1.0, 0.0]])
    V = np.array([[1.0, 0.0], [0.0, 0.0]])
    q = np.array([0.03, 0.01])

    class Toward:

        def command(self, k, P):
            self.P = P.reshape(2, 2)
            return np.array([-1.5, 0.0])       # a reversal: 2.5 from v, beyond the ball

    gains = Toward()
    safety = SafetyFilter(0, lead.settings(0.05, 1.0, 'none'))
    tick = lead_tick(lead, 0, gains, safety, 0, X, V, None, q)
    p = X[0] + 0.02 * V[0]
    assert np.array_equal(gains.P[0], q) and np.array_equal(gains.P[1], X[1])
    pull = 10.0 * (q - p)
    assert np.allclose(tick.u, into_ball(np.array([-1.5, 0.0]), V[0] - pull, 1.2))
    assert np.linalg.norm(tick.u + pull - V[0]) == pytest.approx(1.2)
    assert np.array_equal(tick.command, tick.u + pull)
    assert np.array_equal(tick.reference, q + 0.01 * tick.u)
    assert lead.delta(0)[1] == pytest.approx(1.5 * 0.01 + 0.02)   # δ_ij + E_j


# --------------------------------------------------------------------------- the shipped flights

def simulate(tmp_path: Path, data: dict) -> dict:
    """Return the metrics.json of ``team-control simulate`` on ``data``."""
    out = tmp_path / 'run'
    assert main(['simulate', str(write(tmp_path, data)), '-o', str(out), '--no-figures']) == 0
    metrics: dict = json.loads((out / 'metrics.json').read_text())
    return metrics


def test_paper_fig1_as_shipped_flies_safely_on_the_quadrotors(tmp_path):
    """
    γ on the states at every physics step, 0 QP failures, inside the tube, within the bounds.

    The kinematic flight of the filter on positions comes to 0.0204 with 2 355 QP failures
    and containment 3.3 on these quadrotors; the team arrives (its terminal
    error, 0.32 at most with k = 1/τ and 0.49 with k = 1 /s, is the cost of the lower
    speed limit and the wider pairs: 0.25 kinematic). The jam's outcome is chaotic: a step
    length one ulp shorter (the horizon's dt instead of the grid's t_k+1 − t_k, which the
    simulator node steps) moved it from 0.49 to 0.32 with k = 1 /s; 0.6 is what a team
    that does not arrive stays above (at the start: 1.46).
    """
    metrics = simulate(tmp_path, shipped('paper_fig1'))
    assert metrics['min_pairwise_distance'] >= 0.05
    assert metrics['qp_failures'] == 0
    assert metrics['max_containment'] <= 1.0
    assert metrics['max_tracking_error'] <= min(metrics['tracking_bound'])
    assert metrics['max_lead_stray'] <= min(metrics['lead_stray_bound'])
    assert max(metrics['terminal_error']) < 0.6
    assert metrics['closed_loop_cost_exact'] is False


def test_paper_fig1_in_gusts_within_the_declared_bound(tmp_path):
    """Gusts σ = 0.3 m/s, their bound 1.5 m/s declared (``max_disturbance``): the same holds."""
    data = shipped('paper_fig1', wind={'gusts': {'intensity': 0.3, 'correlation_time': 0.1,
                                                 'seed': 7}},
                   vehicle={'max_disturbance': 1.5})
    sc = scenario_from_dict(data)
    from team_control.numerics.world.wind import wind_of

    wind = wind_of(sc)
    largest = max(float(np.linalg.norm(wind(sc.starts, t), axis=1).max())
                  for t in np.arange(0.0, 1.0, 0.001))
    assert largest <= 1.5                       # the declared bound holds (m/s = plan here)
    metrics = simulate(tmp_path, data)
    assert metrics['min_pairwise_distance'] >= 0.05
    assert metrics['qp_failures'] == 0
    assert metrics['max_containment'] <= 1.0
    assert metrics['max_tracking_error'] <= min(metrics['tracking_bound'])
    assert metrics['max_lead_stray'] <= min(metrics['lead_stray_bound'])


def test_a_tube_faster_than_the_quadrotors_brake_from_flies_in_the_tube_frame(tmp_path, capsys):
    """
    swarm3d's tube moves at 2.17 m/s; a 3-D quadrotor brakes within its tilt from 1.29.

    Without the frame that was exit 2. In the frame the speed limit is relative (0.97 m/s)
    and |u| ≤ 3: plan is 0, with one warning: the tube starts at 2.09 while the team is
    at rest, and the frame, which starts at half of it, leaves a member on the boundary
    behind by a deficit it states.
    """
    assert main(['plan', str(write(tmp_path, shipped('swarm3d')))]) == 0
    out = capsys.readouterr().out
    found = re.search(r'reach \(eqs 12, 14\) +WARN .* relative to the tube frame, from t = 0 '
                      r'to [\d.]+: a member on the boundary falls behind it by at most '
                      r'([\d.e-]+)', out)
    assert found, out
    assert float(found.group(1)) < 0.001              # 1 cm; the smallest semi-axis: 0.37


def test_a_frame_faster_than_max_speed_is_exit_2(tmp_path, capsys):
    """crowded_swap's tube moves at 1 m/s; with max_speed 0.9 the fallback u = f breaks eq 12."""
    data = shipped('crowded_swap')
    data['safety']['max_speed'] = 0.9
    assert main(['plan', str(write(tmp_path, data))]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert re.search(r'^.*flight\.quadrotor: the tube frame moves at 1 at t = [\d.]+, faster '
                     r'than the absolute speed limit 0\.9 \(max_speed, eq 12\)', err[0]), err[0]


@pytest.mark.parametrize('name', ['swarm3d', 'crowded_swap'])
def test_the_fast_and_the_crowded_tube_fly_safely_on_the_quadrotors(tmp_path, name):
    """
    In the tube frame: γ on the states at every physics step, 0 QP failures, inside.

    Without it swarm3d was exit 2 and crowded_swap left its tube (3.18): a reference that
    may stop at once needs ρ ≥ τ r and braking within the tilt r ≤ a τ.
    """
    metrics = simulate(tmp_path, shipped(name))
    gamma = 0.05 if name == 'swarm3d' else 0.1
    assert metrics['min_pairwise_distance'] >= gamma
    assert metrics['qp_failures'] == 0
    assert metrics['max_containment'] <= 1.0
    assert metrics['max_tracking_error'] <= min(metrics['tracking_bound'])
    assert metrics['max_lead_stray'] <= min(metrics['lead_stray_bound'])


def test_the_team_reads_velocities_in_metres_per_second():
    """MujocoTeam.velocities are the bodies' [m/s; world] (plan units: numerics/core/wire.py)."""
    team = MujocoTeam(np.zeros((2, 2)), flight=Flight(backend='mujoco'))
    for _ in range(30):
        team.step(np.array([[2.0, 0.0], [0.0, -1.0]]), 0.001)
    assert np.array_equal(team.velocities, team.data.qvel.reshape(2, 6)[:, :2])
    assert team.velocities[0, 0] > 1.0 and team.velocities[1, 1] < -0.5
