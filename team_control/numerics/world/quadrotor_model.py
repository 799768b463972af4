"""
The MJCF of the team: one quadrotor rigid body per member, written from ``flight.quadrotor``.

The vehicle is X2-like (a 1 kg quadrotor; :class:`team_control.scenario.Quadrotor` holds
every number with its unit): a free-floating body (``freejoint``) with its mass and
principal inertia given explicitly (``<inertial>``, the visual geoms have no mass), four
rotors in X configuration at distance ``arm`` from the centre, at 45°, 135°, 225° and
315° from the body x axis, spinning alternately (+, −, +, −). Each rotor is a site
actuator: ``gear = (0, 0, 1, 0, 0, s_k·yaw_moment)`` turns the rotor's thrust f_k [N]
into a force along body z at the rotor and a drag torque s_k·yaw_moment·f_k about body
z; ``ctrlrange = [0, max_thrust]``; ``dyntype filter`` gives the thrust a first-order
lag of ``motor_time_constant`` (the rotor's spin-up). Nothing collides (``contype`` and
``conaffinity`` 0, contacts disabled): members pass through each other, as the kinematic
backend's points do, and keeping them apart is the safety filter's job.

The four rotor thrusts f and the collective thrust T and body torque τ [N, N·m; body]
are related by the allocation matrix of :func:`allocation`: (T, τx, τy, τz) = A f, with
τx = Σ y_k f_k, τy = −Σ x_k f_k, τz = Σ s_k·yaw_moment·f_k. The inner loop inverts it
(numerics/world/quadrotor_control.py).

This module only writes text (no MuJoCo import); numerics/world/mujoco_team.py compiles it.
"""

from __future__ import annotations

import math

import numpy as np

from team_control.scenario import Quadrotor

GRAVITY = 9.81
"""Gravitational acceleration [m/s²; world −z], as in the model's ``<option>``."""
SPIN = (1.0, -1.0, 1.0, -1.0)
"""Rotor k's drag-torque sign s_k about body z."""
ROTOR_ANGLES = tuple(math.radians(a) for a in (45.0, 135.0, 225.0, 315.0))
"""Rotor k's direction from the centre [rad; body, from x towards y]."""


def rotor_positions(vehicle: Quadrotor) -> np.ndarray:
    """
    Return the rotors' positions (4, 3) [m; body frame].

    Parameters
    ----------
    vehicle : Quadrotor
        The vehicle (``arm`` [m] is used).

    Returns
    -------
    numpy.ndarray
        Row k: rotor k at distance ``arm`` in direction ROTOR_ANGLES[k], z = 0, shape
        (4, 3) [m; body frame].

    """
    return np.array([[vehicle.arm * math.cos(a), vehicle.arm * math.sin(a), 0.0]
                     for a in ROTOR_ANGLES])


def allocation(vehicle: Quadrotor) -> np.ndarray:
    """
    Return A (4, 4): (T, τx, τy, τz) = A f for rotor thrusts f [N; body z].

    Parameters
    ----------
    vehicle : Quadrotor
        The vehicle (``arm`` [m] and ``yaw_moment`` [m], drag torque per thrust).

    Returns
    -------
    numpy.ndarray
        The allocation matrix, shape (4, 4): rows 1, y_k, −x_k [m] and
        s_k·yaw_moment [m], so A f is (T [N], τx, τy, τz [N·m]) in the body frame.

    """
    r = rotor_positions(vehicle)
    return np.array([[1.0] * 4, list(r[:, 1]), list(-r[:, 0]),
                     [s * vehicle.yaw_moment for s in SPIN]])


def _f(x: float) -> str:
    """Format a number exactly (repr), as MJCF text."""
    return repr(float(x))


def _vec(values: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return ' '.join(_f(v) for v in values)


def member_body(i: int, vehicle: Quadrotor, start: np.ndarray) -> str:
    """
    Return the ``<body>`` of member ``i`` at ``start`` (3,) [m; world], level.

    Parameters
    ----------
    i : int
        The member index (body ``member<i>``, sites ``member<i>_rotor<k>``).
    vehicle : Quadrotor
        Mass [kg], inertia [kg·m²] and ``arm`` [m] of the body.
    start : numpy.ndarray
        The body's position, shape (3,) [m; world].

    Returns
    -------
    str
        MJCF text of one free body with its visual geoms and four rotor sites, lines
        indented for ``<worldbody>``, no trailing newline.

    """
    arm = vehicle.arm
    rotors = rotor_positions(vehicle)
    parts = [f'    <body name="member{i}" pos="{_vec(start)}">',
             '      <freejoint/>',
             f'      <inertial pos="0 0 0" mass="{_f(vehicle.mass)}" '
             f'diaginertia="{_vec(vehicle.inertia)}"/>',
             f'      <geom class="visual" type="box" size="{_f(0.35 * arm)} {_f(0.35 * arm)} '
             f'{_f(0.1 * arm)}"/>']
    for k, r in enumerate(rotors):
        parts.append(f'      <geom class="visual" type="capsule" size="{_f(0.06 * arm)}" '
                     f'fromto="0 0 0 {_f(r[0])} {_f(r[1])} 0"/>')
        parts.append(f'      <geom class="visual" type="cylinder" size="{_f(0.5 * arm)} '
                     f'{_f(0.03 * arm)}" pos="{_vec(r + [0.0, 0.0, 0.05 * arm])}"/>')
        parts.append(f'      <site name="member{i}_rotor{k}" pos="{_vec(r)}" '
                     f'zaxis="0 0 1" size="{_f(0.05 * arm)}"/>')
    parts.append('    </body>')
    return '\n'.join(parts)


def team_mjcf(vehicle: Quadrotor, starts: np.ndarray, timestep: float) -> str:
    """
    Return the MJCF of the team: one quadrotor per row of ``starts`` (m, 3) [m; world].

    ``timestep`` [s] is the physics step (the backend makes it divide the control
    period); the integrator is MuJoCo's semi-implicit Euler, gravity −GRAVITY along z.
    Body i is ``member<i>`` (body id i + 1), its rotors are actuators 4i … 4i + 3.

    Parameters
    ----------
    vehicle : Quadrotor
        Every member's vehicle.
    starts : array_like
        The members' start positions, shape (m, 3) [m; world].
    timestep : float
        The physics step [s].

    Returns
    -------
    str
        The MJCF document (ends with a newline), for ``mujoco.MjModel.from_xml_string``.

    """
    starts = np.asarray(starts, dtype=float)
    lines = ['<mujoco model="team_quadrotors">',
             '  <compiler angle="radian"/>',
             f'  <option timestep="{_f(timestep)}" gravity="0 0 {_f(-GRAVITY)}" '
             'integrator="Euler" density="0" viscosity="0">',
             '    <flag contact="disable"/>',
             '  </option>',
             '  <default>',
             '    <default class="visual">',
             '      <geom contype="0" conaffinity="0" mass="0" rgba="0.3 0.3 0.35 1"/>',
             '    </default>',
             '  </default>',
             '  <worldbody>']
    lines += [member_body(i, vehicle, start) for i, start in enumerate(starts)]
    lines += ['  </worldbody>', '  <actuator>']
    for i in range(len(starts)):
        for k, spin in enumerate(SPIN):
            lines.append(
                f'    <general site="member{i}_rotor{k}" '
                f'gear="0 0 1 0 0 {_f(spin * vehicle.yaw_moment)}" '
                f'dyntype="filter" dynprm="{_f(vehicle.motor_time_constant)}" '
                f'gainprm="1" ctrllimited="true" ctrlrange="0 {_f(vehicle.max_thrust)}"/>')
    lines += ['  </actuator>', '</mujoco>', '']
    return '\n'.join(lines)
