"""
Declare a node's ROS parameters from its table (contract/node_parameters.py) and check them.

Each parameter is declared with its default and a ParameterDescriptor holding its
description (``read_only`` where the table says); a value its check refuses ends the node
with exit status 2 and one line ``parameter NAME …`` (:class:`~.node_main.NodeExit`).
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter as RosParameter
from team_control.contract.node_parameters import Parameter
from team_control.ros.node_main import NodeExit


def declare(node: Node, table: tuple[Parameter, ...]) -> dict[str, Any]:
    """
    Declare every parameter of ``table`` on ``node``; return the values, checked.

    The values are those ROS gives (bool, int, float, str, or a list of them), each of
    the type its row declares: Any, as rclpy types them.
    """
    values: dict[str, Any] = {}
    for p in table:
        descriptor = ParameterDescriptor(description=p.description, read_only=p.read_only)
        if p.default is None:       # no default: a typed parameter that must be given
            descriptor.type = ParameterType.PARAMETER_STRING_ARRAY
            node.declare_parameter(p.name, RosParameter.Type.STRING_ARRAY, descriptor)
            try:
                values[p.name] = node.get_parameter(p.name).value
            except Exception:       # noqa: B902 - an unset typed parameter raises
                values[p.name] = None
            continue
        node.declare_parameter(p.name, p.default, descriptor)
        values[p.name] = node.get_parameter(p.name).value
    for p in table:
        problem = p.problem(values[p.name]) if values[p.name] is not None else None
        if problem is not None:
            raise NodeExit(2, f'parameter {p.name} {problem}')
    return values
