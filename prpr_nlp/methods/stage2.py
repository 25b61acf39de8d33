"""Stage 2 of method ``global``: the cheapest path at stage 1's largest force.

With stage 1's optimum ``t*``, the same NLP minimises the (smoothed) energy, or ``tau^T tau``,
with ``t`` held below a cap a little above ``t*`` (``force_slack``), from the cheapest verified
candidate it could itself return; its solution is kept only if it passes the same checks, stays
within the cap and the path's allowance, and is cheaper than its start (docs/formulation.md,
"Stage 2").
"""

from __future__ import annotations

import time

import numpy as np

from ..evaluation.metrics import actuator_arrays, energy, pose_table, segment_peaks
from .candidate_check import CHECK_TIME, check, check_untimed, path_force, points
from .settings import GlobalSettings
from .whole_trajectory import STAGE2_IPOPT, verdict

#: Smallest room stage 2 has above stage 1's max force (relative): see :func:`solve_stage2`.
CAP_ROOM = 1e-6

#: How far below the cap stage 2's NLP holds ``t`` (relative). IPOPT meets ``t <= t_cap`` and
#: the lifted statics to its tolerances, so with the cap itself the model's force at stage 2's
#: solution came out above it by a hair (seen: 1.5e-8 N at 247.36 N, 1,601 poses, and up to
#: 1.3e-5 N), and :func:`_within_cap` stepped back toward stage 1: on the seed 0.9999 of the
#: way in six of eight combinations and 0.9 in two, and with 11 held under the opposite force,
#: or nothing held at 1,601 poses, no step passed and stage 2 was lost (340 J kept for 132 J).
#: Still above stage 1's force: the cap is at least ``CAP_ROOM`` (1e-6) over it.
CAP_MARGIN = 1e-7

#: How far stage 2 may raise the force along the whole path above stage 1's (relative), when no
#: segment points bound it. Stage 2 minimises the energy with the force bounded at the poses only,
#: and its optimum may sit next to a singularity between two poses: seen at 401 poses, nothing
#: held, 4,500 N between poses for 237.9 N at them (stage 1: 405.8 N). On the seed stage 2 raises
#: it by at most 1.1 % (31 held, 269.2 -> 272.2 N); held to the poses' 0.5 % it lost that
#: combination's stage 2 (306.6 J kept for 144.1 J).
PATH_RISE = 0.05

#: The message's words for a stage 2 that :func:`_within_cap` or its objective turned down.
NOT_KEPT = "not kept: infeasible, above the force cap at the poses or along the path, or no cheaper"

#: Steps back from stage 2's solution toward its start, tried in turn (see :func:`_within_cap`).
CAP_BLENDS = (1.0, 1 - 1e-4, 1 - 1e-3, 1 - 1e-2, 0.9, 0.5)


def _within_cap(model, tr, F, rho_1, rho_2, scenario, margin: float, cap: float, segment_points=None,
                along: float | None = None):
    """The first of ``rho_1 + lam (rho_2 - rho_1)``, lam in :data:`CAP_BLENDS`, that passes
    :func:`~prpr_nlp.methods.candidate_check.check` with its max force within ``cap``, its check
    and lam; ``(None, None, None)`` if none.

    IPOPT meets ``t <= t_cap`` to its tolerance, and the lifted statics to theirs, so the
    model's force at its solution can exceed the cap by a hair (seen: 1.3e-5 N). ``rho_1``
    (stage 2's start: stage 1's solution, or a cheaper verified candidate) is within the cap, and a
    step back toward it removes the excess
    at almost none of the energy saved. Stage 2's NLP holds ``t`` :data:`CAP_MARGIN` below the
    cap, so its own solution usually passes; a cap tightened by more than the room, below
    stage 1's force, made the start infeasible, and IPOPT wandered through its restoration
    phase for minutes.

    With ``along``, the largest force along the segments (:func:`segment_peaks`) must be
    within it too: stage 2's segment points, if any, bound it where stage 1's peaks were, and
    stage 2 can move a peak between them (seen: 266.6 N between poses for 263.8 N); without
    points nothing bounds it between the poses.
    """
    for lam in CAP_BLENDS:
        r = rho_1 + lam * (rho_2 - rho_1)
        res = check(model, tr, F, r, scenario, margin, segment_points)
        if res and res[0] <= cap:
            if along is not None:
                peak = path_force(model, tr, F, r, GlobalSettings.of(scenario).between_step_samples)
                if peak > along:
                    continue
            return r, res, lam
    return None, None, None


def _stage2_start(model, tr, F, scenario, margin, nlp, cap, along, candidates, best, kind):
    """Stage 2's start: ``(label, rho1, sign, objective)`` of the verified candidate of least stage-2
    objective among those stage 2 could itself return: every check passed at the NLP's points,
    the force within the cap NLP holds (``cap (1 - CAP_MARGIN)``) and, with ``along``, the force
    along the path within it. ``best`` ``(label, rho1, sign)`` is stage 1's optimum, which
    qualifies; another candidate replaces it only if strictly cheaper.

    Why: stage 2 minimises a nonconvex objective from one start, and a start at the min-max
    optimum can be the dearest of several equal optima. Seen on a figure-eight (200 waypoints,
    the seed's manipulator and wrench): every combination at 281.69 N, set by the wrench; with
    nothing held stage 1's optimum (the DP path) cost 544.9 J, stage 2 from it ended above the
    path's bound and was not kept, while another verified candidate at the same force cost 145.0 J
    (and any path with held lengths is one with nothing held: 11 and 31 held reached 81.2 J)."""
    label, rho1, sg = best
    chosen = (label, rho1, sg, _stage2_objective(model, tr, F, rho1, kind))
    seen = [rho1]
    for force, lab, r, sg_c in sorted(candidates, key=lambda c: c[0]):
        if force > cap * (1 - CAP_MARGIN):
            break  # sorted: the rest are above the cap too
        if any(r is q or np.array_equal(r, q) for q in seen):
            continue
        seen.append(r)
        obj = _stage2_objective(model, tr, F, r, kind)
        if obj >= chosen[3]:
            continue
        res = check_untimed(model, tr, F, r, scenario, margin, points(nlp))
        if res is None or res[0] > cap * (1 - CAP_MARGIN):
            continue
        if along is not None and float(segment_peaks(model, tr, F, r, GlobalSettings.of(scenario)
                                                     .between_step_samples)[0].max()) > along:
            continue
        chosen = (lab, r, res[1], obj)
    return chosen


#: IPOPT verdicts that mean a budget ran out rather than a failure of the problem.
BUDGET_STATUSES = ("Maximum_Iterations_Exceeded", "Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded",
                   "Restoration_Stalled")  # whole_trajectory.RESTORATION_ITER_CAP: a budget of ours


def _stage2_objective(model, tr, F, rho1, kind: str) -> float:
    """What stage 2 minimises, through the model: the energy, or the mean ``tau^T tau``."""
    steps = pose_table(model, tr, F, rho1)
    if kind == "energy":
        return energy(steps)
    _, tau = actuator_arrays(steps)
    return float(np.sum(tau ** 2) / tau.shape[0])


def _refined(scenario, model, tr, F, nlp, rebuild, start, solved, cap, along, stats2):
    """Stage 2's own mesh refinement: while stage 2's solution passes every check within the cap but
    raises a segment above ``along``, points go at the peaks of those segments (``rebuild``) and
    stage 2 is solved again, warm from that solution; at most ``segment_refine`` passes.

    Why: stage 1's refinement bounds the segments where stage 1's peaks were; stage 2's energy
    optimum moves a peak to a segment without a point, and was then turned down whole (seen: the
    seed, nothing held, stage 1 refined five times: 259.0 J kept, its start's; refined twice here,
    103.2 J). Returns ``(nlp, checked solution, its check, lam, the last pass's IPOPT stats)``,
    ``(nlp, None, None, None, stats)`` when a pass IPOPT did not solve ends it (its start then
    stands); ``stats2["refine"]`` lists the passes.

    The passes share stage 2's budget, ``stage2_max_iter`` iterations with the first solve's (``used``):
    a stage 2 of many passes costs at most one budget, not one a pass (up to ``segment_refine + 1``), and a
    pass left with none ends at once, ``Maximum_Iterations_Exceeded``, as a budget reached."""
    s = GlobalSettings.of(scenario)
    label, rho_s, sg_s = start
    r_raw, (r2, res2, lam), used = solved
    passes = stats2["refine"] = []
    st = None
    while res2 is None and len(passes) < s.segment_refine:
        t0 = time.perf_counter()
        ok = check_untimed(model, tr, F, r_raw, scenario, s.guard_margin, points(nlp)) is not None
        peak, u, _ = segment_peaks(model, tr, F, r_raw, s.between_step_samples) if ok else (None, None, None)
        CHECK_TIME[0] += time.perf_counter() - t0
        if not ok:
            break  # not the path's rule: a check or the sign failed, which points do not mend
        bad = np.flatnonzero(peak > along)
        if not bad.size:
            break
        nlp = rebuild(nlp, bad, u)
        r_raw, _, st = nlp.solve(r_raw, sg_s, stage=1, t_cap=cap * (1 - CAP_MARGIN), warm=True,
                                 max_iter=max(0, s.stage2_max_iter - used), options=STAGE2_IPOPT)
        used += st["iterations"]
        r2, res2, lam = _within_cap(model, tr, F, rho_s, r_raw, scenario, s.guard_margin, cap, points(nlp), along)
        passes.append({"segments_above": int(bad.size), "points": nlp.n_segment_points, "build_s": nlp.build_s,
                       "ipopt": verdict(st), "iterations": st["iterations"], "solve_s": st["solve_s"],
                       "success": st["success"], "N": None if res2 is None else res2[0]})
        if not st["success"]:  # a walk IPOPT did not end is not stage 2's optimum: its start stands
            return nlp, None, None, None, st
    return nlp, r2, res2, lam, st


def solve_stage2(scenario, model, tr, F, nlp, candidates, best, force, best_start, peak1, status, stats,
                 rebuild=None):
    """Stage 2 of :func:`~prpr_nlp.methods.global_method.run_global`: the cheapest path at stage 1's
    force (``best`` ``(label, rho1, sign)``, its optimum, of force ``force``), from
    :func:`_stage2_start`, within the cap and the path's allowance, refined (:func:`_refined`) where
    it raises the path and ``rebuild`` (the NLP with more points) is given. Returns ``(rho1, sign,
    status, message)``, the message's words on stage 2 to append; ``stats["stage2"]`` says what it did."""
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    label, rho1, sg = best
    # Stage 2 refines a verified optimum within an iteration budget: its last iterate
    # is kept if it passes the same checks and keeps the force within the cap, and a
    # stage 2 that IPOPT did not solve shows in the status (the solution is still verified).
    # at least CAP_ROOM above stage 1: a cap equal to the min-max optimum leaves the
    # feasible set no interior, and IPOPT's barrier then fails (negated seed wrench,
    # 21-31 held: the DP path was the best start, the cap equal to it, stage 2
    # Infeasible_Problem_Detected after 227 iterations; with the room, 190 iterations, 113.5 J)
    # So the result may exceed stage 1's force, and the best start's, by CAP_ROOM relative at
    # most (0.0004 N at 387 N): held to the cap itself, no step back from stage 2 passes, and
    # stage 2 is lost (seed: 21-31 held, 202 J instead of 113 J).
    cap = max(min(force * (1 + s.force_slack), max(force, best_start)), force * (1 + CAP_ROOM))
    along = None
    if nlp.n_segment_points or s.segment_refine:
        # the points (or, with segment_refine, stage 2's own refinement) bound the path: its maximum
        # may rise as the poses' may, by the cap's room over stage 1, and segment_tol
        along = peak1 * (cap / force if force > 0 else 1.0) * (1 + s.segment_tol)
    elif peak1 is not None:
        along = peak1 * (1 + PATH_RISE)
    t0 = time.perf_counter()
    start = _stage2_start(model, tr, F, scenario, margin, nlp, cap, along, candidates, (label, rho1, sg),
                          s.second_stage)
    CHECK_TIME[0] += time.perf_counter() - t0
    label2, rho_s, sg_s, obj_s = start
    r2, _, st2 = nlp.solve(rho_s, sg_s, stage=1, t_cap=cap * (1 - CAP_MARGIN), warm=True,
                           max_iter=s.stage2_max_iter, options=STAGE2_IPOPT)
    t0 = time.perf_counter()
    r_raw = r2
    r2, res2, lam = _within_cap(model, tr, F, rho_s, r2, scenario, margin, cap, points(nlp), along)
    CHECK_TIME[0] += time.perf_counter() - t0
    passes, last = {}, st2
    # points at stage 2's peaks are held to t <= cap, as the poses: only where stage 1's own path is
    # within the cap, else they would exclude stage 2's start (101 poses, 31 held: stage 1's path
    # 10 % above its poses, two passes of 411 iterations, neither solved)
    if rebuild is not None and s.segment_refine and res2 is None and st2["success"] and peak1 <= cap:
        nlp, r2, res2, lam, st_r = _refined(scenario, model, tr, F, nlp, rebuild, (label2, rho_s, sg_s),
                                            (r_raw, (r2, res2, lam), st2["iterations"]), cap, along, passes)
        last = st_r or st2
    t0 = time.perf_counter()
    e2 = None if res2 is None else energy(pose_table(model, tr, F, r2))
    # kept only if it improves stage 2's own objective over its start
    keep = res2 is not None and _stage2_objective(model, tr, F, r2, s.second_stage) < obj_s
    CHECK_TIME[0] += time.perf_counter() - t0
    st2["return_status"] = verdict(st2)
    stats["stage2"] = {"objective": s.second_stage, "ipopt": st2["return_status"],
                       "iterations": st2["iterations"], "solve_s": st2["solve_s"],
                       "largest_multiplier": st2["largest_multiplier"],
                       "N": None if res2 is None else res2[0], "energy_J": e2, "kept": keep,
                       "step_toward_stage2": lam, "start": label2,
                       "start_energy_J": energy(pose_table(model, tr, F, rho_s)), **passes}
    if keep:  # stage 2 kept the start's sign of det(J2): its NLP holds s det(J2) >= margin with it
        rho1, sg = r2, res2[1]
    elif rho_s is not rho1:  # the cheaper start is itself a verified solution within the cap
        rho1, sg = rho_s, sg_s
    if status == "ok" and not last["success"]:  # the energy is not at a stage-2 optimum: say so
        v = verdict(last) if last is not st2 else st2["return_status"]
        where = "" if last is st2 else "refinement, "
        status = (f"budget reached (stage 2, {where}{v}): best feasible solution kept" if v in BUDGET_STATUSES
                  else f"stage 2 failed ({where}{v}): best feasible solution kept")
    refined = passes.get("refine")
    message = (f"; stage 2 ({s.second_stage}, IPOPT {st2['return_status']} after {st2['iterations']} "
               f"iterations{'' if label2 == label else f', from {label2}'}"
               + (f"; refined {len(refined)} times, last IPOPT {refined[-1]['ipopt']}" if refined else "")
               + f") {'kept' if keep else NOT_KEPT}")
    return rho1, sg, status, message
