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
``segment_points`` 0, the default, the refinement alone, :mod:`~prpr_nlp.methods.refinement`: the pass of lowest
force along the path is kept, whatever its force at the poses). Stage 2 then minimises the
(smoothed) energy with the max force held within ``force_slack`` of it; the lower bound
of :mod:`prpr_nlp.methods.lower_bound` goes in the stats.
"""

from __future__ import annotations

import numpy as np

from ..evaluation.case_result import Solution
from ..evaluation.metrics import energy, max_force, pose_table
from .bound_process import Beside
from .candidate_check import CHECK_TIME as _CHECK_TIME
from .candidate_check import check as _check
from .candidate_check import path_force
from .candidate_check import points as _points
from .global_starts import best_candidate, global_starts, to_refine
from .refinement import BUILT, build, lowest_path, record, refine, segment_start, with_peaks
from .settings import GlobalSettings
from .stage2 import BUDGET_STATUSES, solve_stage2


def _unsuccessful(ipopt_status: str) -> str:
    """The case's status when no IPOPT solve succeeded but a feasible candidate is kept."""
    if ipopt_status in BUDGET_STATUSES:
        return f"budget reached ({ipopt_status}): best feasible solution kept"
    return f"ipopt failed ({ipopt_status}): best feasible solution kept"




def _final_solve_s(stats, label: str) -> float:
    """The IPOPT time of the solve whose solution stage 1 kept (``label``, ``stage1_from``): a stage-1 start's
    (``ipopt[...]``), a segments' start's (``segments[...]``) or a refinement pass's (its ``solution``, at any
    depth of the stats); 0.0 when the result is a start itself."""
    for x in stats.get("starts", []):
        if f"ipopt[{x['start']}]" == label:
            return x["solve_s"]
    for x in (stats.get("segments") or {}).get("starts", []):
        if f"segments[{x['start']}]" == label:
            return x["solve_s"]
    todo = list(stats.values())
    while todo:
        x = todo.pop()
        if isinstance(x, dict):
            if x.get("solution") == label:
                return x["solve_s"]
            todo.extend(x.values())
        elif isinstance(x, list):
            todo.extend(x)
    return 0.0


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
    nlp1 = build(scenario, case, model, tr, F)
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
        tried_seg.append({"start": lab, "start_N": score, **record(st, res)})
        if res is not None and st["success"] and (found is None or res[0] < found[0]):
            found = (res[0], f"segments[{lab}]", r, res[1])
    stats["segments"] = {"starts": tried_seg, "build_s": nlp1.build_s, "poses_N": force,
                         "result_N": None if found is None else found[0], "kept": found is not None}
    if found is None:
        return None
    nlp, (force, label, rho1, sg) = nlp1, found
    if s.segment_refine:
        nlp, force, label, rho1, sg = refine(scenario, case, model, tr, F, nlp, force, label, rho1, sg, stats)
    stats["segment_points"] = nlp.n_segment_points
    return nlp, force, label, rho1, sg, _best_start(scenario, model, tr, F, nlp, candidates)


def run_global(scenario, case, model, tr, F) -> Solution:
    with Beside() as bound:  # the lower bound's child, if any, ends with the case however it ends
        return _run_global(scenario, case, model, tr, F, bound)


def _run_global(scenario, case, model, tr, F, bound: Beside) -> Solution:
    F = canonical_wrench(F)
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    _CHECK_TIME[0] = 0.0
    BUILT.clear()
    stats = {"dokr": 3 - len(case.fixed), "formulation": s.formulation}
    starts = global_starts(scenario, case, model, tr, F, stats)
    segment_starts = stats.pop("_segment_starts", [])  # arrays: never left in the stats (summary.json)
    # stage 1 on the poses (the paper's problem); the segments come after, from its solution
    nlp = build(scenario, case, model, tr, F, points=0)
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
        entry = {"start": label, "start_N": score, **record(st, res)}
        if res is None or res[0] > score:
            # the monotone update ended above its start's own force: again with IPOPT's adaptive one,
            # kept if better (configs/spiral_opposite.yaml, 31 held, after the canonical frame's
            # rounding: monotone 273 iterations to 288.10 N from the DP path's 275.98 N, adaptive
            # 50 iterations to 268.67 N, the monotone update's value before the rounding)
            r2, _, st2 = nlp.solve(rho1, sg, stage=0, warm=True, monotone=False)
            res2 = _check(model, tr, F, r2, scenario, margin, pts)
            stats["stage1_solve_s"] += st2["solve_s"]
            if res2 is not None and (res is None or res2[0] < res[0]):
                entry.update(record(st2, res2), monotone=record(st, res), update="adaptive")
                r, st, res = r2, st2, res2
            else:
                entry["adaptive"] = record(st2, res2)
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
    if s.lower_bound:  # its inputs are fixed from here: beside the rest of the case where it may (bound_process)
        bound.start(scenario, case, model, tr, F, (rho1, sg), [(c[2], c[3]) for c in candidates])
    # ... and never above the best feasible, consistent start: the result is no worse than it
    best_start = min((c[0] for c in candidates if not c[1].startswith("ipopt[")), default=np.inf)
    if s.segment_points:
        seg = _segments(scenario, case, model, tr, F, segment_starts, (force, label, rho1, sg), candidates, stats)
        if seg is not None:
            nlp, force, label, rho1, sg, best_start = seg
            # the sizes of the NLP kept, with its points (n_variables and n_constraints: the poses')
            stats["segments"].update(n_variables=nlp.n_w, n_constraints=nlp.n_g)
    elif s.segment_refine:
        base, poses_force = nlp, force
        nlp, force, label, rho1, sg = refine(scenario, case, model, tr, F, nlp, force, label, rho1, sg, stats,
                                              lowest_path=True)
        nlp, force, label, rho1, sg = lowest_path(scenario, case, model, tr, F, base, (nlp, force, label, rho1, sg),
                                                   candidates, stats)
        nlp, force, label, rho1, sg = segment_start(scenario, case, model, tr, F, base, poses_force,
                                                    (nlp, force, label, rho1, sg), stats)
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
        peak1 = stats["stage1_between_N"] = path_force(model, tr, F, rho1, s.between_step_samples)
    stats.update(stage1_N=force, stage1_from=label, det_sign=int(sg),
                 stage1_energy_J=energy(pose_table(model, tr, F, rho1)))
    n_seg = len((stats.get("segments") or {}).get("starts", []))
    message = (f"best of {len(tried)} IPOPT solves and {len(starts)} starts"
               + (f", then {n_seg} solves with the segment points" if s.segment_points else "") + f": {label}") + (
        "" if any_success else " (best feasible solution kept: IPOPT converged from no start)")
    if s.second_stage != "none":
        def rebuild(nlp_, bad, u):  # stage 2's own refinement: its NLP's points and points at its peaks
            return build(scenario, case, model, tr, F, with_peaks(nlp_, bad, u), points=0)

        rho1, sg, status, words = solve_stage2(scenario, model, tr, F, nlp, candidates, (label, rho1, sg), force,
                                               best_start, peak1, status, stats, rebuild)
        message += words
        stats["det_sign"] = int(sg)  # the result's: stage 2 may start from a candidate of the other sign
    stats["build_s"] = sum(n.build_s for n in BUILT)
    BUILT.clear()
    stats["final_solve_s"] = _final_solve_s(stats, label)
    if s.lower_bound:
        # the grid search's figure is the value of a point of the relaxation: an upper estimate of its
        # value, once above a point found later (section 15 of docs/whole_trajectory_evidence.md); only
        # the certificate's is a lower bound
        point, proved = bound.finish(stats)
        steps = pose_table(model, tr, F, rho1)
        result = max_force(steps)
        if point is not None and np.all(sg * steps["det_J2"] >= margin - 1e-6):
            # the result keeps its sign at every pose: a point of the relaxation too, and its force a value
            # of it (the bound's inputs are stage 1's, on the poses; the result may come after them)
            stats["lower_bound"]["point_is_result"] = result < point
            point = min(point, result)
        stats["relaxation_point_N"] = point
        stats["lower_bound_N"] = proved
        stats["gap"] = None if proved is None else (result - proved) / result
    stats["checks_s"] = _CHECK_TIME[0]
    return Solution(rho1=rho1, status=status, message=message, stats=stats)
