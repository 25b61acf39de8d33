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
candidate is kept, so the result is never worse than the best feasible, consistent
start. With ``segment_points``, the forces at interior points of every segment enter
the epigraph, and that NLP starts from the DP that charges those points too
(:func:`_segments`); a refinement may add points where they still exceed it. Stage 2 then minimises the
(smoothed) energy with the max force held within ``force_slack`` of it; the lower bound
of :mod:`prpr_nlp.methods.lower_bound` goes in the stats.
"""

from __future__ import annotations

import time

import numpy as np

from ..evaluation.case_result import Solution
from ..evaluation.feasibility import GUARD_MARGIN_SLACK, feasibility_violation
from ..evaluation.metrics import (
    actuator_arrays,
    energy,
    forces_at,
    max_force,
    pose_table,
    segment_forces,
    segment_peaks,
    singularity_crossings,
)
from .global_starts import best_candidate, global_starts, to_refine
from .lower_bound import lower_bound
from .settings import GlobalSettings
from .whole_trajectory import WholeTrajectoryNLP, verdict

#: Time spent in :func:`_check` (through the model), reset per case: the stats' ``checks_s``.
_CHECK_TIME = [0.0]


def _check(model, tr, F, rho1, scenario, margin: float, points=None):
    """(max force, sign of det(J2)) of a candidate, through the model: None if it breaks
    a stroke or a speed limit by more than 1e-6, or changes the sign of det(J2) at a
    pose or at any sample of the straight segments between poses. With ``points``
    (segment, fraction) the force is the largest at the poses and at those points:
    what the NLP's ``t`` bounds."""
    t0 = time.perf_counter()
    try:
        return _check_timed(model, tr, F, rho1, scenario, margin, points)
    finally:
        _CHECK_TIME[0] += time.perf_counter() - t0


def _check_timed(model, tr, F, rho1, scenario, margin, points):
    steps = pose_table(model, tr, F, rho1)
    if not np.all(np.isfinite(steps["det_J2"])):
        return None
    man = scenario.manipulator
    if feasibility_violation(steps, tr, man.stroke_m, man.max_speed_m_s, model.manipulator) is not None:
        return None
    if singularity_crossings(steps["det_J2"]) or np.min(np.abs(steps["det_J2"])) < GUARD_MARGIN_SLACK * margin:
        return None
    samples = GlobalSettings.of(scenario).between_step_samples
    _, det = segment_forces(model, tr, F, rho1, np.arange(tr.n_poses - 1), samples)
    if np.any(np.sign(det) != np.sign(steps["det_J2"][0])):
        return None
    force = max_force(steps)
    if points is not None and points[0].size:
        tau_s, det_s = forces_at(model, tr, F, rho1, points[0], points[1])
        if not np.all(np.isfinite(tau_s)) or np.any(np.sign(det_s) != np.sign(steps["det_J2"][0])):
            return None
        force = max(force, float(tau_s.max()))
    return force, float(np.sign(steps["det_J2"][0]))


#: Smallest room stage 2 has above stage 1's max force (relative): see :func:`run_global`.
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

#: Steps back from stage 2's solution toward stage 1's, tried in turn (see :func:`_within_cap`).
CAP_BLENDS = (1.0, 1 - 1e-4, 1 - 1e-3, 1 - 1e-2, 0.9, 0.5)


def _within_cap(model, tr, F, rho_1, rho_2, scenario, margin: float, cap: float, points=None,
                along: float | None = None):
    """The first of ``rho_1 + lam (rho_2 - rho_1)``, lam in :data:`CAP_BLENDS`, that passes
    :func:`_check` with its max force within ``cap``, its check and lam; ``(None, None, None)`` if none.

    IPOPT meets ``t <= t_cap`` to its tolerance, and the lifted statics to theirs, so the
    model's force at its solution can exceed the cap by a hair (seen: 1.3e-5 N). ``rho_1``
    (the stage-1 solution) is within the cap, and a step back toward it removes the excess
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
        res = _check(model, tr, F, r, scenario, margin, points)
        if res and res[0] <= cap:
            if along is not None:
                t0 = time.perf_counter()
                peak = float(segment_peaks(model, tr, F, r, GlobalSettings.of(scenario).between_step_samples)[0].max())
                _CHECK_TIME[0] += time.perf_counter() - t0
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
        res = _check_timed(model, tr, F, r, scenario, margin, _points(nlp))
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


def _unsuccessful(ipopt_status: str) -> str:
    """The case's status when no IPOPT solve succeeded but a feasible candidate is kept."""
    if ipopt_status in BUDGET_STATUSES:
        return f"budget reached ({ipopt_status}): best feasible solution kept"
    return f"ipopt failed ({ipopt_status}): best feasible solution kept"


def _stage2_objective(model, tr, F, rho1, kind: str) -> float:
    """What stage 2 minimises, through the model: the energy, or the mean ``tau^T tau``."""
    steps = pose_table(model, tr, F, rho1)
    if kind == "energy":
        return energy(steps)
    _, tau = actuator_arrays(steps)
    return float(np.sum(tau ** 2) / tau.shape[0])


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


def _points(nlp):
    return nlp.segment_k, nlp.segment_u


#: Evenly spaced points added, besides its peak, on a segment the refinement picks: stage 1
#: moves a peak along its segment once a point pins it. Seed, 31 held, one point a segment, four
#: passes (docs/whole_trajectory_evidence.md, section 11): the path 0.19 % above ``t`` with the
#: peak alone, 0.01 % with these points; with them every combination within 0.21 %.
#: (0 was chosen when the points' interpolation was wrong: once any point's u is not 1/2, other
#: points' weights were wrong too.) A point already there is not added twice (``segment_grid``).
REFINE_DENSE = 3


def _refine(scenario, case, model, tr, F, nlp, force, label, rho1, sg, stats):
    """Mesh refinement: while some segment's between-pose force (as
    :func:`~prpr_nlp.results.max_force_between_steps` finds it) exceeds ``t`` by more
    than ``segment_tol``, add a point at the peak of each such segment (and
    :data:`REFINE_DENSE` evenly spaced ones) and solve again, warm, from the last solution.
    Returns the last NLP and its verified solution."""
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    passes, extra = [], (np.zeros(0, int), np.zeros(0))
    for _ in range(s.segment_refine):
        t0 = time.perf_counter()
        peak, u, _ = segment_peaks(model, tr, F, rho1, s.between_step_samples)
        _CHECK_TIME[0] += time.perf_counter() - t0
        bad = np.flatnonzero(peak > force * (1 + s.segment_tol))
        entry = {"t_N": force, "between_N": float(peak.max()), "segments_above": int(bad.size)}
        passes.append(entry)
        if not bad.size:
            break
        # the peak, and REFINE_DENSE evenly spaced points on the same segment (a solve can move a
        # peak along its segment)
        dense = np.arange(1, REFINE_DENSE + 1) / (REFINE_DENSE + 1)
        extra = (np.concatenate([extra[0], bad, np.repeat(bad, dense.size)]),
                 np.concatenate([extra[1], u[bad], np.tile(dense, bad.size)]))
        nlp2 = _build(scenario, case, model, tr, F, extra)
        r, _, st = nlp2.solve(rho1, sg, stage=0, warm=True, monotone=True)
        res = _check(model, tr, F, r, scenario, margin, _points(nlp2))
        entry.update(ipopt=verdict(st), iterations=st["iterations"], solve_s=st["solve_s"],
                     build_s=nlp2.build_s, points=nlp2.n_segment_points, result_N=None if res is None else res[0])
        stats["stage1_solve_s"] += st["solve_s"]
        if res is None or not st["success"]:
            break  # keep the last verified solution (its NLP has fewer points)
        nlp, force, label, rho1, sg = nlp2, res[0], f"refined[{label}]", r, res[1]
    stats["segment_refine"] = passes
    return nlp, force, label, rho1, sg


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
        tried_seg.append({"start": lab, "start_N": score, "ipopt": verdict(st),
                          "iterations": st["iterations"], "solve_s": st["solve_s"],
                          "result_N": None if res is None else res[0]})
        if res is not None and st["success"] and (found is None or res[0] < found[0]):
            found = (res[0], f"segments[{lab}]", r, res[1])
    stats["segments"] = {"starts": tried_seg, "build_s": nlp1.build_s, "poses_N": force,
                         "result_N": None if found is None else found[0], "kept": found is not None}
    if found is None:
        return None
    nlp, (force, label, rho1, sg) = nlp1, found
    if s.segment_refine:
        nlp, force, label, rho1, sg = _refine(scenario, case, model, tr, F, nlp, force, label, rho1, sg, stats)
    best_start = min((c[0] for c in (_check(model, tr, F, c[2], scenario, margin, _points(nlp))
                                     for c in candidates if not c[1].startswith("ipopt[")) if c), default=np.inf)
    stats["segment_points"] = nlp.n_segment_points
    return nlp, force, label, rho1, sg, best_start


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
        tried.append({"start": label, "start_N": score, "ipopt": verdict(st),
                      "iterations": st["iterations"], "solve_s": st["solve_s"],
                      "result_N": None if res is None else res[0]})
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
        if nlp.n_segment_points:
            # the points bound the path: its maximum may rise as the poses' may, by the cap's room
            # over stage 1, and segment_tol
            along = peak1 * (cap / force if force > 0 else 1.0) * (1 + s.segment_tol)
        elif peak1 is not None:
            along = peak1 * (1 + PATH_RISE)
        t0 = time.perf_counter()
        start = _stage2_start(model, tr, F, scenario, margin, nlp, cap, along, candidates, (label, rho1, sg),
                              s.second_stage)
        _CHECK_TIME[0] += time.perf_counter() - t0
        label2, rho_s, sg_s, obj_s = start
        r2, _, st2 = nlp.solve(rho_s, sg_s, stage=1, t_cap=cap * (1 - CAP_MARGIN), warm=True,
                               max_iter=s.stage2_max_iter)
        t0 = time.perf_counter()
        r2, res2, lam = _within_cap(model, tr, F, rho_s, r2, scenario, margin, cap, _points(nlp), along)
        e2 = None if res2 is None else energy(pose_table(model, tr, F, r2))
        # kept only if it improves stage 2's own objective over its start
        keep = res2 is not None and _stage2_objective(model, tr, F, r2, s.second_stage) < obj_s
        _CHECK_TIME[0] += time.perf_counter() - t0
        st2["return_status"] = verdict(st2)
        stats["stage2"] = {"objective": s.second_stage, "ipopt": st2["return_status"],
                           "iterations": st2["iterations"], "solve_s": st2["solve_s"],
                           "largest_multiplier": st2["largest_multiplier"],
                           "N": None if res2 is None else res2[0], "energy_J": e2, "kept": keep,
                           "step_toward_stage2": lam, "start": label2,
                           "start_energy_J": energy(pose_table(model, tr, F, rho_s))}
        if keep:
            rho1 = r2
        elif rho_s is not rho1:  # the cheaper start is itself a verified solution within the cap
            rho1, sg = rho_s, sg_s
        if status == "ok" and not st2["success"]:  # the energy is not at a stage-2 optimum: say so
            status = (f"budget reached (stage 2, {st2['return_status']}): best feasible solution kept"
                      if st2["return_status"] in BUDGET_STATUSES else
                      f"stage 2 failed ({st2['return_status']}): best feasible solution kept")
        message += (f"; stage 2 ({s.second_stage}, IPOPT {st2['return_status']} after {st2['iterations']} "
                    f"iterations{'' if label2 == label else f', from {label2}'}) {'kept' if keep else NOT_KEPT}")
    stats["build_s"] = sum(n.build_s for n in _BUILT)
    _BUILT.clear()
    seg_tried = (stats.get("segments") or {}).get("starts", [])
    stats["final_solve_s"] = next((x["solve_s"] for x in tried if f"ipopt[{x['start']}]" == label),
                                  next((x["solve_s"] for x in seg_tried if f"segments[{x['start']}]" == label), 0.0))
    if s.lower_bound:
        bound = lower_bound(scenario, case, model, tr, F, stats, (rho1, sg), [(c[2], c[3]) for c in candidates])
        result = max_force(pose_table(model, tr, F, rho1))
        stats["lower_bound_N"] = bound
        stats["gap"] = None if bound is None else (result - bound) / result
    stats["checks_s"] = _CHECK_TIME[0]
    return Solution(rho1=rho1, status=status, message=message, stats=stats)
