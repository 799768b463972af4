"""
A stand-in for a team of real UAVs and their drivers, written apart from the package.

It imports nothing of team_control: it publishes what a UAV driver publishes (MAVROS's
``local_position/pose``, a mocap bridge) and flies what a velocity setpoint asks:

* every member's PoseStamped on /<member>/pose, best effort (sensor-data QoS, depth
  10), frame ``frame``, stamped with this node's ROS clock (wall time) at ``pose_rate``;
* every member's TwistStamped on /<member>/cmd_vel, taken best effort, held from its
  arrival (plus ``latency`` seconds) until the next one takes effect (a driver's
  zero-order hold), but at most ``timeout`` seconds from the instant it took effect
  (arrival + ``latency``, on this node's monotonic clock, not the command's stamp: a
  driver's setpoint timeout, PX4's offboard loss timeout, counts from the setpoint it
  received); then the command is zero velocity, the braking of docs/safety.md §6, until
  the next one takes effect (``timeout`` None: held forever, as before drivers had one);
* the vehicle follows the held command u through a first-order velocity loop of time
  constant ``lag`` [s], v' = (u − v)/lag, x' = v (``lag`` 0: x' = u), integrated exactly
  (the closed form v(s) = u + (v0 − u) e^{−s/lag},
  x(s) = x0 + u s + lag (v0 − u)(1 − e^{−s/lag})): up to each instant a command takes
  effect, up to the stamp before a pose goes out, and at ``integrate_rate`` on the wall
  clock in between (the path's samples). A late callback (a
  loaded machine) delays when a command takes effect, never moves it back in time, and a
  pose is where the member was at its stamp;
* every member's true velocity on /<member>/velocity (TwistStamped, the pose's stamp and
  frame), as a driver's twist.

Positions are metres; the test maps them to plan units. ``silence(member)`` stops that
member's poses (lost tracking) while it keeps flying its commands. ``brakes(member)``
lists the instants its timeout replaced a command by zero velocity; ``standstills(member)``
where it was at each brake and when, and where when the next command ended it (sampled
at those instants, not at ``integrate_rate``, so a starved test process still sees them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import threading
import time

from geometry_msgs.msg import PoseStamped, TwistStamped
import numpy as np
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

POSE_RATE = 50.0
"""Rounds of poses a second, by default [Hz]."""


@dataclass
class Member:
    """One stand-in UAV: its state [m], the command it holds [m/s], what it saw."""

    name: str
    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """The vehicle's true velocity [m/s]."""
    command: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """The command it holds [m/s]."""
    pending: list[tuple[float, np.ndarray]] = field(default_factory=list)
    """(monotonic time it takes effect [s], velocity [m/s]) of commands not yet applied."""
    expires: float = float('inf')
    """Monotonic time [s] at which the held command times out (braking: zero velocity)."""
    braked: list[float] = field(default_factory=list)
    """Wall times [s] at which the timeout replaced a command by zero velocity."""
    standstills: list[tuple[float, np.ndarray, float, np.ndarray]] = field(
        default_factory=list)
    """(wall time braked [s], position then [m], wall time the next command took effect [s],
    position then [m]) of every brake that a command ended."""
    path: list[tuple[float, np.ndarray]] = field(default_factory=list)
    """(wall time [s], position [m]) after every integration step."""
    commands: list[tuple[int, float, np.ndarray]] = field(default_factory=list)
    """(stamp [ns], wall time received [s], velocity [m/s]) of every cmd_vel."""
    silent: bool = False
    braking: tuple[float, np.ndarray] | None = None
    """(wall time [s], position [m]) of the brake in force, until a command ends it."""


class UavStandIn(Node):
    """The stand-in team (see the module docstring)."""

    def __init__(self, starts: dict[str, np.ndarray], frame: str = 'world',
                 pose_rate: float = POSE_RATE, integrate_rate: float = 200.0, lag: float = 0.0,
                 latency: float = 0.0, timeout: float | None = None, **kwargs) -> None:
        """Start members at ``starts`` (name → position [m], 3-vector), at rest."""
        super().__init__('uav_stand_in', **kwargs)
        self.frame = frame
        self.lag, self.latency = float(lag), float(latency)
        self.timeout = float('inf') if timeout is None else float(timeout)
        self.lock = threading.Lock()
        self.members = {name: Member(name, np.array(x, dtype=float)) for name, x in starts.items()}
        self.pubs = {name: self.create_publisher(PoseStamped, f'/{name}/pose',
                                                 qos_profile_sensor_data)
                     for name in starts}
        self.velocity_pubs = {name: self.create_publisher(TwistStamped, f'/{name}/velocity',
                                                          qos_profile_sensor_data)
                              for name in starts}
        self.subs = [self.create_subscription(TwistStamped, f'/{name}/cmd_vel',
                                              lambda msg, name=name: self.on_cmd(name, msg),
                                              qos_profile_sensor_data)
                     for name in starts]
        self.pose_stamps: list[int] = []
        """The stamp [ns; ROS time] of every round of poses published."""
        self.dt = 1.0 / integrate_rate
        self.last = time.monotonic()
        self.create_timer(self.dt, self.integrate)
        self.create_timer(1.0 / pose_rate, self.publish_poses)

    def on_cmd(self, name: str, msg: TwistStamped) -> None:
        """Hold the new setpoint from now on (the old one up to now)."""
        v = msg.twist.linear
        velocity = np.array([v.x, v.y, v.z])
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        arrived, wall = time.monotonic(), time.time()
        with self.lock:
            self.advance()
            member = self.members[name]
            member.pending.append((arrived + self.latency, velocity))
            member.commands.append((stamp, wall, velocity))

    def integrate(self) -> None:
        """Move every member to now (a sample of the paths)."""
        with self.lock:
            self.advance()

    def advance(self) -> None:
        """
        Move each member to now, switching commands at the instants they take effect.

        A held command ends at its timeout (``expires``): zero velocity from that instant
        exactly, until the next command takes effect.
        """
        now = time.monotonic()
        wall = time.time()
        for member in self.members.values():
            t = self.last
            braked_at = member.braking
            while True:
                effect = member.pending[0][0] if member.pending else float('inf')
                if min(effect, member.expires) > now:
                    break
                if member.expires < effect:         # the timeout comes first: brake
                    self.flow(member, member.expires - t)
                    t, member.command = max(member.expires, t), np.zeros(3)
                    member.braked.append(wall - (now - t))
                    member.expires = float('inf')
                    braked_at = (member.braked[-1], member.position.copy())
                    continue
                effect, command = member.pending.pop(0)
                effect = max(effect, t)
                self.flow(member, effect - t)
                if braked_at is not None:
                    member.standstills.append((*braked_at, wall - (now - effect),
                                               member.position.copy()))
                    braked_at = None
                t, member.command = effect, command
                member.expires = effect + self.timeout
            self.flow(member, now - t)
            member.braking = braked_at
            member.path.append((wall, member.position.copy()))
        self.last = now

    def flow(self, member: Member, s: float) -> None:
        """Move ``member`` by ``s`` seconds holding its command (the closed form above)."""
        if s <= 0.0:
            return
        u = member.command
        if self.lag == 0.0:
            member.position = member.position + s * u
            member.velocity = u.copy()
            return
        decay = np.exp(-s / self.lag)
        member.position = (member.position + u * s
                           + self.lag * (member.velocity - u) * (1.0 - decay))
        member.velocity = u + (member.velocity - u) * decay

    def publish_poses(self) -> None:
        """Publish every member's pose (but a silenced one's), stamped with the ROS clock."""
        with self.lock:
            self.advance()
            now = self.get_clock().now()
            stamp = now.to_msg()
            self.pose_stamps.append(now.nanoseconds)
            members = [(m.name, m.position.copy(), m.velocity.copy(), m.silent)
                       for m in self.members.values()]
        for name, x, v, silent in members:
            if silent:
                continue
            msg = PoseStamped()
            msg.header.stamp = stamp
            msg.header.frame_id = self.frame
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(a) for a in x)
            msg.pose.orientation.w = 1.0
            self.pubs[name].publish(msg)
            twist = TwistStamped()
            twist.header = msg.header
            linear = twist.twist.linear
            linear.x, linear.y, linear.z = (float(a) for a in v)
            self.velocity_pubs[name].publish(twist)

    def silence(self, name: str) -> None:
        """Stop publishing ``name``'s poses (it still flies its commands)."""
        with self.lock:
            self.members[name].silent = True

    def paths(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (wall times (k,), positions (k, m, 3)) of the integration steps so far."""
        with self.lock:
            names = list(self.members)
            count = min(len(self.members[n].path) for n in names)
            t = np.array([self.members[names[0]].path[j][0] for j in range(count)])
            x = np.array([[self.members[n].path[j][1] for n in names] for j in range(count)])
        return t, x

    def published(self) -> list[int]:
        """Return the stamps [ns] of the rounds of poses published so far."""
        with self.lock:
            return list(self.pose_stamps)

    def brakes(self, name: str) -> list[float]:
        """Return the wall times [s] at which ``name``'s timeout braked it (zero velocity)."""
        with self.lock:
            return list(self.members[name].braked)

    def standstills(self, name: str) -> list[tuple[float, np.ndarray, float, np.ndarray]]:
        """
        Return ``name``'s brakes that a command ended.

        Each is (braked [s; wall], position [m], released [s; wall], position [m]).
        """
        with self.lock:
            return list(self.members[name].standstills)

    def commands(self, name: str) -> list[tuple[int, float, np.ndarray]]:
        """Return a copy of the commands ``name`` received."""
        with self.lock:
            return list(self.members[name].commands)
