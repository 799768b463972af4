"""
Executable ``uav_controllers``: the controllers of several members in one process.

    ros2 run team_control uav_controllers --ros-args -p members:="[uav1, uav2, uav3]"

This is ROS 2 composition for Python: one process, one executor, one
:class:`~team_control.ros.controller_node.UavController` node per member, each in its own
namespace /<member> with its own parameters, subscriptions, safety filter and publisher.
Nothing is shared between them but the process: each computes its own u_i from the
messages its own subscriptions take, exactly as the one-process-per-member deployment
(``uav_controller``) does. Every ``-p`` on the command line is given to every hosted
controller (``lockstep``, ``pose_source``, ``pose_qos``, …, as for ``uav_controller``);
``member`` is set per node from ``members``. The hosted nodes have no parameter or
type-description services of their own unless ``node_services`` is true: with them a
16-member process has ~220 more DDS endpoints, and each of them must be discovered by
every other process before the flight can start (``ros2 param`` on the host node
``/uav_controllers`` works either way).

All hosted nodes are served by one lean loop (:func:`team_control.ros.hot_loop.spin_hot`
over the poses, plans, starts and stops of all of them, and all their timers): on a two-core
machine sixteen controllers then cost one Python process instead of sixteen. In lockstep
each node's command is published by its own publisher right after the loop's turn that
computed it (``UavController.outbox``, :meth:`ControllerGroup.after_messages`): the
sixteen commands of a step then leave together, and the simulator takes them in one or
two wake-ups instead of sixteen (measured at m = 16 here: 3.2× → 3.5–3.8× real time). In
realtime each command goes out as soon as it is computed (its own latency counts), and the
nodes' tick timers are given one phase (:meth:`ControllerGroup.align_ticks`), so that one
wake-up of the loop serves all of them.

**Loading and unloading at run time.** ``members`` may be set while the process runs
(``ros2 param set /uav_controllers members "[uav1, uav3]"``): a member no longer listed has
its node destroyed (its UAV gets no command from then on; a simulator or a driver replaces
a command older than its timeout by zero velocity), a newly listed member gets a node that
takes the latched plan like any late controller. A real team runs ``uav_controller`` on
board each UAV instead (one process per member).
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from team_control.contract.names import is_member_name
from team_control.contract.node_parameters import CONTROLLER_GROUP
from team_control.ros.controller_node import UavController
from team_control.ros.node_main import NodeExit, run
from team_control.ros.parameters import declare
from team_control.ros.typed_node import TypedNode

GROUP_NODE = 'uav_controllers'
"""The host node's name (its parameters: ``members``)."""


class ControllerGroup(TypedNode):
    """Hosts one UavController node per member of ``members`` (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare ``members`` and create one controller node per member."""
        super().__init__(GROUP_NODE, **kwargs)
        params = declare(self, CONTROLLER_GROUP)
        self.node_services = bool(params['node_services'])
        members = list(params['members'] or [])
        problem = self.check_members(members)
        if problem is not None:
            raise NodeExit(2, problem)
        self.controllers: dict[str, UavController] = {}
        self.wanted = members
        self.unattached: list[UavController] = []
        self.phased: tuple[Timer, ...] = ()
        """The tick timers last given one phase (align_ticks)."""
        for name in members:
            self.load(name)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.get_logger().info(f'hosting the controllers of {", ".join(members)} in one '
                               'process')

    @staticmethod
    def check_members(members: list[str]) -> str | None:
        """Return what is wrong with a ``members`` value, or None."""
        if not members:
            return 'parameter members is empty: give -p members:="[uav1, uav2]"'
        bad = [name for name in members if not is_member_name(name)]
        if bad:
            return f'parameter members: {bad[0]!r} is not a member name ([a-z][a-z0-9_]*)'
        if len(set(members)) != len(members):
            return 'parameter members names a member twice'
        return None

    def load(self, name: str) -> None:
        """Create member ``name``'s controller node (added to the executor by the loop)."""
        overrides = [Parameter('member', value=name)]
        if not self.node_services:
            overrides.append(Parameter('start_type_description_service', value=False))
        node = UavController(namespace=f'/{name}', context=self.context,
                             start_parameter_services=self.node_services,
                             parameter_overrides=overrides)
        node.outbox = [] if node.lockstep else None     # see the module docstring
        self.controllers[name] = node
        self.unattached.append(node)

    def unload(self, name: str) -> None:
        """Destroy member ``name``'s controller node: it commands nothing from now on."""
        node = self.controllers.pop(name)
        if node in self.unattached:
            self.unattached.remove(node)
        elif self.executor is not None:
            self.executor.remove_node(node)
        node.destroy_node()
        self.get_logger().warning(f'unloaded the controller of {name}: its UAV gets no '
                                  'command from this process any more')

    def on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Accept a new ``members`` list (applied by the loop, between two callbacks)."""
        for parameter in parameters:
            if parameter.name != 'members':
                continue
            members = list(parameter.value or [])
            problem = self.check_members(members)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
            self.wanted = members
        return SetParametersResult(successful=True)

    def apply(self) -> None:
        """Load and unload nodes to match ``members``; attach new nodes to the executor."""
        for name in [name for name in self.controllers if name not in self.wanted]:
            self.unload(name)
        for name in self.wanted:
            if name not in self.controllers:
                self.load(name)
                self.get_logger().info(f'loaded the controller of {name}')
        if self.unattached and self.executor is not None:
            for node in self.unattached:
                self.executor.add_node(node)
            self.unattached = []
        self.align_ticks()

    def align_ticks(self) -> None:
        """
        Give the hosted controllers' tick timers one phase (realtime; see below).

        Each realtime controller has its own tick timer, TICKS_PER_PERIOD per control
        period, created when its plan comes in: at ten members and 50 Hz, 2 000 wake-ups of
        the loop a second at ten phases. Reset together (rcl: next call = now + period),
        they come due together and one wake-up serves all of them: the process used 0.46
        of a core before, 0.22 after (realtime m = 10 at 50 Hz here, 4 interleaved pairs).
        Each timer stays its node's; only its phase changes, when the set of timers does.
        """
        timers = [node.tick_timer for node in self.controllers.values()
                  if node.tick_timer is not None]
        phased = tuple(timers)
        if phased != self.phased:
            for timer in timers:
                timer.reset()
            self.phased = phased

    def after_messages(self) -> None:
        """Publish the commands the hosted nodes computed in this turn (lockstep)."""
        for node in self.controllers.values():
            node.flush()

    def hosted_nodes(self) -> list[Node]:
        """Return the hosted controller nodes (their timers run in the host's loop)."""
        return list(self.controllers.values())

    def hot_subscriptions(self) -> list[Subscription]:
        """Return every hosted controller's per-step subscriptions (after load/unload)."""
        self.apply()
        return [sub for node in self.controllers.values() for sub in node.hot_subscriptions()]

    def destroy_node(self) -> None:
        """Destroy the hosted nodes, then this one."""
        for node in self.controllers.values():
            node.destroy_node()
        self.controllers.clear()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the controllers of ``members`` in one process until shut down."""
    run(ControllerGroup, GROUP_NODE, args)


if __name__ == '__main__':
    main()
