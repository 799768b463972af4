"""
Plan units ↔ flight units, and plan steps ↔ message stamps (docs/interface.md §4).

Pure Python (no ROS message packages), so the bag reader shares it with the nodes.
Flight time τ = time_scale · (t − t0) seconds from the flight's start S (ROS time, on
/team/flight_start); pose = length_scale · x metres in frame ``world`` (z = altitude for
n = 2); cmd_vel = u · length_scale / time_scale m/s. Step k is stamped S + τ_k,
τ_k = time_scale·(t_k − t0) rounded to the nanosecond. The methods here take times
relative to S (``stamp − S``): lockstep maps a stamp back to the nearest step
(:meth:`Units.step_of_ns`), realtime to the step it falls in (:meth:`Units.step_in_ns`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from team_control.contract import cdr
from team_control.contract.names import WORLD_FRAME
from team_control.contract.plan_info import PlanInfo
from team_control.numerics.core.wire import from_metres, from_speed, to_metres, to_speed
from team_control.scenario import Scenario


STAMP_SLACK_NS = 1000
"""Nanoseconds by which a stamp may precede its step's τ_k and still belong to step k."""


def nanoseconds(stamp: Any) -> int:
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

    @classmethod
    def of_scenario(cls, scenario: Scenario) -> Units:
        """Conversions for a scenario's horizon and flight scales."""
        hz, flight = scenario.horizon, scenario.flight
        return cls(t0=hz.t0, dt=hz.dt, steps=hz.steps, time_scale=flight.time_scale,
                   length_scale=flight.length_scale, altitude=flight.altitude,
                   n=scenario.dimension)

    @property
    def period_ns(self) -> int:
        """Return the control period in integer nanoseconds of flight time."""
        return int(round(self.time_scale * self.dt * 1e9))

    def stamp_ns(self, step: int) -> int:
        """Flight-time stamp of step k (nanoseconds since the start of the flight)."""
        return int(round(self.time_scale * self.dt * step * 1e9))

    def step_of(self, stamp: Any) -> int:
        """Return the step whose stamp is nearest to ``stamp`` (a builtin_interfaces/Time)."""
        return self.step_of_ns(nanoseconds(stamp))

    def step_of_ns(self, stamp_ns: int) -> int:
        """Return the step whose stamp is nearest to ``stamp_ns`` nanoseconds."""
        return int(round(stamp_ns / (self.time_scale * self.dt * 1e9)))

    def step_in_ns(self, elapsed_ns: int) -> int:
        """
        Return the step whose interval [τ_k, τ_k+1) holds ``elapsed_ns`` (ns since the start).

        A stamp within STAMP_SLACK_NS before τ_k counts as τ_k (the stamps are rounded).
        """
        return math.floor((elapsed_ns + STAMP_SLACK_NS) / (self.time_scale * self.dt * 1e9))

    def position(self, pose: Any) -> np.ndarray:
        """Plan-unit position x (n,) of a pose in metres (rclpy or rosbags message)."""
        p = pose.position
        xyz = (p.x, p.y, p.z)[:self.n]
        return from_metres(np.array(xyz, dtype=float), self.length_scale)

    def metres(self, x: np.ndarray) -> np.ndarray:
        """
        Convert plan positions x, shape (..., n), to metres, shape (..., 3).

        For n = 2 the z coordinate is the flight altitude.
        """
        m = to_metres(x, self.length_scale)
        if self.n == 3:
            return m
        out = np.empty(m.shape[:-1] + (3,))
        out[..., :2] = m
        out[..., 2] = self.altitude
        return out

    def positions(self, metres: np.ndarray) -> np.ndarray:
        """Convert points in metres, shape (..., 3), to plan positions, shape (..., n)."""
        return from_metres(np.asarray(metres)[..., :self.n], self.length_scale)

    def pose(self, x: np.ndarray, stamp_ns: int) -> cdr.PoseStamped:
        """Return the PoseStamped in ``world`` (metres, identity orientation) of x."""
        return cdr.pose_stamped(stamp_ns, WORLD_FRAME, self.metres(x))

    def velocity(self, u: np.ndarray) -> np.ndarray:
        """Return the velocity [m/s; world], shape (3,), of plan control u, shape (n,)."""
        v = np.zeros(3)
        v[:self.n] = to_speed(u, self.length_scale, self.time_scale)
        return v

    def command(self, u: np.ndarray, stamp: cdr.Time,
                frame: str = WORLD_FRAME) -> cdr.TwistStamped:
        """Return the TwistStamped (m/s, in ``frame``) of plan control u at its step's stamp."""
        return cdr.twist_stamped(stamp, frame, self.velocity(u))

    def control_of(self, linear: np.ndarray) -> np.ndarray:
        """Plan control u (n,) of a linear velocity (3,) [m/s; world]."""
        return from_speed(np.asarray(linear[:self.n], dtype=float), self.length_scale,
                          self.time_scale)

    def control(self, msg: Any) -> np.ndarray:
        """Plan control u (n,) of a velocity command in m/s (rclpy or rosbags message)."""
        v = msg.twist.linear
        return self.control_of(np.array((v.x, v.y, v.z), dtype=float))


def pose_problem(msg: Any, frame: str = WORLD_FRAME) -> str | None:
    """Why a pose message must not be used (``None`` when it is fine); ``frame``: the expected."""
    if msg.header.frame_id != frame:
        return 'wrong_frame'
    p = msg.pose.position
    if not all(math.isfinite(v) for v in (p.x, p.y, p.z)):
        return 'not_finite'
    return None
