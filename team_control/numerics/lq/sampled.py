"""
Exact sampled-data LQ: the optimum over controls held constant on each step.

With X_{k+1} = X_k + h U_k and U_k constant on [t_k, t_k + h], the stage cost
∫ ω|U|² + XᵀWX + 2wᵀX + c over the step is, exactly (docs/math.md §3, "Sampled-data";
Van Loan 1978, Levis–Schlueter–Athans 1971),

    [X; U]ᵀ [[W0, W1], [W1, ωhI + W2]] [X; U] + 2 [w0; w1]ᵀ[X; U] + c0,
    Wj = ∫ s^j W(t_k + s) ds,  wj = ∫ s^j w(t_k + s) ds,  c0 = ∫ c ds.

With V_{k+1}(X) = XᵀΦX + 2φᵀX + ρ the dynamic-programming step is

    G   = ωhI + W2 + h²Φ           (must be ≻ 0, else the cost is unbounded below)
    S   = W1 + hΦ                  (symmetric)
    K_k = G⁻¹S,   k_k = G⁻¹(w1 + hφ),   U_k = −(K_k X_k + k_k),
    P_k = W0 + Φ − S G⁻¹ S,
    p_k = w0 + φ − K_kᵀ(w1 + hφ),
    r_k = c0 + ρ − (w1 + hφ)ᵀ k_k,

from P_N = I, p_N = −M̄, r_N = |M̄|². The closed loop's cost equals
V_0(X_0) = X_0ᵀP_0X_0 + 2p_0ᵀX_0 + r_0 exactly, and K_k → P(t_k)/ω, k_k → p(t_k)/ω
as h → 0 with an O(h²) gap in the optimal cost.

Implementation: G = LLᵀ (Cholesky), L⁻¹ explicitly (G is well conditioned:
G ≈ ωh(I + hΦ/ω)); Yᵀ = S L⁻ᵀ, P_k = W0 + Φ − YᵀY (a symmetric rank update),
K_kᵀ = Yᵀ L⁻¹ written in place into the gain array; k_k by two triangular solves
with L (OpenBLAS's trsv is never threaded: k_k does not depend on the number of BLAS
threads, where its threaded trmv with L⁻¹ summed in another order on two threads from
N = 6 on; trsv is also the faster: bench/README.md, "One BLAS thread for the Cholesky").
All work buffers are allocated
once; the Cholesky factorisation runs on one BLAS thread (faster at these sizes,
:mod:`team_control.numerics.core.blas_threads`); the structured parts of W (block
diagonal β_i Q⁻¹ moments and Λ ⊗ I) are added without forming W.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas, lapack

from team_control.errors import IllPosedError
from team_control.numerics.core.blas_threads import SingleThreaded
from team_control.numerics.lq.backward import backward_steps, Progress, terminal_value
from team_control.numerics.lq.gains import TeamGains
from team_control.numerics.lq.moments import DynamicMoments, TubeMoments
from team_control.numerics.lq.problem import TeamLQ


def diagonal_blocks(a: np.ndarray, m: int, n: int) -> np.ndarray:
    """
    Return a writeable (m, n, n) view of the m diagonal n × n blocks of an mn × mn matrix.

    Block i starts at element (i n, i n), so it is i n (s0 + s1) bytes in for strides
    (s0, s1): one strided view, whatever the memory order of ``a``.

    Parameters
    ----------
    a : ndarray, shape (mn, mn)
        Any memory order; the view writes through to it.
    m : int
        Number of blocks.
    n : int
        Block size.

    Returns
    -------
    ndarray, shape (m, n, n)
        The view; element [i, a, b] is a[i n + a, i n + b].

    """
    s0, s1 = a.strides
    return np.lib.stride_tricks.as_strided(a, shape=(m, n, n), strides=(n * (s0 + s1), s0, s1))


class LowerToUpper:
    """
    Copies the lower triangle of a square F-ordered matrix onto its upper triangle.

    Off-diagonal blocks are copied as transposed slices; the small triangles inside the
    diagonal blocks through precomputed flat indices (no per-call index building).
    """

    def __init__(self, size: int, block: int = 64) -> None:
        self.size = size
        self.edges = list(range(0, size, block)) + [size]
        src, dst = [], []
        for j0, j1 in zip(self.edges[:-1], self.edges[1:]):
            r, c = np.triu_indices(j1 - j0, 1)
            dst.append(np.ravel_multi_index((r + j0, c + j0), (size, size), order='F'))
            src.append(np.ravel_multi_index((c + j0, r + j0), (size, size), order='F'))
        self.src = np.concatenate(src)
        self.dst = np.concatenate(dst)

    def __call__(self, a: np.ndarray) -> None:
        """Make ``a`` (size × size, Fortran order) symmetric from its lower triangle."""
        for j0, j1 in zip(self.edges[:-1], self.edges[1:]):
            a[j0:j1, j1:] = a[j1:, j0:j1].T
        flat = a.reshape(-1, order='F')
        flat[self.dst] = flat[self.src]


class _CouplingTerms:
    """The Λ ⊗ I_n parts of ∫ s^j W ds for a step length h (cached per h)."""

    def __init__(self, lq: TeamLQ) -> None:
        self.omega = lq.omega
        self.coupling = np.asfortranarray(np.kron(lq.coupling, np.eye(lq.n)))
        self.h: float | None = None

    def update(self, h: float) -> None:
        if h == self.h:
            return
        self.h = h
        size = self.coupling.shape[0]
        self.c0 = np.asfortranarray(-h * self.coupling)
        self.c1 = np.asfortranarray(-(h ** 2 / 2.0) * self.coupling)
        self.cg = np.asfortranarray(self.omega * h * np.eye(size) - (h ** 3 / 3.0) * self.coupling)


def _gains(t: np.ndarray, m: int, n: int, K: np.ndarray, k: np.ndarray, P0: np.ndarray,
           p0: np.ndarray, r0: float) -> TeamGains:
    """Return the recursion's gains and V_0, or raise IllPosedError if V_0 is not finite."""
    if not (np.all(np.isfinite(P0)) and np.all(np.isfinite(p0))):
        raise IllPosedError(t[0], detail='non-finite value function')
    return TeamGains(t=np.asarray(t, dtype=float), m=m, n=n, K=K, k=k,
                     P0=np.ascontiguousarray(P0), p0=p0, r0=r0, method='exact')


def solve_sampled(lq: TeamLQ, moments: TubeMoments, t: np.ndarray,
                  progress: Progress | None = None) -> TeamGains:
    """
    Gains of the exact sampled-data optimum on the grid ``t`` (see the module docstring).

    Backward from P_N = I, p_N = −M̄, r_N = |M̄|²: on each step G = ωhI + W2 + h²Φ,
    S = W1 + hΦ, K_k = G⁻¹S, k_k = G⁻¹(w1 + hφ), P_k = W0 + Φ − S G⁻¹ S.

    Parameters
    ----------
    lq : TeamLQ
        The stacked LQ of the team: W(t), w(t), c(t) (docs/interface.md §1).
    moments : TubeMoments
        The stage moments of the tube terms on each step of ``t``
        (:func:`~team_control.numerics.lq.moments.tube_moments`).
    t : ndarray, shape (steps + 1,)
        The control grid [plan time].
    progress : callable, optional
        ``progress(done, total)`` as the recursion advances.

    Returns
    -------
    TeamGains
        K (steps, mn, mn), k (steps, mn), and V(t0, X) = XᵀP0 X + 2 p0ᵀX + r0.

    Raises
    ------
    IllPosedError
        With the escape time t_k when the stage matrix G_k is not positive definite (a
        conjugate point: the cost is unbounded below).

    """
    m, n = lq.m, lq.n
    size = m * n
    steps = len(t) - 1
    beta = lq.beta[:, None, None]
    pull = lq.pull[:, None]
    coupling = _CouplingTerms(lq)

    K = np.empty((steps, size, size))
    kvec = np.empty((steps, size))
    Phi, phi, rho = terminal_value(lq)
    Phi = np.asfortranarray(Phi)
    G = np.empty((size, size), order='F')
    Pk = np.empty((size, size), order='F')
    symmetrize = LowerToUpper(size)
    single_threaded = SingleThreaded()

    for step in backward_steps(steps, progress):
        h = float(moments.h[step])
        coupling.update(h)
        Qinv = moments.Qinv[step]
        np.multiply(Phi, h * h, out=G)
        G += coupling.cg
        diagonal_blocks(G, m, n)[...] += beta * Qinv[2]
        B = K[step].T  # F-ordered view: holds S, then Yᵀ, then K_kᵀ
        np.multiply(Phi, h, out=B)
        B += coupling.c1
        diagonal_blocks(B, m, n)[...] += beta * Qinv[1]
        np.add(Phi, coupling.c0, out=Pk)
        diagonal_blocks(Pk, m, n)[...] += beta * Qinv[0]

        with single_threaded:       # dpotrf at this size is faster on one thread
            chol, info = lapack.dpotrf(G, lower=1, overwrite_a=1, clean=0)
        if info != 0:
            raise IllPosedError(t[step],
                                detail=f'stage matrix G_k not positive definite at step {step}')
        # k_k = G_k⁻¹ q_u with the factor, before dtrtri overwrites it (module docstring)
        w0 = -(pull * moments.Qinv_q[step, 0]).ravel()
        qu = -(pull * moments.Qinv_q[step, 1]).ravel() + h * phi
        y = blas.dtrsv(chol, qu, lower=1)
        kvec[step] = blas.dtrsv(chol, y, lower=1, trans=1)
        Linv, info = lapack.dtrtri(chol, lower=1, overwrite_c=1)
        if info != 0:
            raise IllPosedError(t[step], detail=f'stage matrix G_k singular at step {step}')
        blas.dtrmm(1.0, Linv, B, side=1, lower=1, trans_a=1, overwrite_b=1)
        blas.dsyrk(-1.0, B, beta=1.0, c=Pk, trans=0, lower=1, overwrite_c=1)
        blas.dtrmm(1.0, Linv, B, side=1, lower=1, trans_a=0, overwrite_b=1)

        rho = lq.constant_weight * float(moments.qQq[step]) + rho - float(qu @ kvec[step])
        phi = w0 + phi - blas.dgemv(1.0, B, qu)

        symmetrize(Pk)
        Phi, Pk = Pk, Phi

    return _gains(t, m, n, K, kvec, Phi, phi, rho)


def solve_sampled_dynamics(lq: TeamLQ, moments: DynamicMoments, t: np.ndarray,
                           progress: Progress | None = None) -> TeamGains:
    """
    Gains of the exact sampled-data optimum for members x' = A x + B u + w0 (docs/math.md §6).

    Step map X_{k+1} = F X_k + G U_k + d_k (F = I_m ⊗ φ, G = I_m ⊗ Γ, d_k = 1_m ⊗ δ_k) and the
    stage cost [X; U]ᵀ[[Sxx, Sxu], [Sxuᵀ, Suu]][X; U] + 2 wxᵀX + 2 wuᵀU + c0 from the
    moments (member i's blocks β_i ∫E_zᵀQ⁻¹E_z, its linear terms β_i ∫E_zᵀQ⁻¹δ − γ_i ∫E_zᵀQ⁻¹q,
    minus Λ ⊗ ∫E_zᵀE_z for the cohesion; the drift cancels in Λ ⊗ I since Λ1 = 0 for the
    team's Laplacian). With V_{k+1}(X) = XᵀΠX + 2πᵀX + ρ:

        H   = Suu + GᵀΠG                 (must be ≻ 0, else the cost is unbounded below)
        S   = Sxuᵀ + GᵀΠF,   e = Πd + π,   g = wu + Gᵀe
        K_k = H⁻¹S,   k_k = H⁻¹g,   U_k = −(K_k X_k + k_k),
        P_k = Sxx + FᵀΠF − SᵀK_k,
        p_k = wx + Fᵀe − K_kᵀg,
        r_k = c0 + dᵀΠd + 2πᵀd + ρ − gᵀk_k,

    from P_N = I, p_N = −M̄, r_N = |M̄|². With A = 0, B = I, w0 = 0 this is
    :func:`solve_sampled` (which the planner keeps for that case).

    Parameters
    ----------
    lq : TeamLQ
        The team problem (m members in n dimensions).
    moments : DynamicMoments
        The step weights on the grid (:func:`~team_control.numerics.lq.moments.dynamic_moments`).
    t : ndarray, shape (steps + 1,)
        The control grid [plan time].
    progress : callable, optional
        ``progress(done, total)`` called as the backward recursion advances.

    Returns
    -------
    TeamGains
        K (steps, mn, mn), k (steps, mn) and P0 (mn, mn), p0 (mn,), r0 of V(t0, X) [plan
        units]; ``method`` is ``exact``.

    Raises
    ------
    IllPosedError
        H_k is not positive definite at some step (the cost is unbounded below, at t_k), or
        the value function at t0 is not finite.

    """
    m, n = lq.m, lq.n
    size = m * n
    steps = len(t) - 1
    X, U, D, Qc = slice(0, n), slice(n, 2 * n), 2 * n, 2 * n + 1
    beta = lq.beta[:, None, None]
    pull = lq.pull[:, None]
    coupling = np.asarray(lq.coupling, dtype=float)
    eye = np.eye(m)
    K = np.empty((steps, size, size))
    kvec = np.empty((steps, size))
    Pi, pi, rho = terminal_value(lq)
    for step in backward_steps(steps, progress):
        h = float(moments.h[step])
        gram = moments.gram[step]
        C = moments.coupling[step]
        F = np.kron(eye, moments.phi[step])
        G = np.kron(eye, moments.gamma[step])
        d = np.tile(moments.drift[step], m)

        Sxx = -np.kron(coupling, C[X, X])
        Sxu = -np.kron(coupling, C[X, U])
        Suu = lq.omega * h * np.eye(size) - np.kron(coupling, C[U, U])
        diagonal_blocks(Sxx, m, n)[...] += beta * gram[X, X]
        diagonal_blocks(Sxu, m, n)[...] += beta * gram[X, U]
        diagonal_blocks(Suu, m, n)[...] += beta * gram[U, U]
        wx = (beta[:, :, 0] * gram[X, D] - pull * gram[X, Qc]).ravel()
        wu = (beta[:, :, 0] * gram[U, D] - pull * gram[U, Qc]).ravel()
        c0 = (float(lq.beta.sum()) * gram[D, D] - 2.0 * float(lq.pull.sum()) * gram[D, Qc]
              + lq.constant_weight * gram[Qc, Qc])

        PiF = Pi @ F
        PiG = Pi @ G
        H = Suu + G.T @ PiG
        S = Sxu.T + G.T @ PiF
        e = Pi @ d + pi
        g = wu + G.T @ e
        with SingleThreaded():
            chol, info = lapack.dpotrf(0.5 * (H + H.T), lower=1, clean=1)
        if info != 0:
            raise IllPosedError(t[step],
                                detail=f'stage matrix H_k not positive definite at step {step}')
        Kk = lapack.dpotrs(chol, S, lower=1)[0]
        kk = lapack.dpotrs(chol, g, lower=1)[0]
        K[step] = Kk
        kvec[step] = kk
        P_next = Sxx + F.T @ PiF - S.T @ Kk
        rho = float(c0 + d @ (Pi @ d) + 2.0 * pi @ d + rho - g @ kk)
        pi = wx + F.T @ e - Kk.T @ g
        Pi = 0.5 * (P_next + P_next.T)

    return _gains(t, m, n, K, kvec, Pi, pi, rho)
