"""
The controller's core (team_control/control) on a fake clock, in milliseconds: no DDS.

paper_fig1 at 20 steps: a control period of 0.05 plan time × time_scale 10 = 500 ms. The
rules checked (control/core.py module docstring): nothing before the start, poses
that overtake the start replayed; realtime: a pose in step k commands step k, the timer
commands a step no pose triggered half a period after its stamp and not before, a member
without a pose for lost_timeout is lost (its own controller commands zero), after the
horizon zero once per period; /team/stopped: zero at once and for good; the pose age the
filter gets is each pose's age at the command, at least the bound; lockstep: step k once
every member's pose of step k is in, the same bytes again when asked again.
"""

from __future__ import annotations

import numpy as np
import pytest
from support.scenario_files import scenario_copy
from team_control.contract import cdr
from team_control.contract.names import WORLD_FRAME
from team_control.control.core import ControllerCore
from team_control.control.settings import ControllerSettings
from team_control.control.step_clock import FALLBACK_AFTER
from team_control.numerics.plan import make_plan
from team_control.ros.plan_codec import decode_gains, decode_tube, encode_gains, encode_tube
from team_control.scenario_loader import load_scenario

MS = 1_000_000
"""Nanoseconds in a millisecond."""

START_MS = 10_000
"""The flight start S on the fake clock."""


class FakeNode:
    """The core's Outputs and clock: records what it sends, time moves when told (ms)."""

    def __init__(self) -> None:
        """Start at t = 0 with nothing sent."""
        self.t_ns = 0
        self.sent: list[tuple[int, np.ndarray]] = []
        self.repeats: list[object] = []
        self.statuses = 0
        self.lines: list[tuple[str, str]] = []

    def at(self, ms: float) -> None:
        """Move the clock to ``ms`` milliseconds."""
        self.t_ns = int(round(ms * MS))

    def now_ns(self) -> int:
        """Return the fake clock."""
        return self.t_ns

    def send(self, stamp_ns: int, velocity: np.ndarray) -> object:
        """Record a command; return its index as what was sent."""
        self.sent.append((stamp_ns, np.array(velocity, dtype=float)))
        return len(self.sent) - 1

    def repeat(self, sent: object) -> None:
        """Record a command sent again."""
        self.repeats.append(sent)

    def nominal(self, stamp_ns: int, velocity: np.ndarray) -> None:
        """Ignore the LQ command of a filtered step."""

    def log(self, level: str, text: str) -> None:
        """Record a log line."""
        self.lines.append((level, text))

    def status(self) -> None:
        """Count a status published."""
        self.statuses += 1


@pytest.fixture(scope='module')
def plans(tmp_path_factory):
    """Return (plan without the filter, plan with it) of paper_fig1 at 20 steps."""
    out = []
    for safety in ({'filter': 'none'}, None):
        directory = tmp_path_factory.mktemp('plan')
        out.append(make_plan(load_scenario(scenario_copy(directory, 'paper_fig1.yaml', steps=20,
                                                         safety=safety))))
    return tuple(out)


def core_of(plan, lockstep=False, **settings) -> tuple[ControllerCore, FakeNode]:
    """Return a core of member 0 holding ``plan`` (and its tube), and its fake node."""
    node = FakeNode()
    core = ControllerCore(ControllerSettings(member=plan.scenario.names[0], lockstep=lockstep,
                                             **settings), node, node.now_ns)
    core.take_plan(decode_gains(encode_gains(plan, 0)))
    core.take_tube(decode_tube(encode_tube(plan)))
    assert core.ready
    return core, node


def period_ms(core) -> float:
    """Return the control period in ms."""
    return core.units.period_ns / MS


STARTS = np.array([[-1.0, 0.2], [0.0, -0.9], [1.1, 0.3]])
"""The positions the poses carry (plan units; three members, as paper_fig1)."""


def pose_all(core, ms: float, skip: tuple[int, ...] = ()) -> None:
    """Give every member's position (STARTS) stamped ``ms`` (but those in ``skip``)."""
    assert len(core.book.roster) == len(STARTS)
    for i, name in enumerate(core.book.roster):
        if i not in skip:
            core.pose(core.held, name, int(round(ms * MS)), STARTS[i])


def stamp_ms(core, step: int) -> float:
    """Return step ``step``'s stamp S + τ_k in ms."""
    return START_MS + core.units.stamp_ns(step) / MS


def test_nothing_is_commanded_before_the_start_and_early_poses_are_replayed(plans):
    """Poses before /team/flight_start command nothing; once it comes, step 0 is commanded."""
    core, node = core_of(plans[0])
    node.at(START_MS - 5)
    pose_all(core, START_MS + 1)        # stamped in step 0, delivered before the start
    core.tick()
    assert node.sent == [] and core.commands == 0
    core.offer_start('another plan', START_MS * MS)
    assert node.sent == [] and core.dropped['other_plan_start'] == 1
    core.offer_start(core.plan_id, START_MS * MS)
    assert core.commands == 1 and node.sent[0][0] == START_MS * MS
    u = core.plan.gains.command(0, STARTS.ravel())      # the LQ command ū_0 (no filter)
    assert np.array_equal(node.sent[0][1], core.units.velocity(u)) and np.any(u != 0.0)


def test_a_pose_in_a_step_commands_it_at_once_and_the_timer_half_a_period_after(plans):
    """Realtime tick rule: step k without a pose goes out FALLBACK_AFTER periods after S + τ_k."""
    core, node = core_of(plans[0])
    core.offer_start(core.plan_id, START_MS * MS)
    node.at(START_MS + 1)
    pose_all(core, START_MS + 1)
    assert core.last_step == 0 and len(node.sent) == 1
    p = period_ms(core)
    late = stamp_ms(core, 1) + FALLBACK_AFTER * p
    for ms in np.arange(stamp_ms(core, 1), late - 1, p / 4):      # the timer's ticks before
        node.at(ms)
        core.tick()
    node.at(late - 1)
    core.tick()
    assert core.last_step == 0 and len(node.sent) == 1
    node.at(late)
    core.tick()
    assert core.last_step == 1 and node.sent[-1][0] == int(round(stamp_ms(core, 1) * MS))
    node.at(late + p / 4)
    core.tick()
    assert len(node.sent) == 2          # once per step
    node.at(stamp_ms(core, 2) + 3)       # a pose in step 2 commands it at once
    pose_all(core, stamp_ms(core, 2) + 3)
    assert core.last_step == 2 and len(node.sent) == 3


def test_a_member_without_a_pose_for_lost_timeout_is_lost(plans):
    """Lost rule: the own member lost commands zero; a new pose brings it back."""
    core, node = core_of(plans[0], lost_timeout=0.8)
    core.offer_start(core.plan_id, START_MS * MS)
    node.at(START_MS + 1)
    pose_all(core, START_MS + 1)
    core.tick()
    assert not core.lost.any()
    node.at(START_MS + 1 + 800)          # exactly lost_timeout old: not yet
    core.watch_lost(node.now_ns())
    assert not core.lost.any()
    node.at(START_MS + 1 + 801)
    core.watch_lost(node.now_ns())
    assert core.lost.all()
    assert any(level == 'warning' and 'lost' in text for level, text in node.lines)
    node.at(stamp_ms(core, 3) + FALLBACK_AFTER * period_ms(core))
    core.tick()
    assert core.last_step == 3 and np.all(node.sent[-1][1] == 0.0)     # own member lost
    node.at(stamp_ms(core, 4) + 2)
    pose_all(core, stamp_ms(core, 4) + 2)     # commands step 4 while still marked lost
    assert core.last_step == 4 and np.all(node.sent[-1][1] == 0.0)
    core.watch_lost(node.now_ns())
    assert not core.lost.any()
    assert any(level == 'info' and 'tracked again' in text for level, text in node.lines)
    node.at(stamp_ms(core, 5) + 2)
    pose_all(core, stamp_ms(core, 5) + 2)
    u = core.units.velocity(core.plan.gains.command(5, STARTS.ravel()))
    assert core.last_step == 5 and np.array_equal(node.sent[-1][1], u)


def test_the_lost_watch_looks_once_per_period(plans):
    """The timer looks for lost members at most once per control period."""
    core, node = core_of(plans[0], lost_timeout=0.1)
    core.offer_start(core.plan_id, START_MS * MS)
    node.at(START_MS + 1)
    pose_all(core, START_MS + 1)
    node.at(START_MS + 50)
    core.tick()                          # looks: 49 ms old, tracked
    node.at(START_MS + 150)
    core.tick()                          # 149 ms old, but < one period since the last look
    assert not core.lost.any()
    node.at(START_MS + 50 + period_ms(core))
    core.tick()
    assert core.lost.all()


def test_after_the_horizon_the_controller_hovers_once_per_period(plans):
    """Hover rule: zero velocity stamped with each step past N, once per control period."""
    core, node = core_of(plans[0])
    core.offer_start(core.plan_id, START_MS * MS)
    N = core.units.steps
    p = period_ms(core)
    node.at(START_MS + 1)
    pose_all(core, START_MS + 1)
    for ms in np.arange(START_MS, stamp_ms(core, N + 3), p / 4):
        node.at(ms)
        core.tick()
    assert core.last_step == N - 1 and core.final_commanded
    hovers = [(stamp, v) for stamp, v in node.sent if stamp >= stamp_ms(core, N) * MS - 1]
    assert [stamp for stamp, _ in hovers] == [int(round(stamp_ms(core, k) * MS))
                                              for k in range(N, N + 3)]
    assert all(np.all(v == 0.0) for _, v in hovers) and core.hover_commands == 3
    assert core.hover_step == N + 2


def test_a_stop_commands_zero_at_once_and_for_good(plans):
    """Stop rule: zero at once (the running step's stamp), then zero once per period only."""
    core, node = core_of(plans[0])
    core.offer_start(core.plan_id, START_MS * MS)
    node.at(START_MS + 1)
    pose_all(core, START_MS + 1)
    p = period_ms(core)
    node.at(stamp_ms(core, 2) + 10)
    core.stop(core.plan_id)
    assert node.sent[-1][0] == int(round(stamp_ms(core, 2) * MS))
    assert np.all(node.sent[-1][1] == 0.0)
    before = len(node.sent)
    for ms in np.arange(stamp_ms(core, 2) + 10 + p / 4, stamp_ms(core, 6), p / 4):
        node.at(ms)
        core.tick()
    after = node.sent[before:]
    periods = [int(round((stamp / MS - START_MS) / p)) for stamp, _ in after]
    assert periods == [2, 3, 4, 5]        # the timer: one zero per period, the step's stamp
    assert all(np.all(v == 0.0) for _, v in after) and core.hover_commands == 4
    node.at(stamp_ms(core, 6) + 1)
    pose_all(core, stamp_ms(core, 6) + 1)     # a pose still commands its step: zero
    assert core.last_step == 6 and np.all(node.sent[-1][1] == 0.0)


def test_the_filter_gets_each_poses_age_at_least_the_bound(plans):
    """Pose-age rule: realtime margin = max(age, pose_age_bound) / time_scale; lockstep: bound."""
    core, node = core_of(plans[1], pose_age_bound=0.2)
    core.offer_start(core.plan_id, START_MS * MS)
    for i, name in enumerate(core.book.roster):
        core.book.add(name, None, STARTS[i], int(round((START_MS + 100 * i) * MS)))
    node.at(START_MS + 500)
    scale = core.units.time_scale
    expected = np.maximum(np.array([0.5, 0.4, 0.3]), 0.2) / scale
    assert np.allclose(core.pose_margin(core.held), expected, rtol=0, atol=1e-12)
    node.at(START_MS + 250)
    assert np.allclose(core.pose_margin(core.held), np.array([0.25, 0.2, 0.2]) / scale,
                       rtol=0, atol=1e-12)
    lockstep, _ = core_of(plans[1], lockstep=True, pose_age_bound=0.2)
    assert lockstep.pose_margin(lockstep.held) == pytest.approx(0.2 / scale, rel=1e-15)


def test_lockstep_commands_a_step_once_all_poses_are_in_and_resends_it(plans):
    """Lockstep: step k once every member's pose of step k is in; asked again, sent again."""
    core, node = core_of(plans[0], lockstep=True)
    core.offer_start(core.plan_id, START_MS * MS)
    pose_all(core, stamp_ms(core, 0), skip=(2,))
    assert core.commands == 0
    core.pose(core.held, core.book.roster[2], int(round(stamp_ms(core, 0) * MS)), STARTS[2])
    assert core.commands == 1 and node.repeats == []
    pose_all(core, stamp_ms(core, 0))       # the simulator asked again
    assert core.commands == 1 and node.repeats == [0, 0, 0]
    core.pose(core.held, core.book.roster[0],
              int(round((START_MS - 10 * period_ms(core)) * MS)), STARTS[0])
    assert core.dropped['outside_horizon'] == 1


def test_bad_messages_are_dropped_counted_and_never_used(plans):
    """Checks of the decoded messages: frame, finite, roster size; each counted, none used."""
    core, node = core_of(plans[0])
    core.offer_start(core.plan_id, START_MS * MS)
    node.at(START_MS + 1)
    stamp = int(round((START_MS + 1) * MS))
    metres = core.units.metres(STARTS)
    other = cdr.pose_stamped(stamp, 'map', metres[0])
    core.member_pose(core.book.roster[0], other)
    core.member_pose(core.book.roster[0], other)
    assert core.dropped['wrong_frame'] == 2
    assert [text for _, text in node.lines].count(next(
        text for _, text in node.lines if 'pose_frame' in text)) == 1       # said once
    nan = metres[0].copy()
    nan[1] = np.nan
    core.member_pose(core.book.roster[0], cdr.pose_stamped(stamp, WORLD_FRAME, nan))
    assert core.dropped['not_finite'] == 1
    core.team_poses(stamp, 'map', metres)
    core.team_poses(stamp, WORLD_FRAME, metres[:2])
    bad = metres.copy()
    bad[2, 0] = np.inf
    core.team_poses(stamp, WORLD_FRAME, bad)
    core.member_velocity(core.book.roster[0], stamp, 'map', np.zeros(3))
    core.member_velocity(core.book.roster[0], stamp, WORLD_FRAME, np.array([0, np.nan, 0]))
    assert (core.dropped['wrong_frame'], core.dropped['unknown_member'],
            core.dropped['not_finite']) == (4, 1, 3)
    assert core.book.newest() is None and node.sent == []      # nothing got in
    for i, name in enumerate(core.book.roster):                # good ones command step 0
        core.member_pose(name, cdr.pose_stamped(stamp, WORLD_FRAME, metres[i]))
    assert core.last_step == 0 and len(node.sent) == 1


def test_a_plan_is_taken_once_per_plan_id_and_only_the_own_members(plans):
    """takes(): the own member's gains of a new plan id; the timer only in realtime."""
    core, node = core_of(plans[0])
    same = decode_gains(encode_gains(plans[0], 0))
    assert not core.takes(same) and not core.take_plan(same)
    other_member = decode_gains(encode_gains(plans[1], 1))     # a new plan, not mine
    assert not core.takes(other_member) and not core.take_plan(other_member)
    assert core.dropped['bad_plan'] == 1
    new = decode_gains(encode_gains(plans[1], 0))
    assert core.takes(new) and core.take_plan(new)
    assert core.tick_period_s(new) == pytest.approx(core.units.period_ns / 1e9 / 4, rel=1e-15)
    lockstep, _ = core_of(plans[0], lockstep=True)
    assert lockstep.tick_period_s(new) is None


def test_the_hold_the_rows_allow_for(plans):
    """Hold rule (§6): without a filter one period in lockstep, 0 in realtime; else the seat's."""
    realtime, _ = core_of(plans[0])
    lockstep, _ = core_of(plans[0], lockstep=True)
    assert realtime.seat is None and realtime.hold() == 0.0
    assert lockstep.hold() == lockstep.units.dt
    filtered, _ = core_of(plans[1], command_timeout=3 * plans[1].scenario.flight.time_scale
                          * plans[1].scenario.horizon.dt)
    assert filtered.seat is not None
    assert filtered.hold() == pytest.approx(3 * filtered.units.dt, rel=1e-12)
    filtered_lockstep, _ = core_of(plans[1], lockstep=True)
    assert filtered_lockstep.hold() == filtered_lockstep.units.dt


def test_without_pose_age_bound_realtime_allows_one_period_lockstep_none(plans):
    """
    Default age bound: realtime one control period (margins at least it), lockstep 0.

    (A realtime filter's lead points replace it by the vehicles' age floor, control/decision.py.)
    """
    core, node = core_of(plans[0])
    assert core.age_bound_s == pytest.approx(core.units.period_ns / 1e9, rel=1e-15)
    core.offer_start(core.plan_id, START_MS * MS)
    for i, name in enumerate(core.book.roster):
        core.book.add(name, None, STARTS[i], int(round((START_MS + 300 * i) * MS)))
    node.at(START_MS + 1000)          # ages 1.0, 0.7, 0.4 s; the period 0.5 s
    assert np.allclose(core.pose_margin(core.held), np.array([1.0, 0.7, 0.5])
                       / core.units.time_scale, rtol=0, atol=1e-12)
    lockstep, _ = core_of(plans[0], lockstep=True)
    assert lockstep.age_bound_s == 0.0 and lockstep.pose_margin(lockstep.held) == 0.0
