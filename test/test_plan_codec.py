"""The plan on the wire: /team/tube and /<member>/gains round trips and their checks."""

from __future__ import annotations

import array

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
import reference as ref
from std_msgs.msg import Float64MultiArray
from team_control.numerics.plan import make_plan
from team_control.ros.conversions import Units
from team_control.ros.plan_codec import (decode_gains, decode_tube, encode_gains, encode_tube,
                                         PlanInfo, PlanMessageError)
from team_control.ros.stamps import time_msg


@pytest.fixture(scope='module')
def plan():
    """Plan paper Figure 1 with 40 steps (a small 2-D plan)."""
    return make_plan(ref.paper_fig1(40))


def wire(msg: Float64MultiArray) -> Float64MultiArray:
    """Serialise and deserialise, as DDS does."""
    return deserialize_message(serialize_message(msg), Float64MultiArray)


def test_tube_round_trip_is_exact(plan):
    """The tube samples, the grid and the plan identity survive the wire bit for bit."""
    got = decode_tube(wire(encode_tube(plan)))
    q, Q = plan.tube.evaluate(plan.gains.t)
    assert got.info == PlanInfo.of(plan)
    assert np.array_equal(got.t, plan.gains.t)
    assert np.array_equal(got.info.horizon.grid, plan.gains.t)
    assert np.array_equal(got.q, q) and np.array_equal(got.Q, Q)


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
    """Plan units ↔ metres and seconds, and step ↔ stamp, as interfaces §4 defines them."""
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
