"""
The ``team-control`` command line (docs/interface.md §3).

Exit status: 0 success, 2 bad input (scenario, arguments), 3 ill-posed scenario
(Riccati escape), 1 anything else. Errors are one line on stderr, no traceback
(``--debug`` shows it).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import json
import os
from pathlib import Path
import sys
import time
from typing import Any, NoReturn, TYPE_CHECKING

from team_control.errors import BadInput, ScenarioConflict

if TYPE_CHECKING:     # the subcommands import what they need when they run
    from team_control.numerics.plan import Plan
    from team_control.numerics.safety.fit import TeamFit
    from team_control.scenario import Scenario
    from team_control.sweep.grid import RunSpec
    from team_control.sweep.runner import Progress

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2
EXIT_ILL_POSED = 3


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line with exit status 2."""

    def error(self, message: str) -> NoReturn:  # noqa: D102 - argparse hook
        self.exit(EXIT_BAD_INPUT, f'{self.prog}: error: {message}\n')


def _progress(label: str) -> tuple[Callable[[int, int], None] | None, Callable[[], None]]:
    """Return a progress callback drawing a bar on a terminal (none when stderr is not a TTY)."""
    if not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=100, desc=label, unit='%', leave=False, file=sys.stderr)

    def update(done: int, total: int) -> None:
        bar.update(int(100 * done / total) - bar.n)

    return update, bar.close


def _load(path: str) -> Scenario:
    """Load and validate a scenario file (ScenarioError → exit 2)."""
    from team_control.scenario_loader import load_scenario

    return load_scenario(path)


def _make_plan(scenario: Scenario, method: str | None) -> Plan:
    """Plan with a progress bar on a terminal."""
    from team_control.numerics.plan import make_plan

    update, close = _progress('planning')
    try:
        return make_plan(scenario, method=method, progress=update)
    finally:
        close()


def _summary(plan: Plan, elapsed: float, fit: TeamFit | None = None) -> list[str]:
    """Human-readable plan summary lines (with the team-fit checks when ``fit`` is given)."""
    from team_control.numerics.safety.vehicle_bound import bound_lines

    sc = plan.scenario
    hz = sc.horizon
    lines = [
        f'scenario {sc.name}: {sc.m} members, n = {sc.dimension}, '
        f'horizon [{hz.t0:g}, {hz.theta:g}] in {hz.steps} steps (dt = {hz.dt:g}), '
        f'method {plan.method}',
        *(sc.dynamics.lines() if sc.dynamics is not None else ()),
        *(sc.wind.lines() if sc.wind is not None else ()),
        *bound_lines(sc),
        f'tube ({sc.ellipsoid.mode}):',
        *plan.tube_report.lines(),
        *getattr(plan.tube, 'notes', ()),
        f'team gains: well-posed (every stage matrix G_k positive definite, {hz.steps} steps)'
        if plan.method == 'exact' else
        f'team gains: explicit Euler, no escape detected ({hz.steps} steps)',
        *((plan.structure.line(),) if plan.structure is not None else ()),
        f'predicted optimal cost V(t0, X0) = {plan.predicted_cost:.12g}',
        *(fit.lines() if fit is not None else ()),
        f'plan id {plan.plan_id}, computed in {elapsed:.2f} s',
    ]
    return lines


def _checked_plan(args: argparse.Namespace) -> Plan:
    """Plan, and refuse (exit 2) a team that cannot be a team motion in its tube (team_fit)."""
    from team_control.numerics.safety.fit import team_fit

    scenario = _load(args.scenario)
    start = time.perf_counter()
    plan = _make_plan(scenario, args.method)
    fit = team_fit(plan)
    try:
        fit.raise_errors()
    except ScenarioConflict as error:
        # the team cannot be a team motion in this tube (eqs 12-14): one line, exit 2
        raise BadInput(f'{args.scenario}: {error}') from error
    print('\n'.join(_summary(plan, time.perf_counter() - start, fit)))
    return plan


def cmd_plan(args: argparse.Namespace) -> int:
    """team-control plan SCENARIO [-o PLAN]."""
    plan = _checked_plan(args)
    if args.output:
        from team_control.records.plan_file import write_plan

        path = write_plan(plan, args.output)
        print(f'plan written to {path}')
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    """team-control simulate SCENARIO -o DIR."""
    from team_control.numerics.closed_loop import simulate_plan
    from team_control.numerics.evaluation.metrics import run_metrics
    from team_control.records.run_dir import write_run

    plan = _checked_plan(args)
    scenario = plan.scenario
    run = simulate_plan(plan)
    trajectory, log = run.trajectory, run.filter_log
    inexact = None
    if run.vehicles is not None:
        inexact = 'vehicles: J of the commands on the plan grid, each applied later and lagged'
    elif run.quadrotors is not None:
        inexact = ('quadrotors: J of the commands sent on the plan grid and the positions '
                   'there, not of their own paths between')
    metrics = run_metrics(trajectory, plan.tube, scenario, plan.predicted_cost, plan.method,
                          plan.plan_id, log.counts() if log is not None else None,
                          cost_inexact=inexact,
                          path=(run.vehicles.positions_at if run.vehicles is not None else
                                run.quadrotors.positions_at if run.quadrotors is not None
                                else None))
    if run.vehicles is not None:
        from team_control.numerics.vehicle_loop import vehicle_metrics

        metrics.update(vehicle_metrics(run.vehicles, float(scenario.min_separation)))
    if run.quadrotors is not None:
        metrics.update(run.quadrotors.metrics(float(scenario.min_separation), plan.tube))
    out = Path(args.output)
    written = write_run(out, scenario, plan.tube, trajectory, metrics, figures=not args.no_figures,
                        filter_active=log.active if log is not None else None,
                        vehicles=run.vehicles)
    print(f'closed-loop cost J = {metrics["closed_loop_cost"]:.12g} '
          f'(J − V = {metrics["cost_gap"]:.3g})')
    for path in written:
        print(f'wrote {path}')
    return EXIT_OK


def cmd_fly(args: argparse.Namespace) -> int:
    """team-control fly SCENARIO -o DIR."""
    from team_control.errors import FlightFailed
    from team_control.flight.fly import FlightOptions, fly

    options = FlightOptions(scenario=args.scenario, output=Path(args.output),
                            realtime=args.realtime, pose_source=args.pose_source,
                            timeout=args.timeout, figures=not args.no_figures,
                            external=args.external, start_now=args.start_now,
                            pose_frame=args.pose_frame, remaps=list(args.remap),
                            log_level=args.log_level, compose=args.compose,
                            command_timeout=args.command_timeout,
                            network=args.network or '', loss=args.loss,
                            blackouts=list(args.blackout), bandwidth=args.bandwidth)
    try:
        status = fly(options)
    except FlightFailed as failure:
        print(f'team-control: error: {failure}', file=sys.stderr)
        status = failure.status
    if 'team_control.flight.link' in sys.modules:
        from team_control.flight.link import abandoned

        if abandoned():     # the middleware's destructors would wait for good
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)
    return status


def cmd_report(args: argparse.Namespace) -> int:
    """team-control report BAG_OR_DIR."""
    from team_control.records.run_dir import format_metrics, read_metrics

    metrics = read_metrics(Path(args.source))
    if args.json:
        print(json.dumps(metrics, indent=2))
    else:
        print('\n'.join(format_metrics(metrics)))
    return EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    """team-control plot BAG_OR_DIR -o DIR."""
    from team_control.records.figures import draw_figures
    from team_control.records.run_dir import read_record

    record = read_record(Path(args.source))
    for path in draw_figures(record, Path(args.output)):
        print(f'wrote {path}')
    return EXIT_OK


def cmd_identify(args: argparse.Namespace) -> int:
    """team-control identify BAG [--member NAME]."""
    from team_control.records.run_dir import flight_bag
    from team_control.records.vehicle_report import identify_bag

    source = Path(args.source)
    bag = flight_bag(source)
    if bag is None:
        raise BadInput(f'{source}: not a bag (no metadata.yaml here or in {source}/bag)')
    if args.window is not None and not args.window > 0.0:
        raise BadInput(f'--window: {args.window:g} s is not positive')
    update, close = _progress('identifying')
    try:
        lines = identify_bag(bag, args.member, args.command_time, args.window, update)
    finally:
        close()
    print('\n'.join(lines))
    return EXIT_OK


def _sweep_progress(total: int, done: int) -> tuple[Progress | None, Callable[[], None]]:
    """Return (callback, close) of the sweep's bar on a terminal: runs done, failed, time left."""
    if not sys.stderr.isatty() or total == 0:
        return None, lambda: None
    from collections import Counter

    from tqdm import tqdm

    from team_control.sweep.run import STATUSES

    bar = tqdm(total=total, desc='sweep', unit='run', file=sys.stderr,
               bar_format='{desc} {n_fmt}/{total_fmt} runs |{bar}| {elapsed}, '
                          '{remaining} left{postfix}')
    counts: Counter[str] = Counter()
    if done:
        bar.set_description(f'sweep ({done} were finished)')

    def show() -> None:
        bar.set_postfix_str(', '.join(f'{status} {counts[status]}' for status in STATUSES
                                      if counts[status] or status == 'failed'), refresh=False)

    def update(spec: RunSpec, record: dict[str, Any]) -> None:
        counts[record['status']] += 1
        show()
        bar.update(1)

    show()

    return update, bar.close


def cmd_sweep(args: argparse.Namespace) -> int:
    """team-control sweep SWEEP -o DIR [--workers N] [--scheduler ADDRESS]."""
    from team_control.sweep.grid import expand
    from team_control.sweep.runner import finished, run_sweep
    from team_control.sweep.sweep_file import load_sweep

    if args.workers is not None and args.workers < 1:
        raise BadInput(f'--workers: {args.workers} is not a number of workers ≥ 1')
    if args.workers is not None and args.scheduler is not None:
        raise BadInput('--workers: the cluster at --scheduler has the workers it has')
    sweep = load_sweep(args.source)
    out = Path(args.output)
    specs = expand(sweep)
    done = sum(1 for spec in specs if finished(out, spec) is not None)
    update, close = _sweep_progress(len(specs) - done, done)
    try:
        outcome = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler,
                            progress=update, figures=not args.no_figures)
    except ConnectionError as error:
        print(f'team-control: error: {error}', file=sys.stderr)
        return EXIT_FAILURE
    finally:
        close()
    counts = ', '.join(f'{n} {status}' for status, n in outcome.counts().items())
    ran = (f'{outcome.ran} ran now on {outcome.workers} workers ({len(specs) - outcome.ran} '
           'were finished before)' if outcome.ran else
           f'nothing to run, all {len(specs)} were finished')
    print(f'sweep {sweep.name}: {len(outcome.rows)} runs ({counts}); {ran}; '
          f'{outcome.seconds:.1f} s')
    for path in outcome.written:
        print(f'wrote {path}')
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of every subcommand."""
    parser = _Parser(prog='team-control', description=__doc__.strip().splitlines()[0])
    parser.add_argument('--debug', action='store_true', help='show tracebacks on errors')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)

    plan = sub.add_parser('plan', help='compute tube and gains, print a summary')
    plan.add_argument('scenario', help='scenario YAML file')
    plan.add_argument('-o', '--output', metavar='PLAN', help='also write the plan (.npz)')
    plan.add_argument('--method', choices=('exact', 'euler'), help='override the scenario method')
    plan.set_defaults(func=cmd_plan)

    simulate = sub.add_parser('simulate', help='offline closed loop; metrics, trajectory, figures')
    simulate.add_argument('scenario', help='scenario YAML file')
    simulate.add_argument('-o', '--output', metavar='DIR', required=True, help='output directory')
    simulate.add_argument('--method', choices=('exact', 'euler'),
                          help='override the scenario method')
    simulate.add_argument('--no-figures', action='store_true', help='skip the figures')
    simulate.set_defaults(func=cmd_simulate)

    fly = sub.add_parser('fly', help='fly every node as its own process; record a bag; metrics')
    fly.add_argument('scenario', help='scenario YAML file')
    fly.add_argument('-o', '--output', metavar='DIR', required=True,
                     help='output directory (the bag goes to DIR/bag, logs to DIR/logs)')
    fly.add_argument('--realtime', action='store_true',
                     help='simulator in realtime mode (wall-clock rate), controllers not lockstep')
    fly.add_argument('--pose-source', choices=('team', 'members'), default='team',
                     help="controllers' poses: the simulator's /team/poses (default) or every "
                          '/<member>/pose')
    fly.add_argument('--timeout', type=float, metavar='S',
                     help='give up after S seconds (default: 10 x the flight time + 60 s)')
    fly.add_argument('--no-figures', action='store_true', help='skip the figures')
    fly.add_argument('--external', action='store_true',
                     help='real UAVs: planner, controllers and recorder, no simulator; waits '
                          "for every member's /<member>/pose, starts on /team/start")
    fly.add_argument('--start-now', action='store_true',
                     help='with --external: call /team/start once every pose is in')
    fly.add_argument('--pose-frame', default='world', metavar='FRAME',
                     help="with --external: the frame_id of the drivers' poses (default world; "
                          'map for MAVROS)')
    fly.add_argument('--log-level', default='', metavar='LEVEL',
                     help='--log-level of every node: debug, info, warn, error or fatal '
                          '(fatal: silent; fly follows the flight by messages, not logs)')
    fly.add_argument('--compose', action='store_true',
                     help='every controller node in one process (uav_controllers, ROS 2 '
                          'composition) instead of one process per member')
    fly.add_argument('--command-timeout', type=float, metavar='S',
                     help='seconds a vehicle holds one command at most before it brakes '
                          "(zero velocity): the simulator's, and with --external your "
                          "drivers' (PX4: the offboard loss timeout); the safety filter covers "
                          'every command for that long. Default: 3 control periods')
    fly.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                     help='a remapping rule for every process, e.g. '
                          '/uav1/pose:=/uav1/mavros/local_position/pose (repeatable)')
    fly.add_argument('--network', metavar='hosts',
                     help='hosts: every UAV controller, the planner and the simulator with the '
                          'recorder on a network host of its own (network namespaces on one '
                          'private bridge, unicast UDP only); needs root')
    fly.add_argument('--loss', type=float, default=0.0, metavar='P',
                     help='with --network hosts: drop this share of the packets on every UAV '
                          "host's link (both ways)")
    fly.add_argument('--blackout', action='append', default=[],
                     metavar='MEMBER:START_S:DURATION_S',
                     help="with --network hosts --realtime: cut that member's host off for "
                          'DURATION_S s from START_S s of flight time (repeatable)')
    fly.add_argument('--bandwidth', default='', metavar='RATE',
                     help="with --network hosts: limit every UAV host's link (tc rate, e.g. "
                          '2mbit)')
    fly.set_defaults(func=cmd_fly)

    report = sub.add_parser('report', help='print the metrics of a recorded flight or run')
    report.add_argument('source', metavar='BAG_OR_DIR')
    report.add_argument('--json', action='store_true', help='print metrics.json as is')
    report.set_defaults(func=cmd_report)

    plot = sub.add_parser('plot', help='draw the figures of a recorded flight or run')
    plot.add_argument('source', metavar='BAG_OR_DIR')
    plot.add_argument('-o', '--output', metavar='DIR', required=True, help='figure directory')
    plot.set_defaults(func=cmd_plot)

    identify = sub.add_parser('identify', help="estimate each member's vehicle block from a "
                                               'recorded flight; print it as YAML')
    identify.add_argument('source', metavar='BAG', help='a flight bag, or a fly run directory')
    identify.add_argument('--member', metavar='NAME', help='only this member (prints one '
                                                           'vehicle: block)')
    identify.add_argument('--command-time', choices=('auto', 'arrival', 'stamp'), default='auto',
                          help='hold each command from its arrival at the recorder or from '
                               'its stamp (auto: stamp for a lockstep bag, else arrival)')
    identify.add_argument('--window', type=float, metavar='S',
                          help='seconds of flight per fresh initial state of the fit '
                               '(default 2: numerics/identify.py WINDOW)')
    identify.set_defaults(func=cmd_identify)

    sweep = sub.add_parser('sweep', help='run every scenario of a sweep file on Dask; a table '
                                         'of results and figures')
    sweep.add_argument('source', metavar='SWEEP', help='sweep YAML file (docs/interface.md §3)')
    sweep.add_argument('-o', '--output', metavar='DIR', required=True,
                       help='output directory: results.csv, results.parquet, runs/, figures/; '
                            'a second call runs only what is not finished')
    sweep.add_argument('--workers', type=int, metavar='N',
                       help='worker processes of the local cluster (default: one per core)')
    sweep.add_argument('--scheduler', metavar='ADDRESS',
                       help='a running Dask scheduler, e.g. tcp://host:8786, whose workers '
                            'have team_control installed')
    sweep.add_argument('--no-figures', action='store_true', help='skip the figures')
    sweep.set_defaults(func=cmd_sweep)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand and return its exit status."""
    args = build_parser().parse_args(argv)
    from team_control.errors import InputError, NoSolution, ScenarioError

    source = getattr(args, 'scenario', None) or getattr(args, 'source', '')
    try:
        status: int = args.func(args)
        return status
    except ScenarioError as error:
        print(f'team-control: error: {source}: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except InputError as error:     # BadInput, ScenarioConflict, FlightBagError, IdentifyError
        print(f'team-control: error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except NoSolution as error:     # IllPosedError, TubeInfeasible, TubeBlocked
        print(f'team-control: {source}: {error}', file=sys.stderr)
        return EXIT_ILL_POSED
    except KeyboardInterrupt:
        print('team-control: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (e.g. `| head`): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILURE
    except Exception as error:  # noqa: BLE001 - the CLI's last resort, one line
        if args.debug:
            raise
        print(f'team-control: error: {type(error).__name__}: {error}', file=sys.stderr)
        return EXIT_FAILURE


if __name__ == '__main__':
    sys.exit(main())
