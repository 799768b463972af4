"""
The simulator's state machine (rig/simulator_core.py) on a fake clock, in milliseconds: no DDS.

Three members in R^2, 20 steps of 0.05 plan time × time_scale 10 = 500 ms a control period.
The rules checked (module docstring of rig/simulator_core.py): the start S (lockstep:
start_time; realtime: now + start_lead; moved when a member answers step 0 after S), the
wait (progress restarts it; start_timeout without progress fails), the plan id (another
team's refused, a new one mid-flight keeps S), the lockstep gate (step k once every
member's command of step k is in; stale, bad and repeated commands), the resend and the
stall, the realtime ticks (armed by every member's step-0 answer before S; the held
command flown at most command_timeout, missed deadlines per member, late ticks, the
latency), the hold in whole steps, and the status.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from team_control.contract.names import WORLD_FRAME
from team_control.contract.units import Units
from team_control.rig.simulator_core import SimulatorCore
from team_control.rig.simulator_settings import hold_steps, LATE_TICK, SimulatorSettings
from team_control.rig.simulator_status import simulator_status

MS = 1_000_000
"""Nanoseconds in a millisecond."""

UNITS = Units(t0=0.0, dt=0.05, steps=20, time_scale=10.0, length_scale=1.0, altitude=1.0, n=2)
NAMES = ('uav1', 'uav2', 'uav3')
PERIOD_MS = 500.0


class FakeNode:
    """The core's Outputs, on a clock that moves when told (ms; ROS time = steady time)."""

    def __init__(self) -> None:
        """Start at t = 1 s with nothing done."""
        self.t_ms = 1000.0
        self.advanced: list[np.ndarray] = []
        self.states = 0
        self.starts: list[int] = []
        self.arms = 0
        self.failures: list[str] = []
        self.lines: list[tuple[str, str]] = []
        self.core: SimulatorCore | None = None

    def now_ns(self) -> int:
        """Return the ROS clock."""
        return int(round(self.t_ms * MS))

    def monotonic(self) -> float:
        """Return the steady clock [s]."""
        return self.t_ms / 1000.0

    def advance(self, U: np.ndarray) -> None:
        """Record U and step, as the node does after integrating."""
        assert self.core is not None
        self.advanced.append(np.array(U))
        self.core.stepped()
        self.publish_state()
        self.core.end()

    def publish_state(self) -> None:
        """Count a publication of the current step, noted as the node does."""
        assert self.core is not None
        self.states += 1
        self.core.published()

    def publish_start(self) -> None:
        """Record the start S published."""
        assert self.core is not None
        self.starts.append(self.core.start_ns)

    def arm(self) -> None:
        """Count the ticks armed."""
        self.arms += 1

    def fail(self, reason: str) -> None:
        """Record a failure."""
        self.failures.append(reason)

    def log(self, level: str, text: str) -> None:
        """Record a log line."""
        self.lines.append((level, text))


def core_of(mode: str = 'lockstep', steps: int = 1, **settings) -> tuple[SimulatorCore, FakeNode]:
    """Return a started core of ``mode`` flying plan 'p1' and its fake node."""
    node = FakeNode()
    core = SimulatorCore(UNITS, NAMES, SimulatorSettings(mode=mode, hold_steps=steps,
                                                         **settings), node, node.now_ns,
                         node.monotonic)
    node.core = core
    core.take_plan(SimpleNamespace(plan_id='p1', members=NAMES, steps=UNITS.steps))
    assert core.wait_over([], 60.0)
    core.begin()
    return core, node


def velocity(i: int, step: int) -> np.ndarray:
    """Return member ``i``'s command for ``step`` [m/s; (3,)]: distinct for each."""
    return np.array([0.1 * (i + 1), 0.01 * step, 0.0])


def send(core: SimulatorCore, i: int, step: int, v: np.ndarray | None = None,
         frame: str = WORLD_FRAME) -> None:
    """Give member ``i``'s command stamped with ``step``'s stamp."""
    core.command(i, core.start_ns + UNITS.stamp_ns(step), frame,
                 velocity(i, step) if v is None else v)


def test_the_start_lockstep_at_start_time_realtime_start_lead_after_now():
    """Start rule: lockstep S = start_time on /clock; realtime S = now + start_lead."""
    core, node = core_of(start_time=2.5)
    assert core.start_ns == 2_500 * MS and node.starts == [2_500 * MS] and node.states == 1
    node = FakeNode()
    core = SimulatorCore(UNITS, NAMES, SimulatorSettings(mode='realtime', start_lead=0.75),
                         node, node.now_ns, node.monotonic)
    node.core = core
    node.t_ms = 4_321.0
    core.begin()
    assert core.start_ns == (4_321 + 750) * MS and node.starts == [core.start_ns]


def test_the_wait_restarts_with_progress_and_fails_after_start_timeout():
    """Wait rule: something coming in restarts the count; start_timeout without progress fails."""
    node = FakeNode()
    core = SimulatorCore(UNITS, NAMES, SimulatorSettings(), node, node.now_ns, node.monotonic)
    assert not core.wait_over(['a', 'b'], 3.0)
    node.t_ms += 2_500
    assert not core.wait_over(['b'], 3.0)        # a came in: the wait starts again
    node.t_ms += 3_000
    assert not core.wait_over(['b'], 3.0) and node.failures == []    # exactly 3 s
    node.t_ms += 1
    assert not core.wait_over(['b'], 3.0)
    assert len(node.failures) == 1 and 'still waiting for b' in node.failures[0]
    assert core.wait_over([], 3.0) and not core.started


def test_a_plan_for_another_team_is_refused_and_a_new_plan_keeps_the_start():
    """Plan rule: other members or steps refused; a new plan id mid-flight republishes S."""
    core, node = core_of(start_time=1.0)
    core.take_plan(SimpleNamespace(plan_id='p2', members=NAMES[:2], steps=UNITS.steps))
    core.take_plan(SimpleNamespace(plan_id='p3', members=NAMES, steps=UNITS.steps + 1))
    assert core.plan_id == 'p1' and [lv for lv, _ in node.lines].count('error') == 2
    core.take_plan(SimpleNamespace(plan_id='p1', members=NAMES, steps=UNITS.steps))
    assert node.starts == [1_000 * MS]
    core.take_plan(SimpleNamespace(plan_id='p4', members=NAMES, steps=UNITS.steps))
    assert core.plan_id == 'p4' and node.starts == [1_000 * MS, 1_000 * MS]


def test_lockstep_integrates_a_step_once_every_members_command_is_in():
    """Lockstep gate: all three of step k, first of each counts; stale and bad ones dropped."""
    core, node = core_of()
    send(core, 0, 0)
    send(core, 0, 0, np.array([9.0, 9.0, 0.0]))       # a repeat: the first counts
    send(core, 1, 1)                                  # stale: step 1 while at 0
    send(core, 1, 0, frame='map')
    send(core, 1, 0, np.array([np.nan, 0.0, 0.0]))
    assert node.advanced == [] and core.counts == {'stale_commands': 1, 'bad_commands': 2}
    send(core, 2, 0)
    assert node.advanced == []
    send(core, 1, 0)
    assert len(node.advanced) == 1 and core.step == 1
    expected = np.concatenate([UNITS.control_of(velocity(i, 0)) for i in range(3)])
    assert np.array_equal(node.advanced[0], expected)
    for step in range(1, UNITS.steps):
        for i in (2, 0, 1):
            send(core, i, step)
    assert core.step == UNITS.steps and core.finished and len(node.advanced) == UNITS.steps
    send(core, 0, UNITS.steps)
    assert len(node.advanced) == UNITS.steps      # nothing after the end


def test_lockstep_resends_the_poses_then_stops_after_stall_timeout():
    """Stall rule: the poses again every resend_period while one is missing; fail after."""
    core, node = core_of()
    send(core, 0, 0)
    send(core, 2, 0)
    states = node.states
    node.t_ms += 499
    core.check_stall(0.5, 3.0)
    assert node.states == states and core.counts['resends'] == 0
    node.t_ms += 1
    core.check_stall(0.5, 3.0)
    assert node.states == states + 1 and core.counts['resends'] == 1
    node.t_ms += 2_500
    core.check_stall(0.5, 3.0)
    assert node.failures == []                    # 3.0 s idle: not more than the timeout
    node.t_ms += 1
    core.check_stall(0.5, 3.0)
    assert node.failures == ['no command from uav2 for step 0 in 3 s: stopping the flight']


def realtime_core(steps: int = 2) -> tuple[SimulatorCore, FakeNode]:
    """Return a realtime core with start_lead 1 s whose members all answered step 0."""
    core, node = core_of('realtime', steps=steps, start_lead=1.0)
    for i in range(3):
        assert node.arms == 0
        send(core, i, 0)
    assert node.arms == 1 and core.tick_armed
    node.t_ms = core.start_ns / MS - 1
    assert not core.start_ticks()
    node.t_ms += 1
    assert core.start_ticks() and core.ticking
    return core, node


def test_realtime_ticks_are_armed_by_step_0_answers_before_s_and_a_late_one_moves_s():
    """Start rule (realtime): every step-0 answer before S arms the ticks; after S, S moves."""
    core, node = core_of('realtime', start_lead=1.0)
    first = core.start_ns
    send(core, 0, 0)
    send(core, 1, 0)
    node.t_ms = first / MS          # the third answers at S: too late
    send(core, 2, 0)
    assert node.arms == 0 and core.start_ns == first + 1_000 * MS
    assert node.starts == [first, core.start_ns] and node.states == 2
    assert not core.held.answered()          # the answers before are forgotten
    for i in range(3):
        send(core, i, 0)
    assert node.arms == 1
    core.check_stall(0.0, 0.0)
    assert node.failures == []               # armed: no stall rule any more


def test_realtime_flies_a_command_at_most_its_hold_and_counts_missed_deadlines():
    """Tick rule: hold_steps 2, a member that stops answering flies 2 steps, then zero."""
    core, node = realtime_core(steps=2)
    for step in range(5):
        node.t_ms += PERIOD_MS
        for i in (0, 1):
            send(core, i, step)
        if step == 0:
            send(core, 2, 0, velocity(2, 0))
        core.tick()
    flown = np.array(node.advanced).reshape(5, 3, 2)
    assert np.array_equal(flown[:2, 2], np.tile(UNITS.control_of(velocity(2, 0)), (2, 1)))
    assert np.all(flown[2:, 2] == 0.0)       # zero after its hold of two steps
    assert np.array_equal(flown[:, 0], [UNITS.control_of(velocity(0, k)) for k in range(5)])
    assert core.counts['missed_deadlines'] == 4 and core.late_members == {'uav3': 4}
    assert core.counts['zero_commands'] == 3 and core.counts['late_ticks'] == 0


@pytest.mark.parametrize('steps', [1, 2, 3])
def test_a_members_last_command_flies_exactly_its_hold_then_zero_to_the_end(steps):
    """
    Tick rule over a whole flight: uav2 stops answering after step 8.

    Its last command flies exactly ``steps`` steps (command_timeout in whole periods, from
    the step it first flew), consecutive, then zero velocity to the end; the others'
    commands fly one step each, never a zero (the realtime flight this replaces, on a
    fake clock).
    """
    core, node = realtime_core(steps=steps)
    last = 8
    while not core.finished:
        node.t_ms += PERIOD_MS
        for i in range(3):
            if i != 1 or core.step <= last:
                send(core, i, core.step, np.array([(core.step + 1) * 1e-3, float(i), 0.0]))
        core.tick()
    U = np.array(node.advanced).reshape(UNITS.steps, 3, 2)
    unit = UNITS.control_of(np.array([1e-3, 0.0, 0.0]))[0]       # 1 mm/s in plan units
    flown = np.round(U[:, :, 0] / unit).astype(int) - 1      # the step each command answers
    zero = np.all(U[:, 1] == 0.0, axis=1)
    held = np.flatnonzero(~zero & (flown[:, 1] == last))
    assert held.tolist() == list(range(last, last + steps))
    assert np.all(zero[last + steps:]) and not np.any(zero[:last + steps])
    for i in (0, 2):
        assert flown[:, i].tolist() == list(range(UNITS.steps))
    assert core.late_members == {'uav2': UNITS.steps - 1 - last}


def test_a_tick_later_than_late_tick_periods_is_late_and_latency_is_the_first_answer():
    """Late-tick rule and the latency: poses out → each member's first newer answer."""
    core, node = realtime_core()
    node.t_ms += LATE_TICK * PERIOD_MS
    core.tick()                              # exactly 1.5 periods: on time
    assert core.counts['late_ticks'] == 0 and core.step == 1
    node.t_ms += 12
    send(core, 0, 1)
    node.t_ms += 3
    send(core, 0, 1)                         # a second answer: not a new latency
    send(core, 1, 1)
    assert core.latency == pytest.approx([0.012, 0.015], abs=1e-9)
    node.t_ms += LATE_TICK * PERIOD_MS + 1 - 15
    core.tick()
    assert core.counts['late_ticks'] == 1


def test_the_hold_is_whole_steps_at_least_one_and_realtime_needs_a_period():
    """command_timeout T, period h: floor(T/h) steps, ≥ 1; realtime refuses T < h."""
    assert hold_steps('realtime', 1.0, 0.5) == 2
    assert hold_steps('realtime', 0.99, 0.5) == 1
    assert hold_steps('realtime', 0.7, 0.1) == 7          # 0.7 / 0.1 = 6.999…: to rounding
    assert hold_steps('lockstep', 0.1, 0.5) == 1
    for bad in (0.49, float('nan')):
        with pytest.raises(ValueError, match='command_timeout must be at least one control'):
            hold_steps('realtime', bad, 0.5)


def test_the_status_warns_on_missed_deadlines_and_errs_once_failed():
    """Status: the counters, latency statistics [ms], level warn/error, the problems."""
    core, node = realtime_core()
    watch = SimpleNamespace(min_distance=0.2, max_containment=0.9)
    level, message, values = simulator_status(core, watch, 0.1, failed=False)
    assert (level, message) == ('ok', 'flying') and 'latency_ms.median' not in values
    node.t_ms += PERIOD_MS
    core.tick()                               # nobody answered step 1 yet: missed
    node.t_ms += PERIOD_MS
    core.tick()
    core.latency += [0.010, 0.030]
    level, message, values = simulator_status(core, watch, 0.25, failed=False)
    assert level == 'warn' and message == 'flying; separation below gamma; missed deadlines'
    assert values['missed_deadlines'] == 3 and values['missed_deadlines.uav1'] == 1
    assert values['latency_ms.median'] == pytest.approx(20.0)
    assert values['latency_ms.max'] == pytest.approx(30.0) and values['latency.samples'] == 2
    assert simulator_status(core, watch, 0.1, failed=True)[0] == 'error'
