"""Method ``global``: initialise, solve the whole-trajectory NLP, keep the best, then stage 2.

The NLP has many local optima: from a constant start of 0.15 m IPOPT does not converge
(801-pose seed spiral, nothing held, after 60 s: 4.7e4 N condensed and 1.5e5 N lifted,
with 3 and 10 sign changes of det(J2); ``benchmarks/results/reference.md``). So it is
started from singularity-consistent trajectories found globally, and warm-started so
that IPOPT refines them instead of wandering off: the dynamic programme's paths and
PPMP passes (:mod:`prpr_nlp.methods.global_starts`).

Every start that meets the strokes, the velocity limits (to 1e-6) and keeps one sign
of det(J2), at the poses and at the samples between them, is itself a candidate. The
starts are ranked by their own largest force, and IPOPT refines at most
``global_refine`` of them, each with its own sign, stopping at the first whose force is
more than ``REFINE_WITHIN`` (1.2) times the best start's or once a verified solution is
no worse than the next start. Every IPOPT solution is checked like a start. The best
candidate is kept, so the poses' optimum is never worse than the best feasible, consistent
start. With ``segment_points``, the forces at interior points of every segment enter
the epigraph, and that NLP starts from the DP that charges those points too
(:func:`_segments`); a refinement may add points where they still exceed it (with
``segment_points`` 0, the default, the refinement alone, :func:`_refine`: the pass of lowest
force along the path is kept, whatever its force at the poses). Stage 2 then minimises the
(smoothed) energy with the max force held within ``force_slack`` of it; the lower bound
of :mod:`prpr_nlp.methods.lower_bound` goes in the stats.
"""

from __future__ import annotations

import time

import numpy as np

from ..evaluation.case_result import Solution
from ..evaluation.metrics import energy, max_force, pose_table, segment_peaks
from .candidate_check import CHECK_TIME as _CHECK_TIME
from .candidate_check import check as _check
from .candidate_check import crossing_segments
from .candidate_check import points as _points
from .global_starts import best_candidate, global_starts, to_refine
from .lower_bound import lower_bound
from .settings import GlobalSettings
from .stage2 import BUDGET_STATUSES, solve_stage2
from .whole_trajectory import WholeTrajectoryNLP, verdict


def _record(st, res) -> dict:
    """What the stats keep of one IPOPT solve: its verdict, iterations, time and checked force."""
    return {"ipopt": verdict(st), "iterations": st["iterations"], "solve_s": st["solve_s"],
            "result_N": None if res is None else res[0]}


def _unsuccessful(ipopt_status: str) -> str:
    """The case's status when no IPOPT solve succeeded but a feasible candidate is kept."""
    if ipopt_status in BUDGET_STATUSES:
        return f"budget reached ({ipopt_status}): best feasible solution kept"
    return f"ipopt failed ({ipopt_status}): best feasible solution kept"




#: Every NLP built for the case in hand (their build_s, nlpsol creations included, sum to the stats' build_s).
_BUILT: list = []


def _build(scenario, case, model, tr, F, extra=None, points: int | None = None) -> WholeTrajectoryNLP:
    s = GlobalSettings.of(scenario)
    points = s.segment_points if points is None else points
    _BUILT.append(WholeTrajectoryNLP(model, case.fixed, tr, F, scenario.manipulator.stroke_m,
                              scenario.manipulator.max_speed_m_s, s.guard_margin, s.formulation,
                              s.second_stage,
                              {"ipopt.max_iter": s.ipopt_max_iter, "ipopt.max_wall_time": s.ipopt_max_wall_s},
                              s.max_leg_swing_deg, points, extra))
    return _BUILT[-1]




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


def with_peaks(nlp, bad, u):
    """The refinement's points ``(k, u)``: ``nlp``'s, then on each segment of ``bad`` its peak ``u``
    and :data:`REFINE_DENSE` evenly spaced points (a solve can move a peak along its segment)."""
    dense = np.arange(1, REFINE_DENSE + 1) / (REFINE_DENSE + 1)
    return (np.concatenate([nlp.segment_k, bad, np.repeat(bad, dense.size)]),
            np.concatenate([nlp.segment_u, u[bad], np.tile(dense, bad.size)]))


def _refine(scenario, case, model, tr, F, nlp, force, label, rho1, sg, stats, lowest_path: bool = False):
    """Mesh refinement: while some segment's between-pose force (as
    :func:`~prpr_nlp.results.max_force_between_steps` finds it) exceeds ``t`` by more
    than ``segment_tol``, add a point at the peak of each such segment (and
    :data:`REFINE_DENSE` evenly spaced ones) and solve again, warm, from the last solution.
    Returns the last NLP and its verified solution; with ``lowest_path`` (the refinement alone,
    no point on every segment), the one of lowest force along the path, the start's included
    (``stats["segment_refine_kept"]``: the passes behind it), stopping once :data:`REFINE_PATIENCE`
    passes in a row found no lower one."""
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    passes = []
    best, worse = None, 0
    pending = (np.zeros(0, int), np.zeros(0))  # points the next pass adds: see the end of the loop
    for i in range(s.segment_refine + lowest_path):  # with lowest_path, a last look at the last pass's path
        t0 = time.perf_counter()
        peak, u, _ = segment_peaks(model, tr, F, rho1, s.between_step_samples)
        _CHECK_TIME[0] += time.perf_counter() - t0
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
        nlp2 = _build(scenario, case, model, tr, F, (np.concatenate([k, pending[0]]), np.concatenate([uu, pending[1]])))
        r, _, st = nlp2.solve(rho1, sg, stage=0, warm=True, monotone=True)
        res = _check(model, tr, F, r, scenario, margin, _points(nlp2))
        stats["stage1_solve_s"] += st["solve_s"]
        if not st["success"] and not st["multipliers_diverging"] and st["return_status"] != "Maximum_WallTime_Exceeded":
            # as stage 1's starts: again with IPOPT's adaptive update, kept if it converges to a verified
            # solution (configs/spiral_opposite.yaml, 31 held: the first pass ran out of its 500 iterations,
            # and the poses' optimum was kept, 2.6 % above its poses along the path)
            r2, _, st2 = nlp2.solve(rho1, sg, stage=0, warm=True, monotone=False)
            res2 = _check(model, tr, F, r2, scenario, margin, _points(nlp2))
            stats["stage1_solve_s"] += st2["solve_s"]
            if st2["success"] and res2 is not None:
                entry["monotone"] = _record(st, res)
                r, st, res = r2, st2, res2
                entry["update"] = "adaptive"
            else:
                entry["adaptive"] = _record(st2, res2)
        entry.update(_record(st, res), build_s=nlp2.build_s, points=nlp2.n_segment_points)
        if res is None and st["success"]:
            # the solve changed the sign of det(J2) on a segment without points (201 poses of the seed,
            # 21 held: the segment next to the one pinned): the next pass, from the last verified
            # solution, puts points on it too
            t0 = time.perf_counter()
            cross = crossing_segments(model, tr, F, r, sg, s.between_step_samples)
            _CHECK_TIME[0] += time.perf_counter() - t0
            if cross.size:
                entry["crossing"] = cross.tolist()[:20]
                _, u_r, _ = segment_peaks(model, tr, F, r, s.between_step_samples)
                pending = with_peaks(nlp2, cross, u_r)
                continue
        if res is None or not st["success"]:
            break  # keep the last verified solution (its NLP has fewer points)
        nlp, force, label, rho1, sg = nlp2, res[0], f"refined[{label}]", r, res[1]
        pending = (np.zeros(0, int), np.zeros(0))
    stats["segment_refine"] = passes
    if lowest_path and best is not None:
        _, stats["segment_refine_kept"], nlp, force, label, rho1, sg = best
    return nlp, force, label, rho1, sg


def _path_force(model, tr, F, rho1, samples: int) -> float:
    """The largest force along the whole path (the poses and the segments between them)."""
    t0 = time.perf_counter()
    try:
        return float(segment_peaks(model, tr, F, rho1, samples)[0].max())
    finally:
        _CHECK_TIME[0] += time.perf_counter() - t0


def _lowest_path(scenario, case, model, tr, F, base, kept, candidates, stats):
    """The refinement alone keeps the lowest path of its passes from the poses' best candidate; but
    another verified candidate may have a lower path than all of them, with a higher force at the
    poses (seen: a spiral of 81 poses, nothing held, a PPMP pass 313.2 N at the poses and 346.2 N
    along the path, where the passes from the poses' 293.9 N ended at 362.6 N along the path). Then
    the refinement runs from the candidate of lowest path too (``base``, the poses' NLP), and its
    result is kept: the refinement keeps the lowest of its passes and its start, so stage 1's path is
    never above a verified start's or solution's."""
    s = GlobalSettings.of(scenario)
    nlp, force, label, rho1, sg = kept
    mine = _path_force(model, tr, F, rho1, s.between_step_samples)
    # a path is never below its own force at the poses (c[0]): only a candidate below ``mine`` there may win
    paths = [(_path_force(model, tr, F, c[2], s.between_step_samples), i) for i, c in enumerate(candidates)
             if c[0] < mine * (1 - 1e-9)]
    low, i = min(paths, default=(np.inf, None))
    if not low < mine * (1 - 1e-9):
        return kept
    c = candidates[i]
    first = stats.pop("segment_refine"), stats.pop("segment_refine_kept", None)
    # its passes start from the candidate itself, kept if none is lower: the path is at most low < mine
    again = _refine(scenario, case, model, tr, F, base, c[0], c[1], c[2], c[3], stats, lowest_path=True)
    stats["segment_refine_from"] = {"start": c[1], "start_path_N": low,
                                    "path_N": _path_force(model, tr, F, again[3], s.between_step_samples),
                                    "poses_best_path_N": mine, "poses_best_passes": first[0],
                                    "poses_best_kept": first[1]}
    return again


def _best_start(scenario, model, tr, F, nlp, candidates) -> float:
    """The best start's force measured at ``nlp``'s points too (stage 2's cap; inf if none passes)."""
    margin = GlobalSettings.of(scenario).guard_margin
    return min((c[0] for c in (_check(model, tr, F, c[2], scenario, margin, _points(nlp))
                               for c in candidates if not c[1].startswith("ipopt[")) if c), default=np.inf)


def canonical_wrench(F) -> np.ndarray:
    """``F`` or ``-F``, whichever has its first nonzero entry (row by row) positive. The statics
    are linear in the wrench (``tau(-F) = -tau(F)`` exactly, in floating point too), so every
    ``|tau|``, the energy and ``det(J2)`` are the same for both: solving for the canonical one
    makes ``F`` and ``-F`` give the same iterates, bit for bit, not two runs of a nonconvex
    solve that may part on rounding (seen on the seed, 21-31 held: 113.44 J and 113.49 J)."""
    F = np.asarray(F, float)
    nz = np.flatnonzero(F.ravel())
    return -F if nz.size and F.ravel()[nz[0]] < 0 else F


def _segments(scenario, case, model, tr, F, segment_starts, poses_best, candidates, stats):
    """The segments' phase of :func:`run_global` (``segment_points >= 1``): the NLP with the
    interior points, solved warm (monotone) from the best ``global_refine`` of the
    segment-aware DP paths and the poses' optimum ``poses_best`` (force, label, rho1, sign),
    ranked by their force at the poses and the points; then the refinement. Returns
    ``(nlp, force, label, rho1, sign, best_start)``, ``best_start`` the best start measured at
    the final NLP's points (stage 2's cap), or None when no start passes the checks (the
    poses' solution is then kept, and the stats say so)."""
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    force, label, rho1, sg = poses_best
    nlp1 = _build(scenario, case, model, tr, F)
    pts1 = _points(nlp1)
    seeds = []
    for lab, r0, sg0 in [*segment_starts, (label, rho1, sg)]:
        chk = _check(model, tr, F, r0, scenario, margin, pts1)
        if chk:
            seeds.append((chk[0], lab, r0, chk[1]))
    seeds.sort(key=lambda c: c[0])
    # the best seed is itself a verified candidate: a solve that ends above it (seen: 311 N from
    # 249 N) does not replace it, so the segments' result is never worse than its best start
    tried_seg = []
    found = None if not seeds else (seeds[0][0], f"segments-start[{seeds[0][1]}]", seeds[0][2], seeds[0][3])
    for score, lab, r0, sg0 in seeds[: s.global_refine]:
        r, _, st = nlp1.solve(r0, sg0, stage=0, warm=True, monotone=True)
        res = _check(model, tr, F, r, scenario, margin, pts1)
        stats["stage1_solve_s"] += st["solve_s"]
        tried_seg.append({"start": lab, "start_N": score, **_record(st, res)})
        if res is not None and st["success"] and (found is None or res[0] < found[0]):
            found = (res[0], f"segments[{lab}]", r, res[1])
    stats["segments"] = {"starts": tried_seg, "build_s": nlp1.build_s, "poses_N": force,
                         "result_N": None if found is None else found[0], "kept": found is not None}
    if found is None:
        return None
    nlp, (force, label, rho1, sg) = nlp1, found
    if s.segment_refine:
        nlp, force, label, rho1, sg = _refine(scenario, case, model, tr, F, nlp, force, label, rho1, sg, stats)
    stats["segment_points"] = nlp.n_segment_points
    return nlp, force, label, rho1, sg, _best_start(scenario, model, tr, F, nlp, candidates)


def run_global(scenario, case, model, tr, F) -> Solution:
    F = canonical_wrench(F)
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    _CHECK_TIME[0] = 0.0
    _BUILT.clear()
    stats = {"dokr": 3 - len(case.fixed), "formulation": s.formulation}
    starts = global_starts(scenario, case, model, tr, F, stats)
    segment_starts = stats.pop("_segment_starts", [])  # arrays: never left in the stats (summary.json)
    # stage 1 on the poses (the paper's problem); the segments come after, from its solution
    nlp = _build(scenario, case, model, tr, F, points=0)
    pts = _points(nlp)
    # Every feasible, consistent start is a candidate; the best few are refined by IPOPT.
    scored, candidates = [], []
    for label, rho1, sg in starts:
        chk = _check(model, tr, F, rho1, scenario, margin, pts)
        if chk:
            candidates.append((chk[0], label, rho1, chk[1]))
        # rank by the start's own largest force, feasible or not: the DP's grid path is
        # often a little off the speed limit yet the best place to start
        scored.append((chk[0] if chk else max_force(pose_table(model, tr, F, rho1)),
                       (chk is None, label.startswith("dp")), label, rho1, sg))
    # ties: feasible starts first, then PPMP passes before grid paths (exactly within every
    # limit, IPOPT takes them in a few iterations; a tied grid path once cost 140 s)
    scored.sort(key=lambda r: r[:2])
    scored = [(sc_, label, rho1, sg) for sc_, _, label, rho1, sg in scored]
    tried = []
    stats["stage1_solve_s"] = 0.0
    best_score = scored[0][0] if scored else np.inf
    solved = []  # IPOPT's verdicts so far, read by to_refine between solves
    for score, label, rho1, sg in to_refine(scored, s.global_refine, best_score, candidates, solved):
        r, _, st = nlp.solve(rho1, sg, stage=0, warm=True)
        res = _check(model, tr, F, r, scenario, margin, pts)
        stats["stage1_solve_s"] += st["solve_s"]
        entry = {"start": label, "start_N": score, **_record(st, res)}
        if res is None or res[0] > score:
            # the monotone update ended above its start's own force: again with IPOPT's adaptive one,
            # kept if better (configs/spiral_opposite.yaml, 31 held, after the canonical frame's
            # rounding: monotone 273 iterations to 288.10 N from the DP path's 275.98 N, adaptive
            # 50 iterations to 268.67 N, the monotone update's value before the rounding)
            r2, _, st2 = nlp.solve(rho1, sg, stage=0, warm=True, monotone=False)
            res2 = _check(model, tr, F, r2, scenario, margin, pts)
            stats["stage1_solve_s"] += st2["solve_s"]
            if res2 is not None and (res is None or res2[0] < res[0]):
                entry.update(_record(st2, res2), monotone=_record(st, res), update="adaptive")
                r, st, res = r2, st2, res2
            else:
                entry["adaptive"] = _record(st2, res2)
        tried.append(entry)
        if res:
            candidates.append((res[0], f"ipopt[{label}]", r, res[1]))
        solved.append(st["success"])
    any_success = any(solved)
    stats.update(build_s=nlp.build_s, starts=tried, n_variables=nlp.n_w, n_constraints=nlp.n_g,
                 segment_points=nlp.n_segment_points)
    if not candidates:
        last = tried[-1]["ipopt"] if tried else "no start"
        stats["checks_s"] = _CHECK_TIME[0]
        return Solution(rho1=np.zeros((0, 3)), status=f"failed: IPOPT {last}",
                        message="no feasible, singularity-consistent start or IPOPT solution", stats=stats)
    force, label, rho1, sg = best_candidate(candidates)
    # ... and never above the best feasible, consistent start: the result is no worse than it
    best_start = min((c[0] for c in candidates if not c[1].startswith("ipopt[")), default=np.inf)
    if s.segment_points:
        seg = _segments(scenario, case, model, tr, F, segment_starts, (force, label, rho1, sg), candidates, stats)
        if seg is not None:
            nlp, force, label, rho1, sg, best_start = seg
            # the sizes of the NLP kept, with its points (n_variables and n_constraints: the poses')
            stats["segments"].update(n_variables=nlp.n_w, n_constraints=nlp.n_g)
    elif s.segment_refine:
        base = nlp
        nlp, force, label, rho1, sg = _refine(scenario, case, model, tr, F, nlp, force, label, rho1, sg, stats,
                                              lowest_path=True)
        nlp, force, label, rho1, sg = _lowest_path(scenario, case, model, tr, F, base, (nlp, force, label, rho1, sg),
                                                   candidates, stats)
        if nlp.n_segment_points:
            best_start = _best_start(scenario, model, tr, F, nlp, candidates)
        stats["segment_points"] = nlp.n_segment_points
    kept = next((i for i, x in enumerate(tried) if f"ipopt[{x['start']}]" == label), None)
    if kept is not None and not solved[kept]:
        # the kept solution is the last iterate of a solve IPOPT did not finish: say so, even if another converged
        status = _unsuccessful(tried[kept]["ipopt"])
    else:
        status = "ok" if any_success else _unsuccessful(tried[-1]["ipopt"] if tried else "not run")
    peak1 = None
    if s.second_stage != "none" or nlp.n_segment_points:
        # stage 1's force along the whole path, the reference of stage 2's below: without segment
        # points stage 2 bounds the poses only, and its energy optimum may sit next to a singularity
        # between them (seen: 401 poses, nothing held, 4,500 N between poses for 237.9 N at them)
        t1 = time.perf_counter()
        peak1 = stats["stage1_between_N"] = float(segment_peaks(model, tr, F, rho1, s.between_step_samples)[0].max())
        _CHECK_TIME[0] += time.perf_counter() - t1
    stats.update(stage1_N=force, stage1_from=label, det_sign=int(sg),
                 stage1_energy_J=energy(pose_table(model, tr, F, rho1)))
    n_seg = len((stats.get("segments") or {}).get("starts", []))
    message = (f"best of {len(tried)} IPOPT solves and {len(starts)} starts"
               + (f", then {n_seg} solves with the segment points" if s.segment_points else "") + f": {label}") + (
        "" if any_success else " (best feasible solution kept: IPOPT converged from no start)")
    if s.second_stage != "none":
        def rebuild(nlp_, bad, u):  # stage 2's own refinement: its NLP's points and points at its peaks
            return _build(scenario, case, model, tr, F, with_peaks(nlp_, bad, u), points=0)

        rho1, sg, status, words = solve_stage2(scenario, model, tr, F, nlp, candidates, (label, rho1, sg), force,
                                               best_start, peak1, status, stats, rebuild)
        message += words
        stats["det_sign"] = int(sg)  # the result's: stage 2 may start from a candidate of the other sign
    stats["build_s"] = sum(n.build_s for n in _BUILT)
    _BUILT.clear()
    seg_tried = (stats.get("segments") or {}).get("starts", [])
    stats["final_solve_s"] = next((x["solve_s"] for x in tried if f"ipopt[{x['start']}]" == label),
                                  next((x["solve_s"] for x in seg_tried if f"segments[{x['start']}]" == label), 0.0))
    if s.lower_bound:
        # the grid search's figure is the value of a point of the relaxation: an upper estimate of its
        # value, once above a point found later (section 15 of docs/whole_trajectory_evidence.md); only
        # the certificate's is a lower bound
        point, proved = lower_bound(scenario, case, model, tr, F, stats, (rho1, sg),
                                    [(c[2], c[3]) for c in candidates])
        result = max_force(pose_table(model, tr, F, rho1))
        stats["relaxation_point_N"] = point
        stats["lower_bound_N"] = proved
        stats["gap"] = None if proved is None else (result - proved) / result
    stats["checks_s"] = _CHECK_TIME[0]
    return Solution(rho1=rho1, status=status, message=message, stats=stats)
