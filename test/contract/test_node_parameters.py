"""
Every node's parameter table (contract/node_parameters.py): the docs and the nodes follow it.

docs/interface.md §4.1 holds the tables as the module writes them; a controller node (and
the host of composed controllers) declares exactly its table's parameters, with its
defaults, descriptions and read_only; each check refuses a bad value with exit status 2
and one line ``parameter NAME …``, and passes the default.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from team_control.contract.node_parameters import CONTROLLER, CONTROLLER_GROUP, markdown, NODES

DOCS = Path(__file__).resolve().parents[2] / 'docs' / 'interface.md'


def test_the_interface_doc_holds_the_parameter_tables_the_code_declares():
    """The block between the markers of docs/interface.md §4.1 is markdown(), line for line."""
    text = DOCS.read_text()
    begin, end = '<!-- parameter tables: begin -->\n', '<!-- parameter tables: end -->'
    block = text[text.index(begin) + len(begin):text.index(end)]
    assert block == markdown()
    for node, table in NODES.items():
        assert f'#### `{node}`' in block
        assert all(f'| `{p.name}` |' in block for p in table)


def test_every_default_passes_its_check_and_names_are_unique():
    """A node starts with its defaults: no check refuses one; no name twice in a table."""
    for node, table in NODES.items():
        names = [p.name for p in table]
        assert len(set(names)) == len(names), node
        assert all(p.problem(p.default) is None for p in table
                   if p.default is not None and p.name not in ('scenario', 'output')), node
        assert all(p.description and isinstance(p.default, (p.kind, type(None)))
                   for p in table), node


@pytest.mark.ros
def test_a_controller_declares_its_table(context):
    """Names, defaults, descriptions and read_only of a controller node are the table's."""
    from rclpy.parameter import Parameter
    from team_control.ros.controller_node import UavController

    node = UavController(namespace='/uav1', context=context,
                         parameter_overrides=[Parameter('member', value='uav1')])
    try:
        declared = {name: node.describe_parameter(name) for name in
                    [p.name for p in CONTROLLER]}
        for p in CONTROLLER:
            assert declared[p.name].description == p.description, p.name
            assert declared[p.name].read_only == p.read_only, p.name
            if p.name != 'member':
                assert node.get_parameter(p.name).value == p.default, p.name
        ros_own = ('use_sim_time', 'start_type')
        own = {name for name in node._parameters if not name.startswith(ros_own)}
        assert own == {p.name for p in CONTROLLER}
    finally:
        node.destroy_node()


@pytest.mark.ros
@pytest.mark.parametrize('name, value, line', [
    ('pose_source', 'all', "parameter pose_source must be one of ('members', 'team'), got 'all'"),
    ('pose_qos', 'fast', "parameter pose_qos must be one of ('sensor_data', 'reliable'), got "
                         "'fast'"),
    ('pose_frame', '', 'parameter pose_frame is empty: give the frame of the poses'),
    ('lost_timeout', 0.0, 'parameter lost_timeout must be > 0 seconds, got 0.0'),
    ('pose_age_bound', -0.1, 'parameter pose_age_bound must be >= 0 seconds, got -0.1'),
    ('command_timeout', float('inf'), 'parameter command_timeout must be a finite number of '
                                      'seconds > 0, got inf'),
])
def test_a_controller_refuses_a_bad_value_in_one_line(context, name, value, line):
    """Each check of the controller's table ends the node with status 2 and its line."""
    from rclpy.parameter import Parameter
    from team_control.ros.controller_node import UavController
    from team_control.ros.node_main import NodeExit

    with pytest.raises(NodeExit) as error:
        UavController(namespace='/uav1', context=context, parameter_overrides=[
            Parameter('member', value='uav1'), Parameter(name, value=value)])
    assert error.value.status == 2 and str(error.value) == line


@pytest.mark.ros
def test_the_controller_host_declares_its_table(context):
    """``uav_controllers``' members (a string list, settable) and node_services (read only)."""
    from rclpy.parameter import Parameter
    from team_control.ros.controller_group import ControllerGroup

    node = ControllerGroup(context=context, parameter_overrides=[
        Parameter('members', value=['uav1'])])
    try:
        for p in CONTROLLER_GROUP:
            described = node.describe_parameter(p.name)
            assert described.description == p.description, p.name
            assert described.read_only == p.read_only, p.name
        assert list(node.get_parameter('members').value) == ['uav1']
    finally:
        node.destroy_node()
