"""
What a simulated flight waits for before its start: the controllers, the plan, the recorder.

Without it the first steps' poses would reach nobody (and be sent again after
``resend_period``), or a recorder would miss them. The flight waits for, in this order:

* a command publisher of every member; then every member's controller (the node in
  namespace /<member>) subscribed to /team/poses or to its own /<member>/pose;
* the plan on /team/tube; with ``wait_for_controllers``, every controller saying on
  /diagnostics (status "<node>: controller", hardware_id the member, value ``plan_id``) that
  it holds that plan;
* every node of ``wait_for_status_readers`` subscribed to /team/flight_status;
* every node of ``wait_for_subscribers`` (the recorder) saying ``matched: True`` on
  /diagnostics (every publisher it records matched), and then subscribed to /clock,
  /team/poses and, with ``wait_for_member_poses``, every /<member>/pose (the first topic it
  is not on is named).

The graph is read through :class:`Graph` (the node's rclpy graph queries, or a test's fake).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Protocol

from team_control.contract.names import CLOCK, FLIGHT_STATUS, pose_topic, TEAM_POSES, TUBE


class Graph(Protocol):
    """The ROS graph as the wait reads it."""

    def command_publishers(self, member: str) -> int:
        """Return the publishers matched to this simulator's /<member>/cmd_vel subscription."""

    def reader_namespaces(self, topic: str) -> set[str]:
        """Return the namespaces of the nodes subscribed to ``topic``."""

    def reader_nodes(self, topic: str) -> set[str]:
        """Return the names of the nodes subscribed to ``topic``."""


class StartWait:
    """The start's handshake of one simulator (see the module docstring)."""

    def __init__(self, names: Sequence[str], wait_for: Iterable[str] = (),
                 status_readers: Iterable[str] = (), wait_for_controllers: bool = False) -> None:
        """Wait for the members ``names``, the nodes ``wait_for`` and ``status_readers``."""
        self.names = tuple(names)
        self.wait_for = [name for name in wait_for if name]
        self.status_readers = [name for name in status_readers if name]
        self.wait_for_controllers = wait_for_controllers
        self.ready_nodes: set[str] = set()
        """The awaited nodes that said every publisher they need is matched."""
        self.holding: dict[str, str] = {}
        """The plan id each member's controller last said it holds (/diagnostics)."""

    @property
    def reads_diagnostics(self) -> bool:
        """Return whether the wait needs /diagnostics (awaited nodes, or controllers' plans)."""
        return bool(self.wait_for) or self.wait_for_controllers

    def note_status(self, name: str, hardware_id: str,
                    values: Sequence[tuple[str, str]]) -> None:
        """Note a /diagnostics status (its key/value pairs): ``matched``, a controller's plan."""
        node = name.split(':', 1)[0]
        if node in self.wait_for and ('matched', 'True') in values:
            self.ready_nodes.add(node)
        if name.endswith(': controller'):
            self.holding[hardware_id] = next((v for k, v in values if k == 'plan_id'), '')

    def missing(self, graph: Graph, plan_id: str | None, member_poses: bool) -> list[str]:
        """Return what the flight still waits for (empty: it can start)."""
        missing = [name for name in self.names if graph.command_publishers(name) == 0]
        if not missing:     # every controller must also hear this simulator's poses
            team = graph.reader_namespaces(TEAM_POSES)
            for name in self.names:
                if f'/{name}' in team:
                    continue
                if f'/{name}' not in graph.reader_namespaces(pose_topic(name)):
                    missing.append(f'the controller of {name} on its poses')
        if plan_id is None:
            missing.append(f'the plan on {TUBE}')
        elif self.wait_for_controllers:
            missing += [f'the controller of {name} to hold plan {plan_id}'
                        for name in self.names if self.holding.get(name) != plan_id]
        if self.status_readers:
            readers = graph.reader_nodes(FLIGHT_STATUS)
            missing += [f'{node} on {FLIGHT_STATUS}' for node in self.status_readers
                        if node not in readers]
        published = [CLOCK, TEAM_POSES]
        if member_poses:
            published += [pose_topic(name) for name in self.names]
        for node in self.wait_for:
            if node not in self.ready_nodes:
                missing.append(f'{node} to match every publisher')
                continue
            for topic in published:
                if node not in graph.reader_nodes(topic):
                    missing.append(f'{node} on {topic}')
                    break
        return missing
