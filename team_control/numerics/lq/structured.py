"""
Structured exact planner paths: per-axis, modal, both, and uniform κ (docs/paper-notes.md §11).

The exact sampled-data recursion (:mod:`team_control.numerics.lq.sampled`) of the team LQ
(paper eqs 17–18, docs/interface.md §1) is invariant under an orthogonal change of the
stacked coordinates X ↦ T X: with T W Tᵀ block diagonal (and P(θ) = I, which every
orthogonal T keeps) every P_k, K_k stays block diagonal, so the recursion splits into
independent recursions on the blocks, with no approximation. Two such T exist here.

Fixed principal axes (path ``per_axis``). If Q(t) = R diag(a_l(t)) Rᵀ with R constant,
every moment ∫ s^j Q⁻¹ ds = R diag(∫ s^j / a_l ds) Rᵀ, and in the rotated frame
x̃_i = Rᵀ x_i (T = I_m ⊗ Rᵀ)

    T W Tᵀ = Σ_l (diag(β) / a_l(t) − L_κ) ⊗ e_l e_lᵀ,

so the team problem is n independent m-dimensional problems, one per axis l, each
solved by :func:`~team_control.numerics.lq.sampled.solve_sampled` (n = 1): n³/n = n² times
fewer flops and n times less gain storage than the dense (mn)² per step.

Equal β (path ``modal``). With β_i = β and L_κ = U Λ Uᵀ (T = Uᵀ ⊗ I_n)

    T W Tᵀ = blockdiag_j (β Q⁻¹(t) − λ_j I_n),   T w = (Uᵀ1) ⊗ (−β Q⁻¹ q),
    T p(θ) = −Uᵀ M̄,

m independent n × n problems, one per Laplacian mode (docs/math.md §4, "Structure"): only
the λ = 0 modes (Uᵀ1 ≠ 0) see the tube centre, the targets enter every mode. Both
together (``per_axis_modal``, T = Uᵀ ⊗ Rᵀ): m·n scalar problems.

Uniform κ (path ``uniform``): κ_ij = κ for all i ≠ j. Then L_κ = κ(m I − 11ᵀ) and the
modes are known in closed form: the mean (u_0 = 1/√m, λ = 0) and any basis of the
deviations x_i − x̄ (λ = κ m, with multiplicity m − 1). All deviation modes share one
n × n Riccati block; their affine terms are linear in the target deviations
d_i = m_i − m̄ (the deviation modes see no w), so one n × n "matrix-valued affine term"
F_k with φ_i = F_k d_i carries them all: the plan is O(N n³) work and O(N n² + m n)
storage, and member i's command needs only x_i and the team mean x̄:

    u_i = −(K⁰_k x̄ + k⁰_k / √m) − (Kᵈ_k (x_i − x̄) + Eᵈ_k d_i).

The block recursion (:func:`solve_blocks`) is the exact step of sampled.py on a stack
of B blocks of size d, with the stage weights of block b

    W_b(t) = α_b A_{g(b)}(t) − λ_b I_d,   w_b(t) = −γ_b a_{g(b)}(t),

A_g the (rotated) Q⁻¹ or one of its axis entries and a_g the matching part of Q⁻¹q,
whose moments ∫ s^j · ds are exactly those of the dense path (the Λ ⊗ I part has the
moments h^{j+1}/(j+1)).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from team_control.errors import IllPosedError, ScenarioConflict
from team_control.numerics.lq.backward import backward_steps, Progress
from team_control.numerics.lq.gains import Gains, TeamGains
from team_control.numerics.lq.moments import TubeMoments
from team_control.numerics.lq.problem import laplacian, TeamLQ
from team_control.scenario import Scenario, uniform_kappa_value


PATHS = ('auto', 'dense', 'per_axis', 'modal', 'per_axis_modal', 'uniform')
"""Planner paths (``planner_path`` in a scenario; ``auto`` picks the cheapest exact one)."""

AXES_TOLERANCE = 1e-12
"""Largest off-diagonal of the rotated Q⁻¹ moments, relative to their largest entry, for
Q(t) to count as having fixed principal axes (rounding of an exactly fixed frame is ~1e-16)."""


# --------------------------------------------------------------------------- detection

@dataclass(frozen=True)
class Structure:
    """
    The team structure a plan uses and why (what ``plan`` prints).

    ``R`` (n × n, orthonormal columns) is the fixed principal frame of Q(t) when it has
    one (None otherwise), ``axes_residual`` the off-diagonal left by the best frame found.
    """

    path: str
    reason: str
    R: np.ndarray | None
    axes_residual: float
    equal_beta: bool
    uniform_kappa: bool

    def line(self) -> str:
        """One summary line: the path and why."""
        return f'planner path: {self.path} ({self.reason})'


def _offdiag(D: np.ndarray) -> float:
    """Largest |off-diagonal| of a stack of square matrices relative to the largest |entry|."""
    n = D.shape[-1]
    off = D * (1.0 - np.eye(n))
    scale = float(np.abs(D).max())
    return float(np.abs(off).max()) / scale if scale > 0 else 0.0


def principal_axes(moments: TubeMoments) -> tuple[np.ndarray, float]:
    """
    Return (R, residual): a constant frame that diagonalises every Q⁻¹ moment, best effort.

    R = I when the moments are already diagonal to :data:`AXES_TOLERANCE`; otherwise the
    eigenvectors of a random positive combination of the moments (a common eigenbasis,
    if one exists, is generically the only one that diagonalises it). ``residual`` is the
    largest off-diagonal of Rᵀ (∫ s^j Q⁻¹ ds) R relative to the largest entry.

    Parameters
    ----------
    moments : TubeMoments
        The tube moments; Qinv (steps, 3, n, n) is read.

    Returns
    -------
    R : ndarray, shape (n, n)
        Orthonormal columns (the identity when the moments are already diagonal).
    residual : float
        The relative off-diagonal left in that frame (≤ :data:`AXES_TOLERANCE`: fixed axes).

    """
    Qinv = moments.Qinv
    n = Qinv.shape[-1]
    residual = _offdiag(Qinv)
    if residual <= AXES_TOLERANCE:
        return np.eye(n), residual
    weights = np.random.default_rng(12).uniform(0.5, 1.5, size=Qinv.shape[:2])
    C = np.einsum('kj,kjab->ab', weights, Qinv)
    R = np.linalg.eigh(0.5 * (C + C.T))[1]
    return R, _offdiag(np.einsum('al,kjab,bm->kjlm', R, Qinv, R))


def uniform_kappa(kappa: np.ndarray) -> bool:
    """
    Return True when every off-diagonal κ_ij is one and the same number (exactly).

    Parameters
    ----------
    kappa : ndarray, shape (m, m)
        The scenario's κ (zero diagonal).

    Returns
    -------
    bool
        False also for fewer than two members or a non-zero diagonal
        (:func:`~team_control.scenario.uniform_kappa_value`).

    """
    return uniform_kappa_value(kappa) is not None


def detect_structure(scenario: Scenario, moments: TubeMoments | None, method: str,
                     forced: str = 'auto') -> Structure:
    """
    Choose the planner path of ``scenario`` (``forced`` unless ``auto``) and say why.

    ``auto`` takes the cheapest exact path the structure allows: uniform (equal β,
    uniform κ) < per_axis_modal (equal β, fixed axes) < modal (equal β) < per_axis (fixed
    axes) < dense. A forced path the structure does not allow is a ScenarioConflict; the Euler
    method has the dense path only.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario (β, κ, dimension n, m members, ``dynamics``).
    moments : TubeMoments or None
        The tube moments on the grid (exact method); None for the Euler method or with
        dynamics (the dense path only).
    method : str
        ``exact`` or ``euler``.
    forced : str, optional
        One of :data:`PATHS`; ``auto`` chooses.

    Returns
    -------
    Structure
        The path, the reason line, the frame R (n, n) when Q(t) has fixed principal axes
        (else None), the axes residual (NaN when not checked), and the equal-β and
        uniform-κ flags.

    Raises
    ------
    ScenarioConflict
        ``forced`` is a path the structure, the method or the dynamics do not allow.

    """
    betas = scenario.betas
    equal = bool(np.all(betas == betas[0]))
    uniform = equal and uniform_kappa(scenario.kappa)
    dynamics = getattr(scenario, 'dynamics', None)
    if dynamics is not None and not dynamics.trivial:
        # the structured recursions solve x' = u only; Case 3 (A, B, w0) plans dense
        if forced not in ('auto', 'dense'):
            raise ScenarioConflict(f'planner_path: {forced} is not available with dynamics '
                                   '(A ≠ 0, B ≠ I or w0 ≠ 0: only the dense path solves Case 3)')
        return Structure('dense', 'dynamics: A ≠ 0, B ≠ I or w0 ≠ 0 → dense (the structured '
                         "paths solve x' = u only)", None, float('nan'), equal, uniform)
    if method != 'exact' or moments is None:
        if forced not in ('auto', 'dense'):
            raise ScenarioConflict(f'planner_path: {forced} needs method exact (the {method} '
                                   'method has the dense path only)')
        return Structure('dense', f'method {method}: dense only', None, float('nan'),
                         equal, uniform)
    R, residual = principal_axes(moments)
    axes = residual <= AXES_TOLERANCE
    n = scenario.dimension
    m = scenario.m
    beta_text = (f'all β = {betas[0]:g}' if equal else
                 f'β unequal ({betas.min():g} … {betas.max():g})')
    axes_text = (('Q(t) axis-aligned' if np.array_equal(R, np.eye(n)) else
                  'Q(t) has fixed principal axes R') + f' (off-diagonal {residual:.1e})'
                 if axes else f'Q(t) axes rotate (off-diagonal {residual:.1e} in the best '
                 'fixed frame)')
    kappa_text = f'uniform κ = {scenario.kappa[0, 1]:g}' if uniform else 'κ not uniform'
    allowed = {'dense': True, 'per_axis': axes, 'modal': equal,
               'per_axis_modal': axes and equal, 'uniform': uniform}
    if forced == 'auto':
        path = next(p for p in ('uniform', 'per_axis_modal', 'modal', 'per_axis', 'dense')
                    if allowed[p])
        how = 'chosen'
    else:
        if not allowed[forced]:
            raise ScenarioConflict(f'planner_path: {forced} is not exact for this scenario '
                                   f'({beta_text}; {axes_text}; {kappa_text})')
        path, how = forced, 'forced by planner_path'
    sizes = {'dense': f'one problem of size mn = {m * n}',
             'per_axis': f'{n} problems of size m = {m}',
             'modal': f'{m} Laplacian modes of size n = {n}',
             'per_axis_modal': f'{m * n} scalar problems',
             'uniform': f'2 blocks of size n = {n} (mean and deviations, λ = 0 and κm = '
                        f'{m * scenario.kappa[0, 1] if m > 1 else 0.0:g})'}
    reason = f'{how}: {beta_text}; {axes_text}; {kappa_text} → {sizes[path]}'
    return Structure(path, reason, R if axes else None, residual, equal, uniform)


# --------------------------------------------------------------------------- block recursion

@dataclass(frozen=True)
class BlockSolution:
    """Gains K (steps, B, d, d), k (steps, B, d, c); value blocks P0, p0 (B, d, c), r0 (c, c)."""

    K: np.ndarray
    k: np.ndarray
    P0: np.ndarray
    p0: np.ndarray
    r0: np.ndarray


def solve_blocks(omega: float, t: np.ndarray, h: np.ndarray, A: np.ndarray, a: np.ndarray,
                 group: np.ndarray, alpha: np.ndarray, lam: np.ndarray, gamma: np.ndarray,
                 phi_end: np.ndarray, progress: Progress | None = None) -> BlockSolution:
    """
    Run the exact sampled-data recursion of sampled.py on B independent blocks at once.

    ``A`` (steps, 3, G, d, d): ∫ s^j A_g ds; ``a`` (steps, 2, G, d): ∫ s^j a_g ds;
    block b uses group g = ``group[b]``, W_b = α_b A_g − λ_b I, w_b = −γ_b a_g. Its
    terminal value is Φ = I, φ = ``phi_end[b]`` (d, c), ρ = φᵀφ: with c > 1 columns
    (γ_b = 0) φ is a matrix-valued affine term (one column per unit target). Per step:

        G = ωhI + W2 + h²Φ, S = W1 + hΦ, g = w1 + hφ, K = G⁻¹S, k = G⁻¹g,
        Φ ← W0 + Φ − S K,  φ ← w0 + φ − Kᵀg,  ρ ← ρ − gᵀk

    (the constant c(t) of the running cost is the caller's: it only adds to r).
    IllPosedError with t_k when some G_k is not positive definite (conjugate point).

    Parameters
    ----------
    omega : float
        ω, the control weight.
    t : ndarray, shape (steps + 1,)
        The control grid [plan time] (for the time of an escape).
    h : ndarray, shape (steps,)
        The step lengths [plan time].
    A : ndarray, shape (steps, 3, G, d, d)
        ∫ s^j A_g ds, j = 0, 1, 2; G = 1 shares one group among all blocks.
    a : ndarray, shape (steps, 2, G, d)
        ∫ s^j a_g ds, j = 0, 1.
    group : ndarray of int, shape (B,)
        The group g of each block (ignored when G = 1).
    alpha, lam, gamma : ndarray, shape (B,)
        α_b, λ_b, γ_b of the stage weights.
    phi_end : ndarray, shape (B, d, c)
        The terminal affine terms φ_b(θ).
    progress : callable, optional
        ``progress(done, total)`` called as the backward recursion advances.

    Returns
    -------
    BlockSolution
        K (steps, B, d, d), k (steps, B, d, c), P0 (B, d, d), p0 (B, d, c), r0 (c, c)
        summed over the blocks, without the running constant.

    Raises
    ------
    IllPosedError
        Some G_k is not positive definite (at t_k), or the value at t0 is not finite.

    """
    steps = len(h)
    B, d, c = phi_end.shape
    eye = np.eye(d)
    shared = A.shape[2] == 1
    K = np.empty((steps, B, d, d))
    kvec = np.empty((steps, B, d, c))
    Phi = np.broadcast_to(eye, (B, d, d)).copy()
    phi = np.array(phi_end, dtype=float)
    rho = np.einsum('bdi,bdj->ij', phi, phi)
    al = alpha[:, None, None]
    lm = lam[:, None, None] * eye
    gm = gamma[:, None, None]
    for step in backward_steps(steps, progress):
        hk = float(h[step])
        Ak = A[step][:, 0][:, None] if shared else A[step][:, group]
        ak = a[step][:, 0][:, None] if shared else a[step][:, group]
        W0 = al * Ak[0] - hk * lm
        W1 = al * Ak[1] - (hk ** 2 / 2.0) * lm
        G = al * Ak[2] - (hk ** 3 / 3.0) * lm + hk * hk * Phi + (omega * hk) * eye
        S = W1 + hk * Phi
        g = -gm * ak[1][..., None] + hk * phi
        if d == 1:   # scalar blocks (per_axis_modal): G > 0 is Cholesky, the solve a division
            if not np.all(G > 0):
                raise IllPosedError(t[step], detail='stage matrix G_k not positive definite '
                                    f'at step {step}')
            Kk, kk = S / G, g / G
        else:
            try:
                np.linalg.cholesky(G)
            except np.linalg.LinAlgError:
                raise IllPosedError(t[step], detail='stage matrix G_k not positive definite at '
                                    f'step {step}') from None
            sol = np.linalg.solve(G, np.concatenate([S, g], axis=2))
            Kk, kk = sol[..., :d], sol[..., d:]
        K[step] = Kk
        kvec[step] = kk
        rho -= np.einsum('bdi,bdj->ij', g, kk)
        phi = -gm * ak[0][..., None] + phi - np.swapaxes(Kk, 1, 2) @ g
        Phi = W0 + Phi - S @ Kk
        Phi = 0.5 * (Phi + np.swapaxes(Phi, 1, 2))
    if not (np.all(np.isfinite(Phi)) and np.all(np.isfinite(phi))):
        raise IllPosedError(t[0], detail='non-finite value function')
    return BlockSolution(K=K, k=kvec, P0=Phi, p0=phi, r0=rho)


# --------------------------------------------------------------------------- gains

class _Structured:
    """Shared parts of the structured team gains (same interface as :class:`TeamGains`)."""

    t: np.ndarray
    m: int
    n: int
    method: str
    path: str

    if TYPE_CHECKING:   # a field of some subclasses, a property of others: declared only
        @property
        def r0(self) -> float:
            """Return r0 of the value function at t0."""

    @property
    def steps(self) -> int:
        """Return the number of control steps."""
        return len(self.t) - 1

    def rows(self, i: int) -> slice:
        """Rows of member i in the stacked state."""
        return slice(i * self.n, (i + 1) * self.n)

    def linear(self, step: int, X: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Return K_k X for X of shape (m, n, c) (c stacked states), shape (m, n, c)."""
        raise NotImplementedError

    def offset(self, step: int) -> np.ndarray:  # pragma: no cover - abstract
        """Return k_k as an (m, n) array."""
        raise NotImplementedError

    def value_linear(self, X: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Return P0 X for X of shape (m, n, c)."""
        raise NotImplementedError

    def value_offset(self) -> np.ndarray:  # pragma: no cover - abstract
        """Return p0 as an (m, n) array."""
        raise NotImplementedError

    def team_command(self, step: int, X: np.ndarray) -> np.ndarray:
        """Return the team control U_k = −(K_k X + k_k), (mn,), from stacked positions X."""
        Xm = np.reshape(X, (self.m, self.n, 1))
        result: np.ndarray = -(self.linear(step, Xm)[..., 0] + self.offset(step)).ravel()
        return result

    def value(self, X: np.ndarray) -> float:
        """V(t0, X) = XᵀP0X + 2p0ᵀX + r0 for stacked (or (m, n)) positions X."""
        Xm = np.reshape(X, (self.m, self.n))
        PX = self.value_linear(Xm[..., None])[..., 0]
        return float(np.sum(Xm * PX) + 2.0 * np.sum(self.value_offset() * Xm) + self.r0)

    def dense(self) -> TeamGains:
        """
        Materialise the dense gains (steps (mn)² numbers: for inspection and tests only).

        K_k = linear part applied to the identity, k_k = offset; the planner, ``simulate``,
        the plan file and /<member>/gains never call this.
        """
        size = self.m * self.n
        eye = np.eye(size).reshape(self.m, self.n, size)
        K = np.empty((self.steps, size, size))
        kvec = np.empty((self.steps, size))
        for step in range(self.steps):
            K[step] = self.linear(step, eye).reshape(size, size)
            kvec[step] = self.offset(step).ravel()
        P0 = self.value_linear(eye).reshape(size, size)
        return TeamGains(t=self.t, m=self.m, n=self.n, K=K, k=kvec, P0=0.5 * (P0 + P0.T),
                         p0=self.value_offset().ravel(), r0=float(self.r0), method=self.method)

    @cached_property
    def _dense(self) -> TeamGains:
        return self.dense()

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the name of the dense gain array
        """Return the dense gain array, shape (steps, mn, mn), made on first use (small teams)."""
        return self._dense.K

    @property
    def k(self) -> np.ndarray:
        """Return the dense offsets, shape (steps, mn), made on first use."""
        return self._dense.k

    @property
    def P0(self) -> np.ndarray:  # noqa: N802
        """Return the dense value matrix at t0, shape (mn, mn), made on first use."""
        return self._dense.P0

    @property
    def p0(self) -> np.ndarray:
        """Return p0 as a stacked (mn,) vector."""
        return self.value_offset().ravel()


@dataclass(frozen=True, eq=False)
class AxisMember:
    """
    Member ``index``'s share of per-axis gains: its row of each axis's m × m block.

    u_i = −R z, z_l = K_l[k][i] · Y[:, l] + k_l[k][i], Y = X R (the per-axis coordinates of
    every member's position): n dot products of length m and two n × n rotations a step.
    """

    index: int
    t: np.ndarray
    R: np.ndarray
    K: tuple[np.ndarray, ...]
    k: tuple[np.ndarray, ...]
    kind = 'per_axis'

    @property
    def steps(self) -> int:
        """Return the number of control steps."""
        return len(self.t) - 1

    @property
    def n(self) -> int:
        """Return the space dimension."""
        return len(self.K)

    def command(self, step: int, X: np.ndarray) -> np.ndarray:
        """u_i on step ``step`` from the stacked positions X (mn,), plan units."""
        Y = np.reshape(X, (-1, self.n)) @ self.R
        z = np.array([self.K[a][step] @ Y[:, a] + self.k[a][step] for a in range(self.n)])
        result: np.ndarray = -(self.R @ z)
        return result

    def arrays(self) -> dict[str, np.ndarray]:
        """Return the arrays that define it (what /<member>/gains carries)."""
        return {'R': self.R, 'K': np.stack(self.K), 'k': np.stack(self.k)}

    @classmethod
    def from_arrays(cls, index: int, t: np.ndarray,
                    arrays: Mapping[str, np.ndarray]) -> AxisMember:
        """Rebuild from :meth:`arrays`."""
        K, k = arrays['K'], arrays['k']
        return cls(index=index, t=t, R=arrays['R'], K=tuple(K), k=tuple(k))


@dataclass(frozen=True, eq=False)
class AxisGains(_Structured):
    """
    Per-axis gains: one m-member problem per principal axis l of Q(t) (``axes[l]``, n = 1).

    In x̃_i = Rᵀ x_i the team gain is K_k = Σ_l K_k^{(l)} ⊗ e_l e_lᵀ: n blocks of m × m.
    """

    t: np.ndarray
    m: int
    n: int
    R: np.ndarray
    axes: tuple[TeamGains, ...]
    method: str = 'exact'
    path: str = 'per_axis'

    @property
    def r0(self) -> float:
        """r0 of the value function (the axes' r0 summed)."""
        return float(sum(g.r0 for g in self.axes))

    def _rotate(self, X: np.ndarray) -> np.ndarray:
        result: np.ndarray = np.einsum('inc,nl->ilc', X, self.R)
        return result

    def _back(self, Y: np.ndarray) -> np.ndarray:
        result: np.ndarray = np.einsum('ilc,nl->inc', Y, self.R)
        return result

    def linear(self, step: int, X: np.ndarray) -> np.ndarray:
        """Return K_k X, X of shape (m, n, c)."""
        Y = self._rotate(X)
        Z = np.stack([self.axes[a].K[step] @ Y[:, a, :] for a in range(self.n)], axis=1)
        return self._back(Z)

    def offset(self, step: int) -> np.ndarray:
        """Return k_k (m, n)."""
        result: np.ndarray = np.stack([g.k[step] for g in self.axes], axis=1) @ self.R.T
        return result

    def value_linear(self, X: np.ndarray) -> np.ndarray:
        """Return P0 X."""
        Y = self._rotate(X)
        return self._back(np.stack([self.axes[a].P0 @ Y[:, a, :] for a in range(self.n)],
                                   axis=1))

    def value_offset(self) -> np.ndarray:
        """Return p0 (m, n)."""
        result: np.ndarray = np.stack([g.p0 for g in self.axes], axis=1) @ self.R.T
        return result

    def team_command(self, step: int, X: np.ndarray) -> np.ndarray:
        """Return U_k = −(K_k X + k_k) (mn,): n m × m products in the rotated frame."""
        Y = np.reshape(X, (self.m, self.n)) @ self.R
        Z = np.stack([g.K[step] @ Y[:, a] + g.k[step] for a, g in enumerate(self.axes)], axis=1)
        result: np.ndarray = -(Z @ self.R.T).ravel()
        return result

    def member(self, i: int) -> AxisMember:
        """Member i's rows of every axis block (views, no copy)."""
        return AxisMember(index=i, t=self.t, R=self.R, K=tuple(g.K[:, i, :] for g in self.axes),
                          k=tuple(g.k[:, i] for g in self.axes))

    def arrays(self) -> dict[str, np.ndarray]:
        """Return the arrays that define the gains (the plan file's ``gains_*`` entries)."""
        out = {'R': self.R, 'r0': np.array([g.r0 for g in self.axes])}
        for a, g in enumerate(self.axes):
            out.update({f'K{a}': g.K, f'k{a}': g.k, f'P0{a}': g.P0, f'p0{a}': g.p0})
        return out

    @classmethod
    def from_arrays(cls, t: np.ndarray, m: int, n: int, arrays: Mapping[str, np.ndarray],
                    method: str = 'exact') -> AxisGains:
        """Rebuild from :meth:`arrays`."""
        axes = tuple(TeamGains(t=t, m=m, n=1, K=arrays[f'K{a}'], k=arrays[f'k{a}'],
                               P0=arrays[f'P0{a}'], p0=arrays[f'p0{a}'],
                               r0=float(arrays['r0'][a]), method=method) for a in range(n))
        return cls(t=t, m=m, n=n, R=arrays['R'], axes=axes, method=method)


def _modal_apply(K: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Apply mode gains K ((m, n) diagonal or (m, n, n)) to modal coordinates Z (m, n, c)."""
    result: np.ndarray
    if K.ndim == 2:
        result = K[..., None] * Z
        return result
    result = K @ Z
    return result


@dataclass(frozen=True, eq=False)
class ModalMember:
    """
    Member ``index``'s view of modal gains: U, R and every mode's gains.

    u_i = −(U[i] · (K_j z_j + k_j)_j) Rᵀ with Z = Uᵀ X R the modal coordinates of every
    member's position: m² n + m n² flops a step (the modes couple every member).
    """

    index: int
    t: np.ndarray
    U: np.ndarray
    R: np.ndarray
    K: np.ndarray
    k: np.ndarray
    kind = 'modal'

    @property
    def steps(self) -> int:
        """Return the number of control steps."""
        return len(self.t) - 1

    @property
    def n(self) -> int:
        """Return the space dimension."""
        return int(self.R.shape[0])

    def command(self, step: int, X: np.ndarray) -> np.ndarray:
        """u_i on step ``step`` from the stacked positions X (mn,), plan units."""
        Z = self.U.T @ (np.reshape(X, (-1, self.n)) @ self.R)
        V = _modal_apply(self.K[step], Z[..., None])[..., 0] + self.k[step]
        result: np.ndarray = -((self.U[self.index] @ V) @ self.R.T)
        return result

    def arrays(self) -> dict[str, np.ndarray]:
        """Return the arrays that define it."""
        return {'U': self.U, 'R': self.R, 'K': self.K, 'k': self.k}

    @classmethod
    def from_arrays(cls, index: int, t: np.ndarray,
                    arrays: Mapping[str, np.ndarray]) -> ModalMember:
        """Rebuild from :meth:`arrays`."""
        return cls(index=index, t=t, **{key: arrays[key] for key in ('U', 'R', 'K', 'k')})


@dataclass(frozen=True, eq=False)
class ModalGains(_Structured):
    """
    Modal gains: L_κ = U Λ Uᵀ, mode j's n × n gains K (steps, m, n, n), k (steps, m, n).

    With fixed axes too (``per_axis_modal``) the mode blocks are diagonal in the frame R:
    K (steps, m, n) holds the m·n scalar gains. Modal coordinates Z = Uᵀ X R (X as m × n).
    """

    t: np.ndarray
    m: int
    n: int
    U: np.ndarray
    R: np.ndarray
    Kmodes: np.ndarray
    kmodes: np.ndarray
    P0modes: np.ndarray
    p0modes: np.ndarray
    r0: float
    method: str = 'exact'
    path: str = 'modal'

    def _to_modes(self, X: np.ndarray) -> np.ndarray:
        Y = np.einsum('inc,nl->ilc', X, self.R)
        result: np.ndarray = (self.U.T @ Y.reshape(self.m, -1)).reshape(Y.shape)
        return result

    def _from_modes(self, Z: np.ndarray) -> np.ndarray:
        Y = (self.U @ Z.reshape(self.m, -1)).reshape(Z.shape)
        result: np.ndarray = np.einsum('ilc,nl->inc', Y, self.R)
        return result

    def linear(self, step: int, X: np.ndarray) -> np.ndarray:
        """Return K_k X, X of shape (m, n, c)."""
        return self._from_modes(_modal_apply(self.Kmodes[step], self._to_modes(X)))

    def offset(self, step: int) -> np.ndarray:
        """Return k_k (m, n)."""
        result: np.ndarray = self.U @ self.kmodes[step] @ self.R.T
        return result

    def value_linear(self, X: np.ndarray) -> np.ndarray:
        """Return P0 X."""
        return self._from_modes(_modal_apply(self.P0modes, self._to_modes(X)))

    def value_offset(self) -> np.ndarray:
        """Return p0 (m, n)."""
        result: np.ndarray = self.U @ self.p0modes @ self.R.T
        return result

    def team_command(self, step: int, X: np.ndarray) -> np.ndarray:
        """Return U_k (mn,): to modes (m² n), per mode, back (m² n)."""
        Z = self.U.T @ (np.reshape(X, (self.m, self.n)) @ self.R)
        V = _modal_apply(self.Kmodes[step], Z[..., None])[..., 0] + self.kmodes[step]
        result: np.ndarray = -((self.U @ V) @ self.R.T).ravel()
        return result

    def member(self, i: int) -> ModalMember:
        """Member i's view (shares every array, no copy)."""
        return ModalMember(index=i, t=self.t, U=self.U, R=self.R, K=self.Kmodes, k=self.kmodes)

    def arrays(self) -> dict[str, np.ndarray | np.float64]:
        """Return the arrays that define the gains."""
        return {'U': self.U, 'R': self.R, 'K': self.Kmodes, 'k': self.kmodes,
                'P0': self.P0modes, 'p0': self.p0modes, 'r0': np.float64(self.r0)}

    @classmethod
    def from_arrays(cls, t: np.ndarray, m: int, n: int, arrays: Mapping[str, np.ndarray],
                    method: str = 'exact', path: str = 'modal') -> ModalGains:
        """Rebuild from :meth:`arrays`."""
        return cls(t=t, m=m, n=n, U=arrays['U'], R=arrays['R'], Kmodes=arrays['K'],
                   kmodes=arrays['k'], P0modes=arrays['P0'], p0modes=arrays['p0'],
                   r0=float(arrays['r0']), method=method, path=path)


@dataclass(frozen=True, eq=False)
class UniformMember:
    """
    Member ``index``'s uniform-κ gains: needs only its own x_i and the team mean x̄.

    u_i = −(K⁰_k x̄ + Kᵈ_k (x_i − x̄) + k_i,k): two n × n products a step (plus the mean).
    ``k`` (steps, n) is its own offset k⁰_k/√m + Eᵈ_k d_i.
    """

    index: int
    t: np.ndarray
    K0: np.ndarray
    Kd: np.ndarray
    k: np.ndarray
    kind = 'uniform'

    @property
    def steps(self) -> int:
        """Return the number of control steps."""
        return len(self.t) - 1

    @property
    def n(self) -> int:
        """Return the space dimension."""
        return int(self.k.shape[1])

    def command(self, step: int, X: np.ndarray) -> np.ndarray:
        """u_i on step ``step`` from the stacked positions X (mn,): uses x_i and the mean."""
        X = np.reshape(X, (-1, self.n))
        mean = X.mean(axis=0)
        result: np.ndarray = -(self.K0[step] @ mean + self.Kd[step] @ (X[self.index] - mean)
                               + self.k[step])
        return result

    def arrays(self) -> dict[str, np.ndarray]:
        """Return the arrays that define it."""
        return {'K0': self.K0, 'Kd': self.Kd, 'k': self.k}

    @classmethod
    def from_arrays(cls, index: int, t: np.ndarray,
                    arrays: Mapping[str, np.ndarray]) -> UniformMember:
        """Rebuild from :meth:`arrays`."""
        return cls(index=index, t=t, **{key: arrays[key] for key in ('K0', 'Kd', 'k')})


@dataclass(frozen=True, eq=False)
class UniformGains(_Structured):
    """
    Uniform-κ gains: the mean mode (K0, k0 in z0 = √m x̄) and the shared deviation block.

    Kd (steps, n, n) is the deviation modes' gain, Ed (steps, n, n) maps a target
    deviation d_i = m_i − m̄ to its offset; value blocks P00, p00 (mean), P0d, F0 (φ_i =
    F0 d_i), r0. Storage O(N n² + m n) whatever m.
    """

    t: np.ndarray
    m: int
    n: int
    K0: np.ndarray
    k0: np.ndarray
    Kd: np.ndarray
    Ed: np.ndarray
    deviation: np.ndarray
    P00: np.ndarray
    p00: np.ndarray
    P0d: np.ndarray
    F0: np.ndarray
    r0: float
    method: str = 'exact'
    path: str = 'uniform'

    def _split(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean = X.mean(axis=0)
        return mean, X - mean

    def linear(self, step: int, X: np.ndarray) -> np.ndarray:
        """Return K_k X, X of shape (m, n, c)."""
        mean, dev = self._split(X)
        result: np.ndarray = (self.K0[step] @ mean)[None] + self.Kd[step] @ dev
        return result

    def offset(self, step: int) -> np.ndarray:
        """Return k_k (m, n): k0/√m + Ed d_i."""
        result: np.ndarray = self.k0[step] / np.sqrt(self.m) + self.deviation @ self.Ed[step].T
        return result

    def value_linear(self, X: np.ndarray) -> np.ndarray:
        """Return P0 X (P0 = u0u0ᵀ ⊗ P00 + (I − u0u0ᵀ) ⊗ P0d)."""
        mean, dev = self._split(X)
        result: np.ndarray = (self.P00 @ mean)[None] + self.P0d @ dev
        return result

    def value_offset(self) -> np.ndarray:
        """Return p0 (m, n): p00/√m + F0 d_i."""
        result: np.ndarray = self.p00 / np.sqrt(self.m) + self.deviation @ self.F0.T
        return result

    def team_command(self, step: int, X: np.ndarray) -> np.ndarray:
        """Return U_k (mn,): O(m n²)."""
        X = np.reshape(X, (self.m, self.n))
        mean = X.mean(axis=0)
        result: np.ndarray = -((self.K0[step] @ mean + self.k0[step] / np.sqrt(self.m))[None]
                               + (X - mean) @ self.Kd[step].T
                               + self.deviation @ self.Ed[step].T).ravel()
        return result

    def member(self, i: int) -> UniformMember:
        """Member i's gains: the shared blocks and its own offset (steps, n)."""
        own = self.k0 / np.sqrt(self.m) + self.Ed @ self.deviation[i]
        return UniformMember(index=i, t=self.t, K0=self.K0, Kd=self.Kd, k=own)

    def arrays(self) -> dict[str, np.ndarray | np.float64]:
        """Return the arrays that define the gains."""
        return {'K0': self.K0, 'k0': self.k0, 'Kd': self.Kd, 'Ed': self.Ed,
                'deviation': self.deviation, 'P00': self.P00, 'p00': self.p00,
                'P0d': self.P0d, 'F0': self.F0, 'r0': np.float64(self.r0)}

    @classmethod
    def from_arrays(cls, t: np.ndarray, m: int, n: int, arrays: Mapping[str, np.ndarray],
                    method: str = 'exact') -> UniformGains:
        """Rebuild from :meth:`arrays`."""
        return cls(t=t, m=m, n=n, r0=float(arrays['r0']), method=method,
                   K0=arrays['K0'], k0=arrays['k0'], Kd=arrays['Kd'], Ed=arrays['Ed'],
                   deviation=arrays['deviation'], P00=arrays['P00'], p00=arrays['p00'],
                   P0d=arrays['P0d'], F0=arrays['F0'])


GAIN_CLASSES: dict[str, type[AxisGains] | type[ModalGains] | type[UniformGains]] = {
    'per_axis': AxisGains, 'modal': ModalGains, 'per_axis_modal': ModalGains,
    'uniform': UniformGains}
MEMBER_CLASSES: dict[str, type[AxisMember] | type[ModalMember] | type[UniformMember]] = {
    'per_axis': AxisMember, 'modal': ModalMember, 'uniform': UniformMember}


def gains_from_arrays(path: str, t: np.ndarray, m: int, n: int,
                      arrays: Mapping[str, np.ndarray],
                      method: str = 'exact') -> AxisGains | ModalGains | UniformGains:
    """
    Rebuild structured team gains of ``path`` from their :meth:`arrays`.

    Parameters
    ----------
    path : str
        ``per_axis``, ``modal``, ``per_axis_modal`` or ``uniform``.
    t : ndarray, shape (steps + 1,)
        The control grid [plan time].
    m, n : int
        Members and dimension.
    arrays : mapping of str to ndarray
        What the gains' ``arrays()`` returned (the plan file's ``gains_*`` entries).
    method : str, optional
        The method recorded in the gains.

    Returns
    -------
    AxisGains, ModalGains or UniformGains
        The gains of ``path``.

    """
    if path == 'per_axis_modal':
        return ModalGains.from_arrays(t, m, n, arrays, method, path)
    return GAIN_CLASSES[path].from_arrays(t, m, n, arrays, method)


# --------------------------------------------------------------------------- solvers

def _rotated(moments: TubeMoments, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return Rᵀ (∫ s^j Q⁻¹) R (steps, 3, n, n) and Rᵀ ∫ s^j Q⁻¹q (steps, 2, n)."""
    A = np.einsum('al,kjab,bm->kjlm', R, moments.Qinv, R)
    return A, moments.Qinv_q @ R


def solve_per_axis(scenario: Scenario, moments: TubeMoments, t: np.ndarray, R: np.ndarray,
                   progress: Progress | None = None) -> AxisGains:
    """
    Solve n problems of size m (one per principal axis of Q(t)), each by solve_sampled (n = 1).

    Axis l: W_l = diag(β) ∫ s^j/a_l − L_κ ∫ s^j, w_l = −β (RᵀQ⁻¹q)_l, target (M̄ R)_l;
    qᵀQ⁻¹q (the constant) is carried by axis 0.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario (x' = u), plan units.
    moments : TubeMoments
        The tube moments on ``t``.
    t : ndarray, shape (steps + 1,)
        The control grid [plan time].
    R : ndarray, shape (n, n)
        The fixed principal frame of Q(t) (:func:`principal_axes`).
    progress : callable, optional
        ``progress(done, total)`` over all n axes.

    Returns
    -------
    AxisGains
        R and one m-member :class:`TeamGains` (n = 1) per axis, K (steps, m, m).

    Raises
    ------
    IllPosedError
        An axis problem's stage matrix is not positive definite (a conjugate point).

    """
    from team_control.numerics.lq.sampled import solve_sampled

    lq = TeamLQ.from_scenario(scenario)
    n = scenario.dimension
    A, a = _rotated(moments, R)
    targets = scenario.targets @ R
    axes = []
    for axis in range(n):
        sub = TubeMoments(h=moments.h, Qinv=A[:, :, axis:axis + 1, axis:axis + 1].copy(),
                          Qinv_q=a[:, :, axis:axis + 1].copy(),
                          qQq=moments.qQq if axis == 0 else np.zeros_like(moments.qQq))
        sub_lq = TeamLQ(omega=lq.omega, beta=lq.beta, coupling=lq.coupling, pull=lq.pull,
                        constant_weight=lq.constant_weight, target=targets[:, axis:axis + 1])
        part = None if progress is None else (
            lambda done, total, axis=axis: progress(axis * total + done, n * total))
        axes.append(solve_sampled(sub_lq, sub, t, part))
    return AxisGains(t=np.asarray(t, dtype=float), m=scenario.m, n=n, R=R, axes=tuple(axes))


def solve_modal(scenario: Scenario, moments: TubeMoments, t: np.ndarray,
                R: np.ndarray | None = None, progress: Progress | None = None) -> ModalGains:
    """
    Equal β: m Laplacian modes of size n (R None), or m·n scalar problems (fixed axes R).

    L_κ = U Λ Uᵀ (numpy eigh); mode j: W = β Q⁻¹ − λ_j I, w = −β (Uᵀ1)_j Q⁻¹q,
    φ(θ) = −(Uᵀ M̄ R)_j; with R each mode splits further per axis.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario with equal β (x' = u), plan units.
    moments : TubeMoments
        The tube moments on ``t``.
    t : ndarray, shape (steps + 1,)
        The control grid [plan time].
    R : ndarray, shape (n, n), optional
        The fixed principal frame of Q(t); None solves n × n mode blocks.
    progress : callable, optional
        ``progress(done, total)`` called as the backward recursion advances.

    Returns
    -------
    ModalGains
        U (m, m), R (n, n), mode gains K (steps, m, n, n) and k (steps, m, n), or K, k
        (steps, m, n) with R (path ``per_axis_modal``), value blocks and r0.

    Raises
    ------
    IllPosedError
        A mode's stage matrix is not positive definite (a conjugate point).

    """
    m, n = scenario.m, scenario.dimension
    beta = float(scenario.betas[0])
    lam, U = np.linalg.eigh(laplacian(scenario.kappa))
    ones = U.sum(axis=0)
    diagonal = R is not None
    R = np.eye(n) if R is None else R
    A, a = _rotated(moments, R)
    phi_end = -(U.T @ scenario.targets @ R)
    if diagonal:
        Ad = np.diagonal(A, axis1=2, axis2=3)[..., None, None]   # (steps, 3, n, 1, 1)
        group = np.tile(np.arange(n), m)
        sol = solve_blocks(scenario.omega, t, moments.h, Ad, a[..., None], group,
                           np.full(m * n, beta), np.repeat(lam, n), beta * np.repeat(ones, n),
                           phi_end.reshape(m * n, 1, 1), progress)
        K = sol.K.reshape(-1, m, n)
        k = sol.k.reshape(-1, m, n)
        P0, p0 = sol.P0.reshape(m, n), sol.p0.reshape(m, n)
    else:
        sol = solve_blocks(scenario.omega, t, moments.h, A[:, :, None], a[:, :, None],
                           np.zeros(m, dtype=int), np.full(m, beta), lam, beta * ones,
                           phi_end[..., None], progress)
        K, k, P0, p0 = sol.K, sol.k[..., 0], sol.P0, sol.p0[..., 0]
    r0 = float(sol.r0[0, 0]) + beta * m * float(moments.qQq.sum())
    return ModalGains(t=np.asarray(t, dtype=float), m=m, n=n, U=U, R=R, Kmodes=K, kmodes=k,
                      P0modes=P0, p0modes=p0, r0=r0,
                      path='per_axis_modal' if diagonal else 'modal')


def solve_uniform(scenario: Scenario, moments: TubeMoments, t: np.ndarray,
                  progress: Progress | None = None) -> UniformGains:
    """
    Uniform κ: the mean mode (λ = 0) and the deviation block (λ = κm), no eigendecomposition.

    Mean: z0 = √m x̄, W = β Q⁻¹, w = −β√m Q⁻¹q, φ(θ) = −√m m̄. Deviations: W = β Q⁻¹ − κm I,
    w = 0, and φ(θ) = −I as an n-column affine term (φ_i = F d_i for d_i = m_i − m̄), so
    r_dev = tr(R_dev Σ_i d_i d_iᵀ).

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario with equal β and uniform κ (x' = u), plan units.
    moments : TubeMoments
        The tube moments on ``t``.
    t : ndarray, shape (steps + 1,)
        The control grid [plan time].
    progress : callable, optional
        ``progress(done, total)`` over both blocks.

    Returns
    -------
    UniformGains
        K0 (steps, n, n), k0 (steps, n), Kd and Ed (steps, n, n), the target deviations
        (m, n), value blocks and r0.

    Raises
    ------
    IllPosedError
        The mean or the deviation block's stage matrix is not positive definite.

    """
    m, n = scenario.m, scenario.dimension
    beta = float(scenario.betas[0])
    lam = m * float(scenario.kappa[0, 1])
    targets = scenario.targets
    mean_target = targets.mean(axis=0)
    deviation = targets - mean_target
    A, a = moments.Qinv[:, :, None], moments.Qinv_q[:, :, None]
    one = np.zeros(1, dtype=int)
    half = None if progress is None else (lambda done, total: progress(done, 2 * total))
    rest = None if progress is None else (lambda done, total: progress(total + done, 2 * total))
    mean = solve_blocks(scenario.omega, t, moments.h, A, a, one, np.array([beta]),
                        np.array([0.0]), np.array([beta * np.sqrt(m)]),
                        -np.sqrt(m) * mean_target[None, :, None], half)
    dev = solve_blocks(scenario.omega, t, moments.h, A, a, one, np.array([beta]),
                       np.array([lam]), np.array([0.0]), -np.eye(n)[None], rest)
    r0 = (float(mean.r0[0, 0]) + float(np.sum(dev.r0 * (deviation.T @ deviation)))
          + beta * m * float(moments.qQq.sum()))
    return UniformGains(t=np.asarray(t, dtype=float), m=m, n=n, K0=mean.K[:, 0],
                        k0=mean.k[:, 0, :, 0], Kd=dev.K[:, 0], Ed=dev.k[:, 0],
                        deviation=deviation, P00=mean.P0[0], p00=mean.p0[0, :, 0],
                        P0d=dev.P0[0], F0=dev.p0[0], r0=r0)


def solve_structured(structure: Structure, scenario: Scenario, moments: TubeMoments,
                     t: np.ndarray, progress: Progress | None = None) -> Gains:
    """
    Gains of ``scenario`` on the path ``structure`` chose (dense: solve_sampled).

    Parameters
    ----------
    structure : Structure
        The path (:func:`detect_structure`) and, for ``per_axis``/``per_axis_modal``, R.
    scenario : Scenario
        A loaded scenario, plan units.
    moments : TubeMoments
        The tube moments on ``t``.
    t : ndarray, shape (steps + 1,)
        The control grid [plan time].
    progress : callable, optional
        ``progress(done, total)`` called as the backward recursion advances.

    Returns
    -------
    Gains
        :class:`TeamGains` (dense) or the structured gains of the path; every path is the
        same optimum.

    Raises
    ------
    IllPosedError
        A stage matrix is not positive definite (a conjugate point).

    """
    from team_control.numerics.lq.sampled import solve_sampled

    path = structure.path
    if path == 'dense':
        return solve_sampled(TeamLQ.from_scenario(scenario), moments, t, progress)
    if path == 'per_axis':
        assert structure.R is not None   # detect_structure offers per_axis only with a frame
        return solve_per_axis(scenario, moments, t, structure.R, progress)
    if path == 'modal':
        return solve_modal(scenario, moments, t, None, progress)
    if path == 'per_axis_modal':
        return solve_modal(scenario, moments, t, structure.R, progress)
    if path == 'uniform':
        return solve_uniform(scenario, moments, t, progress)
    raise ValueError(f'unknown planner path {path!r}')
