"""
The catch-up aim of ``deadlock: catch_up``: a member the filter held up makes up its delay.

The LQ law takes back only part of a late delay: the closed loop x' = −(P x + p)/ω
carries a displacement δ at time t to Φ(θ, t) δ at the end, Φ(θ, t) = exp(−∫_t^θ P/ω)
(0.25 at t = 0.8, 0.46 at t = 0.9 on the bench's scenarios, docs/safety.md §1.2), and
its paths dive to the tube's centre first (the β term), so that most teams become a crowd
in the middle that must disperse late. The rule therefore blends the filter's aim, over
the horizon, from the LQ command ū_i to the command that reaches the member's target m_i
exactly at θ along a straight line,

    d_i = (m_i − x_i) / s,   s = θ − t_k ≥ h_k                  (held to θ: x_i(θ) = m_i)
    w   = clip((S_START − s/T) / (S_START − S_FULL), 0, 1),      T = θ − t_0
    aim = (1 − w) ū_i + w d_i,

d_i being the minimum-energy command (min ∫|u|² with x' = u, x(θ) = m_i) from where the
member is, whatever delay it has: w grows from 0 at t_0 to 1 at the middle of the
horizon, and from there on every member aims at arriving on time. Where w = 0 the aim is
ū_i itself (the same object: the rule is ``roundabout`` bit for bit there). The aim then
goes to the same filter (numerics/safety/filter.py) as ū_i would, roundabout included:
only the aim changes, never the constraints, so every guarantee of the filter (γ exact,
containment, the speed ball, robust and lead-point rows) holds as before. Everything is
computed from what the member holds (its position, its target, the plan's time grid,
its LQ command), with the same floating-point operations in ``simulate`` and in every
controller.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from team_control.numerics.safety.filter_log import FilterResult

RULE = 'catch_up'
"""The ``safety.deadlock`` value that turns the catch-up on (with the roundabout)."""
S_START = 1.0
"""Share of the horizon before θ at which the aim starts to leave ū_i (w = 0 there; 1: t_0)."""
S_FULL = 0.5
"""Share of the horizon before θ from which the aim is the direct command d_i (w = 1)."""


def weight(remaining: float, span: float) -> float:
    """Return w = clip((S_START − s/T) / (S_START − S_FULL), 0, 1), s ``remaining``, T ``span``."""
    share = remaining / span
    return min(1.0, max(0.0, (S_START - share) / (S_START - S_FULL)))


@dataclass(frozen=True)
class CatchUp:
    """
    One member's catch-up: its target m_i (n,) and the plan's time grid t (N + 1,).

    ``simulate`` holds one per member (``TeamSafety``), a controller its own (the
    target of its gains label).
    """

    target: np.ndarray
    t: np.ndarray

    def aim(self, k: int, x: np.ndarray, u_lq: np.ndarray) -> np.ndarray:
        """Return step ``k``'s aim from the member's position ``x`` and LQ command ``u_lq``."""
        theta = float(self.t[-1])
        remaining = theta - float(self.t[k])
        w = weight(remaining, theta - float(self.t[0]))
        if w == 0.0 or not remaining > 0.0:
            return u_lq
        direct = (self.target - np.asarray(x, dtype=float)) / remaining
        out: np.ndarray = (1.0 - w) * np.asarray(u_lq, dtype=float) + w * direct
        return out

    def command(self, k: int, x: np.ndarray, u_lq: np.ndarray,
                solve: Callable[[np.ndarray], FilterResult]) -> FilterResult:
        """
        Return ``solve(aim)``, marked active when the aim is not ū_i.

        ``solve`` is the member's filter call with the aim in place of ū_i (plain,
        robust or lead-point rows). An answer that is the aim itself differs from the
        LQ command all the same: it counts as the filter's (FilterResult.active).
        """
        aim = self.aim(k, x, u_lq)
        result = solve(aim)
        if aim is not u_lq and not result.active:
            result = replace(result, active=True)
        return result


def catch_up_of(deadlock: str, target: np.ndarray, t: np.ndarray) -> CatchUp | None:
    """Return one member's :class:`CatchUp` under rule ``deadlock`` (None: not this rule)."""
    if deadlock != RULE:
        return None
    return CatchUp(np.asarray(target, dtype=float), np.asarray(t, dtype=float))


def catch_ups(deadlock: str, targets: np.ndarray | None, t: np.ndarray
              ) -> list[CatchUp] | None:
    """Return every member's :class:`CatchUp` under rule ``deadlock`` (None: not this rule)."""
    if deadlock != RULE or targets is None:
        return None
    out = [catch_up_of(deadlock, m_i, t) for m_i in np.asarray(targets)]
    return [one for one in out if one is not None]
