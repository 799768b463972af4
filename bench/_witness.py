"""
A centralised witness for a liveness case: one joint flight that keeps every rule and arrives.

bench/liveness.py asks whether the decentralised rules arrive; this helper asks whether
*any* controller can. It looks for one joint trajectory of the whole team, piecewise
linear on K knots t_k = k/K over the horizon [0, 1] (each knot a multiple of the run's
steps: the members hold a constant command between knots, a command sequence of the
kinematic model x' = u that every run flies), with CasADi Opti and IPOPT:

    minimise    Σ_i Σ_k h |x_i(k+1) − x_i(k)|²/h²                 (energy; h = 1/K)
    subject to  x_i(0) = start_i
                |x_i(k+1) − x_i(k)| ≤ ρ_v r h                       (12), the speed limit r
                |x_i(k) − q(t_k)| ≤ ρ_c R                           (14), the ball of radius R
                |(1 − s) d_ij(k) + s d_ij(k+1)|² ≥ (ρ_γ γ)²         (13), s ∈ {0, 1/S, …}
                |x_i(K) − m_i| ≤ ρ_e e_max                          arrival: e_max = LQ + 0.05

(d_ij = x_i − x_j; ρ_v, ρ_c, ρ_e < 1 and ρ_γ > 1 are margins for the samples.) The answer
is then **checked exactly**, not on the samples: γ with the exact closest approach on the
piecewise-linear paths of :func:`team_control.numerics.evaluation.metrics.closest_approach`
(what metrics.json reports for every run), containment at the knots (x_i − q is linear on
a segment and q moves linearly, so |x_i − q|² is convex there and peaks at a knot), the
speed and the terminal errors on the knots themselves. A case is **witnessed** when a
checked answer exists: a safe flight that arrives is then possible, whatever the rule.
IPOPT is local: a case it does not witness is not proved unsolvable (the reason is
reported: infeasible, iteration or time limit, or an answer that failed the check).

Initial guesses, in order until one is checked: the team turned rigidly about the tube's
centre by the rotation that best maps the starts onto the targets (a guess that passes
the check as it is is the witness, no solve); the straight lines start → target; the
same lines bent sideways by a consistent circulation (each member's midpoint moved a
quarter turn about the centre); straight lines with noise. Each guess is solved first at
half of γ (a homotopy: the members' order is settled where there is room) and from that
answer at γ; an answer whose exact check finds γ broken between the samples is solved
again from there with REFINED_SUBSAMPLES samples per segment.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

KNOTS = 25
"""Knots over the horizon (500 steps: one knot every 20 steps)."""
SUBSAMPLES = 4
"""Samples of each segment for the pair rows (s = 0, 1/4, 1/2, 3/4)."""
REFINED_SUBSAMPLES = 16
"""Samples of the refining solve, run when the exact check finds γ broken between samples."""
GAMMA_MARGIN = 1.005
"""ρ_γ: the pair rows ask for 1.005 γ on the samples; the exact check asks for γ."""
SPEED_MARGIN = 0.995
CONTAIN_MARGIN = 0.999
ERROR_MARGIN = 0.99
MAX_ITER = 1500
MAX_SECONDS = 300.0
"""The CPU time one case's solves may take together (IPOPT's max_cpu_time: what is left)."""


@dataclasses.dataclass(frozen=True)
class Witness:
    """What the search found for one case."""

    found: bool
    status: str
    """'checked', or why not: IPOPT's return status or the failed check."""
    closest: float
    """Exact closest approach of the answer [plan units] (nan without an answer)."""
    error: float
    """Max terminal error of the answer [plan units]."""
    seconds: float
    guess: str
    """The initial guess that gave the answer reported."""
    energy: float
    """Σ ∫|u|² of the answer."""
    iterations: int
    """IPOPT's iterations for that guess (both homotopy stages)."""
    path: np.ndarray = dataclasses.field(repr=False, compare=False)
    """The knots (K + 1, m, n) of the answer reported [plan units]."""

    def as_dict(self) -> dict:
        """Return the JSON form (without the path)."""
        out = dataclasses.asdict(self)
        del out['path']
        return out


def _rotation_path(starts: np.ndarray, targets: np.ndarray, centres: np.ndarray
                   ) -> np.ndarray:
    """
    Return the team turned rigidly about the tube's centre, (K + 1, m, n).

    The rotation is the best one from the starts to the targets about the centre
    (scipy's Rotation.align_vectors, the Kabsch solution; in 2-D the angle
    atan2(Σ p × q, Σ p·q) about the plane's normal), taken at the share t of its angle at
    t (scipy's Slerp) while the team moves with the centre. A rotation about the centre
    keeps every distance and the ball, so only the chords between knots (and the speed)
    can break a rule: the exact check decides.
    """
    from scipy.spatial.transform import Rotation, Slerp

    m, n = starts.shape
    p = np.zeros((m, 3))
    q = np.zeros((m, 3))
    p[:, :n] = starts - centres[0]
    q[:, :n] = targets - centres[-1]
    if n == 2:
        angle = math.atan2(float(np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0])),
                           float(np.sum(p * q)))
        turn = Rotation.from_rotvec([0.0, 0.0, angle])
    else:
        turn = Rotation.align_vectors(q, p)[0]
    times = np.linspace(0.0, 1.0, KNOTS + 1)
    turns = Slerp([0.0, 1.0], Rotation.concatenate([Rotation.identity(), turn]))(times)
    out = np.stack([turns[k].apply(p)[:, :n] for k in range(KNOTS + 1)])
    return out + centres[:, None, :]


def _guesses(starts: np.ndarray, targets: np.ndarray, centres: np.ndarray,
             rng: np.random.Generator) -> list[tuple[str, np.ndarray]]:
    """Return the named initial guesses, each (K + 1, m, n)."""
    s = np.linspace(0.0, 1.0, KNOTS + 1)[:, None, None]
    line = (1.0 - s) * starts[None] + s * targets[None]
    bump = np.sin(math.pi * s)
    rel = line - centres[:, None, :]
    turn = np.zeros_like(rel)
    turn[..., 0], turn[..., 1] = -rel[..., 1], rel[..., 0]
    swirl = line + 0.6 * bump * turn
    noise = line + bump * rng.normal(0.0, 0.02, line.shape)
    rotation = _rotation_path(starts, targets, centres)
    return [('rotation', rotation), ('straight', line), ('circulation', swirl),
            ('noise', noise)]


def _check(x: np.ndarray, starts: np.ndarray, targets: np.ndarray, centres: np.ndarray,
           radius: float, speed: float, reach: float, gamma: float
           ) -> tuple[bool, str, float, float]:
    """Check a knot path (K + 1, m, n) exactly; (ok, why, closest, max terminal error)."""
    from team_control.numerics.core.trajectory import Trajectory
    from team_control.numerics.evaluation.metrics import closest_approach

    t = np.linspace(0.0, 1.0, KNOTS + 1)
    u = np.diff(x, axis=0) / np.diff(t)[:, None, None]
    names = tuple(f'uav{i + 1}' for i in range(x.shape[1]))
    closest = closest_approach(Trajectory(t, x, u, names))[0]
    error = float(np.linalg.norm(x[-1] - targets, axis=1).max())
    if not np.allclose(x[0], starts, atol=1e-12, rtol=0.0):
        return False, 'start moved', closest, error
    if closest < gamma:
        return False, f'gamma broken ({closest:.6f})', closest, error
    if float(np.linalg.norm(u, axis=2).max()) > speed:
        return False, 'speed limit broken', closest, error
    if float(np.linalg.norm(x - centres[:, None, :], axis=2).max()) > radius:
        return False, 'outside the tube', closest, error
    if error > reach:
        return False, 'does not arrive', closest, error
    return True, 'checked', closest, error


def witness(starts: np.ndarray, targets: np.ndarray, radius: float, move: np.ndarray,
            speed: float, reach: float, gamma: float, seed: int = 0) -> Witness:
    """
    Return a checked joint flight's summary for one case (module docstring), or why none.

    Parameters
    ----------
    starts, targets : ndarray, shape (m, n)
        Where the members start; where they must end (moved with the tube) [plan units].
    radius : float
        The tube's ball radius R [plan units].
    move : ndarray, shape (n,)
        How far the ball's centre moves over the horizon (linearly) [plan units].
    speed : float
        The speed limit r of the filtered runs [plan units per unit plan time].
    reach : float
        The largest terminal error allowed (the LQ's + 0.05) [plan units].
    gamma : float
        γ [plan units].
    seed : int
        The noise guess's seed.

    Returns
    -------
    Witness
        ``found`` when an answer passed the exact check.

    """
    import casadi as ca

    started = time.time()
    cpu = time.process_time()
    m, n = starts.shape
    h = 1.0 / KNOTS
    tk = np.linspace(0.0, 1.0, KNOTS + 1)
    centres = tk[:, None] * move[None, :]
    pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
    # selector: pair differences d_ij = x_i − x_j of the stacked (m n) positions
    select = np.zeros((len(pairs) * n, m * n))
    for p, (i, j) in enumerate(pairs):
        for a in range(n):
            select[p * n + a, i * n + a] = 1.0
            select[p * n + a, j * n + a] = -1.0
    sums = ca.DM(np.kron(np.eye(len(pairs)), np.ones((1, n))))
    member_sums = ca.DM(np.kron(np.eye(m), np.ones((1, n))))

    def problem(subsamples: int) -> tuple:
        """Return (opti, X, g2): the NLP with the pair rows on ``subsamples`` per segment."""
        opti = ca.Opti()
        X = opti.variable(m * n, KNOTS + 1)            # column k: every member at t_k
        g2 = opti.parameter()
        opti.subject_to(X[:, 0] == starts.ravel())
        U = (X[:, 1:] - X[:, :-1]) / h
        opti.subject_to(ca.vec(ca.mtimes(member_sums, U ** 2))
                        <= (SPEED_MARGIN * speed) ** 2)
        rel = X - ca.DM(np.tile(centres.T, (m, 1)))
        opti.subject_to(ca.vec(ca.mtimes(member_sums, rel[:, 1:] ** 2))
                        <= (CONTAIN_MARGIN * radius) ** 2)
        end = X[:, -1] - targets.ravel()
        opti.subject_to(ca.mtimes(member_sums, end ** 2) <= (ERROR_MARGIN * reach) ** 2)
        if pairs:
            D = ca.mtimes(ca.DM(select), X)
            for s in np.arange(subsamples) / subsamples:
                Ds = (1.0 - s) * D[:, :-1] + s * D[:, 1:] if s > 0 else D[:, 1:]
                opti.subject_to(ca.vec(ca.mtimes(sums, Ds ** 2)) >= g2)
        opti.minimize(h * ca.sumsqr(U))
        return opti, X, g2

    coarse = problem(SUBSAMPLES)
    fine: tuple | None = None
    rng = np.random.default_rng(seed)
    best: Witness | None = None
    guesses = _guesses(starts, targets, centres, rng)
    for name, guess in guesses:            # a guess that passes the check is a witness
        ok, why, closest, error = _check(guess, starts, targets, centres, radius, speed,
                                         reach, gamma)
        if ok:
            energy = float(h * np.sum((np.diff(guess, axis=0) / h) ** 2))
            return Witness(True, why, closest, error, time.time() - started,
                           f'{name} (as is)', energy, 0, guess)
    for name, guess in guesses:
        x0 = guess.reshape(KNOTS + 1, m * n).T
        x = guess
        ok, why, closest, error = _check(x, starts, targets, centres, radius, speed, reach,
                                         gamma)
        status = 'not solved'
        iterations = 0
        stages = [(coarse, 0.5), (coarse, GAMMA_MARGIN), (None, GAMMA_MARGIN)]
        for stage, fraction in stages:
            if stage is None:          # refine only an answer whose samples missed a dip
                if ok or not why.startswith('gamma broken') or status != 'solved':
                    break
                fine = fine or problem(REFINED_SUBSAMPLES)
                stage = fine
            opti, X, g2 = stage
            left = MAX_SECONDS - (time.process_time() - cpu)
            if left <= 1.0:
                status = 'time limit'
                break
            opti.solver('ipopt', {'print_time': False, 'expand': True},
                        {'print_level': 0, 'max_iter': MAX_ITER, 'tol': 1e-7,
                         'hessian_approximation': 'limited-memory', 'max_cpu_time': left,
                         'sb': 'yes'})
            opti.set_value(g2, (fraction * gamma) ** 2)
            opti.set_initial(X, x0)
            try:
                x0 = opti.solve().value(X)
                status = 'solved'
            except RuntimeError:
                status = str(opti.stats().get('return_status', 'failed'))
                x0 = opti.debug.value(X)
            iterations += int(opti.stats().get('iter_count', 0))
            x = np.asarray(x0).T.reshape(KNOTS + 1, m, n)
            ok, why, closest, error = _check(x, starts, targets, centres, radius, speed,
                                             reach, gamma)
        energy = float(h * np.sum((np.diff(x, axis=0) / h) ** 2))
        result = Witness(ok, why if status == 'solved' or ok else f'{status}; {why}',
                         closest, error, time.time() - started, name, energy, iterations, x)
        if ok:
            return result
        best = result
        if status == 'time limit':
            break
    assert best is not None
    return dataclasses.replace(best, seconds=time.time() - started)
