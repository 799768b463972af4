"""
The team's motion under held commands: the backends of the simulator and of ``simulate``.

A backend is a :class:`TeamModel`: it holds the members' positions and, given each
member's command held over a step, advances them — the Crazyswarm2 sim-backend pattern.
The offline loop (:mod:`team_control.numerics.closed_loop`) and the simulator node step
the same integrator, so a lockstep flight equals ``simulate`` to rounding.

``kinematic`` is the paper's member model x_i' = u_i (Section 3): over a step of length h
with u_i held, x_i(t_k + h) = x_i(t_k) + h u_i exactly. With a ``dynamics`` block (Case 3)
it is x_i' = A x_i + B u_i + w0(t), integrated exactly with the planner's step map
x_{k+1} = φ(h) x_k + Γ(h) u_k + δ_k (numerics/world/dynamics.py). With unknown ``wind``
(numerics/world/wind.py) w_i(x_i, t) is added to x_i':

* gusts alone: they are held between lattice points, so the step is cut there and every
  piece is integrated exactly (the drift of a constant c = B u + g over a piece of length
  Δ is γ(Δ) c, plus w0's exact δ);
* a field w(x, t): the step (cut at the gusts' lattice points and w0's knots) is
  integrated by scipy's ``solve_ivp`` (DOP853, rtol 1e-11, atol 1e-13 · scale), with
  the gusts held on each piece.

Without dynamics and wind the step is X + h U, bit for bit as before.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

import numpy as np

from team_control.numerics.world.dynamics import is_trivial, LinearModel
from team_control.numerics.world.mujoco_team import MujocoTeam   # imports mujoco only when built
from team_control.numerics.world.wind import Wind
from team_control.scenario import Dynamics

IDENTITY_QUATERNION = np.array([0.0, 0.0, 0.0, 1.0])
"""[x, y, z, w]: the orientation of a point member (kinematic backend)."""
FIELD_RTOL = 1e-11
"""solve_ivp's relative tolerance with a wind field."""
FIELD_ATOL = 1e-13
"""solve_ivp's absolute tolerance with a wind field, times max(1, |x|)."""


def integrate_step(X: np.ndarray, U: np.ndarray, h: float) -> np.ndarray:
    """
    Return the positions after holding controls U for h plan time units: X + h U (exact).

    Parameters
    ----------
    X : numpy.ndarray
        Positions [plan units], any shape (the backends pass the flat stacked (m n,)).
    U : numpy.ndarray
        Held controls [plan units / plan time], the shape of ``X``.
    h : float
        The step length [plan time].

    Returns
    -------
    numpy.ndarray
        X + h U [plan units], the shape of ``X``.

    """
    return X + h * U


class TeamModel(Protocol):
    """A simulator backend: every member's pose [plan units; world], stepped by commands."""

    positions: np.ndarray
    """(m, n) positions at the current step [plan units; world frame]."""
    orientations: np.ndarray
    """(m, 4) unit quaternions [x, y, z, w] body → world (identity for point members)."""
    t: float
    """The current plan time [plan time]."""

    def step(self, commands: np.ndarray, dt: float) -> np.ndarray:
        """Hold ``commands`` (m, n) [plan units per unit plan time] for ``dt`` [plan time]."""


class KinematicTeam:
    """
    Point members x_i' = u_i, or x_i' = A x_i + B u_i + w0(t) (+ wind), integrated exactly.

    See the module docstring for how each case is integrated.
    """

    def __init__(self, starts: np.ndarray, *, dynamics: Dynamics | None = None,
                 wind: Wind | None = None, t0: float = 0.0) -> None:
        """Start at ``starts`` (m, n) [plan units] at plan time ``t0``."""
        self.positions = np.array(starts, dtype=float)
        m = self.positions.shape[0]
        self.orientations = np.tile(IDENTITY_QUATERNION, (m, 1))
        self.t = float(t0)
        self.model = (None if dynamics is None or is_trivial(dynamics)
                      else LinearModel(dynamics))
        self.wind = wind
        self._exact = self.model is None and wind is None

    def step(self, commands: np.ndarray, dt: float) -> np.ndarray:
        """Advance by one held step; return the new positions (m, n)."""
        shape = self.positions.shape
        if self._exact:
            self.positions = integrate_step(self.positions.ravel(), np.ravel(commands),
                                            float(dt)).reshape(shape)
        else:
            U = np.asarray(commands, dtype=float).reshape(shape)
            self.positions = self._advance(self.positions, U, self.t, self.t + float(dt))
        self.t += float(dt)
        return self.positions

    def _linear(self) -> LinearModel:
        if self.model is None:       # x' = u (+ wind): A = 0, B = I, w0 = 0
            n = self.positions.shape[1]
            self.model = LinearModel(Dynamics(A=np.zeros((n, n)), B=np.eye(n),
                                              w0_times=np.zeros(1), w0_values=np.zeros((1, n))))
        return self.model

    def _advance(self, X: np.ndarray, U: np.ndarray, a: float, b: float) -> np.ndarray:
        model = self._linear()
        wind = self.wind
        if wind is None:
            phi, gamma = model.step_map(b - a)
            out: np.ndarray = X @ phi.T + U @ gamma.T + model.drift(a, b)[None, :]
            return out
        cuts = np.concatenate([[a], wind.cuts(a, b), [b]])
        if wind.field is None:
            BU = U @ model.B.T
            for c, e in zip(cuts[:-1], cuts[1:]):
                phi, gam, _ = model.flow(float(e - c))
                g = wind.gust(0.5 * (c + e))
                X = X @ phi.T + (BU + g) @ gam.T + model.drift(float(c), float(e))[None, :]
            return X
        knots = model.breakpoints()
        cuts = np.union1d(cuts, knots[(knots > a) & (knots < b)])
        for c, e in zip(cuts[:-1], cuts[1:]):
            X = self._solve(model, wind, X, U, float(c), float(e))
        return X

    def _solve(self, model: LinearModel, wind: Wind, X: np.ndarray, U: np.ndarray, c: float,
               e: float) -> np.ndarray:
        """Integrate x' = A x + B u + w0 + g + w(x, t) over [c, e] (gusts g held)."""
        from scipy.integrate import solve_ivp   # only with a wind field: a simulator starts
        # ~0.5 s sooner without scipy.integrate

        shape = X.shape
        drive = U @ model.B.T + wind.gust(0.5 * (c + e))

        def rhs(t: float, y: np.ndarray) -> Any:
            x = y.reshape(shape)
            return (x @ model.A.T + drive + model.w0(t)[0][None, :]
                    + wind.field_at(x, t)).ravel()

        scale = max(1.0, float(np.abs(X).max()))
        sol = solve_ivp(rhs, (c, e), X.ravel(), method='DOP853', rtol=FIELD_RTOL,
                        atol=FIELD_ATOL * scale)
        if not sol.success:
            raise ArithmeticError(f'wind field integration failed on [{c:.6g}, {e:.6g}]: '
                                  f'{sol.message}')
        out: np.ndarray = sol.y[:, -1].reshape(shape)
        return out


BACKENDS: dict[str, Callable[..., TeamModel]] = {'kinematic': KinematicTeam,
                                                 'mujoco': MujocoTeam}
"""The backends by name (``flight.backend``)."""


def team_model(starts: np.ndarray, backend: str = 'kinematic', *,
               dynamics: Dynamics | None = None, wind: Wind | None = None, t0: float = 0.0,
               **backend_options: Any) -> TeamModel:
    """
    Return the simulator backend ``backend`` started at ``starts`` at plan time ``t0``.

    The backend holds each step's commands: x' = u (kinematic, exact), x' = A x + B u + w0
    (+ wind) with a ``dynamics`` block, or the team as MuJoCo quadrotors.

    Parameters
    ----------
    starts : ndarray, shape (m, n)
        The members' positions at ``t0`` [plan units].
    backend : str, optional
        ``kinematic`` or ``mujoco`` (the scenario's ``flight.backend``).
    dynamics : Dynamics, optional
        The scenario's dynamics block (None: x' = u).
    wind : Wind, optional
        The unknown wind (numerics/world/wind.py ``wind_of``; None: none).
    t0 : float, optional
        The start [plan time].
    **backend_options : Any
        Keyword options of the chosen backend beyond starts, dynamics, wind and t0, as
        :meth:`team_control.scenario.Flight.backend_options` gives them: none for
        ``kinematic``; ``flight`` (the scenario's :class:`~team_control.scenario.Flight`
        section) for ``mujoco``.

    Returns
    -------
    TeamModel
        ``positions`` (m, n) [plan units] and ``step(commands, dt)`` with commands (m, n)
        [plan units per unit plan time] held for ``dt`` [plan time].

    Raises
    ------
    ValueError
        ``backend`` is not one of :data:`BACKENDS`.

    """
    if backend not in BACKENDS:
        raise ValueError(f'unknown team model backend {backend!r}; known: '
                         f'{", ".join(BACKENDS)}')
    return BACKENDS[backend](starts, dynamics=dynamics, wind=wind, t0=t0, **backend_options)
