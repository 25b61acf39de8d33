"""The path's mesh refinement of method ``global`` (issue 13, section 1): points at the peaks.

With ``segment_points`` 0 (the default) no point is on every segment; the refinement adds, pass after
pass, a point at the peak of each segment whose force between the poses exceeds the NLP's ``t`` (and
evenly spaced ones there and on the segments beside it), and solves again, warm; the pass of lowest
force along the whole path is kept (:func:`refine`). The lowest path of another verified candidate is
refined too (:func:`lowest_path`), and so is the path of the DP that charges one interior point a
segment (:func:`segment_start`). docs/formulation.md, "Segment points and the refinement".
"""

from __future__ import annotations

import time

import numpy as np

from .candidate_check import CHECK_TIME, check, crossing_segments, path_force, peaks, points
from .dp_initialiser import grid
from .global_starts import grid_label, segment_starts
from .settings import GlobalSettings
from .whole_trajectory import WholeTrajectoryNLP, verdict


def record(st, res) -> dict:
    """What the stats keep of one IPOPT solve: its verdict, iterations, time and checked force."""
    return {"ipopt": verdict(st), "iterations": st["iterations"], "solve_s": st["solve_s"],
            "result_N": None if res is None else res[0]}


#: Every NLP built for the case in hand (their build_s, nlpsol creations included, sum to the stats' build_s).
BUILT: list = []


def build(scenario, case, model, tr, F, extra=None, points: int | None = None) -> WholeTrajectoryNLP:
    s = GlobalSettings.of(scenario)
    points = s.segment_points if points is None else points
    BUILT.append(WholeTrajectoryNLP(model, case.fixed, tr, F, scenario.manipulator.stroke_m,
                              scenario.manipulator.max_speed_m_s, s.guard_margin, s.formulation,
                              s.second_stage,
                              {"ipopt.max_iter": s.ipopt_max_iter, "ipopt.max_wall_time": s.ipopt_max_wall_s},
                              s.max_leg_swing_deg, points, extra))
    return BUILT[-1]




#: Evenly spaced points added, besides its peak, on a segment the refinement picks: stage 1
#: moves a peak along its segment once a point pins it. Seed, 31 held, one point a segment, four
#: passes (docs/whole_trajectory_evidence.md, section 11): the path 0.19 % above ``t`` with the
#: peak alone, 0.01 % with these points; with them every combination within 0.21 %.
#: (0 was chosen when the points' interpolation was wrong: once any point's u is not 1/2, other
#: points' weights were wrong too.) A point already there is not added twice (``segment_grid``).
REFINE_DENSE = 3


#: The refinement alone stops once this many passes in a row ended above the lowest path so far: a
#: walk to a worse basin does not come back (configs/spiral_opposite.yaml, nothing held: 276.6 N after
#: the first pass, then 294.7, 292.4, 294.0, 291.2 and 290.8 N, the last pass 152 iterations in 434 s;
#: 31 held: 278.8 and 290.5 N from 278.5 N). On the seed no pass is cut: nothing held's passes go
#: 266.4, 262.5, 261.4, 261.5, 261.4 N from 265.8 N (docs/whole_trajectory_evidence.md, section 17).
REFINE_PATIENCE = 2


#: Segments on either side of one the refinement picks that get its points too (their own peaks).
REFINE_NEIGHBOURS = 1


def with_peaks(nlp, bad, u):
    """The refinement's points ``(k, u)``: ``nlp``'s, then on each segment of ``bad`` and the
    :data:`REFINE_NEIGHBOURS` on either side its peak ``u`` and :data:`REFINE_DENSE` evenly spaced points
    (a solve can move a peak along its segment, and to the next one). A neighbour's peak is often at a pose
    (``u`` 0 or 1), where its point repeats the pose's rows; left out, the passes walked elsewhere and
    ended higher (the opposite force, 11 held: 357.49 -> 358.93 N along the path; evidence section 24)."""
    dense = np.arange(1, REFINE_DENSE + 1) / (REFINE_DENSE + 1)
    bad = np.unique(np.clip(np.concatenate([bad + d for d in range(-REFINE_NEIGHBOURS, REFINE_NEIGHBOURS + 1)]),
                            0, len(u) - 1))
    return (np.concatenate([nlp.segment_k, bad, np.repeat(bad, dense.size)]),
            np.concatenate([nlp.segment_u, u[bad], np.tile(dense, bad.size)]))


def solve_retried(scenario, model, tr, F, nlp, rho1, sg, stats, entry):
    """Stage 1 on ``nlp`` from ``rho1``, warm, with IPOPT's monotone update, and, when IPOPT did not converge
    (but was neither stopped by the divergence monitor nor by the wall-time net), again with its adaptive
    one, kept if that converges to a verified solution, as stage 1's starts are. Returns ``(rho1, IPOPT's
    stats, check)``; ``entry`` gets :func:`record`'s fields (and ``monotone``/``adaptive``, ``update``).
    Why: configs/spiral_opposite.yaml, 31 held: the first pass ran out of its 500 iterations, and the
    poses' optimum was kept, 2.6 % above its poses along the path."""
    margin = GlobalSettings.of(scenario).guard_margin
    r, _, st = nlp.solve(rho1, sg, stage=0, warm=True, monotone=True)
    res = check(model, tr, F, r, scenario, margin, points(nlp))
    stats["stage1_solve_s"] += st["solve_s"]
    if not st["success"] and not st["multipliers_diverging"] and st["return_status"] != "Maximum_WallTime_Exceeded":
        r2, _, st2 = nlp.solve(rho1, sg, stage=0, warm=True, monotone=False)
        res2 = check(model, tr, F, r2, scenario, margin, points(nlp))
        stats["stage1_solve_s"] += st2["solve_s"]
        if st2["success"] and res2 is not None:
            entry.update(monotone=record(st, res), update="adaptive")
            r, st, res = r2, st2, res2
        else:
            entry["adaptive"] = record(st2, res2)
    entry.update(record(st, res))
    return r, st, res


def refine(scenario, case, model, tr, F, nlp, force, label, rho1, sg, stats, lowest_path: bool = False):
    """Mesh refinement: while some segment's between-pose force (as
    :func:`~prpr_nlp.results.max_force_between_steps` finds it) exceeds ``t`` by more
    than ``segment_tol``, add a point at the peak of each such segment (and
    :data:`REFINE_DENSE` evenly spaced ones) and solve again, warm, from the last solution.
    Returns the last NLP and its verified solution; with ``lowest_path`` (the refinement alone,
    no point on every segment), the one of lowest force along the path, the start's included
    (``stats["segment_refine_kept"]``: the passes behind it), stopping once :data:`REFINE_PATIENCE`
    passes in a row found no lower one."""
    s = GlobalSettings.of(scenario)
    passes = []
    best, worse = None, 0
    pending = (np.zeros(0, int), np.zeros(0))  # points the next pass adds: see the end of the loop
    for i in range(s.segment_refine + lowest_path):  # with lowest_path, a last look at the last pass's path
        peak, u, _ = peaks(model, tr, F, rho1, s.between_step_samples)
        if lowest_path:
            # the passes' paths are not monotone: a pinned peak moves to the next segment, and a
            # solve may walk to a worse basin (seen: configs/spiral_opposite.yaml, nothing held,
            # 277.9 -> 276.6 -> 294.7 N; the seed, nothing held, 265.8 -> 266.4 -> 262.5 N)
            if passes:
                passes[-1]["after_N"] = None if "crossing" in passes[-1] else float(peak.max())
            improved = best is None or peak.max() < best[0]
            if improved:
                best = (peak.max(), len(passes), nlp, force, label, rho1, sg)
            worse = 0 if improved else worse + 1
            if i == s.segment_refine or worse >= REFINE_PATIENCE:
                break
        bad = np.flatnonzero(peak > force * (1 + s.segment_tol))
        entry = {"t_N": force, "between_N": float(peak.max()), "segments_above": int(bad.size)}
        passes.append(entry)
        if not bad.size:
            break
        k, uu = with_peaks(nlp, bad, u)
        nlp2 = build(scenario, case, model, tr, F, (np.concatenate([k, pending[0]]), np.concatenate([uu, pending[1]])))
        r, st, res = solve_retried(scenario, model, tr, F, nlp2, rho1, sg, stats, entry)
        entry.update(build_s=nlp2.build_s, points=nlp2.n_segment_points)
        if res is None and st["success"]:
            # the solve changed the sign of det(J2) on a segment without points (201 poses of the seed,
            # 21 held: the segment next to the one pinned): the next pass, from the last verified
            # solution, puts points on it too
            t0 = time.perf_counter()
            cross = crossing_segments(model, tr, F, r, sg, s.between_step_samples)
            CHECK_TIME[0] += time.perf_counter() - t0
            if cross.size:
                entry["crossing"] = cross.tolist()[:20]
                _, u_r, _ = peaks(model, tr, F, r, s.between_step_samples)
                pending = with_peaks(nlp2, cross, u_r)
                continue
        if res is None or not st["success"]:
            break  # keep the last verified solution (its NLP has fewer points)
        nlp, force, label, rho1, sg = nlp2, res[0], f"refined[{label}]", r, res[1]
        entry["solution"] = label  # the label its solution goes by, if kept (the stats' final_solve_s finds it so)
        pending = (np.zeros(0, int), np.zeros(0))
    stats["segment_refine"] = passes
    if lowest_path and best is not None:
        _, stats["segment_refine_kept"], nlp, force, label, rho1, sg = best
    return nlp, force, label, rho1, sg


def lowest_path(scenario, case, model, tr, F, base, kept, candidates, stats):
    """The refinement alone keeps the lowest path of its passes from the poses' best candidate; but
    another verified candidate may have a lower path than all of them, with a higher force at the
    poses (seen: a spiral of 81 poses, nothing held, a PPMP pass 313.2 N at the poses and 346.2 N
    along the path, where the passes from the poses' 293.9 N ended at 362.6 N along the path). Then
    the refinement runs from the candidate of lowest path too (``base``, the poses' NLP), and its
    result is kept: the refinement keeps the lowest of its passes and its start, so stage 1's path is
    never above a verified start's or solution's."""
    s = GlobalSettings.of(scenario)
    nlp, force, label, rho1, sg = kept
    mine = path_force(model, tr, F, rho1, s.between_step_samples)
    # a path is never below its own force at the poses (c[0]): only a candidate below ``mine`` there may win
    paths = [(path_force(model, tr, F, c[2], s.between_step_samples), i) for i, c in enumerate(candidates)
             if c[0] < mine * (1 - 1e-9)]
    low, i = min(paths, default=(np.inf, None))
    if not low < mine * (1 - 1e-9):
        return kept
    c = candidates[i]
    first = stats.pop("segment_refine"), stats.pop("segment_refine_kept", None)
    # its passes start from the candidate itself, kept if none is lower: the path is at most low < mine
    again = refine(scenario, case, model, tr, F, base, c[0], c[1], c[2], c[3], stats, lowest_path=True)
    stats["segment_refine_from"] = {"start": c[1], "start_path_N": low,
                                    "path_N": path_force(model, tr, F, again[3], s.between_step_samples),
                                    "poses_best_path_N": mine, "poses_best_passes": first[0],
                                    "poses_best_kept": first[1]}
    return again


#: The DP that charges an interior point of every segment is run (:func:`segment_start`) once the
#: force along the path after the refinement exceeds the poses' optimum by more than this (relative):
#: bounding the path then costs force (or the refinement failed), and another basin may cost less
#: (seed, nothing held: 239.3 N at the poses, refined to 260.8 N along the path). On the seed it runs
#: with nothing, 31, and 11 and 21 held, and is kept with nothing held; under the opposite force it runs
#: and is kept with nothing and 31 held (its DPs, on twice the knots, take 2 to 6 s).
SEGMENT_START_RISE = 0.01

#: A start from the DP that charges an interior point of every segment gets the refinement's points
#: (:func:`with_peaks`) on each segment whose peak is within this of its force at the poses (relative):
#: that DP's path is near-active on many segments, and IPOPT, bounding the poses only, would move its
#: force onto them. Seed, nothing held, 10 mm: 73 segments, 368 points, the same stage 1 (240.58 N, 240.80 N
#: along the path) as with 3 % (292 segments, 1,304 points), but stage 2 588 iterations in 34.9 s against
#: 894 in 74.4 s (0.5 %: 49 segments, the same figures).
SEGMENT_START_NEAR = 0.01


def segment_start(scenario, case, model, tr, F, base, poses_N, kept, stats):
    """The refinement from the paths of the DP that charges one interior point a segment
    (:func:`~prpr_nlp.methods.global_starts.segment_starts`, on ``segment_dp_grid_m``'s grid and on
    ``dp_grid_m``'s), kept if its path is lower than ``kept``'s (``(nlp, force, label, rho1, sign)``, the
    refinement's result so far); run only when ``kept``'s force along the path exceeds ``poses_N``, the
    poses' optimum, by more than :data:`SEGMENT_START_RISE` (else ``kept`` is returned and no stats).

    The poses' optimum has its peaks between the poses, and pinning them one segment at a time raises its
    force at the poses (seed, nothing held: 239.3 N at the poses, 265.8 N along the path, refined to
    260.8 N); that DP's path is of another basin, its force along the path near its force at the poses
    (on 10 mm, ``segment_dp_grid_m``: 243.0 and 243.2 N, stage 1 from it 240.6 and 240.8 N; on 14 mm 248.9
    and 249.1 N). Which grid's path is lower is a draw (201 poses of the whole spiral, 21 held: 740.9 N
    along the path on 10 mm, 264.2 N on 14 mm), so both are run. The verified starts are taken by their
    path, lowest first, and one is solved only while its path is below the lowest so far: with the points
    of :data:`SEGMENT_START_NEAR`, warm, then refined (:func:`refine`); the start stands if its own path
    is lower, so stage 1's path is never above a verified start's. ``stats["segment_dp"]`` says how."""
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    mine = path_force(model, tr, F, kept[3], s.between_step_samples)
    if not mine > poses_N * (1 + SEGMENT_START_RISE):
        return kept
    t0 = time.perf_counter()
    # one DP a grid: two cells of the same number of points are one grid (io.scenario checks them so)
    by_points = {grid(scenario.manipulator.stroke_m, c).size: c for c in (s.dp_grid_m, s.segment_dp_grid_m)}
    cells = sorted(by_points.values(), key=lambda c: c != s.segment_dp_grid_m)
    starts = [(label + ("" if cell == s.dp_grid_m else f"[{grid_label(cell)}]"), r0, sg)
              for cell in cells for label, r0, sg in segment_starts(scenario, case, model, tr, F, 1, cell)]
    out = stats["segment_dp"] = {"poses_N": poses_N, "kept_path_N": mine, "grids_m": cells,
                                 "dp_s": time.perf_counter() - t0, "starts": [], "kept": None}
    stats["dp_s"] += out["dp_s"]
    stats["initialiser_s"] += out["dp_s"]
    todo = []
    for label, r0, _ in starts:
        entry = {"start": label}
        out["starts"].append(entry)
        chk = check(model, tr, F, r0, scenario, margin, points(base))
        if chk is None:
            entry["verified"] = False
            continue
        peak, u, _ = peaks(model, tr, F, r0, s.between_step_samples)
        entry.update(verified=True, start_N=chk[0], start_path_N=float(peak.max()))
        todo.append((entry["start_path_N"], len(todo), entry, r0, chk, peak, u))
    best = kept, mine
    for path0, _, entry, r0, chk, peak, u in sorted(todo, key=lambda x: x[:2]):
        if not path0 < best[1] * (1 - 1e-9):
            break  # the others' paths are higher still
        label = entry["start"]
        near = np.flatnonzero(peak >= chk[0] * (1 - SEGMENT_START_NEAR))
        nlp = build(scenario, case, model, tr, F, with_peaks(base, near, u))
        r, st, res = solve_retried(scenario, model, tr, F, nlp, r0, chk[1], stats, entry)
        entry.update(near_segments=int(near.size), points=nlp.n_segment_points, build_s=nlp.build_s)
        # the start itself is verified: from it, if IPOPT's solution is not
        start = ((nlp, res[0], f"segments[{label}]", r, res[1]) if res is not None and st["success"]
                 else (base, chk[0], label, r0, chk[1]))
        if start[0] is nlp:
            entry["solution"] = start[2]
        sub = {"stage1_solve_s": 0.0}
        got = refine(scenario, case, model, tr, F, *start, sub, lowest_path=True)
        stats["stage1_solve_s"] += sub["stage1_solve_s"]
        p = path_force(model, tr, F, got[3], s.between_step_samples)
        if not p <= path0:  # the start itself, verified, has the lower path: it stands
            got, p = (base, chk[0], label, r0, chk[1]), path0
        entry.update(refine=sub["segment_refine"], refine_kept=sub.get("segment_refine_kept"), N=got[1], path_N=p)
        if p < best[1] * (1 - 1e-9):
            best, out["kept"] = (got, p), label
    return best[0]
