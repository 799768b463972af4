"""trajectory.csv writer and reader (docs/interface.md §3)."""

from __future__ import annotations

import numpy as np
import pytest

from team_control.numerics.core.trajectory import Trajectory
from team_control.records.trajectory_csv import read_trajectory_csv, write_trajectory_csv


def _random_trajectory(n: int, m: int, steps: int, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.1, 1.3, steps + 1)  # grid values that are not short decimals
    x = rng.standard_normal((steps + 1, m, n)) * 10.0 ** rng.integers(-8, 8, (steps + 1, m, n))
    u = rng.standard_normal((steps, m, n)) / 3.0
    if steps:
        u[0, 0, 0] = -0.0
        u[-1, -1, -1] = 5e-324  # smallest subnormal
    x[0, 0, 0] = np.nextafter(1.0, 2.0)
    names = tuple(f'uav_{i}_a' if i % 2 else f'uav{i}' for i in range(m))
    return Trajectory(t=t, x=x, u=u, names=names)


def _assert_bit_equal(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape
    assert a.dtype == b.dtype == np.float64
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))


@pytest.mark.parametrize(('n', 'm', 'steps'), [(2, 3, 17), (3, 6, 40), (2, 1, 1), (3, 2, 0)])
def test_round_trip_is_bit_exact(tmp_path, n, m, steps):
    traj = _random_trajectory(n, m, steps, seed=n * 100 + m)
    path = tmp_path / 'trajectory.csv'
    write_trajectory_csv(path, traj)
    back = read_trajectory_csv(path)
    assert back.names == traj.names
    assert back.n == n and back.m == m and back.steps == steps
    _assert_bit_equal(back.t, traj.t)
    _assert_bit_equal(back.x, traj.x)
    _assert_bit_equal(back.u, traj.u)
    # Writing the read-back trajectory gives the identical file.
    again = tmp_path / 'again.csv'
    write_trajectory_csv(again, back)
    assert again.read_bytes() == path.read_bytes()


def test_file_layout_2d_by_hand(tmp_path):
    traj = Trajectory(
        t=np.array([0.0, 0.5, 1.0]),
        x=np.array([[[0.0, 0.5], [0.5, 0.0]],
                    [[0.25, 0.75], [1.0, 0.5]],
                    [[0.75, 0.75], [1.25, 1.25]]]),
        u=np.array([[[0.5, 0.5], [1.0, 1.0]],
                    [[1.0, 0.0], [0.5, 1.5]]]),
        names=('uav_1', 'b'),
    )
    path = tmp_path / 'trajectory.csv'
    write_trajectory_csv(path, traj)
    assert path.read_text().splitlines() == [
        't,uav_1_x,uav_1_y,uav_1_ux,uav_1_uy,b_x,b_y,b_ux,b_uy',
        '0.0,0.0,0.5,0.5,0.5,0.5,0.0,1.0,1.0',
        '0.5,0.25,0.75,1.0,0.0,1.0,0.5,0.5,1.5',
        '1.0,0.75,0.75,,,1.25,1.25,,',
    ]


def test_file_layout_3d(tmp_path):
    traj = _random_trajectory(3, 2, 5)
    path = tmp_path / 'trajectory.csv'
    write_trajectory_csv(path, traj)
    lines = path.read_text().splitlines()
    assert lines[0] == ('t,uav0_x,uav0_y,uav0_z,uav0_ux,uav0_uy,uav0_uz,'
                        'uav_1_a_x,uav_1_a_y,uav_1_a_z,uav_1_a_ux,uav_1_a_uy,uav_1_a_uz')
    assert len(lines) == 1 + traj.steps + 1
    last = lines[-1].split(',')
    assert last[4:7] == ['', '', ''] and last[10:13] == ['', '', '']
    assert all(c for c in last[:4] + last[7:10])
    assert all(all(c for c in line.split(',')) for line in lines[1:-1])


@pytest.mark.parametrize(('header', 'needle'), [
    ('time,a_x,a_y,a_ux,a_uy', '"t"'),
    ('t', 'no member columns'),
    ('t,a_x,a_y,a_ux', 'multiple of 4'),
    ('t,a_x,a_y,a_uy,a_ux', "expected 'a_ux'"),
    ('t,a_x,a_y,a_ux,a_uy,b_x,b_y,b_ux,c_uy', "expected 'b_uy'"),
    ('t,a_x,a_y,a_z,a_ux,a_uy,a_vz', "expected 'a_uz'"),
    ('t,a_y,a_x,a_ux,a_uy', '<name>_x'),
    ('t,a_x,a_y,a_ux,a_uy,a_x,a_y,a_ux,a_uy', 'twice'),
])
def test_bad_header_raises(tmp_path, header, needle):
    path = tmp_path / 'bad.csv'
    width = header.count(',') + 1
    path.write_text(header + '\n' + ','.join(['0.0'] * width) + '\n')
    with pytest.raises(ValueError) as err:
        read_trajectory_csv(path)
    assert needle in str(err.value)


def test_bad_rows_raise(tmp_path):
    path = tmp_path / 'bad.csv'
    header = 't,a_x,a_y,a_ux,a_uy\n'
    path.write_text(header + '0.0,0,0,1,1\n1.0,1,1,1,1\n')
    with pytest.raises(ValueError, match='last row'):
        read_trajectory_csv(path)
    path.write_text(header + '0.0,0,0,1\n1.0,1,1,,\n')
    with pytest.raises(ValueError, match='line 2 has 4 cells'):
        read_trajectory_csv(path)
    path.write_text(header + '0.0,0,0,,1\n1.0,1,1,,\n')
    with pytest.raises(ValueError, match='line 2'):
        read_trajectory_csv(path)
    path.write_text(header + '0.0,0,0,1,1\n0.0,1,1,,\n')
    with pytest.raises(ValueError, match='does not increase'):
        read_trajectory_csv(path)
    path.write_text(header)
    with pytest.raises(ValueError, match='no rows'):
        read_trajectory_csv(path)


def test_writer_rejects_inconsistent_trajectory(tmp_path):
    good = _random_trajectory(2, 2, 3)
    bad = Trajectory(t=good.t, x=good.x, u=good.u[:-1], names=good.names)
    with pytest.raises(ValueError, match='trajectory.u'):
        write_trajectory_csv(tmp_path / 'x.csv', bad)
    bad = Trajectory(t=good.t, x=good.x, u=good.u, names=('a,b', 'c'))
    with pytest.raises(ValueError, match='column prefix'):
        write_trajectory_csv(tmp_path / 'x.csv', bad)


def _reference_csv(trajectory: Trajectory) -> bytes:
    """Return the file written cell by cell: repr of every float, row by row (the definition)."""
    n = trajectory.x.shape[2]
    axes = 'xyz'[:n]
    header = ['t'] + [f'{name}_{kind}{a}' for name in trajectory.names
                      for kind in ('', 'u') for a in axes]
    lines = [','.join(header)]
    steps = len(trajectory.t) - 1
    for k in range(steps + 1):
        row = [repr(float(trajectory.t[k]))]
        for i in range(len(trajectory.names)):
            row += [repr(float(v)) for v in trajectory.x[k, i]]
            row += [repr(float(v)) for v in trajectory.u[k, i]] if k < steps else [''] * n
        lines.append(','.join(row))
    return ('\n'.join(lines) + '\n').encode('utf-8')


@pytest.mark.parametrize(('n', 'm', 'steps'),
                         [(2, 3, 17), (3, 7, 40), (2, 1, 1), (3, 2, 0), (3, 1, 5)])
def test_bytes_equal_the_cell_by_cell_definition(tmp_path, n, m, steps):
    """The table-at-once writer gives byte for byte the cell-by-cell file."""
    traj = _random_trajectory(n, m, steps, seed=7 * n + m)
    path = tmp_path / 'trajectory.csv'
    write_trajectory_csv(path, traj)
    assert path.read_bytes() == _reference_csv(traj)
