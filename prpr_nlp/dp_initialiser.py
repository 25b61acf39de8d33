"""A global initialiser for the whole-trajectory NLP: dynamic programming on a grid.

The base lengths ``rho1`` live on a grid of cell ``h`` over the stroke. A path
visits one grid point per pose; a held base actuator never moves, a free one moves
at most ``w_k = max(1, round(v dt_k / h))`` cells per step (the velocity limit, rounded to
the grid) and only so far that its distal leg turns by at most the swing limit of
the NLP (leg i depends on ``rho_i1`` alone, so the allowed moves stay per axis).
The path's cost is the largest ``|tau|`` over its poses, and a grid point is
allowed at pose ``k`` only if its distal lengths are within the stroke and
``s det(J2) >= margin`` for the chosen sign ``s``: every path is
singularity-consistent by construction.

For this min-max cost Bellman's recursion is

    V_0(x) = c_0(x),    V_k(x) = max(c_k(x), min_{x' -> x allowed} V_{k-1}(x')),

and the inner minimum over the allowed moves is separable: a minimum along each
axis in turn, over an ``n_g x n_g`` table of allowed moves. The optimal path is
recovered backwards from ``argmin V_{N-1}``. The grid and the rounding of the
velocity limit make it approximate; the NLP refines it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .dokr import free_indices
from .model import Model


def cost_function(model: Model, stroke) -> ca.Function:
    """``(rho1, P, phi, F) -> (c, det)``: the largest |tau| (+inf where a distal length
    leaves the stroke) and det(J2)."""
    rho1, P, phi, F = ca.SX.sym("rho1", 3), ca.SX.sym("P", 2), ca.SX.sym("phi"), ca.SX.sym("F", 3)
    ex = model.expressions(P, phi, rho1, F)
    lo, hi = stroke
    ok = ca.logic_and(ca.mmin(ex["rho2"]) >= lo, ca.mmax(ex["rho2"]) <= hi)
    c = ca.mmax(ca.fabs(ca.vertcat(ex["tau1"], ex["tau2"])))
    return ca.Function("dp_cost", [rho1, P, phi, F], [ca.if_else(ok, c, ca.inf), ex["det_J2"]])


def leg_directions(model: Model, tr, F, g: np.ndarray) -> np.ndarray:
    """``n_i2`` of leg i with ``rho_i1`` at each grid value, at every pose: (N, n_g, 2, 3).
    Leg i depends on ``rho_i1`` alone, so one model evaluation per (pose, grid value)."""
    N, n_g = tr.n_poses, g.size
    rep = lambda X: np.repeat(X, n_g, axis=0)
    ev = model.evaluate(rep(tr.P), rep(tr.phi), np.tile(g[:, None], (N, 3)), rep(F))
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
    """``out[.., x, ..] = min over allowed x' of V[.., x', ..]`` along one axis."""
    Vt = np.moveaxis(V, axis, 0)
    n_g = Vt.shape[0]
    flat = Vt.reshape(n_g, -1)
    out = np.where(allowed[:, :, None], flat[:, None, :], np.inf).min(axis=0)
    return np.moveaxis(out.reshape(Vt.shape), 0, axis)


def dp_paths(model: Model, tr, F, fixed, stroke, max_speed: float, cell: float, margin: float,
             threads: int = 1, max_leg_swing_deg: float = 90.0):
    """The min-max path on the grid for each sign of det(J2).

    Returns ``{sign: (rho1 (N, 3), value)}`` for the signs (+1, -1) that have an
    allowed path.
    """
    lo, hi = stroke
    n_g = max(2, int(round((hi - lo) / cell)) + 1)
    g = np.linspace(lo, hi, n_g)
    h = g[1] - g[0]
    grid = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1)
    n_s = grid.shape[1]
    f = cost_function(model, stroke)
    cost = f.map(n_s, "thread", threads) if threads > 1 else f.map(n_s)
    free = free_indices(fixed)
    N = tr.n_poses
    shape = (n_g, n_g, n_g)
    # the velocity limit rounded to the grid: a free joint moves round(v dt / h) cells, and at
    # least one (else short steps, early on the spiral or with many poses, would freeze it;
    # within_speed_limit then brings the path back within the limit)
    reach = np.maximum(1, np.round(max_speed * np.asarray(tr.dt) / h)) * h
    allowed = transitions(leg_directions(model, tr, F, g), g, reach, free, np.cos(np.radians(max_leg_swing_deg)))
    V = {s: np.empty((N, *shape)) for s in (1.0, -1.0)}
    for k in range(N):
        c, det = (np.asarray(a).reshape(shape) for a in cost(
            grid, np.repeat(tr.P[k][:, None], n_s, 1), tr.phi[k], np.repeat(F[k][:, None], n_s, 1)))
        for s, Vs in V.items():
            ck = np.where(s * det >= margin, c, np.inf)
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
            out[s] = (g[_backtrack(Vs, allowed)], value)
    return out


def _backtrack(V: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Grid indices of an optimal path: from the best end point, the best allowed
    predecessor; ties go to the nearest, so the path does not wander where the cost is flat."""
    N, n_g = V.shape[0], V.shape[1]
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
    """Follow a grid path as closely as the base speed limit allows (the grid rounds
    the limit up): each free base length moves toward the path by at most v dt."""
    out = np.array(rho1, float)
    for i in free_indices(fixed):
        for k in range(1, out.shape[0]):
            r = max_speed * dt[k - 1]
            out[k, i] = min(max(rho1[k, i], out[k - 1, i] - r), out[k - 1, i] + r)
    return out
