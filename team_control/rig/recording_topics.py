"""
Which of a flight's topics the recorder must see published, checks step by step, and ends on.

The rules of ros/recorder_node.py without ROS: the bag waits (``matched`` on /diagnostics,
the simulator's ``wait_for_subscribers``) until every topic a flight must have has a
publisher: the plan (/team/tube, every /<member>/gains), every /<member>/cmd_vel, the poses
(/team/poses or every /<member>/pose) and /clock (not in ``mode: external``). At close the
per-step topics are checked for missing steps (rig/recording_end.py): the poses, and in
lockstep every /<member>/cmd_vel (in realtime a command may be missed by design; an
external flight checks none). The final poses (stamped S + τ_N) come on every
/<member>/pose, one member each, or on /team/poses, every member at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from team_control.contract.names import (CLOCK, cmd_topic, gains_topic, pose_topic, TEAM_POSES,
                                         TUBE)


@dataclass(frozen=True)
class RecordingTopics:
    """The topics of one recording by role (see the module docstring)."""

    must_match: tuple[str, ...]
    """Topics that must have a matched publisher before the flight starts."""
    checked: tuple[str, ...]
    """Per-step topics whose steps are checked at close."""
    finals: dict[str, tuple[str, ...]]
    """Pose topic → the members whose final pose it carries."""

    @classmethod
    def of(cls, names: Sequence[str], poses: str, mode: str) -> RecordingTopics:
        """
        Return the topics of a flight of members ``names``.

        ``poses``: 'members' (every /<member>/pose) or 'team' (/team/poses); ``mode``:
        'lockstep', 'realtime' or 'external'.
        """
        finals: dict[str, tuple[str, ...]]
        if poses == 'members':
            finals = {pose_topic(name): (name,) for name in names}
        else:
            finals = {TEAM_POSES: tuple(names)}
        pose_topics = list(finals)
        cmd_topics = [cmd_topic(name) for name in names]
        checked = ([] if mode == 'external' else
                   pose_topics + (cmd_topics if mode == 'lockstep' else []))
        must = [TUBE, *(gains_topic(name) for name in names), *cmd_topics, *pose_topics]
        if mode != 'external':
            must.append(CLOCK)
        return cls(tuple(must), tuple(checked), finals)
