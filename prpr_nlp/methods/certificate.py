"""A certified lower bound of the relaxation: branch and bound on the base lengths (issue 13, section 4).

The relaxation of :mod:`~prpr_nlp.methods.lower_bound` drops the coupling between poses; at a subset
``S`` of the poses its value is ``min_h max_(k in S) m_k(h)``, ``m_k(h)`` pose k's least largest force
over its free base lengths with the held ones at ``h``, and it is at most the NLP's. The grid search
and IPOPT find values of points of it: upper estimates of that minimum. Here a lower one, proved.

Leg i depends on ``rho_i1`` alone. Its column of ``J2^T`` is ``c_i = M_i n_i2``, with ``n_i2`` the unit
vector of the distal leg and ``M_i`` constant at a pose (the force ``n_i2`` and its moment about
the platform's point); ``M_i`` is read from the model's columns at two lengths and checked at every
tabled one. As ``A_i`` slides along its side, ``n_i2`` turns monotonically, so over an interval of
``rho_i1`` it stays on the arc between its ends; an interval holding a cell where it turns by 90
degrees or more (``A_i`` passing next to ``B_i``: exact below 180, ambiguous at it) or turns back
is given every direction. A box wide enough reads tables of every eighth length (:data:`COARSE`): a
cell of those is eight over which ``n_i2`` turns one way, so the rules hold for it as for one cell.
For any ``w``, ``w . F = sum_i tau2_i (w . c_i)`` (Eq. 2), so

    max_i |tau2_i| >= |w . F| / sum_i max_(n on arc_i) |(M_i^T w) . n|,

and the maximum over an arc is exact. With ``w`` a row of ``C^-1`` at the box's centre (``C`` the
three columns), the bound tends to the centre's ``|tau2_j|`` as the box shrinks. ``|tau1_i| = |a_i|
|tau2_i| <= |tau2_i|`` (Eq. 4), so it bounds the largest of the six forces. A box is dropped where a
distal length leaves its stroke everywhere in it, where ``s det(J2)`` stays below the margin
everywhere in it (interval arithmetic on ``c1 . (c2 x c3)``), or where its bound reaches a value found
at a box's centre. What is left, split down to the tables' cells, bounds every point below: the
certificate holds for continuous base lengths, not only for tabled ones.
"""

from __future__ import annotations

import heapq
import itertools

import numpy as np

from ..model.combinations import free_indices
from .relaxation import coarse_tables, pose_values

#: Cells of the tables of each leg over the stroke (a power of two: boxes are split in halves).
CELLS = 4096
#: A box is split while its bound is below the best value found by more than this (relative).
TOL = 2e-3
#: Pieces each free length's stroke is cut into before the branch and bound starts halving.
FIRST_CUTS = 16
#: Boxes evaluated by one branch and bound at most; past it, the boxes left are leaves.
MAX_BOXES = 400_000


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class PoseTables:
    """Per pose of ``poses`` and leg, on ``CELLS + 1`` lengths over the stroke (every ``step``-th of
    them: ``CELLS / step`` cells), from the model: the columns' matrices ``M`` (k, leg, 3, 2), the
    unwrapped angle ``theta`` of ``n_i2``, the columns ``c``, ``a_i``, ``rho_i2``, and the points
    ``A_i`` and ``B_i``. Boxes are given in cells of ``CELLS`` (:func:`_gather` reads them in its own)."""

    def __init__(self, model, tr, F, poses, stroke, step: int = 1):
        self.poses, self.F, self.step = np.asarray(poses), np.asarray(F)[poses], step
        self.g = np.linspace(*stroke, CELLS + 1)[::step]  # the same lengths at either step
        K, n = self.poses.size, self.g.size
        rep = lambda X: np.repeat(np.asarray(X)[poses], n, axis=0)  # noqa: E731
        ev = model.evaluate(rep(tr.P), rep(tr.phi), np.tile(self.g[:, None], (K, 3)), rep(F),
                            ("a_diag", "A", "B", "J2T"))  # the columns only: the forces are not tabled
        self.c = ev["J2T"].reshape(K, n, 3, 3).transpose(0, 1, 3, 2)  # [k, x, leg, row]
        d = (ev["B"] - ev["A"]).reshape(K, n, 2, 3).transpose(0, 1, 3, 2)  # [k, x, leg, xy]
        self.rho2 = np.linalg.norm(d, axis=-1)
        nv = d / self.rho2[..., None]
        self.A = ev["A"].reshape(K, n, 2, 3).transpose(0, 1, 3, 2)
        self.B = ev["B"].reshape(K, n, 2, 3).transpose(0, 1, 3, 2)[:, 0]  # [k, leg, xy]: B_i is the pose's
        self.a = ev["a_diag"].reshape(K, n, 3)
        # c = M n: M from the two ends, then checked at every length (else no certificate)
        Nab = np.stack([nv[:, 0], nv[:, -1]], axis=-1)  # [k, leg, xy, 2]
        Cab = np.stack([self.c[:, 0], self.c[:, -1]], axis=-1)  # [k, leg, row, 2]
        self.M = Cab @ np.linalg.inv(Nab)  # [k, leg, 3, 2]
        self.M_polar = _polar(self.M)  # a pose's, read by every box of it (the det's enclosure)
        resid = np.abs(self.M[:, None, :, :, 0] * nv[..., 0, None] + self.M[:, None, :, :, 1] * nv[..., 1, None]
                       - self.c).max()  # M n at every length (an einsum here took 4 times longer)
        if not resid <= 1e-9 * max(1.0, np.abs(self.c).max()):
            raise ArithmeticError(f"a leg's column is not M n_i2 at a pose (residual {resid:.3g})")
        step = _wrap(np.diff(np.arctan2(nv[..., 1], nv[..., 0]), axis=1))  # [k, x-1, leg]
        # a cell where n_i2 turns by 90 degrees or more: A_i passes next to B_i (B_i near the side's
        # line, a large platform). Below 180 degrees the wrapped turn is still exact (n_i2 turns the
        # same way all along the side); at 180, B_i on the line, it is ambiguous. Rather than trust a
        # turn near that, a box holding such a cell may point anywhere (seen: the seed with a 0.06 m
        # platform, pose 749, a turn of 95 degrees where this raised, and no certificate in five combinations)
        big = np.abs(step) >= np.pi / 2  # [k, cell, leg]
        self.cum_big = np.concatenate([np.zeros((K, 1, 3), int), np.cumsum(big, axis=1)], axis=1)
        first = np.arctan2(nv[:, :1, :, 1], nv[:, :1, :, 0])
        self.theta = np.concatenate([first, first + np.cumsum(step, axis=1)], axis=1)
        # a leg's direction is monotone along its side unless B_i is on the side's line: checked per cell
        self.monotone = np.concatenate([np.ones((K, 1, 3), bool), np.sign(step[:, 1:]) * np.sign(step[:, :-1]) >= 0],
                                       axis=1)
        # cells where it is not, counted: a box [lo, hi] holds one where cum[hi] - cum[lo + 1] > 0
        self.cum = np.concatenate([np.zeros((K, 1, 3), int), np.cumsum(~self.monotone, axis=1)], axis=1)


def _arc_abs_max(g, t1, t2):
    """``max |g . (cos t, sin t)|`` over ``t`` in ``[t1, t2]`` (``t1 <= t2``), exactly."""
    r, ph = _polar(g)
    hit = np.ceil((t1 - ph) / np.pi) <= np.floor((t2 - ph) / np.pi)
    return r * np.where(hit, 1.0, np.maximum(np.abs(np.cos(t1 - ph)), np.abs(np.cos(t2 - ph))))


def _polar(m):
    """``m`` (.., 2) as its length and angle."""
    return np.hypot(m[..., 0], m[..., 1]), np.arctan2(m[..., 1], m[..., 0])


def _arc_range(r, ph, t1, t2):
    """The range of ``m . (cos t, sin t)`` over ``[t1, t2]``, exactly, ``m`` given as
    :func:`_polar` ``(r, ph)``: (lo, hi)."""
    top = np.ceil((t1 - ph) / (2 * np.pi)) <= np.floor((t2 - ph) / (2 * np.pi))
    bot = np.ceil((t1 - ph - np.pi) / (2 * np.pi)) <= np.floor((t2 - ph - np.pi) / (2 * np.pi))
    e1, e2 = r * np.cos(t1 - ph), r * np.cos(t2 - ph)
    return np.where(bot, -r, np.minimum(e1, e2)), np.where(top, r, np.maximum(e1, e2))


def _imul(a, b):
    # pairwise minima and maxima, not a stack's: the same values, without copying four arrays into one
    p, q, r, s = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
    return np.minimum(np.minimum(p, q), np.minimum(r, s)), np.maximum(np.maximum(p, q), np.maximum(r, s))


def _isub(a, b):
    return a[0] - b[1], a[1] - b[0]


def _iadd(*xs):
    return sum(x[0] for x in xs), sum(x[1] for x in xs)


def _gather(tab, k, boxes) -> dict:
    """What the bound of each box (B, 3, 2) of cell indices at the poses ``k`` (B,) of ``tab`` reads
    from the tables: the arcs' ends, the ends' points, the centre's columns, and the pose's M and F."""
    lo_i, hi_i = boxes[..., 0], boxes[..., 1]  # (B, 3): index of the lengths at the ends
    mid = (lo_i + hi_i) // 2
    if tab.step > 1:  # every index is on its lengths (_resolve): in its own units
        lo_i, hi_i, mid = lo_i // tab.step, hi_i // tab.step, mid // tab.step
    legs, kk = np.arange(3), k[:, None]
    t_a, t_b = tab.theta[kk, lo_i, legs], tab.theta[kk, hi_i, legs]
    t1, t2 = np.minimum(t_a, t_b), np.maximum(t_a, t_b)
    # a leg whose direction is not monotone in the box (B_i on its side's line): any direction
    wild = tab.cum[kk, hi_i, legs] - tab.cum[kk, lo_i + 1, legs] > 0
    wild |= tab.cum_big[kk, hi_i, legs] - tab.cum_big[kk, lo_i, legs] > 0  # a cell lo..hi - 1 turns 90 degrees
    return {"t1": t1, "t2": np.where(wild, t1 + 2 * np.pi, t2), "A1": tab.A[kk, lo_i, legs],
            "A2": tab.A[kk, hi_i, legs], "B": tab.B[k],
            "dmax": np.maximum(tab.rho2[kk, lo_i, legs], tab.rho2[kk, hi_i, legs]),
            "C": np.stack([tab.c[k, mid[:, i], i] for i in range(3)], axis=-1),  # (B, row, leg)
            "a": tab.a[kk, mid, legs], "rho2": tab.rho2[kk, mid, legs], "M": tab.M[k], "M_r": tab.M_polar[0][k],
            "M_ph": tab.M_polar[1][k], "F": tab.F[k]}


#: The coarse tables' spacing, in cells: a box whose ends and middle are all on it reads them (every
#: box at least ``2 COARSE`` cells wide, as the boxes are halves of halves); a narrower one reads the
#: pose's full tables, made the first time a box needs them. The seed's certificates (both signs): 667
#: and 373 poses tabled coarse, none in full, with all three held; 21 held 409 and 237, 70 in full;
#: nothing held 5 and 4, 5 and 3 in full. The figures are the full tables' (the arcs' ends to 1e-12).
COARSE = 8


class TieredTables:
    """The :class:`PoseTables` of the poses asked for, at two resolutions: every :data:`COARSE`-th length
    and every length, each made when first needed, the poses new to it in one evaluation."""

    def __init__(self, model, tr, F, stroke):
        self._args, self._stroke = (model, tr, F), stroke
        self._made = {1: {}, COARSE: {}}

    def tables(self, ks, step: int) -> list:
        """``(tables, index)`` of each pose of ``ks`` at ``step`` (1 or :data:`COARSE`)."""
        made = self._made[step]
        new = [k for k in dict.fromkeys(ks) if k not in made]
        if new:
            tab = PoseTables(*self._args, new, self._stroke, step)
            made.update({k: (tab, j) for j, k in enumerate(new)})
        return [made[k] for k in ks]


def _resolve(items, boxes, who) -> tuple:
    """Each box's tables: its item's, or, when the items are ``(tiers, k)`` of one :class:`TieredTables`,
    the pose's coarse tables unless an end or the middle of the box is off them (then its full ones).
    Returns ``(tables, group, index)``: the distinct tables, each box's among them and its pose's index there."""
    tiers = items[0][0]
    if not isinstance(tiers, TieredTables):
        resolved, at = items, who
    else:
        assert all(t is tiers for t, _ in items), "one TieredTables for every item"
        mid = (boxes[..., 0] + boxes[..., 1]) // 2
        fine = np.any(boxes % COARSE != 0, axis=(1, 2)) | np.any(mid % COARSE != 0, axis=1)
        pairs, at = np.unique(2 * who + fine, return_inverse=True)  # a pose at one resolution
        resolved = [None] * len(pairs)
        for st in (COARSE, 1):  # the poses that need a resolution's tables, tabled together
            js = [j for j, p in enumerate(pairs) if bool(p % 2) == (st == 1)]
            for j, r in zip(js, tiers.tables([items[pairs[j] // 2][1] for j in js], st)):
                resolved[j] = r
    tab_ids = [id(t) for t, _ in resolved]
    first = dict(zip(dict.fromkeys(tab_ids), itertools.count()))
    tables = [resolved[tab_ids.index(t)][0] for t in first]
    return tables, np.array([first[t] for t in tab_ids])[at], np.array([k for _, k in resolved])[at]


def _gather_all(items, boxes, who) -> tuple:
    """:func:`_gather` of every box, box b at pose ``items[who[b]]`` (``(tables, k)``, or ``(tiers, k)``
    of :class:`TieredTables`), in one call a table (the poses tabled together share one), and the boxes'
    order grouped by pose, each pose's in the order given: ``(parts, order)``, the parts of ``boxes[order]``."""
    tables, group, index = _resolve(items, boxes, who)
    src, parts = [], []
    for gi, tab in enumerate(tables):
        on = np.flatnonzero(group == gi)
        src.append(on)
        parts.append(_gather(tab, index[on], boxes[on]))
    src = np.concatenate(src)
    order = np.lexsort((src, who[src]))  # by pose, and a pose's boxes in the order given
    return {name: np.concatenate([x[name] for x in parts])[order] for name in parts[0]}, src[order]


def _evaluate(parts: dict, sign, margin, stroke):
    """For the boxes of :func:`_gather` (of one pose or several, concatenated): each one's lower
    bound (+inf when it is dropped) and the cost at its centre (+inf when the centre is infeasible)."""
    t1, t2, M, F = parts["t1"], parts["t2"], parts["M"], parts["F"]
    # distal strokes: the largest distance at an end, the least to the segment of A_i
    A1, B = parts["A1"], parts["B"]
    seg = parts["A2"] - A1
    u = np.clip(((B - A1) * seg).sum(axis=-1) / np.maximum((seg * seg).sum(axis=-1), 1e-300), 0, 1)
    dmin = np.linalg.norm(A1 + u[..., None] * seg - B, axis=-1)
    out = np.any((parts["dmax"] < stroke[0]) | (dmin > stroke[1]), axis=1)
    # the sign's margin: an enclosure of det = c1 . (c2 x c3), every leg's and row's range at once
    c_lo, c_hi = _arc_range(parts["M_r"], parts["M_ph"], t1[:, :, None], t2[:, :, None])  # (B, leg, row)
    c = [[(c_lo[:, i, r], c_hi[:, i, r]) for r in range(3)] for i in range(3)]
    x23 = [_isub(_imul(c[1][1], c[2][2]), _imul(c[1][2], c[2][1])),
           _isub(_imul(c[1][2], c[2][0]), _imul(c[1][0], c[2][2])),
           _isub(_imul(c[1][0], c[2][1]), _imul(c[1][1], c[2][0]))]
    det = _iadd(*[_imul(c[0][r], x23[r]) for r in range(3)])
    out |= (det[1] < margin) if sign > 0 else (-det[0] < margin)
    # the centre: its columns, forces and feasibility
    C = parts["C"]
    with np.errstate(all="ignore"):
        det_C = np.linalg.det(C)
        Ci = np.linalg.inv(np.where(np.abs(det_C)[:, None, None] > 1e-300, C, np.eye(3)))
        tau2 = (Ci @ F[:, :, None])[..., 0]
        cost = np.max(np.maximum(1.0, np.abs(parts["a"])) * np.abs(tau2), axis=1)
        rho2 = parts["rho2"]
        ok = np.all((rho2 >= stroke[0]) & (rho2 <= stroke[1]), axis=1) & (sign * det_C >= margin)
        value = np.where(ok, cost, np.inf)
        # the bound: w = row j of C^-1, g_i = M_i^T w, max over the arcs of |g_i . n|, every j and i at once
        g = sum(M[:, None, :, r, :] * Ci[:, :, r, None, None] for r in range(3))  # (b, j, i, s)
        den = _arc_abs_max(g, t1[:, None, :], t2[:, None, :]).sum(axis=2)  # (B, j)
        lb = (np.abs(tau2) / den).max(axis=1)
    lb = np.where(np.isfinite(lb), lb, 0.0)
    return np.where(out, np.inf, lb), value


def pose_minimum(tab, k, sign, margin, stroke, held_cells: dict, free, tol=TOL, max_boxes=MAX_BOXES,
                 stop_above=np.inf, min_width: int = 1):
    """Branch and bound at pose ``k``: ``(lower, upper)`` on ``min`` of the largest force over the free
    lengths (whole stroke), the held legs within their cell intervals ``held_cells`` (leg -> (i0, i1)).
    ``upper`` is a value at a box's centre (+inf if none is feasible), ``best`` its base lengths
    (None if none); ``lower`` a proved bound: ``(lower, upper, best)``.
    Stops once ``lower`` is above ``stop_above`` (the caller needs no more). A free length's interval
    is not split below ``min_width`` cells (the held ones' width: finer buys no tighter bound)."""
    return pose_minima([(tab, k)], sign, margin, stroke, held_cells, free, tol, max_boxes, stop_above, min_width)[0]


def pose_minima(items, sign, margin, stroke, held_cells: dict, free, tol=TOL, max_boxes=MAX_BOXES,
                stop_above=np.inf, min_width: int = 1) -> list:
    """:func:`pose_minimum` at several poses at once, ``items`` a list of ``(tables, k)`` (or ``(tiers,
    k)``, :class:`TieredTables`): each pose's boxes are the same and split the same as on its own (so the
    same figures); they are evaluated together, which spares the Python of a round per pose."""
    P = len(items)
    # the first boxes: each free length's stroke cut in FIRST_CUTS (fewer rounds of Python, same boxes)
    cuts = np.linspace(0, CELLS, FIRST_CUTS + 1).astype(int)
    axes = [np.array([held_cells[i]]) if i not in free else np.column_stack([cuts[:-1], cuts[1:]]) for i in range(3)]
    mesh = np.meshgrid(*[np.arange(len(a)) for a in axes], indexing="ij")
    first = np.stack([axes[i][mesh[i].ravel()] for i in range(3)], axis=1)  # (B, 3, 2)
    boxes, who = np.tile(first, (P, 1, 1)), np.repeat(np.arange(P), len(first))
    g = np.linspace(*stroke, CELLS + 1)
    upper, floor, seen, best = np.full(P, np.inf), np.full(P, np.inf), np.zeros(P, int), [None] * P
    done: dict[int, tuple] = {}
    held = [i for i in range(3) if i not in free]
    while boxes.size:
        parts, order = _gather_all(items, boxes, who)  # grouped by pose: the boxes too
        boxes, who = boxes[order], who[order]
        lb, val = _evaluate(parts, sign, margin, stroke)
        seen += np.bincount(who, minlength=P)
        low = np.full(P, np.inf)
        np.minimum.at(low, who, val)
        for q in np.flatnonzero(low < upper):
            j = np.flatnonzero((who == q) & (val == low[q]))[0]  # the first of the pose's least
            upper[q], best[q] = low[q], g[(boxes[j, :, 0] + boxes[j, :, 1]) // 2]
        width = boxes[..., 1] - boxes[..., 0]
        split = (lb < upper[who] * (1 - tol)) & (width[:, free].max(axis=1, initial=0) > max(1, min_width))
        split &= seen[who] < max_boxes
        np.minimum.at(floor, who[~split], lb[~split])
        left = np.full(P, np.inf)
        np.minimum.at(left, who[split], lb[split])
        for q in range(P):  # every box left of a pose above ``stop_above``, or none left: the pose is done
            if q not in done and (min(floor[q], left[q]) > stop_above or not np.isfinite(left[q])):
                done[q] = (min(floor[q], left[q], upper[q]), float(upper[q]), best[q])
        split &= ~np.isin(who, list(done))
        boxes, who = boxes[split], who[split]
        if not boxes.size:
            break
        w = boxes[..., 1] - boxes[..., 0]
        w[:, held] = -1
        leg = np.argmax(w, axis=1)
        lo_half, hi_half = boxes.copy(), boxes.copy()
        r = np.arange(len(boxes))
        m = (boxes[r, leg, 0] + boxes[r, leg, 1]) // 2
        lo_half[r, leg, 1] = m
        hi_half[r, leg, 0] = m
        boxes, who = np.concatenate([lo_half, hi_half]), np.concatenate([who, who])
    return [tuple(float(v) if i < 2 else v for i, v in enumerate(done[q])) for q in range(P)]


#: Poses whose own bound is computed for a box of held lengths: the largest grid values there.
TOP_POSES = 4
#: Poses whose branch and bound run together (fewer rounds of Python; the same figures).
BATCH_POSES = 8
#: Poses at most whose own bound is computed for one box of held lengths.
MAX_POSES = 32
#: The outer branch and bound's tolerance by the number of held lengths: with two or three, the
#: held lengths' boxes within 0.2 % of the best value fill an area or a volume (seed, 11 and 21
#: held: 2,000 boxes did not close it).
HELD_TOL = {0: TOL, 1: TOL, 2: 1e-2, 3: 1e-2}
#: Boxes of held lengths at most in one branch and bound.
MAX_HELD_BOXES = 2_000


def certified_bound(model, tr, F, fixed, stroke, margin, sign, coarse, tol=TOL, max_boxes=MAX_BOXES,
                    held_tol=None, cutoff=np.inf, max_held_boxes=None):
    """A proved lower bound of the relaxation over every pose for ``sign``, ``min_h max_k m_k(h)``,
    and a value of a point of it: ``{"N", "upper_N", "boxes", "poses"}``.

    Any subset of the poses gives a lower bound. For a box of held lengths the poses are taken in
    decreasing grid value at its centre (free lengths on the ``coarse`` grid), at least
    :data:`TOP_POSES` and at most :data:`MAX_POSES` (every one at the finest cells), while one may
    still raise the box's bound, so that as the box shrinks its bound tends to the relaxation's value
    there. The upper value is the largest, over every pose, of those poses' best centres and the
    others' grid values. Without held lengths one box: the poses are independent.

    ``cutoff``: the most the caller needs proved (the other sign's bound: the smaller of the two is the
    figure); a box proved above it is not split further, and ``N`` is then at least ``cutoff`` or below
    it by a proof."""
    free = free_indices(fixed)
    held = [i for i in range(3) if i not in free]
    held_tol = HELD_TOL[len(held)] if held_tol is None else held_tol
    max_held_boxes = MAX_HELD_BOXES if max_held_boxes is None else max_held_boxes
    g = np.linspace(*stroke, CELLS + 1)
    tiers, coarse_tab = TieredTables(model, tr, F, stroke), coarse_tables(model, tr, F, stroke, coarse)
    table_of = lambda ks: [(tiers, k) for k in ks]  # noqa: E731  (tabled when a box first reads them)

    def box_bound(hb, upper):
        """A held box's proved bound, and the value of the point at its centre (None if not taken)."""
        cells = dict(zip(held, hb))
        h_c = np.array([g[(a + b) // 2] for a, b in hb])
        vals = pose_values(model, tr, F, fixed, stroke, margin, coarse, h_c, sign, coarse_tab)
        order = np.argsort(-vals, kind="stable")
        # poses in decreasing grid value, while one may still raise the box's bound: a pose's own
        # bound is at most its grid value (a value of a point), so one below the bound cannot
        lows, ups, done = [0.0], [], []
        finest = not held or max(b - a for a, b in hb) <= 1  # a cell: every pose that may raise it
        queue = [int(k) for k in (order if finest else order[:MAX_POSES])]
        while queue:
            # the next poses that the loop below may take (vals decrease, max(lows) only grows), together:
            # the first TOP_POSES, then those still above the bound so far (looking further ahead ran poses
            # the rule then dropped: with nothing held, each a whole branch and bound; quickstart 19.8 -> 6.9 s)
            n = TOP_POSES - len(done)
            if n <= 0:
                n = sum(1 for _ in itertools.takewhile(lambda k: vals[k] > max(lows) * (1 + tol),
                                                       queue[:BATCH_POSES]))
            chunk, queue = queue[:max(n, 1)], queue[max(n, 1):]
            found = pose_minima(table_of(chunk), sign, margin, stroke, cells, free, tol, max_boxes,
                                stop_above=min(upper, cutoff), min_width=min(b - a for a, b in hb) if held else 1)
            for k, (lo_k, up_k, _) in zip(chunk, found):  # as one pose at a time would have taken them
                if len(done) >= TOP_POSES and vals[k] <= max(lows) * (1 + tol):
                    queue = []
                    break
                lows.append(lo_k)
                ups.append(up_k)
                done.append(k)
                used.add(k)
                if lo_k > min(upper, cutoff):
                    queue = []
                    break
        lb = max(lows)
        # the held lengths at this box's centre: a point of the relaxation
        at = max(max(ups), float(np.delete(vals, done).max(initial=-np.inf))) if lb <= upper else None
        return lb, at, h_c.tolist()

    # best first: the open box of least bound is split next, so that a budget spent leaves the
    # figure (the least bound of the boxes open) as high as that budget can make it
    ties = itertools.count(1)  # equal bounds: the box made first first
    heap = [(0.0, 0, tuple((0, CELLS) for _ in held))]  # (its parent's bound, order, box)
    upper, floor, seen, used, weakest, upper_h = np.inf, np.inf, 0, set(), None, None
    while heap and seen < max_held_boxes:
        if heap[0][0] >= min(upper * (1 - held_tol), cutoff):  # every box open is proved within the tolerance
            break
        parent, _, hb = heapq.heappop(heap)
        seen += 1
        lb, at, h_c = box_bound(hb, upper)
        lb = max(lb, parent)  # the parent's bound covers its part too: a spent budget's figure never falls
        if at is not None and at < upper:
            upper, upper_h = at, h_c
        widest = max(range(len(held)), key=lambda q: hb[q][1] - hb[q][0]) if held else None
        if held and lb < min(upper * (1 - held_tol), cutoff) and hb[widest][1] - hb[widest][0] > 1:
            m = (hb[widest][0] + hb[widest][1]) // 2
            for part in ((hb[widest][0], m), (m, hb[widest][1])):
                heapq.heappush(heap, (lb, next(ties), hb[:widest] + (part,) + hb[widest + 1:]))
        elif lb < floor:
            floor, weakest = lb, [float(g[(a + b) // 2]) for a, b in hb]
    # a box left open is bounded by its parent's bound, which covers it
    left = heap[0][0] if heap else np.inf
    closed = left >= min(upper * (1 - held_tol), cutoff)
    if left < floor:
        floor, weakest = left, [float(g[(a + b) // 2]) for a, b in heap[0][2]]
    return {"N": min(floor, upper), "upper_N": upper, "boxes": seen, "poses": len(used), "closed": bool(closed),
            "weakest_h_m": weakest, "upper_h_m": upper_h}
