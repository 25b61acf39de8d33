"""The starts of method ``global`` (see :mod:`prpr_nlp.methods.global_method`).

1. the dynamic programme of :mod:`prpr_nlp.methods.dp_initialiser`, a path for each sign
   of det(J2) that has one (the only place where both signs are tried); with
   ``segment_points``, also the DP on the trajectory subdivided at the interior points,
   for the segments' NLP;
2. PPMP passes: step 2 from the DP paths' pose-0 configurations and from the minimiser
   of the forces at pose 0 (the method of [16]), with and without the singularity
   guard, and, with ``global_ppmp_step1``, from the PPMP's step 1 of the same
   combination, with and without the guard. A pass that changes the sign of det(J2)
   is no start.
"""

from __future__ import annotations

import time

import numpy as np

from ..evaluation.metrics import singularity_crossings
from . import ppmp
from .dp_initialiser import dp_paths, segment_dp_paths, within_speed_limit
from .settings import GlobalSettings
from .threads import solver_threads


def global_starts(scenario, case, model, tr, F, stats):
    """Candidate starts: ``[(label, rho1 (N, 3), sign of det(J2) to keep)]``. Fills ``stats``
    with ``dp_s``, ``dp_N``, ``initialiser_s`` and, for :func:`~prpr_nlp.methods.global_method.run_global`,
    ``_relax`` (the lower bound's grid values) and ``_segment_starts`` (with segment points)."""
    s = GlobalSettings.of(scenario)
    threads = solver_threads(s.threads)
    margin = s.guard_margin
    t0 = time.perf_counter()
    out = []
    relax = {} if s.lower_bound else None
    dp = dp_paths(model, tr, F, case.fixed, scenario.manipulator.stroke_m, scenario.manipulator.max_speed_m_s,
                  s.dp_grid_m, margin, threads, s.max_leg_swing_deg, relax)
    stats["_relax"] = relax
    if s.segment_points:  # starts for the segments' NLP (run_global), the interior points charged too
        seg = segment_dp_paths(model, tr, F, case.fixed, scenario.manipulator.stroke_m,
                               scenario.manipulator.max_speed_m_s, s.dp_grid_m, margin, s.segment_points + 1,
                               threads, s.max_leg_swing_deg)
        stats["_segment_starts"] = [
            (f"dp-segments{'+' if sg > 0 else '-'}",
             within_speed_limit(rho1, tr.dt, scenario.manipulator.max_speed_m_s, case.fixed), sg)
            for sg, (rho1, _) in sorted(seg.items(), key=lambda kv: kv[1][1])]
    stats["dp_s"] = time.perf_counter() - t0
    stats["dp_N"] = {("+" if sg > 0 else "-"): v for sg, (_, v) in dp.items()}
    for sg, (rho1, _) in sorted(dp.items(), key=lambda kv: kv[1][1]):
        out.append((f"dp{'+' if sg > 0 else '-'}", within_speed_limit(rho1, tr.dt, scenario.manipulator.max_speed_m_s,
                                                                       case.fixed), sg))
    solver = ppmp.CACHE.get(model, case.fixed, scenario)
    pose0 = [(f"dp{'+' if sg > 0 else '-'}", rho1[0]) for sg, (rho1, _) in dp.items()]
    pose0.append(("initial-pose", ppmp.initial_pose_start(model, tr, F, scenario, {})))
    if s.global_ppmp_step1:
        for guard in (False, True):
            pose0.append((f"step1{'-guard' if guard else ''}",
                          ppmp.step1_initial(solver, model, tr, F, scenario, case, guard, {})))
    for label, x0 in pose0:
        for guard in (False, True):
            sol = ppmp.pass_solution(solver, model, tr, F, x0, guard, {})
            if sol.status != "ok":
                continue
            det = model.evaluate(tr.P, tr.phi, sol.rho1, F)["det_J2"]
            # A pass that jumps a singularity is no start for an NLP that forbids the
            # jump: IPOPT would spend its budget restoring the sign (seen: 140 s).
            if singularity_crossings(det) == 0:
                out.append((f"ppmp[{label}{', guard' if guard else ''}]", sol.rho1, float(np.sign(det[0]))))
    stats["initialiser_s"] = time.perf_counter() - t0
    return out
