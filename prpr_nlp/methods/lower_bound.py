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
from ..evaluation.metrics import max_force, pose_table
from .settings import GlobalSettings
from .whole_trajectory import WholeTrajectoryNLP, verdict

#: The lower bound refines the poses whose grid value is within this factor of the largest,
#: in up to BOUND_ROUNDS rounds.
BOUND_WITHIN, BOUND_ROUNDS = 0.95, 4
#: Wall-time net of a bound solve: the bound is a figure in the stats, never the solution, so a
#: net that binds changes no result (seen: the uncoupled NLP over all 801 poses with 11 held,
#: 21 iterations in 600 s; on the deciding poses only it takes seconds).
BOUND_WALL_S = 10.0
#: Iterations of a bound solve (seen: 500 without convergence with 21 held, 140 poses; 12 to 71 elsewhere).
BOUND_MAX_ITER = 150


def lower_bound(scenario, case, model, tr, F, relax, stats):
    """The problem without coupling between poses (no velocity limits, no leg-swing limit;
    each pose's best on its own, the held lengths shared, one sign of det(J2) kept at
    every pose), at the poses only: its value is at most the NLP's, whatever
    ``segment_points``. Its grid value (the DP's grid, from the DP's own costs) is
    refined by IPOPT, per sign, on the poses that decide it (grid value within
    :data:`BOUND_WITHIN` of the largest), started from the grid's best points, the
    poses whose grid value exceeds the refined value added until there are none (a
    subset's value is a relaxation too); the bound is the smaller of the two signs'.
    A local refinement of a grid value: not a certificate (see docs/whole_trajectory_evidence.md)."""
    t0 = time.perf_counter()
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    lo, hi = scenario.manipulator.stroke_m
    per_sign = {}
    for sg, (grid_value, rho1, per_pose) in sorted(relax.items()):
        S_ = np.flatnonzero(per_pose >= BOUND_WITHIN * grid_value)
        entry = {"grid_N": grid_value, "N": None}
        for _ in range(BOUND_ROUNDS):
            sub = tr.subset(S_)
            nlp = WholeTrajectoryNLP(model, case.fixed, sub, F[S_], (lo, hi), scenario.manipulator.max_speed_m_s,
                                     margin, "condensed", "none",
                                     {"ipopt.max_iter": BOUND_MAX_ITER,
                                      "ipopt.max_wall_time": min(s.ipopt_max_wall_s, BOUND_WALL_S)},
                                     coupled=False)
            r, _, st = nlp.solve(rho1[S_], sg, stage=0, warm=True)
            steps = pose_table(model, sub, F[S_], r)
            ok = (st["success"] and np.all(np.isfinite(steps["det_J2"]))
                  and np.all(sg * steps["det_J2"] >= margin - 1e-6)
                  and feasibility_violation(steps, sub, (lo, hi), np.inf, model.manipulator) is None)
            entry.update(ipopt=verdict(st), iterations=entry.get("iterations", 0) + st["iterations"],
                         poses_refined=int(S_.size))
            if not ok:
                entry["N"] = None
                break
            entry["N"] = max_force(steps)
            more = np.setdiff1d(np.flatnonzero(per_pose > entry["N"]), S_)
            if not more.size:  # every other pose's grid value, an upper estimate of its own, is below
                break
            S_ = np.union1d(S_, more)
        per_sign["+" if sg > 0 else "-"] = entry
    vals = [v["N"] for v in per_sign.values()]
    bound = None if not vals or None in vals else min(vals)
    stats["lower_bound"] = {"grid_m": s.dp_grid_m, "signs": per_sign, "s": time.perf_counter() - t0}
    return bound
