"""
The optimal tube: the Kurzhanski–Mesyats LQ problem of paper eqs 2–7, 15, 16.

The ellipsoid E(q, Q) moves as (paper eqs 2–4)

    q' = A q + C v,                 q(t0) = q0,
    Q' = T Q + Q Tᵀ + B V Bᵀ,       Q(t0) = Q0,   V = Vᵀ,

and its controls v, V minimise (paper eq 16, [X, Y] = tr(XᵀY))

    Ψ = ∫_{t0}^{θ} α1⟨v, v⟩ + α2[V, V] + β1(λ₊² − [Q, Q]) + β2([Q, Q] − λ₋²) dt
        + ⟨q(θ) − m_f, D_c (q(θ) − m_f)⟩ + [Q(θ) − M, D_s (Q(θ) − M)].

The volume terms are β1(λ₊² − [Q,Q]) + β2([Q,Q] − λ₋²) = (β2 − β1)‖Q‖_F² + const, so up
to the constant (θ − t0)(β1 λ₊² − β2 λ₋²) the problem is two independent LQ problems:
one in q (control v) and one in Q (control V). Both are solved by :func:`solve_lq`.
The Q-part is written in svec coordinates (orthonormal: off-diagonal entries times √2,
so [X, Y] = svec X · svec Y for symmetric X, Y); V = smat(·) is symmetric by
construction. When β1 > β2 the Q-part's state weight is negative definite and the
Riccati solution may escape in finite time: :class:`IllPosedError` (problem ``tube``).

Nothing here enforces Q ≻ 0 or the bounds (5)–(7): the LQ solution need not satisfy
them (see :mod:`team_control.numerics.tube.report`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import cho_factor, cho_solve

from team_control.errors import IllPosedError
from team_control.scenario import ConstrainedTubeSpec, OptimalTubeSpec

RTOL = 1e-11
ATOL = 1e-12
ESCAPE_FACTOR = 1e8
"""The Riccati solution is declared escaped when max|P_ij| exceeds this times its scale."""


class LQSolution:
    """
    Optimal solution of a time-invariant finite-horizon LQ problem.

    Minimise over u(·) on [t0, θ]

        ∫_{t0}^{θ} uᵀ R u + zᵀ S z dt + (z(θ) − z_f)ᵀ D (z(θ) − z_f),
        z' = F z + G u,  z(t0) = z0,

    with R ≻ 0, S symmetric (possibly indefinite), D ⪰ 0. The value function is
    zᵀ P(t) z + 2 p(t)ᵀ z + r(t) with

        −P' = FᵀP + P F − P G R⁻¹ Gᵀ P + S,   P(θ) = D,
        −p' = (F − G R⁻¹ Gᵀ P)ᵀ p,           p(θ) = −D z_f,
        −r' = −pᵀ G R⁻¹ Gᵀ p,                r(θ) = z_fᵀ D z_f,

    and the optimal feedback is u* = −R⁻¹ Gᵀ (P z + p). The Riccati system is
    integrated backward (DOP853, dense output), then the closed loop forward.
    ``cost`` = z0ᵀ P(t0) z0 + 2 p(t0)ᵀ z0 + r(t0) is the optimal value.

    Raises :class:`IllPosedError` (with ``problem``) when P escapes inside [t0, θ]:
    max|P_ij| passes ``ESCAPE_FACTOR`` times the problem's scale, or the integrator
    fails. The reported time is where that happens, an upper bound of the true
    conjugate point that is within ~scale/threshold of it (P ~ c/(t − t*) near it).
    """

    def __init__(self, F: np.ndarray, G: np.ndarray, R: np.ndarray, S: np.ndarray,
                 D: np.ndarray, z_f: np.ndarray, z0: np.ndarray, t0: float, theta: float,
                 problem: str = 'tube') -> None:
        """Solve the problem; see the class docstring for the meaning of the arguments."""
        self.F = np.asarray(F, dtype=float)
        self.G = np.asarray(G, dtype=float)
        self.R = np.asarray(R, dtype=float)
        self.S = 0.5 * (np.asarray(S, dtype=float) + np.asarray(S, dtype=float).T)
        self.D = 0.5 * (np.asarray(D, dtype=float) + np.asarray(D, dtype=float).T)
        self.z_f = np.asarray(z_f, dtype=float)
        self.z0 = np.asarray(z0, dtype=float)
        self.t0 = float(t0)
        self.theta = float(theta)
        if not self.theta > self.t0:
            raise ValueError('the horizon needs theta > t0')
        try:
            chol = cho_factor(self.R)
        except np.linalg.LinAlgError as exc:
            raise ValueError('the control weight R must be positive definite') from exc
        self.K = cho_solve(chol, self.G.T)
        """R⁻¹ Gᵀ, so that u* = −K (P z + p)."""
        self.GK = self.G @ self.K
        self._N = self.F.shape[0]
        self._backward(problem)
        self._forward()

    def _backward(self, problem: str) -> None:
        """Integrate (P, p, r) in backward time s = θ − t from s = 0 to θ − t0."""
        N = self._N
        F, GK, S = self.F, self.GK, self.S
        span = self.theta - self.t0

        def rhs(_s: float, y: np.ndarray) -> np.ndarray:
            P = y[:N * N].reshape(N, N)
            P = 0.5 * (P + P.T)
            p = y[N * N:N * N + N]
            dP = F.T @ P + P @ F - P @ GK @ P + S
            dp = (F - GK @ P).T @ p
            dr = -p @ GK @ p
            return np.concatenate([dP.ravel(), dp, [dr]])

        scale = max(1.0, np.abs(self.D).max(initial=0.0), np.abs(S).max(initial=0.0) * span,
                    np.abs(self.R).max() / span)
        limit = ESCAPE_FACTOR * scale

        def escape(_s: float, y: np.ndarray) -> float:
            margin: float = limit - np.abs(y[:N * N]).max()
            return margin

        # solve_ivp reads these attributes off the event function (its documented API)
        escape.terminal = True  # type: ignore[attr-defined]
        escape.direction = -1  # type: ignore[attr-defined]

        r_end = self.z_f @ self.D @ self.z_f
        y_end = np.concatenate([self.D.ravel(), -self.D @ self.z_f, [r_end]])
        sol = solve_ivp(rhs, (0.0, span), y_end, method='DOP853', rtol=RTOL, atol=ATOL,
                        dense_output=True, events=escape)
        if sol.status == 1 or sol.status == -1:
            s_stop = sol.t_events[0][0] if sol.status == 1 else sol.t[-1]
            raise IllPosedError(self.theta - s_stop, problem=problem,
                                detail=f'|P| > {limit:.3g}' if sol.status == 1 else sol.message)
        self._riccati = sol.sol
        y0 = sol.y[:, -1]
        P0 = y0[:N * N].reshape(N, N)
        p0 = y0[N * N:N * N + N]
        self.cost = float(self.z0 @ P0 @ self.z0 + 2.0 * p0 @ self.z0 + y0[-1])
        """The optimal value z0ᵀ P(t0) z0 + 2 p(t0)ᵀ z0 + r(t0)."""

    def _forward(self) -> None:
        """Integrate the closed loop z' = F z − G R⁻¹ Gᵀ (P z + p) from z(t0) = z0."""
        F, GK = self.F, self.GK

        def rhs(t: float, z: np.ndarray) -> np.ndarray:
            P, p = self.riccati(np.array([t]))
            dz: np.ndarray = F @ z - GK @ (P[0] @ z + p[0])
            return dz

        sol = solve_ivp(rhs, (self.t0, self.theta), self.z0, method='DOP853', rtol=RTOL,
                        atol=ATOL, dense_output=True)
        if sol.status != 0:
            raise RuntimeError(f'closed-loop integration failed: {sol.message}')
        self._state = sol.sol

    def _times(self, t: np.ndarray) -> np.ndarray:
        """Return times as a 1-D array, clipped to [t0, θ] (ValueError if clearly outside)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        slack = 1e-9 * (self.theta - self.t0)
        if np.any(t < self.t0 - slack) or np.any(t > self.theta + slack):
            raise ValueError(f'times must lie in [{self.t0}, {self.theta}]')
        clipped: np.ndarray = np.clip(t, self.t0, self.theta)
        return clipped

    def riccati(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """P(t), shape (T, N, N), and p(t), shape (T, N)."""
        N = self._N
        y = self._riccati(self.theta - self._times(t))
        P = y[:N * N].T.reshape(-1, N, N)
        return 0.5 * (P + P.transpose(0, 2, 1)), y[N * N:N * N + N].T

    def state(self, t: np.ndarray) -> np.ndarray:
        """Optimal state z(t), shape (T, N)."""
        z: np.ndarray = self._state(self._times(t)).T
        return z

    def control(self, t: np.ndarray) -> np.ndarray:
        """Optimal control u*(t) = −R⁻¹ Gᵀ (P(t) z(t) + p(t)), shape (T, k)."""
        P, p = self.riccati(t)
        z = self.state(t)
        u: np.ndarray = -(np.einsum('tij,tj->ti', P, z) + p) @ self.K.T
        return u


def solve_lq(F: np.ndarray, G: np.ndarray, R: np.ndarray, S: np.ndarray, D: np.ndarray,
             z_f: np.ndarray, z0: np.ndarray, t0: float, theta: float,
             problem: str = 'tube') -> LQSolution:
    """
    Solve the time-invariant LQ problem of :class:`LQSolution`.

    Parameters
    ----------
    F : ndarray, shape (N, N)
        The drift of z' = F z + G u.
    G : ndarray, shape (N, k)
        The control matrix.
    R : ndarray, shape (k, k)
        The control weight (≻ 0).
    S : ndarray, shape (N, N)
        The state weight (symmetrised; may be indefinite).
    D : ndarray, shape (N, N)
        The terminal weight (symmetrised).
    z_f : ndarray, shape (N,)
        The terminal target.
    z0 : ndarray, shape (N,)
        The start z(t0).
    t0, theta : float
        The horizon [plan time], θ > t0.
    problem : str, optional
        The name an :class:`IllPosedError` carries.

    Returns
    -------
    LQSolution
        P(t), p(t), z(t), u*(t) on [t0, θ] and the optimal ``cost``.

    Raises
    ------
    IllPosedError
        P escapes inside [t0, θ] (a conjugate point) or the Riccati integration fails.
    ValueError
        θ ≤ t0 or R not positive definite.

    """
    return LQSolution(F, G, R, S, D, z_f, z0, t0, theta, problem=problem)


def sym_basis(n: int) -> np.ndarray:
    """
    Orthonormal basis (Frobenius) of symmetric n × n matrices, shape (n(n+1)/2, n, n).

    Ordered like ``np.triu_indices(n)``: E_ii = e_i e_iᵀ, E_ij = (e_i e_jᵀ + e_j e_iᵀ)/√2.

    Parameters
    ----------
    n : int
        The matrix size.

    Returns
    -------
    ndarray, shape (n(n+1)/2, n, n)
        The basis matrices E_k.

    """
    rows, cols = np.triu_indices(n)
    basis = np.zeros((len(rows), n, n))
    for k, (i, j) in enumerate(zip(rows, cols)):
        if i == j:
            basis[k, i, i] = 1.0
        else:
            basis[k, i, j] = basis[k, j, i] = 1.0 / np.sqrt(2.0)
    return basis


def svec(X: np.ndarray) -> np.ndarray:
    """
    Coordinates of symmetric X (shape (..., n, n)) in :func:`sym_basis`.

    Off-diagonal entries are scaled by √2, so [X, Y] = tr(XY) = svec X · svec Y.

    Parameters
    ----------
    X : array_like, shape (..., n, n)
        Symmetric in its last two axes (only the upper triangle is read).

    Returns
    -------
    ndarray, shape (..., n(n+1)/2)
        The coordinates, ordered like ``np.triu_indices(n)``.

    """
    X = np.asarray(X, dtype=float)
    n = X.shape[-1]
    rows, cols = np.triu_indices(n)
    weight = np.where(rows == cols, 1.0, np.sqrt(2.0))
    return X[..., rows, cols] * weight


def smat(x: np.ndarray) -> np.ndarray:
    """
    Return the symmetric matrix with svec coordinates x (shape (..., n(n+1)/2)).

    Parameters
    ----------
    x : array_like, shape (..., n(n+1)/2)
        svec coordinates.

    Returns
    -------
    ndarray, shape (..., n, n)
        Σ_k x_k E_k, symmetric.

    Raises
    ------
    ValueError
        The last axis of ``x`` is not a triangular number long.

    """
    x = np.asarray(x, dtype=float)
    X: np.ndarray = np.einsum('...k,kij->...ij', x, sym_basis(_side(x.shape[-1])))
    return X


def _side(size: int) -> int:
    """Return n such that n(n+1)/2 = size."""
    n = int(round((np.sqrt(8 * size + 1) - 1) / 2))
    if n * (n + 1) // 2 != size:
        raise ValueError(f'{size} is not a triangular number')
    return n


def svec_operator(linear_map: Callable[[np.ndarray], np.ndarray], n: int) -> np.ndarray:
    """
    Matrix of a linear map on symmetric matrices (to symmetric matrices) in svec coordinates.

    Column k is svec(linear_map(E_k)) for the orthonormal basis E_k; exact, no assumptions
    on the map beyond linearity and symmetric values.

    Parameters
    ----------
    linear_map : callable
        ``linear_map(X)`` maps a symmetric (n, n) matrix to a symmetric (n, n) one.
    n : int
        The matrix size.

    Returns
    -------
    ndarray, shape (n(n+1)/2, n(n+1)/2)
        M with svec(linear_map(X)) = M svec(X).

    """
    basis = sym_basis(n)
    return np.stack([svec(linear_map(E)) for E in basis], axis=1)


class PsiCost:
    """
    Ψ (eq 16) of a tube whose ``cost`` leaves out the terms no control changes.

    For :class:`OptimalTube` and the constrained tube, which set ``spec``, ``t0``,
    ``theta`` and ``cost``.
    """

    spec: OptimalTubeSpec | ConstrainedTubeSpec
    t0: float
    theta: float
    cost: float

    @property
    def constant_cost(self) -> float | None:
        """
        (θ − t0)(β1 λ₊² − β2 λ₋²), the terms of eq 16 that no control changes.

        None when β1 ≠ 0 and λ₊ is not given, or β2 ≠ 0 and λ₋ is not given.
        """
        w, b = self.spec.weights, self.spec.bounds
        total = 0.0
        for beta, lam, sign in ((w.beta1, b.lambda_plus, 1.0), (w.beta2, b.lambda_minus, -1.0)):
            if beta != 0.0:
                if lam is None:
                    return None
                total += sign * beta * lam ** 2
        return (self.theta - self.t0) * total

    @property
    def cost_with_constants(self) -> float | None:
        """Ψ of eq 16 including its constant terms (None if a needed λ is not given)."""
        constant = self.constant_cost
        return None if constant is None else self.cost + constant


class OptimalTube(PsiCost):
    """
    ``mode: optimal``: the tube that minimises Ψ (paper eq 16) subject to eqs 2–4.

    Two independent LQ problems (:class:`LQSolution`):

    * centre: z = q, u = v, F = A, G = C, R = α1 I, S = 0, D = D_c, z_f = m_f;
    * shape: z = svec Q, u = svec V, F = svec∘(X ↦ T X + X Tᵀ), G = svec∘(X ↦ B X Bᵀ),
      R = α2 I, S = (β2 − β1) I, D_jk = [E_j, D_s E_k] = tr(E_j D_s E_k) (so that
      svec X · D svec X = [X, D_s X] for symmetric X), z_f = svec M.

    ``cost`` is Ψ* without the constant (θ − t0)(β1 λ₊² − β2 λ₋²);
    ``cost_with_constants`` adds it (None when a λ it needs is not given).
    The solution is smooth on [t0, θ], so ``breakpoints`` is empty.
    """

    spec: OptimalTubeSpec

    def __init__(self, spec: OptimalTubeSpec, t0: float, theta: float) -> None:
        """Solve both LQ problems on [t0, θ]; IllPosedError(problem='tube') on escape."""
        w = spec.weights
        if not (w.alpha1 > 0 and w.alpha2 > 0):
            raise ValueError('the tube weights alpha1 and alpha2 must be positive')
        self.spec = spec
        q0 = np.asarray(spec.center, dtype=float)
        n = q0.shape[0]
        self.dimension = n
        self.t0 = float(t0)
        self.theta = float(theta)
        self.breakpoints = np.zeros(0)
        A, B, C, T = (np.asarray(X, dtype=float) for X in (spec.A, spec.B, spec.C, spec.T))
        D_s = np.asarray(w.D_shape, dtype=float)

        self.center_lq = solve_lq(A, C, w.alpha1 * np.eye(C.shape[1]), np.zeros((n, n)),
                                  np.asarray(w.D_center, dtype=float),
                                  np.asarray(spec.target.center, dtype=float), q0,
                                  self.t0, self.theta)
        N = n * (n + 1) // 2
        F_shape = svec_operator(lambda X: T @ X + X @ T.T, n)
        G_shape = svec_operator(lambda X: B @ X @ B.T, n)
        basis = sym_basis(n)
        D_form = np.einsum('jab,bc,kca->jk', basis, D_s, basis)
        self.shape_lq = solve_lq(F_shape, G_shape, w.alpha2 * np.eye(N),
                                 (w.beta2 - w.beta1) * np.eye(N), D_form,
                                 svec(spec.target.shape), svec(spec.shape),
                                 self.t0, self.theta)
        self.cost = self.center_lq.cost + self.shape_lq.cost
        """Optimal Ψ without the constant terms (θ − t0)(β1 λ₊² − β2 λ₋²)."""

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre q(t), shape (T, n), and shape matrix Q(t), shape (T, n, n)."""
        return self.center_lq.state(t), smat(self.shape_lq.state(t))

    def controls(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Optimal controls v(t), shape (T, n), and V(t) (symmetric), shape (T, n, n)."""
        return self.center_lq.control(t), smat(self.shape_lq.control(t))
