"""
Stand-in UAVs with a first-order velocity lag and a command latency (apart from the package).

:class:`uav_stand_in.UavStandIn` with a velocity loop: each member flies

    v' = (u − v)/tau,   x' = v,

u the last /<member>/cmd_vel, applied ``latency`` seconds after it arrived (each member
on its own: commands arrive when they arrive). Integrated exactly on the wall clock
(the closed form of the lag, written here, not the package's): up to every command's
switch time, up to a pose's stamp before it goes out, and at ``integrate_rate`` in
between. Poses are stamped with the node's ROS clock, which is the wall clock
(time.time()), so a pose is where the member was at its stamp.
"""

from __future__ import annotations

import math
import time

from geometry_msgs.msg import PoseStamped
import numpy as np
from uav_stand_in import UavStandIn


def lag_flow(x: np.ndarray, v: np.ndarray, u: np.ndarray, tau: float, s: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Return (x, v) after holding ``u`` for ``s`` seconds from (x, v): v' = (u − v)/tau."""
    if tau <= 0.0:
        return x + s * u, u.copy()
    decay = math.exp(-s / tau)
    return x + s * u + tau * (v - u) * (1.0 - decay), u + (v - u) * decay


class LaggingStandIn(UavStandIn):
    """The stand-ins of :mod:`uav_stand_in`, each member lagging and late (module docstring)."""

    def __init__(self, starts: dict[str, np.ndarray], tau: float, latency: float,
                 **kwargs) -> None:
        """Start members at rest at ``starts`` [m] with lag ``tau`` [s], latency [s]."""
        self.tau = float(tau)
        self.latency = float(latency)
        self.clock_s = time.time()
        self.held = {name: np.zeros(3) for name in starts}
        self.speed = {name: np.zeros(3) for name in starts}
        self.pending: dict[str, list[tuple[float, np.ndarray]]] = {name: [] for name in starts}
        super().__init__(starts, **kwargs)

    def on_cmd(self, name, msg) -> None:
        """Queue the new setpoint: it holds from its arrival + latency."""
        v = msg.twist.linear
        velocity = np.array([v.x, v.y, v.z])
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        arrived = time.time()
        with self.lock:
            self.pending[name].append((arrived + self.latency, velocity))
            self.members[name].commands.append((stamp, arrived, velocity))

    def advance(self) -> None:
        """Move every member to now (wall clock)."""
        self.advance_to(time.time())

    def advance_to(self, wall: float) -> None:
        """Move every member exactly to ``wall`` [s], through the switches before it."""
        wall = max(wall, self.clock_s)
        for name, member in self.members.items():
            at = self.clock_s
            x, v, u = member.position, self.speed[name], self.held[name]
            queue = self.pending[name]
            while queue and queue[0][0] <= wall:
                switch, command = queue.pop(0)
                if switch > at:
                    x, v = lag_flow(x, v, u, self.tau, switch - at)
                    at = switch
                u = command
            x, v = lag_flow(x, v, u, self.tau, wall - at)
            member.position, self.speed[name], self.held[name] = x, v, u
            member.path.append((wall, x.copy()))
        self.clock_s = wall

    def publish_poses(self) -> None:
        """Publish every member's pose where it is at the pose's stamp."""
        with self.lock:
            now = self.get_clock().now()
            self.advance_to(now.nanoseconds / 1e9)
            stamp = now.to_msg()
            self.pose_stamps.append(now.nanoseconds)
            members = [(m.name, m.position.copy(), m.silent) for m in self.members.values()]
        for name, x, silent in members:
            if silent:
                continue
            msg = PoseStamped()
            msg.header.stamp = stamp
            msg.header.frame_id = self.frame
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in x)
            msg.pose.orientation.w = 1.0
            self.pubs[name].publish(msg)
