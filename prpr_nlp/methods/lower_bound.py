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


def lower_bound(scenario, case, model, tr, F, relax, stats, result=None):
    """The problem without coupling between poses (no velocity limits, no leg-swing limit;
    each pose's best on its own, the held lengths shared, one sign of det(J2) kept at
    every pose), at the poses only: its value is at most the NLP's, whatever
    ``segment_points``. Its grid value (the DP's grid, from the DP's own costs) is
    refined by IPOPT, per sign, on the poses that decide it (grid value within
    :data:`BOUND_WITHIN` of the largest), started from the grid's best points, the
    poses whose grid value exceeds the refined value added until there are none (a
    subset's value is a relaxation too); the bound is the smaller of the two signs'.
    ``result``, ``(rho1 (N, 3), sign)`` of the NLP's solution, is feasible for the
    relaxation: for its sign, its own largest force on the refined poses is a value too,
    and it is the first start, so the refined value never exceeds the result's force.
    Each solve uses IPOPT's monotone barrier update, and the adaptive one if that fails
    (each failed on one combination of the seed where the other converged).
    A local refinement of a grid value: not a certificate (see docs/whole_trajectory_evidence.md)."""
    t0 = time.perf_counter()
    s = GlobalSettings.of(scenario)
    margin = s.guard_margin
    lo, hi = scenario.manipulator.stroke_m
    per_sign = {}
    for sg, (grid_value, rho1, per_pose) in sorted(relax.items()):
        S_ = np.flatnonzero(per_pose >= BOUND_WITHIN * grid_value)
        entry = {"grid_N": grid_value, "N": None, "iterations": 0, "solves": 0, "rounds": 0, "poses_refined": 0}
        verdicts = []
        own = result is not None and result[1] == sg
        if own:  # the result's largest |tau| at each pose, once: its value on any subset of the poses
            own_force = np.abs(actuator_arrays(pose_table(model, tr, F, result[0]))[1]).max(axis=1)
        for _ in range(BOUND_ROUNDS):
            sub = tr.subset(S_)
            nlp = WholeTrajectoryNLP(model, case.fixed, sub, F[S_], (lo, hi), scenario.manipulator.max_speed_m_s,
                                     margin, "condensed", "none",
                                     {"ipopt.max_iter": BOUND_MAX_ITER,
                                      "ipopt.max_wall_time": min(s.ipopt_max_wall_s, BOUND_WALL_S)},
                                     coupled=False)
            # the result, restricted to these poses, is a point of the relaxation: its force is a value
            values = [float(own_force[S_].max())] if own else []
            for r0 in ([result[0][S_]] if own else []) + [rho1[S_]]:
                for monotone in (True, False):
                    r, _, st = nlp.solve(r0, sg, stage=0, warm=True, monotone=monotone)
                    steps = pose_table(model, sub, F[S_], r)
                    ok = (st["success"] and np.all(np.isfinite(steps["det_J2"]))
                          and np.all(sg * steps["det_J2"] >= margin - 1e-6)
                          and feasibility_violation(steps, sub, (lo, hi), np.inf, model.manipulator) is None)
                    entry["iterations"] += st["iterations"]
                    entry["solves"] += 1
                    verdicts.append(verdict(st))
                    if ok:
                        values.append(max_force(steps))
                        break
            if not values:  # the previous round's value stands: a subset's relaxation is one too
                break
            entry.update(N=min(values), poses_refined=int(S_.size), rounds=entry["rounds"] + 1)
            more = np.setdiff1d(np.flatnonzero(per_pose > entry["N"]), S_)
            if not more.size:  # every other pose's grid value, an upper estimate of its own, is below
                break
            S_ = np.union1d(S_, more[np.argsort(-per_pose[more], kind="stable")][:BOUND_ADD])
        entry["ipopt"] = ", ".join(dict.fromkeys(verdicts))  # the distinct verdicts, in order
        per_sign["+" if sg > 0 else "-"] = entry
    vals = [v["N"] for v in per_sign.values()]
    bound = None if not vals or None in vals else min(vals)
    stats["lower_bound"] = {"grid_m": s.dp_grid_m, "signs": per_sign, "s": time.perf_counter() - t0}
    return bound
