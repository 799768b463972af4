"""
What the simulator says on /diagnostics: progress, the safety watch and the timing counters.

:func:`simulator_status` gives (level, message, values) of a core and its watch: level
'error' once the flight failed, 'warn' with a problem (separation below γ, a member out of
the tube, missed deadlines or late ticks), else 'ok'; the message is the state, then the
problems; the values the key/values (docs/interface.md §4).
"""

from __future__ import annotations

import numpy as np

from team_control.numerics.safety.watch import SafetyWatch
from team_control.rig.simulator_core import SimulatorCore


def simulator_status(core: SimulatorCore, watch: SafetyWatch, gamma: float,
                     failed: bool) -> tuple[str, str, dict[str, object]]:
    """Return (level, message, values) (see the module docstring); ``gamma``: γ of the scenario."""
    values: dict[str, object] = {
        'mode': core.settings.mode, 'step': core.step, 'steps': core.units.steps,
        'min_separation': watch.min_distance, 'gamma': gamma,
        'max_containment': watch.max_containment}
    values.update(dict(sorted(core.counts.items())))
    values.update({f'missed_deadlines.{name}': count
                   for name, count in sorted(core.late_members.items())})
    if core.latency:
        lat = np.array(core.latency) * 1e3
        values.update({'latency_ms.median': float(np.median(lat)),
                       'latency_ms.p99': float(np.percentile(lat, 99)),
                       'latency_ms.max': float(lat.max()), 'latency.samples': len(lat)})
    problems = []
    if watch.min_distance < gamma:
        problems.append('separation below gamma')
    if watch.max_containment > 1.0:
        problems.append('a member left the tube')
    if core.counts['missed_deadlines'] or core.counts['late_ticks']:
        problems.append('missed deadlines')
    level = 'error' if failed else 'warn' if problems else 'ok'
    state = ('flight complete' if core.finished else 'flying' if core.started
             else 'waiting for controllers')
    return level, '; '.join([state] + problems), values
