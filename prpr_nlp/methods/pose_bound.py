"""A pose's certified bound: branch and bound on its free base lengths (the inner search of
:mod:`~prpr_nlp.methods.certificate`).

At pose ``k``, with the held lengths within given cells, ``m_k = min`` over the free ones of the
largest force. Leg i depends on ``rho_i1`` alone. Its column of ``J2^T`` is ``c_i = M_i n_i2``, with
``n_i2`` the unit vector of the distal leg and ``M_i`` constant at a pose (the force ``n_i2`` and its
moment about the platform's point); ``M_i`` is read from the model's columns at two lengths and
checked at every tabled one. As ``A_i`` slides along its side, ``n_i2`` turns monotonically, so over
an interval of ``rho_i1`` it stays on the arc between its ends; an interval holding a cell where it
turns by 90 degrees or more (``A_i`` passing next to ``B_i``: exact below 180, ambiguous at it) or
turns back is given every direction. A box wide enough reads tables of every eighth length
(:data:`COARSE`): a cell of those is eight over which ``n_i2`` turns one way, so the rules hold for it
as for one cell. For any ``w``, ``w . F = sum_i tau2_i (w . c_i)`` (Eq. 2), so

    max_i |tau2_i| >= |w . F| / sum_i max_(n on arc_i) |(M_i^T w) . n|,

and the maximum over an arc is exact. With ``w`` a row of ``C^-1`` at the box's centre (``C`` the
three columns; of its adjugate, as the bound does not depend on ``w``'s scale), the bound tends to
the centre's ``|tau2_j|`` as the box shrinks. ``|tau1_i| = |a_i| |tau2_i| <= |tau2_i|`` (Eq. 4), so it
bounds the largest of the six forces. A box is dropped where a
distal length leaves its stroke everywhere in it, where ``s det(J2)`` stays below the margin
everywhere in it (interval arithmetic on ``c1 . (c2 x c3)``), or where its bound reaches a value found
at a box's centre. What is left, split down to the tables' cells, bounds every point below: the
bound holds for continuous base lengths, not only for tabled ones.
"""

from __future__ import annotations

import itertools

import numpy as np

from .dp_initialiser import cross3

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
        nv = self.n = d / self.rho2[..., None]  # n_i2 [k, x, leg, xy]: the arcs' ends
        self.A = ev["A"].reshape(K, n, 2, 3).transpose(0, 1, 3, 2)
        self.B = ev["B"].reshape(K, n, 2, 3).transpose(0, 1, 3, 2)[:, 0]  # [k, leg, xy]: B_i is the pose's
        self.a = ev["a_diag"].reshape(K, n, 3)
        # c = M n: M from the two ends, then checked at every length (else no certificate)
        Nab = np.stack([nv[:, 0], nv[:, -1]], axis=-1)  # [k, leg, xy, 2]
        Cab = np.stack([self.c[:, 0], self.c[:, -1]], axis=-1)  # [k, leg, row, 2]
        self.M = Cab @ np.linalg.inv(Nab)  # [k, leg, 3, 2]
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


def _cross(u, v):
    """The z component of ``u x v`` for 2-vectors (.., 2)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _dot(u, v):
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def _arc_abs_max(g, n1, n2, span):
    """``max |g . n|`` over the unit vectors ``n`` of the arc turning counterclockwise by ``span`` from
    ``n1`` to ``n2``, exactly. It is ``|g|`` where the arc holds the direction of ``g`` or of ``-g``
    (always once ``span >= pi``; below, where ``n1 x g`` and ``g x n2`` have one sign: the arc is the
    intersection of two half planes), else the larger at its ends. No angles: a turn's cosine and the
    angle of ``g`` cost a transcendental each, every box and leg."""
    a, b = _cross(n1, g), _cross(g, n2)
    return np.where((span >= np.pi) | (a * b >= 0), np.hypot(g[..., 0], g[..., 1]),
                    np.maximum(np.abs(_dot(g, n1)), np.abs(_dot(g, n2))))


def _arc_range(m, n1, n2, span):
    """The range of ``m . n`` over the arc of :func:`_arc_abs_max`, exactly: (lo, hi). The top is ``|m|``
    where the arc holds the direction of ``m``: below ``pi``, where ``n1 x m >= 0`` and ``m x n2 >= 0``;
    from ``pi`` on, unless ``m`` is strictly inside the rest of the circle (shorter than ``pi``); a whole
    circle (``2 pi``) holds every direction. The bottom likewise with ``-m``."""
    a, b = _cross(n1, m), _cross(m, n2)
    e1, e2, r = _dot(m, n1), _dot(m, n2), np.hypot(m[..., 0], m[..., 1])
    small, whole = span < np.pi, span >= 2 * np.pi
    top = whole | np.where(small, (a >= 0) & (b >= 0), ~((a < 0) & (b < 0)))
    bot = whole | np.where(small, (a <= 0) & (b <= 0), ~((a > 0) & (b > 0)))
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
    ccw = (t_b >= t_a)[..., None]  # the arc from n1 to n2 turns counterclockwise
    n_a, n_b = tab.n[kk, lo_i, legs], tab.n[kk, hi_i, legs]
    # a leg whose direction is not monotone in the box (B_i on its side's line): any direction
    wild = tab.cum[kk, hi_i, legs] - tab.cum[kk, lo_i + 1, legs] > 0
    wild |= tab.cum_big[kk, hi_i, legs] - tab.cum_big[kk, lo_i, legs] > 0  # a cell lo..hi - 1 turns 90 degrees
    return {"n1": np.where(ccw, n_a, n_b), "n2": np.where(ccw, n_b, n_a),
            "span": np.where(wild, 2 * np.pi, np.abs(t_b - t_a)), "A1": tab.A[kk, lo_i, legs],
            "A2": tab.A[kk, hi_i, legs], "B": tab.B[k],
            "dmax": np.maximum(tab.rho2[kk, lo_i, legs], tab.rho2[kk, hi_i, legs]),
            "C": np.stack([tab.c[k, mid[:, i], i] for i in range(3)], axis=-1),  # (B, row, leg)
            "a": tab.a[kk, mid, legs], "rho2": tab.rho2[kk, mid, legs], "M": tab.M[k], "F": tab.F[k]}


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
    n1, n2, span, M, F = parts["n1"], parts["n2"], parts["span"], parts["M"], parts["F"]
    # distal strokes: the largest distance at an end, the least to the segment of A_i
    A1, B = parts["A1"], parts["B"]
    seg = parts["A2"] - A1
    u = np.clip(((B - A1) * seg).sum(axis=-1) / np.maximum((seg * seg).sum(axis=-1), 1e-300), 0, 1)
    dmin = np.linalg.norm(A1 + u[..., None] * seg - B, axis=-1)
    out = np.any((parts["dmax"] < stroke[0]) | (dmin > stroke[1]), axis=1)
    # the sign's margin: an enclosure of det = c1 . (c2 x c3), every leg's and row's range at once
    c_lo, c_hi = _arc_range(M, n1[:, :, None], n2[:, :, None], span[:, :, None])  # (B, leg, row)
    c = [[(c_lo[:, i, r], c_hi[:, i, r]) for r in range(3)] for i in range(3)]
    x23 = [_isub(_imul(c[1][1], c[2][2]), _imul(c[1][2], c[2][1])),
           _isub(_imul(c[1][2], c[2][0]), _imul(c[1][0], c[2][2])),
           _isub(_imul(c[1][0], c[2][1]), _imul(c[1][1], c[2][0]))]
    det = _iadd(*[_imul(c[0][r], x23[r]) for r in range(3)])
    out |= (det[1] < margin) if sign > 0 else (-det[0] < margin)
    # the centre: its columns, forces and feasibility
    C = parts["C"]
    c0, c1, c2 = C[..., 0], C[..., 1], C[..., 2]
    # C^-1's rows times det(C): c1 x c2, c2 x c0, c0 x c1 (each row j of it is a w below, whose scale
    # does not change the bound; written out, as np.linalg.inv of 3 x 3 matrices took 16 % of it)
    W = np.stack([cross3(c1, c2), cross3(c2, c0), cross3(c0, c1)], axis=1)  # (B, j, row)
    det_C = (c0 * W[:, 0]).sum(axis=-1)
    wF = (W * F[:, None, :]).sum(axis=-1)  # (B, j): det(C) tau2_j
    with np.errstate(all="ignore"):
        tau2 = wF / det_C[:, None]
        cost = np.max(np.maximum(1.0, np.abs(parts["a"])) * np.abs(tau2), axis=1)
        rho2 = parts["rho2"]
        ok = np.all((rho2 >= stroke[0]) & (rho2 <= stroke[1]), axis=1) & (sign * det_C >= margin)
        value = np.where(ok, cost, np.inf)
        # the bound: w = row j of W, g_i = M_i^T w, max over the arcs of |g_i . n|, every j and i at once
        nb = len(C)
        g = (W @ M.transpose(0, 2, 1, 3).reshape(nb, 3, 6)).reshape(nb, 3, 3, 2)  # (B, j, i, s)
        den = _arc_abs_max(g, n1[:, None], n2[:, None], span[:, None]).sum(axis=2)  # (B, j)
        lb = (np.abs(wF) / den).max(axis=1)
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


def pose_minima(items, sign, margin, stroke, held_cells, free, tol=TOL, max_boxes=MAX_BOXES,
                stop_above=np.inf, min_width=1) -> list:
    """:func:`pose_minimum` at several poses at once, ``items`` a list of ``(tables, k)`` (or ``(tiers,
    k)``, :class:`TieredTables`): each pose's boxes are the same and split the same as on its own (so the
    same figures); they are evaluated together, which spares the Python of a round per pose.
    ``held_cells``, ``stop_above`` and ``min_width`` are each one for every item or a list of one an item
    (the poses of several boxes of held lengths: :func:`~prpr_nlp.methods.certificate.certified_bound`)."""
    P = len(items)
    per_item = lambda v: list(v) if isinstance(v, (list, tuple)) or np.ndim(v) else [v] * P  # noqa: E731
    held_cells, stop_above = per_item(held_cells), np.asarray(per_item(stop_above), float)
    min_width = np.maximum(1, np.asarray(per_item(min_width), int))
    # the first boxes: each free length's stroke cut in FIRST_CUTS (fewer rounds of Python, same boxes)
    cuts = np.linspace(0, CELLS, FIRST_CUTS + 1).astype(int)
    free_axes = [np.column_stack([cuts[:-1], cuts[1:]]) for _ in free]
    mesh = np.meshgrid(*[np.arange(len(a)) for a in free_axes], indexing="ij")
    first = np.zeros((mesh[0].size if free else 1, 3, 2), int)  # (B, 3, 2): the held cells filled in below
    for j, i in enumerate(free):
        first[:, i] = free_axes[j][mesh[j].ravel()]
    boxes, who = np.tile(first, (P, 1, 1)), np.repeat(np.arange(P), len(first))
    held = [i for i in range(3) if i not in free]
    for i in held:
        boxes[:, i] = np.array([cells[i] for cells in held_cells])[who]
    g = np.linspace(*stroke, CELLS + 1)
    upper, floor, seen, best = np.full(P, np.inf), np.full(P, np.inf), np.zeros(P, int), [None] * P
    done: dict[int, tuple] = {}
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
        split = (lb < upper[who] * (1 - tol)) & (width[:, free].max(axis=1, initial=0) > min_width[who])
        split &= seen[who] < max_boxes
        np.minimum.at(floor, who[~split], lb[~split])
        left = np.full(P, np.inf)
        np.minimum.at(left, who[split], lb[split])
        for q in range(P):  # every box left of a pose above ``stop_above``, or none left: the pose is done
            if q not in done and (min(floor[q], left[q]) > stop_above[q] or not np.isfinite(left[q])):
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
