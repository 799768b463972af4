"""
Mode constrained on the seeded obstacle families of bench/_obstacle_family.py.

    python bench/obstacles.py [--seed 0] [--only LABEL...] [--baseline] [--no-simulate]

Feasible family (50 placements: on the line, near it, walls with one gap, moving
obstacles crossing; 1-5 obstacles; 2-D and 3-D): for each, ``plan`` (make_plan), then

* the tube checked independently of the NLP on the dense flight grid (tube_report: eqs
  5-7, 15, Q >= min_eig I, the exact clearance of every obstacle by the secular
  equation; and team_fit's reach R(t) <= max_speed);
* ``simulate`` (closed_loop.simulate_plan, the barrier filter), and every member's
  distance to every obstacle exactly along every step: on a step both move linearly, so
  |S^(-1/2)(x - c)|² is a quadratic in time, minimised in closed form.

``--baseline`` also plans each with the former start (``guesses='legacy'``) in the same
run. Infeasible family: the exit status (2: ScenarioConflict, 3: NoSolution), whether the
one line names the blocking obstacle, the seconds. Markdown to stdout.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time

import _obstacle_family as family
import numpy as np
from planner import machine_lines
import yaml

ROOT = Path(__file__).resolve().parents[1]


def member_margin(trajectory, obstacle, t0: float) -> float:
    """Smallest (x − c)ᵀS⁻¹(x − c) − 1 over members and every step, exact (module docstring)."""
    W = np.linalg.inv(np.linalg.cholesky(obstacle.matrix))
    t = trajectory.t
    worst = np.inf
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        c = obstacle.center + (t[k] - t0) * obstacle.velocity
        z0 = (trajectory.x[k] - c) @ W.T
        dz = (trajectory.u[k] - obstacle.velocity) @ W.T
        a = np.sum(dz * dz, axis=1)
        b = np.sum(z0 * dz, axis=1)
        s = np.clip(np.where(a > 0, -b / np.where(a > 0, a, 1.0), 0.0), 0.0, h)
        worst = min(worst, float(np.min(np.sum((z0 + s[:, None] * dz) ** 2, axis=1))),
                    float(np.min(np.sum((z0 + h * dz) ** 2, axis=1))))
    return worst - 1.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--only', nargs='*', default=None)
    parser.add_argument('--baseline', action='store_true')
    parser.add_argument('--no-simulate', action='store_true')
    args = parser.parse_args(argv)

    from team_control.errors import NoSolution, ScenarioConflict
    from team_control.numerics.closed_loop import simulate_plan
    from team_control.numerics.plan import make_plan
    from team_control.numerics.tube import constrained as tc
    from team_control.numerics.tube.rates import required_speed
    from team_control.scenario_loader import load_scenario

    tmp = Path(tempfile.mkdtemp())

    def load(data: dict):
        path = tmp / f'{data["name"]}.yaml'
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        return load_scenario(path)

    print('# bench/obstacles.py: mode constrained on the obstacle families\n')
    print(*machine_lines({}), sep='\n')
    print(f'- seed {args.seed}; 100 steps, 25 intervals\n')
    print('| placement | obstacles | plan | s | start | grid check | simulate clear | '
          + ('legacy start | ' if args.baseline else '') + '\n|---|---|---|---|---|---|---|'
          + ('---|' if args.baseline else ''))
    totals = {'placements': 0, 'planned': 0, 'checked': 0, 'clear': 0, 'legacy': 0}
    seconds = []
    for label, data in family.feasible(args.seed):
        if args.only and label not in args.only:
            continue
        totals['placements'] += 1
        scenario = load(data)
        started = time.perf_counter()
        try:
            plan = make_plan(scenario)
            result = 'ok'
        except (ScenarioConflict, NoSolution) as error:
            plan, result = None, f'FAIL: {error}'
        seconds.append(time.perf_counter() - started)
        check = clear = '-'
        start = '-'
        if plan is not None:
            totals['planned'] += 1
            start = plan.tube.start_label
            hz = scenario.horizon
            ok = plan.tube_report.ok and (required_speed(plan.tube, hz.grid).required
                                          <= scenario.ellipsoid.team.max_speed * (1 + 1e-9))
            totals['checked'] += ok
            check = 'ok' if ok else 'FAIL'
            if not args.no_simulate:
                run = simulate_plan(plan)
                margin = min(member_margin(run.trajectory, o, hz.t0) for o in scenario.obstacles)
                totals['clear'] += margin > 0
                clear = f'{"ok" if margin > 0 else "FAIL"} (level - 1 >= {margin:.3g})'
        legacy = ''
        if args.baseline:
            spec, hz = scenario.ellipsoid, scenario.horizon
            try:
                tc.ConstrainedTube(spec, hz.t0, hz.theta, hz.steps, guesses='legacy')
                legacy, totals['legacy'] = ' ok |', totals['legacy'] + 1
            except (ScenarioConflict, NoSolution) as error:
                legacy = f' exit 3 ({getattr(error, "status", "")}) |'
        print(f'| {label} | {len(data["obstacles"])} | {result} | {seconds[-1]:.2f} | {start} | '
              f'{check} | {clear} |{legacy}', flush=True)
    print(f'\nplanned {totals["planned"]}/{totals["placements"]}; grid check passed '
          f'{totals["checked"]}; simulate clear {totals["clear"]}'
          + (f'; the legacy start planned {totals["legacy"]}' if args.baseline else '')
          + (f'; plan seconds median {np.median(seconds):.2f}, max {max(seconds):.2f}'
             if seconds else '') + '\n')

    print('| infeasible placement | exit | names the obstacle | s | line |\n|---|---|---|---|---|')
    for label, data, name in family.infeasible():
        if args.only and label not in args.only:
            continue
        started = time.perf_counter()
        try:
            make_plan(load(data))
            status, text = 0, 'planned'
        except ScenarioConflict as error:
            status, text = 2, str(error)
        except NoSolution as error:
            status, text = 3, str(error)
        took = time.perf_counter() - started
        print(f'| {label} | {status} | {name in text} | {took:.2f} | {text} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
