"""
Time mode constrained (team_control/numerics/tube/constrained.py; see bench/README.md).

    python bench/tube.py [--repeat R] [--scenario config/obstacle_3d.yaml]
    python bench/tube.py --obstacles [--repeat R]

``--obstacles``: planning time with 1, 3 and 10 spheres on and near the straight line
(bench/_obstacle_family.py's team, 2-D and 3-D, 25 intervals): the default starts (the
ways around, numerics/tube/detour.py) against the former start (``guesses='legacy'``: the LQ
tube bent around the obstacles, one solve), both measured in this run on this machine,
the NLP already built. A legacy run that fails counts its time to the failure (exit 3).

On one scenario (default config/obstacle_3d.yaml: 3-D, 100 intervals, one obstacle):

build       constructing the CasADi NLP and IPOPT (once per structure and process)
cold        a solve from the default start (the LQ tube bent around the obstacle),
            the structure already built: median of R
warm        a re-solve of a nearby scenario (the obstacle moved by 0.01) warm-started
            from the cold solution: median of R
optimal     mode optimal (the penalty tube, tube_lq.OptimalTube) of the same data: the
            baseline; every ratio is against its median, measured in the same run

and the comparison table of docs/paper-notes.md: Ψ of both tubes (without eq 16's
constants, as :attr:`OptimalTube.cost`) and each bound's margin on the penalty tube
(tube_report, dense; negative = violated). Timed runs wait (bounded) for a quiet
machine and report the cores other processes used meanwhile (bench/_machine.py;
> 0.3: contended). Markdown to stdout.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import sys
import tempfile
import time

from _machine import cpu_counters, wait_for_quiet
from planner import machine_lines
import yaml

ROOT = Path(__file__).resolve().parents[1]
GOAL = 2.0
"""Seconds: the goal for one constrained solve (3-D, 100 intervals, one obstacle)."""


def timed(fn, repeat: int) -> tuple[float, object, float]:
    """Median wall time of ``repeat`` calls, the last result, other processes' mean cores."""
    times, result = [], None
    busy0, _ = cpu_counters()
    t_all = time.perf_counter()
    for _ in range(repeat):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    mine = sum(times)
    busy1, _ = cpu_counters()
    others = max((busy1 - busy0 - mine) / (time.perf_counter() - t_all), 0.0)
    return statistics.median(times), result, others


def field(n: int, count: int) -> list[dict]:
    """Return ``count`` (1, 3 or 10) spheres on and near the straight line (0, 0) → (4, 0)."""
    def sphere(k: int, x: float, y: float, r: float) -> dict:
        return {'name': f'rock{k + 1}', 'kind': 'sphere', 'center': [x, y] + [0.0] * (n - 2),
                'radius': r, 'clearance': 0.05}

    if count == 1:
        spots = [(2.0, 0.0, 0.5)]
    elif count == 3:
        spots = [(1.2, 0.0, 0.25), (2.0, 0.1, 0.25), (2.8, -0.1, 0.25)]
    else:
        spots = ([(x, 0.0, 0.15) for x in (1.2, 1.73, 2.27, 2.8)]
                 + [(x, y, 0.15) for x in (1.47, 2.0, 2.53) for y in (0.5, -0.5)])
    return [sphere(k, *spot) for k, spot in enumerate(spots)]


def obstacles_table(repeat: int) -> int:
    """Print the --obstacles table (see the module docstring)."""
    import casadi

    sys.path.insert(0, str(ROOT / 'bench'))
    import _obstacle_family as family

    from team_control.errors import IllPosedError
    from team_control.numerics.tube import constrained as tc
    from team_control.scenario_loader import load_scenario

    quiet = wait_for_quiet(30.0, 0.3)
    print('# bench/tube.py --obstacles: planning around obstacles on the line\n')
    print(*machine_lines({}), sep='\n')
    print(f'- casadi {casadi.__version__}; team of 3 from (0, 0) to (4, 0), tube radius 0.3 '
          f'at both ends, |v| <= 8, 25 intervals, 100 steps; median of {repeat}; other '
          f'processes before the run: {quiet:.2f} cores\n')
    print('| n | obstacles | ways around: result | s | IPOPT solves | legacy start: result '
          '| s | ratio (ways / legacy) | other cores |')
    print('|---|---|---|---|---|---|---|---|---|')
    for n in (2, 3):
        for count in (1, 3, 10):
            data = family.base(n, 100, 25, mu=8.0)
            data['name'] = f'field_{n}d_{count}'
            data['obstacles'] = field(n, count)
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / 'field.yaml'
                path.write_text(yaml.safe_dump(data, sort_keys=False))
                scenario = load_scenario(path)
            spec, hz = scenario.ellipsoid, scenario.horizon

            def run(guesses: str, spec=spec, hz=hz):
                try:
                    tube = tc.ConstrainedTube(spec, hz.t0, hz.theta, hz.steps, guesses=guesses)
                    return f'ok, cost {tube.cost:.4g}', len(tube.attempts)
                except IllPosedError as error:
                    status = getattr(error, 'status', 'blocked')
                    return f'exit 3 ({status})', 0

            run('legacy')                                    # build the NLP once
            t_new, (new, solves), load_new = timed(lambda: run('around'), repeat)
            t_old, (old, _), load_old = timed(lambda: run('legacy'), repeat)
            print(f'| {n} | {count} | {new} | {t_new:.2f} | {solves} | {old} | {t_old:.2f} | '
                  f'{t_new / t_old:.2f} | {max(load_new, load_old):.2f} |', flush=True)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--scenario', default=str(ROOT / 'config' / 'obstacle_3d.yaml'))
    parser.add_argument('--obstacles', action='store_true',
                        help='time planning around 1, 3, 10 obstacles (2-D, 3-D) vs the '
                             'former start')
    args = parser.parse_args(argv)
    if args.obstacles:
        return obstacles_table(args.repeat)

    import casadi

    from team_control.numerics.tube import constrained as tc
    from team_control.numerics.tube.optimal import OptimalTube
    from team_control.numerics.tube.report import tube_report
    from team_control.scenario import OptimalTubeSpec
    from team_control.scenario_loader import load_scenario

    scenario = load_scenario(args.scenario)
    spec, hz = scenario.ellipsoid, scenario.horizon
    data = yaml.safe_load(Path(args.scenario).read_text())
    data['obstacles'][0]['center'][0] += 0.01
    with tempfile.TemporaryDirectory() as tmp:
        moved = Path(tmp) / 'nearby.yaml'
        moved.write_text(yaml.safe_dump(data, sort_keys=False))
        nearby = load_scenario(moved).ellipsoid
    optimal_spec = OptimalTubeSpec(center=spec.center, shape=spec.shape, target=spec.target,
                                   A=spec.A, B=spec.B, C=spec.C, T=spec.T,
                                   weights=spec.weights, bounds=spec.bounds)

    quiet = wait_for_quiet(30.0, 0.3)
    started = time.perf_counter()
    first = tc.ConstrainedTube(spec, hz.t0, hz.theta, hz.steps)
    first_total = time.perf_counter() - started
    build = first.solution.build_seconds

    def cold():
        return tc.ConstrainedTube(spec, hz.t0, hz.theta, hz.steps)

    def warm():
        return tc.ConstrainedTube(nearby, hz.t0, hz.theta, hz.steps, warm_start=first)

    def optimal():
        return OptimalTube(optimal_spec, hz.t0, hz.theta)

    t_opt, opt_tube, load_opt = timed(optimal, args.repeat)
    t_cold, cold_tube, load_cold = timed(cold, args.repeat)
    t_warm, warm_tube, load_warm = timed(warm, args.repeat)
    t_nearby_cold, nearby_cold, _ = timed(
        lambda: tc.ConstrainedTube(nearby, hz.t0, hz.theta, hz.steps), 1)
    ipopt_cold = cold_tube.solution.solve_seconds

    print(f'# bench/tube.py: mode constrained vs mode optimal ({Path(args.scenario).name})\n')
    print(*machine_lines({}), sep='\n')
    print(f'- casadi {casadi.__version__} (IPOPT, MUMPS), {spec.intervals} intervals, '
          f'{len(scenario.obstacles)} obstacle(s), n = {scenario.dimension}, '
          f'{hz.steps} flight steps; other processes before the run: {quiet:.2f} cores\n')
    print('| what | median s | x optimal | IPOPT iterations | other cores |')
    print('|---|---|---|---|---|')
    print(f'| mode optimal (baseline) | {t_opt:.4f} | 1 | - | {load_opt:.2f} |')
    print(f'| constrained, first call (build {build:.2f} s + solve) | {first_total:.3f} | '
          f'{first_total / t_opt:.0f} | {first.solution.iterations} | - |')
    print(f'| constrained, cold (structure built) | {t_cold:.3f} | {t_cold / t_opt:.0f} | '
          f'{cold_tube.solution.iterations} | {load_cold:.2f} |')
    print(f'| constrained, nearby scenario, cold | {t_nearby_cold:.3f} | '
          f'{t_nearby_cold / t_opt:.0f} | {nearby_cold.solution.iterations} | - |')
    print(f'| constrained, nearby scenario, warm-started | {t_warm:.3f} | '
          f'{t_warm / t_opt:.0f} | {warm_tube.solution.iterations} | {load_warm:.2f} |')
    verdict = 'MET' if t_cold <= GOAL else 'NOT MET'
    print(f'\ngoal: one constrained solve <= {GOAL:g} s: {verdict} (cold median '
          f'{t_cold:.3f} s; IPOPT {ipopt_cold:.3f} s in the last cold run; warm {t_warm:.3f} s, '
          f'{t_nearby_cold / t_warm:.1f}x faster than the cold solve of the same nearby '
          'scenario)\n')

    report = tube_report(opt_tube, spec, hz, scenario.obstacles)
    mine = tube_report(cold_tube, spec, hz, scenario.obstacles)
    print('| | mode optimal (penalty) | mode constrained |')
    print('|---|---|---|')
    print(f'| Psi (eq 16, no constants) | {opt_tube.cost:.6g} | {cold_tube.cost:.6g} '
          f'(+{100 * (cold_tube.cost / opt_tube.cost - 1):.2f} %) |')
    for check in report.checks:
        if not check.given:
            continue
        other = mine[check.name]
        print(f'| {check.label} margin | {check.margin:.4g}{" (violated)" if not check.ok else ""}'
              f' | {other.margin:.4g} |')
    print(f'| solve time s | {t_opt:.4f} | {t_cold:.3f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
