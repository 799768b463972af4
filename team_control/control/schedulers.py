"""
Lockstep and realtime: the two schedulers of one controller core.

Both decide *when* step k is commanded and *from which positions*; the command itself is
the core's (control/core.py). Times are ROS time in integer nanoseconds.

**Lockstep** (the simulator in lockstep): a pose's step is the nearest step of its stamp
(a pose outside [0, N] is dropped, counted); step k is commanded once the poses of every
member for step k are in, so a flight is deterministic; asked again (the simulator resent
the poses) the command of step k is sent again, the same bytes. There is no timer.

**Realtime** (real UAVs): a pose stamped in [S + τ_k, S + τ_k+1) commands step k at once
(if not yet commanded) from the newest pose of every member; a timer (TICKS_PER_PERIOD per
control period) looks for lost members once per period, commands a step no pose has
triggered FALLBACK_AFTER periods after its stamp, and after the horizon hovers.

Everything else that differs between the two is theirs too, so the core never asks which
it runs: the timer (realtime only), the pose margin of the filter (lockstep: the
``pose_age_bound``, 0 by default; realtime: each member's age, at least the bound, one
period by default), the lead-point filter (always in realtime; in lockstep only for
vehicles that lag), the lost watch (realtime), the hold without a filter (lockstep: one
period) and the time of the own position the stall watch gets (lockstep: t_k; realtime:
its pose's stamp).
"""

from __future__ import annotations

from collections import Counter
from typing import Callable, Protocol

import numpy as np

from team_control.contract.names import FLIGHT_START
from team_control.contract.units import Units
from team_control.control.held_plan import HeldPlan
from team_control.control.lost_watch import LostWatch


class Host(Protocol):
    """What a scheduler reads of the core, and the core's steps it calls."""

    @property
    def dropped(self) -> Counter[str]:
        """Return the dropped messages by reason."""

    @property
    def sent(self) -> dict[int, object]:
        """Return the commands sent of the last steps, by step."""

    @property
    def stopped(self) -> bool:
        """Return whether /team/stopped came."""

    @property
    def ready(self) -> bool:
        """Return whether the plan (and its filter) is in."""

    @property
    def lost_watch(self) -> LostWatch:
        """Return the lost-member watch."""

    def say_once(self, key: str, level: str, text: str) -> None:
        """Log ``text`` the first time ``key`` comes up (per plan)."""

    def repeat(self, sent: object) -> None:
        """Send a command again."""

    def watch_lost(self, now_ns: int) -> None:
        """Mark the lost members."""

    def zero_stream(self, now_ns: int) -> None:
        """Send zero once per period (stopped, or before the start)."""

    def hover(self, step: int) -> None:
        """Send the hover of ``step`` (after the horizon)."""

    def command(self, step: int) -> None:
        """Send u_i of ``step`` once its positions are known."""


class Lockstep:
    """Step k once every member's pose of step k is in (see the module docstring)."""

    lockstep = True
    keeps_unstepped = False
    """Poses with no step of the flight are not stored."""
    commands_on_velocity = True
    """A velocity may complete a step (lead points need every member's)."""
    ticks = False
    """No timer: the poses alone drive the steps."""
    name = 'lockstep'
    lead_points = False
    """Kinematic vehicles are filtered on X_k itself (lead points only for vehicles that lag)."""
    watches_lost = False
    """Every step waits for every member's pose: nobody is lost."""

    def idle_hold(self, units: Units) -> float:
        """Return the hold H [plan time] without a filter: one control period."""
        return units.dt

    def default_age_bound_s(self, units: Units) -> float:
        """Return the pose age bound [s] when ``pose_age_bound`` is 0: none (same X_k)."""
        return 0.0

    def pose_margin(self, held: HeldPlan, bound_s: float,
                    now_ns: Callable[[], int]) -> float | np.ndarray:
        """Return the filter's pose margin [plan time]: the bound, one for all."""
        return bound_s / held.units.time_scale

    def own_time(self, held: HeldPlan, step: int, start_ns: int) -> float:
        """Return the plan time of this member's position used for ``step``: t_k."""
        return float(held.plan.gains.t[step])

    def step_of(self, host: Host, held: HeldPlan, stamp_ns: int) -> int | None:
        """Return the nearest step of a stamp (None, counted, unstarted or outside [0, N])."""
        clock = held.clock
        if clock.start_ns is None:
            host.dropped['before_start'] += 1
            host.say_once('before_start', 'info',
                          f'poses arrive but plan {held.plan_id} has no flight start on '
                          f'{FLIGHT_START} yet: not commanding')
            return None
        step = clock.nearest_step(stamp_ns)
        if not 0 <= step <= held.units.steps:
            host.dropped['outside_horizon'] += 1
            host.say_once('outside_horizon', 'warning',
                          f'a pose stamped {stamp_ns / 1e9:.3f} s is outside the flight of '
                          f'plan {held.plan_id} (start {clock.start_ns / 1e9:.3f} s, '
                          f'{held.units.steps} steps): dropped (counted as '
                          'dropped.outside_horizon; logged once)')
            return None
        return step

    def positions(self, host: Host, held: HeldPlan, step: int) -> np.ndarray | None:
        """Return step ``step``'s positions once all are in (resend a step already sent)."""
        if step in host.sent:
            host.repeat(host.sent[step])     # the simulator asked again
            return None
        return held.book.complete(step)

    def current_step(self, held: HeldPlan, now_ns: int) -> int:
        """Return the step a command sent now answers: the next one not sent."""
        return held.clock.last_step + 1

    def tick(self, host: Host, held: HeldPlan, now_ns: int) -> None:
        """Lockstep has no timer."""


class Realtime:
    """A pose in step k commands it; a timer does the rest (see the module docstring)."""

    lockstep = False
    keeps_unstepped = True
    """The newest pose of each member counts, whatever its stamp."""
    commands_on_velocity = False
    ticks = True
    """A timer runs TICKS_PER_PERIOD times a control period (:meth:`tick`)."""
    name = 'realtime'
    lead_points = True
    """Members apart, poses of their own ages: always the lead-point filter."""
    watches_lost = True
    """A member without a pose for lost_timeout is lost (its own controller commands zero)."""

    def idle_hold(self, units: Units) -> float:
        """Return the hold H [plan time] without a filter: none (0)."""
        return 0.0

    def default_age_bound_s(self, units: Units) -> float:
        """Return the pose age bound [s] when ``pose_age_bound`` is 0: one control period."""
        return units.period_ns / 1e9

    def pose_margin(self, held: HeldPlan, bound_s: float,
                    now_ns: Callable[[], int]) -> float | np.ndarray:
        """Return the filter's pose margins (m,) [plan time]: each age now, at least the bound."""
        ages = held.book.ages_s(now_ns())
        margin: np.ndarray = np.maximum(ages, bound_s) / held.units.time_scale
        return margin

    def own_time(self, held: HeldPlan, step: int, start_ns: int) -> float:
        """Return the plan time of this member's position used for ``step``: its pose's."""
        units = held.units
        return units.t0 + ((int(held.book.latest_stamps_ns[held.index]) - start_ns)
                           / (units.time_scale * 1e9))

    def step_of(self, host: Host, held: HeldPlan, stamp_ns: int) -> int | None:
        """Return the step whose interval holds the stamp (None unstarted or outside)."""
        if held.clock.start_ns is None:
            return None
        return held.clock.step_holding(stamp_ns)

    def positions(self, host: Host, held: HeldPlan, step: int) -> np.ndarray | None:
        """Return the newest position of every member (None: a step already commanded)."""
        if step in host.sent or step <= held.clock.last_step:
            return None
        return held.book.newest()

    def current_step(self, held: HeldPlan, now_ns: int) -> int:
        """Return the step whose interval holds now (0 before S)."""
        return held.clock.running_step(now_ns)

    def tick(self, host: Host, held: HeldPlan, now_ns: int) -> None:
        """
        One tick of the timer: lost members, the zero stream, the fallback, the hover.

        Commands the step due (FALLBACK_AFTER periods after its stamp) from the newest
        poses when no pose has triggered it; after the horizon, and once stopped (or
        before the start with ``hover_before_start``), zero velocity once per period.
        """
        clock = held.clock
        if host.lost_watch.due(now_ns):
            host.watch_lost(now_ns)
        if host.stopped or clock.start_ns is None:
            host.zero_stream(now_ns)
            return
        if not host.ready:
            return
        due = clock.due_step(now_ns)
        if due < 0:
            return
        if due >= held.units.steps:
            host.hover(due)
            return
        if due > clock.last_step:
            host.command(due)
