"""
The quadrotors' inner loop: a velocity command [m/s; world] → the four rotor thrusts [N].

A cascade, run at every physics step for every member at once (numpy over the team):

1. **Velocity** (P with feed-forward):
   a = K_v (v_cmd − v) + (drag/mass) v_cmd + g e_z  [m/s²; world]. The feed-forward
   cancels the still-air drag at the commanded speed; an unknown wind is rejected
   only by the P term (numerics/world/mujoco_team.py). The horizontal part is limited so the
   tilt stays ≤ max_tilt: |a_xy| ≤ a_z tan(max_tilt), with a_z ≥ g/4.
2. **Thrust and attitude**: the desired body z axis is b3d = a / |a|, the collective
   thrust T = mass · a·b3 (b3 the current body z axis) in [0, 4 max_thrust], and the
   desired attitude R_d = [b1d, b2d, b3d] with zero yaw (b2d ∥ b3d × e_x).
3. **Attitude P**: e_R = ½ (R_dᵀR − RᵀR_d)^∨ (Lee et al. 2010) and the body-rate
   setpoint ω_d = −K_R e_R [rad/s; body].
4. **Body-rate P**: τ = J K_ω (ω_d − ω) + ω × Jω [N·m; body] (the gyroscopic term
   cancelled).
5. **Mixing with priorities** (A of :func:`~team_control.numerics.world.quadrotor_model.
   allocation`): f = T/4 + f_rp + s f_yaw, with f_rp = A⁻¹(0, τx, τy, 0) and
   f_yaw = A⁻¹(0, 0, 0, τz). Roll and pitch come first: if the spread of f_rp exceeds
   [0, max_thrust] it is scaled to fit, and the collective T/4 is shifted (the least
   change) until T/4 + f_rp fits; yaw takes what room is left (s ∈ [0, 1], the largest
   that keeps every f_k in [0, max_thrust]). Unsaturated, this is f = A⁻¹(T, τ) (to
   rounding). Clipping A⁻¹(T, τ) instead lets the weak yaw axis (yaw_moment 0.016 N·m
   per N) take the rotors from roll and pitch on a full-tilt reversal: the body then
   overshoots past 90° and falls (seen on swarm3d with the lead-point filter).

Gains (``flight.quadrotor``; defaults): K_v = velocity_gain = 4 /s, K_R =
attitude_gain = 12 /s, K_ω = rate_gain = 30 /s. Each loop is about 2.5–3× faster than
the one around it; with the rotors' lag of 20 ms the rate loop is damped (ζ ≈ 0.65).
test/numerics/world/test_mujoco_team.py holds the step response to the bounds of docs/mujoco.md,
"MuJoCo".
"""

from __future__ import annotations

import math

import numpy as np

from team_control.numerics.world.quadrotor_model import allocation, GRAVITY
from team_control.scenario import Quadrotor


class InnerLoop:
    """The cascade of the module docstring for a team of ``m`` identical quadrotors."""

    def __init__(self, vehicle: Quadrotor, m: int) -> None:
        """Precompute the mixer and gains of ``vehicle`` for ``m`` members."""
        self.vehicle = vehicle
        self.m = m
        self.mix = np.linalg.inv(allocation(vehicle)).T     # (T, τ) rows @ mix = f rows
        self.J = np.asarray(vehicle.inertia, dtype=float)
        self.kv = vehicle.velocity_gain
        self.kR = vehicle.attitude_gain
        self.kw = vehicle.rate_gain
        self.drag_ff = vehicle.drag / vehicle.mass
        self.tan_tilt = math.tan(vehicle.max_tilt)
        self.max_collective = 4.0 * vehicle.max_thrust
        self.hover = vehicle.mass * GRAVITY / 4.0
        self._ex = np.array([1.0, 0.0, 0.0])

    def acceleration(self, v: np.ndarray, v_cmd: np.ndarray) -> np.ndarray:
        """Compute the desired accelerations, (m, 3) [m/s²; world], tilt-limited (step 1)."""
        a: np.ndarray = self.kv * (v_cmd - v) + self.drag_ff * v_cmd
        a[:, 2] = np.maximum(a[:, 2] + GRAVITY, 0.25 * GRAVITY)
        horizontal = np.sqrt(a[:, 0] ** 2 + a[:, 1] ** 2)
        limit = a[:, 2] * self.tan_tilt
        scale = np.minimum(1.0, limit / np.maximum(horizontal, 1e-12))
        a[:, :2] *= scale[:, None]
        return a

    def thrusts(self, R: np.ndarray, v: np.ndarray, omega: np.ndarray,
                v_cmd: np.ndarray) -> np.ndarray:
        """
        Return the rotor thrust commands (m, 4) [N].

        ``R`` (m, 3, 3) body-to-world rotations, ``v`` (m, 3) velocities [m/s; world],
        ``omega`` (m, 3) body rates [rad/s; body], ``v_cmd`` (m, 3) [m/s; world].
        """
        a = self.acceleration(v, v_cmd)
        b3d = a / np.sqrt((a * a).sum(axis=1))[:, None]
        b3 = R[:, :, 2]
        collective = np.clip(self.vehicle.mass * (a * b3).sum(axis=1), 0.0, self.max_collective)
        b2d = np.cross(b3d, self._ex)
        b2d /= np.sqrt((b2d * b2d).sum(axis=1))[:, None]
        b1d = np.cross(b2d, b3d)
        Rd = np.stack((b1d, b2d, b3d), axis=2)
        E = np.einsum('mji,mjk->mik', Rd, R)          # R_dᵀ R
        e_R = 0.5 * np.stack((E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0],
                              E[:, 1, 0] - E[:, 0, 1]), axis=1)
        omega_d = -self.kR * e_R
        Jw = self.J * omega
        torque = self.J * (self.kw * (omega_d - omega)) + np.cross(omega, Jw)
        return self.mixed(collective, torque)

    def mixed(self, collective: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """
        Return the rotor thrusts (m, 4) [N] of collective thrusts (m,) [N] and torques (m, 3).

        Step 5 of the module docstring: roll and pitch first, then the collective, yaw last.
        """
        top = self.vehicle.max_thrust
        roll_pitch = torque[:, :2] @ self.mix[1:3]           # A⁻¹ (0, τx, τy, 0)
        yaw = torque[:, 2:3] * self.mix[3]                     # A⁻¹ (0, 0, 0, τz)
        low, high = roll_pitch.min(axis=1), roll_pitch.max(axis=1)
        spread = high - low
        shrink = np.where(spread > top, top / np.maximum(spread, 1e-300), 1.0)
        roll_pitch = roll_pitch * shrink[:, None]
        low, high = low * shrink, high * shrink
        base = np.clip(0.25 * collective, -low, top - high)   # each T/4 + f_rp in [0, top]
        f = base[:, None] + roll_pitch
        # the largest s ≤ 1 with 0 ≤ f + s·yaw ≤ top, rotor by rotor
        with np.errstate(divide='ignore', invalid='ignore'):
            room = np.where(yaw > 0.0, (top - f) / yaw, np.where(yaw < 0.0, -f / yaw, np.inf))
        s = np.clip(room.min(axis=1), 0.0, 1.0)
        thrusts: np.ndarray = np.clip(f + s[:, None] * yaw, 0.0, top)
        return thrusts
