"""The plan on the wire: /team/tube and /<member>/gains round trips and their checks."""

from __future__ import annotations

import array
import dataclasses

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray
from support import reference as ref
from support.scenario_files import KNOT, knot_off_grid, scenario_copy, write_scenario
from team_control.contract.plan_info import filter_settings
from team_control.contract.units import Units
from team_control.numerics.plan import make_plan
from team_control.numerics.safety.filter import FilterSettings, TeamSafety, TubeSteps
from team_control.ros.plan_codec import (decode_gains, decode_tube, encode_gains, encode_tube,
                                         GRID_ONLY, MID_ONLY, pack, PACK_MIN_BYTES, PlanInfo,
                                         PlanMessageError, SAMPLES, unpack)
from team_control.ros.stamps import time_msg
from team_control.scenario_loader import load_scenario
import yaml


@pytest.fixture(scope='module')
def plan():
    """Plan paper Figure 1 with 40 steps (a small 2-D plan), on the dense path (its layout)."""
    return make_plan(dataclasses.replace(ref.paper_fig1(40), planner_path='dense'))


def test_structured_gains_message_is_the_structured_form():
    """Auto takes per_axis for Figure 1 (round tube): the message is that form, not dense rows."""
    auto = make_plan(ref.paper_fig1(40))
    assert auto.gains.path == 'per_axis'
    msg = wire(encode_gains(auto, 1))
    assert msg.layout.dim[1].label == 'layout:per_axis'
    # a round tube: both axes' one-axis problems are one, their K is sent once
    assert [d.label for d in msg.layout.dim[2:]] == ['array:R:2x2', 'array:K:1x40x3',
                                                     'array:k:2x40']
    got = decode_gains(msg)
    X = np.arange(6.0)
    assert np.array_equal(got.gains.command(7, X), auto.gains.member(1).command(7, X))
    broken = wire(encode_gains(auto, 1))
    broken.layout.dim[3].label = 'array:K:1x39x3'
    with pytest.raises(PlanMessageError):
        decode_gains(broken)


def wire(msg: Float64MultiArray) -> Float64MultiArray:
    """Serialise and deserialise, as DDS does."""
    return deserialize_message(serialize_message(msg), Float64MultiArray)


def safety_plan(directory, source: str, steps: int, **safety):
    """Plan a copy of config/``source`` with ``steps`` and a ``safety`` block."""
    path = scenario_copy(directory, source, steps=steps)
    data = yaml.safe_load(path.read_text())
    data['safety'] = safety
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return make_plan(load_scenario(path))


def test_tube_round_trip_is_exact(plan):
    """The tube samples, the midpoints, the grid and the plan identity survive bit for bit."""
    msg = wire(encode_tube(plan))
    got = decode_tube(msg)
    t = plan.gains.t
    mid = 0.5 * (t[:-1] + t[1:])
    q, Q = plan.tube.evaluate(t)
    q_mid, Q_mid = plan.tube.evaluate(mid)
    assert got.info == PlanInfo.of(plan)
    assert msg.layout.dim[1].label == SAMPLES and msg.layout.dim[1].size == 2 * 40 + 1
    assert got.t_knot is not None and len(got.t_knot) == 0         # paper_fig1: no knot inside
    assert np.array_equal(np.frombuffer(msg.data).reshape(81, -1)[:3, 0],
                          [t[0], mid[0], t[1]])          # rows interleaved t0, t0 + h/2, t1
    assert np.array_equal(got.t, t)
    assert np.array_equal(got.info.horizon.grid, t)
    assert np.array_equal(got.q, q) and np.array_equal(got.Q, Q)
    assert np.array_equal(got.t_mid, mid)
    assert np.array_equal(got.q_mid, q_mid) and np.array_equal(got.Q_mid, Q_mid)


def same_samples(a: TubeSteps, b: TubeSteps) -> bool:
    """Return whether two flights' filter samples are equal bit for bit, field by field."""
    return all(np.array_equal(getattr(a, name), getattr(b, name)) and
               getattr(a, name).dtype == getattr(b, name).dtype
               for name in ('centers', 'whiten', 'knot_step', 'knot_offsets', 'knot_centers',
                            'knot_whiten'))


@pytest.mark.parametrize('source', ['paper_fig1.yaml', 'swarm3d.yaml', 'swarm3d_optimal.yaml',
                                    'knot_off_grid'])
def test_filter_inputs_from_the_wire_equal_simulates(tmp_path, source):
    """
    A controller's filter inputs from /team/tube and the label equal ``simulate``'s.

    The samples of every step (from the midpoints, ends and knot rows on the wire) and the
    FilterSettings (from the label) are bit for bit those of TeamSafety.of_plan; the
    reviewer's case (a knot at 0.5025, h = 0.01) has its knot sample on step 50.
    """
    if source == 'knot_off_grid':
        data = knot_off_grid(steps=60)
        data['safety'] = {'filter': 'barrier', 'max_speed': 3.0, 'rate': 0.5, 'deadlock': 'none'}
        plan = make_plan(load_scenario(write_scenario(tmp_path, data)))
    else:
        plan = safety_plan(tmp_path, source, 60, filter='barrier', max_speed=3.0, rate=0.5,
                           deadlock='none')
    team = TeamSafety.of_plan(plan)
    msg = wire(encode_tube(plan))
    got = decode_tube(msg)
    knots = 1 if source == 'knot_off_grid' else 0
    assert msg.layout.dim[1].label == SAMPLES and msg.layout.dim[1].size == 2 * 60 + 1 + knots
    samples = got.filter_steps()
    assert same_samples(samples, team.tube)
    assert len(samples.knot_step) == knots
    if knots:       # 0.5025 is in step 30 of h = 1/60, at s = 0.5025 − 30/60
        assert samples.knot_step.tolist() == [30] and got.t_knot.tolist() == [KNOT]
        assert abs(float(samples.knot_offsets[0]) - (KNOT - 0.5)) <= 1e-15
    settings = filter_settings(decode_gains(wire(encode_gains(plan, 1))).info)
    expected = FilterSettings.of_scenario(plan.scenario)
    assert (settings.gamma, settings.rate, settings.deadlock) == (
        expected.gamma, expected.rate, expected.deadlock) == (
        plan.scenario.min_separation, 0.5, 'none')
    assert np.array_equal(settings.max_speeds, expected.max_speeds)


def test_label_carries_the_safety_settings(tmp_path):
    """safety, gamma, rate, deadlock and max_speeds (inf too) round-trip through the label."""
    plan = safety_plan(tmp_path, 'paper_fig1.yaml', 10, filter='barrier', max_speed=3.0)
    info = PlanInfo.of(plan)
    label = info.label('uav2')
    assert ' safety=barrier gamma=0.05 rate=1.0 deadlock=on_time max_speeds=3.0,3.0,3.0 ' \
        'member=uav2' in label
    assert PlanInfo.parse(label) == (info, 'uav2')
    unbounded = PlanInfo.of(make_plan(ref.paper_fig1(10)))
    assert unbounded.safety == 'none' and unbounded.max_speeds == (float('inf'),) * 3
    assert 'safety=none gamma=0.05 rate=1.0 deadlock=on_time max_speeds=inf,inf,inf' in \
        unbounded.label()
    assert PlanInfo.parse(unbounded.label())[0] == unbounded
    assert filter_settings(unbounded) is None


def test_label_carries_every_members_vehicle(tmp_path):
    """
    A plan of lagging vehicles carries each member's block (SI) whole; a kinematic team none.

    The controllers derive their lead-point bounds from it (numerics/safety/vehicle_bound.py), so
    the bounds from the label equal ``simulate``'s from the scenario, bit for bit.
    """
    from team_control.numerics.safety.vehicle_bound import member_bound, team_bounds
    from team_control.scenario_loader import scenario_from_dict

    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=10)
    data = yaml.safe_load(path.read_text())
    data['vehicle'] = {'velocity_time_constant': 0.1 + 1e-17, 'command_latency': 0.03,
                       'pose_latency': 0.01, 'max_acceleration': 6.0}
    data['members'][1]['vehicle'] = {'velocity_time_constant': 0.3, 'max_disturbance': 0.2,
                                     'max_tracking_error': 0.05}
    sc = scenario_from_dict(data)
    info = PlanInfo.of(make_plan(sc))
    label = info.label('uav1')
    tau = repr(0.1 + 1e-17)     # one ulp above 0.1: the label keeps it
    assert (f' vehicles={tau}:6.0:0.03:0.01:0.0:-,0.3:6.0:0.03:0.01:0.2:0.05,'
            f'{tau}:6.0:0.03:0.01:0.0:- member=uav1') in label
    parsed, member = PlanInfo.parse(label)
    assert parsed == info and member == 'uav1' and parsed.vehicles == sc.vehicles
    from_label = tuple(member_bound(v, r, sc.horizon.dt, parsed.length_scale, parsed.time_scale)
                       for v, r in zip(parsed.vehicles, parsed.max_speeds))
    assert from_label == team_bounds(sc)
    assert PlanInfo.of(make_plan(ref.paper_fig1(10))).vehicles is None
    for bad, reason in (('0.1:6.0:0.03:0.01:0.0', '5 values'), ('-:6:0:0:0:-', 'may be "-"'),
                        ('0.1:-1:0:0:0:-', 'negative or non-finite'),
                        ('0.1:6:0:nan:0:-', 'negative or non-finite')):
        text = label.split(' vehicles=')[0] + f' vehicles={bad},{bad},{bad} member=uav1'
        with pytest.raises(PlanMessageError, match=reason):
            PlanInfo.parse(text)
    with pytest.raises(PlanMessageError, match='2 blocks for 3 members'):
        PlanInfo.parse(label.split(' vehicles=')[0] + ' vehicles=0:-:0:0:0:-,0:-:0:0:0:-')


def test_old_labels_and_grid_only_tubes_still_read(plan):
    """A label without the safety fields reads as safety=none; a grid-only tube has no mids."""
    info = PlanInfo.of(plan)
    old = info.label().split(' safety=')[0]
    parsed, member = PlanInfo.parse(old + ' member=uav1')
    assert member == 'uav1' and parsed.safety == 'none' and parsed.gamma is None
    assert parsed.max_speeds is None and filter_settings(parsed) is None
    msg = wire(encode_tube(plan))
    rows = np.frombuffer(msg.data).reshape(81, -1)[0::2]
    msg.layout.dim[0].label = old
    msg.layout.dim[1].label, msg.layout.dim[1].size = GRID_ONLY, 41
    msg.data = array.array('d', rows.ravel().tolist())
    got = decode_tube(msg)
    assert np.array_equal(got.t, plan.gains.t) and got.q_mid is None
    with pytest.raises(PlanMessageError, match='midpoints'):
        got.filter_steps()


def test_a_tube_without_knot_rows_cannot_be_flown_with_the_filter(tmp_path):
    """
    The layout before knot rows ('sample:grid,mid') is read, but the filter refuses it.

    It does not say whether the tube has knots inside a step, so a filter built from it
    could not hold containment there; a knot row outside every step is refused too.
    """
    data = knot_off_grid(steps=40)
    plan = make_plan(load_scenario(write_scenario(tmp_path, data)))
    msg = wire(encode_tube(plan))
    rows = np.frombuffer(msg.data).reshape(82, -1)
    old = wire(encode_tube(plan))
    old.layout.dim[1].label, old.layout.dim[1].size = MID_ONLY, 81
    old.data = array.array('d', rows[:81].ravel().tolist())
    got = decode_tube(old)
    assert np.array_equal(got.q_mid, decode_tube(msg).q_mid) and got.t_knot is None
    with pytest.raises(PlanMessageError, match='knot rows'):
        got.filter_steps()
    moved = rows.copy()
    moved[81, 0] = plan.gains.t[20]         # the knot row on a grid time: inside no step
    msg.data = array.array('d', moved.ravel().tolist())
    with pytest.raises(PlanMessageError, match='not inside a step'):
        decode_tube(msg).filter_steps()


@pytest.mark.parametrize('damage, reason', [
    (lambda m: setattr(m.layout.dim[1], 'size', 41), 'layout'),
    (lambda m: setattr(m.layout.dim[1], 'label', 'samples'), 'layout'),
    (lambda m: m.data.__setitem__(9, float('inf')), 'non-finite'),
    (lambda m: setattr(m.layout.dim[0], 'label', m.layout.dim[0].label.replace(
        'safety=none', 'safety=maybe')), 'safety'),
    (lambda m: setattr(m.layout.dim[0], 'label', m.layout.dim[0].label.replace(
        'max_speeds=inf,inf,inf', 'max_speeds=inf,inf')), 'max_speeds'),
])
def test_malformed_tubes_are_rejected(plan, damage, reason):
    """A tube message that does not follow the layout (or a bad safety field) is rejected."""
    msg = wire(encode_tube(plan))
    damage(msg)
    with pytest.raises(PlanMessageError, match=reason):
        decode_tube(msg)


def test_gains_round_trip_is_exact_per_member(plan):
    """Each member's message holds exactly its rows of K_k and k_k, labelled by column."""
    for i, name in enumerate(plan.scenario.names):
        msg = wire(encode_gains(plan, i))
        got = decode_gains(msg)
        assert got.member == name
        assert np.array_equal(got.gains.K, plan.gains.member(i).K)
        assert np.array_equal(got.gains.k, plan.gains.member(i).k)
        assert msg.layout.dim[3].label == 'col:uav1_x,uav1_y,uav2_x,uav2_y,uav3_x,uav3_y,1'
        X = np.arange(6.0)
        assert np.array_equal(got.gains.command(7, X), plan.gains.member(i).command(7, X))


@pytest.mark.parametrize('damage, reason', [
    (lambda m: m.layout.dim.pop(), 'dimensions'),
    (lambda m: setattr(m.layout.dim[0], 'label', 'tube of something'), 'plan'),
    (lambda m: setattr(m.layout.dim[0], 'label',
                       m.layout.dim[0].label.replace('steps=40', 'steps=x')), 'label'),
    (lambda m: setattr(m.layout.dim[0], 'label', m.layout.dim[0].label.replace('member=uav2',
                                                                               'member=uav9')),
     'member'),
    (lambda m: setattr(m, 'data', array.array('d', list(m.data)[:-1])), 'values'),
    (lambda m: m.data.__setitem__(5, float('nan')), 'non-finite'),
])
def test_malformed_gains_are_rejected(plan, damage, reason):
    """A gains message that does not follow the layout raises PlanMessageError."""
    msg = wire(encode_gains(plan, 1))
    damage(msg)
    with pytest.raises(PlanMessageError, match=reason):
        decode_gains(msg)


def test_units_round_trip_and_step_stamps(plan):
    """Plan units ↔ metres and seconds, and step ↔ stamp, as docs/interface.md §4 defines them."""
    info = PlanInfo.of(plan)
    units = Units.of(info, 2)
    assert units.period_ns == 10_000_000 * 25        # 10 s over 40 steps
    for k in (0, 1, 17, 40):
        assert units.step_of(time_msg(units.stamp_ns(k))) == k
    x = np.array([0.123456789, -2.5])
    pose = units.pose(x, units.stamp_ns(3))
    assert pose.pose.position.z == 50.0 and pose.header.frame_id == 'world'
    assert np.abs(units.position(pose.pose) - x).max() <= 1e-16 * 10
    u = np.array([1.5, -0.25])
    cmd = units.command(u, pose.header.stamp)
    assert cmd.twist.linear.x == pytest.approx(1.5 * 10 / 10)
    assert np.abs(units.control(cmd) - u).max() <= 1e-15


def test_an_elliptic_tube_sends_every_axis_of_its_per_axis_gains():
    """Axes of unequal semi-axes are unequal problems (Q⁻¹ weighs them): every K is sent."""
    shape = np.diag([0.25, 0.16])
    sc = ref.scenario([[0, 0.5], [0.5, 0], [0, 0]], [[0.75, 0.75], [1.25, 1.25], [1, 1]],
                      [5.87, 5.88, 5.85], [[0, 1.13, 1.15], [1.13, 0, 1.10], [1.15, 1.10, 0]],
                      [(0.0, [1 / 6, 1 / 6], shape), (1.0, [1.0, 1.0], shape)], steps=40)
    plan = make_plan(sc)
    assert plan.gains.path == 'per_axis'
    K = plan.gains.member(1).arrays()['K']
    assert not np.array_equal(K[0], K[1])
    msg = wire(encode_gains(plan, 1))
    assert [d.label for d in msg.layout.dim[2:]] == ['array:R:2x2', 'array:K:2x40x3',
                                                     'array:k:2x40']
    got = decode_gains(msg).gains
    assert all(np.array_equal(a, b) for a, b in zip(got.K, plan.gains.member(1).K))


@pytest.mark.parametrize('path', ['per_axis', 'dense'])
def test_packed_plan_messages_decode_to_the_same_floats(path):
    """
    pack: fewer bytes on the wire, and after DDS' round trip the very same plan, bit for bit.

    The compressed bytes travel as float64 words (some of them NaN patterns): the round
    trip must keep every bit, which the inflation's own check (zlib's Adler-32) would
    catch otherwise; the decoded arrays are compared with those of the unpacked message.
    """
    plan = make_plan(dataclasses.replace(ref.paper_fig1(1000), planner_path=path))
    for raw, decode in [(encode_tube(plan), decode_tube),
                        *[(encode_gains(plan, i), decode_gains) for i in range(3)]]:
        packed = pack(raw)
        assert packed.layout.dim[1].label == f'packed:zlib-shuffle8:{len(raw.data)}'
        assert len(packed.data) < 0.6 * len(raw.data), (len(packed.data), len(raw.data))
        sent = wire(packed)
        assert sent.data.tobytes() == packed.data.tobytes()
        assert [d.label for d in unpack(sent).layout.dim] == [d.label for d in raw.layout.dim]
        assert np.frombuffer(unpack(sent).data).tobytes() == np.frombuffer(raw.data).tobytes()
        got, want = decode(sent), decode(wire(raw))
        for name in ('gains', 'q', 'Q', 'q_mid', 'Q_mid', 't'):
            if hasattr(want, name):
                mine, theirs = getattr(got, name), getattr(want, name)
                if name == 'gains':
                    X = np.linspace(0.1, 0.9, 6)
                    assert all(np.array_equal(mine.command(k, X), theirs.command(k, X))
                               for k in (0, 500, 999))
                else:
                    assert np.array_equal(mine, theirs)


def test_small_or_incompressible_messages_go_as_they_are():
    """Below PACK_MIN_BYTES, or when zlib saves less than a tenth: the message itself."""
    small = encode_tube(make_plan(ref.paper_fig1(40)))
    assert 8 * len(small.data) < PACK_MIN_BYTES and pack(small) is small
    noise = Float64MultiArray()
    noise.layout.dim = small.layout.dim[:1]
    noise.data = array.array('d', np.random.default_rng(1).standard_normal(4096))
    assert pack(noise) is noise and unpack(noise) is noise


@pytest.mark.parametrize('damage', ['a flipped byte', 'cut short', 'another count',
                                    'another codec'])
def test_a_damaged_packed_message_is_refused(damage):
    """A packed message that does not inflate to what its label says: PlanMessageError."""
    plan = make_plan(ref.paper_fig1(1000))
    msg = wire(pack(encode_gains(plan, 0)))
    label = msg.layout.dim[1].label
    if damage == 'a flipped byte':
        words = bytearray(msg.data.tobytes())
        words[len(words) // 2] ^= 0x40
        msg.data = array.array('d', bytes(words))
    elif damage == 'cut short':
        msg.data = msg.data[:len(msg.data) // 2]
    elif damage == 'another count':
        msg.layout.dim[1].label = label.rsplit(':', 1)[0] + ':1000'
    else:
        msg.layout.dim[1].label = label.replace('zlib', 'lzma')
    with pytest.raises(PlanMessageError):
        decode_gains(msg)
