"""
The bench's scenario family: one seeded generic team for every member count m.

n = 3, 1 000 steps over [0, 1], ω = 0.1. The tube (the same for every m) has five
waypoint knots: the centre moves along a bent path, the shape rotates about a tilted
axis (non-diagonal Q at every knot) and stretches. Members have unequal β ~ U(3, 6)
and start inside the first ellipsoid; targets lie inside the last one. κ is random,
symmetric, with zero diagonal, scaled so that W(t) ⪰ 0 on the whole horizon:

    λ_max(L_κ) = 0.5 · min β / max_t λ_max(Q(t)),

where max_t λ_max(Q(t)) is the largest over the knots (λ_max is convex and Q(t) is
linear between knots), so β_i Q⁻¹(t) − L_κ ⊗ I ⪰ (min β / λ_max(Q) − λ_max(L_κ)) I ≻ 0.
"""

from __future__ import annotations

import numpy as np

from team_control.scenario import Horizon, Knot, Member, Scenario, WaypointTubeSpec

N_DIM = 3
STEPS = 1000
OMEGA = 0.1
SEED = 20240611


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about ``axis`` by ``angle`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def tube_knots(scale: float = 1.0) -> list[Knot]:
    """Five knots: moving, turning (rotating non-diagonal shapes), stretching."""
    times = [0.0, 0.25, 0.5, 0.75, 1.0]
    centres = [[0.0, 0.0, 0.0], [1.0, 0.3, 0.2], [1.8, 1.1, 0.5], [2.0, 2.1, 1.0],
               [2.8, 2.6, 1.6]]
    axes = [[0.6, 0.25, 0.15], [0.7, 0.3, 0.15], [0.9, 0.25, 0.2], [0.8, 0.35, 0.15],
            [0.6, 0.4, 0.25]]
    angles = [0.0, 0.5, 1.1, 1.7, 2.2]
    tilt = np.array([1.0, 0.4, 0.7])
    knots = []
    for t, c, semi, ang in zip(times, centres, axes, angles):
        R = _rotation(tilt, ang)
        Q = R @ np.diag(np.square(scale * np.asarray(semi))) @ R.T
        knots.append(Knot(float(t), np.array(c, dtype=float), 0.5 * (Q + Q.T)))
    return knots


def _inside(rng: np.random.Generator, centre: np.ndarray, Q: np.ndarray, count: int,
            radius: float) -> np.ndarray:
    """``count`` points q + Q^{1/2} z with |z| ≤ radius (uniform direction, random length)."""
    z = rng.normal(size=(count, N_DIM))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    z *= radius * rng.uniform(0.0, 1.0, size=(count, 1)) ** (1.0 / 3.0)
    vals, vecs = np.linalg.eigh(Q)
    root = vecs @ np.diag(np.sqrt(vals)) @ vecs.T
    return centre[None, :] + z @ root.T


def make_scenario(m: int, steps: int = STEPS, seed: int = SEED,
                  tube_scale: float = 1.0) -> Scenario:
    """
    Build the bench scenario with ``m`` members (deterministic for m, steps, seed).

    ``tube_scale`` multiplies every semi-axis of the tube (κ follows through the W ⪰ 0
    scaling); 1 is the bench's family.
    """
    rng = np.random.default_rng([seed, m])
    knots = tube_knots(tube_scale)
    betas = rng.uniform(3.0, 6.0, size=m)
    starts = _inside(rng, knots[0].center, knots[0].shape, m, 0.8)
    targets = _inside(rng, knots[-1].center, knots[-1].shape, m, 0.8)

    k = rng.uniform(0.0, 1.0, size=(m, m))
    k = 0.5 * (k + k.T)
    np.fill_diagonal(k, 0.0)
    L = np.diag(k.sum(axis=1)) - k
    lam_L = float(np.linalg.eigvalsh(L)[-1])
    lam_Q = max(float(np.linalg.eigvalsh(knot.shape)[-1]) for knot in knots)
    kappa = k * (0.5 * betas.min() / lam_Q / lam_L) if lam_L > 0 else k

    members = tuple(Member(f'uav{i + 1}', starts[i], targets[i], float(betas[i]))
                    for i in range(m))
    return Scenario(name=f'bench_m{m}', dimension=N_DIM, horizon=Horizon(0.0, 1.0, steps),
                    omega=OMEGA, min_separation=0.0, members=members, kappa=kappa,
                    ellipsoid=WaypointTubeSpec(tuple(knots)))
