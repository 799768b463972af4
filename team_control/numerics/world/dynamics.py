"""
Linear member dynamics x_i' = A x_i + B u_i + w0(t), exactly over held controls (paper Case 3).

Every member has the same n × n A and B and feels the same known drift w0(t) (the
``dynamics`` block; Case 1's mean wind). With u held on a step that starts at t_k,

    x(t_k + s) = φ(s) x_k + Γ(s) u_k + δ_k(s),
    φ(s) = e^{As},   Γ(s) = γ(s) B,   γ(s) = ∫_0^s e^{Aσ} dσ,
    δ_k(s) = ∫_0^s e^{A(s − σ)} w0(t_k + σ) dσ,

(docs/math.md §6). The matrix functions come from one block exponential (Van Loan 1978):
for M = [[A, I, 0], [0, 0, I], [0, 0, 0]] (3n × 3n) the top block row of e^{Ms} is
[φ(s), γ(s), γ₂(s)] with γ₂(s) = ∫_0^s e^{A(s − σ)} σ dσ, which is what a drift linear in
σ needs: on a piece where w0(t_k + σ) = a + c σ, δ(s) = γ(s) a + γ₂(s) c. w0 is piecewise
linear between its knots, so δ is exact piece by piece (:meth:`LinearModel.drift`).

The stacked team X' = (I_m ⊗ A) X + (I_m ⊗ B) U + 1_m ⊗ w0 has the block step map
Φ = I_m ⊗ φ(h), Γ̄ = I_m ⊗ Γ(h), d_k = 1_m ⊗ δ_k(h): one n × n exponential per step
length serves every member.

The cohesion term of the cost needs C(h) = ∫_0^h E(s)ᵀE(s) ds with E(s) = [φ(s), Γ(s)]
(the drift cancels in x_i − x_j). With 𝒜 = [[A, B], [0, 0]] (e^{𝒜s} = [[φ, Γ], [0, I]])
and D = diag(I_n, 0), Van Loan's exponential of [[−𝒜ᵀ, D], [0, 𝒜]] h = [[·, F₁₂], [0, F₂₂]]
gives C(h) = F₂₂ᵀ F₁₂ (:meth:`LinearModel.coupling_gram`).
"""

from __future__ import annotations

import numpy as np

from team_control.scenario import Dynamics

TAYLOR_TERMS = 24
"""Terms of the Taylor series of φ, γ, γ₂ where ‖A‖₁ s ≤ 1: 1/24! ≈ 1.6e-24."""


def is_trivial(dynamics: Dynamics | None) -> bool:
    """
    Return True when the members are x_i' = u_i (no block, or A = 0, B = I, w0 = 0).

    Parameters
    ----------
    dynamics : Dynamics or None
        The scenario's ``dynamics`` block, None when it has none.

    Returns
    -------
    bool
        True for no block or a trivial one (``dynamics.trivial``).

    """
    return dynamics is None or dynamics.trivial


def flows(A: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return φ(s) = e^{As}, γ(s) = ∫_0^s e^{Aσ}dσ, γ₂(s) = ∫_0^s e^{A(s−σ)}σ dσ, each (S, n, n).

    The top block row of e^{Ms} for the 3n × 3n block matrix M of the module docstring.
    Where ‖A‖₁ s ≤ 1 (every quadrature node of a step, in practice) its Taylor series
    φ = Σ A^j s^j/j!, γ = Σ A^j s^{j+1}/(j+1)!, γ₂ = Σ A^j s^{j+2}/(j+2)! is summed to
    :data:`TAYLOR_TERMS` terms (truncation below 1e-20 relative, far under rounding);
    elsewhere scipy's expm of M s (batched).

    Parameters
    ----------
    A : numpy.ndarray
        The member drift matrix, shape (n, n) [1 / plan time].
    s : array_like
        Durations, a scalar or shape (S,) [plan time].

    Returns
    -------
    phi : numpy.ndarray
        φ(s) = e^{As}, shape (S, n, n), dimensionless.
    gam : numpy.ndarray
        γ(s), shape (S, n, n) [plan time].
    gam2 : numpy.ndarray
        γ₂(s), shape (S, n, n) [plan time²].

    """
    n = A.shape[0]
    s = np.atleast_1d(np.asarray(s, dtype=float))
    phi = np.empty((len(s), n, n))
    gam = np.empty((len(s), n, n))
    gam2 = np.empty((len(s), n, n))
    norm = float(np.abs(A).sum(axis=0).max()) if A.size else 0.0
    small = np.abs(s) * norm <= 1.0
    if np.any(small):
        powers = np.empty((TAYLOR_TERMS, n, n))
        powers[0] = np.eye(n)
        for power in range(1, TAYLOR_TERMS):
            powers[power] = powers[power - 1] @ A
        order = np.arange(TAYLOR_TERMS + 2)
        # s^j / j! for j = 0 … TAYLOR_TERMS + 1, built by products (no overflow, no pow)
        ratio = s[small, None] / np.maximum(order, 1)[None, :]
        ratio[:, 0] = 1.0
        coef = np.cumprod(ratio, axis=1)
        phi[small] = np.einsum('pj,jab->pab', coef[:, :TAYLOR_TERMS], powers)
        gam[small] = np.einsum('pj,jab->pab', coef[:, 1:TAYLOR_TERMS + 1], powers)
        gam2[small] = np.einsum('pj,jab->pab', coef[:, 2:TAYLOR_TERMS + 2], powers)
    if not np.all(small):
        from scipy.linalg import expm   # here: importing this module stays scipy-free

        M = np.zeros((3 * n, 3 * n))
        M[:n, :n] = A
        M[:n, n:2 * n] = np.eye(n)
        M[n:2 * n, 2 * n:] = np.eye(n)
        E = expm(s[~small, None, None] * M[None])
        phi[~small], gam[~small], gam2[~small] = (E[:, :n, :n], E[:, :n, n:2 * n],
                                                  E[:, :n, 2 * n:])
    return phi, gam, gam2


def van_loan_gram(F: np.ndarray, D: np.ndarray, h: np.ndarray) -> np.ndarray:
    """
    Return ∫_0^h e^{Fᵀs} D e^{Fs} ds for each h (Van Loan 1978, Theorem 1): shape (H, k, k).

    expm([[−Fᵀ, D], [0, F]] h) = [[·, F₁₂], [0, F₂₂]] with F₂₂ = e^{Fh}, and the integral
    is F₂₂ᵀ F₁₂ (symmetrised: D is symmetric).

    Parameters
    ----------
    F : numpy.ndarray
        The system matrix, shape (k, k) [1 / plan time].
    D : numpy.ndarray
        The symmetric weight, shape (k, k).
    h : array_like
        The upper limits, a scalar or shape (H,) [plan time].

    Returns
    -------
    numpy.ndarray
        The symmetric Gram integrals, one per h, shape (H, k, k).

    """
    from scipy.linalg import expm

    k = F.shape[0]
    h = np.atleast_1d(np.asarray(h, dtype=float))
    C = np.zeros((2 * k, 2 * k))
    C[:k, :k] = -F.T
    C[:k, k:] = D
    C[k:, k:] = F
    E = expm(h[:, None, None] * C[None])
    gram = np.swapaxes(E[:, k:, k:], 1, 2) @ E[:, :k, k:]
    out: np.ndarray = 0.5 * (gram + np.swapaxes(gram, 1, 2))
    return out


class LinearModel:
    """
    One member's exact flow under held controls and the known drift (module docstring).

    Flows are cached per step length (a flight has one or two distinct lengths).
    """

    def __init__(self, dynamics: Dynamics) -> None:
        """Take A, B and the knots of w0 from the scenario's ``dynamics`` block."""
        self.A = np.asarray(dynamics.A, dtype=float)
        self.B = np.asarray(dynamics.B, dtype=float)
        self.n = self.A.shape[0]
        self.knots = np.asarray(dynamics.w0_times, dtype=float)
        self.values = np.asarray(dynamics.w0_values, dtype=float)
        gaps = np.diff(self.knots)
        self.slopes = (np.diff(self.values, axis=0) / gaps[:, None] if len(gaps)
                       else np.zeros((0, self.n)))
        self._flow: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._gram: dict[float, np.ndarray] = {}
        self.constant_drift = len(self.knots) == 1 or not np.any(self.slopes)

    # ------------------------------------------------------------------ pieces of w0

    def w0(self, t: np.ndarray | float) -> np.ndarray:
        """Return w0 at plan times ``t`` (T,): (T, n)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([np.interp(t, self.knots, c) for c in self.values.T], axis=-1)

    def slope(self, t: np.ndarray | float) -> np.ndarray:
        """Return dw0/dt on the piece that starts at or before each t (0 outside the knots)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        j = np.searchsorted(self.knots, t, side='right') - 1
        inside = (j >= 0) & (j < len(self.knots) - 1)
        out = np.zeros((len(t), self.n))
        out[inside] = self.slopes[j[inside]]
        return out

    def breakpoints(self) -> np.ndarray:
        """Return the times where w0 is not smooth (its knots; none for a constant drift)."""
        return self.knots if len(self.knots) > 1 else np.empty(0)

    # ------------------------------------------------------------------ flows

    def flow(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (φ(h), γ(h), γ₂(h)) of :func:`flows` for one step length (cached)."""
        key = float(h)
        got = self._flow.get(key)
        if got is None:
            phi, gam, gam2 = flows(self.A, np.array([key]))
            got = (phi[0], gam[0], gam2[0])
            if len(self._flow) > 4096:
                self._flow.clear()
            self._flow[key] = got
        return got

    def step_map(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Return (φ(h), Γ(h) = γ(h) B): x_{k+1} = φ x_k + Γ u_k + δ_k(h)."""
        phi, gam, _ = self.flow(h)
        return phi, gam @ self.B

    def drift(self, a: float, b: float) -> np.ndarray:
        """
        Return ∫_a^b e^{A(b−τ)} w0(τ) dτ (n,), exactly: piece by piece between w0's knots.

        On a piece [c, e] with w0(c + σ) = w0(c) + σ ẇ0, D ← φ(e−c) D + γ(e−c) w0(c)
        + γ₂(e−c) ẇ0.
        """
        inner = self.knots[(self.knots > a) & (self.knots < b)]
        cuts = np.concatenate([[a], inner, [b]])
        D = np.zeros(self.n)
        for c, e in zip(cuts[:-1], cuts[1:]):
            phi, gam, gam2 = self.flow(float(e - c))
            D = phi @ D + gam @ self.w0(c)[0] + gam2 @ self.slope(c)[0]
        return D

    def drifts(self, grid: np.ndarray) -> np.ndarray:
        """Return δ_k(h_k) for every step of ``grid``: (steps, n)."""
        grid = np.asarray(grid, dtype=float)
        h = np.diff(grid)
        if len(self.breakpoints()) == 0:
            _, gam, _ = flows(self.A, h)
            out: np.ndarray = np.einsum('kab,b->ka', gam, self.values[0])
            return out
        return np.array([self.drift(float(a), float(b)) for a, b in zip(grid[:-1], grid[1:])])

    def step_maps(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return φ(h_k) and Γ(h_k) for every step length: (steps, n, n) each (batched)."""
        phi, gam, _ = flows(self.A, np.asarray(h, dtype=float))
        return phi, gam @ self.B

    def node_path(self, grid: np.ndarray, t: np.ndarray,
                  step: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return φ(s), Γ(s), δ_k(s) at points t = t_k + s inside steps ``step`` of ``grid``.

        Shapes (P, n, n), (P, n, n), (P, n). A point after a knot of w0 inside its step
        starts from that knot: δ = φ(t − τ) δ_k(τ − t_k) + γ(t − τ) w0(τ) + γ₂(t − τ) ẇ0, with
        δ_k(τ − t_k) from :meth:`drift`. The points must not straddle a knot and the
        step (quadrature splits there: pass :meth:`breakpoints`).
        """
        grid = np.asarray(grid, dtype=float)
        t = np.asarray(t, dtype=float)
        start = grid[step]
        s = t - start
        j = np.searchsorted(self.knots, t, side='right') - 1
        knot = self.knots[np.maximum(j, 0)]
        inner = (j >= 0) & (knot > start) & (len(self.knots) > 1)
        base = np.where(inner, knot, start)
        delta_t = t - base
        count = len(t)
        phi, gam, gam2 = flows(self.A, np.concatenate([s, delta_t[inner]]))
        phi_s, gam_s = phi[:count], gam[:count]
        phi_d, gam_d, gam2_d = phi[:count].copy(), gam[:count].copy(), gam2[:count].copy()
        phi_d[inner], gam_d[inner], gam2_d[inner] = (phi[count:], gam[count:], gam2[count:])
        D = np.zeros((count, self.n))
        if np.any(inner):
            cache: dict[tuple[int, int], np.ndarray] = {}
            for p in np.flatnonzero(inner):
                key = (int(step[p]), int(j[p]))
                if key not in cache:
                    cache[key] = self.drift(float(start[p]), float(knot[p]))
                D[p] = cache[key]
        delta = (np.einsum('pab,pb->pa', phi_d, D) + np.einsum('pab,pb->pa', gam_d, self.w0(base))
                 + np.einsum('pab,pb->pa', gam2_d, self.slope(base)))
        return phi_s, gam_s @ self.B, delta

    def coupling_gram(self, h: np.ndarray) -> np.ndarray:
        """
        Return C(h) = ∫_0^h [φ(s), Γ(s)]ᵀ[φ(s), Γ(s)] ds for each h: (H, 2n, 2n) (Van Loan).

        With A = 0, B = I this is [[h I, h²/2 I], [h²/2 I, h³/3 I]].
        """
        n = self.n
        F = np.zeros((2 * n, 2 * n))
        F[:n, :n] = self.A
        F[:n, n:] = self.B
        D = np.zeros((2 * n, 2 * n))
        D[:n, :n] = np.eye(n)
        h = np.atleast_1d(np.asarray(h, dtype=float))
        unique, index = np.unique(h, return_inverse=True)
        grams = van_loan_gram(F, D, unique)
        out: np.ndarray = grams[index]
        return out
