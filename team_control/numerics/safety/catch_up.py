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

``deadlock: on_time`` (the default) gates that blend on the member's **own delay**: its
distance behind where the LQ would have it,

    x̂_i(t_{l+1}) = x̂_i(t_l) + h_l ū_i(l, X̂_l),   x̂_i(t_{k0}) = x_i(t_{k0})
                    (X̂_l: the team as the member saw it at its first step k0, row i = x̂_i)
    δ_i = |x_i(t_k) − x̂_i(t_k)|
    g   = clip((δ_i/γ − LATE_START) / (LATE_FULL − LATE_START), 0, 1)
    aim = (1 − w g) ū_i + w g d_i,

the shadow x̂_i being the member's own LQ law (its gains rows, eq 9 of the paper) flown
from where it first was, without the filter: exact where the team has no cohesion
terms (κ = 0: member i's rows do not read the others), the others held where they were at
k0 otherwise. A member that the filter has not held back by more than LATE_START γ flies
ū_i exactly (the aim is ū_i itself: ``roundabout`` bit for bit), so an unblocked team is
the LQ, at its J; a late one blends, by mid-horizon fully, towards arriving on time.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Callable, TYPE_CHECKING

import numpy as np

from team_control.numerics.safety.filter_log import FilterResult

if TYPE_CHECKING:
    from team_control.numerics.lq.gains import Gains, MemberCommand

RULE = 'catch_up'
"""The ``safety.deadlock`` value that turns the catch-up on (with the roundabout)."""
ON_TIME = 'on_time'
"""The ``safety.deadlock`` value of the catch-up gated on the member's own delay (default)."""
RULES = (ON_TIME, RULE)
"""The rules with a catch-up aim (both solve as ``roundabout`` in the filter)."""
LATE_START = 0.5
"""Delay behind the LQ shadow (× γ) below which ``on_time`` flies ū_i itself (g = 0)."""
LATE_FULL = 1.0
"""Delay behind the LQ shadow (× γ) from which ``on_time`` blends fully (g = 1)."""
S_START = 1.0
"""Share of the horizon before θ at which the aim starts to leave ū_i (w = 0 there; 1: t_0)."""
S_FULL = 0.5
"""Share of the horizon before θ from which the aim is the direct command d_i (w = 1)."""


def weight(remaining: float, span: float) -> float:
    """
    Return w = clip((S_START − s/T) / (S_START − S_FULL), 0, 1), s ``remaining``, T ``span``.

    Parameters
    ----------
    remaining : float
        s = θ − t_k, the time left to the horizon's end [plan time].
    span : float
        T = θ − t_0, the horizon's length [plan time], > 0.

    Returns
    -------
    float
        w ∈ [0, 1]: 0 while s/T ≥ S_START, 1 once s/T ≤ S_FULL, linear between.

    """
    share = remaining / span
    return min(1.0, max(0.0, (S_START - share) / (S_START - S_FULL)))


@dataclass(frozen=True)
class CatchUp:
    """
    One member's catch-up: its target m_i (n,) and the plan's time grid t (N + 1,).

    ``simulate`` holds one per member (``TeamSafety``), a controller its own (the
    target of its gains label). With ``gains`` (the member's own rows, ``on_time``) the
    blend is gated on the member's delay behind its LQ shadow (module docstring), γ
    ``gamma``; the shadow is flown once, at the first step the member is asked about.
    """

    target: np.ndarray
    t: np.ndarray
    gains: MemberCommand | None = None
    gamma: float = 0.0
    shadow: dict[int, np.ndarray] = field(default_factory=dict, compare=False, repr=False)
    """x̂_i on the steps from the first one asked (empty until then; :meth:`restart`)."""

    def restart(self) -> None:
        """Forget the shadow (a new start: it is flown again from the next step asked)."""
        self.shadow.clear()

    def nominal(self, k: int, x: np.ndarray, team: np.ndarray) -> np.ndarray:
        """
        Return x̂_i(t_k), the member's LQ shadow, flying it first if it is not flown yet.

        The shadow starts at ``x`` on the first step asked (k0) and follows the member's
        own law ū_i(l, X̂_l) = −(K_l[i] X̂_l + k_l[i]), X̂_l the team ``team`` (m, n) as
        seen at k0 with row i replaced by x̂_i.
        """
        if k not in self.shadow:
            gains = self.gains
            assert gains is not None
            x = np.asarray(x, dtype=float)
            n = len(x)
            X = np.array(team, dtype=float).ravel()
            rows = slice(gains.index * n, (gains.index + 1) * n)
            self.shadow.clear()
            at = x.copy()
            self.shadow[k] = at.copy()
            for step in range(k, len(self.t) - 1):
                X[rows] = at
                at = at + float(self.t[step + 1] - self.t[step]) * gains.command(step, X)
                self.shadow[step + 1] = at.copy()
        return self.shadow[k]

    def late(self, k: int, x: np.ndarray, team: np.ndarray | None) -> float:
        """
        Return g = clip((δ_i/γ − LATE_START) / (LATE_FULL − LATE_START), 0, 1).

        1 (no gate) without gains (``catch_up``) or without the team's positions.
        """
        if self.gains is None or team is None:
            return 1.0
        behind = np.asarray(x, dtype=float) - self.nominal(k, x, team)
        delay = math.sqrt(float(behind @ behind)) / self.gamma
        return min(1.0, max(0.0, (delay - LATE_START) / (LATE_FULL - LATE_START)))

    def aim(self, k: int, x: np.ndarray, u_lq: np.ndarray,
            team: np.ndarray | None = None) -> np.ndarray:
        """
        Return step ``k``'s aim from the member's position ``x`` and LQ command ``u_lq``.

        ``team`` (m, n): the positions the member holds (``on_time``'s shadow reads them
        on its first step only).
        """
        theta = float(self.t[-1])
        remaining = theta - float(self.t[k])
        w = weight(remaining, theta - float(self.t[0]))
        if self.gains is not None:
            w *= self.late(k, x, team)
        if w == 0.0 or not remaining > 0.0:
            return u_lq
        direct = (self.target - np.asarray(x, dtype=float)) / remaining
        out: np.ndarray = (1.0 - w) * np.asarray(u_lq, dtype=float) + w * direct
        return out

    def command(self, k: int, x: np.ndarray, u_lq: np.ndarray,
                solve: Callable[[np.ndarray], FilterResult],
                team: np.ndarray | None = None) -> FilterResult:
        """
        Return ``solve(aim)``, marked active when the aim is not ū_i.

        ``solve`` is the member's filter call with the aim in place of ū_i (plain,
        robust or lead-point rows); ``team`` the positions it holds (:meth:`aim`). An
        answer that is the aim itself differs from the LQ command all the same: it
        counts as the filter's (FilterResult.active).
        """
        aim = self.aim(k, x, u_lq, team)
        result = solve(aim)
        if aim is not u_lq and not result.active:
            result = replace(result, active=True)
        return result


def catch_up_of(deadlock: str, target: np.ndarray, t: np.ndarray,
                gains: MemberCommand | None = None, gamma: float = 0.0) -> CatchUp | None:
    """
    Return one member's :class:`CatchUp` under rule ``deadlock`` (None: not such a rule).

    ``on_time`` needs the member's own ``gains`` rows and γ ``gamma`` (its shadow);
    without them (a caller that has no gains) it is the ungated ``catch_up``.

    Parameters
    ----------
    deadlock : str
        The ``safety.deadlock`` rule; only those in :data:`RULES` have a catch-up.
    target : ndarray, shape (n,)
        The member's target m_i [plan units].
    t : ndarray, shape (steps + 1,)
        The plan's control grid [plan time], t_0 … θ.
    gains : MemberCommand or None
        The member's own gains rows (used by ``on_time`` only; None: ungated).
    gamma : float
        γ, the minimum separation [plan units] (``on_time`` gates on δ_i/γ; ≤ 0: ungated).

    Returns
    -------
    CatchUp or None
        The member's catch-up (with ``gains`` only under ``on_time`` with γ > 0); None
        when ``deadlock`` is not in :data:`RULES`.

    """
    if deadlock not in RULES:
        return None
    own = gains if deadlock == ON_TIME and gamma > 0.0 else None
    return CatchUp(np.asarray(target, dtype=float), np.asarray(t, dtype=float), own,
                   float(gamma))


def catch_ups(deadlock: str, targets: np.ndarray | None, t: np.ndarray,
              gains: Gains | None = None, gamma: float = 0.0) -> list[CatchUp] | None:
    """
    Return every member's :class:`CatchUp` under rule ``deadlock`` (None: not such a rule).

    Parameters
    ----------
    deadlock : str
        The ``safety.deadlock`` rule (:data:`RULES` have a catch-up).
    targets : ndarray, shape (m, n), or None
        The members' targets m_i [plan units]; None: no catch-up.
    t : ndarray, shape (steps + 1,)
        The plan's control grid [plan time].
    gains : Gains or None
        The team's gains; member i gets ``gains.member(i)`` (None: every catch-up ungated).
    gamma : float
        γ [plan units], as :func:`catch_up_of`.

    Returns
    -------
    list of CatchUp, length m, or None
        Member i's at index i; None when ``deadlock`` is not in :data:`RULES` or
        ``targets`` is None.

    """
    if deadlock not in RULES or targets is None:
        return None
    out = [catch_up_of(deadlock, m_i, t, None if gains is None else gains.member(i), gamma)
           for i, m_i in enumerate(np.asarray(targets))]
    return [one for one in out if one is not None]
