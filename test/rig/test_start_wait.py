"""
The simulator's start handshake (rig/start_wait.py) on a fake graph: the race rules.

A flight starts only once every member's controller publishes commands and hears its poses,
the plan is in (and, asked for, held by every controller), the status readers listen, and
the recorder said it matched every publisher and listens to /clock, /team/poses (and the
member poses, asked for) — else it would miss the first steps.
"""

from __future__ import annotations

from team_control.rig.start_wait import StartWait

NAMES = ('uav1', 'uav2')


class FakeGraph:
    """Publishers and readers set by hand."""

    def __init__(self) -> None:
        """Start with no publisher and no reader."""
        self.commanders: dict[str, int] = {}
        self.readers: dict[str, set[tuple[str, str]]] = {}

    def read(self, topic: str, node: str, namespace: str = '/') -> None:
        """Subscribe node ``node`` in ``namespace`` to ``topic``."""
        self.readers.setdefault(topic, set()).add((node, namespace))

    def command_publishers(self, member: str) -> int:
        """Return the command publishers of ``member``."""
        return self.commanders.get(member, 0)

    def reader_namespaces(self, topic: str) -> set[str]:
        """Return the readers' namespaces."""
        return {ns for _, ns in self.readers.get(topic, set())}

    def reader_nodes(self, topic: str) -> set[str]:
        """Return the readers' names."""
        return {node for node, _ in self.readers.get(topic, set())}


def controllers(graph: FakeGraph, team: bool = True) -> None:
    """Put every member's controller in: commands, and the poses (/team/poses or its own)."""
    for name in NAMES:
        graph.commanders[name] = 1
        graph.read('/team/poses' if team else f'/{name}/pose', 'uav_controller', f'/{name}')


def test_the_controllers_must_command_and_hear_their_poses():
    """Command publishers first; then each controller on /team/poses or its own pose topic."""
    wait, graph = StartWait(NAMES), FakeGraph()
    assert wait.missing(graph, 'p1', False) == ['uav1', 'uav2']
    graph.commanders.update(uav1=1, uav2=1)
    assert wait.missing(graph, 'p1', False) == ['the controller of uav1 on its poses',
                                                'the controller of uav2 on its poses']
    graph.read('/team/poses', 'uav_controller', '/uav1')
    graph.read('/uav2/pose', 'uav_controller', '/uav2')
    graph.read('/uav1/pose', 'someone', '/elsewhere')
    assert wait.missing(graph, 'p1', False) == []
    assert wait.missing(graph, None, False) == ['the plan on /team/tube']


def test_wait_for_controllers_needs_every_controller_to_hold_the_plan():
    """With wait_for_controllers: each controller's status must name the plan id in use."""
    wait, graph = StartWait(NAMES, wait_for_controllers=True), FakeGraph()
    controllers(graph)
    assert wait.reads_diagnostics
    wait.note_status('/uav1/uav_controller: controller', 'uav1', [('plan_id', 'p1')])
    wait.note_status('/uav2/uav_controller: controller', 'uav2', [('plan_id', 'p0')])
    assert wait.missing(graph, 'p1', False) == ['the controller of uav2 to hold plan p1']
    wait.note_status('/uav2/uav_controller: controller', 'uav2', [('plan_id', 'p1')])
    assert wait.missing(graph, 'p1', False) == []


def test_the_recorder_must_say_matched_then_be_on_every_published_topic():
    """The race: 'matched: True' first, then /clock, /team/poses, member poses if asked."""
    wait = StartWait(NAMES, wait_for=['flight_recorder', ''], status_readers=['fly'])
    graph = FakeGraph()
    controllers(graph, team=False)
    assert wait.missing(graph, 'p1', True) == ['fly on /team/flight_status',
                                               'flight_recorder to match every publisher']
    graph.read('/team/flight_status', 'fly')
    wait.note_status('flight_recorder: recorder', 'team', [('matched', 'False')])
    assert wait.missing(graph, 'p1', True) == ['flight_recorder to match every publisher']
    wait.note_status('other: recorder', 'team', [('matched', 'True')])      # not awaited
    wait.note_status('flight_recorder: recorder', 'team', [('matched', 'True')])
    assert wait.ready_nodes == {'flight_recorder'}
    assert wait.missing(graph, 'p1', True) == ['flight_recorder on /clock']
    graph.read('/clock', 'flight_recorder')
    graph.read('/team/poses', 'flight_recorder')
    assert wait.missing(graph, 'p1', False) == []
    assert wait.missing(graph, 'p1', True) == ['flight_recorder on /uav1/pose']
    graph.read('/uav1/pose', 'flight_recorder')
    graph.read('/uav2/pose', 'flight_recorder')
    assert wait.missing(graph, 'p1', True) == []
    assert not StartWait(NAMES).reads_diagnostics
