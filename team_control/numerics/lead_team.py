"""
One member's tick of the lead-point filter (docs/safety.md §6): what every flier shares.

The offline vehicle loop (numerics/vehicle_loop.py) and every realtime controller
(ros/controller_node.py) compute a lagging member's command the same way, from this
module; only where the measurements come from differs. At member i's tick c, with every
member j's position x_j and velocity v_j measured a_j earlier (plan units),

    p_j = x_j + τ_j v_j                                  (the lead point; p' = u + w)
    p̂_i = p_i(c − a_i) + ∫_{c − a_i}^{c + ℓ_i} u_i       (its own commands in flight)
    Γ_ij = γ + ρ_i + ρ_j,   ρ = lag + drift               (numerics/vehicle_bound.py)
    δ_ij = w_i (a_i + ℓ_i + H) + (r_j + w_j)(a_j + ℓ_i + H)

and :meth:`SafetyFilter.lead_command` solves member i's rows with them. ``a_j`` is the
declared ``pose_latency`` offline and the measured age (at least the declared one) in a
controller; H = h the hold; ℓ_i the declared ``command_latency``.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from team_control.numerics.safety_filter import (FilterResult, FilterSettings, SafetyFilter,
                                                 TubeStep)
from team_control.numerics.vehicle_bound import MemberBound


def travel(times: Sequence[float], commands: Sequence[np.ndarray], start: float,
           end: float) -> np.ndarray:
    """
    Return ∫_start^end u [plan units] of a held command history (the own lead point's motion).

    ``times`` (sorted) the instants the ``commands`` take effect, each held until the next
    (the last one on); before the first one u = 0. A lead point obeys p' = u, so this is
    how far the member's own commands in flight move it (module docstring, p̂_i).
    """
    total = np.zeros_like(np.asarray(commands[0], dtype=float)) if len(commands) else 0.0
    k = max(bisect_right(times, start) - 1, 0)
    while k < len(times) and times[k] < end:
        lo = max(times[k], start)
        hi = min(times[k + 1], end) if k + 1 < len(times) else end
        if hi > lo:
            total = total + (hi - lo) * commands[k]
        k += 1
    return np.asarray(total, dtype=float)


@dataclass(frozen=True)
class LeadTeam:
    """
    The team's lead-point constants (plan units), from every member's :class:`MemberBound`.

    ``tau`` (m,) τ_j [plan time]; ``speed`` (m,) the filters' speed limits r_j [plan units
    / plan time]; ``push`` (m,) w_j; ``age`` (m,) the declared pose ages a_j and
    ``latency`` (m,) ℓ_j [plan time]; ``rho`` (m,) ρ_j [plan units]; ``need`` (m, m)
    Γ_ij; ``hold`` H = h [plan time].
    """

    tau: np.ndarray
    speed: np.ndarray
    push: np.ndarray
    age: np.ndarray
    latency: np.ndarray
    rho: np.ndarray
    need: np.ndarray
    hold: float

    @classmethod
    def of(cls, bounds: tuple[MemberBound, ...], gamma: float, h: float) -> LeadTeam:
        """Return the constants of a team of ``bounds`` with γ = ``gamma`` and hold ``h``."""
        rho = np.array([b.rho for b in bounds], dtype=float)
        return cls(tau=np.array([b.tau for b in bounds], dtype=float),
                   speed=np.array([b.speed for b in bounds], dtype=float),
                   push=np.array([b.disturbance for b in bounds], dtype=float),
                   age=np.array([b.pose_age for b in bounds], dtype=float),
                   latency=np.array([b.latency for b in bounds], dtype=float),
                   rho=rho, need=float(gamma) + rho[:, None] + rho[None, :], hold=float(h))

    def settings(self, gamma: float, rate: float, deadlock: str) -> FilterSettings:
        """Return the filters' settings: the lead points' speed limits r_i = min(r, a τ / 2)."""
        return FilterSettings(gamma=float(gamma), rate=float(rate), max_speeds=self.speed,
                              deadlock=deadlock)

    def lead_points(self, X: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Return p_j = x_j + τ_j v_j (m, n) of positions X and velocities V (m, n)."""
        P: np.ndarray = np.asarray(X, dtype=float) + self.tau[:, None] * np.asarray(V, dtype=float)
        return P

    def delta(self, i: int, ages: np.ndarray | None = None,
              hold: float | None = None) -> np.ndarray:
        """
        Return δ_ij (m,) of member i's rows (module docstring).

        ``ages`` (m,) the measurements' ages a_j [plan time] (None: the declared ones);
        ``hold`` how long this command may be held, H [plan time] (None: h).
        """
        a = self.age if ages is None else np.asarray(ages, dtype=float)
        h = self.hold if hold is None else float(hold)
        span = a + float(self.latency[i]) + h
        drift = float(self.push[i]) * (float(a[i]) + float(self.latency[i]) + h)
        return np.array([drift + (float(self.speed[j]) + float(self.push[j])) * float(span[j])
                         for j in range(len(self.tau))])

    def command(self, safety: SafetyFilter, P: np.ndarray, u_lq: np.ndarray,
                tube: TubeStep | None, ages: np.ndarray | None = None,
                hold: float | None = None) -> FilterResult:
        """
        Return member ``safety.index``'s filtered command from the lead points ``P`` (m, n).

        Row i of ``P`` is the member's own prediction p̂_i at the instant its command
        takes effect; ``tube`` the tube shrunk by ρ_i where this command holds
        containment; ``ages`` and ``hold`` as :meth:`delta`. The hold enters δ and the
        own reach r_i H only: the rate of the rows stays α/h, and members with other
        holds still add up (each row covers every instant of its own hold).
        """
        i = safety.index
        H = self.hold if hold is None else float(hold)
        return safety.lead_command(P, u_lq, self.hold, tube, self.need[i],
                                   self.delta(i, ages, hold), float(safety.r) * H,
                                   float(self.push[i]))
