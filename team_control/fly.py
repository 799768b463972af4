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
4. ``kinematic_simulator``, started once every controller has logged that it took the
   plan, and waiting for the recorder's subscriptions before its first step.

``DIR/logs/pids.json`` lists the process ids (each is also its process group id):
``{"fly": pid, "domain_id": id, "processes": {name: pid}}``, written once all are started.

The children get the parent's environment plus ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
and a free ``ROS_DOMAIN_ID`` (reserved with domain_coordinator for as long as the flight
runs) unless the environment sets them, ``AMENT_PREFIX_PATH`` including ``sys.prefix``,
``ROS_LOG_DIR=DIR/logs/ros`` (unless set) and the default console log format (the
simulator's log is read for progress).

End of a flight: when the recorder has exited 0, every other process gets SIGINT, then
SIGTERM after 5 s, then SIGKILL; no process group of the flight is left. Then
``DIR/metrics.json`` (the keys of ``simulate`` plus a ``flight`` section), ``trajectory.csv``,
``scenario.yaml`` and ``figures/`` are written from the bag. ``flight`` holds the mode,
pose source, ``flight_time_s`` (scheduled), ``flight_wall_s`` (the simulator's last
publication of step 0 to its 'flight complete' line; in lockstep step 0 is sent again
until every controller has the plan, ``waited_for_plan_s`` before it),
``real_time_factor``, ``wall_time_s`` (fly until the bag is closed), the simulator's final
counters (``missed_deadlines``, ``late_ticks``, ``zero_commands``, ``resends``, ...,
``latency_ms`` median/p99/max), ``complete``, and with the safety filter
``filter_solve_us`` (per member: median, p99, max of its controller's last filter
calls, from its last /diagnostics status); the simulator's diagnostics as recorded
are the top-level ``simulator`` (as ``team-control report BAG`` gives them). The
filter's counts in metrics.json (``filter_active_steps``, ``qp_failures``, ...) are the
sums of the controllers' final statuses in the bag, and the figures mark the steps
where /<member>/cmd_vel_nominal shows the filter changed a command.

**External** (``--external``, real UAVs: no simulator): the recorder (``poses:
members``, best effort, ``stop_at_end: false``), the planner and the controllers
(realtime on wall time, /<member>/pose best effort in ``--pose-frame``, zero velocity
before the start) start as above, each with the ``--remap`` rules (``-r`` of every
process, e.g. ``/uav1/pose:=/uav1/mavros/local_position/pose``). Then fly's own node
(:mod:`team_control.ros.flight_link`) waits for a pose of every member, calls
/team/start with ``--start-now`` (else waits for somebody to call it), follows
/team/flight_start, and EXTERNAL_TAIL s after the horizon calls /team/stop (every
controller then commands zero velocity) and ends the flight: recorder first (the bag),
then the others. Ctrl-C calls /team/stop first, too. The bag is read as any other, its
off-grid poses resampled at the steps (:mod:`team_control.bag`). No timeout applies
before the start unless ``--timeout`` is given.

Failures stop every process: the planner's status 2 or 3 (bad or ill-posed scenario)
is passed on with its error line; a simulator that gives up (stall, start timeout), a
recorder that fails, or the overall timeout (default 10 × the flight time + 60 s) is
status 1. Ctrl-C (or SIGTERM) stops the
simulator, controllers and planner first, then asks the recorder to close the bag and
waits for it: the bag stays readable; the exit status is 130 (143 for SIGTERM).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Any, TextIO

from team_control.errors import BadInput
from team_control.scenario import Scenario

EXECUTABLES = ('flight_recorder', 'ellipsoid_planner', 'uav_controller', 'kinematic_simulator')
RECORDER = 'flight_recorder'
PLANNER = 'ellipsoid_planner'
SIMULATOR = 'kinematic_simulator'
LOGS = 'logs'
BAG = 'bag'
PIDS = 'pids.json'

CONTROLLER_READY = 'taking plan'
"""What a controller logs once it has the plan (controller_node.on_gains)."""

START_TIMEOUT = 60.0
"""Seconds to wait for every controller to take the plan."""

EXTERNAL_TAIL = 2.0
"""External flights: seconds of hover recorded after the horizon before fly stops the team."""

STOP_SETTLE = 0.5
"""Seconds after /team/stop before the processes stop (the zeros go out and are recorded)."""

RECORDER_GRACE = 30.0
"""Seconds the recorder may take after the simulator's end to see the final poses."""

STOP_GRACE = 5.0
"""Seconds between SIGINT and SIGTERM (and between SIGTERM and SIGKILL) when stopping."""

RECORDER_CLOSE = 20.0
"""Seconds the recorder gets to close the bag after SIGINT."""

POLL = 0.1
"""Seconds between two looks at the processes and the simulator's log."""

LOG_FORMAT = '[{severity}] [{time}] [{name}]: {message}'
_LOG_LINE = re.compile(r'^\[(?P<severity>[A-Z]+)\] \[(?P<time>[0-9.]+)\] \[(?P<name>[^\]]*)\]: '
                       r'(?P<message>.*)$')
_STEP = re.compile(r'^step (\d+)/(\d+)$')


class FlightFailed(Exception):
    """The flight could not be flown: one line for the user and the exit status."""

    def __init__(self, message: str, status: int = 1) -> None:
        """Record the message and the exit status."""
        super().__init__(message)
        self.status = status


class Interrupted(Exception):
    """SIGINT or SIGTERM reached ``fly`` while flying."""

    def __init__(self, signum: int) -> None:
        """Record which signal it was."""
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def status(self) -> int:
        """Exit status: 128 + the signal number (130 for SIGINT)."""
        return 128 + self.signum


def executable_dir() -> Path:
    """Return ``<prefix>/lib/team_control``, resolved as ``ros2 run`` does, or fail in one line."""
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError

    hint = ('build the package with colcon (scripts/setup-env does it) and put '
            'install/team_control on AMENT_PREFIX_PATH (source .venv/team_control.env or '
            'install/setup.bash)')
    try:
        prefix = Path(get_package_prefix('team_control'))
    except (PackageNotFoundError, ValueError, OSError):  # OSError: AMENT_PREFIX_PATH unset
        raise FlightFailed(f'the team_control executables are not installed: {hint}') from None
    lib = prefix / 'lib' / 'team_control'
    missing = [exe for exe in EXECUTABLES if not os.access(lib / exe, os.X_OK)]
    if missing:
        raise FlightFailed(f'{lib} has no executable {", ".join(missing)}: {hint}')
    return lib


def child_environment(domain_id: int | None, log_dir: Path) -> dict[str, str]:
    """Return the children's environment (see the module docstring)."""
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes)
    env.setdefault('ROS_LOG_DIR', str(log_dir / 'ros'))
    env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = LOG_FORMAT
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '1'
    env['PYTHONUNBUFFERED'] = '1'
    return env


@contextlib.contextmanager
def free_domain() -> Any:
    """Yield a ROS domain id no other process of this machine uses, reserved meanwhile."""
    try:
        from domain_coordinator import domain_id
    except ImportError:
        yield 1 + os.getpid() % 100
        return
    with domain_id() as reserved:
        yield reserved


@contextlib.contextmanager
def reserved_domain() -> Any:
    """Yield the user's ROS_DOMAIN_ID (None: keep it) or a free one, reserved meanwhile."""
    if os.environ.get('ROS_DOMAIN_ID', '').strip():
        yield None
        return
    with free_domain() as reserved:
        yield reserved


@dataclass
class LogTail:
    """The new complete lines of a growing log file."""

    path: Path
    offset: int = 0
    partial: bytes = b''

    def lines(self) -> list[str]:
        """Return the lines appended since the last call."""
        try:
            with open(self.path, 'rb') as stream:
                stream.seek(self.offset)
                data = stream.read()
        except FileNotFoundError:
            return []
        self.offset += len(data)
        data = self.partial + data
        *complete, self.partial = data.split(b'\n')
        return [line.decode('utf-8', 'replace') for line in complete]


def parse_log_line(line: str) -> tuple[str, float, str] | None:
    """Return (severity, time, message) of a ROS console log line, or None."""
    match = _LOG_LINE.match(line.strip())
    if match is None:
        return None
    return match['severity'], float(match['time']), match['message']


def last_error(path: Path) -> str | None:
    """Return the last ERROR/FATAL message of a log file (or its last line)."""
    try:
        lines = path.read_text(errors='replace').splitlines()
    except OSError:
        return None
    found = None
    for line in lines:
        parsed = parse_log_line(line)
        if parsed is not None and parsed[0] in ('ERROR', 'FATAL'):
            found = parsed[2]
    if found is None and lines:
        found = lines[-1].strip()
    return found


@dataclass
class Child:
    """One process of the flight."""

    name: str
    argv: list[str]
    log: Path
    popen: subprocess.Popen | None = None
    nice: int = 0

    @property
    def pid(self) -> int:
        """Process id (and process group id)."""
        return self.popen.pid

    def signal(self, signum: int) -> None:
        """Send ``signum`` to the child's process group."""
        if self.popen is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.popen.pid, signum)

    def group_alive(self) -> bool:
        """Return whether any process of the child's group is left."""
        if self.popen is None:
            return False
        if self.popen.poll() is None:
            return True
        try:
            os.killpg(self.popen.pid, 0)
        except (ProcessLookupError, PermissionError):
            return False
        return True


def stop(children: list[Child], grace: float = STOP_GRACE) -> None:
    """SIGINT every child's group, then SIGTERM after ``grace`` s, then SIGKILL; reap all."""
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [child for child in children if child.group_alive()]
        if not alive:
            return
        for child in alive:
            child.signal(signum)
        deadline = time.monotonic() + (grace if signum != signal.SIGKILL else 2.0)
        while time.monotonic() < deadline and any(child.group_alive() for child in alive):
            time.sleep(0.05)
    left = [f'{child.name} ({child.pid})' for child in children if child.group_alive()]
    if left:
        raise FlightFailed(f'could not stop {", ".join(left)}')


@dataclass
class Progress:
    """The flight's progress from the simulator's log: a bar on a terminal, else 10 % lines."""

    steps: int
    out: TextIO = field(default_factory=lambda: sys.stdout)
    bar: Any = None
    shown: int = 0
    started_at: float | None = None
    flying_from: float | None = None
    completed_at: float | None = None
    complete_message: str = ''

    def __post_init__(self) -> None:
        """Open the bar when stderr is a terminal."""
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=self.steps, desc='flying', unit='step', leave=False,
                            file=sys.stderr)

    def feed(self, line: str) -> None:
        """Take one line of the simulator's log."""
        parsed = parse_log_line(line)
        if parsed is None:
            return
        _, stamp, message = parsed
        if message.startswith('flight starts'):
            self.started_at = stamp
        elif message.startswith('flight complete'):
            self.completed_at = stamp
            self.complete_message = message
        match = _STEP.match(message)
        if match is not None:
            if match[1] == '0':     # step 0 is sent again until every controller has the plan
                self.flying_from = stamp
            self.step(int(match[1]))

    def step(self, k: int) -> None:
        """Show that step ``k`` has been published."""
        if self.bar is not None:
            self.bar.update(k - self.bar.n)
            return
        if k > self.shown:
            self.shown = k
            print(f'fly: step {k}/{self.steps} ({100 * k // self.steps} %)', file=self.out,
                  flush=True)

    def close(self) -> None:
        """Close the bar."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None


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
    remaps: list[str] = field(default_factory=list)
    """``from:=to`` remapping rules given to every process (``-r``)."""

    @property
    def mode(self) -> str:
        """Return the flight's mode: the simulator's, or ``external``."""
        return 'external' if self.external else 'realtime' if self.realtime else 'lockstep'


class Flight:
    """The processes of one flight and their supervision (see the module docstring)."""

    def __init__(self, options: FlightOptions, scenario: Scenario, lib: Path,
                 env: dict[str, str]) -> None:
        """Describe the processes; nothing starts yet."""
        self.options = options
        self.scenario = scenario
        self.env = env
        self.logs = options.output / LOGS
        hz = scenario.horizon
        self.flight_time = scenario.flight.time_scale * (hz.theta - hz.t0)   # scheduled, s
        path = str(scenario.source.resolve())    # load_scenario resolved package:// paths
        mode = options.mode
        lockstep = 'false' if options.realtime or options.external else 'true'
        remaps = [part for rule in options.remaps for part in ('-r', rule)]

        def child(name: str, exe: str, *args: str) -> Child:
            return Child(name, [str(lib / exe), '--ros-args', *args, *remaps],
                         self.logs / f'{name}.log')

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
            # recorder left behind would lose samples)
            self.recorder.nice = 10
        self.planner = child(PLANNER, PLANNER, '-p', f'scenario:={path}')
        external = ['-p', 'hover_before_start:=true', '-p', f'pose_frame:={options.pose_frame}'
                    ] if options.external else []
        self.controllers = [child(f'controller_{name}', 'uav_controller', '-r', f'__ns:=/{name}',
                                  '-p', f'member:={name}', '-p', f'lockstep:={lockstep}',
                                  '-p', f'pose_source:={options.pose_source}',
                                  '-p', f'pose_qos:={pose_qos}', *external)
                            for name in scenario.names]
        self.simulator: Child | None = None
        if not options.external:
            self.simulator = child(SIMULATOR, SIMULATOR, '-p', f'scenario:={path}', '-p',
                                   f'mode:={mode}', '-p', f"wait_for_subscribers:=['{RECORDER}']",
                                   '-p', f'wait_for_member_poses:={str(member_poses).lower()}')
        self.children = [self.recorder, self.planner, *self.controllers,
                         *([self.simulator] if self.simulator else [])]
        self.link: Any = None
        self.start_ns: int | None = None
        self.signal: int | None = None
        self.started = time.monotonic()
        self.progress: Progress | None = None

    # processes ---------------------------------------------------------------------

    def start(self, child: Child) -> None:
        """Start ``child`` in its own session, output to its log file."""
        renice = (lambda: os.nice(child.nice)) if child.nice else None
        with open(child.log, 'wb') as log:
            child.popen = subprocess.Popen(child.argv, stdin=subprocess.DEVNULL, stdout=log,
                                           stderr=subprocess.STDOUT, env=self.env,
                                           start_new_session=True, preexec_fn=renice)

    def write_pids(self) -> None:
        """Write DIR/logs/pids.json (the module docstring says what it holds)."""
        pids = {'fly': os.getpid(), 'domain_id': self.env.get('ROS_DOMAIN_ID'),
                'processes': {c.name: c.pid for c in self.children if c.popen is not None}}
        (self.logs / PIDS).write_text(json.dumps(pids, indent=2) + '\n')

    def on_signal(self, signum: int, frame: object) -> None:
        """Note SIGINT/SIGTERM; the supervision loop acts on it."""
        self.signal = signum

    def check(self, deadline: float) -> None:
        """Raise when the flight cannot go on: a signal, the timeout, a failed process."""
        if self.signal is not None:
            raise Interrupted(self.signal)
        if time.monotonic() > deadline:
            raise FlightFailed(f'the flight did not end within --timeout '
                               f'{self.options.timeout:g} s (logs in {self.logs})')
        status = self.planner.popen.poll() if self.planner.popen else None
        if status is not None:
            line = last_error(self.planner.log) or f'exited with status {status}'
            raise FlightFailed(f'{PLANNER}: {line}', status if status in (2, 3) else 1)
        status = self.recorder.popen.poll()
        if status is not None and status != 0:
            line = last_error(self.recorder.log) or ''
            raise FlightFailed(f'{RECORDER} failed (status {status}): {line}')
        if self.simulator is not None and self.simulator.popen is not None:
            status = self.simulator.popen.poll()
            if status is not None and status != 0:
                line = last_error(self.simulator.log) or ''
                raise FlightFailed(f'{SIMULATOR} failed (status {status}): {line}')

    def wait_for_controllers(self, deadline: float) -> None:
        """Wait until every controller has logged that it took the plan."""
        tails = {c.name: LogTail(c.log) for c in self.controllers}
        waiting = set(tails)
        limit = min(deadline, time.monotonic() + START_TIMEOUT)
        while waiting:
            self.check(deadline)
            for name in list(waiting):
                if any(CONTROLLER_READY in line for line in tails[name].lines()):
                    waiting.discard(name)
                    continue
                child = next(c for c in self.controllers if c.name == name)
                status = child.popen.poll()
                if status is not None:
                    raise FlightFailed(f'{name} exited with status {status} before the flight: '
                                       f'{last_error(child.log)}')
            if waiting and time.monotonic() > limit:
                raise FlightFailed(f'{", ".join(sorted(waiting))} did not take the plan within '
                                   f'{START_TIMEOUT:g} s (logs in {self.logs})')
            time.sleep(POLL)

    def supervise(self, deadline: float) -> None:
        """Follow the simulator's log until the recorder has exited with status 0."""
        tail = LogTail(self.simulator.log)
        self.progress = Progress(self.scenario.horizon.steps)
        reported: set[str] = set()
        simulator_done: float | None = None
        try:
            while True:
                for line in tail.lines():
                    self.progress.feed(line)
                self.check(deadline)
                if self.recorder.popen.poll() == 0:
                    break
                if simulator_done is None and self.simulator.popen.poll() == 0:
                    simulator_done = time.monotonic()
                if simulator_done is not None and time.monotonic() - simulator_done > \
                        RECORDER_GRACE:
                    raise FlightFailed(f'{RECORDER} did not record the final poses within '
                                       f'{RECORDER_GRACE:g} s of the end of the flight')
                for child in self.controllers:
                    if child.name not in reported and child.popen.poll() is not None:
                        reported.add(child.name)
                        print(f'fly: warning: {child.name} exited with status '
                              f'{child.popen.returncode} during the flight', file=sys.stderr)
                time.sleep(POLL)
            for line in tail.lines():
                self.progress.feed(line)
        finally:
            self.progress.close()

    def external_flight(self, deadline: float) -> None:
        """External: wait for the poses, start (``--start-now``), follow the flight, stop."""
        from team_control.ros.flight_link import FlightLink

        sc = self.scenario
        domain = int(self.env.get('ROS_DOMAIN_ID', '0') or 0)
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE',
                              self.env['ROS_AUTOMATIC_DISCOVERY_RANGE'])
        self.link = FlightLink(sc.names, domain, self.options.remaps)
        said: list[str] | None = None
        while self.link.missing_poses():
            self.check(deadline)
            missing = self.link.missing_poses()
            if missing != said:
                said = missing
                print(f'fly: waiting for the poses of {", ".join(missing)}', flush=True)
            time.sleep(POLL)
        print(f'fly: poses of every member are in ({", ".join(sc.names)})', flush=True)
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
        """Stop everything: first the nodes that produce, then the recorder (it closes the bag)."""
        try:
            if self.options.external:
                # the recorder first: it keeps the last zero commands; then the team
                stop([self.recorder], grace=RECORDER_CLOSE)
            stop(([self.simulator] if self.simulator else []) + self.controllers
                 + [self.planner])
        finally:
            stop([self.recorder], grace=RECORDER_CLOSE)
            if self.link is not None:
                self.link.close()

    def run(self) -> None:
        """Start the processes, supervise the flight, stop everything (even on errors)."""
        if self.options.timeout is None:
            self.options.timeout = (float('inf') if self.options.external
                                    else 10.0 * self.flight_time + 60.0)
        deadline = self.started + self.options.timeout
        handlers = {signum: signal.signal(signum, self.on_signal)
                    for signum in (signal.SIGINT, signal.SIGTERM)}
        try:
            for child in [self.recorder, self.planner, *self.controllers]:
                self.start(child)
            self.write_pids()
            # the simulator starts once every controller holds the plan: in real time the
            # first steps must not be flown without one, and in lockstep the controllers'
            # start-up would otherwise compete with the first steps for the two cores
            self.wait_for_controllers(deadline)
            if self.options.external:
                try:
                    self.external_flight(deadline)
                except Interrupted:
                    self.stop_team()
                    raise
                return
            self.start(self.simulator)
            self.write_pids()
            self.supervise(deadline)
        finally:
            try:
                self.shutdown()
            finally:
                for signum, handler in handlers.items():
                    signal.signal(signum, handler)


def flight_section(flight: Flight, diagnostics: dict[str, Any], wall: float,
                   controllers: dict[str, dict[str, str]] | None = None) -> dict[str, Any]:
    """Return metrics['flight']: mode, timings, the simulator's and controllers' counters."""
    sc = flight.scenario
    progress = flight.progress
    flight_time = flight.flight_time
    section: dict[str, Any] = {
        'mode': flight.options.mode,
        'pose_source': flight.options.pose_source,
        'members': sc.m,
        'steps': sc.horizon.steps,
        'control_period_s': sc.flight.time_scale * sc.horizon.dt,
        'flight_time_s': flight_time,
        'wall_time_s': wall,
        'domain_id': flight.env.get('ROS_DOMAIN_ID'),
    }
    if flight.start_ns is not None:
        section['flight_start_ns'] = flight.start_ns
    if progress is not None and progress.flying_from is not None \
            and progress.completed_at is not None:
        # from the last publication of step 0 (the one the controllers answered)
        flown = progress.completed_at - progress.flying_from
        section['flight_wall_s'] = flown
        section['real_time_factor'] = flight_time / flown if flown > 0 else None
        if progress.started_at is not None:
            section['waited_for_plan_s'] = progress.flying_from - progress.started_at
    values = {key: _number(value) for key, value in diagnostics.items()}
    for key in ('missed_deadlines', 'late_ticks', 'zero_commands', 'resends',
                'stale_commands', 'bad_commands'):
        section[key] = int(values.get(key, 0) or 0)
    latency = {name: values[key] for name, key in (
        ('median', 'latency_ms.median'), ('p99', 'latency_ms.p99'), ('max', 'latency_ms.max'),
        ('samples', 'latency.samples')) if key in values}
    if latency:
        section['latency_ms'] = latency
    solve = {}
    for name, status in sorted((controllers or {}).items()):
        values = {key: _number(value) for key, value in status.items()}
        times = {part: values[f'filter.solve_us.{part}'] for part in ('median', 'p99', 'max')
                 if f'filter.solve_us.{part}' in values}
        if times:
            solve[name] = times
    if solve:
        section['filter_solve_us'] = solve
    return section


def _number(text: Any) -> Any:
    """Return a diagnostic value as int, float or bool when it reads as one."""
    if not isinstance(text, str):
        return text
    if text in ('True', 'False'):
        return text == 'True'
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def write_outputs(flight: Flight, wall: float) -> tuple[list[str], str | None]:
    """
    Read the bag back and write metrics.json, trajectory.csv, scenario.yaml and figures.

    Returns the lines to print and the bag's problem (None when every step is there).
    """
    from team_control.bag import flight_metrics, read_flight
    from team_control.numerics.tube import build_tube
    from team_control.run_dir import write_run

    options = flight.options
    record = read_flight(options.output / BAG)
    scenario = flight.scenario
    tube = build_tube(scenario.ellipsoid, scenario.horizon)
    metrics = flight_metrics(record, tube)   # the metrics `team-control report` gives
    section = flight_section(flight, record.simulator, wall, record.controllers)
    section.update({'complete': record.complete,
                    'recorded_messages': sum(record.message_counts.values())})
    if record.problem:
        section['problem'] = record.problem
    metrics['flight'] = section
    written = write_run(options.output, scenario, tube, record.trajectory, metrics,
                        figures=options.figures, filter_active=record.filter_active)
    lines = [f'closed-loop cost J = {metrics["closed_loop_cost"]:.12g} '
             f'(J − V = {metrics["cost_gap"]:.3g})']
    if 'real_time_factor' in section:
        lines.append(f'flown in {section["flight_wall_s"]:.2f} s wall for '
                     f'{section["flight_time_s"]:g} s of flight '
                     f'({section["real_time_factor"]:.2f}× real time); fly took {wall:.1f} s')
    if metrics.get('safety_filter') == 'barrier':
        worst = max((t.get('p99', 0.0) for t in section.get('filter_solve_us', {}).values()),
                    default=float('nan'))
        lines.append(f'safety filter: active on {metrics["filter_active_steps"]} member-steps, '
                     f'containment relaxed on {metrics["containment_relaxed_steps"]}, QP '
                     f'failures {metrics["qp_failures"]}; solve time p99 (worst member) '
                     f'{worst:.3g} µs')
    if options.realtime:
        latency = section.get('latency_ms', {})
        lines.append(f'missed deadlines {section["missed_deadlines"]}, late ticks '
                     f'{section["late_ticks"]}, zero commands {section["zero_commands"]}, '
                     f'pose→command latency median {latency.get("median", float("nan")):.3g} ms,'
                     f' p99 {latency.get("p99", float("nan")):.3g} ms')
    lines += [f'wrote {path}' for path in written]
    return lines, record.problem


def fly(options: FlightOptions) -> int:
    """Fly ``options.scenario`` (see the module docstring); return the exit status."""
    from team_control.scenario_loader import load_scenario

    scenario = load_scenario(options.scenario)
    if options.pose_source not in ('team', 'members'):
        raise BadInput(f'--pose-source must be team or members, got {options.pose_source!r}')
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
        flight = Flight(options, scenario, lib, env)
        hz = scenario.horizon
        print(f'fly: {scenario.name}, {scenario.m} members, {hz.steps} steps of '
              f'{scenario.flight.time_scale * hz.dt:g} s, {options.mode}, poses from '
              f'{"/team/poses" if team_poses else "/<member>/pose"}, '
              f'ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")}; logs in {logs}', flush=True)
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
    if flight.progress is not None and flight.progress.complete_message:
        print(f'fly: {flight.progress.complete_message}')
    print(f'fly: bag recorded in {bag}', flush=True)
    lines, problem = write_outputs(flight, wall)
    for line in lines:
        print(line)
    if problem:
        print(f'team-control: error: the bag is incomplete: {problem}', file=sys.stderr)
        return 1
    return 0
