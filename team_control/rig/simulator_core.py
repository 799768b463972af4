"""
The simulator's state machine without ROS: the start, the step gate, the held commands, the stall.

The node (ros/simulator_node.py) decodes the commands into calls of :class:`SimulatorCore`,
integrates and publishes what it is told through :class:`Outputs`; a test drives it on a
fake clock. Two clocks: ``now_ns``, the node's ROS time (the flight's stamps), and
``monotonic``, seconds of the steady clock (timeouts, latencies, late ticks). The rules:

* **Plan.** The plan id of /team/tube (a plan for other members or another number of
  steps is refused); a new plan mid-flight gets the same start, published again.
* **Wait.** The flight starts once nothing it waits for is missing (the node lists
  what: plan, controllers, subscribers); whatever comes in starts the wait again; after
  ``start_timeout`` seconds without progress it fails.
* **Start S.** Lockstep: S = ``start_time`` on /clock; realtime: S = now (ROS time) +
  ``start_lead``. A member whose step-0 command comes only after S moves the start: its
  held commands are forgotten and S is fixed again.
* **Lockstep gate.** Step k is integrated once every member's command stamped τ_k is in
  (a command for another step is stale, counted; the first of a member's counts); while
  one is missing the poses go out again every ``resend_period``, and after
  ``stall_timeout`` seconds without progress the flight fails.
* **Realtime ticks.** Once every member answered step 0 before S, one tick per control
  period from S: each member's newest command is flown at most ``command_timeout``
  (rig/held_commands.py, whole steps), then zero velocity; a member whose command for the
  step is not in missed its deadline (counted per member); a tick more than LATE_TICK
  periods after the one before is late. The pose → command latency is each member's first
  answer to a step after its poses went out.
* **Commands** in another frame than ``world`` or not finite are dropped (counted).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
import math
import time
from typing import Protocol

import numpy as np

from team_control.contract.names import WORLD_FRAME
from team_control.contract.plan_info import PlanInfo
from team_control.contract.units import Units
from team_control.rig.held_commands import HeldCommands
from team_control.rig.simulator_settings import LATE_TICK, PUBLISHED_KEPT, SimulatorSettings


class Outputs(Protocol):
    """What a simulator core asks of its node (or a test's fake)."""

    def advance(self, U: np.ndarray) -> None:
        """Integrate the current step with the commands U (m n,) and call :meth:`stepped`."""

    def publish_state(self) -> None:
        """Publish the poses and /clock of the current step (again)."""

    def publish_start(self) -> None:
        """Publish the flight start S of the plan in use on /team/flight_start."""

    def arm(self) -> None:
        """Realtime: start looking for the instant S (then :meth:`start_ticks`)."""

    def fail(self, reason: str) -> None:
        """Log ``reason``, publish the state failed and exit with status 1."""

    def log(self, level: str, text: str) -> None:
        """Log ``text`` at ``level`` ('info', 'warning' or 'error')."""


class SimulatorCore:
    """One flight's start, step gate and held commands (see the module docstring)."""

    def __init__(self, units: Units, names: Sequence[str], settings: SimulatorSettings,
                 out: Outputs, now_ns: Callable[[], int],
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        """Wait for the plan and the controllers of the members ``names``."""
        self.units = units
        self.names = tuple(names)
        self.settings = settings
        self.out = out
        self.now_ns = now_ns
        self.monotonic = monotonic
        self.period = units.period_ns / 1e9
        """One control period [s of flight time]."""
        self.plan_id: str | None = None
        self.step = 0
        """The step whose poses are out (the next to integrate)."""
        self.pending: dict[int, np.ndarray] = {}
        """Lockstep: the commands of the current step, by member."""
        self.held = HeldCommands(len(self.names), units.n, settings.hold_steps)
        """Realtime: each member's last command, flown at most command_timeout (whole steps)."""
        self.counts: Counter[str] = Counter()
        self.late_members: Counter[str] = Counter()
        self.latency: list[float] = []
        """Realtime: seconds from a step's poses to each member's first answer to it."""
        self.published_at: dict[int, float] = {}
        self.started = False
        self.start_ns = 0
        """The flight start S (ROS time, ns), once fixed."""
        self.ticking = False
        self.tick_armed = False
        self.finished = False
        self.started_wall = 0.0
        self.flying_from: float | None = None
        """When the (last) step-0 poses went out (``monotonic``)."""
        self.last_tick = 0.0
        self.last_progress = monotonic()
        self.waiting_since = monotonic()
        self.last_missing: set[str] | None = None

    # plan and start ----------------------------------------------------------------

    def take_plan(self, info: PlanInfo) -> None:
        """Take the plan id of /team/tube (see the module docstring: Plan)."""
        if info.members != self.names or info.steps != self.units.steps:
            self.out.log('error', f'/team/tube plan {info.plan_id} is for members '
                         f'{",".join(info.members)} and {info.steps} steps, this simulator '
                         f'flies {",".join(self.names)} and {self.units.steps}: not flying it')
            return
        if info.plan_id == self.plan_id:
            return
        self.plan_id = info.plan_id
        if self.started:
            self.out.log('info', f'new plan {info.plan_id}: same flight start')
            self.out.publish_start()

    def wait_over(self, missing: list[str], start_timeout: float) -> bool:
        """Return whether the flight can start: nothing ``missing`` (fails after the timeout)."""
        if not missing:
            return True
        now = self.monotonic()
        if self.last_missing is not None and self.last_missing - set(missing):
            self.waiting_since = now    # progress: something waited for came in
        self.last_missing = set(missing)
        if now - self.waiting_since > start_timeout:
            self.out.fail(f'giving up: nothing more came in {start_timeout:g} s '
                          f'(start_timeout): still waiting for {", ".join(missing)}')
        return False

    def begin(self) -> None:
        """Start the flight: fix S, publish step 0."""
        self.started = True
        self.started_wall = self.monotonic()
        self.fix_start()
        self.out.publish_state()

    def fix_start(self) -> None:
        """Fix the flight start S (module docstring: Start S) and publish it."""
        s = self.settings
        if s.realtime:
            self.start_ns = self.now_ns() + int(round(s.start_lead * 1e9))
        else:
            self.start_ns = int(round(s.start_time * 1e9))
        self.out.publish_start()
        self.out.log('info', f'flight starts ({s.mode}) at {self.start_ns / 1e9:.3f} s, '
                     f'plan {self.plan_id}')

    def arm_ticks(self) -> None:
        """
        Realtime: start the ticks at S once every member answered step 0.

        The first pose over a newly matched connection can take much longer than the next
        ones; waiting for one round of commands keeps that out of the flight (and out of
        its deadline and latency counts). A member that answers only after S moves the
        start: a new S, step 0 again.
        """
        if self.now_ns() >= self.start_ns:
            self.out.log('warning', 'a member answered step 0 after the flight start: '
                         'moving the start')
            self.held.reset()
            self.fix_start()
            self.out.publish_state()
            return
        self.tick_armed = True
        self.out.arm()

    def start_ticks(self) -> bool:
        """Realtime: at S, begin ticking; return whether S has come (else nothing yet)."""
        if self.now_ns() < self.start_ns:
            return False
        self.ticking = True
        self.started_wall = self.monotonic()
        self.last_tick = self.started_wall
        # the step-0 answers came before S (that is what armed the ticks): they are the
        # commands of the step that starts now, none of them flown yet
        self.held.begin()
        return True

    # commands ----------------------------------------------------------------------

    @property
    def listening(self) -> bool:
        """Return whether commands are taken now (started, not finished)."""
        return self.started and not self.finished

    def command(self, i: int, stamp_ns: int, frame: str, linear: np.ndarray) -> None:
        """
        Take member ``i``'s velocity command: linear (3,) m/s in ``frame``, stamped ``stamp_ns``.

        Lockstep: the step advances once every member's is in; realtime: it is held.
        """
        if not self.listening:
            return
        if frame != WORLD_FRAME or not all(map(math.isfinite, linear)):
            self.counts['bad_commands'] += 1
            return
        u = self.units.control_of(linear)
        step = self.units.step_of_ns(stamp_ns - self.start_ns)
        if self.settings.realtime:
            if self.ticking and self.held.is_new(i, step) and step in self.published_at:
                self.latency.append(self.monotonic() - self.published_at[step])
            if not self.held.take(i, u, step):
                return      # an older command overtaken by a newer one
            if not self.ticking and not self.tick_armed and self.held.answered():
                self.arm_ticks()
            return
        if step != self.step:
            self.counts['stale_commands'] += 1
            return
        self.pending.setdefault(i, u)
        if len(self.pending) == len(self.names):
            self.out.advance(np.concatenate([self.pending[j] for j in range(len(self.names))]))

    def check_stall(self, resend_period: float, stall_timeout: float) -> None:
        """
        Send the poses again while commands are missing; fail after ``stall_timeout``.

        Lockstep: at any step; realtime: until every member has answered step 0.
        """
        if self.finished or self.ticking or self.tick_armed:
            return
        idle = self.monotonic() - self.last_progress
        if idle < resend_period:
            return
        answered = ({j for j, held in enumerate(self.held.held) if held is not None}
                    if self.settings.realtime else set(self.pending))
        missing = [name for j, name in enumerate(self.names) if j not in answered]
        if idle > stall_timeout:
            self.out.fail(f'no command from {", ".join(missing)} for step {self.step} '
                          f'in {idle:.0f} s: stopping the flight')
            return
        self.counts['resends'] += 1
        self.out.publish_state()

    def tick(self) -> None:
        """Realtime: integrate one step with the held commands (zero when too old)."""
        if self.finished:
            return
        now = self.monotonic()
        if now - self.last_tick > LATE_TICK * self.period:
            self.counts['late_ticks'] += 1
        self.last_tick = now
        U, missed, zeroed = self.held.fly(self.step)
        # a member whose command for this step is not in missed its deadline: the last one
        # is held, or zero velocity once it has flown command_timeout
        for i in missed:
            self.counts['missed_deadlines'] += 1
            self.late_members[self.names[i]] += 1
        if zeroed:
            self.counts['zero_commands'] += zeroed
        self.out.advance(U)

    # steps -------------------------------------------------------------------------

    def stepped(self) -> None:
        """Note that the current step was integrated: the next one's poses go out now."""
        self.step += 1
        self.pending = {}
        self.last_progress = self.monotonic()

    def end(self) -> bool:
        """Return whether the flight is over now (the final step's poses are out)."""
        if not self.finished and self.step == self.units.steps:
            self.finished = True
            return True
        return False

    def published(self) -> None:
        """Note the instant the current step's poses went out (the latency's origin)."""
        now = self.published_at[self.step] = self.monotonic()
        if self.step == 0:
            self.flying_from = now    # the last step-0 publication counts
        self.published_at.pop(self.step - PUBLISHED_KEPT, None)

    def timings(self) -> tuple[float, float]:
        """Return (seconds flying since step 0 went out, seconds waited before it)."""
        now = self.monotonic()
        flying = 0.0 if self.flying_from is None else now - self.flying_from
        waited = (0.0 if self.flying_from is None or not self.started
                  else self.flying_from - self.started_wall)
        return flying, waited
