"""
Synthetic bags of flights whose members are not x' = u (written with rosbags, no ROS).

Flights of a Case 3 model under the realtime simulator's rule (a member's last command
held, zero after the timeout) or the lockstep one, written as the recorder would.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from team_control.contract import cdr
from team_control.contract.bag_keys import CUSTOM_MODE, CUSTOM_SCENARIO, CUSTOM_VERSION
from team_control.contract.names import cmd_topic, FLIGHT_START, pose_topic
from team_control.contract.units import Units
from team_control.numerics.world.team_model import KinematicTeam
from team_control.numerics.world.wind import wind_of
from team_control.scenario_loader import scenario_from_text
import yaml


CONFIG = Path(__file__).resolve().parents[2] / 'config'
STEPS = 60


def scenario_text(wind: bool = True, dynamics: bool = True, B: list | None = None) -> str:
    """Return config/case3_drift.yaml shortened to STEPS, with or without wind/dynamics."""
    data = yaml.safe_load((CONFIG / 'case3_drift.yaml').read_text())
    data['horizon']['steps'] = STEPS
    if not wind:
        del data['wind']
    if not dynamics:
        del data['dynamics']
    elif B is not None:
        data['dynamics']['B'] = B
    return yaml.safe_dump(data, sort_keys=False)


def held_flight(text: str, seed: int = 0) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """
    Fly the scenario with the realtime simulator's rule; return (x, applied u, commands).

    Commands are random; on some steps a member's command is late (the last one is held)
    and on some it is older than the timeout (zero is applied): commands[i] maps the
    steps whose /<member>/cmd_vel arrived to the command, which differs from the applied
    control on the late and zero steps.
    """
    sc = scenario_from_text(text)
    rng = np.random.default_rng(seed)
    m, n = sc.m, sc.dimension
    team = KinematicTeam(sc.starts, dynamics=sc.dynamics, wind=wind_of(sc), t0=sc.horizon.t0)
    grid = sc.horizon.grid
    x = [team.positions.copy()]
    applied = np.zeros((STEPS, m, n))
    commands: list[dict[int, np.ndarray]] = [{} for _ in range(m)]
    held = np.zeros((m, n))
    for k in range(STEPS):
        for i in range(m):
            fate = rng.uniform()
            if fate < 0.15:          # late: the last command stays
                applied[k, i] = held[i]
            elif fate < 0.25:        # too old: zero velocity
                applied[k, i] = 0.0
            else:
                commands[i][k] = rng.normal(size=n)
                applied[k, i] = held[i] = commands[i][k]
            if fate < 0.25 and rng.uniform() < 0.5:   # it does arrive, after the tick
                commands[i][k] = rng.normal(size=n)
        x.append(team.step(applied[k], float(grid[k + 1] - grid[k])).copy())
    return np.array(x), applied, commands


def write_bag(path: Path, text: str, mode: str, x: np.ndarray,
              commands: list[dict[int, np.ndarray]], moved_ns: int | None = None) -> None:
    """
    Write a flight bag as the recorder does: poses, commands, flight start, custom data.

    ``moved_ns``: the flight start was moved, as the realtime simulator does when a member
    answers step 0 after S: a first start at 10 s, its step-0 poses, then the flown start
    ``moved_ns`` later (S, from which the poses of ``x`` are stamped).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    sc = scenario_from_text(text)
    units = Units.of_scenario(sc)
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_custom_data(CUSTOM_SCENARIO, text)
    writer.set_custom_data(CUSTOM_MODE, mode)
    writer.set_custom_data(CUSTOM_VERSION, 'test')
    writer.open()
    start = writer.add_connection(FLIGHT_START, 'std_msgs/msg/Header', typestore=cdr.TYPESTORE)
    poses = [writer.add_connection(pose_topic(name), 'geometry_msgs/msg/PoseStamped',
                                   typestore=cdr.TYPESTORE) for name in sc.names]
    first = 0 if moved_ns is None else 10 * 10 ** 9
    if moved_ns is not None:                        # the first start, its step-0 poses
        writer.write(start, 1, cdr.encode(cdr.TYPESTORE.types['std_msgs/msg/Header'](
            stamp=cdr.stamp(first), frame_id='')))
        for i in range(sc.m):
            writer.write(poses[i], 2, cdr.encode(units.pose(x[0, i], first)))
    flown = first + (moved_ns or 0)
    writer.write(start, 3, cdr.encode(cdr.TYPESTORE.types['std_msgs/msg/Header'](
        stamp=cdr.stamp(flown), frame_id='')))
    cmds = [writer.add_connection(cmd_topic(name), 'geometry_msgs/msg/TwistStamped',
                                  typestore=cdr.TYPESTORE) for name in sc.names]
    for k in range(len(x)):
        stamp = flown + units.stamp_ns(k)
        for i in range(sc.m):
            writer.write(poses[i], 10 * k + 12, cdr.encode(units.pose(x[k, i], stamp)))
            if k in commands[i]:
                writer.write(cmds[i], 10 * k + 13, cdr.encode(
                    units.command(commands[i][k], cdr.stamp(stamp))))
    writer.close()
