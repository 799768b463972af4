"""Plan units ↔ flight units, and plan steps ↔ message stamps (interfaces.md §4).

Flight time τ = time_scale · (t − t0) seconds (the simulator's /clock starts at 0);
pose = length_scale · x metres in frame ``world`` (z = altitude for n = 2);
cmd_vel = u · length_scale / time_scale m/s. Step k is stamped τ_k = time_scale·(t_k − t0),
rounded to the nanosecond; a stamp maps back to the nearest step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped, TwistStamped

from team_control.ros.plan_codec import PlanInfo
from team_control.ros.topics import WORLD_FRAME


def time_msg(nanoseconds: int) -> Time:
    """builtin_interfaces/Time of an integer number of nanoseconds."""
    return Time(sec=int(nanoseconds // 1_000_000_000), nanosec=int(nanoseconds % 1_000_000_000))


def nanoseconds(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass(frozen=True)
class Units:
    """The conversions of one plan (from its PlanInfo or scenario)."""

    t0: float
    dt: float
    steps: int
    time_scale: float
    length_scale: float
    altitude: float
    n: int

    @classmethod
    def of(cls, info: PlanInfo, n: int) -> Units:
        """Conversions for a plan's info and space dimension."""
        return cls(t0=info.t0, dt=info.horizon.dt, steps=info.steps, time_scale=info.time_scale,
                   length_scale=info.length_scale, altitude=info.altitude, n=n)

    @property
    def period_ns(self) -> int:
        """The control period in integer nanoseconds of flight time."""
        return int(round(self.time_scale * self.dt * 1e9))

    def stamp_ns(self, step: int) -> int:
        """Flight-time stamp of step k (nanoseconds since the start of the flight)."""
        return int(round(self.time_scale * self.dt * step * 1e9))

    def step_of(self, stamp: Time) -> int:
        """The step whose stamp is nearest to ``stamp``."""
        return int(round(nanoseconds(stamp) / (self.time_scale * self.dt * 1e9)))

    def position(self, pose: Pose) -> np.ndarray:
        """Plan-unit position x (n,) of a pose in metres."""
        p = pose.position
        xyz = (p.x, p.y, p.z)[:self.n]
        return np.array(xyz, dtype=float) / self.length_scale

    def pose(self, x: np.ndarray, stamp_ns: int) -> PoseStamped:
        """PoseStamped in ``world`` (metres, identity orientation) of plan position x."""
        msg = PoseStamped()
        msg.header.frame_id = WORLD_FRAME
        msg.header.stamp = time_msg(stamp_ns)
        self.fill_pose(msg.pose, x)
        return msg

    def fill_pose(self, pose: Pose, x: np.ndarray) -> None:
        """Write plan position x into a Pose (metres; z = altitude when n = 2)."""
        m = self.length_scale * np.asarray(x, dtype=float)
        pose.position.x = float(m[0])
        pose.position.y = float(m[1])
        pose.position.z = float(m[2]) if self.n == 3 else float(self.altitude)
        pose.orientation.w = 1.0

    def command(self, u: np.ndarray, stamp: Time) -> TwistStamped:
        """TwistStamped (m/s, ``world``) of plan control u, stamped with its step's stamp."""
        msg = TwistStamped()
        msg.header.frame_id = WORLD_FRAME
        msg.header.stamp = stamp
        v = np.asarray(u, dtype=float) * (self.length_scale / self.time_scale)
        msg.twist.linear.x = float(v[0])
        msg.twist.linear.y = float(v[1])
        msg.twist.linear.z = float(v[2]) if self.n == 3 else 0.0
        return msg

    def control(self, msg: TwistStamped) -> np.ndarray:
        """Plan control u (n,) of a velocity command in m/s."""
        v = msg.twist.linear
        return np.array((v.x, v.y, v.z)[:self.n], dtype=float) * (self.time_scale
                                                                  / self.length_scale)


def pose_problem(msg: PoseStamped) -> str | None:
    """Why a pose message must not be used (``None`` when it is fine)."""
    if msg.header.frame_id != WORLD_FRAME:
        return 'wrong_frame'
    p = msg.pose.position
    if not all(math.isfinite(v) for v in (p.x, p.y, p.z)):
        return 'not_finite'
    return None
