"""
Run directories: what ``simulate`` (and ``fly``) writes, and reading them back.

    DIR/metrics.json     docs/interface.md §3
    DIR/trajectory.csv   docs/interface.md §3
    DIR/scenario.yaml    the scenario file the run used (so the tube can be rebuilt)
    DIR/figures/*.png
    DIR/bag/             ``fly``: the rosbag2 bag of the flight (:mod:`team_control.records.bag`)

``report`` and ``plot`` also take a bag directory itself, or a DIR that has only
``bag/``: the metrics and the figures are then computed from the bag.
"""

from __future__ import annotations

from collections.abc import Callable
import json
from pathlib import Path
import shutil
from typing import Any, TYPE_CHECKING

import numpy as np
from team_control.errors import BadInput
from team_control.numerics.core.trajectory import RunRecord, Trajectory, TubeSamples
from team_control.numerics.tube.build import build_tube
from team_control.numerics.tube.ellipsoid import Tube
from team_control.scenario import Scenario

if TYPE_CHECKING:
    from team_control.numerics.vehicle_loop import VehicleRun
    from team_control.numerics.world.dynamics import LinearModel

PathAt = Callable[[np.ndarray], np.ndarray]
"""The members' positions (P, m, n) at any plan times (P,) of the flight."""

METRICS = 'metrics.json'
TRAJECTORY = 'trajectory.csv'
SCENARIO = 'scenario.yaml'
FIGURES = 'figures'
BAG = 'bag'


def tube_samples(tube: Tube, t: np.ndarray) -> TubeSamples:
    """Sample the tube at times ``t``."""
    q, Q = tube.evaluate(t)
    return TubeSamples(t=np.asarray(t, dtype=float), q=q, Q=Q)


RECORDED = 'the recorded poses of the bag at the control steps'
"""Figure 4's note for a flight read back from its bag: what the bag holds."""


def run_record(scenario: Scenario, tube: Tube, trajectory: Trajectory,
               filter_active: np.ndarray | None = None, vehicles: VehicleRun | None = None,
               recorded: bool = False) -> RunRecord:
    """
    Collect what the figures need of a run (``filter_active``: (steps, m) bool, or None).

    Where the members were between grid points (RunRecord.path, closest, source; Figure 4):

    - ``vehicles`` (``simulate`` of a ``vehicle`` block): their TRUE continuous paths
      (:meth:`VehicleRun.positions_at`) and the exact closest approach on them
      (:func:`~team_control.numerics.vehicle_loop.closest_approach_exact`, as metrics.json);
    - a vehicle block without the run (a run directory read back): the true positions at
      the grid times only, straight between them (chords), and said so;
    - a ``dynamics`` block: the model's paths from each sample and the exact closest
      approach on them (:func:`~team_control.numerics.evaluation.metrics.closest_approach`);
    - otherwise the straight segments x_k + s u_k, exact for x' = u.

    ``recorded``: the trajectory is a bag's (``fly``, ``plot BAG``): Figure 4 says the
    distances are of its recorded poses.
    """
    from team_control.numerics.evaluation.metrics import closest_approach

    path: PathAt | None = None
    closest: tuple[float, int, int, float] | None = None
    source = ''
    curved = False
    if vehicles is not None:
        from team_control.numerics.vehicle_loop import closest_approach_exact

        path, closest = vehicles.positions_at, closest_approach_exact(vehicles)
        source = ('the TRUE continuous paths of the vehicles (lag, latency, own clocks); '
                  'closest approach exact')
    elif not scenario.kinematic_vehicles:
        # the computed commands are not how a lagging vehicle moved: the chords between
        # its sampled positions, and their exact closest approach
        chords = Trajectory(t=trajectory.t, x=trajectory.x,
                            u=np.diff(trajectory.x, axis=0) / np.diff(trajectory.t)[:, None, None],
                            names=trajectory.names)
        d, (i, j), t = closest_approach(chords)
        path, closest = _chords(trajectory), (d, i, j, t)
        source = ('the true positions at the control steps only, straight between them '
                  "(not the vehicles' paths: simulate draws those)")
    else:
        from team_control.numerics.safety.watch import model_of

        model = model_of(scenario.dynamics)
        if model is not None:
            d, (i, j), t = closest_approach(trajectory, scenario.dynamics)
            path, closest, curved = _model_path(trajectory, model), (d, i, j, t), True
            source = "the model's paths (dynamics block); closest approach exact"
    if recorded:
        source = RECORDED + (", the model's paths (dynamics block) between them; closest "
                             'approach exact' if curved else ', straight between them')
    return RunRecord(name=scenario.name, trajectory=trajectory,
                     tube=tube_samples(tube, trajectory.t), targets=scenario.targets,
                     min_separation=scenario.min_separation, filter_active=filter_active,
                     path=path, closest=closest, source=source)


def _chords(trajectory: Trajectory) -> PathAt:
    """Return the positions at any times on the chords between grid samples (np.interp)."""
    t, x = trajectory.t, trajectory.x

    def at(times: np.ndarray) -> np.ndarray:
        flat = x.reshape(len(t), -1)
        out = np.stack([np.interp(times, t, flat[:, c]) for c in range(flat.shape[1])], axis=1)
        return out.reshape(len(times), *x.shape[1:])
    return at


def _model_path(trajectory: Trajectory, model: LinearModel) -> PathAt:
    """Return the positions at any times on a dynamics model's paths from each grid sample."""
    from team_control.numerics.safety.watch import path_points

    t = trajectory.t

    def at(times: np.ndarray) -> np.ndarray:
        times = np.clip(np.asarray(times, dtype=float), t[0], t[-1])
        k = np.clip(np.searchsorted(t, times, side='right') - 1, 0, trajectory.steps - 1)
        out: np.ndarray = path_points(model, t, trajectory.x[k], trajectory.u[k], k, times)
        return out
    return at


def write_run(out: Path, scenario: Scenario, tube: Tube, trajectory: Trajectory,
              metrics: dict[str, Any], figures: bool = True,
              filter_active: np.ndarray | None = None, vehicles: VehicleRun | None = None,
              recorded: bool = False) -> list[Path]:
    """
    Write metrics, trajectory, the scenario and (optionally) the figures into ``out``.

    ``vehicles``, ``recorded``: where the members were between grid points, as
    :func:`run_record`.
    """
    from team_control.records.trajectory_csv import write_trajectory_csv

    out.mkdir(parents=True, exist_ok=True)
    written = []
    path = out / METRICS
    path.write_text(json.dumps(metrics, indent=2) + '\n')
    written.append(path)
    path = out / TRAJECTORY
    write_trajectory_csv(path, trajectory)
    written.append(path)
    path = out / SCENARIO
    if scenario.source is not None and Path(scenario.source).resolve() != path.resolve():
        shutil.copyfile(scenario.source, path)
        written.append(path)
    if figures:
        from team_control.records.figures import draw_figures

        written += draw_figures(run_record(scenario, tube, trajectory, filter_active,
                                           vehicles, recorded), out / FIGURES)
    return written


def flight_bag(source: Path) -> Path | None:
    """Return the bag to read for ``source``: itself if a bag, else DIR/bag (a ``fly`` run)."""
    from team_control.records.bag import is_bag

    if is_bag(source):
        return source
    if source.is_dir() and is_bag(source / BAG):
        return source / BAG
    return None


def read_metrics(source: Path) -> dict[str, Any]:
    """metrics.json of a run directory; computed from the bag for a bag or a DIR with only bag/."""
    path = source / METRICS if source.is_dir() else source
    if not path.is_file():
        bag = flight_bag(source)
        if bag is not None:
            from team_control.records.bag import flight_metrics, read_flight

            return flight_metrics(read_flight(bag))
        raise BadInput(f'{source}: no {METRICS} here (expected a run directory or a bag)')
    metrics: dict[str, Any] = json.loads(path.read_text())
    return metrics


def read_record(source: Path) -> RunRecord:
    """Rebuild the figures' input from a run directory (trajectory + scenario) or a bag."""
    from team_control.records.trajectory_csv import read_trajectory_csv
    from team_control.scenario_loader import load_scenario

    if not all((source / name).is_file() for name in (TRAJECTORY, SCENARIO)):
        bag = flight_bag(source)
        if bag is not None:
            from team_control.records.bag import read_flight

            flight = read_flight(bag)
            scenario = flight.scenario
            tube = build_tube(scenario.ellipsoid, scenario.horizon)
            return run_record(scenario, tube, flight.trajectory, flight.filter_active,
                              recorded=True)
    for name in (TRAJECTORY, SCENARIO):
        if not (source / name).is_file():
            raise BadInput(f'{source}: no {name} here (expected a run directory or a bag)')
    scenario = load_scenario(source / SCENARIO)
    trajectory = read_trajectory_csv(source / TRAJECTORY)
    tube = build_tube(scenario.ellipsoid, scenario.horizon)
    return run_record(scenario, tube, trajectory)


def _safety_lines(metrics: dict[str, Any]) -> list[str]:
    """Report lines of the safety filter keys (docs/interface.md §3)."""
    limits = [r for r in metrics.get('max_speed') or [] if r is not None]
    limit = f'max_speed {max(limits):g}' if limits else 'no max_speed'
    lines = [f"  safety filter              {metrics['safety_filter']}",
             f"  max speed used             {metrics['max_speed_used']:.6g}  ({limit}; "
             f"{'ok' if metrics.get('speed_ok', True) else 'EXCEEDED'})"]
    if metrics['safety_filter'] != 'none':
        lines += [f"  filter active              {metrics['filter_active_steps']} member-steps, "
                  f"max |u − u_LQ| {metrics['max_filter_deviation']:.6g}",
                  f"  containment relaxed        {metrics['containment_relaxed_steps']} "
                  'member-steps',
                  f"  QP failures (fallback u=0) {metrics['qp_failures']} member-steps"]
    late = {name: t for name, t in (metrics.get('tube_entry_time') or {}).items()
            if t is None or t > metrics.get('tube_entry_time_start', 0.0)}
    for name, t in late.items():
        where = ('never settles inside the tube' if t is None
                 else f'inside the tube from t = {t:.6g}')
        lines.append(f'  {name:10s} {where}')
    return lines


def format_metrics(metrics: dict[str, Any]) -> list[str]:
    """Human-readable lines of a metrics dictionary."""
    lines = [f"{metrics.get('scenario', '?')}: {metrics['steps']} steps, dt = {metrics['dt']:g}, "
             f"method {metrics['method']}",
             f"  predicted cost V(t0, X0)   {metrics['predicted_cost']:.12g}",
             f"  closed-loop cost J         {metrics['closed_loop_cost']:.12g}",
             f"  min pairwise distance      {metrics['min_pairwise_distance']:.6g}  "
             f"({'ok' if metrics['separation_ok'] else 'VIOLATED'} against γ = "
             f"{metrics.get('min_separation', float('nan')):g})",
             f"  max containment            {metrics['max_containment']:.6g}  "
             f"({'inside' if metrics['contained_ok'] else 'OUTSIDE'} the tube: ≤ 1 is inside)"]
    if metrics.get('closed_loop_cost_exact') is False:
        lines.insert(3, '    NOT EXACT: J is not the cost of the controls applied: '
                        f"{metrics.get('closed_loop_cost_inexact_reason')}")
    if 'safety_filter' in metrics:
        lines += _safety_lines(metrics)
    missing = metrics.get('missing_steps') or {}
    if missing:
        lines.insert(1, "  MISSING from the bag (the recorder's check): " + ', '.join(
            f'{topic} {count} steps' for topic, count in sorted(missing.items())))
    if metrics.get('complete') is False:
        lines.insert(1, f"  INCOMPLETE flight ({metrics['steps']} steps flown): "
                        f"{metrics.get('problem', '?')}")
    names = metrics.get('members') or [f'member {i + 1}'
                                       for i in range(len(metrics['terminal_error']))]
    stalls = metrics.get('stall_time') or [None] * len(names)
    for name, pos, err, stall in zip(names, metrics['terminal_positions'],
                                     metrics['terminal_error'], stalls):
        stalled = '' if not stall else f'  STALLED {stall:.3g} (plan time, longest)'
        lines.append(f'  {name:10s} terminal {np.round(pos, 6).tolist()}  error {err:.3g}'
                     + stalled)
    return lines
