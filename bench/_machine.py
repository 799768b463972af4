"""The machine's CPU use from /proc/stat, shared by the benches (planner.py, flight.py)."""

from __future__ import annotations

import os
import time


def cpu_counters() -> tuple[float, float]:
    """
    Machine-wide busy and steal CPU seconds so far (from /proc/stat; nan if unreadable).

    busy = user + nice + system + irq + softirq over all CPUs; steal = time the host
    gave this VM's virtual CPUs to someone else (not work of this machine's processes).
    """
    try:
        with open('/proc/stat') as fh:
            fields = [float(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return float('nan'), float('nan')
    tick = os.sysconf('SC_CLK_TCK')
    user, nice, system, _idle, _iowait, irq, softirq, steal = (fields + [0.0] * 8)[:8]
    return (user + nice + system + irq + softirq) / tick, steal / tick


def wait_for_quiet(max_wait: float, threshold: float, window: float = 1.0) -> float:
    """
    Wait at most ``max_wait`` s for the other processes to use < ``threshold`` cores.

    The load is averaged over ``window`` s; returns the last measured load in cores.
    The caller is idle while it waits, so the machine's busy time is the others'.
    """
    started = time.perf_counter()
    while True:
        busy0, _ = cpu_counters()
        t0 = time.perf_counter()
        time.sleep(window)
        busy1, _ = cpu_counters()
        others = (busy1 - busy0) / (time.perf_counter() - t0)
        if not others >= threshold or time.perf_counter() - started >= max_wait:
            return others


PROBE_LOOPS = 200_000


def probe_ms(repeat: int = 3) -> float:
    """
    Milliseconds of CPU time a fixed pure-Python loop takes here now (best of ``repeat``).

    The same loop on this project's 2-core VM, idle, took anywhere from 1× to 2× its
    fastest time from one second to the next (the host's load, not this machine's):
    a bench that compares two runs prints it before each, so that a run on a slow
    moment shows as one.
    """
    best = float('inf')
    for _ in range(repeat):
        start = time.thread_time()
        total = 0
        for i in range(PROBE_LOOPS):
            total += i * i
        best = min(best, time.thread_time() - start)
    return best * 1e3


def describe() -> str:
    """One line naming the machine: CPU model, CPUs usable / online, kernel, Python."""
    import platform

    model = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as fh:
            model = next((line.split(':', 1)[1].strip() for line in fh
                          if line.startswith('model name')), model)
    except OSError:
        pass
    return (f'{model}, {len(os.sched_getaffinity(0))} of {os.cpu_count()} CPUs, '
            f'{platform.system()} {platform.release()}, Python {platform.python_version()}')
