"""The relaxation of the lower bound, on a grid (issue 13, section 4).

Without the coupling between poses (no velocity limit, no leg swing) each pose is at its own
best, and only the held base lengths ``h`` are shared:

    r(h) = max_k m_k(h),    m_k(h) = min_x c_k(h, x)    (x: the free base lengths)

and the relaxation's value is ``min_h r(h)``. ``c_k`` is the DP's cost (the largest |tau|, +inf
off the stroke or on the wrong side of the margin of det(J2)), from the model's per-leg columns
(:func:`~prpr_nlp.methods.dp_initialiser.axis_costs`), and a subset of the poses gives
``r_S(h) <= r(h)``: a relaxation too.

:func:`best_point` searches it on a grid. The DP's grid, good enough to start the NLP, is too coarse
here: on the seed with 11 and 31 held it gave 395.65 N for the ``+`` sign, its local refinement
393.38 N, and the bound then reported was 387.31 N, while the relaxation has a point of 368.08 N
on a 2 mm grid (docs/whole_trajectory_evidence.md, section 9). A search, not a certificate: a finer
or wider one may find a lower point.
"""

from __future__ import annotations

import numpy as np

from ..model.combinations import free_indices
from .dp_initialiser import CROSS_PAIRS, axis_costs, cross_terms, grid, leg_columns


def held_at(fixed, h, free_values) -> list:
    """Each leg's grid: a held one at its value of ``h`` (leg order), a free one on ``free_values``."""
    free = free_indices(fixed)
    held = [i for i in range(3) if i not in free]
    return [free_values if i in free else np.array([h[held.index(i)]]) for i in range(3)]


def fine_values(stroke, coarse: float, fine: float) -> np.ndarray:
    """The coarse grid and the fine one together, a fine value within round-off of a coarse one
    taken as that one (``linspace`` gives 0.248 on one grid and 0.24799999999999997 on the other:
    the same held lengths twice among the few re-evaluated)."""
    gc, gf = grid(stroke, coarse), grid(stroke, fine)
    k = np.clip(np.searchsorted(gc, gf), 1, gc.size - 1)
    near = np.where(np.abs(gf - gc[k - 1]) <= np.abs(gf - gc[k]), gc[k - 1], gc[k])
    tol = 1e-9 * (stroke[1] - stroke[0])
    return np.union1d(gc, np.where(np.abs(gf - near) <= tol, near, gf))


def window(values: np.ndarray, centre: float, cell: float) -> np.ndarray:
    """The values within one cell of ``centre`` (the centre among them when it is one)."""
    return values[np.abs(values - centre) <= cell * (1 + 1e-9)]


def window_size(stroke, coarse: float, fine: float) -> int:
    """Values a held length has in its largest window (one coarse cell either side of a coarse point)."""
    gc, u = grid(stroke, coarse), fine_values(stroke, coarse, fine)
    return max(window(u, c, gc[1] - gc[0]).size for c in gc)


#: A free length's fine grid in the re-evaluation has at most this many points, and the free
#: lengths of one pose together at most FREE_POINTS_MAX: what one pose's grid may take in memory
#: (several float64 arrays of that many points at once).
FREE_AXIS_MAX, FREE_POINTS_MAX = 1000, 1 << 20


def free_values(stroke, coarse: float, fine: float, n_free: int) -> np.ndarray:
    """A free length's grid in the re-evaluation: the fine one, coarser if it would exceed
    :data:`FREE_AXIS_MAX` or, over ``n_free`` lengths, :data:`FREE_POINTS_MAX` points; with the
    coarse grid's values."""
    lo, hi = stroke
    n = min(grid(stroke, fine).size, FREE_AXIS_MAX, int(FREE_POINTS_MAX ** (1 / max(1, n_free)) + 1e-9))
    if n >= grid(stroke, fine).size:
        return fine_values(stroke, coarse, fine)
    return fine_values(stroke, coarse, (hi - lo) / (n - 1))


class LegTables:
    """What each leg contributes at every pose and at each base length of ``u``, from one
    model evaluation (leg i depends on ``rho_i1`` alone): the columns of ``J2^T``,
    ``max(1, |a_i|)`` and whether ``rho_i2`` is within the stroke."""

    def __init__(self, model, tr, F, u, stroke):
        self.u, self.F = np.asarray(u, float), np.asarray(F, float)
        cols, a, rho2 = leg_columns(model, tr, F, self.u)
        lo, hi = stroke
        self.cols, self.sc, self.ok = cols, np.maximum(1.0, np.abs(a)), (rho2 >= lo) & (rho2 <= hi)
        self.crosses = {}  # pose_values': two free legs' cross_terms over u, every pose, by name

    def index(self, values) -> list:
        """Indices into ``u`` of each leg's grid values (every one a value of ``u``)."""
        idx = [np.searchsorted(self.u, v) for v in values]
        assert all(np.array_equal(self.u[np.minimum(i, self.u.size - 1)], v) for i, v in zip(idx, values))
        return idx

    def costs(self, poses, idx):
        """The cost and det(J2) at the poses ``poses`` on the grid ``idx`` (:meth:`index`):
        (P, n_1, n_2, n_3) each."""
        return leg_costs([(self, idx[i]) for i in range(3)], poses)


def leg_costs(legs, poses, crosses=None):
    """:meth:`LegTables.costs` with leg i read from its own tables: ``legs[i] = (tables, idx)``, the
    indices of its grid values in them (the same ``F``), so that a held length is tabled alone.
    ``crosses``: :func:`~prpr_nlp.methods.dp_initialiser.axis_costs`'s, at these poses."""
    at = [(t, np.asarray(poses)[:, None], np.asarray(ix)[None, :]) for t, ix in legs]
    c = [t.cols[k, ix, :, i] for i, (t, k, ix) in enumerate(at)]  # only the rows read: no copy of a table
    sc = [t.sc[k, ix, i] for i, (t, k, ix) in enumerate(at)]
    ok = [t.ok[k, ix, i] for i, (t, k, ix) in enumerate(at)]
    return axis_costs(c, sc, ok, legs[0][0].F[poses], crosses)


#: Grid points evaluated at once (poses x grid): a few arrays of this many doubles. Small enough that
#: they stay in a core's caches (512 KiB of L2 here) between the dozen array operations of a chunk:
#: the certificate's pose_values with one length held (801 poses, 21 x 21 free grid) 35 ms a call at
#: 1 << 20, 19 ms at 1 << 17, 12 ms at 1 << 16, 16 ms at 1 << 15; the grid search of 21 held about
#: 5.3 to 6.7 s at 1 << 20, 3.1 s at 1 << 16 (one run each, the same figures).
CHUNK_POINTS = 1 << 16


def _chunks(n_poses: int, shape) -> list:
    """Pose index ranges holding about :data:`CHUNK_POINTS` grid points each."""
    per = max(1, CHUNK_POINTS // int(np.prod(shape)))
    return [np.arange(a, min(a + per, n_poses)) for a in range(0, n_poses, per)]


def held_table(tab: LegTables, poses, fixed, margin: float, values, signs=(1.0, -1.0)) -> dict:
    """``{sign: r(h)}``, ``r(h) = max_k m_k(h)`` over ``poses`` at every held grid point (the
    held axes flattened in leg order), leg i on the grid ``values[i]``. The running maximum is
    the only table kept: the memory is that of a chunk of poses' grids."""
    free = free_indices(fixed)
    held = [i for i in range(3) if i not in free]
    idx = tab.index(values)
    n_h = int(np.prod([len(values[i]) for i in held])) if held else 1
    R = {s: np.full(n_h, -np.inf) for s in signs}
    for j in _chunks(len(poses), [len(v) for v in values]):
        c, det = tab.costs(poses[j], idx)
        for s in signs:
            flat = np.transpose(np.where(s * det >= margin, c, np.inf), [0] + [1 + i for i in held + free])
            np.maximum(R[s], flat.reshape(len(j), n_h, -1).min(axis=2).max(axis=0), out=R[s])
    return R


def pose_minima(tab: LegTables, poses, margin: float, values, sign: float, legs=None, crosses=None):
    """Each pose's own minimum of the cost, leg i on the grid ``values[i]`` (a held leg: one
    value), and where it is: ``(per_pose (P,), x (P, 3))``. ``legs``: each leg's tables and
    indices of ``values[i]`` in them (:func:`leg_costs`), instead of ``tab`` for all three;
    ``crosses``: :func:`~prpr_nlp.methods.dp_initialiser.axis_costs`'s, at every pose of ``poses``."""
    legs = [(tab, ix) for ix in tab.index(values)] if legs is None else legs
    shape = [len(v) for v in values]
    per_pose, x = np.empty(len(poses)), np.zeros((len(poses), 3))
    for j in _chunks(len(poses), shape):
        at = slice(j[0], j[-1] + 1)  # a chunk is a range: a view of the crosses, not a copy
        c, det = leg_costs(legs, poses[j], crosses and {n: (X[at], f[at]) for n, (X, f) in crosses.items()})
        cs = np.where(sign * det >= margin, c, np.inf).reshape(len(j), -1)
        k = np.argmin(cs, axis=1)
        per_pose[j] = cs[np.arange(len(j)), k]
        x[j] = np.column_stack([np.asarray(values[i])[m] for i, m in enumerate(np.unravel_index(k, shape))])
    return per_pose, x


#: Held lengths re-evaluated with the free ones on the fine grid: the best of each held grid (coarse
#: free lengths), at most this many in all.
RERANK = 24
#: Poses evaluated at once on the fine grid in that re-evaluation.
LAZY_POSES = 16


def best_point(model, tr, F, fixed, stroke, margin: float, coarse: float, fine: float,
               window_points: int = 30_000):
    """The relaxation's best grid point for each sign, every pose evaluated:
    ``{sign: (value, h, per_pose (N,), x (N, 3))}``: the held lengths ``h`` shared by every pose,
    each pose's own minimum there and its base lengths, ``value`` the largest of the minima.

    The held lengths are searched on the fine grid within one coarse cell of each of the best
    coarse points, the free ones on the coarse grid, as many windows as ``window_points`` grid
    points a pose allow (at least one; on the seed's cells: 4 with one length held, 5 with two, 7
    with three; 4 missed the best 7 mm point of a 41-pose spiral with all three held, 8 found it).
    The value moves steeply with the held lengths (seed, 11 and 31 held, ``+``: 395.65 N on the
    14 mm grid, 373.48 N with the held lengths on a 2 mm grid). The :data:`RERANK` best are
    evaluated again with the free lengths on the fine grid too, which ranks them otherwise (the
    same combination: 368.08 N at held lengths that ranked 14th with the coarse free grid).
    Without held lengths (the poses independent) the coarse grid alone, which IPOPT refines pose
    by pose."""
    free = free_indices(fixed)
    held = [i for i in range(3) if i not in free]
    gc, u = grid(stroke, coarse), fine_values(stroke, coarse, fine)
    g_free = free_values(stroke, coarse, fine, len(free)) if held else gc
    poses = np.arange(tr.n_poses)
    tab = LegTables(model, tr, F, np.union1d(u, g_free) if held else gc, stroke)
    per_window = window_size(stroke, coarse, fine) ** len(held) * gc.size ** len(free)
    windows = max(1, window_points // per_window) if held else 0
    out = {}
    for sg, R in held_table(tab, poses, fixed, margin, [gc] * 3).items():
        searched = [(R, [gc] * 3)]
        for k in np.argsort(R, kind="stable")[:windows]:
            if not np.isfinite(R[k]):
                break
            vals = [gc] * 3
            for i, c in zip(held, gc[list(np.unravel_index(k, (gc.size,) * len(held)))]):
                vals[i] = window(u, c, gc[1] - gc[0])  # the coarse point too: never above its value
            searched.append((None, vals))
        ranked = {}  # held lengths -> their value with the coarse free grid
        for R, vals in searched:
            R = held_table(tab, poses, fixed, margin, vals, (sg,))[sg] if R is None else R
            for k in np.argsort(R, kind="stable")[:RERANK]:
                if np.isfinite(R[k]):
                    where = np.unravel_index(k, [len(vals[i]) for i in held])
                    h = tuple(float(vals[i][m]) for i, m in zip(held, where))
                    ranked[h] = min(ranked.get(h, np.inf), float(R[k]))
        best = (np.inf, None)
        for h in sorted(ranked, key=lambda h_: (ranked[h_], h_))[:RERANK]:
            v, per_pose, x = _lazy_value(tab, poses, margin, held_at(fixed, h, gc), held_at(fixed, h, g_free), sg,
                                         best[0])
            if v < best[0]:
                best = (v, (list(h), per_pose, x))
        if best[1] is not None:
            out[sg] = (best[0], *best[1])
    return out


def _lazy_value(tab, poses, margin, coarse_at, fine_at, sign, beat: float):
    """``(max_k m_k, per_pose, x)`` with the free lengths on ``fine_at``, stopped with a value of at
    least ``beat`` as soon as it cannot be below it. The coarse grid's minima are upper estimates
    of the fine ones, so the poses are taken from the largest estimate down, and the rest skipped
    once the largest fine minimum so far is at least the next estimate (it is then the maximum):
    ``per_pose`` and ``x`` are the fine grid's where evaluated, the coarse grid's elsewhere, a point
    of the relaxation whose value is the one returned."""
    per_pose, x = pose_minima(tab, poses, margin, coarse_at, sign)
    order = np.argsort(-per_pose, kind="stable")
    top = -np.inf
    for a in range(0, order.size, LAZY_POSES):
        j = order[a:a + LAZY_POSES]
        if per_pose[j[0]] <= top or top >= beat:
            break
        per_pose[j], x[j] = pose_minima(tab, poses[j], margin, fine_at, sign)
        top = max(top, float(per_pose[j].max()))
    return max(top, float(per_pose.max())), per_pose, x


def pose_values(model, tr, F, fixed, stroke, margin: float, coarse: float, h, sign: float,
                tables: LegTables | None = None, at_h=None) -> np.ndarray:
    """Each pose's own minimum with the held lengths at ``h`` (leg order) and the free ones on the
    coarse grid: an upper estimate of ``m_k(h)`` at every pose, to find the poses a refined ``h``
    leaves above its value. ``tables``: the legs' tables on the coarse grid, when called for many
    ``h`` (:func:`coarse_tables`); only ``h`` is then evaluated, in tables of its own (merged into
    the coarse ones, 10 ms a call went into copying them). ``at_h``: ``(tables, j)``, the tables of
    several ``h`` evaluated together, ``h`` at their columns ``j, j + 1, ...`` (held legs in order)."""
    gc = grid(stroke, coarse)
    free = free_indices(fixed)
    held = [i for i in range(3) if i not in free]
    tab = tables if tables is not None else coarse_tables(model, tr, F, stroke, coarse)
    if at_h is None:
        at_h = (LegTables(model, tr, F, np.asarray(h, float), stroke), 0) if held else None  # h[j]: column j
    on_grid = tab.index([gc])[0]
    legs = [(tab, on_grid) if i in free else (at_h[0], np.array([at_h[1] + held.index(i)])) for i in range(3)]
    crosses = None
    if len(held) == 1:  # the two free legs' numerator of Cramer's rule is the same for every h: made once
        name, (a, b) = next((n, ab) for n, ab in CROSS_PAIRS.items() if held[0] not in ab)
        if name not in tab.crosses:
            cols = tab.cols[:, on_grid]  # (N, n_g, row, leg)
            tab.crosses[name] = cross_terms(cols[..., a], cols[..., b], tab.F)
        crosses = {name: tab.crosses[name]}
    return pose_minima(tab, np.arange(tr.n_poses), margin, held_at(fixed, h, gc), sign, legs, crosses)[0]


def coarse_tables(model, tr, F, stroke, coarse: float) -> LegTables:
    """The legs' tables at every pose on the coarse grid, for :func:`pose_values`."""
    return LegTables(model, tr, F, grid(stroke, coarse), stroke)
