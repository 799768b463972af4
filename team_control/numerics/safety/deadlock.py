"""
The roundabout rule: the aim of a member whose neighbours block it (docs/safety.md §1.1).

The safety filter (numerics/safety/filter.py) chooses member i's command as the admissible
command closest to an aim a (the right-hand aim ū_i + ½ R ū_i of ``deadlock: right_hand``
on a step where ū_i is not admissible). In a stationary tube a symmetric jam makes that
choice u = 0 for good: every pair row of the jam is active at u = 0 (b_ij = 0, the
neighbours at γ), the rows' cone

    C_i = {u : n_jᵀ u ≤ 0 for every active row j},   n_j = (x_j − x_i)/|x_j − x_i|,

is what is left near u = 0, and a lies in its polar cone C_i° = cone{n_j}, so the
projection of a onto the admissible set is 0. ``deadlock: roundabout`` keeps the
right-hand aim and adds, from the first solution u* of the step, a second solve with a
**circulation** aim when the neighbours block the member:

    loss = 1 − max(0, u*ᵀâ) / min(|a|, r_i)            (the share of the aim lost)
    w    = clip((loss − LOSS_START) / (LOSS_FULL − LOSS_START), 0, 1)
    aim  = (1 − w) a + w r_i t̂                         (only if a pair row is active at u*)

where t̂ is the consistent circulation of the active rows,

    t = Σ_j τ(n_j),   τ(n) = n × z / |n × z| (2-D: R n = (n_y, −n_x), a quarter turn
                      clockwise), or n × x / |n × x| where |n × z| < ALIGNED,

every member turning the same way (clockwise about z, keeping its neighbours on its left,
as the right-hand rule does) about its local centre, and t̂ = t/|t|. If that solve still
leaves the member frozen (|u| < FROZEN r_i) with w = 1, a third solve aims at r_i e,
e ∈ C_i an edge of the cone (:func:`edge`): the clockwise-most active neighbour's
direction turned a quarter clockwise in the first coordinate plane where the neighbours'
projections lie in a closed half-plane, else the retreat −Σ n_j / |Σ n_j|. Last, on plain
rows, :func:`off_contacts` takes out the QP's rounding into a contact (b_j ≈ 0), which the
final scaling into the star-shaped set would turn into λ = 0 (a slide along a neighbour
at γ stopped dead). Only the aim changes, and u by 10⁻⁹ of its size before that same
scaling, never the constraints: every guarantee of the filter holds as before.

Everything is computed from what the member holds on the step (its LQ command, its first
solution, its own pair rows A u ≤ b — row j is −2h d_ijᵀ, so n_j = A_j/|A_j| — and, for
robust or lead-point rows, their c|u| terms), with the same floating-point operations in
every process: a lockstep flight is still ``simulate`` bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

LOSS_START = 0.5
"""Share of the aim lost below which the member is not blocked (no second solve)."""
LOSS_FULL = 0.9
"""Share of the aim lost from which the circulation is the whole aim (w = 1)."""
LQ_FLOOR = 0.02
"""The rule acts only when |ū_i| > LQ_FLOOR r_i (the stall threshold of
numerics/evaluation/stall.py: a member whose LQ command is slower is not held up by the filter)."""
FROZEN = 1e-3
"""A solution slower than FROZEN r_i is frozen: the edge of the cone is tried (w = 1)."""
ACTIVE_TOL = 1e-9
"""A pair row is active at u* when A_j u* + c_j|u*| ≥ b_j − ACTIVE_TOL (|A_j| r_i + |b_j|)."""
ALIGNED = 0.9
"""|n × z| below which a neighbour counts as above or below (its tangent is about x)."""
HALF_TURN_TOL = 1e-9
"""Angular slack (rad) of the closed half-plane test of :func:`plane_edge`."""
CONTACT_ROOM = 1e-9
"""The overshoot (relative) :func:`off_contacts` takes for rounding, and how far (× |u|)
it moves a slide off the contact, away from it."""
_PLANES = ((0, 1), (1, 2), (2, 0))
"""The coordinate planes of :func:`edge`: xy (about z), yz (about x), zx (about y)."""


def tangent(n: np.ndarray) -> np.ndarray:
    """
    Return the unit circulation direction τ(n) about a unit neighbour direction n.

    2-D: R n = (n_y, −n_x), n turned a quarter clockwise. 3-D: n × z / |n × z| (the same
    in the plane z = 0), or n × x / |n × x| for a neighbour within arccos(ALIGNED) of
    the vertical (|n × z| < ALIGNED), where n × z vanishes.

    Parameters
    ----------
    n : ndarray, shape (2,) or (3,)
        A unit neighbour direction (dimensionless; the plan's axes).

    Returns
    -------
    ndarray, same shape as ``n``
        The unit tangent τ(n), orthogonal to n.

    """
    if len(n) == 2:
        return np.array([n[1], -n[0]])
    t = np.array([n[1], -n[0], 0.0])            # n × z
    size = math.sqrt(float(t @ t))
    if size < ALIGNED:
        t = np.array([0.0, n[2], -n[1]])        # n × x
        size = math.sqrt(float(t @ t))
    return t / size


def circulation(directions: np.ndarray) -> np.ndarray | None:
    """
    Return t̂ = Σ_j τ(n_j) / |Σ_j τ(n_j)| of unit directions (k, n); None if Σ = 0.

    Parameters
    ----------
    directions : ndarray, shape (k, n), n = 2 or 3
        Unit neighbour directions n_j (dimensionless).

    Returns
    -------
    ndarray, shape (n,), or None
        The unit circulation t̂ (:func:`tangent` summed); None when |Σ_j τ(n_j)| ≤ 1e-9 k.

    """
    total = np.zeros(directions.shape[1])
    for n in directions:
        total += tangent(n)
    size = math.sqrt(float(total @ total))
    if size <= 1e-9 * len(directions):
        return None
    return total / size


def plane_edge(points: list[tuple[float, float]]) -> tuple[float, float] | None:
    """
    Return e with p_jᵀe ≤ 0 for every nonzero plane vector p_j, e ≠ 0; None if none is found.

    If the p_j lie in a closed half-plane (the largest angular gap between consecutive
    directions is at least π), let p_a be the direction that follows the largest gap
    going anticlockwise (the clockwise-most of the sector they span, of width ≤ π). Then
    e = p̂_a turned a quarter clockwise makes an angle in [π/2, 3π/2] with every p_j:
    p_jᵀe ≤ 0.

    Parameters
    ----------
    points : list of (float, float), length ≥ 1
        The nonzero plane vectors p_j (any length; only their directions count).

    Returns
    -------
    (float, float) or None
        The unit e = (sin a, −cos a), a the angle of p_a; None when the largest angular gap
        is below π − HALF_TURN_TOL (no closed half-plane holds the p_j).

    """
    angles = sorted(math.atan2(y, x) for x, y in points)
    k = len(angles)
    if k == 1:
        a = angles[0]
    else:
        gaps = [(angles[(j + 1) % k] - angles[j]) % (2.0 * math.pi) for j in range(k)]
        best = max(range(k), key=lambda j: (gaps[j], -j))
        if gaps[best] < math.pi - HALF_TURN_TOL:
            return None
        a = angles[(best + 1) % k]
    return math.sin(a), -math.cos(a)


def edge(directions: np.ndarray) -> np.ndarray | None:
    """
    Return a unit e ≠ 0 in the cone C = {u : n_jᵀu ≤ 0} (or, last, outside its polar).

    In the first coordinate plane (2-D: the plane; 3-D: xy, yz, zx) where the nonzero
    projections p_j of the n_j lie in a closed half-plane: e of :func:`plane_edge` in that
    plane, so n_jᵀe = p_jᵀe ≤ 0 (e has no component off the plane). Else the retreat
    −Σ n_j: when the n_j lie in an open half-space (C has an interior), Σ μ_j n_j = 0 has
    no solution μ > 0, so −Σ n_j is not in cone{n_j} = C° and its projection onto C is
    not 0. None when Σ n_j = 0 as well (e.g. three neighbours 120° apart: C = {0}).

    Parameters
    ----------
    directions : ndarray, shape (k, n), n = 2 or 3
        Unit neighbour directions n_j (dimensionless).

    Returns
    -------
    ndarray, shape (n,), or None
        The unit edge e; None when no plane has one and |Σ n_j| ≤ 1e-9 k.

    """
    n = directions.shape[1]
    for a, b in _PLANES[:1] if n == 2 else _PLANES:
        points = [(float(d[a]), float(d[b])) for d in directions
                  if d[a] * d[a] + d[b] * d[b] > 1e-18]
        if not points:
            continue
        found = plane_edge(points)
        if found is not None:
            out = np.zeros(n)
            out[a], out[b] = found
            return out
    total = -directions.sum(axis=0)
    size = math.sqrt(float(total @ total))
    return total / size if size > 1e-9 * len(directions) else None


def active_directions(A: np.ndarray, b: np.ndarray, c: np.ndarray | None, u: np.ndarray,
                      r: float) -> np.ndarray:
    """
    Return the unit neighbour directions n_j = A_j / |A_j| of the rows active at ``u``, (k, n).

    Row j (A_j u + c_j|u| ≤ b_j; c None: plain rows) is active when
    A_j u + c_j |u| ≥ b_j − ACTIVE_TOL (|A_j| r + |b_j|).

    Parameters
    ----------
    A : ndarray, shape (k, n)
        The member's pair rows (plain rows: row j = −2h d_ijᵀ) [plan units × plan time].
    b : ndarray, shape (k,)
        Their right-hand sides (plain rows: α b_ij / 2) [plan units²].
    c : ndarray, shape (k,), or None
        The robust or lead-point rows' c_j [plan units × plan time]; None: plain rows.
    u : ndarray, shape (n,)
        The solution u* [plan units per unit plan time].
    r : float
        The member's speed limit r_i [plan units per unit plan time].

    Returns
    -------
    ndarray, shape (k', n), k' ≤ k
        The unit directions n_j (dimensionless) of the active rows with A_j ≠ 0, in row
        order.

    """
    lhs = A @ u
    if c is not None:
        lhs = lhs + c * math.sqrt(float(u @ u))
    norms = np.sqrt((A * A).sum(axis=1))
    active = (lhs >= b - ACTIVE_TOL * (norms * r + np.abs(b))) & (norms > 0.0)
    out: np.ndarray = A[active] / norms[active, None]
    return out


def circulation_aims(aim: np.ndarray, u_lq: np.ndarray, u: np.ndarray, A: np.ndarray,
                     b: np.ndarray, c: np.ndarray | None, r: float) -> list[np.ndarray]:
    """
    Return the aims of the further solves of a blocked member, in order (none: not blocked).

    ``aim`` a is what the first solve aimed at, ``u_lq`` ū_i, ``u`` its solution u*, ``A``,
    ``b``, ``c`` the member's pair rows (A u + c|u| ≤ b), ``r`` its speed limit r_i. Empty
    unless n ≥ 2, |ū_i| > LQ_FLOOR r_i, loss > LOSS_START and some pair row is active at u*;
    else [(1 − w) a + w r_i t̂] (see the module docstring), followed, when w = 1, by
    r_i e with e the cone's edge (:func:`edge`), the solve to take if the first leaves the
    member frozen (:func:`frozen`).

    Parameters
    ----------
    aim : ndarray, shape (n,)
        a, the first solve's aim [plan units per unit plan time].
    u_lq : ndarray, shape (n,)
        ū_i, the LQ command [plan units per unit plan time].
    u : ndarray, shape (n,)
        u*, the first solve's solution [plan units per unit plan time].
    A : ndarray, shape (k, n)
        The member's pair rows (plain rows: row j = −2h d_ijᵀ) [plan units × plan time].
    b : ndarray, shape (k,)
        Their right-hand sides (plain rows: α b_ij / 2) [plan units²].
    c : ndarray, shape (k,), or None
        The robust or lead-point rows' c_j (None: plain rows).
    r : float
        r_i, the member's speed limit [plan units per unit plan time].

    Returns
    -------
    list of ndarray, each shape (n,), length 0 to 2
        The circulation aim (if t̂ exists), then r_i e when w = 1 and e exists [plan units
        per unit plan time].

    """
    if len(u_lq) < 2 or not len(b):
        return []
    if not math.sqrt(float(u_lq @ u_lq)) > LQ_FLOOR * r:
        return []
    size = math.sqrt(float(aim @ aim))
    if not size > 0.0:
        return []
    loss = 1.0 - max(0.0, float(u @ aim) / size) / min(size, r)
    if not loss > LOSS_START:
        return []
    directions = active_directions(A, b, c, u, r)
    if not len(directions):
        return []
    w = min(1.0, (loss - LOSS_START) / (LOSS_FULL - LOSS_START))
    out = []
    t = circulation(directions)
    if t is not None:
        out.append((1.0 - w) * aim + (w * r) * t)
    if w == 1.0:
        e = edge(directions)
        if e is not None:
            out.append(r * e)
    return out


def off_contacts(u: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """
    Return u with its rounding into the contacts removed: a slide along them is kept.

    A pair at γ has b_j ≈ 0 (0 or a rounding above), and its row A_j u ≤ b_j lets the
    member slide along the neighbour. A QP answer on that plane is off it by rounding
    (A_j u − b_j ≈ ±1e-20), and the final scaling into the star-shaped set (λu, λ =
    min b_j / A_j u) makes a positive one λ ≈ 0: the member stops. For each row with
    b_j ≥ 0 that u breaks by at most CONTACT_ROOM (|A_j||u| + b_j), u ← u − ((A_jᵀu − b_j)
    / |A_j|² + CONTACT_ROOM |u| / |A_j|) A_j: the overshoot removed and CONTACT_ROOM |u|
    more, away from the neighbour, so A_j u = b_j − CONTACT_ROOM |u||A_j| up to rounding
    far below it. The scaling still runs after: every row holds as before.

    Parameters
    ----------
    u : ndarray, shape (n,)
        The QP's answer [plan units per unit plan time].
    A : ndarray, shape (k, n)
        The member's pair rows (plain rows: row j = −2h d_ijᵀ) [plan units × plan time].
    b : ndarray, shape (k,)
        Their right-hand sides (plain rows: α b_ij / 2) [plan units²].

    Returns
    -------
    ndarray, shape (n,)
        u moved off each barely broken contact (a new array), or ``u`` itself when no row
        is broken that way.

    """
    if not len(b):
        return u
    lhs = A @ u
    norms = np.sqrt((A * A).sum(axis=1))
    speed = math.sqrt(float(u @ u))
    broken = (b >= 0.0) & (lhs > b) & (lhs - b <= CONTACT_ROOM * (norms * speed + b)) \
        & (norms > 0.0)
    if not broken.any():
        return u
    out = u.copy()
    for j in np.flatnonzero(broken):
        row = A[j]
        size = math.sqrt(float(out @ out))
        out = out - ((float(row @ out) - float(b[j])) / float(norms[j]) ** 2
                     + CONTACT_ROOM * size / float(norms[j])) * row
    return out


def frozen(u: np.ndarray, r: float) -> bool:
    """
    Return whether a solution is frozen: |u| < FROZEN r_i.

    Parameters
    ----------
    u : ndarray, shape (n,)
        The solution [plan units per unit plan time].
    r : float
        r_i, the member's speed limit [plan units per unit plan time].

    Returns
    -------
    bool
        True when |u| < FROZEN r.

    """
    return math.sqrt(float(u @ u)) < FROZEN * r
