"""
What a controller says on /diagnostics: its state, its problems and its counters.

:func:`controller_status` gives (warn, message, values) of a core: ``warn`` (the level is
WARN) while it waits for its plan or tube, is stopped, or has a problem (a member lost, QP
failures, relaxed containment, bad messages, a stall, late holds, a vehicle outside its
tracking bound); the message is the state, then the problems; the values the key/values
(docs/interface.md §4).
"""

from __future__ import annotations

from team_control.control.core import ControllerCore
from team_control.control.settings import NOT_BAD, STALL_WARN_STEPS
from team_control.control.tracking_watch import TrackingWatch
from team_control.numerics.safety.filter_log import FilterTally


def filter_values(stats: FilterTally) -> dict[str, object]:
    """Return a filter's counters as /diagnostics key/values (the bag reads them back)."""
    out: dict[str, object] = {
        'filter.active_steps': stats.active, 'filter.max_deviation': stats.max_deviation,
        'filter.relaxed_steps': stats.relaxed, 'filter.qp_failures': stats.failures,
        'filter.exceptions': stats.exceptions, 'filter.max_margin': stats.max_margin,
        'filter.late_holds': stats.late_holds, 'filter.max_hold': stats.max_hold,
        'filter.solve_us.samples': len(stats.solve_us),
        'filter.active_runs': ','.join(f'{a}-{b}' for a, b in stats.runs)}
    times = stats.solve_times()
    if times is not None:
        out.update({'filter.solve_us.median': times[0], 'filter.solve_us.p99': times[1],
                    'filter.solve_us.max': times[2]})
    return out


def controller_status(core: ControllerCore) -> tuple[bool, str, dict[str, object]]:
    """Return (warn, message, values) of ``core`` (see the module docstring)."""
    s = core.settings
    info = core.plan.info if core.plan else None
    seat = core.seat
    tracking = seat.tracking if seat is not None else TrackingWatch()
    lost = ([name for name, gone in zip(core.book.roster, core.lost) if gone]
            if core.book is not None else [])
    values: dict[str, object] = {
        'member': core.member, 'plan_id': info.plan_id if info else '',
        'commands': core.commands, 'step': core.last_step,
        'steps': info.steps if info else 0, 'final': core.final_commanded,
        'lockstep': core.lockstep, 'pose_source': s.pose_source,
        'pose_frame': s.frame, 'safety_filter': info.safety if info else '',
        'pose_age_bound_s': core.age_bound_s,
        'command_timeout_s': s.command_timeout,
        'flight_start_ns': core.start_ns if core.start_ns is not None else '',
        'stopped': core.stopped, 'lost': ','.join(lost),
        'hover_commands': core.hover_commands,
        'max_pose_age_s': core.max_pose_age_s}
    stats = core.stats
    if seat is not None:
        values.update(filter_values(stats))
    if core.needs_velocity:
        values.update(tracking.values())
    stall = core.stall
    if stall is not None:
        values.update({'stall.current': stall.current, 'stall.longest': stall.longest})
    values.update({f'dropped.{reason}': count
                   for reason, count in sorted(core.dropped.items())})
    bad = sum(c for r, c in core.dropped.items() if r not in NOT_BAD)
    problems: list[str] = []
    if lost:
        problems.append(f'lost: {", ".join(lost)}')
    if stats.failures:
        problems.append(f'{stats.failures} QP failures (zero velocity)')
    if stats.relaxed:
        problems.append(f'containment relaxed on {stats.relaxed} steps')
    if bad:
        problems.append(f'{bad} bad messages dropped')
    units = core.units
    if stall is not None and units is not None and stall.current >= STALL_WARN_STEPS * units.dt:
        problems.append(f'stalled for {stall.current:.3g} plan time: slower than 2 % '
                        'of max_speed, far from the target (a jam)')
    if stats.late_holds:
        problems.append(f'{stats.late_holds} commands not replaced within '
                        f'command_timeout (the vehicle braked; gaps up to '
                        f'{stats.max_hold:.3g} plan time: a starved controller)')
    if tracking.outside:
        problems.append(f'vehicle outside its tracking bound ({tracking.max_error:.4g} > '
                        f'{tracking.bound:.4g} plan units, {tracking.outside} '
                        'times): not behaving as declared')
    warn = bool(not core.ready or problems or core.stopped)
    state = ('waiting for the plan' if core.plan is None else
             'waiting for the tube' if not core.ready else
             'stopped by /team/stop: zero velocity' if core.stopped else
             'waiting for the flight start' if core.start_ns is None else
             'horizon over: hovering' if core.hover_step >= 0 else
             'final step commanded' if core.final_commanded else 'commanding')
    return warn, '; '.join([state] + problems), values
