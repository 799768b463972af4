"""
Time the safety filter (team_control/numerics/safety/filter.py; see bench/README.md).

    python bench/safety.py [--quick] [--repeat R] [--ms 3,16,100] [--max-speed V]
                           [--separation G] [--flight-repeat F] [--no-flight]
                           [--no-vehicles] [--no-price] [--price-scenarios A,B]

Five measurements, each a ratio against a baseline measured in the same run:

in process   every member's filter on every step of the offline closed loop
             (``simulate_plan``; the log's per-call wall time is one member's
             ``SafetyFilter.command``, what a controller runs per step): median and p99
             over all member-steps, the share of member-steps where the filter acted, and
             which path they took (LQ command admissible / one daqp QP / several cutting-
             plane rounds / the conic fallback). The floor is one bare ``daqp.solve`` of the
             same QPs (captured from the filter, re-solved alone). Scenarios: the
             bench/_scenarios.py family (3-D, seeded, m = 3, 16, 100) with a safety block
             (γ = ``--separation``, max_speed = ``--max-speed``, rate 1, right_hand), and
             bench/flight.py's 2-D flight scenario at m = 16 with the same block as below.
vehicles     the vehicle-aware filter (docs/safety.md §6) on the m = 16 cases of the in-
             process part: the same plans with a ``vehicle`` block, flown by ``simulate_plan``
             as numerics/vehicle_loop.py's ``simulate_vehicles`` flies them — every member's
             tick calls ``LeadTeam.command`` (numerics/safety/lead_team.py), i.e.
             ``SafetyFilter.lead_command``, and the loop's log holds each call's wall time —
             against today's filter (``command``, the in-process row of the same scenario)
             and the daqp floor of its own QPs; twice: with the exact treatment alone
             (cutting planes and the conic fallback, ``SafetyFilter.inner = False``, as
             shipped) and with the cone rows as inner polytopes (one QP, docs/safety.md
             §4.1; off by default: safe, faster, but farther from the optimum), with the
             ratios inner / exact. The vehicle-aware filter against today's is the one
             shipped (``SafetyFilter.inner``). The block is VEHICLE (the flight scenario)
             and FAMILY_VEHICLE (the 3-D family: VEHICLE's times / 5, so that ρ ≈ 1.5 γ as
             in the flight scenario; VEHICLE's ρ = 0.15 would be as wide as the tube).
simulate     ``simulate_plan`` of each case with the filter against the same plan with
             ``safety.filter: none`` (ratio of the medians).
price        the shipped scenarios (PRICE_SCENARIOS, config/) simulated as ``team-control
             simulate`` does (``simulate_plan``, metrics as metrics.json's) without and with
             the VEHICLE block: J (``closed_loop_cost``), mean and max terminal error, the
             closest approach (on the true continuous paths with the block), QP failures,
             relaxed steps, the filter's time per member-step; with the block both with the
             inner polytopes and with the exact cones (J / J exact cones: the price of the
             inner approximation).
flights      lockstep m = 16 through ``team-control fly SCENARIO -o DIR --no-figures``
             (bench/flight.py's scenario, case runner and /proc sampling), once with
             ``safety.filter: barrier`` and once with ``none``, otherwise identical; the
             flights alternate. A flight with the filter that fails, or whose controllers
             did not filter (metrics.json ``filter_active_steps`` 0), is reported as such
             and the speed ratio as not measured.

Timed runs wait (bounded) for a quiet machine and report the cores other processes used
meanwhile (bench/_machine.py; > 0.3: contended). Planning is not timed (it runs with
one BLAS thread). Tables go to stdout (markdown), progress to stderr. The machine (CPU,
libraries, daqp and clarabel, the probe of bench/_machine.py) heads the report.
"""

from __future__ import annotations

import argparse
from contextlib import contextmanager
import dataclasses
import gc
import json
import math
import os
from pathlib import Path
import shutil
import statistics
import sys
import tempfile
import time
import timeit

from _machine import cpu_counters, wait_for_quiet
import flight
import numpy as np
from planner import machine_lines

MS_FULL = (3, 16, 100)
MS_QUICK = (3, 16)
STEPS = 1000
SEPARATION = 0.02
"""γ of the family: the unfiltered LQ paths come within 2e-4 of each other (m ≥ 3)."""
MAX_SPEED = 6.0
"""P_i radius of the family, ≈ 1.4× the unfiltered LQ's median speed (4.2–4.4): it cuts
the LQ's peaks (up to 8–9), not its cruise."""
FLIGHT_M = 16
FLIGHT_MAX_SPEED = 1.6
"""P_i radius of the flight scenario, ≈ 1.4× its LQ's median speed (1.18; peak 5.7)."""
GOAL_M = 16
GOAL_P99_US = 50.0
"""The goal: p99 ≤ 50 µs per member-step at m = 16 (an earlier goal was 100 µs)."""
GOAL_FLIGHT_RATIO = 0.9
SIMULATE_M = 100
CONTENDED = 0.3
FLOOR_SAMPLES = 300
PATHS = ('admissible', '1 QP', '2–5 QPs', 'conic', '1 QP + closed form')
VEHICLE = {'velocity_time_constant': 0.25, 'command_latency': 0.03, 'pose_latency': 0.01}
"""The vehicle block of the price table and of the flight scenario's vehicle row (SI)."""
FAMILY_VEHICLE = {'velocity_time_constant': 0.05, 'command_latency': 0.006,
                  'pose_latency': 0.002}
"""The 3-D family's block: VEHICLE's times / 5 (ρ = 0.03 ≈ 1.5 γ; VEHICLE's 0.15 would
fill the tube's thinnest semi-axis)."""
DEPLOYMENTS = ('separate', 'composed')
"""The flights' controllers: one process per member, or all in one (``fly --compose``)."""
PRICE_SCENARIOS = ('paper_fig1', 'paper_fig2', 'paper_fig3', 'swarm3d', 'crowded_swap')
CONFIG = Path(__file__).resolve().parent.parent / 'config'


# ---------------------------------------------------------------------------- scenarios

def safety_block(filter_: str, max_speed: float) -> dict:
    """Return the scenario's ``safety`` block (``filter`` barrier or none)."""
    return {'filter': filter_, 'max_speed': max_speed, 'rate': 1.0, 'deadlock': 'right_hand'}


def family_scenario(m: int, steps: int, separation: float, max_speed: float):
    """Return bench/_scenarios.py's scenario with ``m`` members and a barrier safety block."""
    from _scenarios import make_scenario

    from team_control.scenario import Safety

    sc = make_scenario(m, steps=steps)
    return dataclasses.replace(sc, name=f'safety_m{m}', min_separation=separation,
                               safety=Safety(**safety_block('barrier', max_speed),
                                             declared=True))


_FLIGHT_SCENARIO = flight.bench_scenario


def flight_scenario(m: int, steps: int, filter_: str,
                    flight_seconds: float = flight.FLIGHT_SECONDS) -> dict:
    """Return bench/flight.py's scenario with a safety block (``filter`` barrier or none)."""
    data = _FLIGHT_SCENARIO(m, steps, flight_seconds)
    data['name'] = f'{data["name"]}_{filter_}'
    data['safety'] = safety_block(filter_, FLIGHT_MAX_SPEED)
    return data


@contextmanager
def flight_safety(filter_: str):
    """Make bench/flight.py's ``run_case`` fly its scenario with this safety block."""
    def with_safety(m: int, steps: int, flight_seconds: float = flight.FLIGHT_SECONDS) -> dict:
        return flight_scenario(m, steps, filter_, flight_seconds)

    flight.bench_scenario = with_safety
    try:
        yield
    finally:
        flight.bench_scenario = _FLIGHT_SCENARIO


@contextmanager
def filter_clock(clock: str):
    """
    Time the filter logs' calls with ``clock``: ``wall`` (perf_counter, as shipped) or ``cpu``.

    ``cpu`` is the calling thread's CPU time (``time.thread_time``, ~1.4 µs a read here):
    a call the scheduler preempts is not charged for the time it waited, so a shared
    machine's load moves it less (cache misses after the wait are still counted).
    """
    if clock == 'wall':
        yield
        return
    from types import SimpleNamespace

    from team_control.numerics import quadrotor_loop, vehicle_loop
    from team_control.numerics.safety import filter as safety_filter

    modules = (safety_filter, vehicle_loop, quadrotor_loop)
    saved = [module.time for module in modules]
    shim = SimpleNamespace(perf_counter=time.thread_time)
    for module in modules:
        module.time = shim  # type: ignore[assignment]
    try:
        yield
    finally:
        for module, clock_module in zip(modules, saved):
            module.time = clock_module


def without_filter(plan):
    """Return ``plan`` flown with ``safety.filter: none`` (the gains do not depend on it)."""
    sc = plan.scenario
    return dataclasses.replace(plan, scenario=dataclasses.replace(
        sc, safety=dataclasses.replace(sc.safety, filter='none')))


def with_vehicle(scenario, block: dict):
    """Return ``scenario`` with a top-level ``vehicle`` block (every member's vehicle)."""
    from team_control.scenario import Vehicle

    vehicle = Vehicle(**block)
    return dataclasses.replace(scenario, vehicle=vehicle, members=tuple(
        dataclasses.replace(member, vehicle=vehicle) for member in scenario.members))


def make_plan_quietly(scenario):
    """Plan ``scenario`` with one BLAS thread (not timed; robust on a shared machine)."""
    from threadpoolctl import threadpool_limits

    from team_control.numerics.plan import make_plan

    with threadpool_limits(1):
        return make_plan(scenario)


# ---------------------------------------------------------------------------- timing

class Quiet:
    """Bounded waits for a quiet machine before timed runs (bench/_machine.py)."""

    def __init__(self, per_run: float, budget: float) -> None:
        self.per_run, self.budget = per_run, budget

    def wait(self) -> float:
        """Wait (within the budget); return the other processes' cores before the run."""
        wait = min(self.per_run, self.budget)
        if wait <= 0:
            return math.nan
        t0 = time.perf_counter()
        others = wait_for_quiet(wait, CONTENDED)
        self.budget -= time.perf_counter() - t0
        return others


def timed(fn):
    """Return (fn(), wall seconds, cores other processes used meanwhile)."""
    busy0, _ = cpu_counters()
    cpu0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    others = (cpu_counters()[0] - busy0 - (time.process_time() - cpu0)) / wall
    return out, wall, others


def classify(plan) -> tuple[np.ndarray, list[tuple]]:
    """
    Fly ``plan`` once more, instrumented (not timed): each member-step's path, QPs.

    Returns the index into PATHS of every member-step (steps, m) — simulate is
    deterministic, so it is the path of the same member-step in the timed runs; '1 QP +
    closed form': the first QP did not settle the step, the projection of
    numerics/geometry/ball_projection.py did — and
    the first daqp problem (H, f, A, b) of a sample of the member-steps that solve one.
    A plan with vehicles is flown by ``simulate_vehicles`` (its calls of
    ``SafetyFilter.lead_command``, in the loop's tick order, are laid out by step and
    member as its log is).
    """
    from team_control.numerics.closed_loop import simulate_team
    from team_control.numerics.safety import filter as sf
    from team_control.numerics.vehicle_loop import simulate_vehicles

    sc, steps = plan.scenario, plan.gains.steps
    vehicles = not sc.kinematic_vehicles
    path = np.zeros(steps * sc.m, dtype=np.int8)
    where: list[int] = []
    problems: list[tuple] = []
    state = {'call': 0, 'conic': 0, 'want': False, 'projected': 0}
    every = max(1, steps * sc.m // (4 * FLOOR_SAMPLES))
    real_daqp, real_conic = sf.daqp, sf.SafetyFilter._conic

    class Recorder:
        """Stands in for the daqp module in the filter: records, then solves."""

        @staticmethod
        def solve(H, f, A, b, *rest, **kw):
            if state['want'] and len(problems) < FLOOR_SAMPLES:
                problems.append(tuple(np.array(a) for a in (H, f, A, b)))
            state['want'] = False
            return real_daqp.solve(H, f, A, b, *rest, **kw)

    def counting_conic(self, *args):
        state['conic'] += 1
        return real_conic(self, *args)

    def counting_projection(self, *args):
        u = real_projected(self, *args)
        state['projected'] += u is not None
        return u

    def recording(command):
        def call(*args, **kw):
            state['want'] = state['call'] % every == 0
            before, projected = state['conic'], state['projected']
            result = command(*args, **kw)
            path[state['call']] = (0 if not result.active else 3 if state['conic'] > before
                                   else 4 if state['projected'] > projected
                                   else 1 if result.solves <= 1 else 2)
            state['call'] += 1
            return result
        return call

    real_lead = sf.SafetyFilter.lead_command
    real_projected = sf.SafetyFilter._projected
    sf.daqp, sf.SafetyFilter._conic = Recorder, counting_conic
    sf.SafetyFilter._projected = counting_projection
    try:
        if vehicles:
            lead = recording(real_lead)

            def lead_command(self, *args, **kw):
                where.append(self.index)
                return lead(self, *args, **kw)

            sf.SafetyFilter.lead_command = lead_command
            run = simulate_vehicles(plan)
        else:
            safety = sf.TeamSafety.of_plan(plan)
            for member in safety.filters:
                member.command = recording(member.command)
            simulate_team(plan.gains, sc.starts, sc.names, safety)
    finally:
        sf.daqp, sf.SafetyFilter._conic = real_daqp, real_conic
        sf.SafetyFilter.lead_command = real_lead
        sf.SafetyFilter._projected = real_projected
    if vehicles:
        # the ticks come in time order, each member's k-th tick is its step k
        out = np.zeros((steps, sc.m), dtype=np.int8)
        seen = np.zeros(sc.m, dtype=int)
        for call, i in enumerate(where):
            out[seen[i], i] = path[call]
            seen[i] += 1
        assert run.filter_log is not None and np.all(seen == steps)
        return out, problems
    return path.reshape(steps, sc.m), problems


def daqp_floor(problems: list[tuple]) -> tuple[float, float]:
    """Median wall time of one bare ``daqp.solve(H, f, A, b)`` over ``problems``; rows."""
    import daqp

    if not problems:
        return math.nan, math.nan
    times = []
    for H, f, A, b in problems:
        times.append(min(timeit.repeat(lambda: daqp.solve(H, f, A, b), number=20, repeat=3))
                     / 20)
    return statistics.median(times), statistics.median(len(b) for *_, b in problems)


@dataclasses.dataclass
class InProcess:
    """One scenario's in-process figures (medians over the timed repeats)."""

    label: str
    m: int
    n: int
    method: str = 'command'
    """The filter timed: ``command`` (today's) or ``lead_command`` (the vehicle-aware one)."""
    cones: str = 'inner'
    """The vehicle-aware filter's treatment of its cone rows: ``inner`` (the inner polytopes,
    one QP) or ``exact`` (the cutting planes and the conic fallback alone, as before)."""
    solver: str = 'projection'
    """The kinematic filter's (``command``) solver: ``projection`` (as shipped: the closed-form
    projection onto the ball and the pair rows when one QP does not settle a step) or
    ``planes`` (the cutting planes and the conic fallback alone: the code before it)."""
    member_steps: int = 0
    active: float = math.nan
    shares: tuple = ()
    path_us: tuple = ()
    median_us: float = math.nan
    mean_us: float = math.nan
    p99_us: float = math.nan
    max_us: float = math.nan
    best_median_us: float = math.nan
    best_p99_us: float = math.nan
    """Median and p99 of each member-step's best time over the repeats (the same
    computation every repeat: simulate is deterministic), the uncontended estimate."""
    floor_us: float = math.nan
    floor_rows: float = math.nan
    simulate_filter_s: float = math.nan
    simulate_plain_s: float = math.nan
    relaxed: int = 0
    failed: int = 0
    others: float = math.nan
    load: tuple = (math.nan, math.nan)
    """The 1-minute load average before the first and after the last timed run."""
    repeats: list = dataclasses.field(default_factory=list)


def filter_treatment(cones: str, solver: str = 'projection'):
    """
    Patch the filter class for one case (a context manager).

    Cone rows ``inner`` or ``exact``; the kinematic filter solving with the ``projection``
    (shipped) or the ``planes`` alone.
    """
    from unittest import mock

    from team_control.numerics.safety.filter import SafetyFilter

    return mock.patch.multiple(SafetyFilter, inner=cones == 'inner',
                               project=solver == 'projection')


def run_in_process(label: str, plan, repeat: int, quiet: Quiet, clock: str = 'wall',
                   cones: str = 'inner', solver: str = 'projection') -> InProcess:
    """Time ``plan``'s closed loop with and without the filter ``repeat`` times each."""
    with filter_treatment(cones, solver):
        out = _run_in_process(label, plan, repeat, quiet, clock, cones)
    out.solver = solver
    return out


def _run_in_process(label: str, plan, repeat: int, quiet: Quiet, clock: str, cones: str
                    ) -> InProcess:
    """:func:`run_in_process` with the cone treatment set."""
    from team_control.numerics.closed_loop import simulate_plan

    sc = plan.scenario
    res = InProcess(label, sc.m, sc.dimension,
                    'command' if sc.kinematic_vehicles else 'lead_command', cones)
    plain = without_filter(plan)
    print(f'bench: {label}: classifying paths, capturing daqp problems', file=sys.stderr,
          flush=True)
    path, problems = classify(plan)
    res.floor_us, res.floor_rows = daqp_floor(problems)
    res.floor_us *= 1e6
    gc.collect()
    gc.freeze()   # as the controllers do after start-up
    filt_s, plain_s, others, medians, means, p99s, maxes = [], [], [], [], [], [], []
    best: np.ndarray | None = None
    load0 = math.nan
    per_path = [[] for _ in PATHS]
    for r in range(repeat):
        order = ('filter', 'plain') if r % 2 == 0 else ('plain', 'filter')
        for which in order:
            before = quiet.wait()
            if which == 'plain':
                _, wall, busy = timed(lambda: simulate_plan(plain))
                plain_s.append(wall)
                continue
            if not filt_s:
                load0 = os.getloadavg()[0]
            with filter_clock(clock):
                run, wall, busy = timed(lambda: simulate_plan(plan))
            filt_s.append(wall)
            others.append(busy)
            log = run.filter_log
            us = log.solve_s * 1e6
            best = us if best is None else np.minimum(best, us)
            medians.append(float(np.median(us)))
            means.append(float(us.mean()))
            p99s.append(float(np.percentile(us, 99)))
            maxes.append(float(us.max()))
            for p in range(len(PATHS)):
                if (path == p).any():
                    per_path[p].append(float(np.median(us[path == p])))
            res.active = float(log.active.mean())
            res.relaxed, res.failed = int(log.relaxed.sum()), int(log.failed.sum())
            res.member_steps = us.size
            print(f'bench: {label} run {r + 1}/{repeat}: simulate {wall:.2f} s, filter median '
                  f'{medians[-1]:.1f} µs, p99 {p99s[-1]:.1f} µs (machine at {before:.2f} '
                  f'cores before, others {busy:.2f})', file=sys.stderr, flush=True)
    gc.unfreeze()
    res.shares = tuple(float((path == p).mean()) for p in range(len(PATHS)))
    res.path_us = tuple(statistics.median(v) if v else math.nan for v in per_path)
    res.median_us, res.p99_us = statistics.median(medians), statistics.median(p99s)
    res.mean_us = statistics.median(means)
    res.max_us = max(maxes)
    if best is not None:
        res.best_median_us = float(np.median(best))
        res.best_p99_us = float(np.percentile(best, 99))
    res.simulate_filter_s = statistics.median(filt_s)
    res.simulate_plain_s = statistics.median(plain_s)
    res.others = max(others)
    res.load = (load0, os.getloadavg()[0])
    res.repeats = list(zip(medians, p99s))
    return res


# ---------------------------------------------------------------------------- price

@dataclasses.dataclass
class Price:
    """One shipped scenario simulated as ``team-control simulate`` does, one vehicle block."""

    scenario: str
    vehicle: str
    m: int = 0
    n: int = 0
    gamma: float = math.nan
    cost: float = math.nan
    predicted: float = math.nan
    terminal_mean: float = math.nan
    terminal_max: float = math.nan
    closest: float = math.nan
    qp_failures: int = 0
    relaxed: int = 0
    max_containment: float = math.nan
    median_us: float = math.nan
    p99_us: float = math.nan
    simulate_s: float = math.nan
    others: float = math.nan


def shipped_scenario(name: str, block: dict | None):
    """Return config/NAME.yaml as the loader reads it, with ``vehicle: block`` added."""
    import yaml

    from team_control.scenario_loader import scenario_from_dict

    path = CONFIG / f'{name}.yaml'
    data = yaml.safe_load(path.read_text())
    if block is not None:
        data['vehicle'] = dict(block)
    return scenario_from_dict(data, source=path)


def run_price(name: str, block: dict | None, quiet: Quiet, clock: str = 'wall',
              cones: str = 'inner') -> Price:
    """Simulate config/NAME.yaml (with ``block``) and take metrics.json's figures."""
    with filter_treatment(cones):
        out = _run_price(name, block, quiet, clock)
    if block is not None and cones != 'inner':
        out.vehicle = f'vehicle, {cones} cones'
    return out


def _run_price(name: str, block: dict | None, quiet: Quiet, clock: str) -> Price:
    """:func:`run_price` with the cone treatment set."""
    from team_control.numerics.closed_loop import simulate_plan
    from team_control.numerics.evaluation.metrics import run_metrics
    from team_control.numerics.vehicle_loop import vehicle_metrics

    plan = make_plan_quietly(shipped_scenario(name, block))
    sc = plan.scenario
    out = Price(name, 'kinematic' if block is None else 'vehicle', sc.m, sc.dimension,
                float(sc.min_separation), predicted=float(plan.predicted_cost))
    quiet.wait()
    with filter_clock(clock):
        run, out.simulate_s, out.others = timed(lambda: simulate_plan(plan))
    log = run.filter_log
    metrics = run_metrics(run.trajectory, plan.tube, sc, plan.predicted_cost, plan.method,
                          plan.plan_id, log.counts() if log is not None else None,
                          cost_inexact=None if run.vehicles is None else 'vehicles',
                          path=run.vehicles.positions_at if run.vehicles is not None else None)
    if run.vehicles is not None:
        metrics.update(vehicle_metrics(run.vehicles, float(sc.min_separation)))
    terminal = np.asarray(metrics['terminal_error'], dtype=float)
    out.cost = float(metrics['closed_loop_cost'])
    out.terminal_mean, out.terminal_max = float(terminal.mean()), float(terminal.max())
    out.closest = float(metrics['min_pairwise_distance'])
    out.qp_failures = int(metrics['qp_failures'])
    out.relaxed = int(metrics['containment_relaxed_steps'])
    out.max_containment = float(metrics['max_containment'])
    if log is not None:
        us = log.solve_s * 1e6
        out.median_us, out.p99_us = float(np.median(us)), float(np.percentile(us, 99))
    print(f'bench: price {name} ({out.vehicle}): simulate {out.simulate_s:.1f} s, J '
          f'{out.cost:.6g}, terminal error {out.terminal_mean:.3f}, closest {out.closest:.4f} '
          f'(others {out.others:.2f})', file=sys.stderr, flush=True)
    return out


def price_table(prices: list[Price]) -> list[str]:
    """Return the table of what a vehicle block costs on each shipped scenario."""
    by = {(p.scenario, p.vehicle): p for p in prices}
    lines = ['| scenario | m | n | vehicle | J | J / J kinematic | J / J exact cones | J / V | '
             'terminal error mean / max | closest approach (γ) | QP failures | relaxed steps | '
             'max containment | filter median / p99 [µs] | simulate [s] |',
             '|---|---:|---:|---|---:|---:|---:|---:|---|---|---:|---:|---:|---:|---:|']
    for p in prices:
        base = by.get((p.scenario, 'kinematic'))
        exact = by.get((p.scenario, 'vehicle, exact cones'))
        ratio = p.cost / base.cost if base is not None and base.cost else math.nan
        to_exact = (p.cost / exact.cost if exact is not None and exact.cost
                    and p.vehicle == 'vehicle' else math.nan)
        lines.append(f'| {p.scenario} | {p.m} | {p.n} | {p.vehicle} | {p.cost:.6g} | '
                     f'{_f(ratio, "{:.3f}")} | {_f(to_exact, "{:.4f}")} | '
                     f'{_f(p.cost / p.predicted, "{:.3f}")} | '
                     f'{p.terminal_mean:.3f} / {p.terminal_max:.3f} | '
                     f'{p.closest:.4f} ({p.gamma:g}) | {p.qp_failures} | {p.relaxed} | '
                     f'{p.max_containment:.3f} | {_f(p.median_us)} / {_f(p.p99_us)} | '
                     f'{p.simulate_s:.1f} |')
    return lines


# ---------------------------------------------------------------------------- flights

def run_flights(repeat: int, steps: int, quiet_wait: float,
                deployments: tuple[str, ...] = DEPLOYMENTS) -> list:
    """Fly the m = 16 flight scenario with and without the filter, alternating."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get(
        'ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'))
    workdir = Path(tempfile.mkdtemp(prefix='bench_safety_'))
    cases = []
    try:
        for r in range(repeat):
            for deployment, filter_ in ((d, f) for d in deployments for f in (
                    ('none', 'barrier') if r % 2 == 0 else ('barrier', 'none'))):
                case = flight.Case(f'safety_{filter_}_m{FLIGHT_M}_{deployment}_{r + 1}',
                                   FLIGHT_M, steps, deployment=deployment)
                case.filter = filter_
                with flight_safety(filter_):
                    flight.run_case(case, workdir, env, quiet_wait)
                metrics = workdir / case.label / 'metrics.json'
                case.metrics = json.loads(metrics.read_text()) if case.status == 0 else {}
                if case.error:
                    print(f'bench: {case.label} failed:\n{case.error}', file=sys.stderr)
                cases.append(case)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return cases


def flight_filter_ran(case) -> bool:
    """Return True when a barrier flight's metrics say the controllers filtered."""
    return case.status == 0 and case.metrics.get('filter_active_steps', 0) > 0


# ---------------------------------------------------------------------------- report

def _f(value: float, fmt: str = '{:.1f}') -> str:
    """Format a number, '–' for nan."""
    return '–' if not math.isfinite(value) else fmt.format(value)


def in_process_tables(results: list[InProcess]) -> list[str]:
    """Return the in-process and simulate tables."""
    lines = ['| scenario | m | n | filter | member-steps | active | filter median [µs] | '
             'p99 [µs] | mean [µs] | max [µs] | best of the repeats: median / p99 [µs] | '
             'daqp floor [µs] (rows) | median / floor | p99 / floor | others (cores) | '
             'load average before / after |',
             '|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    for r in results:
        lines.append(f'| {r.label} | {r.m} | {r.n} | {method(r)} | {r.member_steps} | '
                     f'{r.active:.1%} | {_f(r.median_us)} | {_f(r.p99_us)} | {_f(r.mean_us)} | '
                     f'{_f(r.max_us, "{:.0f}")} | '
                     f'{_f(r.best_median_us)} / {_f(r.best_p99_us)} | '
                     f'{_f(r.floor_us)} ({_f(r.floor_rows, "{:.0f}")}) | '
                     f'{_f(r.median_us / r.floor_us, "{:.2f}")} | '
                     f'{_f(r.p99_us / r.floor_us, "{:.2f}")} | {r.others:.2f} | '
                     f'{r.load[0]:.2f} / {r.load[1]:.2f} |')
    lines += ['', 'Paths (share of member-steps, median time of one call [µs]); relaxed = '
              'containment given up, failed = fallback u = 0:', '',
              '| scenario | m | filter | ' + ' | '.join(PATHS) + ' | relaxed | failed |',
              '|---|---:|---|' + '---:|' * (len(PATHS) + 2)]
    for r in results:
        cells = [f'{share:.1%}: {_f(us)}' for share, us in zip(r.shares, r.path_us)]
        lines.append(f'| {r.label} | {r.m} | {method(r)} | ' + ' | '.join(cells)
                     + f' | {r.relaxed} | {r.failed} |')
    solvers = [(r, planes_alone(results, r)) for r in results
               if r.method == 'command' and r.solver == 'projection']
    if any(base is not None for _, base in solvers):
        lines += ['', 'The kinematic filter with the closed-form projection (as shipped) against '
                  'the cutting planes alone (the code before it, bit for bit; same scenario and '
                  'plan, this run; µs per member-step):', '',
                  '| scenario | planes alone: median / p99 (best: median / p99) | projection: '
                  'median / p99 (best: median / p99) | median projection / planes | p99 '
                  'projection / planes | best p99 projection / planes | 2–5 QPs: planes / '
                  'projection | conic: planes / projection |',
                  '|---|---:|---:|---:|---:|---:|---:|---:|']
        for r, base in solvers:
            if base is None:
                continue
            lines.append(
                f'| {r.label} | {_f(base.median_us)} / {_f(base.p99_us)} '
                f'({_f(base.best_median_us)} / {_f(base.best_p99_us)}) | {_f(r.median_us)} / '
                f'{_f(r.p99_us)} ({_f(r.best_median_us)} / {_f(r.best_p99_us)}) | '
                f'{_f(r.median_us / base.median_us, "{:.2f}")} | '
                f'{_f(r.p99_us / base.p99_us, "{:.2f}")} | '
                f'{_f(r.best_p99_us / base.best_p99_us, "{:.2f}")} | '
                f'{base.shares[2]:.1%} / {r.shares[2]:.1%} | '
                f'{base.shares[3]:.1%} / {r.shares[3]:.1%} |')
    cones = [(r, exact_cones(results, r)) for r in results
             if r.method == 'lead_command' and r.cones == 'inner']
    if any(base is not None for _, base in cones):
        lines += ['', 'The cone rows as inner polytopes (one QP) against the exact treatment '
                  '(cutting planes, conic fallback; same scenario and plan, this run; µs per '
                  'member-step):', '',
                  '| scenario | exact: median / p99 (best p99) | inner: median / p99 (best p99) '
                  '| median inner / exact | p99 inner / exact | best p99 inner / exact | '
                  'one QP: exact / inner | conic: exact / inner |',
                  '|---|---:|---:|---:|---:|---:|---:|---:|']
        for r, base in cones:
            if base is None:
                continue
            lines.append(
                f'| {r.label} | {_f(base.median_us)} / {_f(base.p99_us)} '
                f'({_f(base.best_p99_us)}) | {_f(r.median_us)} / {_f(r.p99_us)} '
                f'({_f(r.best_p99_us)}) | {_f(r.median_us / base.median_us, "{:.2f}")} | '
                f'{_f(r.p99_us / base.p99_us, "{:.2f}")} | '
                f'{_f(r.best_p99_us / base.best_p99_us, "{:.2f}")} | '
                f'{base.shares[1]:.1%} / {r.shares[1]:.1%} | '
                f'{base.shares[3]:.1%} / {r.shares[3]:.1%} |')
    from team_control.numerics.safety.filter import SafetyFilter

    shipped = 'inner' if SafetyFilter.inner else 'exact'
    pairs = [(r, today(results, r)) for r in results
             if r.method == 'lead_command' and r.cones == shipped]
    if pairs:
        lines += ['', f"The vehicle-aware filter as shipped ({shipped} cones) against today's "
                  '(same scenario and plan, this run; µs per member-step):', '',
                  '| scenario | m | n | vehicle block | today: median / p99 (best p99) | '
                  "vehicle-aware: median / p99 (best p99) | median / today's | p99 / today's | "
                  "best p99 / today's | p99 / its daqp floor |",
                  '|---|---:|---:|---|---:|---:|---:|---:|---:|---:|']
        for r, base in pairs:
            block = FAMILY_VEHICLE if r.n == 3 else VEHICLE
            lines.append(
                f'| {r.label} | {r.m} | {r.n} | τ {block["velocity_time_constant"]:g} s, '
                f'ℓ {block["command_latency"]:g} s, a {block["pose_latency"]:g} s | '
                + (f'{_f(base.median_us)} / {_f(base.p99_us)} ({_f(base.best_p99_us)}) | '
                   if base else '– | ')
                + f'{_f(r.median_us)} / {_f(r.p99_us)} ({_f(r.best_p99_us)}) | '
                + (f'{_f(r.median_us / base.median_us, "{:.2f}")} | '
                   f'{_f(r.p99_us / base.p99_us, "{:.2f}")} | '
                   f'{_f(r.best_p99_us / base.best_p99_us, "{:.2f}")} | '
                   if base else '– | – | – | ')
                + f'{_f(r.p99_us / r.floor_us, "{:.1f}")} |')
    lines += ['', '| scenario | m | simulate without filter [s] | with filter [s] | '
              'with / without |', '|---|---:|---:|---:|---:|']
    for r in results:
        lines.append(f'| {r.label} | {r.m} | {r.simulate_plain_s:.3f} | '
                     f'{r.simulate_filter_s:.3f} | '
                     f'{r.simulate_filter_s / r.simulate_plain_s:.1f}× |')
    return lines


def method(r: InProcess) -> str:
    """Return the filter column of a row: the method, and its solver or cone treatment."""
    return (f'{r.method} ({r.solver})' if r.method == 'command'
            else f'{r.method} ({r.cones} cones)')


def exact_cones(results: list[InProcess], r: InProcess) -> InProcess | None:
    """Return the exact-cones row of the scenario of an inner-polytope row, if measured."""
    return next((b for b in results if b.method == r.method and b.cones == 'exact'
                 and b.m == r.m and b.n == r.n and b.label == r.label), None)


def today(results: list[InProcess], r: InProcess) -> InProcess | None:
    """Return today's filter's row of the scenario of a vehicle-aware row, if measured."""
    return next((b for b in results if b.method == 'command' and b.solver == 'projection'
                 and b.m == r.m and b.n == r.n
                 and b.label.split(' (')[0] == r.label.split(' (')[0].removesuffix(', vehicles')),
                None)


def planes_alone(results: list[InProcess], r: InProcess) -> InProcess | None:
    """Return the planes-alone row of the scenario of a kinematic projection row, if measured."""
    return next((b for b in results if b.method == 'command' and b.solver == 'planes'
                 and b.label == r.label), None)


def flight_tables(cases: list) -> list[str]:
    """Return bench/flight.py's table of the flights and the filter's own columns."""
    lines = flight.table(cases)
    lines += ['', '| case | safety.filter | status | flight portion (s) | × real time | '
              'filter active member-steps | max speed used (max_speed) | qp failures | '
              'CPU of the controllers per member-step [µs] | filter in the controllers: '
              'median / worst p99 [µs] |',
              '|---|---|---|---:|---:|---:|---:|---:|---:|---:|']
    for case in cases:
        m = case.metrics
        wall = case.flight.get('flight_wall_s', math.nan) if case.status == 0 else math.nan
        lines.append(f'| {case.label} | {case.filter} | {case.status} | {_f(wall, "{:.2f}")} | '
                     f'{_f(flight.FLIGHT_SECONDS / wall, "{:.2f}")} | '
                     f'{m.get("filter_active_steps", "–")} | '
                     f'{_f(m.get("max_speed_used", math.nan), "{:.3f}")} '
                     f'({FLIGHT_MAX_SPEED:g}) | {m.get("qp_failures", "–")} | '
                     f'{_f(controller_us(case) if case.status == 0 else math.nan, "{:.0f}")} | '
                     f'{in_flight(case)} |')
    return lines


def in_flight(case) -> str:
    """Return 'median / worst p99' of the members' filter times in a flight (fly's metrics)."""
    solve = case.flight.get('filter_solve_us', {}) if case.status == 0 else {}
    if not solve:
        return '–'
    median = statistics.median(t.get('median', math.nan) for t in solve.values())
    return f'{median:.1f} / {max(t.get("p99", math.nan) for t in solve.values()):.1f}'


def controller_us(case) -> float:
    """Return the controllers' CPU time per member-step during the flight portion [µs]."""
    wall = case.flight.get('flight_wall_s', math.nan)
    return 1e6 * case.cores.get('controllers', math.nan) * wall / (case.steps * case.m)


def goal_lines(results: list[InProcess], cases: list | None) -> list[str]:
    """Return the goal lines (MET / NOT MET / NOT MEASURED)."""
    lines = []
    for r in results:
        if r.m == GOAL_M:
            verdict = 'MET' if r.p99_us <= GOAL_P99_US else 'NOT MET'
            best = 'MET' if r.best_p99_us <= GOAL_P99_US else 'NOT MET'
            lines.append(f'- in process, {r.label} ({method(r)}): filter p99 {r.p99_us:.1f} µs '
                         f'per member per step (median {r.median_us:.1f} µs; the best of the '
                         f'repeats of each member-step: p99 {r.best_p99_us:.1f} µs, median '
                         f'{r.best_median_us:.1f} µs; daqp floor {r.floor_us:.1f} µs; 2–5 QPs '
                         f'on {r.shares[2]:.1%}, conic fallback on {r.shares[3]:.1%} of '
                         f'member-steps), goal ≤ {GOAL_P99_US:g} µs: {verdict} (best of the '
                         f'repeats: {best})')
    for r in results:
        base = planes_alone(results, r) if r.method == 'command' else None
        if base is not None and r.solver == 'projection':
            lines.append(f'- {r.label}: the projection against the planes alone, this run: '
                         f'median {r.median_us:.1f} / {base.median_us:.1f} µs '
                         f'({r.median_us / base.median_us:.2f}×), p99 {r.p99_us:.1f} / '
                         f'{base.p99_us:.1f} µs ({r.p99_us / base.p99_us:.2f}×), best of the '
                         f'repeats p99 {r.best_p99_us:.1f} / {base.best_p99_us:.1f} µs')
    for r in results:
        base = exact_cones(results, r) if r.cones == 'inner' and r.method != 'command' else None
        if base is not None:
            lines.append(f'- {r.label}: the inner polytopes against the exact cones, this run: '
                         f'median {r.median_us:.1f} / {base.median_us:.1f} µs '
                         f'({r.median_us / base.median_us:.2f}×), p99 {r.p99_us:.1f} / '
                         f'{base.p99_us:.1f} µs ({r.p99_us / base.p99_us:.2f}×)')
    for r in results:
        if r.m == SIMULATE_M:
            lines.append(f'- simulate at m = {r.m} ({r.label}): with the filter '
                         f'{r.simulate_filter_s:.2f} s, without {r.simulate_plain_s:.3f} s '
                         f'({r.simulate_filter_s / r.simulate_plain_s:.0f}×)')
    if cases is not None:
        for deployment in [d for d in DEPLOYMENTS if any(c.deployment == d for c in cases)]:
            lines += flight_goal_lines(results, [c for c in cases if c.deployment == deployment],
                                       deployment)
        contended = [c.label for c in cases if c.background > CONTENDED]
        if contended:
            lines.append(f'- contended flights (others > {CONTENDED} cores): '
                         f'{", ".join(contended)}')
    contended = [r.label for r in results if r.others > CONTENDED]
    if contended:
        lines.append(f'- contended in-process runs (others > {CONTENDED} cores in some '
                     f'repeat): {", ".join(contended)}')
    return lines


def flight_goal_lines(results: list[InProcess], cases: list, deployment: str) -> list[str]:
    """Return the flight goal's lines of one deployment's flights."""
    lines: list[str] = []
    barrier = [c for c in cases if c.filter == 'barrier']
    plain = [c for c in cases if c.filter == 'none' and c.status == 0]
    failed = [c for c in barrier if c.status != 0]
    unfiltered = [c for c in barrier if c.status == 0 and not flight_filter_ran(c)]
    ok = [c for c in barrier if flight_filter_ran(c)]
    if failed:
        lines.append(f'- FLY WITH THE FILTER FAILED in {len(failed)} of {len(barrier)} '
                     f'flights (status {", ".join(str(c.status) for c in failed)}); see '
                     'stderr for the end of its output')
    if unfiltered:
        lines.append(f'- in {len(unfiltered)} of {len(barrier)} barrier flights the '
                     'controllers did NOT filter (metrics.json filter_active_steps = 0; '
                     'max speed used ' + ', '.join(
                         f'{c.metrics.get("max_speed_used", math.nan):.2f}'
                         for c in unfiltered) + f' against max_speed {FLIGHT_MAX_SPEED:g}): '
                     'the ROS controllers do not run the filter yet')
    if ok and plain:
        walls = [c.flight['flight_wall_s'] for c in ok]
        plain_walls = [c.flight['flight_wall_s'] for c in plain]
        ratio = statistics.median(plain_walls) / statistics.median(walls)
        lines.append(f'- lockstep m = {FLIGHT_M} ({deployment}) with the filter at {ratio:.2f}× '
                     'the speed of the same flight without it (flight portion, medians of '
                     f'{len(ok)} / '
                     f'{len(plain)} flights: {statistics.median(walls):.2f} s / '
                     f'{statistics.median(plain_walls):.2f} s), goal ≥ '
                     f'{GOAL_FLIGHT_RATIO:g}×: '
                     f'{"MET" if ratio >= GOAL_FLIGHT_RATIO else "NOT MET"}')
        flown = [r for r in results if r.label.startswith('flight') and r.method == 'command'
                 and r.solver == 'projection']
        extra = (statistics.median(controller_us(c) for c in ok)
                 - statistics.median(controller_us(c) for c in plain))
        lines.append(f'- {deployment}: the controllers used {extra:+.0f} µs of CPU per '
                     'member-step with the filter (medians); in process the filter itself takes '
                     + (f'{flown[0].mean_us:.0f} µs per member-step on average'
                        if flown else '(not measured)'))
    else:
        lines.append(f'- lockstep m = {FLIGHT_M} ({deployment}) with the filter against without '
                     'it: NOT MEASURED (no flight with a working filter'
                     + ('' if plain else ', or none without it') + ')')
    return lines


def solver_lines() -> list[str]:
    """Return the solvers' versions and the probe of bench/_machine.py (the report's head)."""
    from importlib.metadata import PackageNotFoundError, version

    from _machine import describe, probe_ms

    versions = []
    for package in ('daqp', 'clarabel'):
        try:
            versions.append(f'{package} {version(package)}')
        except PackageNotFoundError:
            versions.append(f'{package} (not installed)')
    return [f'- {describe()}', f'- {", ".join(versions)}; probe (bench/_machine.py) '
            f'{probe_ms():.1f} ms']


def main(argv: list[str] | None = None) -> int:
    """Run the in-process cases and the flights, print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--quick', action='store_true',
                        help='short run: m = 3, 16, 1 repeat, one pair of flights')
    parser.add_argument('--repeat', type=int, default=None,
                        help='timed in-process repeats per case (default 3; 1 with --quick)')
    parser.add_argument('--ms', default=None, help='family member counts (default 3,16,100)')
    parser.add_argument('--max-speed', type=float, default=MAX_SPEED,
                        help=f'safety.max_speed of the family (default {MAX_SPEED:g})')
    parser.add_argument('--separation', type=float, default=SEPARATION,
                        help=f'min_separation γ of the family (default {SEPARATION:g})')
    parser.add_argument('--flight-repeat', type=int, default=None,
                        help='flight pairs (default 3; 1 with --quick)')
    parser.add_argument('--flight-steps', type=int, default=STEPS)
    parser.add_argument('--no-flight', action='store_true', help='skip the flights')
    parser.add_argument('--deployments', default=','.join(DEPLOYMENTS),
                        help='controllers of the flights: separate (a process per member), '
                             'composed (fly --compose), or both (default '
                             f'{",".join(DEPLOYMENTS)})')
    parser.add_argument('--no-vehicles', action='store_true',
                        help='skip the vehicle-aware filter in process')
    parser.add_argument('--no-price', action='store_true',
                        help='skip the price of a vehicle block on the shipped scenarios')
    parser.add_argument('--price-scenarios', default=','.join(PRICE_SCENARIOS),
                        help='config/ scenarios of the price table (default: '
                             f'{",".join(PRICE_SCENARIOS)})')
    parser.add_argument('--clock', choices=('wall', 'cpu'), default='wall',
                        help='clock of the per-call filter times: wall (as shipped, default) '
                             "or cpu (the thread's CPU time: preemption on a shared machine "
                             'is not counted)')
    parser.add_argument('--quiet-wait', type=float, default=30.0,
                        help='wait at most this many s for a quiet machine before each '
                             'timed run (default 30)')
    parser.add_argument('--quiet-budget', type=float, default=240.0,
                        help='total seconds of such waits (default 240)')
    args = parser.parse_args(argv)
    ms = tuple(int(m) for m in args.ms.split(',')) if args.ms else (
        MS_QUICK if args.quick else MS_FULL)
    repeat = args.repeat or (1 if args.quick else 3)
    flight_repeat = args.flight_repeat or (1 if args.quick else 3)
    quiet = Quiet(args.quiet_wait, args.quiet_budget)

    from team_control.scenario_loader import scenario_from_dict

    started = time.perf_counter()
    print('## bench/safety.py\n')
    print('\n'.join(machine_lines(dict(os.environ))))
    print('\n'.join(solver_lines()))
    print(f'- family: bench/_scenarios.py, {STEPS} steps, γ = {args.separation:g}, max_speed '
          f'{args.max_speed:g}, rate 1, right_hand; flight scenario: bench/flight.py m = '
          f'{FLIGHT_M}, max_speed {FLIGHT_MAX_SPEED:g}; in-process repeats {repeat}; filter '
          f'times on the {args.clock} clock; vehicle '
          f'blocks: {VEHICLE} (flight scenario, price table), {FAMILY_VEHICLE} (family)\n')
    results = []
    for m in ms:
        print(f'bench: planning the family at m = {m}', file=sys.stderr, flush=True)
        scenario = family_scenario(m, STEPS, args.separation, args.max_speed)
        plan = make_plan_quietly(scenario)
        for solver in (('planes', 'projection') if m == GOAL_M else ('projection',)):
            results.append(run_in_process(f'family m = {m}', plan, repeat, quiet, args.clock,
                                          solver=solver))
        del plan
        gc.collect()
        if m == GOAL_M and not args.no_vehicles:
            plan = make_plan_quietly(with_vehicle(scenario, FAMILY_VEHICLE))
            for cones in ('exact', 'inner'):
                results.append(run_in_process(f'family m = {m}, vehicles', plan, repeat,
                                              quiet, args.clock, cones))
            del plan
            gc.collect()
    scenario = scenario_from_dict(flight_scenario(FLIGHT_M, args.flight_steps, 'barrier'))
    plan = make_plan_quietly(scenario)
    for solver in ('planes', 'projection'):
        results.append(run_in_process(f'flight m = {FLIGHT_M} (2-D)', plan, repeat, quiet,
                                      args.clock, solver=solver))
    del plan
    if not args.no_vehicles:
        plan = make_plan_quietly(with_vehicle(scenario, VEHICLE))
        for cones in ('exact', 'inner'):
            results.append(run_in_process(f'flight m = {FLIGHT_M}, vehicles (2-D)', plan,
                                          repeat, quiet, args.clock, cones))
        del plan
    gc.collect()
    print('\n'.join(in_process_tables(results)))
    if not args.no_price:
        prices = []
        for name in (n for n in args.price_scenarios.split(',') if n):
            for block, cones in ((None, 'inner'), (VEHICLE, 'exact'), (VEHICLE, 'inner')):
                prices.append(run_price(name, block, quiet, args.clock, cones))
        print(f'\nThe price of a vehicle block ({VEHICLE}) on the shipped scenarios '
              "(`simulate`, metrics.json's figures; with the block the closest approach is on "
              'the true continuous paths and J that of the commands on the plan grid):\n')
        print('\n'.join(price_table(prices)))
    cases = None
    if not args.no_flight:
        cases = run_flights(flight_repeat, args.flight_steps, args.quiet_wait,
                            tuple(d for d in args.deployments.split(',') if d))
        print(f'\nFlights through `team-control fly` (lockstep m = {FLIGHT_M}, '
              f'{args.flight_steps} steps, {flight.FLIGHT_SECONDS:g} s; filter barrier vs none)\n')
        print('\n'.join(flight_tables(cases)))
    print()
    print('\n'.join(goal_lines(results, cases)))
    print(f'\n(bench time {time.perf_counter() - started:.0f} s; load average at the end '
          f'{os.getloadavg()[0]:.2f})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
