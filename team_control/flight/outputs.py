"""
What a flight leaves, all from its bag (as ``team-control report`` reads it).

metrics.json (the keys of ``simulate`` plus a ``flight`` section), trajectory.csv,
scenario.yaml and figures/.

``flight`` holds the mode, pose source, ``flight_time_s`` (scheduled), ``flight_wall_s``
(from the simulator's last publication of step 0 to the end, by its final
/team/flight_status: as recorded in the bag, else as fly's node heard it; in
lockstep step 0 is sent again until every controller has the plan, ``waited_for_plan_s``
before it), ``real_time_factor``, ``wall_time_s`` (fly until the bag is closed), the
simulator's final counters (``missed_deadlines``, ``late_ticks``, ``zero_commands``,
``resends``, ..., ``latency_ms`` median/p99/max), ``complete``, ``missing`` (what the
recorder found missing at close), and with the safety filter ``filter_solve_us`` (per
member: median, p99, max of its controller's last filter calls).
"""

from __future__ import annotations

from typing import Any


def flight_section(flight: Any, diagnostics: dict[str, Any], wall: float,
                   controllers: dict[str, dict[str, str]] | None = None,
                   recorded: Any = None) -> dict[str, Any]:
    """
    Return metrics['flight']: mode, timings, the simulator's and controllers' counters.

    ``recorded``: the final /team/flight_status in the bag, which has the timings even
    when fly's own node missed the simulator's last message (it exits soon after).
    """
    sc = flight.scenario
    flight_time = flight.flight_time
    section: dict[str, Any] = {
        'mode': flight.options.mode,
        'pose_source': flight.options.pose_source,
        'controllers': 'composed' if flight.options.compose else 'separate',
        'members': sc.m,
        'steps': sc.horizon.steps,
        'control_period_s': sc.flight.time_scale * sc.horizon.dt,
        'flight_time_s': flight_time,
        'wall_time_s': wall,
        'domain_id': flight.env.get('ROS_DOMAIN_ID'),
    }
    if flight.start_ns is not None:
        section['flight_start_ns'] = flight.start_ns
    status = recorded if recorded is not None and recorded.state == 'done' else flight.status
    if status is not None and status.state == 'done' and status.flying_s > 0:
        # from the last publication of step 0 (the one the controllers answered) to the end
        section['flight_wall_s'] = status.flying_s
        section['real_time_factor'] = flight_time / status.flying_s
        section['waited_for_plan_s'] = status.waited_s
    values = {key: _number(value) for key, value in diagnostics.items()}
    for key in ('missed_deadlines', 'late_ticks', 'zero_commands', 'resends',
                'stale_commands', 'bad_commands'):
        section[key] = int(values.get(key, 0) or 0)
    latency = {name: values[key] for name, key in (
        ('median', 'latency_ms.median'), ('p99', 'latency_ms.p99'), ('max', 'latency_ms.max'),
        ('samples', 'latency.samples')) if key in values}
    if latency:
        section['latency_ms'] = latency
    solve, ages, tracking, late = {}, {}, {}, {}
    for name, status in sorted((controllers or {}).items()):
        values = {key: _number(value) for key, value in status.items()}
        times = {part: values[f'filter.solve_us.{part}'] for part in ('median', 'p99', 'max')
                 if f'filter.solve_us.{part}' in values}
        if times:
            solve[name] = times
        if 'filter.max_margin' in values:
            ages[name] = values['filter.max_margin']
        if values.get('filter.late_holds'):
            late[name] = int(values['filter.late_holds'])
        if 'vehicle.tracking_error' in values:
            tracking[name] = {'error': values['vehicle.tracking_error'],
                              'bound': values.get('vehicle.tracking_bound'),
                              'outside': int(values.get('vehicle.outside_bound', 0) or 0)}
    if solve:
        section['filter_solve_us'] = solve
    if ages:
        # the largest age [plan time] each controller's filter allowed for (docs/safety.md)
        section['filter_max_age'] = ages
    if late:
        # commands not replaced within command_timeout: the vehicle braked on its own (§6)
        section['filter_late_holds'] = late
    if tracking:
        # each controller's own |x − p| = τ|v| [plan units] against its bound (§6)
        section['vehicle_tracking'] = tracking
    return section


def cost_line(metrics: dict[str, Any]) -> str:
    """Return fly's line of J and J − V, saying when J is not the cost of what was applied."""
    line = (f'closed-loop cost J = {metrics["closed_loop_cost"]:.12g} '
            f'(J − V = {metrics["cost_gap"]:.3g})')
    if metrics.get('closed_loop_cost_exact') is False:
        line += ('; NOT EXACT: J is not the cost of the controls applied: '
                 f'{metrics.get("closed_loop_cost_inexact_reason")}')
    return line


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


def write_outputs(flight: Any, wall: float) -> tuple[list[str], str | None]:
    """
    Read the bag back and write metrics.json, trajectory.csv, scenario.yaml and figures.

    Returns the lines to print and the bag's problem (None when every step is there).
    """
    from team_control.numerics.tube.build import build_tube
    from team_control.records.bag import flight_metrics, read_flight
    from team_control.records.run_dir import BAG, write_run

    options = flight.options
    record = read_flight(options.output / BAG)
    scenario = flight.scenario
    tube = build_tube(scenario.ellipsoid, scenario.horizon)
    metrics = flight_metrics(record, tube)   # the metrics `team-control report` gives
    section = flight_section(flight, record.simulator, wall, record.controllers,
                             record.flight_status)
    section.update({'complete': record.complete,
                    'recorded_messages': sum(record.message_counts.values())})
    if record.problem:
        section['problem'] = record.problem
    if record.missing:
        section['missing'] = record.missing
    metrics['flight'] = section
    written = write_run(options.output, scenario, tube, record.trajectory, metrics,
                        figures=options.figures, filter_active=record.filter_active,
                        recorded=True)
    lines = [cost_line(metrics)]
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
    problem = record.problem
    if record.missing:
        gone = ', '.join(f'{topic}: {sum(b - a + 1 for a, b in runs)} steps'
                         for topic, runs in sorted(record.missing.items()))
        problem = f'{problem}; ' if problem else ''
        problem += f'the recorder found steps missing ({gone})'
    return lines, problem
