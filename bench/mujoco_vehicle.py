"""
The shipped scenarios flown by MuJoCo quadrotors that know their vehicle.

    python bench/mujoco_vehicle.py [--scenarios paper_fig1,...] [--gusts 0.3,0.1,7]

For every scenario of config/ (paper_fig1, paper_fig2, paper_fig3, swarm3d,
crowded_swap), what ``team-control simulate`` does with ``flight: {backend: mujoco}``
added and nothing else: the vehicle derived from flight.quadrotor
(numerics/safety/quadrotor_vehicle.py), the team-fit check with its bounds (exit 2 is reported
with its line), and the lead-point filter with each member's reference tracker
(numerics/quadrotor_loop.py). Then the same with gusts (``wind.gusts`` {intensity σ,
correlation_time, seed}, plan units: by default σ = 0.3 m/s at the shipped scales, 1 s,
seed 7) whose bound is declared in the ``vehicle`` block, ``max_disturbance`` = 5σ
[m/s] (the realised largest gust is printed beside it). One markdown row per flight:

- closest: the minimum distance on the quadrotors' states at every physics step
  (exact on the segments between them), against γ;
- containment: the largest level on those states (≤ 1 inside); after entry: the
  largest level of each member after it entered the tube for good (Figure 2 starts
  outside), "never" if one did not;
- QP failures, the terminal error (mean / max over members, plan units) against the
  kinematic flight of the shipped scenario, and J against it;
- |x − q| and |p − q|: the largest tracking error and lead-point stray seen, against
  the bounds the filter allowed for (ρ, E);
- CPU: the process time of ``simulate``'s closed loop (the characterisation of the
  vehicle, cached per process, is printed once per scenario).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

import numpy as np
from team_control.errors import ScenarioConflict
from team_control.numerics.closed_loop import simulate_plan
from team_control.numerics.evaluation.metrics import run_metrics
from team_control.numerics.plan import make_plan
from team_control.numerics.safety.fit import team_fit
from team_control.numerics.world.wind import wind_of
from team_control.scenario_loader import scenario_from_dict
import yaml

CONFIG = Path(__file__).resolve().parents[1] / 'config'
DECLARED = 5.0
"""The gusts' declared bound ``max_disturbance`` in σ (2-D: P(|w| > 5σ) = e^{−12.5})."""
SCENARIOS = ('paper_fig1', 'paper_fig2', 'paper_fig3', 'swarm3d', 'crowded_swap')


def scenario(name: str, mujoco: bool, gusts: tuple[float, float, int] | None = None):
    """
    Return config/<name>.yaml, with ``flight.backend: mujoco`` and the gusts if asked.

    With gusts and mujoco, ``vehicle: {max_disturbance: 5σ}`` declares their bound (the
    kinematic flight takes no block: its vehicle loop has no wind).
    """
    data = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    if mujoco:
        data['flight']['backend'] = 'mujoco'
    if gusts is not None:
        sigma, correlation, seed = gusts
        data['wind'] = {'gusts': {'intensity': sigma, 'correlation_time': correlation,
                                  'seed': int(seed)}}
        if mujoco:
            speed = data['flight']['length_scale'] / data['flight']['time_scale']
            data['vehicle'] = {'max_disturbance': DECLARED * sigma * speed}
    return scenario_from_dict(data)


def after_entry(run, tube, entered: dict) -> float | None:
    """Return the largest level on the physics-step states after each member's entry."""
    times, level = run.containment(tube)
    worst = 0.0
    for i, name in enumerate(run.trajectory.names):
        t = entered.get(name)
        if t is None:
            return None
        worst = max(worst, float(level[times >= t, i].max()))
    return worst


def largest_gust(sc, run) -> float:
    """Return the largest |w| [m/s] of the scenario's gusts at the run's physics steps."""
    wind = wind_of(sc)
    if wind is None:
        return 0.0
    speed = sc.flight.length_scale / sc.flight.time_scale
    return max(float(np.linalg.norm(wind(run.positions[k], float(t)), axis=1).max()) * speed
               for k, t in enumerate(run.times[:-1]))


def fly(sc):
    """Return (metrics, run, plan, cpu seconds) of ``simulate`` on ``sc``, or the refusal."""
    plan = make_plan(sc)
    try:
        team_fit(plan).raise_errors()
    except ScenarioConflict as error:
        return str(error), None, plan, 0.0
    started = time.process_time()
    run = simulate_plan(plan)
    cpu = time.process_time() - started
    log = run.filter_log
    metrics = run_metrics(run.trajectory, plan.tube, sc, plan.predicted_cost, plan.method,
                          plan.plan_id, log.counts() if log is not None else None,
                          path=run.quadrotors.positions_at if run.quadrotors else None)
    if run.quadrotors is not None:
        metrics.update(run.quadrotors.metrics(float(sc.min_separation), plan.tube))
    return metrics, run, plan, cpu


def row(name: str, label: str, kin: dict, sc, result) -> str:
    """Return one markdown row."""
    metrics, run, plan, cpu = result
    if run is None:
        return f'| {name} | {label} | exit 2: {metrics} | | | | | | | |'
    gamma = float(sc.min_separation)
    after = after_entry(run.quadrotors, plan.tube, metrics['tube_entry_time'])
    term, kterm = metrics['terminal_error'], kin['terminal_error']
    rho = max(metrics['tracking_bound'])
    stray = max(metrics['lead_stray_bound'])
    gust = ''
    if sc.wind is not None:
        gust = (f' (gusts up to {largest_gust(sc, run.quadrotors):.3g} m/s, declared '
                f'{sc.vehicles[0].max_disturbance:.3g})')
    after_text = 'never' if after is None else f'{after:.3f}'
    return (f'| {name} | {label}{gust} | {metrics["min_pairwise_distance"]:.4f} ({gamma:g}) | '
            f'{metrics["max_containment"]:.3f}; after entry {after_text} | '
            f'{metrics["qp_failures"]} | {np.mean(term):.3f} / {np.max(term):.3f} '
            f'({np.mean(kterm):.3f} / {np.max(kterm):.3f}) | '
            f'{metrics["closed_loop_cost"]:.3f} ({kin["closed_loop_cost"]:.3f}) | '
            f'{metrics["max_tracking_error"]:.4f} / {rho:.4f} | '
            f'{metrics["max_lead_stray"]:.4f} / {stray:.4f} | {cpu:.1f} s |')


def main(argv: list[str] | None = None) -> int:
    """Print the table (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--scenarios', default=','.join(SCENARIOS))
    parser.add_argument('--gusts', default='0.3,0.1,7',
                        help='sigma [plan units per unit plan time], correlation time [plan '
                             'time], seed; "none" for still air only')
    args = parser.parse_args(argv)
    gusts = None if args.gusts == 'none' else tuple(float(v) for v in args.gusts.split(','))
    print('| scenario | flight | closest (γ) | containment | QP failures | terminal error '
          'mean / max (kinematic) | J (kinematic) | max |x − q| / ρ | max |p − q| / E | CPU |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for name in args.scenarios.split(','):
        kin_sc = scenario(name, False)
        kin = fly(kin_sc)[0]
        started = time.process_time()
        sc = scenario(name, True)
        _ = sc.vehicles                  # derives (and caches) the vehicle
        derive = time.process_time() - started
        print(row(name, f'still air (vehicle derived in {derive:.1f} s CPU)', kin, sc, fly(sc)))
        if gusts is not None:
            sigma, correlation, seed = gusts
            gust_sc = scenario(name, True, (sigma, correlation, int(seed)))
            kin_gust = fly(scenario(name, False, (sigma, correlation, int(seed))))[0]
            print(row(name, f'gusts σ {sigma:g}', kin_gust, gust_sc, fly(gust_sc)))
        sys.stdout.flush()
    return 0


if __name__ == '__main__':
    sys.exit(main())
