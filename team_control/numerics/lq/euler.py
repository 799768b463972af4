"""
The paper's explicit Euler on the Riccati system (Algorithm 1, typos fixed).

Kept as ``method: euler`` for comparison with the exact sampled-data gains. Backward
in time from P(θ) = I, p(θ) = −M̄, r(θ) = |M̄|² (docs/interface.md §1; the paper's
printed k_i(θ) = 2β_i m_i is wrong, docs/paper-notes.md):

    P_k = P_{k+1} + h (W(t_{k+1}) − P_{k+1}²/ω)
    p_k = p_{k+1} + h (w(t_{k+1}) − P_{k+1} p_{k+1}/ω)
    r_k = r_{k+1} + h (c(t_{k+1}) − |p_{k+1}|²/ω)

which is paper eqs 28–31 in stacked form (s_ii = P_ii, s_ij = 2P_ij, k_i = 2p_i) with
eq 32's difference quotients taken explicitly, every block updated from the same time
level. The control on step k is the continuous law at t_k, U_k = −(P_k X_k + p_k)/ω,
so K_k = P_k/ω, k_k = p_k/ω. This is first order in h; its V(t0, X0) is not the cost
the closed loop incurs.

Escape: the explicit step is meaningful only while I + (h/ω)P_{k+1} ≻ 0 — the same
leading terms as the exact method's stage matrix G_k ≈ ωh(I + hP_{k+1}/ω); past that
the iteration diverges, and the scenario is reported ill-posed at t_{k+1}.
"""

from __future__ import annotations

import numpy as np

from team_control.errors import IllPosedError
from team_control.numerics.lq.backward import backward_steps, Progress, terminal_value
from team_control.numerics.lq.gains import TeamGains
from team_control.numerics.lq.moments import TubePoints
from team_control.numerics.lq.problem import TeamLQ
from team_control.numerics.lq.sampled import diagonal_blocks


def running_weights(lq: TeamLQ, points: TubePoints,
                    j: int) -> tuple[np.ndarray, np.ndarray, float]:
    """
    W(t_j), w(t_j), c(t_j) of the stacked running cost at sample ``j``.

    Parameters
    ----------
    lq : TeamLQ
        The team problem (β (m,), Λ (m, m), γ (m,), c_w).
    points : TubePoints
        The tube terms at the grid times (:func:`~team_control.numerics.lq.moments.tube_points`).
    j : int
        The index of the time t_j in ``points.t``.

    Returns
    -------
    W : ndarray, shape (mn, mn)
        diag(β) ⊗ Q⁻¹(t_j) − Λ ⊗ I_n.
    w : ndarray, shape (mn,)
        −γ ⊗ Q⁻¹(t_j) q(t_j).
    c : float
        c_w · q(t_j)ᵀQ⁻¹(t_j) q(t_j).

    """
    size = lq.m * lq.n
    W = np.zeros((size, size))
    diagonal_blocks(W, lq.m, lq.n)[...] = lq.beta[:, None, None] * points.Qinv[j]
    W -= np.kron(lq.coupling, np.eye(lq.n))
    w = -np.kron(lq.pull, points.Qinv_q[j])
    return W, w, lq.constant_weight * float(points.qQq[j])


def solve_euler(lq: TeamLQ, points: TubePoints, progress: Progress | None = None) -> TeamGains:
    """
    Gains of the paper's explicit Euler on the grid ``points.t`` (see the module docstring).

    Parameters
    ----------
    lq : TeamLQ
        The team problem (m members in n dimensions).
    points : TubePoints
        The tube terms at the grid times ``points.t`` (steps + 1,) [plan time].
    progress : callable, optional
        ``progress(done, total)`` called as the backward recursion advances.

    Returns
    -------
    TeamGains
        K (steps, mn, mn), k (steps, mn) with K_k = P_k/ω, k_k = p_k/ω, and P0 (mn, mn),
        p0 (mn,), r0 of V(t0, X) [plan units]; ``method`` is ``euler``.

    Raises
    ------
    IllPosedError
        I + (h/ω)P_{k+1} is not positive definite (the explicit step diverges, at t_{k+1}),
        or the solution at t0 is not finite.

    """
    t = points.t
    steps = len(t) - 1
    size = lq.m * lq.n
    omega = lq.omega
    K = np.empty((steps, size, size))
    kvec = np.empty((steps, size))
    P, p, r = terminal_value(lq)
    for step in backward_steps(steps, progress):
        h = float(t[step + 1] - t[step])
        try:
            np.linalg.cholesky(np.eye(size) + (h / omega) * P)
        except np.linalg.LinAlgError:
            raise IllPosedError(t[step + 1],
                                detail=f'explicit Euler step unstable at step {step}') from None
        W, w, c = running_weights(lq, points, step + 1)
        P, p, r = (P + h * (W - P @ P / omega), p + h * (w - P @ p / omega),
                   r + h * (c - float(p @ p) / omega))
        P = 0.5 * (P + P.T)
        K[step] = P / omega
        kvec[step] = p / omega
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(p))):
        raise IllPosedError(t[0], detail='non-finite Euler solution')
    return TeamGains(t=np.asarray(t, dtype=float), m=lq.m, n=lq.n, K=K, k=kvec, P0=P, p0=p,
                     r0=r, method='euler')
