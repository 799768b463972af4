"""
The kinematic-vs-dynamic gap: the same plans flown by point members and by quadrotors.

    python bench/gap.py [--scenarios paper_fig1,paper_fig2,paper_fig3,swarm3d]
                        [--gusts 0.5,0.1,7] [--inflation 0.1] [--rate 0.1] [--figures DIR]

For every scenario of config/, without and with gusts (``wind.gusts`` {intensity,
correlation_time, seed}: by default σ = 0.5 plan units per unit plan time, i.e. 0.5 m/s
at the shipped scales, τ = 0.1 plan time = 1 s, seed 7), ``simulate``'s closed loop is
flown four times, offline: the ``kinematic`` and the ``mujoco`` backend (default
quadrotor, numerics/world/mujoco_team.py), each with the scenario's safety filter and with
the filter given room for tracking error (numerics/safety/tracking_margin.py: γ + Δ, the tube
shrunk by Δ, rate α; ``--inflation`` Δ, ``--rate`` α). One markdown table row per
scenario, gusts and filter:

- gap max / RMS: |x_i^mujoco(t_k) − x_i^kinematic(t_k)| over members and steps, plan
  units (the two flights under the same filter and the same gusts);
- J: the member cost of each flight (metrics.json ``closed_loop_cost``; the plan's V
  alongside);
- min separation (against γ) and max containment (≤ 1 inside; Figure 2 starts outside
  the tube, so it is > 1 there for every backend), and the filter's QP failures;
- ok: the mujoco flight keeps min separation ≥ γ and containment ≤ 1 (a member that
  starts outside the tube, Figure 2, must enter it for good instead).

With ``--figures DIR`` it also writes, for every scenario and gusts setting, the top view
of the mujoco flight with the kinematic paths dashed (records/figures.py
``top_view_figure``, in the style of the paper's Figures 5–6) and the gap over time
(``gap_figure``), with the inflated filter: DIR/<scenario>[_gusts]_top.png and _gap.png.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import sys
import time

import numpy as np
from team_control.numerics.closed_loop import simulate_team
from team_control.numerics.evaluation.metrics import containment, entry_times, run_metrics
from team_control.numerics.plan import make_plan
from team_control.numerics.safety.tracking_margin import inflated_safety, RECOMMENDED
from team_control.numerics.world.team_model import team_model
from team_control.numerics.world.wind import wind_of
from team_control.scenario import Gusts, WindSpec
from team_control.scenario_loader import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def fly(plan, backend: str, safety, wind_spec):
    """Fly ``plan`` offline with ``backend``, the filters ``safety`` and the wind; metrics."""
    sc = dataclasses.replace(plan.scenario, wind=wind_spec,
                             flight=dataclasses.replace(plan.scenario.flight, backend=backend))
    model = team_model(sc.starts, backend, dynamics=sc.dynamics, wind=wind_of(sc),
                       t0=sc.horizon.t0, **sc.flight.backend_options(sc.horizon.t0))
    started = time.perf_counter()
    run = simulate_team(plan.gains, sc.starts, sc.names, safety, model=model)
    seconds = time.perf_counter() - started
    metrics = run_metrics(run.trajectory, plan.tube, sc, plan.predicted_cost, plan.method,
                          plan.plan_id, run.filter_log.counts() if run.filter_log else None)
    return run, metrics, containment(run.trajectory, plan.tube), seconds


def contained_after_entry(times: np.ndarray, levels: np.ndarray) -> float:
    """
    Max containment of the members starting inside, over the whole flight (eq 14).

    A member starting outside (Figure 2) counts from the time it enters for good
    (``entry_times``); one that never settles inside gives inf.
    """
    worst = 0.0
    for i, entry in enumerate(entry_times(levels, times)):
        column = levels[:, i]
        if column[0] <= 1.0:
            worst = max(worst, float(column.max()))
        elif entry is None:
            return float('inf')
    return worst


def main(argv: list[str] | None = None) -> int:
    """Run the gap study and print its table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--scenarios', default='paper_fig1,paper_fig2,paper_fig3,swarm3d')
    parser.add_argument('--gusts', default='0.5,0.1,7',
                        help='intensity,correlation_time,seed of the gusts run ("" for none)')
    parser.add_argument('--inflation', type=float, default=RECOMMENDED[0])
    parser.add_argument('--rate', type=float, default=RECOMMENDED[1])
    parser.add_argument('--figures', metavar='DIR', help='write the top views and gap plots')
    args = parser.parse_args(argv)
    winds: list[tuple[str, WindSpec | None]] = [('none', None)]
    if args.gusts:
        sigma, tau, seed = args.gusts.split(',')
        winds.append((f'σ={sigma}', WindSpec(gusts=Gusts(
            intensity=float(sigma), correlation_time=float(tau), seed=int(seed),
            resolution=float(tau) / 10))))
    print('| scenario | gusts | filter | gap max / RMS | J kin / mujoco (V) | '
          'min sep kin / mujoco (γ) | containment kin / mujoco | QP fail kin / mujoco | '
          'mujoco ok |')
    print('|---|---|---|---|---|---|---|---|---|')
    for name in args.scenarios.split(','):
        sc = load_scenario(CONFIG / f'{name}.yaml')
        plan = make_plan(sc)
        filters = [('scenario', None), (f'Δ={args.inflation:g} α={args.rate:g}',
                                        (args.inflation, args.rate))]
        for wind_label, wind_spec in winds:
            for filter_label, room in filters:
                runs = {}
                for backend in ('kinematic', 'mujoco'):
                    safety = (None if not sc.safety.enabled else
                              inflated_safety(plan, *room) if room else
                              inflated_safety(plan, 0.0))
                    runs[backend] = fly(plan, backend, safety, wind_spec)
                    print(f'{name} {wind_label} {filter_label} {backend}: '
                          f'{runs[backend][3]:.1f} s', file=sys.stderr)
                (rk, mk, _, _), (rm, mm, lm, _) = runs['kinematic'], runs['mujoco']
                gap = np.linalg.norm(rm.trajectory.x - rk.trajectory.x, axis=2)
                gamma = sc.min_separation
                inside = contained_after_entry(*lm)
                ok = mm['min_pairwise_distance'] >= gamma and inside <= 1.0
                print(f'| {name} | {wind_label} | {filter_label} | '
                      f'{gap.max():.4f} / {np.sqrt(np.mean(gap ** 2)):.4f} | '
                      f'{mk["closed_loop_cost"]:.3f} / {mm["closed_loop_cost"]:.3f} '
                      f'({plan.predicted_cost:.3f}) | '
                      f'{mk["min_pairwise_distance"]:.4f} / {mm["min_pairwise_distance"]:.4f} '
                      f'({gamma:g}) | {mk["max_containment"]:.3f} / {mm["max_containment"]:.3f}'
                      f' | {mk["qp_failures"]} / {mm["qp_failures"]} | '
                      f'{"yes" if ok else "no"} |', flush=True)
                if args.figures and room:
                    draw(Path(args.figures), plan, rk.trajectory, rm.trajectory,
                         name + ('' if wind_spec is None else '_gusts'))
    return 0


def draw(out: Path, plan, kinematic, dynamic, stem: str) -> None:
    """Write the top view and the gap over time of one scenario."""
    from team_control.records.figures import gap_figure, top_view_figure
    from team_control.records.run_dir import run_record

    out.mkdir(parents=True, exist_ok=True)
    record = run_record(plan.scenario, plan.tube, dynamic)
    title = f'{plan.scenario.name}: mujoco quadrotors (solid), kinematic (dashed)'
    top_view_figure(record, reference=kinematic, title=title).savefig(out / f'{stem}_top.png',
                                                                      dpi=120)
    gap_figure(dynamic, kinematic, plan.scenario.min_separation,
               title=f'{plan.scenario.name}: |x_mujoco − x_kinematic|').savefig(
        out / f'{stem}_gap.png', dpi=120)
    print(f'wrote {out / stem}_top.png, _gap.png', file=sys.stderr)


if __name__ == '__main__':
    sys.exit(main())
