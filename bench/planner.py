"""
Time the team planner against a continuous-Riccati baseline (see bench/README.md).

    python bench/planner.py [--quick] [--repeat R] [--ms 3,10,30,100] [--blas-threads T]
    python bench/planner.py --structured [--quick] [--repeat R] [--ms 10,100,1000,10000]

For n = 3, 1 000 steps and m = 3, 10, 30, 100 members (bench/_scenarios.py) it runs
three variants, every run in a fresh subprocess:

exact     the package's planner: tube_moments + solve_sampled (the exact sampled-data
          optimum over piecewise-constant controls).
baseline  scipy solve_ivp (RK45, rtol 1e-8, atol 1e-10) on the flattened continuous
          Riccati ODE for P (N × N), p (N) and r, backward from θ with dense output
          (integrated knot to knot: the tube is only piecewise smooth), its gains
          sampled at the steps: K_k = P(t_k)/ω, k_k = p(t_k)/ω.
lu        a plain dense version of the same sampled-data recursion as the package
          (LU solves on G_k, full P updates with plain matmul, arrays allocated every
          step); its gains are checked against the package's.

Per m and variant there is one *check* run and ``--repeat`` *timed* runs:

check     no warm-up: the peak RSS of the planner (ru_maxrss, reset after the imports
          and the scenario set-up), its time in a cold process, and, outside the timed
          region, the closed loop flown with the package's ``simulate`` and its member-wise
          cost J from ``team_cost``; the parent reports J − V_sd with V_sd the exact
          planner's predicted optimum gains.value(X0). The lu check also compares its
          gains with the package's.
timed     first the time to first-touch a fresh buffer of the gains' size ("touch"),
          then a warm-up that touches what the check run of the case grew by (+15 %,
          +64 MB) and keeps it in the process (glibc malloc told not to hand memory
          back), then the timed run.

Each worker prints one line ``RESULT {json}`` on stdout; nothing large goes to disk.

``--structured`` instead runs the planner paths (per_axis, modal, uniform) at
m = 10, 100, 1 000, 10 000 where each can: ``team-control plan`` as a whole process
against bench/rk45_script.py on the same scenario file in the same run, make_plan in a
fresh worker with the flown J − V, and ``team-control simulate`` at m = 100 and 1 000
(see :func:`structured_main`).
The parent prints markdown tables to stdout and progress to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import statistics
import subprocess
import sys
import time

from _machine import cpu_counters, wait_for_quiet
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

MS_FULL = (3, 10, 30, 100)
MS_QUICK = (3, 10, 30)
VARIANTS = ('exact', 'baseline', 'lu')
GOAL_M = 100
GOAL_SECONDS = 3.0
MEMORY_LIMIT_MB = 1024.0
RTOL, ATOL = 1e-8, 1e-10
MB = 1024.0 * 1024.0
CONTENDED = 0.3
"""Other processes using more than this many cores during a timed run flag it as contended."""

RETAIN_MEMORY = {'MALLOC_MMAP_MAX_': '0', 'MALLOC_TRIM_THRESHOLD_': str(2 ** 50)}
"""glibc malloc settings of the timed workers: every block from the heap, never trimmed.

So the warm-up's pages stay in the process and the planner's arrays reuse them. Without
this, memory freed by the warm-up goes back to the host within ~2 s on this VM and the
planner pays the host's first touch again (see bench/README.md)."""


# --------------------------------------------------------------------------- memory

def _status_kb(field: str) -> float:
    """Return a field of /proc/self/status in kB (nan where unavailable)."""
    try:
        with open('/proc/self/status') as fh:
            for line in fh:
                if line.startswith(field + ':'):
                    return float(line.split()[1])
    except OSError:
        pass
    return float('nan')


def reset_peak() -> bool:
    """Reset the process's peak RSS to its current RSS (Linux clear_refs '5')."""
    try:
        with open('/proc/self/clear_refs', 'w') as fh:
            fh.write('5')
        return True
    except OSError:
        return False


def peak_rss_mb() -> float:
    """Peak RSS of this process so far (getrusage ru_maxrss, kB on Linux)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def touch_times(nbytes: int) -> dict:
    """
    Time the first and the second write of a fresh buffer of ``nbytes``.

    ``touch`` includes the page faults (and, on a VM, the host backing memory it had
    taken back); ``rewrite`` is the memory bandwidth alone.
    """
    buf = np.empty(max(1, nbytes // 8))
    t = time.perf_counter()
    buf.fill(1.0)
    touch = time.perf_counter() - t
    t = time.perf_counter()
    buf.fill(2.0)
    rewrite = time.perf_counter() - t
    del buf
    return {'touch': touch, 'rewrite': rewrite}


def warm_up(nbytes: int) -> float:
    """Touch ``nbytes`` of memory and free it (kept by the process under RETAIN_MEMORY)."""
    t = time.perf_counter()
    buf = np.ones(max(1, nbytes // 8))
    del buf
    return time.perf_counter() - t


# --------------------------------------------------------------------------- problem

def setup_case(m: int, tube_scale: float = 1.0):
    """Scenario, tube, team LQ and grid of the bench case with ``m`` members."""
    from _scenarios import make_scenario
    from team_control.numerics.lq.problem import TeamLQ
    from team_control.numerics.tube.build import build_tube

    sc = make_scenario(m, tube_scale=tube_scale)
    tube = build_tube(sc.ellipsoid, sc.horizon)
    return sc, tube, TeamLQ.from_scenario(sc), sc.horizon.grid


def closed_loop_cost(sc, tube, gains) -> float:
    """J of the closed loop flown with ``gains`` from the scenario's starts."""
    from team_control.numerics.closed_loop import simulate
    from team_control.numerics.evaluation.cost import team_cost

    trajectory = simulate(gains, sc.starts, sc.names)
    return team_cost(trajectory, tube, sc.omega, sc.betas, sc.kappa, sc.targets).total


def run_exact(sc, tube, lq, grid) -> tuple[dict, object]:
    """Run the package's planner: tube_moments + solve_sampled (timed)."""
    from team_control.numerics.lq.moments import tube_moments
    from team_control.numerics.lq.sampled import solve_sampled

    t0 = time.perf_counter()
    moments = tube_moments(tube, grid)
    t1 = time.perf_counter()
    gains = solve_sampled(lq, moments, grid)
    t2 = time.perf_counter()
    return {'time': t2 - t0, 'moments_time': t1 - t0, 'solve_time': t2 - t1}, gains


def running_weights(sc, tube, coupling_kron):
    """
    W(t), w(t), c(t) assembled from the tube at time t (bench's own assembly).

    W = diag(β) ⊗ Q⁻¹(t) − L_κ ⊗ I,  w = −β ⊗ Q⁻¹q,  c = Σβ · qᵀQ⁻¹q.
    """
    beta = sc.betas
    diag_beta = np.diag(beta)
    beta_sum = float(beta.sum())

    def at(t: float):
        q, Q = tube.evaluate(np.array([t]))
        Qinv = np.linalg.inv(Q[0])
        Qinv = 0.5 * (Qinv + Qinv.T)
        Qq = Qinv @ q[0]
        W = np.kron(diag_beta, Qinv)
        W -= coupling_kron
        return W, -np.kron(beta, Qq), beta_sum * float(q[0] @ Qq)

    return at


def run_baseline(sc, tube, lq, grid) -> tuple[dict, object]:
    """solve_ivp on the flattened continuous Riccati ODE, gains sampled at the steps (timed)."""
    from scipy.integrate import solve_ivp

    from team_control.numerics.lq.gains import TeamGains

    t_start = time.perf_counter()
    m, n = sc.m, sc.dimension
    N = m * n
    omega = sc.omega
    k = 0.5 * (sc.kappa + sc.kappa.T)  # L_κ from the scenario, not from the package
    np.fill_diagonal(k, 0.0)
    weights = running_weights(sc, tube, np.kron(np.diag(k.sum(axis=1)) - k, np.eye(n)))

    def rhs(t, y):
        P = y[:N * N].reshape(N, N)
        p = y[N * N:N * N + N]
        W, w, c = weights(t)
        out = np.empty_like(y)
        dP = out[:N * N].reshape(N, N)
        np.matmul(P, P, out=dP)
        dP *= 1.0 / omega
        dP -= W
        out[N * N:N * N + N] = P @ p / omega - w
        out[-1] = p @ p / omega - c
        return out

    M = sc.targets.ravel()
    y = np.concatenate([np.eye(N).ravel(), -M, [M @ M]])
    t0, theta = sc.horizon.t0, sc.horizon.theta
    inner = [b for b in tube.breakpoints if t0 < b < theta]
    edges = [theta] + sorted(inner, reverse=True) + [t0]
    pieces, nfev, nsteps = [], 0, 0
    for a, b in zip(edges[:-1], edges[1:]):
        sol = solve_ivp(rhs, (a, b), y, method='RK45', rtol=RTOL, atol=ATOL, dense_output=True)
        if not sol.success:
            raise RuntimeError(sol.message)
        nfev += sol.nfev
        nsteps += len(sol.t) - 1
        pieces.append((b, a, sol.sol))
        y = sol.y[:, -1]
    t_integrated = time.perf_counter()

    steps = len(grid) - 1
    K = np.empty((steps, N, N))
    kvec = np.empty((steps, N))
    filled = np.zeros(steps, dtype=bool)
    scale = 1.0 / omega
    for lo, hi, dense in pieces:
        sel = np.nonzero((grid[:-1] >= lo) & (grid[:-1] <= hi) & ~filled)[0]
        filled[sel] = True
        for k in sel:  # one time at a time: contiguous copies, no transposes
            Y = dense(grid[k])
            np.multiply(Y[:N * N].reshape(N, N), scale, out=K[k])
            np.multiply(Y[N * N:N * N + N], scale, out=kvec[k])
    end = pieces[-1][2](t0)
    gains = TeamGains(t=np.asarray(grid, dtype=float), m=m, n=n, K=K, k=kvec,
                      P0=end[:N * N].reshape(N, N).copy(), p0=end[N * N:N * N + N].copy(),
                      r0=float(end[-1]), method='baseline')
    t_end = time.perf_counter()
    return {'time': t_end - t_start, 'integrate_time': t_integrated - t_start,
            'sample_time': t_end - t_integrated, 'nfev': int(nfev),
            'ode_steps': int(nsteps)}, gains


def run_lu(sc, tube, lq, grid) -> tuple[dict, object]:
    """
    Run a plain dense sampled-data recursion with LU solves (the package's math, timed).

    G = ωhI + W2 + h²Φ, S = W1 + hΦ, K_k = G⁻¹S, k_k = G⁻¹(w1 + hφ),
    P_k = W0 + Φ − S K_k, p_k = w0 + φ − K_kᵀ(w1 + hφ), r_k = c0 + ρ − (w1 + hφ)ᵀk_k.
    """
    from scipy.linalg import lu_factor, lu_solve

    from team_control.numerics.lq.gains import TeamGains
    from team_control.numerics.lq.moments import tube_moments

    t_start = time.perf_counter()
    moments = tube_moments(tube, grid)
    t_moments = time.perf_counter()
    m, n = sc.m, sc.dimension
    N = m * n
    omega = sc.omega
    beta = sc.betas
    diag_beta = np.diag(beta)
    LI = np.kron(lq.coupling, np.eye(n))
    steps = len(grid) - 1
    K = np.empty((steps, N, N))
    kvec = np.empty((steps, N))
    M = sc.targets.ravel()
    Phi, phi, rho = np.eye(N), -M, float(M @ M)
    for step in range(steps - 1, -1, -1):
        h = float(moments.h[step])
        Qi = moments.Qinv[step]
        W0 = np.kron(diag_beta, Qi[0]) - h * LI
        W1 = np.kron(diag_beta, Qi[1]) - (h ** 2 / 2.0) * LI
        W2 = np.kron(diag_beta, Qi[2]) - (h ** 3 / 3.0) * LI
        w0 = -np.kron(beta, moments.Qinv_q[step, 0])
        w1 = -np.kron(beta, moments.Qinv_q[step, 1])
        G = omega * h * np.eye(N) + W2 + h * h * Phi
        S = W1 + h * Phi
        g = w1 + h * phi
        lu = lu_factor(G)
        Kk = lu_solve(lu, S)
        kk = lu_solve(lu, g)
        rho = lq.constant_weight * float(moments.qQq[step]) + rho - float(g @ kk)
        phi = w0 + phi - Kk.T @ g
        Phi = W0 + Phi - S @ Kk
        K[step] = Kk
        kvec[step] = kk
    gains = TeamGains(t=np.asarray(grid, dtype=float), m=m, n=n, K=K, k=kvec, P0=Phi, p0=phi,
                      r0=rho, method='lu')
    t_end = time.perf_counter()
    return {'time': t_end - t_start, 'moments_time': t_moments - t_start,
            'solve_time': t_end - t_moments}, gains


RUNNERS = {'exact': run_exact, 'baseline': run_baseline, 'lu': run_lu}


def worker(variant: str, m: int, mode: str, tube_scale: float, warm_mb: float) -> None:
    """
    Run ``variant`` once for ``m`` members in ``mode`` (check / timed); print RESULT.

    A timed run first touches ``warm_mb`` MB (the parent passes what the check run of the
    same case grew by, plus a margin; at least 1.25 × the gains).
    """
    import scipy.integrate  # noqa: F401  (imports outside the timed region)
    import scipy.linalg  # noqa: F401
    import team_control.numerics.closed_loop  # noqa: F401
    import team_control.numerics.evaluation.cost  # noqa: F401
    import team_control.numerics.lq.moments  # noqa: F401
    import team_control.numerics.lq.sampled  # noqa: F401

    sc, tube, lq, grid = setup_case(m, tube_scale)
    N = m * sc.dimension
    steps = len(grid) - 1
    gain_bytes = steps * N * N * 8 + steps * N * 8
    out = {'variant': variant, 'm': m, 'N': N, 'mode': mode, 'gain_mb': gain_bytes / MB}
    if mode == 'timed':
        out.update(touch_times(gain_bytes))
        warm_bytes = max(int(warm_mb * MB), int(1.25 * gain_bytes)) + 64 * 2 ** 20
        out['warmup_mb'] = warm_bytes / MB
        out['warmup_time'] = warm_up(warm_bytes)
    out['rss_before_mb'] = _status_kb('VmRSS') / 1024.0
    out['peak_reset'] = reset_peak()

    busy0, steal0 = cpu_counters()
    cpu = time.process_time()
    wall = time.perf_counter()
    result, gains = RUNNERS[variant](sc, tube, lq, grid)
    wall = time.perf_counter() - wall
    out['cpu_time'] = time.process_time() - cpu
    out['wall_time'] = wall
    busy1, steal1 = cpu_counters()
    out['others_cores'] = max(0.0, (busy1 - busy0 - out['cpu_time']) / wall)
    out['steal_cores'] = (steal1 - steal0) / wall
    out.update(result)
    out['peak_rss_mb'] = peak_rss_mb()
    out['growth_mb'] = out['peak_rss_mb'] - out['rss_before_mb']

    if mode == 'check':
        X0 = sc.starts.ravel()
        out['V'] = gains.value(X0) if np.isfinite(gains.r0) else float('nan')
        t = time.perf_counter()
        out['J'] = closed_loop_cost(sc, tube, gains)
        out['cost_eval_time'] = time.perf_counter() - t
        if variant == 'lu':
            _, ref = run_exact(sc, tube, lq, grid)
            out['lu_K_diff'] = float(np.max(np.abs(gains.K - ref.K) / np.max(np.abs(ref.K))))
            out['lu_k_diff'] = float(np.max(np.abs(gains.k - ref.k) / np.max(np.abs(ref.k))))
            out['lu_V_diff'] = abs(gains.value(X0) - ref.value(X0)) / abs(ref.value(X0))
    print('RESULT ' + json.dumps(out), flush=True)


# --------------------------------------------------------------------------- parent

def machine_lines(env: dict) -> list[str]:
    """Machine, library versions and BLAS, for the top of the report."""
    import scipy

    lines = [f'- machine: {platform.machine()}, {os.cpu_count()} CPUs (nproc '
             f'{len(os.sched_getaffinity(0))}), {platform.platform()}',
             f'- python {platform.python_version()}, numpy {np.__version__}, '
             f'scipy {scipy.__version__}']
    try:
        with open('/proc/cpuinfo') as fh:
            model = next((line.split(':', 1)[1].strip() for line in fh
                          if line.startswith('model name')), None)
        if model:
            lines.append(f'- cpu: {model}')
    except OSError:
        pass
    try:
        from threadpoolctl import threadpool_info

        import scipy.linalg  # noqa: F401  (load scipy's BLAS too)

        for info in threadpool_info():
            lines.append(f"- {info.get('user_api')}: {info.get('internal_api')} "
                         f"{info.get('version')}, {info.get('num_threads')} threads, "
                         f"{info.get('architecture', '')} ({Path(info.get('filepath', '')).name})")
    except ImportError:
        lines.append('- BLAS: (threadpoolctl not installed)')
    pinned = {k: v for k, v in env.items() if k.endswith('_NUM_THREADS')}
    if pinned:
        lines.append(f'- workers run with {pinned}')
    lines.append(f'- load average at start: {os.getloadavg()[0]:.2f}')
    return lines


def _rss_mb(pid: int) -> float:
    """Return the current RSS of process ``pid`` in MB (0 if it is gone)."""
    try:
        with open(f'/proc/{pid}/status') as fh:
            for line in fh:
                if line.startswith('VmRSS:'):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def run_worker(variant: str, m: int, mode: str, env: dict, rss_cap_mb: float,
               timeout: float, extra: list[str], warm_mb: float = 0.0) -> dict:
    """
    Run one worker subprocess and return its parsed RESULT line.

    The worker is killed (and the bench stops) if its RSS passes ``rss_cap_mb`` or it runs
    longer than ``timeout`` seconds: the machine is shared.
    """
    import tempfile

    cmd = [sys.executable, str(Path(__file__).resolve()), '--worker', variant, '--m', str(m),
           '--mode', mode, '--warm-mb', f'{warm_mb:.1f}'] + extra
    if mode == 'timed':
        env = {**env, **RETAIN_MEMORY}
    with tempfile.TemporaryFile('w+') as out, tempfile.TemporaryFile('w+') as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, env=env)
        started, reason = time.perf_counter(), None
        while proc.poll() is None:
            if _rss_mb(proc.pid) > rss_cap_mb:
                reason = f'RSS above {rss_cap_mb:.0f} MB'
            elif time.perf_counter() - started > timeout:
                reason = f'running longer than {timeout:.0f} s'
            if reason:
                proc.kill()
                proc.wait()
                break
            time.sleep(0.05)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    lines = [line for line in stdout.splitlines() if line.startswith('RESULT ')]
    if reason or proc.returncode != 0 or not lines:
        sys.stderr.write(stdout + stderr)
        raise RuntimeError(f'worker {variant} m={m} failed (exit {proc.returncode}'
                           f'{"; killed: " + reason if reason else ""})')
    return json.loads(lines[-1][len('RESULT '):])


def _mm(values: list[float], fmt: str = '{:.3f}') -> str:
    """Format 'min / median' of ``values``."""
    return f'{fmt.format(min(values))} / {fmt.format(statistics.median(values))}'


def _rel(gap: float, ref: float) -> str:
    """Format a gap relative to |ref|, signed."""
    return f'{gap / abs(ref):+.2e}'


def report(checks: dict, timed: dict, ms: tuple[int, ...], repeat: int) -> None:
    """Print the markdown tables and the summary lines."""
    def vals(m, v, key='time'):
        return [r[key] for r in timed[m][v]]

    def med(m, v, key='time'):
        return statistics.median(vals(m, v, key))

    print(f'\n### Exact planner vs baseline (n = 3, 1 000 steps; times in s, min / median '
          f'of {repeat} timed run(s), each in a fresh subprocess, memory warm)\n')
    print('| m | N = mn | exact planner | baseline (RK45) | exact / baseline | RHS evals '
          '| exact J − V (rel) | baseline J − V_sd (rel) | peak RSS exact [MB] '
          '| peak RSS baseline [MB] | gains [MB] | touch [s] |')
    print('|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|')
    for m in ms:
        ex, bl = checks[m]['exact'], checks[m]['baseline']
        V = ex['V']
        print(f"| {m} | {ex['N']} | {_mm(vals(m, 'exact'))} | {_mm(vals(m, 'baseline'))} "
              f"| {med(m, 'exact') / med(m, 'baseline'):.2f} | {bl['nfev']} "
              f"| {_rel(ex['J'] - V, V)} | {_rel(bl['J'] - V, V)} "
              f"| {ex['peak_rss_mb']:.0f} | {bl['peak_rss_mb']:.0f} | {ex['gain_mb']:.1f} "
              f"| {_mm(vals(m, 'exact', 'touch'))} |")

    print('\n### Plain dense recursion with LU solves (same sampled-data math; LU on G_k, '
          'full P updates by matmul, arrays allocated every step)\n')
    print('| m | dense LU [s] | exact [s] | LU / exact | max ΔK (rel) | max Δk (rel) '
          '| ΔV (rel) | peak RSS LU [MB] |')
    print('|---:|---:|---:|---:|---:|---:|---:|---:|')
    for m in ms:
        lu = checks[m]['lu']
        print(f"| {m} | {_mm(vals(m, 'lu'))} | {_mm(vals(m, 'exact'))} "
              f"| {med(m, 'lu') / med(m, 'exact'):.2f} | {lu['lu_K_diff']:.1e} "
              f"| {lu['lu_k_diff']:.1e} | {lu['lu_V_diff']:.1e} | {lu['peak_rss_mb']:.0f} |")

    print('\n### Details (timed runs: medians; others / steal: max over the timed runs)\n')
    print('| m | variant | part 1 [s] | part 2 [s] | cpu / wall | others [cores] '
          '| steal [cores] | touch [s] | rewrite [s] | cold run [s] | J | J − V_sd '
          '| J − V_own (rel) |')
    print('|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|')
    parts = {'exact': ('moments_time', 'solve_time'), 'lu': ('moments_time', 'solve_time'),
             'baseline': ('integrate_time', 'sample_time')}
    for m in ms:
        V = checks[m]['exact']['V']
        for v in VARIANTS:
            a, b = (med(m, v, key) for key in parts[v])
            J = checks[m][v]['J']
            print(f'| {m} | {v} | {a:.3f} | {b:.3f} '
                  f"| {med(m, v, 'cpu_time') / med(m, v, 'wall_time'):.2f} "
                  f"| {max(vals(m, v, 'others_cores')):.2f} "
                  f"| {max(vals(m, v, 'steal_cores')):.2f} "
                  f"| {med(m, v, 'touch'):.3f} | {med(m, v, 'rewrite'):.3f} "
                  f"| {checks[m][v]['time']:.3f} | {J:.10g} | {J - V:+.2e} "
                  f"| {_rel(J - checks[m][v]['V'], checks[m][v]['V'])} |")
    print('\npart 1 / part 2: exact and lu = tube_moments / recursion; baseline = solve_ivp / '
          'sampling the gains at the steps. cold run: the check run (no warm-up). V_own: '
          'the value the variant itself predicts, X0ᵀP0X0 + 2p0ᵀX0 + r0 (for the baseline '
          'the continuous-time value).')

    print()
    if GOAL_M in ms:
        ex = vals(GOAL_M, 'exact')
        verdict = 'MET' if statistics.median(ex) <= GOAL_SECONDS else 'NOT MET'
        print(f'goal: exact planner at m = {GOAL_M} ≤ {GOAL_SECONDS:g} s: {verdict} '
              f'({statistics.median(ex):.2f} s median, {min(ex):.2f} s min; cold process '
              f"{checks[GOAL_M]['exact']['time']:.2f} s)")
        lu = vals(GOAL_M, 'lu')
        speedup = statistics.median(lu) / statistics.median(ex)
        agree = checks[GOAL_M]['lu']['lu_K_diff']
        print(f'a plain dense recursion with LU solves at m = {GOAL_M}: '
              f'{statistics.median(lu):.2f} s median ({min(lu):.2f} s min); the package’s '
              f'Cholesky/symmetric recursion is {speedup:.2f}× faster (medians); their gains '
              f'agree to {agree:.1e} (max |ΔK| / max |K|)')
        peak = checks[GOAL_M]['exact']['peak_rss_mb']
        within = 'within' if peak <= MEMORY_LIMIT_MB else 'OVER'
        gain_mb = checks[GOAL_M]['exact']['gain_mb']
        print(f'memory: exact planner peak RSS at m = {GOAL_M}: {peak:.0f} MB ({within} '
              f'~{MEMORY_LIMIT_MB:.0f} MB; gain arrays {gain_mb:.0f} MB); baseline '
              f"{checks[GOAL_M]['baseline']['peak_rss_mb']:.0f} MB")
    else:
        print(f'goal: exact planner at m = {GOAL_M} ≤ {GOAL_SECONDS:g} s: not measured '
              f'(m = {GOAL_M} not in this run)')
    worst = max(abs(checks[m]['exact']['J'] - checks[m]['exact']['V'])
                / abs(checks[m]['exact']['V']) for m in ms)
    print(f'exact planner: max |J − V| / |V| over all m = {worst:.1e}')
    worst_lu = max(checks[m]['lu']['lu_K_diff'] for m in ms)
    verdict = 'OK, ≤' if worst_lu <= 1e-9 else 'ABOVE'
    print(f'dense LU vs package gains: max relative difference over all m = {worst_lu:.1e} '
          f'({verdict} 1e-9)')
    runs = [(m, v, i + 1, r['others_cores']) for m in ms for v in VARIANTS
            for i, r in enumerate(timed[m][v])]
    noisy = [run for run in runs if run[3] > CONTENDED]
    if not noisy:
        print(f'no timed run was contended (other processes ≤ {CONTENDED} cores while timing)')
    elif len(noisy) > 6:
        print(f'CONTENDED: in {len(noisy)} of {len(runs)} timed runs other processes used '
              f'> {CONTENDED} cores (up to {max(run[3] for run in noisy):.2f}); '
              'times are not those of an idle machine')
    else:
        print(f'contended timed runs (other processes > {CONTENDED} cores while timing): '
              + ', '.join(f'm={m} {v} #{i} ({c:.2f})' for m, v, i, c in noisy))


# --------------------------------------------------------------------- structured planner paths

STRUCTURED_CASES = (
    ('generic', 'dense', (10, 100)),
    ('axes', 'per_axis', (10, 100)),
    ('equal', 'modal', (10, 100, 1000)),
    ('both', 'per_axis_modal', (10, 100, 1000)),
    ('uniform', 'uniform', (10, 100, 1000, 10000)),
)
"""(family of bench/_structured.py, the path auto takes, the m it can run). Not run: dense
at m = 1 000 (its gains are steps (mn)² = 72 GB), per_axis at m = 1 000 (n·steps·m² =
24 GB), modal at m = 10 000 (U alone is 800 MB and its eigendecomposition O(m³))."""
STRUCTURED_MS = (10, 100, 1000, 10000)
SCRIPT_MAX_M = 100
"""The RK45 script (bench/rk45_script.py) runs up to this m: at m = 1 000 its sampled gains
alone would be steps (mn)² · 8 B = 72 GB, and every RK stage a 3 000³ product."""
SIMULATE_M = 1000


def structured_worker(family: str, m: int) -> None:
    """Plan (make_plan) one structured case in this fresh process; fly it; print RESULT."""
    import team_control.numerics.closed_loop  # noqa: F401  (imports outside the timed region)
    from team_control.numerics.closed_loop import simulate
    from team_control.numerics.evaluation.cost import team_cost
    from team_control.numerics.plan import make_plan
    from _structured import make_structured

    sc = make_structured(family, m)
    reset_peak()
    before = _status_kb('VmRSS') / 1024.0
    t = time.perf_counter()
    plan = make_plan(sc)
    elapsed = time.perf_counter() - t
    out = {'family': family, 'm': m, 'path': plan.gains.path, 'time': elapsed,
           'peak_mb': peak_rss_mb(), 'growth_mb': peak_rss_mb() - before,
           'V': plan.predicted_cost}
    t = time.perf_counter()
    trajectory = simulate(plan.gains, sc.starts, sc.names)
    out['fly_time'] = time.perf_counter() - t
    t = time.perf_counter()
    out['J'] = team_cost(trajectory, plan.tube, sc.omega, sc.betas, sc.kappa,
                         sc.targets).total
    out['cost_time'] = time.perf_counter() - t
    print('RESULT ' + json.dumps(out), flush=True)


def _child(cmd: list[str], env: dict) -> dict:
    """
    Run ``cmd`` as a whole process: wall time, its own peak RSS and CPU (os.wait4), stdout.

    ``others``: the cores the rest of the machine used meanwhile (/proc/stat busy time
    minus the child's own CPU, over the wall time; > CONTENDED flags a contended run).
    """
    import tempfile

    with tempfile.TemporaryFile('w+') as out, tempfile.TemporaryFile('w+') as err:
        busy0, _ = cpu_counters()
        t = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        busy1, _ = cpu_counters()
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    if proc.returncode != 0:
        sys.stderr.write(stdout + stderr)
        raise RuntimeError(f'{cmd} failed (exit {proc.returncode})')
    cpu = usage.ru_utime + usage.ru_stime
    return {'time': wall, 'peak_mb': usage.ru_maxrss / 1024.0, 'stdout': stdout, 'cpu': cpu,
            'others': max(0.0, (busy1 - busy0 - cpu) / wall)}


def _median_run(runs: list[dict]) -> dict:
    """Median time, max peak RSS and max others' load of repeated whole-process runs."""
    return {'time': statistics.median(r['time'] for r in runs),
            'times': [r['time'] for r in runs],
            'peak_mb': max(r['peak_mb'] for r in runs),
            'others': max(r['others'] for r in runs)}


def structured_main(args, env: dict) -> int:
    """
    Run the structured bench: per path and m, whole processes against the RK45 script.

    For each (family, m): ``team-control plan FILE`` and, for m ≤ SCRIPT_MAX_M, the plain
    RK45 script on the same file, alternately, ``--repeat`` times each (medians; their
    ratio is the same-run comparison); make_plan in a fresh worker (time, flown J − V).
    Then ``team-control simulate --no-figures`` at m = 100 and 1 000 (equal β).
    """
    import tempfile

    from _structured import make_structured, write_yaml

    ms = tuple(int(v) for v in args.ms.split(',')) if args.ms else STRUCTURED_MS
    repeat = max(1, args.repeat if args.repeat is not None else (1 if args.quick else 3))
    print('## bench/planner.py --structured (planner paths)\n')
    print('\n'.join(machine_lines(env)))
    print(f'- {repeat} whole-process run(s) per case (medians), m in {list(ms)}')
    started = time.perf_counter()
    cli = [sys.executable, '-m', 'team_control.cli']
    script = [sys.executable, str(HERE / 'rk45_script.py')]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for family, path, possible in STRUCTURED_CASES:
            for m in (m for m in ms if m in possible):
                scenario_file = write_yaml(make_structured(family, m), tmp / f'{family}{m}.yaml')
                cmd = [sys.executable, str(Path(__file__).resolve()), '--structured-worker',
                       family, '--m', str(m)]
                res = _child(cmd, env)
                line = [x for x in res['stdout'].splitlines() if x.startswith('RESULT ')][-1]
                r = json.loads(line[len('RESULT '):])
                r['file_kb'] = scenario_file.stat().st_size / 1024.0
                plans, scripts = [], []
                for _ in range(repeat):
                    plans.append(_child(cli + ['plan', str(scenario_file)], env))
                    if m <= SCRIPT_MAX_M:
                        scripts.append(_child(script + [str(scenario_file)], env))
                written = _child(cli + ['plan', str(scenario_file), '-o', str(tmp / 'plan.npz')],
                                 env)
                r['plan_o'] = written['time']
                r['plan_file_kb'] = (tmp / 'plan.npz').stat().st_size / 1024.0
                (tmp / 'plan.npz').unlink()
                r['plan'] = _median_run(plans)
                r['script'] = _median_run(scripts) if scripts else None
                rows.append(r)
                ratio = (f" / script {r['script']['time']:.2f} s" if scripts else '')
                sys.stderr.write(f"{family:8s} m={m:5d} {r['path']:15s} plan "
                                 f"{r['plan']['time']:.2f} s{ratio}\n")
        sims = {}
        if SIMULATE_M in ms or 100 in ms:
            for m in sorted({100, SIMULATE_M} & set(ms)):
                equal = write_yaml(make_structured('equal', m), tmp / f'sim{m}.yaml')
                sims[m] = _child(cli + ['simulate', str(equal), '-o', str(tmp / f'sim{m}'),
                                        '--no-figures'], env)
                sys.stderr.write(f"simulate equal m={m}: {sims[m]['time']:.1f} s\n")

    print('\n### Planner paths: `team-control plan FILE` as a whole process vs the '
          'plain RK45 script on the same file, same run (n = 3, 1 000 steps)\n')
    print('| family | path | m | plan [s] | RK45 script [s] | plan / script | make_plan in '
          'process [s] | peak RSS plan / script [MB] | scenario / plan file [kB] '
          '| flown J − V (rel) | others [cores] |')
    print('|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|')
    for r in rows:
        sc_ = r['script']
        script_time = f"{sc_['time']:.2f}" if sc_ else f'not run (m > {SCRIPT_MAX_M})'
        ratio = f"{r['plan']['time'] / sc_['time']:.3f}" if sc_ else '—'
        peaks = f"{r['plan']['peak_mb']:.0f} / " + (f"{sc_['peak_mb']:.0f}" if sc_ else '—')
        others = max(r['plan']['others'], sc_['others'] if sc_ else 0.0)
        print(f"| {r['family']} | {r['path']} | {r['m']} | {r['plan']['time']:.2f} "
              f"| {script_time} | {ratio} | {r['time']:.3f} | {peaks} "
              f"| {r['file_kb']:.0f} / {r['plan_file_kb']:.0f} | {_rel(r['J'] - r['V'], r['V'])} "
              f'| {others:.2f} |')
    print('\nplan [s]: median wall time of `team-control plan FILE` as a whole process '
          '(start-up, YAML, tube, gains, team-fit checks); the plan file is from one more run '
          'with -o (its time in the goals below); others: the most cores the rest of the '
          "machine used during any of the case's runs.")

    print('\n### Goals\n')
    by = {(r['family'], r['m']): r for r in rows}
    axes = by.get(('axes', 100))
    if axes and axes['script']:
        ratio = axes['plan']['time'] / axes['script']['time']
        print(f"- `plan` m = 100, fixed axes (per_axis): {axes['plan']['time']:.2f} s vs the "
              f"RK45 script {axes['script']['time']:.2f} s: {ratio:.3f}× (goal ≤ 1×: "
              f"{'MET' if ratio <= 1 else 'NOT MET'})")
    if SIMULATE_M in sims:
        sim = sims[SIMULATE_M]
        ok = sim['time'] <= 60 and sim['peak_mb'] <= 4096
        base = sims.get(100)
        same_run = (f"; simulate at m = 100 {base['time']:.1f} s in this run, so "
                    f"{sim['time'] / base['time']:.1f}× for 10× the members" if base else '')
        equal100 = by.get(('equal', 100))
        vs_script = (f"; {sim['time'] / equal100['script']['time']:.2f}× the RK45 script's "
                     'plan alone at m = 100' if equal100 and equal100['script'] else '')
        print(f'- `simulate --no-figures` m = {SIMULATE_M}, equal β (modal): '
              f"{sim['time']:.1f} s, peak RSS {sim['peak_mb']:.0f} MB (goal ≤ 60 s and "
              f"≤ 4 GB: {'MET' if ok else 'NOT MET'}; others {sim['others']:.2f} cores)"
              f'{same_run}{vs_script}')
    uni = by.get(('uniform', 10000))
    if uni:
        print('- `plan` m = 10 000, uniform κ (`kappa: {uniform: ..}`, a '
              f"{uni['file_kb'] / 1024:.1f} MB file): {uni['plan']['time']:.2f} s, peak RSS "
              f"{uni['plan']['peak_mb']:.0f} MB (goal ≤ 10 s: "
              f"{'MET' if uni['plan']['time'] <= 10 else 'NOT MET'}); with -o "
              f"{uni['plan_o']:.2f} s and a {uni['plan_file_kb'] / 1024:.1f} MB plan file")
    dense = by.get(('generic', 100))
    if dense and dense['script']:
        print(f"- dense path m = 100 (rotating axes, unequal β): {dense['plan']['time']:.2f} s "
              f"vs the RK45 script {dense['script']['time']:.2f} s "
              f"({dense['plan']['time'] / dense['script']['time']:.2f}×; measured "
              '1.5–2.0× before the structured paths: the dense recursion is unchanged)')
    worst = max(abs(r['J'] - r['V']) / abs(r['V']) for r in rows) if rows else float('nan')
    print(f'- flown J − V over every case: max {worst:.1e} relative')
    print(f'\n(total bench wall time {time.perf_counter() - started:.0f} s)')
    return 0


def main(argv: list[str] | None = None) -> int:
    """Parent: run every case in fresh workers and print the tables; or be a worker."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--quick', action='store_true',
                        help='smoke run: m up to 30, 1 timed repeat')
    parser.add_argument('--repeat', type=int, default=None,
                        help='timed fresh-subprocess runs of every case (default 3; 1 with '
                             '--quick)')
    parser.add_argument('--ms', type=str, default=None,
                        help='comma-separated member counts (default 3,10,30,100)')
    parser.add_argument('--blas-threads', type=int, default=None,
                        help="pin the workers' BLAS threads (default: the library default)")
    parser.add_argument('--tube-scale', type=float, default=1.0,
                        help='scale the tube semi-axes (κ rescales with it; default 1)')
    parser.add_argument('--quiet-wait', type=float, default=60.0,
                        help='before each timed run wait up to this many s for the other '
                             'processes to use < 0.3 cores (default 60; 0 = do not wait)')
    parser.add_argument('--quiet-budget', type=float, default=300.0,
                        help='total seconds the whole bench may spend waiting (default 300)')
    parser.add_argument('--rss-cap', type=float, default=4096.0,
                        help='kill a worker whose RSS passes this many MB (default 4096)')
    parser.add_argument('--timeout', type=float, default=600.0,
                        help='kill a worker running longer than this many s (default 600)')
    parser.add_argument('--structured', action='store_true',
                        help='the structured planner paths (per-axis, modal, uniform) and the '
                             'whole-process goals, instead of the dense tables (--ms: '
                             'default 10,100,1000,10000; --quick: 1 run per case)')
    parser.add_argument('--worker', choices=VARIANTS, help=argparse.SUPPRESS)
    parser.add_argument('--structured-worker', help=argparse.SUPPRESS)
    parser.add_argument('--m', type=int, help=argparse.SUPPRESS)
    parser.add_argument('--mode', choices=('check', 'timed'), default='timed',
                        help=argparse.SUPPRESS)
    parser.add_argument('--warm-mb', type=float, default=0.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        worker(args.worker, args.m, args.mode, args.tube_scale, args.warm_mb)
        return 0
    if args.structured_worker:
        structured_worker(args.structured_worker, args.m)
        return 0

    ms = tuple(int(s) for s in args.ms.split(',')) if args.ms else (
        MS_QUICK if args.quick else MS_FULL)
    repeat = max(1, args.repeat if args.repeat is not None else (1 if args.quick else 3))
    env = dict(os.environ)
    if args.blas_threads:
        for key in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
            env[key] = str(args.blas_threads)
    extra = ['--tube-scale', repr(args.tube_scale)] if args.tube_scale != 1.0 else []

    if args.structured:
        return structured_main(args, env)
    print('## bench/planner.py\n')
    print('\n'.join(machine_lines(env)))
    if extra:
        print(f'- tube semi-axes scaled by {args.tube_scale:g}')
    checks: dict = {m: {} for m in ms}
    timed: dict = {m: {v: [] for v in VARIANTS} for m in ms}
    started = time.perf_counter()

    budget = [args.quiet_budget]

    def run(v, m, mode, label):
        quiet = float('nan')
        wait = min(args.quiet_wait, budget[0])
        if mode == 'timed' and wait > 0:
            t0 = time.perf_counter()
            quiet = wait_for_quiet(wait, CONTENDED)
            budget[0] -= time.perf_counter() - t0
        warm = 1.15 * checks[m][v]['growth_mb'] if mode == 'timed' else 0.0
        res = run_worker(v, m, mode, env, args.rss_cap, args.timeout, extra, warm)
        res['others_before'] = quiet
        sys.stderr.write(f'm={m:4d} {v:9s} {label:10s}: {res["time"]:.3f} s, peak '
                         f'{res["peak_rss_mb"]:.0f} MB, other processes {quiet:.2f} before / '
                         f'{res["others_cores"]:.2f} during (cores)\n')
        return res

    for m in ms:
        for v in VARIANTS:
            checks[m][v] = run(v, m, 'check', 'check')
        for r in range(repeat):
            for v in VARIANTS:
                timed[m][v].append(run(v, m, 'timed', f'timed {r + 1}/{repeat}'))
    report(checks, timed, ms, repeat)
    print(f'\n(total bench wall time {time.perf_counter() - started:.0f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
