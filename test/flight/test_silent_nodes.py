"""
``fly`` follows a flight by messages (/diagnostics, /team/flight_status), never by log text.

With ``--log-level fatal`` every node is silent: not one log line reaches the logs, and
the flight still starts, is followed, ends and leaves the same outputs. The bag holds
/team/flight_status as recorded, and it says ``done``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from support.flights import cli
from support.scenario_files import offline, scenario_copy
from team_control.numerics.closed_loop import wire_of

pytestmark = pytest.mark.ros


def test_fly_with_every_node_silent_still_flies(installed, tmp_path):
    """No node logs a line, and fly flies, shows progress and equals simulate."""
    from rosbags.rosbag2 import Reader
    from team_control.contract import flight_status
    from team_control.records.bag import read_flight

    path = scenario_copy(tmp_path, 'paper_fig1.yaml', steps=100)
    out = tmp_path / 'fly'
    result = cli(['fly', path, '-o', out, '--no-figures', '--log-level', 'fatal'],
                 installed.env())
    print(result.stdout, result.stderr)
    assert result.returncode == 0, result.stderr
    logs = {log.name: log.read_text() for log in (out / 'logs').glob('*.log')}
    assert len(logs) == 1 + 1 + 3 + 1        # recorder, planner, three controllers, simulator
    spoken = {name: text for name, text in logs.items() if '] [' in text}
    assert spoken == {}, spoken             # not one ROS log line
    assert 'fly: step 100/100 (100 %)' in result.stdout
    assert 'fly: flight complete: 100 steps' in result.stdout
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['flight']['flight_wall_s'] > 0 and metrics['missing_steps'] == {}
    expected, _ = offline(path)
    flown = read_flight(out / 'bag')
    assert np.array_equal(flown.trajectory.x, wire_of(flown.scenario).seen(expected.x))
    with Reader(out / 'bag') as reader:
        wanted = [c for c in reader.connections if c.topic == '/team/flight_status']
        states = [flight_status.decode(raw) for _, _, raw in reader.messages(connections=wanted)]
    assert states and states[-1].state == 'done' and states[-1].step == 100
