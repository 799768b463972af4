"""
The plan on the wire: /team/tube and /<member>/gains as std_msgs/Float64MultiArray.

Both messages are multi-dimensional arrays whose first dimension has size 1 and whose
label identifies the plan, so a receiver never mixes two plans::

    dim[0].label = 'plan id=<16 hex> scenario=<name> method=exact t0=<t0> theta=<θ>
                    steps=<N> time_scale=<s/unit> length_scale=<m/unit> altitude=<m>
                    members=uav1,uav2,... predicted_cost=<V> safety=<barrier|none>
                    gamma=<γ> rate=<α> deadlock=<rule> max_speeds=<r_1>,... [member=<name>]'

(:mod:`team_control.contract.plan_info`). The time grid is t_k = t0 + k (θ − t0)/N, k = 0 … N
(t_N = θ exactly), the same floating-point values as
:attr:`team_control.scenario.Horizon.grid`. Floats in labels are written with ``repr``
(round-trip exact).

/team/tube: dims [plan (1), 'sample:grid,mid,knot' (2N + 1 + K),
't,q_x,q_y,Q_xx,Q_xy,Q_yx,Q_yy' (1 + n + n²)]; row j is t, q(t), Q(t) row-major at the
grid times and the step midpoints interleaved: row 2k is t_k, row 2k + 1 is the midpoint
(t_k + t_k+1)/2 of step k (the same floats as
:func:`team_control.numerics.safety.filter.tube_steps` evaluates), so the rows are t_0,
t_0 + h/2, t_1, …, t_N; then K rows at the tube's knots strictly inside a step
(:func:`~team_control.numerics.safety.filter.knot_rows`: a waypoint knot off the grid,
where q and Q kink), in time order. The safety filter checks containment of step k at
its midpoint (row 2k + 1), its end (row 2k + 2) and at each knot inside it
(docs/safety.md §3). Older layouts are still read, but a plan with ``safety=barrier``
cannot be flown with them: 'sample:grid,mid' (2N + 1 rows) does not say whether the tube
has knots inside a step, 'sample' (N + 1 rows, grid only) has no midpoints.

/<member>/gains: dims [plan (1), step (N), 'row:<member>_x,…' (n),
'col:uav1_x,…,uav3_y,1' (mn + 1)]; on step k the member's control is
u_i = −[K_k[i] | k_k[i]] · [X_k; 1] with X_k the stacked positions in plan units in the
order of the column labels. That is the layout of a dense plan (planner path ``dense``).

Structured plans (docs/paper-notes.md §11) send the member's gains as what they are:
dims [plan (1), 'layout:<kind>' (1), 'array:<name>:<d1>x<d2>…' (size) …], the arrays'
row-major values concatenated in the order of the dims; ``kind`` and the arrays
(N steps, m members, n dimensions; X_k = the stacked positions, row order of the plan's
member list, as m × n):

* ``per_axis``: R (n, n), K (n, N, m) — the member's row of each axis's m × m block —,
  k (n, N); u_i = −R z, z_l = K[l, k] · (X_k R)[:, l] + k[l, k]. n (m + 1) numbers a
  step; cost 2 m n² + 2 m n flops.
* ``modal`` (equal β; also fixed axes): U (m, m) with L_κ = U Λ Uᵀ, R (n, n), K (N, m, n, n)
  (or (N, m, n): diagonal per axis), k (N, m, n); u_i = −(U[i] · V) Rᵀ with
  V_j = K[k, j] Z_j + k[k, j], Z = Uᵀ X_k R. m² + N m (n² + n) numbers; 2 m² n flops a step
  (the modes couple every member: no smaller than the dense rows).
* ``uniform`` (equal β, uniform κ): K0, Kd (N, n, n), k (N, n);
  u_i = −(K0[k] x̄ + Kd[k] (x_i − x̄) + k[k]) with x̄ the team mean: N (2n² + n)
  numbers, whatever m; O(m n) flops a step (the mean).

A ``per_axis`` K whose n axes hold the same numbers (a round tube: the n one-axis
problems are one, docs/paper-notes.md §11) is sent once, ``array:K:1xNxm``, and decoded
as n copies: a third of the gains in 3-D.

**Packed messages** (:func:`pack`, what the planner publishes). A message of at least
PACK_MIN_BYTES of data is sent zlib-compressed when that saves at least a tenth: dims
[plan label, 'packed:zlib-shuffle8:<values>' (bytes), the message's own dims …], data
the compressed bytes padded with zeros to whole float64 words. What is compressed is the
float64 data with its bytes regrouped by significance (byte 0 of every value, then byte
1, …: the exponents and high mantissa bytes of neighbouring values repeat). Lossless:
:func:`unpack` (every decoder's first step) gives back the very same floats, so a flight
flies the gains the planner computed, bit for bit (J = V(t0, X0) in lockstep holds as
before). Measured on the 3-D circle team of bench/network.py, 1 000 steps: the tube
208 kB → 24 kB; a member's gains (compact K) 0.41 → 0.10 MB at m = 16, 1.56 → 0.41 MB
at m = 64.
"""

from __future__ import annotations

import array
from typing import TYPE_CHECKING
import zlib

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from team_control.contract.plan_info import PlanInfo
from team_control.contract.plan_messages import (GainsMessage, GRID_ONLY, MID_ONLY, SAMPLES,
                                                 TubeMessage)
from team_control.errors import PlanMessageError
from team_control.numerics.lq.gains import MemberGains, TeamGains
from team_control.numerics.lq.structured import (AxisMember, MEMBER_CLASSES, ModalMember,
                                                 UniformMember)

if TYPE_CHECKING:       # a controller decodes plans, it never makes one (scipy)
    from team_control.numerics.plan import Plan

_AXES = 'xyz'


def _dims(*dims: tuple[str, int]) -> list[MultiArrayDimension]:
    """Row-major MultiArray dimensions (label, size) with their strides."""
    out = []
    stride = int(np.prod([size for _, size in dims]))
    for label, size in dims:
        out.append(MultiArrayDimension(label=label, size=size, stride=stride))
        stride //= max(size, 1)
    return out


def _data(values: np.ndarray) -> array.array[float]:
    """Return a float64[] field value of an array (one copy, no per-element conversion)."""
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def state_labels(names: tuple[str, ...], n: int) -> list[str]:
    """Column names of the stacked state X: uav1_x, uav1_y, …."""
    return [f'{name}_{_AXES[a]}' for name in names for a in range(n)]


def encode_tube(plan: Plan) -> Float64MultiArray:
    """Encode the /team/tube message of ``plan``: q, Q at the grid times, midpoints, knots."""
    from team_control.numerics.tube.ellipsoid import knot_rows

    info = PlanInfo.of(plan)
    t = plan.gains.t
    mid = 0.5 * (t[:-1] + t[1:])
    q, Q = plan.tube.evaluate(t)
    q_mid, Q_mid = plan.tube.evaluate(mid)
    _, t_knot, q_knot, Q_knot = knot_rows(t, plan.tube)
    n = q.shape[1]
    cols = ['t'] + [f'q_{_AXES[a]}' for a in range(n)] + [
        f'Q_{_AXES[a]}{_AXES[b]}' for a in range(n) for b in range(n)]
    grid_rows = 2 * len(t) - 1
    rows = np.empty((grid_rows + len(t_knot), len(cols)))
    rows[0:grid_rows:2] = np.concatenate([t[:, None], q, Q.reshape(len(t), -1)], axis=1)
    rows[1:grid_rows:2] = np.concatenate([mid[:, None], q_mid, Q_mid.reshape(len(mid), -1)],
                                         axis=1)
    rows[grid_rows:] = np.concatenate([t_knot[:, None], q_knot,
                                       Q_knot.reshape(len(t_knot), n * n)], axis=1)
    msg = Float64MultiArray()
    msg.layout.dim = _dims((info.label(), 1), (SAMPLES, len(rows)), (','.join(cols), len(cols)))
    msg.data = _data(rows)
    return msg


def decode_tube(msg: Float64MultiArray) -> TubeMessage:
    """Check and unpack a /team/tube message (either layout of the module docstring)."""
    msg = unpack(msg)
    dims = msg.layout.dim
    if len(dims) != 3:
        raise PlanMessageError(f'tube message has {len(dims)} dimensions, expected 3')
    info, _ = PlanInfo.parse(dims[0].label)
    samples, width = dims[1].size, dims[2].size
    n = int(round((np.sqrt(4 * width - 3) - 1) / 2))
    interleaved = dims[1].label in (SAMPLES, MID_ONLY)
    grid_rows = 2 * info.steps + 1 if interleaved else info.steps + 1
    fits = samples >= grid_rows if dims[1].label == SAMPLES else samples == grid_rows
    if (dims[1].label not in (SAMPLES, MID_ONLY, GRID_ONLY) or not fits
            or width != 1 + n + n * n or n not in (2, 3)):
        raise PlanMessageError(f'tube layout {dims[1].label!r} {samples} x {width} does not '
                               f'match {info.steps} steps')
    data = np.frombuffer(msg.data, dtype=np.float64)
    if data.size != samples * width:
        raise PlanMessageError(f'tube message holds {data.size} values, layout says '
                               f'{samples * width}')
    if not np.all(np.isfinite(data)):
        raise PlanMessageError('tube message holds non-finite values')
    rows = data.reshape(samples, width)
    grid = rows[0:grid_rows:2] if interleaved else rows
    parts = {}
    if interleaved:
        mid = rows[1:grid_rows:2]
        parts = {'t_mid': mid[:, 0].copy(), 'q_mid': mid[:, 1:1 + n].copy(),
                 'Q_mid': mid[:, 1 + n:].reshape(len(mid), n, n).copy()}
    if dims[1].label == SAMPLES:
        knot = rows[grid_rows:]
        parts.update({'t_knot': knot[:, 0].copy(), 'q_knot': knot[:, 1:1 + n].copy(),
                      'Q_knot': knot[:, 1 + n:].reshape(len(knot), n, n).copy()})
    return TubeMessage(info=info, t=grid[:, 0].copy(), q=grid[:, 1:1 + n].copy(),
                       Q=grid[:, 1 + n:].reshape(len(grid), n, n).copy(), **parts)


def encode_gains(plan: Plan, index: int) -> Float64MultiArray:
    """Encode the /<member>/gains message of member ``index`` (dense rows or structured)."""
    info = PlanInfo.of(plan)
    name = info.members[index]
    label = info.label(name) + ' target=' + ','.join(
        repr(float(v)) for v in plan.scenario.targets[index])
    if not isinstance(plan.gains, TeamGains):
        structured = plan.gains.member(index)
        assert isinstance(structured, (AxisMember, ModalMember, UniformMember))
        return _encode_structured(label, structured)
    gains = plan.gains.member(index)
    n = plan.gains.n
    cols = state_labels(info.members, n) + ['1']
    rows = [f'{name}_{_AXES[a]}' for a in range(n)]
    block = np.concatenate([gains.K, gains.k[:, :, None]], axis=2)
    msg = Float64MultiArray()
    msg.layout.dim = _dims((label, 1), ('step', gains.steps),
                           ('row:' + ','.join(rows), n), ('col:' + ','.join(cols), len(cols)))
    msg.data = _data(block)
    return msg


def _target(label: str, n: int) -> np.ndarray | None:
    """Return the ``target=`` of a gains label (None without one); PlanMessageError if bad."""
    for word in label.split():
        if word.startswith('target='):
            try:
                target = np.array([float(v) for v in word[len('target='):].split(',')])
            except ValueError:
                raise PlanMessageError(f'bad target in the gains label: {word[:60]!r}') from None
            if target.shape != (n,) or not np.all(np.isfinite(target)):
                raise PlanMessageError(f'the gains label target is not {n} finite numbers: '
                                       f'{word[:60]!r}')
            return target
    return None


def decode_gains(msg: Float64MultiArray) -> GainsMessage:
    """Check and unpack a /<member>/gains message (either layout of the module docstring)."""
    msg = unpack(msg)
    dims = msg.layout.dim
    if len(dims) >= 2 and dims[1].label.startswith(LAYOUT):
        return _decode_structured(msg)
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
    return GainsMessage(info=info, member=member, gains=gains, target=_target(dims[0].label, n))


LAYOUT = 'layout:'
"""dims[1] label prefix of a structured /<member>/gains message."""
ARRAY = 'array:'


def _encode_structured(label: str,
                       gains: AxisMember | ModalMember | UniformMember) -> Float64MultiArray:
    """Encode structured member gains: one dim per named array, values concatenated."""
    arrays = one_axis_for_all(gains.kind, gains.arrays())
    dims = [(label, 1), (LAYOUT + gains.kind, 1)]
    for key, value in arrays.items():
        shape = 'x'.join(str(d) for d in value.shape)
        dims.append((f'{ARRAY}{key}:{shape}', int(value.size)))
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=lab, size=size, stride=size)
                      for lab, size in dims]
    msg.data = _data(np.concatenate([np.ravel(v) for v in arrays.values()]))
    return msg


def one_axis_for_all(kind: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Return ``arrays`` with a per_axis K sent once if its axes are equal (module docstring)."""
    K = arrays.get('K')
    if kind == 'per_axis' and K is not None and len(K) > 1 and all(
            np.array_equal(K[0], K_l) for K_l in K[1:]):
        return {**arrays, 'K': K[:1]}
    return arrays


def _expected_shapes(kind: str, steps: int, m: int,
                     n: int) -> dict[str, tuple[tuple[int, ...], ...]]:
    """Return the allowed shapes of each array of a structured member message."""
    if kind == 'per_axis':
        return {'R': ((n, n),), 'K': ((n, steps, m), (1, steps, m)), 'k': ((n, steps),)}
    if kind == 'modal':
        return {'U': ((m, m),), 'R': ((n, n),), 'K': ((steps, m, n, n), (steps, m, n)),
                'k': ((steps, m, n),)}
    return {'K0': ((steps, n, n),), 'Kd': ((steps, n, n),), 'k': ((steps, n),)}


def _decode_structured(msg: Float64MultiArray) -> GainsMessage:
    """Check and unpack a structured /<member>/gains message."""
    dims = msg.layout.dim
    info, member = PlanInfo.parse(dims[0].label)
    if member is None or member not in info.members:
        raise PlanMessageError(f'gains message names member {member!r}, not one of the plan')
    kind = dims[1].label[len(LAYOUT):]
    if kind not in MEMBER_CLASSES:
        raise PlanMessageError(f'gains message has unknown layout {kind!r}')
    data = np.frombuffer(msg.data, dtype=np.float64)
    if sum(d.size for d in dims[2:]) != data.size:
        raise PlanMessageError(f'gains message holds {data.size} values, layout says '
                               f'{sum(d.size for d in dims[2:])}')
    if not np.all(np.isfinite(data)):
        raise PlanMessageError('gains message holds non-finite values')
    arrays, start = {}, 0
    for dim in dims[2:]:
        try:
            prefix, key, shape_text = dim.label.split(':')
            shape = tuple(int(d) for d in shape_text.split('x'))
        except ValueError:
            raise PlanMessageError(f'gains message has a bad array label {dim.label!r}') from None
        if prefix + ':' != ARRAY or int(np.prod(shape)) != dim.size:
            raise PlanMessageError(f'gains message has a bad array label {dim.label!r}')
        arrays[key] = data[start:start + dim.size].reshape(shape).copy()
        start += dim.size
    m = len(info.members)
    n = int(arrays['R'].shape[0] if 'R' in arrays else arrays['k'].shape[-1]
            if 'k' in arrays else 0)
    expected = _expected_shapes(kind, info.steps, m, n)
    if set(arrays) != set(expected) or any(arrays[key].shape not in shapes
                                           for key, shapes in expected.items()):
        raise PlanMessageError(f'{kind} gains arrays do not match the plan ({info.steps} '
                               f'steps, {m} members): '
                               + ', '.join(f'{k} {v.shape}' for k, v in arrays.items()))
    if kind == 'per_axis' and len(arrays['K']) == 1 < n:
        arrays['K'] = np.repeat(arrays['K'], n, axis=0)     # one axis for all
    gains = MEMBER_CLASSES[kind].from_arrays(info.members.index(member), info.horizon.grid,
                                             arrays)
    return GainsMessage(info=info, member=member, gains=gains,
                        target=_target(dims[0].label, gains.n))


PACKED = 'packed:'
"""dims[1] label prefix of a packed plan message (module docstring)."""
CODEC = 'zlib-shuffle8'
PACK_MIN_BYTES = 16384
"""Smallest message [bytes of data] :func:`pack` compresses (a smaller one goes as it is)."""
PACK_LEVEL = 3
"""zlib level: 1–3 compress these arrays within 1 % of 6–9, in half the time or less."""


def pack(msg: Float64MultiArray) -> Float64MultiArray:
    """Return ``msg`` packed (module docstring), or ``msg`` itself where that saves little."""
    values = np.frombuffer(msg.data, dtype=np.float64)
    if values.nbytes < PACK_MIN_BYTES or not msg.layout.dim:
        return msg
    planes = np.ascontiguousarray(values.view(np.uint8).reshape(-1, 8).T)
    packed = zlib.compress(planes.tobytes(), PACK_LEVEL)
    if len(packed) > 0.9 * values.nbytes:
        return msg
    out = Float64MultiArray()
    out.layout.dim = [msg.layout.dim[0],
                      MultiArrayDimension(label=f'{PACKED}{CODEC}:{values.size}',
                                          size=len(packed), stride=len(packed)),
                      *msg.layout.dim[1:]]
    out.layout.data_offset = msg.layout.data_offset
    words = array.array('d')
    words.frombytes(packed + bytes(-len(packed) % 8))
    out.data = words
    return out


def unpack(msg: Float64MultiArray) -> Float64MultiArray:
    """Return the message :func:`pack` packed (``msg`` itself if it is not packed)."""
    dims = msg.layout.dim
    if len(dims) < 2 or not dims[1].label.startswith(PACKED):
        return msg
    parts = dims[1].label.split(':')
    if len(parts) != 3 or parts[1] != CODEC or not parts[2].isdigit():
        raise PlanMessageError(f'packed plan message of unknown form {dims[1].label!r}')
    count, size = int(parts[2]), dims[1].size
    raw = np.frombuffer(msg.data, dtype=np.float64).view(np.uint8)
    if not 0 < size <= len(raw) < size + 8:
        raise PlanMessageError(f'packed plan message holds {len(raw)} bytes, its label says '
                               f'{size}')
    inflate = zlib.decompressobj()
    try:
        planes = inflate.decompress(raw[:size].tobytes(), 8 * count + 1)
    except zlib.error as error:
        raise PlanMessageError(f'packed plan message does not inflate: {error}') from None
    if len(planes) != 8 * count or not inflate.eof or inflate.unconsumed_tail:
        raise PlanMessageError(f'packed plan message does not inflate to {count} values')
    regrouped = np.frombuffer(planes, dtype=np.uint8).reshape(8, count).T
    values = np.ascontiguousarray(regrouped).view(np.float64).reshape(-1)
    out = Float64MultiArray()
    out.layout.dim = [dims[0], *dims[2:]]
    out.layout.data_offset = msg.layout.data_offset
    out.data = _data(values)
    return out
