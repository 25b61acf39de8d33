"""A global initialiser for the whole-trajectory NLP: dynamic programming on a grid.

The base lengths ``rho1`` live on a grid of cell ``h`` over the stroke, and the
path is decided at *knots*: pose 0, then each pose at which the time ``T`` since
the previous knot lets a base joint move at least one cell (``v T >= h``), and the
last pose. Between knots the path is linear in time. With many poses a step allows
far less than one cell of motion; deciding the path at every pose would then make
it move a whole cell per step, several times too fast (seen at 3,201 poses: 417
IPOPT iterations from such a path, 61 from the knot path).

A held base actuator never moves; a free one moves at most ``w = floor(v T / h)``
cells between knots (the velocity limit rounded down to the grid: the path, linear
between knots, is within the limit at every step) and only so far that
its distal leg turns by at most the swing limit of the NLP (leg i depends on
``rho_i1`` alone, so the allowed moves stay per axis). A knot stands for the
poses nearest to it (:func:`knot_windows`): its grid point is charged the largest
``|tau|`` over them, and allowed only if its distal lengths are within the stroke
and ``s det(J2) >= margin`` (for the chosen sign ``s``) at each of them.

For this min-max cost Bellman's recursion over the knots ``k`` is

    V_0(x) = c_0(x),    V_k(x) = max(c_k(x), min_{x' -> x allowed} V_{k-1}(x')),

and the inner minimum over the allowed moves is separable: a minimum along each
axis in turn, over an ``n_g x n_g`` table of allowed moves. The optimal path is
recovered backwards from ``argmin V``. The grid, the rounding and the poses between
knots make it approximate; the candidates are checked at every pose and the NLP
refines them.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model import Model
from ..model.combinations import free_indices
from ..model.trajectory import Trajectory, along_segments


def cost_function(model: Model, stroke) -> ca.Function:
    """``(rho1, P, phi, F) -> (c, det)``: the largest |tau| (+inf where a distal length
    leaves the stroke) and det(J2)."""
    rho1, P, phi, F = ca.SX.sym("rho1", 3), ca.SX.sym("P", 2), ca.SX.sym("phi"), ca.SX.sym("F", 3)
    ex = model.expressions(P, phi, rho1, F)
    lo, hi = stroke
    ok = ca.logic_and(ca.mmin(ex["rho2"]) >= lo, ca.mmax(ex["rho2"]) <= hi)
    c = ca.mmax(ca.fabs(ca.vertcat(ex["tau1"], ex["tau2"])))
    return ca.Function("dp_cost", [rho1, P, phi, F], [ca.if_else(ok, c, ca.inf), ex["det_J2"]])


def leg_columns(model: Model, tr, F, g: np.ndarray):
    """Per pose and grid value, what leg i contributes with ``rho_i1`` at that value, from
    the model: column i of ``J2^T`` (N, n_g, 3, 3: ``[k, x, :, i]``), ``a_i = n_i1 . n_i2``
    and ``rho_i2`` (N, n_g, 3). Leg i depends on ``rho_i1`` alone."""
    N, n_g = tr.n_poses, g.size
    rep = lambda X: np.repeat(X, n_g, axis=0)
    ev = model.evaluate(rep(tr.P), rep(tr.phi), np.tile(g[:, None], (N, 3)), rep(F), ("J2T", "a_diag", "rho2"))
    return (ev["J2T"].reshape(N, n_g, 3, 3), ev["a_diag"].reshape(N, n_g, 3), ev["rho2"].reshape(N, n_g, 3))


def grid_costs(cols, a, rho2, F, stroke):
    """The largest |tau| and det(J2) of one pose at every grid point ``(x1, x2, x3)``
    (n_g^3 each), from the legs' columns ``c_i`` of ``J2^T`` (:func:`leg_columns`)."""
    lo, hi = stroke
    ok = (rho2 >= lo) & (rho2 <= hi)  # (n_g, 3)
    sc = np.maximum(1.0, np.abs(a))  # (n_g, 3): max(|tau1_i|, |tau2_i|) / |tau2_i|
    return axis_costs([cols[:, :, i] for i in range(3)], [sc[:, i] for i in range(3)],
                      [ok[:, i] for i in range(3)], F)


def axis_costs(c, sc, ok, F, crosses=None):
    """The largest |tau| and det(J2) of one pose on the grid ``x1 x x2 x x3`` whose axis i
    gives leg i ``n_i`` values: ``c[i]`` (n_i, 3) the columns of ``J2^T``, ``sc[i]`` (n_i,)
    ``max(1, |a_i|)`` and ``ok[i]`` (n_i,) whether ``rho_i2`` is within the stroke.

    ``det(J2^T) = c1 . (c2 x c3)`` and ``J2^T tau2 = F`` by Cramer's rule,
    ``tau2_1 = F . (c2 x c3) / det`` and cyclically: each numerator depends on two
    axes of the grid only, so the whole grid costs a few n^3 array operations
    instead of n^3 model evaluations. ``|tau1_i| = |a_i| |tau2_i|`` (Eq. 4). A grid
    point where a distal length leaves the stroke costs +inf, as in :func:`cost_function`.

    ``crosses``: some of ``x23 = c2 x c3``, ``x31``, ``x12`` and their ``|F . x|``, by name, as
    :func:`cross_terms` makes them, when the caller reuses them (two free legs' product does not
    depend on the held one's length: :func:`~prpr_nlp.methods.relaxation.pose_values`).
    """
    c1 = c[0]  # leading axes, if any, are poses: the same for every argument
    made = {name: (crosses or {}).get(name) or cross_terms(c[a], c[b], F) for name, (a, b) in CROSS_PAIRS.items()}
    (x23, f23), (_, f31), (_, f12) = made["x23"], made["x31"], made["x12"]
    det = np.einsum("...ad,...bcd->...abc", c1, x23)
    t1 = sc[0][..., :, None, None] * f23[..., None, :, :]
    t2 = sc[1][..., None, :, None] * np.swapaxes(f31, -1, -2)[..., :, None, :]
    t3 = sc[2][..., None, None, :] * f12[..., :, :, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        cost = np.maximum(np.maximum(t1, t2), t3) / np.abs(det)
    ok3 = ok[0][..., :, None, None] & ok[1][..., None, :, None] & ok[2][..., None, None, :]
    return np.where(ok3, cost, np.inf), det


#: The numerators of Cramer's rule in :func:`axis_costs`: ``x23 = c2 x c3`` and cyclically, by the legs
#: (0-based) they cross.
CROSS_PAIRS = {"x23": (1, 2), "x31": (2, 0), "x12": (0, 1)}


def cross_terms(a, b, F):
    """``(x, |F . x|)``, ``x = a x b`` for every pair (:func:`_outer_cross`): a numerator of
    Cramer's rule in :func:`axis_costs`, over the grid of two legs."""
    x = _outer_cross(a, b)
    return x, np.abs(np.einsum("...abd,...d->...ab", x, F))


def cross3(a, b):
    """``a x b`` for 3-vectors (.., 3), broadcast. Written out, since ``np.cross`` copies its broadcast
    operands (measured: 2.3 of 8.5 s of the bound's grid)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _outer_cross(a, b):
    """``a[.., p, :] x b[.., q, :]`` for every ``p, q``: (.., n_a, n_b, 3) (:func:`cross3`)."""
    return cross3(a[..., :, None, :], b[..., None, :, :])


def leg_directions(model: Model, tr, F, g: np.ndarray) -> np.ndarray:
    """``n_i2`` of leg i with ``rho_i1`` at each grid value, at every pose: (N, n_g, 2, 3).
    Leg i depends on ``rho_i1`` alone, so one model evaluation per (pose, grid value)."""
    N, n_g = tr.n_poses, g.size
    rep = lambda X: np.repeat(X, n_g, axis=0)
    ev = model.evaluate(rep(tr.P), rep(tr.phi), np.tile(g[:, None], (N, 3)), rep(F), ("A", "B"))
    d = ev["B"] - ev["A"]
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).reshape(N, n_g, 2, 3)


def transitions(n2: np.ndarray, g: np.ndarray, reach: np.ndarray, free, cos_swing: float) -> np.ndarray:
    """Allowed moves of each base length from pose k-1 (index x') to pose k (index x):
    ``(N, 3, n_g, n_g)`` booleans, ``[k, i, x', x]``. A free joint moves at most its
    reach (the velocity limit on the grid) with leg i turning by at most the swing
    limit; a held one does not move."""
    N, n_g = n2.shape[0], g.size
    allowed = np.zeros((N, 3, n_g, n_g), dtype=bool)
    step = np.abs(g[:, None] - g[None, :])
    for i in range(3):
        if i not in free:
            allowed[:, i] = np.eye(n_g, dtype=bool)
            continue
        turn = np.einsum("kad,kbd->kab", n2[:-1, :, :, i], n2[1:, :, :, i])  # n_i2(k-1, x') . n_i2(k, x)
        allowed[1:, i] = (step[None] <= reach[:, None, None] + 1e-12) & (turn >= cos_swing)
    return allowed


def _min_over_moves(V: np.ndarray, axis: int, allowed: np.ndarray) -> np.ndarray:
    """``out[.., x, ..] = min over allowed x' of V[.., x', ..]`` along one axis.

    Taken offset by offset (``x' = x + d``): the allowed moves are a narrow band (the
    velocity limit allows a cell or two per knot), so this is a few slices instead of an
    ``n_g x n_g`` broadcast. A minimum is exact, whatever the order."""
    Vt = np.moveaxis(V, axis, 0)
    n_g = Vt.shape[0]
    out = np.full(Vt.shape, np.inf)
    x = np.arange(n_g)
    for d in range(-(n_g - 1), n_g):
        xs = x[max(0, -d): min(n_g, n_g - d)]
        xs = xs[allowed[xs + d, xs]]
        if xs.size:
            out[xs] = np.minimum(out[xs], Vt[xs + d])
    return np.moveaxis(out, 0, axis)


def grid(stroke, cell: float) -> np.ndarray:
    """The grid of cell about ``cell`` over the stroke, ends included: the DP's, and the lower bound's."""
    lo, hi = stroke
    return np.linspace(lo, hi, max(2, int(round((hi - lo) / cell)) + 1))


def knot_poses(dt: np.ndarray, max_speed: float, cell: float) -> np.ndarray:
    """Pose 0, then every pose reached at least ``cell / max_speed`` after the previous
    knot; the last pose ends the last interval (a short remainder joins the one before)."""
    knots, elapsed = [0], 0.0
    for k, step in enumerate(dt, start=1):
        elapsed += step
        if max_speed * elapsed >= cell * (1 - 1e-9):
            knots.append(k)
            elapsed = 0.0
    last = len(dt)
    if knots[-1] != last:
        if len(knots) > 1:
            knots[-1] = last
        else:
            knots.append(last)
    return np.asarray(knots)


def knot_windows(knots: np.ndarray) -> np.ndarray:
    """Edges of the poses nearest to each knot: knot ``k`` stands for the poses
    ``edges[k] <= j < edges[k + 1]`` (a pose midway goes to the later knot)."""
    return np.concatenate([[0], (knots[:-1] + knots[1:]) // 2 + 1, [knots[-1] + 1]])


def dp_paths(model: Model, tr, F, fixed, stroke, max_speed: float, cell: float, margin: float,
             threads: int = 1, max_leg_swing_deg: float = 90.0):
    """The min-max path on the grid for each sign of det(J2).

    Returns ``{sign: (rho1 (N, 3), value)}`` for the signs (+1, -1) that have an
    allowed path: ``rho1`` at every pose (linear in time between the knots) and
    ``value`` its largest force over the knots.
    """
    g = grid(stroke, cell)
    n_g = g.size
    h = g[1] - g[0]
    free = free_indices(fixed)
    F = np.asarray(F)
    knots = knot_poses(np.asarray(tr.dt), max_speed, h)
    kt, kF = tr.subset(knots), F[knots]  # the trajectory and wrench at the knots
    N = kt.n_poses
    shape = (n_g, n_g, n_g)
    # the velocity limit rounded down to the grid (a knot interval allows at least one
    # cell): the path, linear between knots, is within the limit at every step. Rounding
    # to the nearest cell overshoots by up to a third, and pulling such a path back
    # within the limit moved it off a steep ridge of the force (seen: 243 N to 285 N).
    reach = np.floor(max_speed * kt.dt / h + 1e-9) * h
    allowed = transitions(leg_directions(model, kt, kF, g), g, reach, free, np.cos(np.radians(max_leg_swing_deg)))
    V = {s: np.empty((N, *shape)) for s in (1.0, -1.0)}
    # a knot's grid point stands for the poses nearest to it: it must be allowed, and
    # is charged its largest force, at each of them (else the path between the knots
    # runs through forces the DP never saw: seen, 243 N at the knots, 285 N between)
    edges = knot_windows(knots)
    cols, a_diag, rho2 = leg_columns(model, tr, F, g)  # every pose's legs, from the model
    for k in range(N):
        charge = {s: np.full(shape, -np.inf) for s in V}
        for j in range(edges[k], edges[k + 1]):
            c, det = grid_costs(cols[j], a_diag[j], rho2[j], F[j], stroke)
            for s in V:
                cs = np.where(s * det >= margin, c, np.inf)
                charge[s] = np.maximum(charge[s], cs)
        for s, Vs in V.items():
            ck = charge[s]
            if k == 0:
                Vs[0] = ck
                continue
            M = Vs[k - 1]
            for ax in free:
                M = _min_over_moves(M, ax, allowed[k, ax])
            Vs[k] = np.maximum(ck, M)
    out = {}
    for s, Vs in V.items():
        value = float(Vs[-1].min())
        if np.isfinite(value):
            path = g[_backtrack(Vs, allowed)]
            out[s] = (np.column_stack([np.interp(tr.t, kt.t, path[:, i]) for i in range(3)]), value)
    return out


def _backtrack(V: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Grid indices of an optimal path: from the best end point, the best allowed
    predecessor; ties go to the nearest, so the path does not wander where the cost is flat."""
    N = V.shape[0]
    idx = np.zeros((N, 3), dtype=int)
    idx[-1] = np.unravel_index(int(np.argmin(V[-1])), V[-1].shape)
    for k in range(N - 1, 0, -1):
        ranges = [np.flatnonzero(allowed[k, a][:, idx[k, a]]) for a in range(3)]
        sub = V[k - 1][np.ix_(*ranges)]
        dist = sum(np.abs(r - idx[k, a]).reshape([-1 if b == a else 1 for b in range(3)])
                   for a, r in enumerate(ranges))
        j = np.unravel_index(int(np.argmin(sub + 1e-9 * dist)), sub.shape)
        idx[k - 1] = [ranges[a][j[a]] for a in range(3)]
    return idx


def within_speed_limit(rho1: np.ndarray, dt: np.ndarray, max_speed: float, fixed) -> np.ndarray:
    """Follow a path as closely as the base speed limit allows: each free base length
    moves toward it by at most v dt. The knot paths of :func:`dp_paths` are within the
    limit by construction (rounded down), so for them this only removes round-off."""
    out = np.array(rho1, float)
    for i in free_indices(fixed):
        for k in range(1, out.shape[0]):
            r = max_speed * dt[k - 1]
            out[k, i] = min(max(rho1[k, i], out[k - 1, i] - r), out[k - 1, i] + r)
    return out


def subdivided(tr, F, parts: int):
    """The trajectory and wrench with every segment cut into ``parts`` straight pieces:
    pose, wrench and time interpolated linearly between consecutive poses, as the NLP's
    segment points and :func:`~prpr_nlp.evaluation.metrics.max_force_between_steps` take
    them. Pose ``k`` of ``tr`` is pose ``parts * k`` of the result."""
    N = tr.n_poses
    k = np.append(np.repeat(np.arange(N - 1), parts), N - 2)
    u = np.append(np.tile(np.arange(parts) / parts, N - 1), 1.0)
    lerp = lambda X: along_segments(X, k, u)
    fine = Trajectory(P=lerp(tr.P), phi=lerp(tr.phi), tangent=lerp(tr.tangent), t=lerp(tr.t))
    return fine, lerp(np.asarray(F, float))


def segment_dp_paths(model: Model, tr, F, fixed, stroke, max_speed: float, cell: float, margin: float,
                     parts: int, threads: int = 1, max_leg_swing_deg: float = 90.0):
    """:func:`dp_paths` on the trajectory :func:`subdivided` into ``parts`` pieces a
    segment, read back at the poses: ``{sign: (rho1 (N, 3), value)}``, ``value`` the DP's
    value on the subdivided trajectory. Its knots are those of the subdivided trajectory
    (on the seed every point is one), so the DP's path may bend at an interior point; read
    back at the poses it is linear between them, as the NLP takes it: a start, checked and
    refined like every other, not a bound. Its cost grows with ``parts``.

    The DP at the poses alone finds paths that place a steep change of the force
    between two poses (seed, none fixed: 243.4 N at the poses, 264 N between them after
    IPOPT), and the NLP started there stays in that basin; charging the interior points
    too gives a path whose largest force along the whole path is within 0.1 % of the
    largest at the poses (248.9 N and 249.1 N)."""
    fine, F_fine = subdivided(tr, F, parts)
    out = dp_paths(model, fine, F_fine, fixed, stroke, max_speed, cell, margin, threads, max_leg_swing_deg)
    return {s: (rho1[::parts], value) for s, (rho1, value) in out.items()}
