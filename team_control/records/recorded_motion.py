"""
Each member's poses and commands as a bag recorded them, with both their times.

What ``team-control identify`` fits (numerics/identify.py). Read with rosbags through
:mod:`team_control.records.bag` (its reader and the scenario the recorder stored); unlike
:func:`~team_control.records.bag.read_flight` nothing is resampled at the steps:

* poses: /<member>/pose when the bag has it, else the member's row of /team/poses;
  their header stamps, the bag's receive times and the positions [m; the poses' frame];
* commands: every /<member>/cmd_vel with finite values, their header stamps, receive
  times and linear velocities [m/s; the commands' frame].

Times are ns of the recording's clocks: header stamps are the publisher's (the
simulator's clock, or a driver's), receive times the recorder's (the system clock, or
/clock in a lockstep flight, where the recorder uses sim time). Only the first
``dimension`` coordinates are kept (a 2-D flight's z is its altitude, held apart).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from team_control.contract.cdr import (decode, header_stamp_ns, pose_array_positions,
                                       twist_stamped_linear)
from team_control.contract.names import cmd_topic, pose_topic, TEAM_POSES
from team_control.errors import FlightBagError
from team_control.records.bag import open_reader, stored_scenario
from team_control.scenario import Scenario


@dataclass(frozen=True)
class MemberMotion:
    """
    One member's recorded poses and commands (module docstring).

    ``pose_stamps``, ``pose_received`` (P,) [ns] increasing by stamp; ``positions``
    (P, n) [m]; ``command_stamps``, ``command_received`` (C,) [ns] in the order received;
    ``commands`` (C, n) [m/s].
    """

    name: str
    pose_stamps: np.ndarray
    pose_received: np.ndarray
    positions: np.ndarray
    command_stamps: np.ndarray
    command_received: np.ndarray
    commands: np.ndarray


@dataclass(frozen=True)
class RecordedMotion:
    """The members' motions of one bag, its scenario and the simulator mode recorded."""

    path: Path
    scenario: Scenario
    mode: str | None
    members: dict[str, MemberMotion]


def read_motion(bag: str | Path, names: tuple[str, ...] | None = None) -> RecordedMotion:
    """
    Read the poses and commands of ``names`` (None: every member) from a flight's bag.

    FlightBagError for a bag that is not a team_control flight or a name that is not one
    of its members.
    """
    from team_control.contract.bag_keys import CUSTOM_MODE

    path = Path(bag)
    scenario, custom = stored_scenario(path)
    wanted = scenario.names if names is None else names
    for name in wanted:
        if name not in scenario.names:
            raise FlightBagError(f'{path}: no member {name!r} in the flight (its members: '
                                 f'{", ".join(scenario.names)})')
    n = scenario.dimension
    poses: dict[str, list[tuple[int, int, np.ndarray]]] = {name: [] for name in wanted}
    commands: dict[str, list[tuple[int, int, np.ndarray]]] = {name: [] for name in wanted}
    pose_topics = {pose_topic(name): name for name in wanted}
    cmd_topics = {cmd_topic(name): name for name in wanted}
    rows = {name: scenario.names.index(name) for name in wanted}
    with open_reader(path) as reader:
        topics = {c.topic for c in reader.connections}
        team = not any(topic in topics for topic in pose_topics)
        want = set(cmd_topics) | ({TEAM_POSES} if team else set(pose_topics))
        connections = [c for c in reader.connections if c.topic in want]
        for connection, received, raw in reader.messages(connections=connections):
            topic = connection.topic
            if topic in cmd_topics:
                try:
                    stamp, _, linear = twist_stamped_linear(raw)
                except (ValueError, UnicodeDecodeError):
                    continue
                if np.all(np.isfinite(linear)):
                    commands[cmd_topics[topic]].append((stamp, received, linear[:n].copy()))
            elif topic in pose_topics:
                msg = decode(raw, connection.msgtype)
                p = msg.pose.position
                poses[pose_topics[topic]].append(
                    (header_stamp_ns(raw), received, np.array([p.x, p.y, p.z])[:n]))
            else:
                stamp, _, metres = pose_array_positions(raw)
                if len(metres) == len(scenario.names):
                    for name, i in rows.items():
                        poses[name].append((stamp, received, np.array(metres[i, :n])))
    members = {name: _motion(name, poses[name], commands[name], n) for name in wanted}
    return RecordedMotion(path=path, scenario=scenario, mode=custom.get(CUSTOM_MODE),
                          members=members)


def _motion(name: str, poses: list[tuple[int, int, np.ndarray]],
            commands: list[tuple[int, int, np.ndarray]], n: int) -> MemberMotion:
    """Stack a member's samples: poses sorted by stamp, commands in the order received."""
    poses = sorted(poses, key=lambda sample: sample[0])

    def column(samples: list[tuple[int, int, np.ndarray]], j: int) -> np.ndarray:
        return np.array([sample[j] for sample in samples], dtype=np.int64)

    def values(samples: list[tuple[int, int, np.ndarray]]) -> np.ndarray:
        return np.array([sample[2] for sample in samples], dtype=float).reshape(-1, n)

    return MemberMotion(name=name, pose_stamps=column(poses, 0), pose_received=column(poses, 1),
                        positions=values(poses), command_stamps=column(commands, 0),
                        command_received=column(commands, 1), commands=values(commands))
