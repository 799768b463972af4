"""
The ``mujoco`` backend (``flight.backend: mujoco``): every member a quadrotor in MuJoCo.

One MuJoCo model holds the whole team (numerics/world/quadrotor_model.py: m free bodies, four
rotor actuators each, nothing collides). :meth:`MujocoTeam.step` takes the members'
commands in plan units, converts them to velocity setpoints [m/s; world] by
length_scale / time_scale, and simulates one control period, τ = time_scale·dt
seconds, in n_sub = ceil(τ / timestep) equal physics steps of τ / n_sub ≤ timestep
(≥ 500 Hz). On every physics step the inner loop (numerics/world/quadrotor_control.py) turns
the setpoints into rotor thrusts from the current state (``mj_step1``, the controls,
``mj_step2``), vectorised over the team. The physics clock is the flight clock: after
step k it reads τ_k = k·τ (to rounding), the time the simulator stamps on /clock.

Frames and units. MuJoCo works in metres and seconds, world z up. Member i starts level,
at rest, at length_scale·x_i(t0) (n = 3) or (length_scale·x_i(t0), altitude) (n = 2),
its rotors at hover thrust. ``positions`` are plan units (n = 2: x, y only; the
altitude is held by the inner loop, v_z,cmd = altitude_gain·(altitude − z));
``orientations`` are the bodies' attitudes as quaternions [x, y, z, w] (MuJoCo's
[w, x, y, z] reordered), world frame, the convention of geometry_msgs/Pose;
``velocities`` (m, n) the bodies' linear velocities [m/s; world] (n = 2: v_x, v_y), as a
simulator publishes them (numerics/core/wire.py ``from_speed`` turns them into plan units).
With ``record`` set, every physics step appends the positions [plan units] and
velocities [m/s] after it to ``substeps`` (the true states between control steps, for
the metrics of numerics/quadrotor_loop.py; the arithmetic of the step is unchanged).

Wind (``wind``, the disturbance the controllers do not know): its velocity w (plan units
per unit plan time; world) is evaluated at the start of every physics step, at the
members' positions and that plan time, converted to air velocity
v_air = w·length_scale/time_scale [m/s], and acts as the drag force
F = −drag·(v − v_air) [N; world] on each body (still air: v_air = 0, the vehicle's own
linear drag). The kinematic backend adds w to ẋ directly;
here the inner loop measures the ground velocity and rejects a steady wind up to
drag·|v_air| / (mass·velocity_gain + drag) of velocity error (docs/mujoco.md, "MuJoCo").

Known dynamics (``dynamics`` with A ≠ 0, B ≠ I or w0 ≠ 0) are refused: the quadrotor's
motion is its own physics, not x' = A x + B u + w0 (ScenarioError on flight.backend).

Deterministic: MuJoCo runs single-threaded on one model and data, the inner loop is
plain numpy, so two runs with the same commands are bit-identical.
"""

from __future__ import annotations

from collections.abc import Callable
import math
from typing import TYPE_CHECKING

import numpy as np

from team_control.errors import ScenarioError
from team_control.numerics.world.dynamics import is_trivial
from team_control.numerics.world.quadrotor_control import InnerLoop
from team_control.numerics.world.quadrotor_model import team_mjcf
from team_control.scenario import Dynamics, Flight, Quadrotor

if TYPE_CHECKING:
    from team_control.numerics.world.wind import Wind


def physics_steps(period: float, timestep: float) -> int:
    """
    Return n_sub = ceil(period / timestep) (1e-9 relative slack for rounding).

    Parameters
    ----------
    period : float
        The control period τ = time_scale·dt [s].
    timestep : float
        The largest physics step [s], > 0.

    Returns
    -------
    int
        n_sub ≥ 1, so that τ / n_sub ≤ timestep (to the slack).

    """
    return max(1, math.ceil(period / timestep * (1.0 - 1e-9)))


class MujocoTeam:
    """
    The team as MuJoCo quadrotors (module docstring), a :class:`TeamModel`.

    ``starts`` (m, n) [plan units; world]; ``flight`` the scales, altitude and vehicle;
    ``t0`` the plan time of the start; ``wind`` a callable (positions (m, n), t) →
    (m, n) [plan units per unit plan time; world] or None; ``dynamics`` must be trivial.
    """

    def __init__(self, starts: np.ndarray, *, flight: Flight, t0: float = 0.0,
                 dynamics: Dynamics | None = None,
                 wind: Wind | Callable[[np.ndarray, float], np.ndarray] | None = None) -> None:
        """Build the model with every member level and hovering at its start."""
        import mujoco  # the heavy import only when the backend is used

        self._mj = mujoco
        starts = np.array(starts, dtype=float)
        self.m, self.n = starts.shape
        if not is_trivial(dynamics):
            raise ScenarioError('flight.backend', 'mujoco flies quadrotors under their own '
                                'physics: it cannot follow dynamics A, B, w0 (use backend '
                                'kinematic, or put the wind in wind:)')
        self.flight = flight
        self.vehicle: Quadrotor = flight.quadrotor
        self.scale = float(flight.length_scale)
        self.speed_scale = float(flight.length_scale / flight.time_scale)
        self.wind = wind
        self.t = float(t0)
        metres = np.empty((self.m, 3))
        metres[:, :self.n] = self.scale * starts
        if self.n == 2:
            metres[:, 2] = flight.altitude
        self.mjcf = team_mjcf(self.vehicle, metres, self.vehicle.timestep)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        hover = self.vehicle.mass * 9.81 / 4.0
        self.data.act[:] = hover
        self.data.ctrl[:] = hover
        mujoco.mj_forward(self.model, self.data)
        self.loop = InnerLoop(self.vehicle, self.m)
        # views into MuJoCo's state (no copies): 7 qpos and 6 qvel per free body
        self._qpos = self.data.qpos.reshape(self.m, 7)
        self._qvel = self.data.qvel.reshape(self.m, 6)
        self._xmat = self.data.xmat[1:].reshape(self.m, 3, 3)
        self._ctrl = self.data.ctrl.reshape(self.m, 4)
        self._force = self.data.xfrc_applied[1:, :3]
        self.air = np.zeros((self.m, 3))
        self.physics_steps_done = 0
        self.positions = starts.copy()
        self.orientations = np.zeros((self.m, 4))
        self.velocities = np.zeros((self.m, self.n))
        self.record = False
        self.substeps: list[tuple[np.ndarray, np.ndarray]] = []
        self._read()

    @property
    def physics_time(self) -> float:
        """Return the physics clock [s of flight time since the start]."""
        return float(self.data.time)

    def _read(self) -> None:
        """Update ``positions`` [plan units], ``velocities`` [m/s] and ``orientations``."""
        self.positions = self._qpos[:, :self.n] / self.scale
        self.velocities = self._qvel[:, :self.n].copy()
        q = self._qpos[:, 3:7]
        self.orientations = np.concatenate((q[:, 1:4], q[:, :1]), axis=1)

    def setpoints(self, commands: np.ndarray) -> np.ndarray:
        """Convert plan commands, (m, n), to velocity set-points, (m, 3) [m/s; world]."""
        v = np.zeros((self.m, 3))
        plan = np.asarray(commands, dtype=float).reshape(self.m, self.n)
        v[:, :self.n] = self.speed_scale * plan
        return v

    def step(self, commands: np.ndarray, dt: float) -> np.ndarray:
        """Fly ``commands`` (m, n) [plan units per unit plan time] for ``dt`` [plan time]."""
        mj, model, data = self._mj, self.model, self.data
        period = float(self.flight.time_scale * dt)
        n_sub = physics_steps(period, self.vehicle.timestep)
        model.opt.timestep = period / n_sub
        v_cmd = self.setpoints(commands)
        wind, air, sub_dt = self.wind, self.air, float(dt) / n_sub
        drag = self.vehicle.drag
        kz, altitude = self.vehicle.altitude_gain, self.flight.altitude
        planar = self.n == 2
        loop, qpos, qvel, xmat = self.loop, self._qpos, self._qvel, self._xmat
        for j in range(n_sub):
            mj.mj_step1(model, data)
            if wind is not None:
                w = wind(qpos[:, :self.n] / self.scale, self.t + j * sub_dt)
                air[:, :self.n] = self.speed_scale * np.asarray(w, dtype=float)
            v = qvel[:, :3]
            if planar:
                v_cmd[:, 2] = kz * (altitude - qpos[:, 2])
            self._ctrl[:] = loop.thrusts(xmat, v, qvel[:, 3:], v_cmd)
            self._force[:] = -drag * (v - air)
            mj.mj_step2(model, data)
            if self.record:
                self.substeps.append((qpos[:, :self.n] / self.scale, qvel[:, :self.n].copy()))
        self.physics_steps_done += n_sub
        self.t += float(dt)
        self._read()
        return self.positions
