"""A certified lower bound of the relaxation: branch and bound on the base lengths (issue 13, section 4).

The relaxation of :mod:`~prpr_nlp.methods.lower_bound` drops the coupling between poses; at a subset
``S`` of the poses its value is ``min_h max_(k in S) m_k(h)``, ``m_k(h)`` pose k's least largest force
over its free base lengths with the held ones at ``h``, and it is at most the NLP's. The grid search
and IPOPT find values of points of it: upper estimates of that minimum. Here a lower one, proved.

The held lengths are searched by branch and bound over boxes of cells (this module); for a box, each
pose's own bound over its free lengths is a branch and bound too (:mod:`~prpr_nlp.methods.pose_bound`,
which says why a box's bound holds for every length in it), and the box's bound is the largest of its
poses'. Boxes are taken best first, :data:`HELD_BATCH` at a time, and the poses of a batch are bounded
together, round by round.
"""

from __future__ import annotations

import heapq
import itertools

import numpy as np

from ..model.combinations import free_indices
from .pose_bound import CELLS, MAX_BOXES, TOL, TieredTables, pose_minima
from .relaxation import LegTables, coarse_tables, pose_values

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


#: Boxes of held lengths taken from the heap at once, best first, their poses bounded together: with two
#: or three held lengths a box's poses are a few branch and bounds of a few rounds each, and a round's
#: Python, not its arrays, was the cost (seed, 11 and 21 held: 771 boxes, 18 ms each, 4,912 rounds).
#: A box of a batch is bounded as on its own, with the best value found before the batch.
HELD_BATCH = 8


#: The golden ratio's fractional part: the points ``k SPREAD mod 1``, k = 0, 1, 2 ..., are evenly
#: spread over [0, 1) however many are taken (Weyl's sequence, of least discrepancy for this ratio).
SPREAD = 0.6180339887498949


def _spread_infeasible(order, n_inf: int):
    """``order`` (poses by decreasing grid value) with its first ``n_inf``, the poses where the box's
    centre is infeasible (+inf; in increasing pose order), spread over the trajectory instead.

    Consecutive poses are alike: the first :data:`MAX_POSES` by index, the start of the path, exclude
    much the same part of a box, and one that no pose excludes whole stays open however many of them
    are bounded. Poses far apart exclude different parts. Seed, all three held, sign -1, 500 boxes:
    201.12 N not closed by index (the figure 173.43 N, 55 % below the result); spread, closed at
    209 boxes, 386.62 N (docs/whole_trajectory_evidence.md, section 23)."""
    if n_inf > 1:
        head = order[:n_inf].copy()
        order = order.copy()
        # the k-th taken is the pose at the rank of frac(k SPREAD) among the n_inf: the first m taken,
        # for every m, are near the m points k SPREAD mod 1 of [0, 1), which are evenly spread
        rank = np.argsort(np.argsort((np.arange(n_inf) * SPREAD) % 1.0, kind="stable"), kind="stable")
        order[:n_inf] = head[rank]
    return order


def certified_bound(model, tr, F, fixed, stroke, margin, sign, coarse, tol=TOL, max_boxes=MAX_BOXES,
                    held_tol=None, cutoff=np.inf, max_held_boxes=None, batch=None):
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
    it by a proof. ``batch``: boxes bounded together (:data:`HELD_BATCH`; 1, one at a time)."""
    free = free_indices(fixed)
    held = [i for i in range(3) if i not in free]
    held_tol = HELD_TOL[len(held)] if held_tol is None else held_tol
    max_held_boxes = MAX_HELD_BOXES if max_held_boxes is None else max_held_boxes
    batch = HELD_BATCH if batch is None else batch
    if not (isinstance(batch, (int, np.integer)) and batch >= 1):
        raise ValueError(f"batch: must be an integer of at least 1, got {batch!r}")
    g = np.linspace(*stroke, CELLS + 1)
    tiers, coarse_tab = TieredTables(model, tr, F, stroke), coarse_tables(model, tr, F, stroke, coarse)

    def box_bounds(hbs, upper):
        """Each box's proved bound, the value of the point at its centre (None if not taken) and the
        centre, the poses of every box bounded together: round by round, each box takes the next poses
        it would take on its own."""
        h_cs = [np.array([g[(a + b) // 2] for a, b in hb]) for hb in hbs]
        at_h = LegTables(model, tr, F, np.concatenate(h_cs), stroke) if held else None  # one model call
        stop = min(upper, cutoff)
        boxes = []
        for j, (hb, h_c) in enumerate(zip(hbs, h_cs)):
            vals = pose_values(model, tr, F, fixed, stroke, margin, coarse, h_c, sign, coarse_tab,
                               (at_h, j * len(held)))
            order = _spread_infeasible(np.argsort(-vals, kind="stable"), int(np.isposinf(vals).sum()))
            # poses in decreasing grid value, while one may still raise the box's bound: a pose's own
            # bound is at most its grid value (a value of a point), so one below the bound cannot
            finest = not held or max(b - a for a, b in hb) <= 1  # a cell: every pose that may raise it
            boxes.append({"cells": dict(zip(held, hb)), "vals": vals, "lows": [0.0], "ups": [], "done": [],
                          "queue": [int(k) for k in (order if finest else order[:MAX_POSES])],
                          "width": min(b - a for a, b in hb) if held else 1})
        while True:
            asks = []
            for b in boxes:
                if not b["queue"]:
                    continue
                # the next poses that the loop below may take (vals decrease, max(lows) only grows), together:
                # the first TOP_POSES, then those still above the bound so far (looking further ahead ran poses
                # the rule then dropped: with nothing held, each a whole branch and bound; quickstart 19.8 -> 6.9 s)
                n = TOP_POSES - len(b["done"])
                if n <= 0:
                    n = sum(1 for _ in itertools.takewhile(lambda k: b["vals"][k] > max(b["lows"]) * (1 + tol),
                                                           b["queue"][:BATCH_POSES]))
                chunk, b["queue"] = b["queue"][:max(n, 1)], b["queue"][max(n, 1):]
                asks.append((b, chunk))
            if not asks:
                break
            found = iter(pose_minima([(tiers, k) for _, chunk in asks for k in chunk], sign, margin, stroke,
                                     [b["cells"] for b, chunk in asks for _ in chunk], free, tol, max_boxes,
                                     stop_above=stop, min_width=[b["width"] for b, chunk in asks for _ in chunk]))
            for b, chunk in asks:
                for k, (lo_k, up_k, _) in zip(chunk, [next(found) for _ in chunk]):
                    # as one pose at a time would have taken them
                    if len(b["done"]) >= TOP_POSES and b["vals"][k] <= max(b["lows"]) * (1 + tol):
                        b["queue"] = []
                        break
                    b["lows"].append(lo_k)
                    b["ups"].append(up_k)
                    b["done"].append(k)
                    used.add(k)
                    if lo_k > stop:
                        b["queue"] = []
                        break
        out = []
        for b, h_c in zip(boxes, h_cs):
            lb = max(b["lows"])
            # the held lengths at this box's centre: a point of the relaxation
            at = (max(max(b["ups"]), float(np.delete(b["vals"], b["done"]).max(initial=-np.inf)))
                  if lb <= upper else None)
            out.append((lb, at, h_c.tolist()))
        return out

    # best first: the open box of least bound is split next, so that a budget spent leaves the
    # figure (the least bound of the boxes open) as high as that budget can make it
    ties = itertools.count(1)  # equal bounds: the box made first first
    heap = [(0.0, 0, tuple((0, CELLS) for _ in held))]  # (its parent's bound, order, box)
    upper, floor, seen, used, weakest, upper_h = np.inf, np.inf, 0, set(), None, None
    while heap and seen < max_held_boxes:
        limit = min(upper * (1 - held_tol), cutoff)
        if heap[0][0] >= limit:  # every box open is proved within the tolerance
            break
        taken = []
        while heap and heap[0][0] < limit and len(taken) < min(batch, max_held_boxes - seen):
            taken.append(heapq.heappop(heap))
        seen += len(taken)
        for (parent, _, hb), (lb, at, h_c) in zip(taken, box_bounds([t[2] for t in taken], upper)):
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
