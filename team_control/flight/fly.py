"""
``team-control fly``: a whole flight, every node its own process, recorded into a bag.

    team-control fly config/paper_fig1.yaml -o runs/fig1 [--realtime] [--pose-source members]

The executables are the ones ``ros2 run team_control <exe>`` starts
(``<prefix of team_control in AMENT_PREFIX_PATH>/lib/team_control/<exe>``, so the
package must be built with colcon). Each runs in its own process group (session),
stdout and stderr to ``DIR/logs/<name>.log``, in this order:

1. ``flight_recorder``: records into ``DIR/bag``, exits by itself (status 0) once the
   final pose of every member is in the bag (``stop_at_end``);
2. ``ellipsoid_planner``: publishes the tube and the gains, latched;
3. one ``uav_controller`` per member (``controller_<member>``, namespace /<member>);
   with ``--compose``, one ``uav_controllers`` process hosting every member's controller
   node (ROS 2 composition: each node still its own subscriptions, u_i and publisher;
   :mod:`team_control.ros.controller_group`);
4. ``kinematic_simulator``, which waits by itself for every controller's command
   publisher and its word on /diagnostics that it holds the plan
   (``wait_for_controllers``), and for the recorder's word that it matched every
   publisher of the flight, before its first step.

Realtime and external flights give the simulator and every controller the same
``command_timeout`` (``--command-timeout S``, default HOLD_PERIODS control periods): the
longest a vehicle holds one command before it brakes by itself, which the controllers'
safety rows cover (docs/safety.md §6). With ``--external`` it must be the drivers' own.

All start at once (their imports and DDS discovery overlap). With ``--external`` fly's own
node then waits until every controller says on /diagnostics that it holds the plan.

fly follows the flight by messages only, never by log text: its own node
(:mod:`team_control.flight.link`) reads the controllers' /diagnostics, the simulator's
/team/flight_status (progress, the end, a failure's reason) and /team/flight_start.
``--log-level LEVEL`` is passed to every node (``fatal`` silences them).

``DIR/logs/pids.json`` lists the process ids (each is also its process group id):
``{"fly": pid, "domain_id": id, "processes": {name: pid}}``, written once all are started.

The children get the parent's environment plus ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
and a free ``ROS_DOMAIN_ID`` (reserved with domain_coordinator for as long as the flight
runs) unless the environment sets them, ``AMENT_PREFIX_PATH`` including ``sys.prefix``,
``ROS_LOG_DIR=DIR/logs/ros`` (unless set) and the default console log format
(:mod:`team_control.flight.environment`).

End of a flight: when the recorder has exited 0, every other process gets SIGINT, then
SIGTERM after 5 s, then SIGKILL; no process group of the flight is left. Then the
outputs are written from the bag (:mod:`team_control.flight.outputs`).

**External** (``--external``, real UAVs: no simulator): the recorder (``poses:
members``, best effort, ``stop_at_end: false``), the planner and the controllers
(realtime on wall time, /<member>/pose best effort in ``--pose-frame``, zero velocity
before the start) start as above, each with the ``--remap`` rules (``-r`` of every
process, e.g. ``/uav1/pose:=/uav1/mavros/local_position/pose``). Then fly's own node
(:mod:`team_control.flight.link`) waits for a pose of every member, calls
/team/start with ``--start-now`` (else waits for somebody to call it), follows
/team/flight_start, and EXTERNAL_TAIL s after the horizon calls /team/stop (every
controller then commands zero velocity) and ends the flight: recorder first (the bag),
then the others. Ctrl-C calls /team/stop first, too. The bag is read as any other, its
off-grid poses resampled at the steps (:mod:`team_control.records.bag`). No timeout applies
before the start unless ``--timeout`` is given.

**Network hosts** (``--network hosts``, :mod:`team_control.flight.network_hosts`): every
controller, the planner, and the simulator with the recorder each run on a network host of
their own (a network namespace on a private bridge), started through ``ip netns exec`` with
a private /dev/shm and a UDP-only Fast DDS profile; fly's own node joins the simulator's
host (setns). In real time the controllers take the poses best effort. ``--loss``,
``--bandwidth`` and ``--blackout`` are applied on the UAV hosts' links; the namespaces are
deleted when the flight ends, whatever ends it. Refused with ``--compose``, ``--external``,
without root; ``--blackout`` needs ``--realtime``.

Failures stop every process: the planner's status 2 or 3 (bad or ill-posed scenario)
is passed on with its error line; a simulator that gives up (stall, start timeout), a
recorder that fails, or the overall timeout (default 10 × the flight time + 60 s) is
status 1. Ctrl-C (or SIGTERM) stops the
simulator, controllers and planner first, then asks the recorder to close the bag and
waits for it: the bag stays readable; the exit status is 130 (143 for SIGTERM). Every
wait acts on it at once, the start-up's too (the hosts' creation, each process' start,
the plan); a flight stopped before it started is torn down with START_GRACE graces (its
processes hold nothing to keep), and a second signal cuts the graces of any teardown.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

from team_control.contract.names import LINK_NODE
from team_control.errors import BadInput, FlightFailed, Interrupted
from team_control.flight.environment import (child_environment, executable_dir, PROFILE_VARIABLES,
                                             reserved_domain)
from team_control.flight.network_hosts import (Blackout, capable, Faults, NetworkHosts, PLAN_HOST,
                                               SIM_HOST)
from team_control.flight.outputs import write_outputs
from team_control.flight.processes import Child, last_error, START_GRACE, stop, STOP_GRACE
from team_control.flight.progress import Progress
from team_control.records.run_dir import BAG
from team_control.scenario import Scenario

RECORDER = 'flight_recorder'
PLANNER = 'ellipsoid_planner'
SIMULATOR = 'kinematic_simulator'
COMPOSED = 'uav_controllers'
"""``--compose``: the executable hosting every controller node in one process."""
LOGS = 'logs'
PIDS = 'pids.json'
NETWORK = 'network.json'

START_TIMEOUT = 60.0
"""Seconds to wait for every controller to take the plan."""

LOG_LEVELS = ('debug', 'info', 'warn', 'error', 'fatal')
"""``--log-level`` values (rcutils severities)."""

EXTERNAL_TAIL = 2.0
"""External flights: seconds of hover recorded after the horizon before fly stops the team."""

STOP_SETTLE = 0.5
"""Seconds after /team/stop before the processes stop (the zeros go out and are recorded)."""

RECORDER_GRACE = 30.0
"""Seconds the recorder may take after the simulator's end to see the final poses."""

RECORDER_CLOSE = 20.0
"""Seconds the recorder gets to close the bag after SIGINT."""

POLL = 0.1
"""Seconds between two looks at the processes and the simulator's log."""

LOCALHOST_PARTICIPANTS = 32
"""Participants that find each other on one host with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.

rmw_fastrtps announces a participant to the localhost ports of participant ids 0–31 only
(its UDP transport's maxInitialPeersRange, fixed at 32): two participants with higher ids
never discover each other. A flight of more processes starts the others first (see
:meth:`Flight.run`), so that they get the low ids and every controller finds them."""

HOLD_PERIODS = 3
"""``--command-timeout`` by default, in control periods: the longest one command is held
before the vehicle brakes (the simulator's, and what the controllers' safety rows allow
for, docs/safety.md §6). Three periods leave two for a late tick or an arrival jitter
before a vehicle brakes; each period more costs r·h twice in the rows' margin."""

FINAL_STATUS_WAIT = 2.0
"""Seconds fly waits, after the recorder is done, for the simulator's final status."""


@dataclass
class FlightOptions:
    """What ``team-control fly`` was asked to do."""

    scenario: str
    output: Path
    realtime: bool = False
    pose_source: str = 'team'
    timeout: float | None = None
    figures: bool = True
    external: bool = False
    """Real UAVs: no simulator (module docstring)."""
    start_now: bool = False
    """External: call /team/start once every member's pose is in."""
    pose_frame: str = 'world'
    log_level: str = ''
    """``--log-level`` of every node ('' : the ROS default, info)."""
    remaps: list[str] = field(default_factory=list)
    """``from:=to`` remapping rules given to every process (``-r``)."""
    compose: bool = False
    """Every controller node in one process (``uav_controllers``) instead of one each."""
    command_timeout: float | None = None
    """Seconds a vehicle holds one command at most (None: HOLD_PERIODS control periods):
    the simulator's ``command_timeout`` and every controller's (real UAVs: the driver's)."""
    network: str = ''
    """``hosts``: every UAV, the planner and the simulator on hosts of their own
    (:mod:`team_control.flight.network_hosts`); '' : all on this host, as ever."""
    loss: float = 0.0
    """``--network hosts``: share of the packets dropped on every UAV host's link."""
    blackouts: list[str] = field(default_factory=list)
    """``--network hosts``: MEMBER:START_S:DURATION_S windows of a host cut off."""
    bandwidth: str = ''
    """``--network hosts``: the rate of every UAV host's link (tc, e.g. ``2mbit``)."""

    @property
    def mode(self) -> str:
        """Return the flight's mode: the simulator's, or ``external``."""
        return 'external' if self.external else 'realtime' if self.realtime else 'lockstep'


class Flight:
    """The processes of one flight and their supervision (see the module docstring)."""

    network: NetworkHosts | None = None
    """``--network hosts``: the flight's hosts (None: every process on this host)."""
    signal: int | None = None
    """The first SIGINT or SIGTERM fly received (None: none yet)."""
    signals: int = 0
    """SIGINT and SIGTERM received so far."""

    def __init__(self, options: FlightOptions, scenario: Scenario, lib: Path,
                 env: dict[str, str], network: NetworkHosts | None = None) -> None:
        """Describe the processes; nothing starts yet."""
        self.options = options
        self.network = network
        if network is not None:
            env = network.environment(env)
        self.scenario = scenario
        self.env = env
        self.logs = options.output / LOGS
        hz = scenario.horizon
        self.flight_time = scenario.flight.time_scale * (hz.theta - hz.t0)   # scheduled, s
        assert scenario.source is not None    # a flown scenario is read from a file
        path = str(scenario.source.resolve())    # load_scenario resolved package:// paths
        mode = options.mode
        lockstep = 'false' if options.realtime or options.external else 'true'
        remaps = [part for rule in options.remaps for part in ('-r', rule)]

        def child(name: str, exe: str, *args: str, host: str = SIM_HOST, node: str = ''
                  ) -> Child:
            argv = [str(lib / exe), '--ros-args', *args, *remaps]
            if network is not None:
                argv = network.wrap(network.host(host), argv)
            return Child(name, argv, self.logs / f'{name}.log', node=node)

        if options.external:
            options.pose_source = 'members'

        # with /team/poses the recorder takes the positions from it, one message per step
        # instead of m; with --pose-source members it records every /<member>/pose
        member_poses = options.pose_source == 'members'
        # the simulator's poses are reliable (lockstep must not lose one); drivers' best effort
        pose_qos = 'sensor_data' if options.external else 'reliable'
        self.recorder = child(RECORDER, RECORDER, '-p', f'scenario:={path}', '-p',
                              f'output:={options.output.resolve() / BAG}', '-p', f'mode:={mode}',
                              '-p', f'stop_at_end:={str(not options.external).lower()}',
                              '-p', f"poses:={'members' if member_poses else 'team'}",
                              '-p', f'pose_qos:={pose_qos}')
        if options.realtime or options.external:
            # a real-time flight leaves CPU to spare: the recorder catches up in it, and
            # never delays a pose or a command (in lockstep every core is busy, and a
            # recorder left behind would lose samples). At SCHED_BATCH too: a recorder
            # thread woken by a command (every command wakes its Fast DDS thread) waits for
            # a free core or the tick instead of preempting the controllers (the command
            # latency it saves: bench/README.md, "Flights at scale, fifth pass"); it
            # keeps its nice-10 share of a busy machine (SCHED_IDLE would not)
            self.recorder.nice = 10
            self.recorder.batch = True
        self.planner = child(PLANNER, PLANNER, '-p', f'scenario:={path}', host=PLAN_HOST)
        level = ['--log-level', options.log_level] if options.log_level else []
        external = ['-p', 'hover_before_start:=true', '-p', f'pose_frame:={options.pose_frame}'
                    ] if options.external else []
        # on hosts of their own in real time the controllers take the poses best effort, as
        # from drivers: a lost pose is lost (its age grows), it never holds up the next one
        # (a reliable reader gets samples in order: one lost datagram delays all behind it)
        controller_qos = ('sensor_data' if network is not None and options.realtime
                          else pose_qos)
        period = scenario.flight.time_scale * hz.dt
        self.command_timeout = (HOLD_PERIODS * period if options.command_timeout is None
                                else options.command_timeout)
        timeout = ('-p', f'command_timeout:={self.command_timeout!r}')
        settings = ('-p', f'lockstep:={lockstep}', '-p', f'pose_source:={options.pose_source}',
                    '-p', f'pose_qos:={controller_qos}', *timeout, *external, *level)
        if options.compose:
            members = ', '.join(scenario.names)
            self.controllers = [child(COMPOSED, COMPOSED, '-p', f'members:=[{members}]',
                                      *settings)]
        else:
            self.controllers = [child(f'controller_{name}', 'uav_controller', '-r',
                                      f'__ns:=/{name}', '-p', f'member:={name}', *settings,
                                      host=name, node=f'/{name}/uav_controller')
                                for name in scenario.names]
        self.simulator: Child | None = None
        # fly's own --timeout bounds the start as well: the simulator then waits as long for
        # the team to come up (its own start_timeout, 60 s without progress, is too short
        # for 64 hosts on two cores)
        start_timeout = (('-p', f'start_timeout:={float(options.timeout)!r}')
                         if options.timeout is not None else ())
        if not options.external:
            self.simulator = child(SIMULATOR, SIMULATOR, '-p', f'scenario:={path}', '-p',
                                   f'mode:={mode}', '-p', f"wait_for_subscribers:=['{RECORDER}']",
                                   '-p', f"wait_for_status_readers:=['{LINK_NODE}']",
                                   '-p', f'wait_for_member_poses:={str(member_poses).lower()}',
                                   '-p', 'wait_for_controllers:=true', *timeout,
                                   *start_timeout, *level)
        self.children = [self.recorder, self.planner, *self.controllers,
                         *([self.simulator] if self.simulator else [])]
        if lockstep == 'true':
            # a lockstep flight is batch work: throughput, no deadline. Its processes take
            # turns at every step (poses, then commands), and a normal thread woken by a
            # message preempts the one running — the sender, mid-way through the step's
            # other messages. At SCHED_BATCH (processes.Child.prepare) the woken thread
            # waits for the tick instead: m = 16 lockstep here ran 12-15 % faster in both
            # deployments (bench/README). Real time keeps the normal policy: its latency
            # is what it is measured by.
            for process in self.children:
                process.batch = True
        for process in (self.recorder, self.planner):
            process.argv += level
        self.link: Any = None
        self.status: Any = None
        """The last /team/flight_status (a FlightStatus), once the simulator sent one."""
        self.start_ns: int | None = None
        self.signal = None
        self.signals = 0
        self.started = time.monotonic()
        self.progress: Progress | None = None

    # processes ---------------------------------------------------------------------

    def start(self, child: Child) -> None:
        """Start ``child`` in its own session, output to its log file."""
        prepare = child.prepare if child.nice or child.batch else None
        with open(child.log, 'wb') as log:
            child.popen = subprocess.Popen(child.argv, stdin=subprocess.DEVNULL, stdout=log,
                                           stderr=subprocess.STDOUT, env=self.env,
                                           start_new_session=True, preexec_fn=prepare)

    def write_pids(self) -> None:
        """Write DIR/logs/pids.json (the module docstring says what it holds)."""
        pids = {'fly': os.getpid(), 'domain_id': self.env.get('ROS_DOMAIN_ID'),
                'processes': {c.name: c.pid for c in self.children if c.popen is not None}}
        (self.logs / PIDS).write_text(json.dumps(pids, indent=2) + '\n')

    def on_signal(self, signum: int, frame: object) -> None:
        """Note SIGINT/SIGTERM (the first one); every wait acts on it (:meth:`interrupted`)."""
        if self.signal is None:
            self.signal = signum
        self.signals += 1

    def interrupted(self) -> None:
        """Raise Interrupted once a SIGINT or SIGTERM came (fly then tears the flight down)."""
        if self.signal is not None:
            raise Interrupted(self.signal)

    def check(self, deadline: float) -> None:
        """Raise when the flight cannot go on: a signal, the timeout, a failed process."""
        self.interrupted()
        if time.monotonic() > deadline:
            raise FlightFailed(f'the flight did not end within --timeout '
                               f'{self.options.timeout:g} s (logs in {self.logs})')
        status = self.planner.popen.poll() if self.planner.popen else None
        if status is not None:
            line = last_error(self.planner.log) or f'exited with status {status}'
            raise FlightFailed(f'{PLANNER}: {line}', status if status in (2, 3) else 1)
        status = self.recorder.process.poll()
        if status is not None and status != 0:
            line = last_error(self.recorder.log) or ''
            raise FlightFailed(f'{RECORDER} failed (status {status}): {line}')
        if self.simulator is not None and self.simulator.popen is not None:
            status = self.simulator.popen.poll()
            if status is not None and status != 0:
                said = self.link.flight_status() if self.link is not None else None
                line = (said.reason if said is not None and said.state == 'failed'
                        else last_error(self.simulator.log) or '')
                raise FlightFailed(f'{SIMULATOR} failed (status {status}): {line}')

    def open_link(self) -> None:
        """Start fly's own node (:mod:`team_control.flight.link`) in the flight's domain."""
        from team_control.flight.link import FlightLink

        domain = int(self.env.get('ROS_DOMAIN_ID', '0') or 0)
        if self.network is None:
            os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                  self.env['ROS_AUTOMATIC_DISCOVERY_RANGE'])
            self.link = FlightLink(self.scenario.names, domain, self.options.remaps,
                                   watch_poses=self.options.external)
            return
        # on the simulator's host, with its profile (the middleware reads it at its first
        # participant: fly's node is this process' only one)
        network = self.network
        os.environ.update(network.environment({}))
        os.environ.pop('ROS_LOCALHOST_ONLY', None)
        profile = str(network.profile(network.host(SIM_HOST)))
        for name in PROFILE_VARIABLES:
            os.environ[name] = profile
        with network.entered(SIM_HOST):
            self.link = FlightLink(self.scenario.names, domain, self.options.remaps,
                                   watch_poses=self.options.external)
        link = self.link
        network.follow(link.flight_start, link.now_ns)

    def late_starters(self) -> list[Child]:
        """
        Return the processes to start once the others are discovered (none, mostly).

        - ``--network hosts``: the planner, once every other host's process is seen by
          fly's node. The UAVs' computers are up before the ground station plans, as in
          the field; the plan then goes out over links whose discovery is done, and the
          planner computes on a machine no longer busy starting the team (the rehearsal
          runs every host on the same cores; docs/ros-graph.md "Rehearsing on a network").
        - More participants than LOCALHOST_PARTICIPANTS (the processes and fly's own
          node) on one host: the controllers start after the recorder, the planner and
          the simulator are seen by fly's node: those then have participant ids below 32,
          which every controller announces itself to, whatever its own id.
        """
        if self.network is not None:
            return [self.planner]
        if len(self.children) + 1 <= LOCALHOST_PARTICIPANTS:
            return []
        return list(self.controllers)

    def wait_for_nodes(self, children: list[Child], deadline: float) -> None:
        """Wait until fly's node sees the nodes of ``children`` (their processes are up)."""
        if self.network is not None:
            print(f'fly: network hosts: the planner starts once the {len(children)} other '
                  'processes are up', flush=True)
        else:
            print(f'fly: {len(self.children) + 1} participants, more than the '
                  f'{LOCALHOST_PARTICIPANTS} that find each other on one host: the '
                  f'controllers start once {", ".join(c.name for c in children)} are up',
                  flush=True)
        names = {child.node_name for child in children}
        while names - self.link.full_node_names():
            self.check(deadline)
            time.sleep(POLL)

    @staticmethod
    def early_exit(child: Child) -> FlightFailed:
        """Return the failure of a controller that exited before the flight (its last error)."""
        return FlightFailed(f'{child.name} exited with status {child.process.returncode} before '
                            f'the flight: {last_error(child.log)}')

    def wait_for_controllers(self, deadline: float) -> None:
        """Wait until every controller says on /diagnostics that it holds the plan."""
        limit = min(deadline, time.monotonic() + START_TIMEOUT)
        while True:
            self.check(deadline)
            waiting = self.link.controllers_waiting()
            if not waiting:
                return
            for child in self.controllers:
                if child.process.poll() is not None:
                    raise self.early_exit(child)
            if time.monotonic() > limit:
                raise FlightFailed(f'the controllers of {", ".join(waiting)} did not take the '
                                   f'plan within {START_TIMEOUT:g} s (logs in {self.logs})')
            time.sleep(POLL)

    def supervise(self, deadline: float) -> None:
        """Follow /team/flight_status until the recorder has exited with status 0."""
        self.progress = Progress(self.scenario.horizon.steps)
        reported: set[str] = set()
        simulator_done: float | None = None
        try:
            while True:
                status = self.link.flight_status()
                if status is not None:
                    self.status = status
                    self.progress.step(status.step)
                self.check(deadline)
                if self.recorder.process.poll() == 0:
                    break
                if (simulator_done is None and self.simulator is not None    # simulated only
                        and self.simulator.process.poll() == 0):
                    simulator_done = time.monotonic()
                if simulator_done is not None and time.monotonic() - simulator_done > \
                        RECORDER_GRACE:
                    raise FlightFailed(f'{RECORDER} did not record the final poses within '
                                       f'{RECORDER_GRACE:g} s of the end of the flight')
                started = self.status is not None and self.status.state != 'waiting'
                for child in self.controllers:
                    if child.name not in reported and child.process.poll() is not None:
                        # a controller that failed (status > 0: a bad parameter, …) before
                        # the flight: the simulator would wait for it in vain. A signal is
                        # somebody stopping it; fly's view of the start may lag: go on
                        if not started and child.process.returncode > 0:
                            raise self.early_exit(child)
                        reported.add(child.name)
                        print(f'fly: warning: {child.name} exited with status '
                              f'{child.process.returncode} during the flight', file=sys.stderr)
                time.sleep(POLL)
            # the simulator's final status (latched) may reach fly's node just after the
            # recorder is done: wait a moment for it (metrics take the flight's timings)
            settle = time.monotonic() + FINAL_STATUS_WAIT
            while time.monotonic() < settle and self.signal is None:
                said = self.link.flight_status()
                if said is not None and said.state in ('done', 'failed'):
                    break
                time.sleep(0.02)
            self.status = self.link.flight_status() or self.status
            if self.status is not None:
                self.progress.step(self.status.step)    # the last step, shown
        finally:
            self.progress.close()

    def external_flight(self, deadline: float) -> None:
        """External: wait for the poses, start (``--start-now``), follow the flight, stop."""
        sc = self.scenario
        said: list[str] | None = None
        while self.link.missing_poses():
            self.check(deadline)
            missing = self.link.missing_poses()
            if missing != said:
                said = missing
                print(f'fly: waiting for the poses of {", ".join(missing)}', flush=True)
            time.sleep(POLL)
        print(f'fly: poses of every member are in ({", ".join(sc.names)})', flush=True)
        if not self.link.recorder_ready():
            print(f'fly: waiting for {RECORDER} to match every publisher', flush=True)
        while not self.link.recorder_ready():     # nothing of the flight may be lost
            self.check(deadline)
            time.sleep(POLL)
        if self.options.start_now:
            ok, message = self.link.call('start')
            if not ok:
                raise FlightFailed(f'/team/start: {message}')
            print(f'fly: /team/start: {message}', flush=True)
        else:
            print('fly: waiting for /team/start (ros2 service call /team/start '
                  'std_srvs/srv/Trigger)', flush=True)
        while self.link.flight_start() is None:
            self.check(deadline)
            time.sleep(POLL)
        _, self.start_ns = self.link.flight_start()
        period_ns = sc.flight.time_scale * sc.horizon.dt * 1e9
        end_ns = self.start_ns + int(round((self.flight_time + EXTERNAL_TAIL) * 1e9))
        if self.options.timeout is None or self.options.timeout == float('inf'):
            deadline = time.monotonic() + (end_ns - self.link.now_ns()) / 1e9 + 60.0
        self.progress = Progress(sc.horizon.steps)
        try:
            while self.link.now_ns() < end_ns:
                self.check(deadline)
                step = int((self.link.now_ns() - self.start_ns) // period_ns)
                if 0 < step <= sc.horizon.steps:
                    self.progress.step(step)
                time.sleep(POLL)
        finally:
            self.progress.close()
        ok, message = self.link.call('stop')
        print(f'fly: the horizon is over; /team/stop: {message}', flush=True)
        time.sleep(STOP_SETTLE)

    def stop_team(self) -> None:
        """External, on Ctrl-C: call /team/stop (zero velocity) before the processes go."""
        if self.link is None:
            return
        ok, message = self.link.call('stop', timeout=2.0)
        print(f'fly: /team/stop: {message}', file=sys.stderr, flush=True)
        time.sleep(STOP_SETTLE)

    def shutdown(self) -> None:
        """
        Stop everything: fly's node, the nodes that produce, then the recorder (it closes the bag).

        fly's own node goes first, while the others are still there: a participant that
        sees many others go away while it is destroyed is where Fast DDS can deadlock
        (:meth:`team_control.flight.link.FlightLink.close`, which bounds the wait). A
        flight stopped before it started (a signal during the start-up) has nothing to
        keep: every grace is START_GRACE. A signal during the teardown cuts the graces left.
        """
        began = self.flight_began()
        grace, close = (STOP_GRACE, RECORDER_CLOSE) if began else (START_GRACE, START_GRACE)
        signals = self.signals

        def hurry() -> bool:
            return self.signals > signals

        try:
            if began:
                self.close_link()
            else:           # its destruction could hold the GIL for minutes (FlightLink.abandon)
                self.abandon_link()
            if self.options.external:
                # the recorder first: it keeps the last zero commands; then the team
                stop([self.recorder], grace=close, hurry=hurry)
            stop(([self.simulator] if self.simulator else []) + self.controllers
                 + [self.planner], grace=grace, hurry=hurry)
        finally:
            stop([self.recorder], grace=close, hurry=hurry)

    def flight_began(self) -> bool:
        """Return whether the flight started (fly's node saw its start or a flying status)."""
        if self.start_ns is not None or (self.status is not None
                                         and self.status.state != 'waiting'):
            return True
        if self.link is None:
            return False
        status = self.link.flight_status()
        return self.link.flight_start() is not None or (status is not None
                                                        and status.state != 'waiting')

    def close_link(self) -> None:
        """Close fly's own node (once); say so if the middleware would not let it go."""
        from team_control.flight.link import CLOSE_TIMEOUT

        link, self.link = self.link, None
        if link is not None and not link.close():
            print(f"fly: warning: the middleware did not let fly's own node go within "
                  f'{CLOSE_TIMEOUT:g} s (a Fast DDS deadlock at shutdown): leaving without it',
                  file=sys.stderr)

    def abandon_link(self) -> None:
        """Leave fly's own node without destroying it (once; the process ends by os._exit)."""
        link, self.link = self.link, None
        if link is not None:
            link.abandon()

    def run(self) -> None:
        """Start the processes, supervise the flight, stop everything (even on errors)."""
        if self.options.timeout is None:
            self.options.timeout = (float('inf') if self.options.external
                                    else 10.0 * self.flight_time + 60.0)
        deadline = self.started + self.options.timeout
        handlers = {signum: signal.signal(signum, self.on_signal)
                    for signum in (signal.SIGINT, signal.SIGTERM)}
        try:
            if self.network is not None:
                self.network.create(self.interrupted)
                print(f'fly: network hosts: {len(self.network.hosts)} hosts on '
                      f'{self.network.subnet} (bridge namespace {self.network.bridge_ns}'
                      f'{self.network.discovery_said()})' + self.network_faults(), flush=True)
            # every process at once, discovery and imports overlapping (but the
            # controllers of a flight of more than 32 participants, and the planner on
            # network hosts: late_starters); fly's own node after them. The simulator
            # waits by itself for every controller's commands, the plan and the
            # recorder's handshake, and in real time for every member's answer to step 0
            # (the first steps are never flown without a plan)
            late = self.late_starters()
            for child in self.children:
                if child not in late:
                    self.interrupted()
                    self.start(child)
            self.interrupted()
            self.open_link()
            if late:
                self.wait_for_nodes([c for c in self.children if c not in late], deadline)
                for child in late:
                    self.interrupted()
                    self.start(child)
            self.write_pids()
            if self.options.external:
                self.wait_for_controllers(deadline)
                try:
                    self.external_flight(deadline)
                except Interrupted:
                    self.stop_team()
                    raise
                return
            # simulated: the simulator waits for the controllers itself (and says on
            # /team/flight_status why it gave up, if it does)
            self.supervise(deadline)
        finally:
            try:
                self.shutdown()
            finally:
                try:
                    if self.network is not None:
                        self.network.record(self.logs / NETWORK)
                        self.network.destroy()
                finally:
                    for signum, handler in handlers.items():
                        signal.signal(signum, handler)

    def network_faults(self) -> str:
        """Return the faults of ``--network hosts``, said in a few words ('' : none)."""
        if self.network is None:
            return ''
        faults = self.network.faults
        said = [f'loss {faults.loss:g}' if faults.loss else '',
                f'bandwidth {faults.bandwidth}' if faults.bandwidth else '',
                *[f'blackout {b.member} {b.start:g}-{b.start + b.duration:g} s'
                  for b in faults.blackouts]]
        return ''.join(f', {part}' for part in said if part)


def network_of(options: FlightOptions, scenario: Scenario) -> Faults | None:
    """
    Return the faults of ``--network hosts`` (None without it); BadInput on what cannot be.

    ``--compose`` is refused (one host per UAV is the point), and so is ``--external`` (real
    UAVs are on a real network). Lockstep is allowed (the same processes, reliable
    topics: loss and a thin link only slow it down), but not ``--blackout``: its window is
    in seconds of flight time, which only a real-time flight keeps to.
    """
    faults = Faults(options.loss, options.bandwidth,
                    tuple(Blackout.parse(text, scenario.names) for text in options.blackouts))
    if not options.network:
        if faults != Faults():
            raise BadInput('--loss, --blackout and --bandwidth need --network hosts')
        return None
    if options.network != 'hosts':
        raise BadInput(f'--network must be hosts, got {options.network!r}')
    if options.compose:
        raise BadInput('--compose and --network hosts exclude each other (one host per UAV '
                       'is the point)')
    if options.external:
        raise BadInput('--external and --network hosts exclude each other (real UAVs fly on '
                       'their real network)')
    if faults.blackouts and not options.realtime:
        raise BadInput('--blackout needs --realtime (its window is in seconds of flight '
                       'time, which a lockstep flight does not keep to)')
    faults.check()
    if not capable():
        raise BadInput('--network hosts needs root or CAP_NET_ADMIN and CAP_SYS_ADMIN (it '
                       'makes network namespaces): run it as root')
    return faults


def fly(options: FlightOptions) -> int:
    """Fly ``options.scenario`` (see the module docstring); return the exit status."""
    from team_control.scenario_loader import load_scenario

    scenario = load_scenario(options.scenario)
    mujoco = scenario.flight.backend == 'mujoco'
    if mujoco and scenario.safety.enabled and options.realtime:
        # its vehicle is derived from flight.quadrotor and tracked (docs/safety.md §6): the
        # controllers run the reference tracker in lockstep only (numerics/safety/lead_team.py)
        raise BadInput('flight.backend: mujoco flies the safety filter in lockstep only (the '
                       "controllers track each quadrotor's reference step by step); drop "
                       '--realtime')
    if not scenario.kinematic_vehicles and not mujoco and not options.external:
        # the kinematic simulator flies x' = u: lagging vehicles are real UAVs (--external)
        # or a simulate run (numerics/vehicle_loop.py)
        raise BadInput("vehicle: the kinematic simulator flies x' = u, not the vehicle this "
                       'block declares; fly it with --external (real UAVs, whose drivers '
                       'publish /<member>/velocity) or simulate it')
    if options.pose_source not in ('team', 'members'):
        raise BadInput(f'--pose-source must be team or members, got {options.pose_source!r}')
    if options.log_level and options.log_level not in LOG_LEVELS:
        raise BadInput(f'--log-level must be one of {", ".join(LOG_LEVELS)}, got '
                       f'{options.log_level!r}')
    if options.start_now and not options.external:
        raise BadInput('--start-now needs --external (a simulated flight starts by itself)')
    if options.external and options.realtime:
        raise BadInput('--realtime and --external exclude each other (an external flight '
                       'is real time)')
    bad = [rule for rule in options.remaps if ':=' not in rule]
    if bad:
        raise BadInput(f'--remap must be FROM:=TO, got {bad[0]!r}')
    if options.timeout is not None and not options.timeout > 0:
        raise BadInput(f'--timeout must be positive, got {options.timeout:g}')
    period = scenario.flight.time_scale * scenario.horizon.dt
    if options.command_timeout is not None and not (
            math.isfinite(options.command_timeout)
            and options.command_timeout >= period * (1.0 - 1e-9)):
        raise BadInput(f'--command-timeout must be at least one control period ({period:g} s), '
                       f'got {options.command_timeout:g}')
    network = network_of(options, scenario)
    bag = options.output / BAG
    if bag.exists():
        raise BadInput(f'{bag} exists already: choose another output directory')
    lib = executable_dir()
    logs = options.output / LOGS
    logs.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    team_poses = options.pose_source == 'team' and not options.external
    with reserved_domain() as domain:
        env = child_environment(domain, logs)
        hosts = (NetworkHosts(scenario.names, network, logs / 'network')
                 if network is not None else None)
        flight = Flight(options, scenario, lib, env, hosts)
        hz = scenario.horizon
        print(f'fly: {scenario.name}, {scenario.m} members, {hz.steps} steps of '
              f'{scenario.flight.time_scale * hz.dt:g} s, {options.mode}, poses from '
              f'{"/team/poses" if team_poses else "/<member>/pose"}, controllers '
              f'{"in one process" if options.compose else "one process each"}, '
              + (f'command timeout {flight.command_timeout:g} s, ' if options.mode != 'lockstep'
                 else '')
              + f'ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")}; logs in {logs}', flush=True)
        try:
            flight.run()
        except Interrupted as interrupt:
            print(f'fly: {interrupt}: stopped every process; the bag so far is in {bag}',
                  file=sys.stderr)
            return interrupt.status
        except FlightFailed as failure:
            print(f'team-control: error: {failure}', file=sys.stderr)
            print(f'fly: logs in {logs}', file=sys.stderr)
            return failure.status
    wall = time.monotonic() - start
    done = flight.status
    if done is not None and done.state == 'done':
        print(f'fly: flight complete: {done.steps} steps in {done.flying_s:.2f} s wall, min '
              f"separation {float(done.extra.get('min_separation', 'nan')):.4g}, max "
              f"containment {float(done.extra.get('max_containment', 'nan')):.4g}")
    print(f'fly: bag recorded in {bag}', flush=True)
    lines, problem = write_outputs(flight, wall)
    for line in lines:
        print(line)
    if problem:
        print(f'team-control: error: the bag is incomplete: {problem}', file=sys.stderr)
        return 1
    return 0
