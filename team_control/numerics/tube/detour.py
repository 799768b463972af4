"""
Centre paths around the obstacles: the initial guesses of mode constrained.

The constrained tube (tube_constrained.py) is a non-convex NLP. Started on the straight
line through an obstacle, its gradient does not say which way to go and IPOPT stalls.
This module computes, before IPOPT, collision-free paths q(t) for the tube's centre, one
per way around (left or right of each obstacle, over or under), and the caller solves
the NLP from each.

**Grown obstacles.** The centre of any admissible tube stays out of O(t) ⊕ B(r),
r = clearance + √ε, √ε the tube's smallest admissible semi-axis (Q ⪰ εI). For the
search each obstacle is replaced by an ellipsoid that contains O ⊕ B(r') (r' = r plus a
margin, :data:`GROW`): E(c, S) ⊕ B(r') ⊂ E(c, (1 + p) S + (1 + 1/p) r'² I) for every
p > 0 (the external approximation of a Minkowski sum of ellipsoids, Kurzhanski &
Vályi 1997); p = r'/√λ_max(S) makes it exact for a ball. A segment a + s(b − a) and
an ellipsoid E(c(t), G) moving linearly over the segment's time meet iff the whitened
relative segment z(s) = W(a − c(ta)) + s W((b − a) − (c(tb) − c(ta))), WᵀW = G⁻¹,
enters the unit ball: the minimum of a quadratic in s — exact.

**Roadmap** (networkx). Nodes: the start q0, the target centre m_f, and points around
every static grown obstacle (in its whitened frame: a polygon circumscribing the unit
circle in 2-D, the vertices and face centres of an icosahedron scaled to contain the
unit sphere's nearby part in 3-D — both pushed out by :data:`RING`); edges: every pair
of nodes whose segment meets no static grown obstacle (a visibility graph). In 2-D
this is the classical visibility graph of the circumscribing polygons; in 3-D a
roadmap on the obstacles' shells.

**Ways around.** Dijkstra from q0 and from m_f give d(q0, v) + d(v, m_f) through every
node v. For each obstacle near the straight line (the :data:`CLASSES_PER` closest) and
each side of it (2 in 2-D: ±u, u ⊥ m_f − q0; 4 in 3-D: ±u₁, ±u₂), the shortest path via
one of that obstacle's nodes on that side is a candidate; candidates are told apart by
their *signature* — the side on which they cross the plane through each such obstacle
normal to m_f − q0 — and returned shortest first (at most :data:`MAX_PATHS`, those at
most :data:`LONGER` times the shortest).

**Timing** (path–velocity decomposition). A spatial path avoids the static obstacles
at every t. Moving obstacles are avoided by choosing s(t), the arclength at the nodes
τ_j: dynamic programming over s_i = i·L/M at the nodes, non-decreasing, at most
``speed`` per unit time (no timing when the path is longer than speed·(θ − t0)),
minimising Σ (Δs)²/h (constant speed when nothing is in the
way), never at a point inside a moving grown obstacle (grown again by how far it and
the centre move in half an interval, so the segments between nodes are clear too, up
to the s-grid). A path with no timing is retried with the moving obstacles' swept
positions as static obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import networkx as nx
import numpy as np

from team_control.scenario import Obstacle

GROW = 0.1
"""Relative margin of the search's growth: r' = (1 + GROW)·(clearance + √ε) + GROW·√ε."""
RING = 1.05
"""The roadmap's nodes lie this far out (in the whitened frame) of each grown obstacle."""
SIDES_2D = 24
"""Vertices of the polygon around each obstacle in 2-D."""
CLASSES_PER = 3
"""Obstacles (closest to the straight line first) whose sides make the ways around."""
MAX_PATHS = 4
"""At most this many ways around are returned."""
LONGER = 1.25
"""Ways around longer than this times the shortest are dropped."""
ARC_POINTS = 240
"""Arclength grid of the timing search."""
SWEPT_SNAPSHOTS = 9
"""Positions of a moving obstacle taken as static ones when no timing avoids it."""


@dataclass(frozen=True)
class Grown:
    """An obstacle grown for the centre: E(c + w(t − t0), G) ⊇ O(t) ⊕ B(r)."""

    name: str
    center: np.ndarray
    velocity: np.ndarray
    G: np.ndarray
    W: np.ndarray
    """Whitening: |W(x − c)| ≤ 1 iff x ∈ E(c, G) (W = L⁻¹, G = LLᵀ)."""
    L: np.ndarray
    moving: bool

    def center_at(self, t: np.ndarray, t0: float) -> np.ndarray:
        """Centre at times t (T, n)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        result: np.ndarray = self.center[None] + (t - t0)[:, None] * self.velocity[None]
        return result


def grow(obstacle: Obstacle, r: float) -> Grown:
    """
    Return the ellipsoid containing ``obstacle`` ⊕ B(r) (module docstring, exact for a ball).

    Parameters
    ----------
    obstacle : Obstacle
        An obstacle E(c, S) (centre (n,), matrix S (n, n), velocity (n,)) [plan units,
        plan units per plan time].
    r : float
        The growth radius [plan units]; r ≤ 0 keeps S.

    Returns
    -------
    Grown
        E(c, G) with G = (1 + p) S + (1 + 1/p) r² I, p = r/√λ_max(S), its whitening
        W and Cholesky factor L (n, n), moving while its velocity is not zero.

    """
    S = obstacle.matrix
    n = S.shape[0]
    if r > 0:
        p = r / math.sqrt(float(np.linalg.eigvalsh(S)[-1]))
        G = (1 + p) * S + (1 + 1 / p) * r * r * np.eye(n)
    else:
        G = S.copy()
    L = np.linalg.cholesky(0.5 * (G + G.T))
    return Grown(obstacle.name, np.asarray(obstacle.center, dtype=float),
                 np.asarray(obstacle.velocity, dtype=float), G, np.linalg.inv(L), L,
                 bool(np.any(obstacle.velocity)))


def segments_clear(a: np.ndarray, b: np.ndarray, obstacles: list[Grown],
                   ta: np.ndarray | float = 0.0, tb: np.ndarray | float = 0.0,
                   t0: float = 0.0) -> np.ndarray:
    """
    Return, per segment a_k → b_k (K, n) flown from ta to tb, whether it meets no obstacle.

    Exact for linear motion of both (module docstring); static obstacles ignore the times.

    Parameters
    ----------
    a, b : ndarray, shape (K, n) or (n,)
        The segments' ends [plan units].
    obstacles : list of Grown
        The grown obstacles, each moving at its velocity from its centre at ``t0``.
    ta, tb : float or ndarray, shape (K,), optional
        The times at a and at b [plan time], broadcast to K.
    t0 : float, optional
        The time of the obstacles' centres [plan time].

    Returns
    -------
    ndarray of bool, shape (K,)
        True where the segment stays strictly outside every obstacle.

    """
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    ok = np.ones(len(a), dtype=bool)
    ta_, tb_ = np.broadcast_to(ta, len(a)), np.broadcast_to(tb, len(a))
    for o in obstacles:
        ca_ = o.center[None] + (ta_ - t0)[:, None] * o.velocity[None]
        cb_ = o.center[None] + (tb_ - t0)[:, None] * o.velocity[None]
        z0 = (a - ca_) @ o.W.T
        dz = ((b - a) - (cb_ - ca_)) @ o.W.T
        qa = np.einsum('ki,ki->k', dz, dz)
        s = np.clip(-np.einsum('ki,ki->k', z0, dz) / np.where(qa > 0, qa, 1.0), 0.0, 1.0)
        z = z0 + s[:, None] * dz
        ok &= np.einsum('ki,ki->k', z, z) > 1.0
    return ok


def _shell(o: Grown, n: int) -> np.ndarray:
    """Roadmap nodes around a grown obstacle (its whitened frame pushed out by RING)."""
    if n == 2:
        k = np.arange(SIDES_2D) * 2 * np.pi / SIDES_2D
        unit = np.stack([np.cos(k), np.sin(k)], axis=1) / math.cos(math.pi / SIDES_2D)
    else:
        g = (1 + math.sqrt(5)) / 2
        ico = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
                        [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]],
                       dtype=float)
        ico /= np.linalg.norm(ico, axis=1)[:, None]
        faces = [(i, j, k) for i in range(12) for j in range(i + 1, 12) for k in range(j + 1, 12)
                 if all(abs(np.dot(ico[x], ico[y]) - 1 / math.sqrt(5)) < 1e-6
                        for x, y in ((i, j), (j, k), (i, k)))]
        cent = np.array([ico[list(f)].mean(axis=0) for f in faces])
        cent /= np.linalg.norm(cent, axis=1)[:, None]
        mids = np.array([(ico[i] + ico[j]) / 2 for i in range(12) for j in range(i + 1, 12)
                         if abs(np.dot(ico[i], ico[j]) - 1 / math.sqrt(5)) < 1e-6])
        mids /= np.linalg.norm(mids, axis=1)[:, None]
        # 62 directions; every point of the unit sphere is within 0.37 rad of one: at
        # radius 1/cos(0.37) the polytope they span contains the sphere's near part
        unit = np.concatenate([ico, cent, mids]) / math.cos(0.37)
    result: np.ndarray = o.center[None] + RING * unit @ o.L.T
    return result


def _frame(q0: np.ndarray, qf: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Return the unit direction e of q0 → qf and unit normals spanning its complement."""
    n = len(q0)
    e = qf - q0
    e = e / np.linalg.norm(e) if np.linalg.norm(e) > 0 else np.eye(n)[0]
    basis = [np.eye(n)[k] for k in np.argsort(np.abs(e))]
    normals: list[np.ndarray] = []
    for b in basis:
        v = b - e * np.dot(b, e) - sum((np.dot(b, u) * u for u in normals), np.zeros(n))
        if np.linalg.norm(v) > 1e-9 and len(normals) < n - 1:
            normals.append(v / np.linalg.norm(v))
    if n == 2:
        normals = [np.array([-e[1], e[0]])]
    return e, normals


def side_of(points: np.ndarray, c: np.ndarray, normals: list[np.ndarray]) -> np.ndarray:
    """
    Side index of points about the line through c along e: 2 sides in 2-D, 4 in 3-D.

    Parameters
    ----------
    points : ndarray, shape (P, n)
        The points [plan units].
    c : ndarray, shape (n,)
        A point on the line (an obstacle's centre).
    normals : list of ndarray, shape (n,)
        Unit normals to e: one in 2-D, two in 3-D.

    Returns
    -------
    ndarray of int, shape (P,)
        2-D: 0 where the offset from c has a non-negative component along the normal, else
        1. 3-D: the quarter of the normals' plane the offset lies in, 0, 1, 2, 3 centred on
        +normals[0], +normals[1], −normals[0], −normals[1].

    """
    d = points - c[None]
    if len(normals) == 1:
        two: np.ndarray = (d @ normals[0] < 0).astype(int)
        return two
    x, y = d @ normals[0], d @ normals[1]
    angle = np.mod(np.arctan2(y, x) + np.pi / 4, 2 * np.pi)
    four: np.ndarray = np.floor(angle / (np.pi / 2)).astype(int) % 4
    return four


def signature(path: np.ndarray, centers: list[np.ndarray], e: np.ndarray,
              normals: list[np.ndarray]) -> tuple[int, ...]:
    """
    Side on which ``path`` (P, n) first crosses the plane through each centre normal to e.

    Parameters
    ----------
    path : ndarray, shape (P, n)
        A polyline [plan units].
    centers : list of ndarray, shape (n,)
        The centres of the obstacles that tell the ways apart.
    e : ndarray, shape (n,)
        The unit direction of q0 → m_f.
    normals : list of ndarray, shape (n,)
        Unit normals spanning the complement of e (:func:`side_of`).

    Returns
    -------
    tuple of int
        One :func:`side_of` index per centre, −1 where the path does not cross that plane
        (in the direction of e).

    """
    out = []
    for c in centers:
        h = (path - c[None]) @ e
        k = np.nonzero((h[:-1] < 0) & (h[1:] >= 0))[0]
        if len(k) == 0:
            out.append(-1)
            continue
        j = int(k[0])
        s = -h[j] / (h[j + 1] - h[j])
        x = path[j] + s * (path[j + 1] - path[j])
        out.append(int(side_of(x[None], c, normals)[0]))
    return tuple(out)


def spatial_paths(q0: np.ndarray, qf: np.ndarray, grown: list[Grown],
                  t0: float) -> list[np.ndarray]:
    """
    Return collision-free polylines q0 → qf around the static ``grown`` obstacles.

    Several ways around (module docstring), shortest first; [] when the roadmap finds none.

    Parameters
    ----------
    q0 : ndarray, shape (n,)
        The start [plan units].
    qf : ndarray, shape (n,)
        The end (the target centre m_f) [plan units].
    grown : list of Grown
        The grown obstacles; the moving ones are ignored here.
    t0 : float
        The start time [plan time] (unused by the static search).

    Returns
    -------
    list of ndarray, shape (P, n)
        At most :data:`MAX_PATHS` polylines from q0 to qf, each no longer than
        :data:`LONGER` times the first; [q0, qf] itself when the straight line is clear.

    """
    n = len(q0)
    static = [o for o in grown if not o.moving]
    if not static or bool(segments_clear(q0, qf, static)[0]):
        return [np.stack([q0, qf])]
    shells = [_shell(o, n) for o in static]
    owner = np.concatenate([np.full(len(s), k) for k, s in enumerate(shells)])
    nodes = np.concatenate([q0[None], qf[None], *shells])
    # drop shell points inside another grown obstacle
    inside = np.zeros(len(nodes), dtype=bool)
    for o in static:
        z = (nodes - o.center[None]) @ o.W.T
        inside |= np.einsum('ki,ki->k', z, z) <= 1.0
    keep = ~inside
    keep[:2] = True
    index = np.nonzero(keep)[0]
    pts = nodes[index]
    own = np.concatenate([[-1, -1], owner])[index]
    i, j = np.triu_indices(len(pts), 1)
    ok = segments_clear(pts[i], pts[j], static)
    graph = nx.Graph()
    graph.add_nodes_from(range(len(pts)))
    lengths = np.linalg.norm(pts[i] - pts[j], axis=1)
    graph.add_weighted_edges_from(zip(i[ok].tolist(), j[ok].tolist(), lengths[ok].tolist()))
    if not nx.has_path(graph, 0, 1):
        return []
    d0, p0 = nx.single_source_dijkstra(graph, 0)
    d1, p1 = nx.single_source_dijkstra(graph, 1)
    e, normals = _frame(q0, qf)
    # obstacles nearest the straight segment make the ways around
    s = np.clip([(o.center - q0) @ e / max(np.linalg.norm(qf - q0), 1e-300) for o in static],
                0, 1)
    near = [np.linalg.norm(o.center - (q0 + sk * (qf - q0))) for o, sk in zip(static, s)]
    chosen = list(np.argsort(near)[:CLASSES_PER])
    centers = [static[k].center for k in chosen]
    best = [0] + p0[1][1:] if 1 in p0 else []
    candidates: dict[tuple[int, ...], tuple[float, list[int]]] = {}

    def offer(route: list[int]) -> None:
        poly = pts[route]
        key = signature(poly, centers, e, normals)
        length = float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))
        if key not in candidates or length < candidates[key][0]:
            candidates[key] = (length, route)

    offer(best)
    for k in chosen:
        members = [int(v) for v in np.nonzero(own == k)[0] if v in d0 and v in d1]
        if not members:
            continue
        sides = side_of(pts[members], static[k].center, normals)
        for side in np.unique(sides):
            group = [v for v, sd in zip(members, sides) if sd == side]
            v = min(group, key=lambda x: d0[x] + d1[x])
            offer(p0[v] + p1[v][::-1][1:])
    ranked = sorted(candidates.values(), key=lambda item: item[0])
    shortest = ranked[0][0]
    return [pts[route] for length, route in ranked[:MAX_PATHS] if length <= LONGER * shortest]


def timing(path: np.ndarray, node_t: np.ndarray, moving: list[Grown], speed: float,
           t0: float) -> np.ndarray | None:
    """
    Return the centres q(τ_j) (N + 1, n) along ``path`` avoiding ``moving``, or None.

    Path–velocity decomposition by dynamic programming (module docstring).

    Parameters
    ----------
    path : ndarray, shape (P, n)
        The spatial polyline [plan units].
    node_t : ndarray, shape (N + 1,)
        The node times τ_j [plan time], increasing.
    moving : list of Grown
        The moving grown obstacles to avoid.
    speed : float
        The centre's largest speed [plan units per plan time].
    t0 : float
        The time of the obstacles' centres [plan time].

    Returns
    -------
    ndarray, shape (N + 1, n), or None
        The centre at each node [plan units] (constant speed when nothing moves); None when
        the path is longer than speed · (τ_N − τ_0) or no timing avoids the obstacles.

    """
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(cum[-1])

    def point(s: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(cum, s, side='right') - 1, 0, len(seg) - 1)
        frac = np.where(seg[k] > 0, (s - cum[k]) / np.where(seg[k] > 0, seg[k], 1.0), 0.0)
        result: np.ndarray = path[k] + frac[:, None] * (path[k + 1] - path[k])
        return result

    N = len(node_t) - 1
    if total <= 0:
        return np.repeat(path[:1], N + 1, axis=0)
    if total > speed * (node_t[-1] - node_t[0]):
        return None
    speed = min(speed, 4.0 * total / (node_t[-1] - node_t[0]))
    if not moving:
        s = total * (node_t - node_t[0]) / (node_t[-1] - node_t[0])
        return point(s)
    M = ARC_POINTS
    s_grid = np.linspace(0.0, total, M + 1)
    xs = point(s_grid)
    h = np.diff(node_t)
    free = np.ones((N + 1, M + 1), dtype=bool)
    for o in moving:
        c = o.center_at(node_t, t0)                       # (N + 1, n)
        step = 0.5 * float(np.max(h)) * (np.linalg.norm(o.velocity) + speed) + total / M
        # a point within `step` of E(c, G) is inside E(c, G') with G' grown by `step`
        p = step / math.sqrt(float(np.linalg.eigvalsh(o.G)[-1]))
        Wg = np.linalg.inv(np.linalg.cholesky((1 + p) * o.G + (1 + 1 / p) * step ** 2
                                              * np.eye(len(o.center))))
        z = (xs[None, :, :] - c[:, None, :]) @ Wg.T
        free &= np.einsum('tki,tki->tk', z, z) > 1.0
    if not free[0, 0] or not free[-1, -1]:
        return None
    ds = total / M
    cost = np.full(M + 1, np.inf)
    cost[0] = 0.0
    back = np.zeros((N + 1, M + 1), dtype=int)
    for j in range(N):
        reach = min(M, int(math.floor(speed * h[j] / ds)))
        best = np.full(M + 1, np.inf)
        arg = np.zeros(M + 1, dtype=int)
        for k in range(reach + 1):
            cand = np.full(M + 1, np.inf)
            cand[k:] = cost[:M + 1 - k] + (k * ds) ** 2 / h[j]
            better = cand < best
            best[better] = cand[better]
            arg[better] = k
        best[~free[j + 1]] = np.inf
        cost = best
        back[j + 1] = arg
    if not np.isfinite(cost[M]):
        return None
    idx = np.zeros(N + 1, dtype=int)
    idx[N] = M
    for j in range(N, 0, -1):
        idx[j - 1] = idx[j] - back[j, idx[j]]
    return point(s_grid[idx])


def centre_guesses(q0: np.ndarray, qf: np.ndarray, obstacles: tuple[Obstacle, ...],
                   radius: float, node_t: np.ndarray, speed: float, t0: float,
                   roomy: float = 0.0) -> list[np.ndarray]:
    """
    Return centre paths q(τ_j) (N + 1, n) clear of every obstacle grown by its clearance + radius.

    ``radius`` is the tube's smallest admissible semi-axis √ε; the growth gets the
    :data:`GROW` margin. Shortest way around first; [] when no path is found. With
    ``roomy`` > radius (the radius of the smallest ball the size bounds allow) the ways
    that leave that much room are searched first, and taken when there are any.

    Parameters
    ----------
    q0 : ndarray, shape (n,)
        The tube's centre at t0 [plan units].
    qf : ndarray, shape (n,)
        The target centre m_f [plan units].
    obstacles : tuple of Obstacle
        The scenario's obstacles (static and moving).
    radius : float
        √ε [plan units].
    node_t : ndarray, shape (N + 1,)
        The node times τ_j [plan time].
    speed : float
        The centre's largest speed [plan units per plan time].
    t0 : float
        The time the obstacles' centres refer to [plan time].
    roomy : float, optional
        The radius of the smallest ball the size bounds allow [plan units]; 0: none.

    Returns
    -------
    list of ndarray, shape (N + 1, n)
        The centre paths at the nodes [plan units], shortest way first.

    """
    if roomy > radius:
        out = _centre_guesses(q0, qf, obstacles, roomy, node_t, speed, t0)
        if out:
            return out
    return _centre_guesses(q0, qf, obstacles, radius, node_t, speed, t0)


def grown_for_centre(obstacles: tuple[Obstacle, ...], radius: float) -> list[Grown]:
    """
    Return the obstacles grown by clearance + ``radius`` with the :data:`GROW` margin.

    Parameters
    ----------
    obstacles : tuple of Obstacle
        The scenario's obstacles.
    radius : float
        √ε [plan units].

    Returns
    -------
    list of Grown
        One per obstacle, grown by r' = (1 + GROW)(clearance + radius) + GROW · radius.

    """
    r = [(1 + GROW) * (o.clearance + radius) + GROW * radius for o in obstacles]
    return [grow(o, rk) for o, rk in zip(obstacles, r)]


def path_clear(q: np.ndarray, node_t: np.ndarray, obstacles: tuple[Obstacle, ...],
               radius: float, t0: float) -> bool:
    """
    Return whether the centre path q(τ_j) (N + 1, n), flown node to node, meets no obstacle.

    The obstacles are grown as for :func:`centre_guesses`; exact for linear motion of
    both along every segment (:func:`segments_clear`).

    Parameters
    ----------
    q : ndarray, shape (N + 1, n)
        The centre at the nodes [plan units].
    node_t : ndarray, shape (N + 1,)
        The node times τ_j [plan time].
    obstacles : tuple of Obstacle
        The scenario's obstacles.
    radius : float
        √ε [plan units].
    t0 : float
        The time the obstacles' centres refer to [plan time].

    Returns
    -------
    bool
        True when every segment q_j → q_{j+1} stays outside every grown obstacle.

    """
    grown = grown_for_centre(obstacles, radius)
    return bool(np.all(segments_clear(q[:-1], q[1:], grown, node_t[:-1], node_t[1:], t0)))


def _centre_guesses(q0: np.ndarray, qf: np.ndarray, obstacles: tuple[Obstacle, ...],
                    radius: float, node_t: np.ndarray, speed: float,
                    t0: float) -> list[np.ndarray]:
    grown = grown_for_centre(obstacles, radius)
    moving = [g for g in grown if g.moving]
    out: list[np.ndarray] = []
    for path in spatial_paths(q0, qf, grown, t0):
        q = timing(path, node_t, moving, speed, t0)
        if q is not None:
            out.append(q)
    if out or not moving:
        return out
    # no timing: take the moving obstacles' swept positions as static ones
    times = np.linspace(node_t[0], node_t[-1], SWEPT_SNAPSHOTS)
    swept = [g for g in grown if not g.moving]
    for g in moving:
        for c in g.center_at(times, t0):
            swept.append(Grown(g.name, c, np.zeros_like(c), g.G, g.W, g.L, False))
    for path in spatial_paths(q0, qf, swept, t0):
        q = timing(path, node_t, [], speed, t0)
        if q is not None:
            out.append(q)
    return out
