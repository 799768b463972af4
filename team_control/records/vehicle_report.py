"""
``team-control identify BAG``: each member's ``vehicle`` block from its recorded flight.

The fit is numerics/identify.py's; this module chooses the times and prints the block.

* **Command times** (``command_time``): ``arrival`` holds each /<member>/cmd_vel from its
  receipt by the recorder (the bag's receive time), the best stand-in the bag has for its
  arrival at the vehicle: a realtime or external flight's vehicles (and UAV drivers) apply
  a command when it arrives, and its stamp is the step it was computed for, not when it
  was sent. ``stamp`` holds it from its header stamp: what a lockstep simulator does (it
  applies step k's command from τ_k, on /clock). ``auto`` (default): ``stamp`` for a
  lockstep bag, ``arrival`` otherwise. The fitted ``command_latency`` is then from that
  time to the vehicle applying it (the delivery to the recorder, under a millisecond on
  one machine, is not in it).
* **Pose times**: the header stamps (where the vehicle was when the pose was measured).
  Both must be on one clock (one machine, or synchronised clocks).
* **pose_latency**: the largest receive time − stamp of the member's poses (at the
  recorder: the controllers' receipt is alike). Not measurable in a lockstep bag (sim
  time; the controllers wait for the poses) or when the recorder's clock and the
  stamps' are not the same (ages below zero or above PLAUSIBLE_AGE): then the key is
  left out, with a comment saying why.
* **max_tracking_error** = τ̂ r + ε (numerics/identify.py), r the member's filter speed
  limit (``max_speed`` in m/s) from the scenario recorded, or, without one, the largest
  command it was sent.

The output is YAML: with ``--member`` one ``vehicle:`` block (paste it into the
scenario, or into that member's entry); otherwise ``members:``, one entry per member
with its name and ``vehicle:`` (paste each into members[i]). Comment lines give the
model, how each value was found and the fit's quality.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np
from team_control.errors import IdentifyError
from team_control.numerics.core.wire import to_speed
from team_control.numerics.identify import (fit_vehicle, pose_ages, Recording, tracking_bound,
                                            VehicleFit, WINDOW)
from team_control.records.recorded_motion import MemberMotion, read_motion, RecordedMotion

PLAUSIBLE_AGE = 1.0
"""Largest pose age [s] taken as a latency; anything older says the clocks differ."""


@dataclass(frozen=True)
class MemberBlock:
    """
    One member's identified block: the fit and what came with it.

    ``speed`` r [m/s] and where it came from (``speed_source``); ``max_tracking_error``
    [m]; ``pose_latency`` [s] (None: not measurable, ``pose_note`` says why) and the
    median age [s] (nan if none).
    """

    name: str
    fit: VehicleFit
    speed: float
    speed_source: str
    max_tracking_error: float
    pose_latency: float | None
    pose_median: float
    pose_note: str


def chosen_times(mode: str | None, command_time: str) -> str:
    """Return 'stamp' or 'arrival': ``command_time`` resolved for a bag of ``mode``."""
    if command_time == 'auto':
        return 'stamp' if mode == 'lockstep' else 'arrival'
    return command_time


def recording(motion: MemberMotion, command_time: str) -> Recording:
    """Return a member's Recording [s from its first pose] with commands timed as chosen."""
    if len(motion.pose_stamps) == 0:
        raise IdentifyError('no poses recorded')
    origin = int(motion.pose_stamps[0])
    times = motion.command_stamps if command_time == 'stamp' else motion.command_received
    order = np.argsort(times, kind='stable')
    return Recording(pose_times=(motion.pose_stamps - origin) / 1e9,
                     positions=motion.positions,
                     command_times=(times[order] - origin) / 1e9,
                     commands=motion.commands[order])


def _pose_latency(motion: MemberMotion, lockstep: bool) -> tuple[float | None, float, str]:
    """Return (the largest pose age or None, the median age, a note) of a member's poses."""
    ages = pose_ages(motion.pose_stamps / 1e9, motion.pose_received / 1e9)
    median = float(np.median(ages)) if len(ages) else math.nan
    if lockstep:
        return None, median, ('lockstep flight: poses and receipts on the simulated clock, '
                              'no age to measure (the controllers wait for them)')
    if ages.min() < 0.0 or ages.max() > PLAUSIBLE_AGE:
        return None, median, (f'pose ages from {ages.min():.3g} to {ages.max():.3g} s: the '
                              "stamps' clock is not the recorder's; measure it otherwise")
    return float(ages.max()), median, ''


def identify_member(flight: RecordedMotion, name: str, command_time: str = 'auto',
                    window: float = WINDOW) -> MemberBlock:
    """Identify member ``name`` of a recorded flight (module docstring); IdentifyError."""
    chosen = chosen_times(flight.mode, command_time)
    motion = flight.members[name]
    try:
        if len(motion.commands) == 0:
            raise IdentifyError(f'no /{name}/cmd_vel in the bag: nothing to identify')
        fit = fit_vehicle(recording(motion, chosen), window=window)
    except IdentifyError as error:
        raise IdentifyError(f'{flight.path}: {name}: {error}') from None
    sc = flight.scenario
    limit = float(sc.max_speeds[sc.names.index(name)])
    if math.isfinite(limit):
        speed = float(to_speed(np.array(limit), sc.flight.length_scale, sc.flight.time_scale))
        source = "the filter's speed limit"
    else:
        speed = float(np.linalg.norm(motion.commands, axis=1).max())
        source = 'no speed limit in the scenario: the largest command sent'
    latency, median, note = _pose_latency(motion, flight.mode == 'lockstep')
    return MemberBlock(name=name, fit=fit, speed=speed, speed_source=source,
                       max_tracking_error=tracking_bound(fit, speed), pose_latency=latency,
                       pose_median=median, pose_note=note)


def identify_bag(bag: str | Path, member: str | None = None, command_time: str = 'auto',
                 window: float | None = None,
                 progress: Callable[[int, int], None] | None = None) -> list[str]:
    """
    Return the YAML lines ``team-control identify`` prints (module docstring).

    ``window`` [s] of a fresh initial state (None: WINDOW); ``progress`` is called with
    (members done, members).
    """
    window = WINDOW if window is None else window
    flight = read_motion(bag, None if member is None else (member,))
    names = tuple(flight.members)
    blocks = []
    for done, name in enumerate(names):
        blocks.append(identify_member(flight, name, command_time, window))
        if progress is not None:
            progress(done + 1, len(names))
    held = ('its header stamp' if chosen_times(flight.mode, command_time) == 'stamp'
            else 'its arrival at the recorder (the bag receive time)')
    lines = [
        f'# team-control identify {flight.path}: scenario {flight.scenario.name}, '
        f'{flight.mode or "unknown"} flight',
        "# model v' = (u(t - l) - v)/tau, x' = v (docs/safety.md §6): each command held from "
        f'{held} + l; poses at their stamps',
        '# max_tracking_error = tau r + eps: r the speed limit, eps the largest model position '
        'residual between poses (numerics/identify.py)',
    ]
    if member is not None:
        return lines + _block(blocks[0], '')
    lines.append('members:')
    for block in blocks:
        lines.append(f'  - name: {block.name}')
        lines.extend(_block(block, '    '))
    return lines


def _block(block: MemberBlock, indent: str) -> list[str]:
    """Return one member's ``vehicle:`` block and its comments, indented by ``indent``."""
    fit = block.fit

    def pm(value: float) -> str:
        return f'± {value:.4f}' if math.isfinite(value) else 'at its bound'

    lines = [f'{indent}vehicle:',
             f'{indent}  velocity_time_constant: {fit.tau:.4f}   # s ({pm(fit.tau_error)})',
             f'{indent}  command_latency: {fit.latency:.4f}   # s ({pm(fit.latency_error)})']
    if block.pose_latency is not None:
        lines.append(f'{indent}  pose_latency: {block.pose_latency:.4f}   # s: the largest pose '
                     f'age (median {block.pose_median:.4f} s)')
    else:
        lines.append(f'{indent}  # pose_latency: not measured ({block.pose_note})')
    lines.append(f'{indent}  max_tracking_error: {block.max_tracking_error:.4f}   # m = '
                 f'{fit.tau:.4f} s x {block.speed:.4g} m/s ({block.speed_source}) + '
                 f'eps {fit.residual_bound:.4f} m')
    lines.append(f'{indent}# fit: {fit.samples} poses over {fit.span:.3g} s in '
                 f'{fit.windows} window(s); position residual RMS {fit.residual_rms:.4f} m, '
                 f'max {fit.residual_max:.4f} m; |x - p| seen {fit.lead_error:.4f} m; model '
                 f'speed up to {fit.max_speed:.3g} m/s')
    return lines
