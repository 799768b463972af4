"""
The plan on the wire: /team/tube and /<member>/gains as std_msgs/Float64MultiArray.

Both messages are multi-dimensional arrays whose first dimension has size 1 and whose
label identifies the plan, so a receiver never mixes two plans::

    dim[0].label = 'plan id=<16 hex> scenario=<name> method=exact t0=<t0> theta=<θ>
                    steps=<N> time_scale=<s/unit> length_scale=<m/unit> altitude=<m>
                    members=uav1,uav2,... [member=<name>]'

The time grid is t_k = t0 + k (θ − t0)/N, k = 0 … N (t_N = θ exactly), the same
floating-point values as :attr:`team_control.scenario.Horizon.grid`. Floats in labels
are written with ``repr`` (round-trip exact).

/team/tube: dims [plan (1), sample (N + 1), 't,q_x,q_y,Q_xx,Q_xy,Q_yx,Q_yy' (1 + n + n²)];
row j is t_j, q(t_j), Q(t_j) row-major.

/<member>/gains: dims [plan (1), step (N), 'row:<member>_x,…' (n),
'col:uav1_x,…,uav3_y,1' (mn + 1)]; on step k the member's control is
u_i = −[K_k[i] | k_k[i]] · [X_k; 1] with X_k the stacked positions in plan units in the
order of the column labels.
"""

from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from team_control.numerics.gains import MemberGains
from team_control.numerics.plan import Plan
from team_control.ros.plan_info import PlanInfo, PlanMessageError

_AXES = 'xyz'


def _dims(*dims: tuple[str, int]) -> list[MultiArrayDimension]:
    """Row-major MultiArray dimensions (label, size) with their strides."""
    out = []
    stride = int(np.prod([size for _, size in dims]))
    for label, size in dims:
        out.append(MultiArrayDimension(label=label, size=size, stride=stride))
        stride //= max(size, 1)
    return out


def _data(values: np.ndarray) -> array.array:
    """Return a float64[] field value of an array (one copy, no per-element conversion)."""
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def state_labels(names: tuple[str, ...], n: int) -> list[str]:
    """Column names of the stacked state X: uav1_x, uav1_y, …."""
    return [f'{name}_{_AXES[a]}' for name in names for a in range(n)]


def encode_tube(plan: Plan) -> Float64MultiArray:
    """Encode the /team/tube message of ``plan``: q(t_j), Q(t_j) on the plan grid."""
    info = PlanInfo.of(plan)
    t = plan.gains.t
    q, Q = plan.tube.evaluate(t)
    n = q.shape[1]
    cols = ['t'] + [f'q_{_AXES[a]}' for a in range(n)] + [
        f'Q_{_AXES[a]}{_AXES[b]}' for a in range(n) for b in range(n)]
    rows = np.concatenate([t[:, None], q, Q.reshape(len(t), -1)], axis=1)
    msg = Float64MultiArray()
    msg.layout.dim = _dims((info.label(), 1), ('sample', len(t)), (','.join(cols), len(cols)))
    msg.data = _data(rows)
    return msg


@dataclass(frozen=True)
class TubeMessage:
    """A decoded /team/tube: plan info and the samples t (N+1,), q (N+1, n), Q (N+1, n, n)."""

    info: PlanInfo
    t: np.ndarray
    q: np.ndarray
    Q: np.ndarray


def decode_tube(msg: Float64MultiArray) -> TubeMessage:
    """Check and unpack a /team/tube message."""
    dims = msg.layout.dim
    if len(dims) != 3:
        raise PlanMessageError(f'tube message has {len(dims)} dimensions, expected 3')
    info, _ = PlanInfo.parse(dims[0].label)
    samples, width = dims[1].size, dims[2].size
    n = int(round((np.sqrt(4 * width - 3) - 1) / 2))
    if samples != info.steps + 1 or width != 1 + n + n * n or n not in (2, 3):
        raise PlanMessageError(
            f'tube layout {samples} x {width} does not match {info.steps} steps')
    data = np.frombuffer(msg.data, dtype=np.float64)
    if data.size != samples * width:
        raise PlanMessageError(f'tube message holds {data.size} values, layout says '
                               f'{samples * width}')
    rows = data.reshape(samples, width)
    return TubeMessage(info=info, t=rows[:, 0].copy(), q=rows[:, 1:1 + n].copy(),
                       Q=rows[:, 1 + n:].reshape(samples, n, n).copy())


def encode_gains(plan: Plan, index: int) -> Float64MultiArray:
    """Encode the /<member>/gains message of member ``index``: its rows [K_k[i] | k_k[i]]."""
    info = PlanInfo.of(plan)
    gains = plan.gains.member(index)
    name = info.members[index]
    n = plan.gains.n
    cols = state_labels(info.members, n) + ['1']
    rows = [f'{name}_{_AXES[a]}' for a in range(n)]
    block = np.concatenate([gains.K, gains.k[:, :, None]], axis=2)
    msg = Float64MultiArray()
    msg.layout.dim = _dims((info.label(name), 1), ('step', gains.steps),
                           ('row:' + ','.join(rows), n), ('col:' + ','.join(cols), len(cols)))
    msg.data = _data(block)
    return msg


@dataclass(frozen=True)
class GainsMessage:
    """A decoded /<member>/gains: plan info, the member, and its MemberGains."""

    info: PlanInfo
    member: str
    gains: MemberGains


def decode_gains(msg: Float64MultiArray) -> GainsMessage:
    """Check and unpack a /<member>/gains message."""
    dims = msg.layout.dim
    if len(dims) != 4:
        raise PlanMessageError(f'gains message has {len(dims)} dimensions, expected 4')
    info, member = PlanInfo.parse(dims[0].label)
    if member is None or member not in info.members:
        raise PlanMessageError(f'gains message names member {member!r}, not one of the plan')
    steps, n, width = dims[1].size, dims[2].size, dims[3].size
    expected_cols = state_labels(info.members, n) + ['1']
    if steps != info.steps or dims[3].label != 'col:' + ','.join(expected_cols):
        raise PlanMessageError('gains layout does not match the plan (steps or columns)')
    data = np.frombuffer(msg.data, dtype=np.float64)
    if data.size != steps * n * width:
        raise PlanMessageError(f'gains message holds {data.size} values, layout says '
                               f'{steps * n * width}')
    if not np.all(np.isfinite(data)):
        raise PlanMessageError('gains message holds non-finite values')
    block = data.reshape(steps, n, width)
    gains = MemberGains(index=info.members.index(member), t=info.horizon.grid,
                        K=block[:, :, :-1].copy(), k=block[:, :, -1].copy())
    return GainsMessage(info=info, member=member, gains=gains)
