"""
Helpers of the tests that fly through processes: the colcon install, the CLI, bags.

Not a test module: the test files import these, and test/conftest.py builds the
``installed`` fixture (one colcon build per session) with :func:`build_install`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'


@dataclass
class Install:
    """A colcon install of the package in a temporary workspace."""

    workspace: Path
    prefix: Path
    build_seconds: float

    @property
    def lib(self) -> Path:
        """Return install/team_control/lib/team_control, where ``ros2 run`` looks."""
        return self.prefix / 'lib' / 'team_control'

    def env(self, **extra: str) -> dict[str, str]:
        """Return the environment of a child: this install first on AMENT_PREFIX_PATH."""
        env = dict(os.environ)
        env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(self.prefix), sys.prefix])
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.update(extra)
        return env


def build_install(ws: Path) -> Install:
    """Build the package with colcon (symlink install) in the empty workspace ``ws``."""
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix)
    start = time.monotonic()
    result = subprocess.run(
        [sys.executable, '-m', 'colcon', '--log-base', str(ws / 'log'), 'build',
         '--symlink-install', '--base-paths', str(ROOT), '--build-base', str(ws / 'build'),
         '--install-base', str(ws / 'install')],
        cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return Install(ws, ws / 'install' / 'team_control', time.monotonic() - start)


def cli(args: list[str], env: dict[str, str], timeout: float = 240.0
        ) -> subprocess.CompletedProcess:
    """Run ``team-control ARGS`` to completion."""
    return subprocess.run([sys.executable, '-m', 'team_control.cli', *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)


def start_cli(args: list[str], env: dict[str, str], out: Path) -> subprocess.Popen:
    """Start ``team-control ARGS`` in its own session, output to ``out``."""
    with open(out, 'wb') as log:
        return subprocess.Popen([sys.executable, '-m', 'team_control.cli', *map(str, args)],
                                env=env, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)


def wait_for_line(path: Path, text: str, timeout: float, process: subprocess.Popen) -> None:
    """Wait until ``path`` holds a line with ``text`` (fail if ``process`` ends first)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.is_file() and text in path.read_text(errors='replace'):
            return
        if process.poll() is not None:
            pytest.fail(f'process ended (status {process.returncode}) before {text!r} '
                        f'appeared in {path}')
        time.sleep(0.05)
    pytest.fail(f'{text!r} not in {path} after {timeout} s')


def read_pids(out: Path, timeout: float = 60.0) -> dict:
    """Return DIR/logs/pids.json once it lists the simulator."""
    path = out / 'logs' / 'pids.json'
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.is_file():
            try:
                pids = json.loads(path.read_text())
            except ValueError:
                pids = {}
            if 'kinematic_simulator' in pids.get('processes', {}):
                return pids
        time.sleep(0.05)
    pytest.fail(f'{path} does not list the simulator after {timeout} s')


def stop_process(process: subprocess.Popen) -> None:
    """
    Stop a test's child process group if it is still running.

    SIGINT first: ``fly`` then stops its own children (each in its own session, which a
    SIGKILL to fly's group would leave running); SIGKILL only if it does not exit.
    """
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(40)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(10)


def bag_poses(bag: Path, member: str, names: Sequence[str]) -> list[tuple[int, int, np.ndarray]]:
    """
    Return (bag receive time ns, header stamp ns, position) of every pose of ``member``.

    Read with rosbags directly: /<member>/pose when the bag has it, else the member's row
    of /team/poses (``names`` is the scenario's member order).
    """
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores

    store = get_typestore(Stores.ROS2_JAZZY)
    out = []
    with Reader(bag) as reader:
        topics = {c.topic for c in reader.connections}
        topic = f'/{member}/pose' if f'/{member}/pose' in topics else '/team/poses'
        assert topic in topics, f'{bag} has neither /{member}/pose nor /team/poses'
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, received, raw in reader.messages(connections=connections):
            msg = store.deserialize_cdr(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            pose = msg.pose if topic != '/team/poses' else msg.poses[list(names).index(member)]
            p = pose.position
            out.append((received, stamp, np.array([p.x, p.y, p.z])))
    return out


def command_steps(bag: Path, member: str, start_ns: int, period_ns: int,
                  moving: bool = False) -> list[int]:
    """
    Return the steps of ``member``'s /<member>/cmd_vel in the bag, from their stamps.

    ``moving``: only the commands of a non-zero velocity.
    """
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores

    store = get_typestore(Stores.ROS2_JAZZY)
    steps = []
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == f'/{member}/cmd_vel']
        assert connections, f'{bag} has no /{member}/cmd_vel'
        for connection, _, raw in reader.messages(connections=connections):
            msg = store.deserialize_cdr(raw, connection.msgtype)
            v = msg.twist.linear
            if moving and v.x == v.y == v.z == 0.0:
                continue
            elapsed = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec - start_ns
            steps.append(int(round(elapsed / period_ns)))     # stamped S + τ_k
    return steps


def killed_member_steps(bag: Path, member: str, names: Sequence[str], start_ns: int,
                        period_ns: int) -> tuple[int, int]:
    """
    Return (its last moving command's step j, the step s of its last move) for a lost member.

    From stamps only (S + τ_k, S the flight start): j from /<member>/cmd_vel (the last
    command of a non-zero velocity: a controller may command zero before it goes, e.g.
    when its own poses come late), s the step of the first pose from which the member
    never moves again. A command held from step j moves it at j + 1, so s ≥ j + 1.
    """
    poses = bag_poses(bag, member, names)
    last_move = max(j for j in range(1, len(poses))
                    if not np.array_equal(poses[j][2], poses[j - 1][2]))
    assert all(np.array_equal(p, poses[-1][2]) for _, _, p in poses[last_move:])
    elapsed = poses[last_move][1] - start_ns
    assert elapsed % period_ns == 0, elapsed
    return max(command_steps(bag, member, start_ns, period_ns, moving=True)), \
        elapsed // period_ns


def stop_bound_steps(command_timeout: float, period_ns: int) -> int:
    """
    Return how many steps after its last command's step a member may still move.

    Its command is used from tick j (or j + 1 when it comes late) for at most
    floor(command_timeout / period) ticks (the simulator counts the steps it flew), one
    more for the late case, one for a tick jitter, and the pose after the last tick.
    """
    return int(np.ceil(command_timeout * 1e9 / period_ns)) + 3


def interrupt_start_up(fly: subprocess.Popen, out: Path, log: Path) -> tuple[int, float]:
    """
    Send ``fly`` SIGINT, before the plan is out; return (its status, seconds until it exited).

    Fails if the planner had already published when the signal went: then no start-up was
    interrupted. Prints fly's log and the time.
    """
    import os
    import signal
    import time

    os.kill(fly.pid, signal.SIGINT)
    start = time.monotonic()
    planner = out / 'logs' / 'ellipsoid_planner.log'
    published = planner.is_file() and 'published on' in planner.read_text(errors='replace')
    status = fly.wait(60)
    stopped_in = time.monotonic() - start
    print(log.read_text(), f'fly stopped {stopped_in:.1f} s after SIGINT')
    assert not published, 'the planner published before the signal: no start-up was tested'
    return status, stopped_in
