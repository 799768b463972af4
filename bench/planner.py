"""Times the team planner against a continuous-Riccati baseline (see bench/README.md).

    python bench/planner.py [--quick] [--repeat R] [--ms 3,10,30,100] [--blas-threads T]

For n = 3, 1 000 steps and m = 3, 10, 30, 100 members (bench/_scenarios.py) it runs,
each repeat of each case in a fresh subprocess:

exact     the package's planner: tube_moments + solve_sampled (the exact sampled-data
          optimum over piecewise-constant controls).
baseline  scipy solve_ivp (RK45, rtol 1e-8, atol 1e-10) on the flattened continuous
          Riccati ODE for P (N × N), p (N) and r, backward from θ with dense output
          (integrated knot to knot: the tube is only piecewise smooth), its gains
          sampled at the steps: K_k = P(t_k)/ω, k_k = p(t_k)/ω.
lu        a plain dense version of the same sampled-data recursion as the package
          (LU solves on G_k, full P updates with plain matmul, arrays allocated every
          step); its gains are checked against the package's.

For exact and baseline the closed loop is flown with the package's ``simulate`` and its
member-wise cost J evaluated with ``team_cost`` (outside the timed region); the gap is
J − V_sd with V_sd = the exact planner's predicted optimum gains.value(X0).

Each worker prints one line ``RESULT {json}`` on stdout; nothing large goes to disk.
The parent prints markdown tables to stdout and progress to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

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


# --------------------------------------------------------------------------- memory

def _status_kb(field: str) -> float:
    """A field of /proc/self/status in kB (nan where unavailable)."""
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
    """First write of a fresh buffer of ``nbytes``, a second write of the same buffer, and
    the first write of a new buffer of the same size allocated after freeing the first.

    ``touch`` includes the page faults (and, on a VM, the host backing fresh memory);
    ``rewrite`` is the memory bandwidth alone; ``refault`` is what a fresh allocation of
    the gains costs once the host has backed the memory (guest page faults only).
    """
    count = max(1, nbytes // 8)
    buf = np.empty(count)
    t = time.perf_counter()
    buf.fill(1.0)
    touch = time.perf_counter() - t
    t = time.perf_counter()
    buf.fill(2.0)
    rewrite = time.perf_counter() - t
    del buf
    buf = np.empty(count)
    t = time.perf_counter()
    buf.fill(3.0)
    refault = time.perf_counter() - t
    del buf
    return {'touch': touch, 'rewrite': rewrite, 'refault': refault}


def warm_up(nbytes: int) -> float:
    """Touch ``nbytes`` of memory and free it (so the host has backed it before timing)."""
    t = time.perf_counter()
    buf = np.ones(max(1, nbytes // 8))
    buf[::512] += 1.0
    del buf
    return time.perf_counter() - t


# --------------------------------------------------------------------------- problem

def setup_case(m: int):
    """Scenario, tube, team LQ and grid of the bench case with ``m`` members."""
    from _scenarios import make_scenario
    from team_control.numerics.team_lq import TeamLQ
    from team_control.numerics.tube import build_tube

    sc = make_scenario(m)
    tube = build_tube(sc.ellipsoid, sc.horizon)
    return sc, tube, TeamLQ.from_scenario(sc), sc.horizon.grid


def closed_loop_cost(sc, tube, gains) -> float:
    """J of the closed loop flown with ``gains`` from the scenario's starts."""
    from team_control.numerics.closed_loop import simulate
    from team_control.numerics.cost import team_cost

    trajectory = simulate(gains, sc.starts, sc.names)
    return team_cost(trajectory, tube, sc.omega, sc.betas, sc.kappa, sc.targets).total


def run_exact(sc, tube, lq, grid) -> tuple[dict, object]:
    """The package's planner: tube_moments + solve_sampled (timed)."""
    from team_control.numerics.moments import tube_moments
    from team_control.numerics.sampled import solve_sampled

    t0 = time.perf_counter()
    moments = tube_moments(tube, grid)
    t1 = time.perf_counter()
    gains = solve_sampled(lq, moments, grid)
    t2 = time.perf_counter()
    return {'time': t2 - t0, 'moments_time': t1 - t0, 'solve_time': t2 - t1}, gains


def running_weights(sc, tube, coupling_kron):
    """W(t), w(t), c(t) assembled from the tube at time t (bench's own assembly).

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

    from team_control.numerics.gains import TeamGains

    t_start = time.perf_counter()
    m, n = sc.m, sc.dimension
    N = m * n
    omega = sc.omega
    weights = running_weights(sc, tube, np.kron(lq.coupling, np.eye(n)))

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
    chunk = 64
    scale = 1.0 / omega
    for lo, hi, dense in pieces:
        sel = np.nonzero((grid[:-1] >= lo) & (grid[:-1] <= hi) & ~filled)[0]
        filled[sel] = True
        for start in range(sel[0] if len(sel) else 0, sel[-1] + 1 if len(sel) else 0, chunk):
            part = slice(start, min(start + chunk, sel[-1] + 1))
            Y = dense(grid[part])
            np.multiply(Y[:N * N].T.reshape(-1, N, N), scale, out=K[part])
            np.multiply(Y[N * N:N * N + N].T, scale, out=kvec[part])
    end = pieces[-1][2](t0)
    gains = TeamGains(t=np.asarray(grid, dtype=float), m=m, n=n, K=K, k=kvec,
                      P0=end[:N * N].reshape(N, N).copy(), p0=end[N * N:N * N + N].copy(),
                      r0=float(end[-1]), method='baseline')
    t_end = time.perf_counter()
    return {'time': t_end - t_start, 'integrate_time': t_integrated - t_start,
            'sample_time': t_end - t_integrated, 'nfev': int(nfev), 'ode_steps': int(nsteps)}, gains


def run_lu(sc, tube, lq, grid) -> tuple[dict, object]:
    """A plain dense sampled-data recursion with LU solves (same math as the package, timed).

    G = ωhI + W2 + h²Φ, S = W1 + hΦ, K_k = G⁻¹S, k_k = G⁻¹(w1 + hφ),
    P_k = W0 + Φ − S K_k, p_k = w0 + φ − K_kᵀ(w1 + hφ), r_k = c0 + ρ − (w1 + hφ)ᵀk_k.
    """
    from scipy.linalg import lu_factor, lu_solve

    from team_control.numerics.gains import TeamGains
    from team_control.numerics.moments import tube_moments

    t_start = time.perf_counter()
    moments = tube_moments(tube, grid)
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
    return {'time': time.perf_counter() - t_start}, gains


RUNNERS = {'exact': run_exact, 'baseline': run_baseline, 'lu': run_lu}


def worker(variant: str, m: int, check: bool) -> None:
    """One timed run of ``variant`` for ``m`` members; prints ``RESULT {json}``."""
    load_before = os.getloadavg()[0]
    sc, tube, lq, grid = setup_case(m)
    N = m * sc.dimension
    steps = len(grid) - 1
    gain_bytes = steps * N * N * 8 + steps * N * 8
    out = {'variant': variant, 'm': m, 'N': N, 'gain_mb': gain_bytes / MB,
           'load_before': load_before}
    out.update(touch_times(gain_bytes))
    out['warmup_time'] = warm_up(int(1.25 * gain_bytes) + 32 * 2 ** 20)
    out['rss_before_mb'] = _status_kb('VmRSS') / 1024.0
    out['peak_reset'] = reset_peak()

    cpu = time.process_time()
    result, gains = RUNNERS[variant](sc, tube, lq, grid)
    out['cpu_time'] = time.process_time() - cpu
    out.update(result)
    out['peak_rss_mb'] = peak_rss_mb()
    out['load_after'] = os.getloadavg()[0]

    if check:
        X0 = sc.starts.ravel()
        out['V'] = gains.value(X0) if np.isfinite(gains.r0) else float('nan')
        t = time.perf_counter()
        out['J'] = closed_loop_cost(sc, tube, gains)
        out['cost_eval_time'] = time.perf_counter() - t
        if variant == 'lu':
            _, ref = run_exact(sc, tube, lq, grid)
            scale_K = float(np.max(np.abs(ref.K)))
            scale_k = float(np.max(np.abs(ref.k)))
            out['lu_K_diff'] = float(np.max(np.abs(gains.K - ref.K))) / scale_K
            out['lu_k_diff'] = float(np.max(np.abs(gains.k - ref.k))) / scale_k
            out['lu_V_diff'] = abs(gains.value(X0) - ref.value(X0)) / abs(ref.value(X0))
    print('RESULT ' + json.dumps(out), flush=True)


# --------------------------------------------------------------------------- parent

def machine_lines(env: dict) -> list[str]:
    """Machine, library versions and BLAS, for the top of the report."""
    import scipy

    lines = [f'- machine: {platform.machine()}, {os.cpu_count()} CPUs (nproc '
             f'{len(os.sched_getaffinity(0))}), {platform.platform()}',
             f'- python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}']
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


def run_worker(variant: str, m: int, check: bool, env: dict) -> dict:
    """Run one worker subprocess and return its parsed RESULT line."""
    cmd = [sys.executable, str(Path(__file__).resolve()), '--worker', variant, '--m', str(m)]
    if check:
        cmd.append('--check')
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    lines = [line for line in proc.stdout.splitlines() if line.startswith('RESULT ')]
    if proc.returncode != 0 or not lines:
        sys.stderr.write(proc.stdout + proc.stderr)
        raise RuntimeError(f'worker {variant} m={m} failed (exit {proc.returncode})')
    return json.loads(lines[-1][len('RESULT '):])


def _mm(values: list[float], fmt: str = '{:.3f}') -> str:
    """'min / median' of ``values``."""
    return f'{fmt.format(min(values))} / {fmt.format(statistics.median(values))}'


def _rel(gap: float, ref: float) -> str:
    return f'{gap / abs(ref):+.2e}'


def report(results: dict, ms: tuple[int, ...], repeat: int) -> None:
    """Print the markdown tables and the summary lines."""
    def times(m, v, key='time'):
        return [r[key] for r in results[m][v]]

    print(f'\n### Planner vs baseline (n = 3, 1 000 steps; {repeat} repeat(s), '
          'each in a fresh subprocess; times in s, min / median)\n')
    print('| m | N = mn | exact planner | baseline (RK45) | exact / baseline | RHS evals '
          '| exact J − V (rel) | baseline J − V_sd (rel) | peak RSS exact [MB] '
          '| peak RSS baseline [MB] | gains [MB] | touch [s] |')
    print('|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|')
    for m in ms:
        ex, bl = results[m]['exact'], results[m]['baseline']
        V = ex[0]['V']
        ratio = statistics.median(times(m, 'exact')) / statistics.median(times(m, 'baseline'))
        print(f"| {m} | {ex[0]['N']} | {_mm(times(m, 'exact'))} | {_mm(times(m, 'baseline'))} "
              f"| {ratio:.2f} | {bl[0]['nfev']} | {_rel(ex[0]['J'] - V, V)} "
              f"| {_rel(bl[0]['J'] - V, V)} | {max(r['peak_rss_mb'] for r in ex):.0f} "
              f"| {max(r['peak_rss_mb'] for r in bl):.0f} | {ex[0]['gain_mb']:.1f} "
              f"| {_mm(times(m, 'exact', 'touch'))} |")

    print('\n### Plain dense recursion with LU solves (same sampled-data math, '
          'allocation per step)\n')
    print('| m | dense LU [s] | exact [s] | LU / exact | max ΔK (rel) | max Δk (rel) '
          '| ΔV (rel) | peak RSS LU [MB] |')
    print('|---:|---:|---:|---:|---:|---:|---:|---:|')
    for m in ms:
        lu = results[m]['lu']
        ratio = statistics.median(times(m, 'lu')) / statistics.median(times(m, 'exact'))
        print(f"| {m} | {_mm(times(m, 'lu'))} | {_mm(times(m, 'exact'))} | {ratio:.2f} "
              f"| {lu[0]['lu_K_diff']:.1e} | {lu[0]['lu_k_diff']:.1e} | {lu[0]['lu_V_diff']:.1e} "
              f"| {max(r['peak_rss_mb'] for r in lu):.0f} |")

    print('\n### Details (medians over repeats)\n')
    print('| m | variant | moments / integrate [s] | solve / sample [s] | cpu / wall '
          '| touch [s] | refault [s] | rewrite [s] | load before–after (max) | V_sd | J | J − V_sd |')
    print('|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|')
    for m in ms:
        V = results[m]['exact'][0]['V']
        for v in VARIANTS:
            rs = results[m][v]
            med = {k: statistics.median(r[k] for r in rs)
                   for k in ('time', 'cpu_time', 'touch', 'refault', 'rewrite')}
            if v == 'exact':
                a, b = (statistics.median(r['moments_time'] for r in rs),
                        statistics.median(r['solve_time'] for r in rs))
            elif v == 'baseline':
                a, b = (statistics.median(r['integrate_time'] for r in rs),
                        statistics.median(r['sample_time'] for r in rs))
            else:
                a = b = float('nan')
            J = rs[0].get('J', float('nan'))
            load = (f"{max(r['load_before'] for r in rs):.2f}–"
                    f"{max(r['load_after'] for r in rs):.2f}")
            print(f"| {m} | {v} | {a:.3f} | {b:.3f} | {med['cpu_time'] / med['time']:.2f} "
                  f"| {med['touch']:.3f} | {med['refault']:.3f} | {med['rewrite']:.3f} | {load} "
                  f"| {V:.10g} | {J:.10g} | {J - V:+.2e} |")

    print()
    if GOAL_M in ms:
        ex = times(GOAL_M, 'exact')
        med = statistics.median(ex)
        verdict = 'MET' if med <= GOAL_SECONDS else 'NOT MET'
        print(f'goal: exact planner at m = {GOAL_M} ≤ {GOAL_SECONDS:g} s: {verdict} '
              f'({med:.2f} s median, {min(ex):.2f} s min)')
        lu = times(GOAL_M, 'lu')
        print(f'plain dense recursion with LU solves at m = {GOAL_M}: '
              f'{statistics.median(lu):.2f} s median ({min(lu):.2f} s min); the package\'s '
              f'Cholesky/symmetric recursion is {statistics.median(lu) / med:.2f}× faster '
              f'(median), gains agree to {results[GOAL_M]["lu"][0]["lu_K_diff"]:.1e} (rel)')
        peak = max(r['peak_rss_mb'] for r in results[GOAL_M]['exact'])
        print(f'memory: exact planner peak RSS at m = {GOAL_M}: {peak:.0f} MB '
              f'({"within" if peak <= MEMORY_LIMIT_MB else "OVER"} ~{MEMORY_LIMIT_MB:.0f} MB; '
              f'gains {results[GOAL_M]["exact"][0]["gain_mb"]:.0f} MB)')
    else:
        print(f'goal: exact planner at m = {GOAL_M} ≤ {GOAL_SECONDS:g} s: not measured '
              f'(m = {GOAL_M} not in this run)')
    worst = max(abs(results[m]['exact'][0]['J'] - results[m]['exact'][0]['V'])
                / abs(results[m]['exact'][0]['V']) for m in ms)
    print(f'exact planner: max |J − V| / |V| over m = {worst:.1e} (J = V to rounding)')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true',
                        help='smoke run: m up to 30, 1 repeat')
    parser.add_argument('--repeat', type=int, default=None,
                        help='fresh-subprocess repeats of every case (default 3; 1 with --quick)')
    parser.add_argument('--ms', type=str, default=None,
                        help='comma-separated member counts (default 3,10,30,100)')
    parser.add_argument('--blas-threads', type=int, default=None,
                        help='pin the workers\' BLAS threads (default: the library default)')
    parser.add_argument('--worker', choices=VARIANTS, help=argparse.SUPPRESS)
    parser.add_argument('--m', type=int, help=argparse.SUPPRESS)
    parser.add_argument('--check', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        worker(args.worker, args.m, args.check)
        return 0

    ms = tuple(int(s) for s in args.ms.split(',')) if args.ms else (
        MS_QUICK if args.quick else MS_FULL)
    repeat = args.repeat if args.repeat is not None else (1 if args.quick else 3)
    env = dict(os.environ)
    if args.blas_threads:
        for key in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
            env[key] = str(args.blas_threads)

    print('## bench/planner.py\n')
    print('\n'.join(machine_lines(env)))
    results: dict = {m: {v: [] for v in VARIANTS} for m in ms}
    started = time.perf_counter()
    for m in ms:
        for r in range(repeat):
            for v in VARIANTS:
                res = run_worker(v, m, check=(r == 0), env=env)
                results[m][v].append(res)
                sys.stderr.write(f'm={m:4d} {v:9s} repeat {r + 1}/{repeat}: '
                                 f"{res['time']:.3f} s, peak {res['peak_rss_mb']:.0f} MB, "
                                 f"load {res['load_before']:.2f}\n")
    report(results, ms, repeat)
    print(f'\n(total bench wall time {time.perf_counter() - started:.0f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
