"""Evidence of how close to optimal ``global`` is: a lower bound per combination.

The bound is the value of the problem without the coupling between poses (no velocity
limits, no leg swing), so that each pose is at its own best with the held lengths
shared: a relaxation of the whole-trajectory NLP, whose value no trajectory can beat.
docs/whole_trajectory_evidence.md says what it does and does not prove.
"""

from __future__ import annotations

import time

import numpy as np

from ..evaluation.feasibility import feasibility_violation
from ..evaluation.metrics import actuator_arrays, max_force, pose_table
from ..model.combinations import free_indices
from .certificate import CELLS, TOL, certified_bound
from .relaxation import best_point, pose_values
from .settings import GlobalSettings
from .whole_trajectory import WholeTrajectoryNLP, verdict

#: The lower bound refines the poses whose grid value is within this factor of the largest,
#: in up to BOUND_ROUNDS rounds, each adding at most BOUND_ADD poses (the largest grid values
#: first: seen, 11 and 21 held, a round that added every pose above the refined value grew
#: to 704 poses and took 224 s).
BOUND_WITHIN, BOUND_ROUNDS, BOUND_ADD = 0.95, 4, 64
#: Wall-time net of a bound solve: the bound is a figure in the stats, never the solution, so a
#: net that binds changes no result (seen: the uncoupled NLP over all 801 poses with 11 held,
#: 21 iterations in 600 s; on the deciding poses only, at most BOUND_ADD more a round, it takes
#: seconds). Its budget is counted in iterations, so that it is repeatable; the net is a safety net.
BOUND_WALL_S = 10.0
#: Iterations of a bound solve (seen: 500 without convergence with 21 held, 140 poses; 12 to 71 elsewhere).
BOUND_MAX_ITER = 150
#: Grid points a pose of the fine windows around the DP grid's best held lengths (relaxation.best_point).
BOUND_WINDOW_POINTS = 30_000
#: A pose outside the refined ones is added when its value exceeds the refined value by this (relative).
BOUND_TOL = 1e-6


def lower_bound(scenario, case, model, tr, F, stats, result=None, known=()):
    """``(estimate, proved)``: the value of the best point found of the relaxation below, and the
    certificate's bound of it (``solver.certify_bound``; else None).

    The relaxation is the problem without coupling between poses (no velocity limits, no leg-swing limit;
    each pose's best on its own, the held lengths shared, one sign of det(J2) kept at
    every pose), at the poses only: its value is at most the NLP's, whatever
    ``segment_points``.

    Per sign, its best grid point (:func:`~prpr_nlp.methods.relaxation.best_point`: the held
    lengths on ``bound_grid_m`` around the DP grid's best ones, the free lengths on the DP's grid
    and, for the best few, on the fine grid) is refined by IPOPT on the poses that decide it
    (value within :data:`BOUND_WITHIN` of the largest); the poses above the round's figure at the
    held lengths of its best IPOPT solution are added, at most :data:`BOUND_ADD` a round, until
    there are none (a subset's value is a relaxation too). Every point of the relaxation restricted to those poses
    gives a value: the grid point itself, each IPOPT solution that passes the checks, the result
    ``(rho1 (N, 3), sign)`` and every other trajectory in ``known`` (``[(rho1, sign)]``, the
    candidates the method verified) that keeps the margin there (to 1e-6 in det(J2)). So the figure
    is never above the grid point's value nor any of those trajectories' forces; the bound is the
    smaller of the two signs' (a sign with neither a grid point nor a trajectory is left out).
    Each solve uses IPOPT's monotone barrier update, and the adaptive one if that fails
    (each failed on one combination of the seed where the other converged).
    A local refinement of a grid value: not a certificate (see docs/whole_trajectory_evidence.md)."""
    t0 = time.perf_counter()
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    lo, hi = scenario.manipulator.stroke_m
    points = best_point(model, tr, F, case.fixed, (lo, hi), margin, s.dp_grid_m, s.bound_grid_m,
                        BOUND_WINDOW_POINTS)
    grid_s = time.perf_counter() - t0

    def force(r):  # each pose's largest |tau| and det(J2)
        steps = pose_table(model, tr, F, r)
        return np.abs(actuator_arrays(steps)[1]).max(axis=1), steps["det_J2"]

    # the result first (IPOPT's first start); it is usually one of ``known`` too: once
    trajectories = ([result] if result is not None else []) + [k for k in known
                                                               if result is None or k[0] is not result[0]]
    held = [i for i in range(3) if i not in free_indices(case.fixed)]
    per_sign = {}
    for sg in sorted(set(points) | {float(t[1]) for t in trajectories}):
        # the largest |tau| of each verified trajectory of this sign at each pose, once: its value on
        # any subset of the poses where it keeps the margin (the result first: IPOPT's first start)
        own = [(r, *force(r)) for r, sg_r in trajectories if sg_r == sg]
        if sg in points:
            grid_value, _, per_pose, x = points[sg]
        else:  # no grid point of this sign, but a trajectory that keeps the margin stands for it
            kept = [o for o in own if np.all(sg * o[2] >= margin - 1e-6)]
            if not kept:
                continue
            grid_value, (x, per_pose, _) = None, kept[0]
        S_ = np.flatnonzero(per_pose >= BOUND_WITHIN * per_pose.max())
        entry = {"grid_N": grid_value, "N": None, "iterations": 0, "solves": 0, "rounds": 0, "poses_refined": 0,
                 "solve_s": 0.0, "every_pose": False}
        verdicts = []
        starts = [r for r, _, _ in own[:1]] + ([] if own and x is own[0][0] else [x])  # the same start once
        for rnd in range(BOUND_ROUNDS):
            sub = tr.subset(S_)
            nlp = WholeTrajectoryNLP(model, case.fixed, sub, F[S_], (lo, hi), scenario.manipulator.max_speed_m_s,
                                     margin, "condensed", "none",
                                     {"ipopt.max_iter": BOUND_MAX_ITER,
                                      "ipopt.max_wall_time": min(s.ipopt_max_wall_s, BOUND_WALL_S)},
                                     coupled=False)
            # the grid point and the known trajectories, restricted to these poses, are points of
            # the relaxation: their largest force there is a value
            refined = []
            values = [float(per_pose[S_].max())] + [float(f[S_].max()) for _, f, det in own
                                                    if np.all(sg * det[S_] >= margin - 1e-6)]
            for r0 in starts:
                for monotone in (True, False):
                    r, _, st = nlp.solve(r0[S_], sg, stage=0, warm=True, monotone=monotone)
                    steps = pose_table(model, sub, F[S_], r)
                    ok = (st["success"] and np.all(np.isfinite(steps["det_J2"]))
                          and np.all(sg * steps["det_J2"] >= margin - 1e-6)
                          and feasibility_violation(steps, sub, (lo, hi), np.inf, model.manipulator) is None)
                    entry["iterations"] += st["iterations"]
                    entry["solves"] += 1
                    entry["solve_s"] += st["solve_s"]
                    verdicts.append(verdict(st))
                    if ok:
                        values.append(max_force(steps))
                        refined.append((values[-1], r[0]))
                        break
            entry.update(N=min(values), poses_refined=int(S_.size), rounds=entry["rounds"] + 1)
            # the other poses at the held lengths of the best refinement (or of the grid point): a
            # refined h may leave poses outside S_ far above its value (seen, 11 and 31 held: 293.7 N
            # on 101 poses, where the grid point's poses said nothing)
            at = per_pose if not refined or not held else pose_values(
                model, tr, F, case.fixed, (lo, hi), margin, s.dp_grid_m, min(refined, key=lambda v: v[0])[1][held], sg)
            more = np.setdiff1d(np.flatnonzero(at > entry["N"] * (1 + BOUND_TOL)), S_)
            if not more.size:  # every other pose's grid value, an upper estimate of its own, is below the figure
                entry["every_pose"] = True
                break
            if rnd == BOUND_ROUNDS - 1:  # the rounds ran out: the figure is the refined poses' only
                break
            S_ = np.union1d(S_, more[np.argsort(-at[more], kind="stable")][:BOUND_ADD])
        entry["ipopt"] = ", ".join(dict.fromkeys(verdicts))  # the distinct verdicts, in order
        per_sign["+" if sg > 0 else "-"] = entry
    vals = [v["N"] for v in per_sign.values()]
    bound = None if not vals or None in vals else min(vals)
    stats["lower_bound"] = {"grid_m": s.dp_grid_m, "bound_grid_m": s.bound_grid_m, "window_points": BOUND_WINDOW_POINTS,
                            "grid_s": grid_s, "signs": per_sign, "s": time.perf_counter() - t0}
    if s.certify_bound:
        # the sign of the lower estimate first: the other then needs proving only up to its bound
        found = {1.0 if k == "+" else -1.0: v["N"] for k, v in per_sign.items() if v["N"] is not None}
        first = min(found, key=found.get) if found else 1.0
        return bound, _certify(model, tr, F, case.fixed, (lo, hi), margin, s.dp_grid_m, stats, first,
                               s.certify_boxes)
    return bound, None


def _certify(model, tr, F, fixed, stroke, margin, coarse, stats, first=1.0, boxes=None):
    """The proved bound of the relaxation (:func:`~prpr_nlp.methods.certificate.certified_bound`), both
    signs of det(J2) (a sign without a point of it is proved empty: +inf), sign ``first`` first and the
    other only up to its bound; ``stats["lower_bound"]["certified"]`` says how. None if the model's
    columns are not of the form it assumes."""
    t0 = time.perf_counter()
    out = {"cells": CELLS, "tol": TOL, "max_held_boxes": boxes, "signs": {}}
    try:
        cutoff = np.inf
        for sg in sorted((1.0, -1.0), key=lambda v: v != first):  # the other sign needs proving only to the first's
            r = certified_bound(model, tr, F, fixed, stroke, margin - 1e-6, sg, coarse, cutoff=cutoff,
                                max_held_boxes=boxes)
            out["signs"]["+" if sg > 0 else "-"] = r
            cutoff = min(cutoff, r["N"])
    except ArithmeticError as exc:
        out["error"] = str(exc)
    out["s"] = time.perf_counter() - t0
    stats["lower_bound"]["certified"] = out
    return None if "error" in out else min(v["N"] for v in out["signs"].values())
