"""
A vehicle's ``vehicle`` block from its recorded poses and commands (``team-control identify``).

SI units throughout (the block's): times [s] on one clock (the flight's; any origin),
positions [m; world], velocities [m/s; world]. The model is the one the filter assumes
(docs/safety.md §6 (V1), numerics/safety/vehicle_bound.py) with the latency in the command,

    v' = (u(t − ℓ) − v)/τ,   x' = v,

u piecewise constant: command c (velocity u_c, time t_c: its arrival, or its stamp where
the vehicle applies it at the stamp) holds from e_c = t_c + ℓ until e_{c+1}, and u = 0
before e_1 (the vehicle waits at rest). Over a held command the flow is the closed form
of numerics/vehicle_loop.py (:func:`~team_control.numerics.vehicle_loop.flow`).

**Fit** (:func:`fit_vehicle`). The poses y_k, measured at t_k within the commanded span
[t_m, t_C] (from the first command other than zero to the last: before it the vehicle
waits), are split into W windows of about ``window`` seconds (equal lengths, at
most one per MIN_POSES poses). On
window w, starting at s_w, the model position is

    x(t) = x_w + τ (1 − e^{−(t − s_w)/τ}) v_w + F_w(t; τ, ℓ),

F_w the response to the commands from rest at s_w (``flow`` from one command change to
the next): linear in the window's initial state (x_w, v_w) ∈ R^{2n}. For a given (τ, ℓ)
that state is the linear least-squares fit to the window's poses (variable projection),
so the residuals e_k = y_k − x̂(t_k) are functions of (τ, ℓ) alone. scipy.optimize.brute
finds the best point of a coarse grid (log τ, ℓ) and scipy.optimize.least_squares
minimises Σ_k |e_k|² from it within τ ∈ [TAU_MIN, TAU_MAX], ℓ ∈ [0, LATENCY_MAX]. A fresh
initial state per window keeps a model error (a quadrotor's attitude loop, a wind)
from accumulating into a drift over the whole flight; within a window it is fitted, not
hidden. Standard errors are those of the Gauss–Newton covariance s² (JᵀJ)⁻¹ at the
optimum, s² = Σ|e|² / (scalar residuals − parameters, the windows' states included).

**Tracking error** (:func:`tracking_bound`). The filter steers each member's lead point
p = x + τv, which obeys p' = u(t − ℓ) exactly for the model, and keeps it Γ apart;
what it must allow for is the largest |x − p| of the TRUE position x from the point p
that obeys the model. With x̂, v̂ the fitted model's state (p = x̂ + τ̂ v̂),

    |x − p| ≤ |x − x̂| + τ̂ |v̂| ≤ ε + τ̂ r,

since v̂ is a convex combination of its start and the commands, all within the speed
limit r [m/s] (the filter's; the largest command seen if the flight had none). ε bounds
the model's own position residual |x − x̂| on the whole commanded span, not only at the
poses: with L = max_k |e_{k+1} − e_k| / (t_{k+1} − t_k), the largest rate of the residual
seen, a residual with that rate cannot exceed (|e_k| + |e_{k+1}| + L (t_{k+1} − t_k))/2
between two poses, so

    ε = max_k (|e_k| + |e_{k+1}| + L (t_{k+1} − t_k)) / 2,
    max_tracking_error = τ̂ r + ε.

For a first-order vehicle ε is the pose noise and the bound is the filter's own τ r; a
vehicle that is not first order (a quadrotor) gets its measured model error on top. No
further safety factor: ε holds what this flight showed (its speeds, its wind); a flight
faster or windier than the recorded one is not covered by it, and the bound says so in
its derivation, not by a guessed factor. (The largest |y_k − p(t_k)| seen is reported
beside it: it is below the bound, which covers speeds up to r.)

**Pose latency** (:func:`pose_ages`): a pose measured at its header stamp and received at
the bag's receive time has aged by the difference; the block's ``pose_latency`` is the
largest one (an upper bound, as (V4) asks), when the two are on one clock (realtime,
external flights), and not measurable in a lockstep bag (no age: the controllers wait).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import brute, least_squares

from team_control.errors import IdentifyError
from team_control.numerics.vehicle_loop import flow

TAU_MIN = 1e-3
"""Smallest velocity time constant fitted [s] (below it the vehicle is kinematic)."""

TAU_MAX = 5.0
"""Largest velocity time constant fitted [s]."""

LATENCY_MAX = 0.5
"""Largest command latency fitted [s]."""

MIN_POSES = 20
"""Fewest poses in the commanded span a member needs."""

MIN_SPAN = 1.0
"""Shortest commanded span a member needs [s]."""

WINDOW = 2.0
"""Default window of a fresh initial state [s]."""

GRID = (slice(math.log(0.01), math.log(2.0), 12j), slice(0.0, 0.2, 11j))
"""
The coarse grid of (log τ [log s], ℓ [s]) the local fit starts from its best point of.

scipy.optimize.brute's slices (a complex step is a number of points, ends included):
τ from 10 ms to 2 s, ℓ from 0 to 200 ms every 20 ms.
"""


@dataclass(frozen=True)
class Recording:
    """
    One member's recorded flight (module docstring: SI, one clock).

    ``pose_times`` (P,) [s] when each position was measured (increasing);
    ``positions`` (P, n) [m; world]; ``command_times`` (C,) [s] from when each command
    is taken to hold, before the latency (increasing); ``commands`` (C, n) [m/s; world].
    """

    pose_times: np.ndarray
    positions: np.ndarray
    command_times: np.ndarray
    commands: np.ndarray


@dataclass(frozen=True)
class VehicleFit:
    """
    The fitted first-order model of one member (module docstring).

    ``tau`` τ̂ [s] and ``latency`` ℓ̂ [s] with their standard errors ``tau_error``,
    ``latency_error`` [s] (nan where not determined; 0 for a latency held fixed);
    ``residual_rms`` √(mean_k |e_k|²) [m] and ``residual_max`` max_k |e_k| [m] of the
    position residual e_k = y_k − x̂(t_k); ``residual_bound`` ε [m]: the residual's bound
    on the whole span (module docstring); ``lead_error`` max_k |y_k − p(t_k)| [m], the
    distance seen from the model's lead point p = x̂ + τ̂ v̂; ``max_speed`` [m/s] the
    largest |v̂| of the model; ``samples`` the poses used; ``windows`` W; ``span`` [s]
    the commanded span fitted.
    """

    tau: float
    latency: float
    tau_error: float
    latency_error: float
    residual_rms: float
    residual_max: float
    residual_bound: float
    lead_error: float
    max_speed: float
    samples: int
    windows: int
    span: float


@dataclass(frozen=True)
class _Windows:
    """The poses of the commanded span, cut into windows: (start [s], pose slice) each."""

    times: np.ndarray
    positions: np.ndarray
    starts: tuple[float, ...]
    slices: tuple[slice, ...]


def _windows(record: Recording, window: float) -> _Windows:
    """Return the poses in [t_m, t_C] cut into about ``window``-second windows (IdentifyError)."""
    if len(record.command_times) == 0:
        raise IdentifyError('no commands recorded')
    moving = np.flatnonzero(np.any(record.commands != 0.0, axis=1))
    if len(moving) == 0:
        raise IdentifyError('never commanded a velocity other than zero: nothing to identify')
    first, last = float(record.command_times[moving[0]]), float(record.command_times[-1])
    inside = (record.pose_times >= first) & (record.pose_times <= last)
    times, positions = record.pose_times[inside], record.positions[inside]
    span = float(times[-1] - times[0]) if len(times) else 0.0
    if len(times) < MIN_POSES or span < MIN_SPAN:
        raise IdentifyError(f'too short: {len(times)} poses over {span:.3g} s of commands '
                            f'(needs at least {MIN_POSES} poses over {MIN_SPAN:g} s)')
    first = float(times[0])
    count = max(1, int(round(span / window)))
    # every window needs a few poses per free coordinate of its state
    count = min(count, max(1, len(times) // MIN_POSES))
    edges = first + span * np.arange(count + 1) / count
    cuts = np.searchsorted(times, edges[1:-1], side='left')
    bounds = [0, *cuts.tolist(), len(times)]
    slices = tuple(slice(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a)
    starts = tuple(float(times[s.start]) for s in slices)
    return _Windows(times, positions, starts, slices)


def model_states(record: Recording, tau: float, latency: float, windows: float = WINDOW
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return (t, x̂, v̂): the fitted model's state at the poses of the commanded span.

    t (P,) [s] the pose times used, x̂ (P, n) [m] and v̂ (P, n) [m/s] the model of the
    module docstring with this τ [s] and ℓ [s], each window's initial state fitted to
    its poses by linear least squares. IdentifyError if the record cannot be fitted.

    Parameters
    ----------
    record : Recording
        One member's poses (P₀,) / (P₀, n) and commands (C,) / (C, n) [s, m, m/s; world].
    tau : float
        τ [s].
    latency : float
        ℓ [s].
    windows : float, optional
        The length of a fresh initial state [s].

    Returns
    -------
    t : ndarray, shape (P,)
        The pose times in the commanded span [s].
    x : ndarray, shape (P, n)
        x̂ [m; world].
    v : ndarray, shape (P, n)
        v̂ [m/s; world].

    Raises
    ------
    IdentifyError
        No commands, none other than zero, or too few poses or too short a commanded span.

    """
    cut = _windows(record, windows)
    x, v = _project(record, cut, tau, latency)
    return cut.times, x, v


def _project(record: Recording, cut: _Windows, tau: float, latency: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Return x̂, v̂ (P, n) at the windows' poses: forced response + the best initial state."""
    n = record.positions.shape[1]
    effect = record.command_times + latency
    commands = record.commands
    x_hat = np.empty_like(cut.positions)
    v_hat = np.empty_like(cut.positions)
    zero = np.zeros(n)
    for start, part in zip(cut.starts, cut.slices):
        t = cut.times[part]
        lo = int(np.searchsorted(effect, start, side='right'))
        hi = int(np.searchsorted(effect, t[-1], side='right'))
        breaks = np.concatenate(([start], effect[lo:hi]))
        held = np.concatenate((commands[lo - 1:lo] if lo > 0 else zero[None, :],
                               commands[lo:hi]))
        states_x = np.empty((len(breaks), n))
        states_v = np.empty((len(breaks), n))
        x, v = zero, zero
        for j in range(len(breaks)):
            states_x[j], states_v[j] = x, v
            if j + 1 < len(breaks):
                x, v = flow(x, v, held[j], tau, float(breaks[j + 1] - breaks[j]))
        k = np.searchsorted(breaks, t, side='right') - 1
        forced_x, forced_v = flow(states_x[k], states_v[k], held[k], tau, t - breaks[k])
        # the free response of a unit initial velocity: x = τ(1 − e^{−s/τ}), v = e^{−s/τ}
        free_x, free_v = flow(np.zeros(1), np.ones(1), np.zeros(1), tau, t - start)
        basis = np.column_stack((np.ones(len(t)), free_x[:, 0]))
        state, *_ = np.linalg.lstsq(basis, cut.positions[part] - forced_x, rcond=None)
        x_hat[part] = forced_x + basis @ state
        v_hat[part] = forced_v + free_v[:, :1] * state[1]
    return x_hat, v_hat


def fit_vehicle(record: Recording, window: float = WINDOW, latency: float | None = None
                ) -> VehicleFit:
    """
    Fit τ and ℓ of the first-order model to one member's recording (module docstring).

    ``window`` [s] the length of a fresh initial state; ``latency`` [s] holds ℓ fixed
    (None: fitted). IdentifyError for a recording without commands or too short.

    Parameters
    ----------
    record : Recording
        One member's poses (P₀,) / (P₀, n) and commands (C,) / (C, n) [s, m, m/s; world].
    window : float, optional
        The length of a fresh initial state [s].
    latency : float, optional
        ℓ [s] held fixed; None fits it.

    Returns
    -------
    VehicleFit
        τ̂, ℓ̂ [s] and their standard errors, the residuals' rms, max and bound ε [m], the
        lead error [m], the model's largest speed [m/s], and the poses, windows and span
        [s] used.

    Raises
    ------
    IdentifyError
        No commands, none other than zero, or too few poses or too short a commanded span.

    """
    cut = _windows(record, window)
    fitted = latency is None

    def residuals(params: np.ndarray) -> np.ndarray:
        ell = float(params[1]) if fitted else float(latency or 0.0)
        x, _ = _project(record, cut, float(params[0]), ell)
        out: np.ndarray = (cut.positions - x).ravel()
        return out

    def grid_cost(point: np.ndarray) -> float:
        params = np.atleast_1d(point).astype(float)
        params[0] = math.exp(params[0])
        return float(np.sum(residuals(params) ** 2))

    grid = GRID if fitted else GRID[:1]
    start = np.atleast_1d(brute(grid_cost, grid, finish=None)).astype(float)
    start[0] = math.exp(start[0])
    lower, upper = [TAU_MIN, 0.0][:len(grid)], [TAU_MAX, LATENCY_MAX][:len(grid)]
    result = least_squares(residuals, np.clip(start, lower, upper), bounds=(lower, upper),
                           x_scale=[0.1, 0.01][:len(grid)], diff_step=1e-4,
                           xtol=1e-12, ftol=1e-12, gtol=1e-12)
    tau = float(result.x[0])
    ell = float(result.x[1]) if fitted else float(latency or 0.0)
    x_hat, v_hat = _project(record, cut, tau, ell)
    e = cut.positions - x_hat
    norms = np.linalg.norm(e, axis=1)
    n = record.positions.shape[1]
    dof = e.size - len(result.x) - 2 * n * len(cut.slices)
    errors = _standard_errors(result.jac, float(np.sum(e ** 2)), dof)
    lead = x_hat + tau * v_hat
    return VehicleFit(tau=tau, latency=ell, tau_error=errors[0],
                      latency_error=errors[1] if fitted else 0.0,
                      residual_rms=float(np.sqrt(np.mean(norms ** 2))),
                      residual_max=float(norms.max()),
                      residual_bound=residual_bound(cut.times, e),
                      lead_error=float(np.linalg.norm(cut.positions - lead, axis=1).max()),
                      max_speed=float(np.linalg.norm(v_hat, axis=1).max()),
                      samples=len(cut.times), windows=len(cut.slices),
                      span=float(cut.times[-1] - cut.times[0]))


def _standard_errors(jac: np.ndarray, rss: float, dof: int) -> list[float]:
    """
    Return √diag(s² (JᵀJ)⁺), s² = rss / dof, of the parameters of ``jac`` (its columns).

    least_squares zeroes the column of a parameter held at a bound: that one is nan (not
    determined by the fit), and so is every one when dof ≤ 0.
    """
    p = jac.shape[1]
    free = np.any(jac != 0.0, axis=0)
    if dof <= 0 or not np.any(free):
        return [math.nan] * p
    cov = np.linalg.pinv(jac[:, free].T @ jac[:, free]) * (rss / dof)
    out = [math.nan] * p
    for index, c in zip(np.flatnonzero(free), np.diag(cov)):
        out[int(index)] = float(math.sqrt(c)) if c >= 0.0 else math.nan
    return out


def residual_bound(times: np.ndarray, residuals: np.ndarray) -> float:
    """
    Return ε [m]: the residual's bound between the poses (module docstring).

    ``times`` (P,) [s], ``residuals`` (P, n) [m] the e_k at them.

    Parameters
    ----------
    times : ndarray, shape (P,)
        The pose times [s], increasing.
    residuals : ndarray, shape (P, n)
        e_k [m].

    Returns
    -------
    float
        ε [m] (max_k |e_k| with fewer than two poses).

    """
    norms = np.linalg.norm(residuals, axis=1)
    if len(norms) < 2:
        return float(norms.max(initial=0.0))
    gaps = np.diff(times)
    rates = np.linalg.norm(np.diff(residuals, axis=0), axis=1) / np.maximum(gaps, 1e-12)
    rate = float(rates.max())
    return float(np.max(0.5 * (norms[:-1] + norms[1:] + rate * gaps)))


def tracking_bound(fit: VehicleFit, speed: float) -> float:
    """
    Return max_tracking_error = τ̂ r + ε [m] for the speed limit r = ``speed`` [m/s].

    Parameters
    ----------
    fit : VehicleFit
        The fitted model (τ̂ [s], ε [m]).
    speed : float
        r [m/s].

    Returns
    -------
    float
        max_tracking_error [m].

    """
    return fit.tau * float(speed) + fit.residual_bound


def pose_ages(stamps: np.ndarray, received: np.ndarray) -> np.ndarray:
    """
    Return each pose's age at its receipt, received − stamp [s] (both (P,) [s], one clock).

    Parameters
    ----------
    stamps : array_like, shape (P,)
        The header stamps [s].
    received : array_like, shape (P,)
        The receive times [s], on the same clock.

    Returns
    -------
    ndarray, shape (P,)
        The ages [s].

    """
    ages: np.ndarray = np.asarray(received, dtype=float) - np.asarray(stamps, dtype=float)
    return ages
