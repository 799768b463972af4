"""
The recorder's topic roles (rig/recording_topics.py): what must be matched, checked, ended on.

Against the flight's topics written out by hand (docs/interface.md §4): the plan, the
commands, the poses and /clock must be matched (no /clock for an external flight); the
poses are checked by step, the commands only in lockstep, nothing for an external flight.
"""

from __future__ import annotations

import pytest
from team_control.rig.recording_topics import RecordingTopics

NAMES = ('uav1', 'uav2')
PLAN = ['/team/tube', '/uav1/gains', '/uav2/gains']
CMDS = ['/uav1/cmd_vel', '/uav2/cmd_vel']
POSES = ['/uav1/pose', '/uav2/pose']


@pytest.mark.parametrize('mode', ['lockstep', 'realtime', 'external'])
def test_member_poses(mode):
    """Poses on every /<member>/pose: one member's final pose each."""
    roles = RecordingTopics.of(NAMES, 'members', mode)
    clock = [] if mode == 'external' else ['/clock']
    assert list(roles.must_match) == PLAN + CMDS + POSES + clock
    assert list(roles.checked) == {'lockstep': POSES + CMDS, 'realtime': POSES,
                                   'external': []}[mode]
    assert roles.finals == {'/uav1/pose': ('uav1',), '/uav2/pose': ('uav2',)}


def test_team_poses():
    """Poses on /team/poses: every member's final pose in one message."""
    roles = RecordingTopics.of(NAMES, 'team', 'lockstep')
    assert list(roles.must_match) == PLAN + CMDS + ['/team/poses', '/clock']
    assert list(roles.checked) == ['/team/poses'] + CMDS
    assert roles.finals == {'/team/poses': NAMES}
