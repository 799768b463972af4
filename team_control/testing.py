"""
Launch-free test harness: fly a team in one process, with one executor and its own Context.

Use it in your own pytest tests (no launch files, no subprocesses)::

    from team_control.testing import team_flight

    def test_my_scenario_stays_in_the_tube():
        with team_flight('config/paper_fig1.yaml') as flight:
            trajectory = flight.fly(timeout=60.0)
        assert trajectory.x.shape[0] == 1001

:func:`team_flight` starts the ellipsoid planner, one controller per member and the
kinematic simulator (lockstep by default) as nodes of a private
:class:`rclpy.context.Context`, spun by one SingleThreadedExecutor. It applies the
networking rule (docs/interface.md §5) before the context starts: it sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the environment already sets it, and
uses ``ROS_DOMAIN_ID`` from the environment (or ``domain_id=``). Extra nodes of your own
(an injector, a late controller) join with :meth:`TeamFlight.add`, created with
``context=flight.context``.

``lean=True`` spins them with the executables' own lean loop
(:func:`team_control.ros.hot_loop.spin_hot`: every node's per-step subscriptions and
timers in one wait set, everything else in an executor turn every
``SPIN_PERIOD``), the loop a ``uav_controllers`` process runs; the default
is the plain executor.

The nodes are the executables' own classes, so a scenario with ``safety: {filter:
barrier}`` flies with every controller's safety filter, exactly as ``fly`` and
``simulate``; each controller's counters are on ``flight.controllers[name].core.stats``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
import os
from pathlib import Path
import time
from typing import TypeVar

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from team_control.numerics.core.trajectory import Trajectory
from team_control.ros.controller_node import UavController
from team_control.ros.hot_loop import spin_hot
from team_control.ros.node_main import SPIN_PERIOD
from team_control.ros.planner_node import EllipsoidPlanner
from team_control.ros.simulator_node import KinematicSimulator


def apply_networking_rule(domain_id: int | None = None) -> int:
    """Keep DDS on loopback; return the ROS domain id to use (env ROS_DOMAIN_ID by default)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if domain_id is None:
        domain_id = int(os.environ.get('ROS_DOMAIN_ID', '0'))
    return domain_id


AnyNode = TypeVar('AnyNode', bound=Node)
"""A node of any kind (TeamFlight.add returns the node it was given)."""


class TeamFlight:
    """Nodes of one in-process flight and the executor that spins them."""

    def __init__(self, context: Context, executor: SingleThreadedExecutor,
                 scenario: Path, lean: bool = False) -> None:
        """Hold the context and the executor; nodes are added by :func:`team_flight`."""
        self.context = context
        self.lean = lean
        self.executor = executor
        self.scenario = scenario
        self.planner: EllipsoidPlanner | None = None
        self.controllers: dict[str, UavController] = {}
        self.simulator: KinematicSimulator | None = None
        self.nodes: list[Node] = []

    def add(self, node: AnyNode) -> AnyNode:
        """Spin ``node`` with the others (create it with ``context=flight.context``)."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node: Node) -> None:
        """Stop spinning ``node`` and destroy it (a planner restart, a controller lost)."""
        self.executor.remove_node(node)
        self.nodes.remove(node)
        if node is self.planner:
            self.planner = None
        if node is self.simulator:
            self.simulator = None
        self.controllers = {name: c for name, c in self.controllers.items() if c is not node}
        node.destroy_node()

    def start_planner(self, scenario: str | Path | None = None) -> EllipsoidPlanner:
        """Start (or restart, with another scenario) the ellipsoid planner."""
        if self.planner is not None:
            self.remove(self.planner)
        self.planner = self.add(EllipsoidPlanner(context=self.context, parameter_overrides=[
            Parameter('scenario', value=str(scenario or self.scenario))]))
        return self.planner

    def start_controller(self, member: str, *, lockstep: bool = True,
                         pose_source: str = 'team', **parameters: object) -> UavController:
        """Start the controller of ``member`` (``parameters``: more, e.g. pose_age_bound)."""
        # the simulator publishes reliable and a lockstep flight must not lose a pose (what
        # fly does too); a stand-in for real drivers passes pose_qos='sensor_data'
        parameters.setdefault('pose_qos', 'reliable')
        overrides = [Parameter('member', value=member), Parameter('lockstep', value=lockstep),
                     Parameter('pose_source', value=pose_source)]
        overrides += [Parameter(name, value=value) for name, value in parameters.items()]
        node = UavController(context=self.context, namespace=f'/{member}',
                             parameter_overrides=overrides)
        self.controllers[member] = self.add(node)
        return node

    def start_simulator(self, mode: str = 'lockstep', **parameters: object) -> KinematicSimulator:
        """Start the kinematic simulator (it does not exit at the end of the flight)."""
        overrides = [Parameter('scenario', value=str(self.scenario)),
                     Parameter('mode', value=mode), Parameter('exit_at_end', value=False)]
        overrides += [Parameter(name, value=value) for name, value in parameters.items()]
        self.simulator = self.add(KinematicSimulator(context=self.context,
                                                     parameter_overrides=overrides))
        return self.simulator

    def spin_until(self, done: Callable[[], bool], timeout: float = 60.0) -> bool:
        """Spin until ``done()`` is true; False after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        if self.lean and self.nodes:
            spin_hot(self.executor, self.nodes[0], self.hot_subscriptions,
                     period=SPIN_PERIOD, nodes=lambda: list(self.nodes),
                     should_stop=lambda: done() or time.monotonic() > deadline)
            return done()
        while not done():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def hot_subscriptions(self) -> list[Subscription]:
        """Return the per-step subscriptions of every node that has them (the lean loop's)."""
        return [sub for node in self.nodes if hasattr(node, 'hot_subscriptions')
                for sub in node.hot_subscriptions()]

    def fly(self, timeout: float = 120.0) -> Trajectory:
        """Spin until the simulator's flight is complete and return the flown trajectory."""
        simulator = self.simulator
        if simulator is None:
            raise RuntimeError('no simulator: start_simulator() first')
        if not self.spin_until(lambda: simulator.finished, timeout):
            raise TimeoutError(f'flight not complete after {timeout} s: step '
                               f'{simulator.step}/{simulator.units.steps}')
        return simulator.trajectory()


@contextmanager
def team_flight(scenario: str | Path, *, mode: str = 'lockstep', pose_source: str = 'team',
                members: Sequence[str] | None = None, start: bool = True,
                domain_id: int | None = None, lean: bool = False) -> Iterator[TeamFlight]:
    """
    Planner, controllers and simulator of ``scenario`` in one process (see the module doc).

    ``members``: which controllers to start (default all); ``start=False`` starts none of
    the nodes, for tests that start them one by one; ``lean``: spin with the executables'
    lean loop instead of the executor.
    """
    context = Context()
    rclpy.init(context=context, domain_id=apply_networking_rule(domain_id))
    executor = SingleThreadedExecutor(context=context)
    flight = TeamFlight(context, executor, Path(scenario), lean)
    try:
        if start:
            planner = flight.start_planner()
            names = planner.plan.scenario.names if members is None else members
            for name in names:
                flight.start_controller(name, lockstep=mode == 'lockstep',
                                        pose_source=pose_source)
            flight.start_simulator(mode)
        yield flight
    finally:
        for node in list(flight.nodes):
            flight.remove(node)
        executor.shutdown(timeout_sec=1.0)
        context.try_shutdown()
