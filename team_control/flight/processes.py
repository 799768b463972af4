"""
The processes of a flight: each in its own session (process group), output to a log file.

Stopping is by process group: SIGINT, then SIGTERM after a grace, then SIGKILL, until no
process of any group is left. The log files are for the user (and for the last error
line a failure reports); nothing here follows a flight by its log text.
"""

from __future__ import annotations

from collections.abc import Callable
import contextlib
from dataclasses import dataclass
import os
from pathlib import Path
import re
import signal
import subprocess
import time

from team_control.errors import FlightFailed

STOP_GRACE = 5.0
"""Seconds between SIGINT and SIGTERM (and between SIGTERM and SIGKILL) when stopping."""

START_GRACE = 1.0
"""The same, for a flight stopped before it started: its processes hold nothing to keep
(and each one still starting exits at its first signal, team_control.ros.node_main)."""

LOG_FORMAT = '[{severity}] [{time}] [{name}]: {message}'
_LOG_LINE = re.compile(r'^\[(?P<severity>[A-Z]+)\] \[(?P<time>[0-9.]+)\] \[(?P<name>[^\]]*)\]: '
                       r'(?P<message>.*)$')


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
    """
    One process of the flight.

    ``node``: the full name of its node when it is not ``/<name>`` (a controller's
    ``/<member>/uav_controller``). ``nice``: its nice value; ``batch``: it runs at
    SCHED_BATCH (Linux), with every thread it starts (Fast DDS' threads inherit it). Both
    are set by :meth:`prepare` in the new process, before it executes its program.
    """

    name: str
    argv: list[str]
    log: Path
    popen: subprocess.Popen[bytes] | None = None
    nice: int = 0
    batch: bool = False
    node: str = ''

    @property
    def node_name(self) -> str:
        """Return the full name of the process' node (``/<name>`` unless ``node`` says)."""
        return self.node or f'/{self.name}'

    def prepare(self) -> None:
        """
        In the new process, before exec: the nice value, the scheduling policy.

        SCHED_BATCH (sched(7)): "for workloads that want a deterministic scheduling policy
        without interactivity causing extra preemptions (between the workload's tasks)": a
        thread it wakes does not preempt the one running, it waits for the scheduler's
        tick. Where the policy does not exist (not Linux) or is refused, the process runs
        at the normal one.
        """
        if self.nice:
            os.nice(self.nice)
        if self.batch and hasattr(os, 'SCHED_BATCH'):
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))

    @property
    def process(self) -> subprocess.Popen[bytes]:
        """Return the started child's ``Popen`` (the child must have been started)."""
        assert self.popen is not None, f'{self.name}: not started'
        return self.popen

    @property
    def pid(self) -> int:
        """Process id (and process group id); the child must have been started."""
        return self.process.pid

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


def stop(children: list[Child], grace: float = STOP_GRACE,
         hurry: Callable[[], bool] = lambda: False) -> None:
    """
    SIGINT every child's group, then SIGTERM after ``grace`` s, then SIGKILL; reap all.

    ``hurry``: once it returns True (a second Ctrl-C to fly) each grace left is cut short.
    """
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [child for child in children if child.group_alive()]
        if not alive:
            return
        for child in alive:
            child.signal(signum)
        deadline = time.monotonic() + (grace if signum != signal.SIGKILL else 2.0)
        while time.monotonic() < deadline and any(child.group_alive() for child in alive):
            if signum != signal.SIGKILL and hurry():
                break
            time.sleep(0.05)
    left = [f'{child.name} ({child.pid})' for child in children if child.group_alive()]
    if left:
        raise FlightFailed(f'could not stop {", ".join(left)}')
