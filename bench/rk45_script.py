"""
The plain script a user would write instead of ``team-control plan`` (the planner paths' baseline).

    python bench/rk45_script.py SCENARIO.yaml

yaml.safe_load, W(t), w(t), c(t) from the file (waypoint tube, κ as a pair list, a
matrix or {uniform: value}), scipy solve_ivp RK45 (rtol 1e-8, atol 1e-10) on the
flattened continuous Riccati ODE for P (mn × mn), p and r backward from θ, knot to knot,
with dense output;
then the continuous gains sampled at every step, K_k = P(t_k)/ω, k_k = p(t_k)/ω. Prints
V(t0, X0) of the continuous solution.
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.integrate import solve_ivp
import yaml


def main(path: str) -> None:
    """Plan the scenario file ``path`` the plain way and print V(t0, X0)."""
    with open(path) as fh:
        data = yaml.safe_load(fh)
    members = data['members']
    names = [mem['name'] for mem in members]
    m, n = len(members), int(data['dimension'])
    N = m * n
    omega = float(data['omega'])
    beta = np.array([float(mem['beta']) for mem in members])
    kappa = np.zeros((m, m))
    raw = data['kappa']
    if isinstance(raw, dict):   # kappa: {uniform: value}
        kappa = np.full((m, m), float(raw['uniform']))
        np.fill_diagonal(kappa, 0.0)
    elif raw and isinstance(raw[0][0], str):
        for a, b, value in raw:
            kappa[names.index(a), names.index(b)] = kappa[names.index(b), names.index(a)] = value
    elif raw:
        kappa = np.array(raw, dtype=float)
    L = np.diag(kappa.sum(axis=1)) - kappa
    LI = np.kron(L, np.eye(n))
    knots = data['ellipsoid']['knots']
    kt = np.array([k['t'] for k in knots], dtype=float)
    kq = np.array([k['center'] for k in knots], dtype=float)
    kQ = np.array([k['shape'] for k in knots], dtype=float)

    def weights(t):
        j = min(max(int(np.searchsorted(kt, t, side='right')) - 1, 0), len(kt) - 2)
        f = (t - kt[j]) / (kt[j + 1] - kt[j])
        q = kq[j] + f * (kq[j + 1] - kq[j])
        Qinv = np.linalg.inv(kQ[j] + f * (kQ[j + 1] - kQ[j]))
        W = np.kron(np.diag(beta), Qinv) - LI
        return W, -np.kron(beta, Qinv @ q), beta.sum() * q @ Qinv @ q

    def rhs(t, y):
        P = y[:N * N].reshape(N, N)
        p = y[N * N:N * N + N]
        W, w, c = weights(t)
        return np.concatenate([(P @ P / omega - W).ravel(), P @ p / omega - w,
                               [p @ p / omega - c]])

    M = np.array([mem['target'] for mem in members], dtype=float).ravel()
    y = np.concatenate([np.eye(N).ravel(), -M, [M @ M]])
    hz = data['horizon']
    t0, theta, steps = float(hz['t0']), float(hz['theta']), int(hz['steps'])
    grid = t0 + (theta - t0) / steps * np.arange(steps + 1)
    edges = [theta] + sorted((b for b in kt if t0 < b < theta), reverse=True) + [t0]
    pieces = []
    for a, b in zip(edges[:-1], edges[1:]):
        sol = solve_ivp(rhs, (a, b), y, method='RK45', rtol=1e-8, atol=1e-10, dense_output=True)
        pieces.append((b, a, sol.sol))
        y = sol.y[:, -1]
    K = np.empty((steps, N, N))
    k = np.empty((steps, N))
    for s, t in enumerate(grid[:-1]):
        dense = next(d for lo, hi, d in pieces if lo <= t <= hi)
        Y = dense(t)
        K[s] = Y[:N * N].reshape(N, N) / omega
        k[s] = Y[N * N:N * N + N] / omega
    X0 = np.array([mem['start'] for mem in members], dtype=float).ravel()
    P0, p0, r0 = y[:N * N].reshape(N, N), y[N * N:N * N + N], y[-1]
    print(f'V(t0, X0) = {X0 @ P0 @ X0 + 2 * p0 @ X0 + r0:.12g} ({steps} gains of {N} x {N})')


if __name__ == '__main__':
    main(sys.argv[1])
