"""The starts of method ``global`` (see :mod:`prpr_nlp.methods.global_method`).

1. the dynamic programme of :mod:`prpr_nlp.methods.dp_initialiser`, a path for each sign
   of det(J2) that has one (the only place where both signs are tried), on the grid
   ``dp_grid_m`` and on each of ``dp_start_grids_m`` (labels ``dp+[9 mm]``); with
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

#: Starts refined by IPOPT: the best, and the next ones whose own max force is within this factor of it.
REFINE_WITHIN = 1.2
#: A further grid's candidate replaces the main grid's best only if lower by more than this (relative).
TIE_ROOM = 1e-6


def grid_label(cell: float) -> str:
    """``9 mm`` for a cell of 0.009 m: the suffix of a start from a further grid."""
    return f"{cell * 1000:g} mm"


def is_extra_grid(label: str) -> bool:
    """A start from one of ``dp_start_grids_m``, refined on its own (see ``run_global``)."""
    return label.startswith("dp") and label.endswith(" mm]")


def origin(label: str) -> str:
    """The start a candidate came from: ``dp+[9 mm]`` for ``ipopt[dp+[9 mm]]`` and for itself."""
    return label[len("ipopt["):-1] if label.startswith("ipopt[") else label


def _values_by_sign(paths) -> dict:
    """``{"+": value, "-": value}`` of the DP's ``{sign: (rho1, value)}``, for the stats."""
    return {("+" if sg > 0 else "-"): v for sg, (_, v) in paths.items()}


def segment_starts(scenario, case, model, tr, F, points: int, cell: float | None = None) -> list:
    """The paths of the DP run on the trajectory with every segment cut in ``points + 1`` (each sign's
    best, the better first; :func:`~prpr_nlp.methods.dp_initialiser.segment_dp_paths`), read back at the
    poses: ``[(label, rho1 (N, 3), sign)]``, labels ``dp-segments+`` and ``dp-segments-``. On a grid of
    ``cell`` (default ``dp_grid_m``)."""
    s = GlobalSettings.of(scenario)
    seg = segment_dp_paths(model, tr, F, case.fixed, scenario.manipulator.stroke_m,
                           scenario.manipulator.max_speed_m_s, s.dp_grid_m if cell is None else cell,
                           s.guard_margin, points + 1,
                           solver_threads(s.threads), s.max_leg_swing_deg)
    return [(f"dp-segments{'+' if sg > 0 else '-'}",
             within_speed_limit(rho1, tr.dt, scenario.manipulator.max_speed_m_s, case.fixed), sg)
            for sg, (rho1, _) in sorted(seg.items(), key=lambda kv: kv[1][1])]


def global_starts(scenario, case, model, tr, F, stats):
    """Candidate starts: ``[(label, rho1 (N, 3), sign of det(J2) to keep)]``. Fills ``stats``
    with ``dp_s``, ``dp_N``, ``initialiser_s`` and, for :func:`~prpr_nlp.methods.global_method.run_global`,
    ``_segment_starts`` (with segment points)."""
    s = GlobalSettings.of(scenario)
    threads = solver_threads(s.threads)
    margin = s.guard_margin
    t0 = time.perf_counter()
    out = []
    dp = dp_paths(model, tr, F, case.fixed, scenario.manipulator.stroke_m, scenario.manipulator.max_speed_m_s,
                  s.dp_grid_m, margin, threads, s.max_leg_swing_deg)
    if s.segment_points:  # starts for the segments' NLP (run_global), the interior points charged too
        stats["_segment_starts"] = segment_starts(scenario, case, model, tr, F, s.segment_points)
    stats["dp_N"] = _values_by_sign(dp)
    paths = [("", dp)]
    # Other grids find other basins: the min-max NLP has many local optima, and which one a
    # grid's path lands in is not monotone in the cell (seed, 31 held: 252.4 N from 14 mm,
    # 256.6 from 12, 253.6 from 11, 237.9 from 9; docs/whole_trajectory_evidence.md, section 8).
    stats["dp_grids"] = []
    for cell in s.dp_start_grids_m:
        t1 = time.perf_counter()
        extra = dp_paths(model, tr, F, case.fixed, scenario.manipulator.stroke_m,
                         scenario.manipulator.max_speed_m_s, cell, margin, threads, s.max_leg_swing_deg)
        paths.append((f"[{grid_label(cell)}]", extra))
        stats["dp_grids"].append({"grid_m": cell, "N": _values_by_sign(extra), "s": time.perf_counter() - t1})
    stats["dp_s"] = time.perf_counter() - t0
    for suffix, grid_paths in paths:
        for sg, (rho1, _) in sorted(grid_paths.items(), key=lambda kv: kv[1][1]):
            out.append((f"dp{'+' if sg > 0 else '-'}{suffix}",
                        within_speed_limit(rho1, tr.dt, scenario.manipulator.max_speed_m_s, case.fixed), sg))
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


def to_refine(scored, budget: int, best_score: float, candidates, solved):
    """The starts to refine by a stage-1 IPOPT solve, in order, decided between solves (a
    generator: ``candidates`` and ``solved`` grow as they are solved). The starts of
    ``dp_grid_m`` and the PPMP passes as before: at most ``budget``, stopping at the first
    far worse than the best start or no better than a verified solution in hand. Then the
    best path of each further grid (``dp_start_grids_m``), whatever is in hand, unless its own
    force is more than ``REFINE_WITHIN`` times the best start's: it is there to reach another
    basin, and a solution in hand says nothing about that basin."""
    main = [r for r in scored if not is_extra_grid(r[1])]
    main_best = main[0][0] if main else best_score  # the main starts are judged among themselves, as before
    for score, label, rho1, sg in main[:budget]:
        if score > REFINE_WITHIN * main_best:
            break  # far worse than the best start: its IPOPT solve rarely pays (often 30 s for nothing)
        own = [c[0] for c in candidates if not is_extra_grid(origin(c[1]))]
        if any(solved) and own and score >= min(own) - 1e-9:
            break  # no better than a verified solution already in hand (a solve from it cost 140 s once)
        yield score, label, rho1, sg
    grids = {}
    for r in scored:  # sorted: the first of each grid is its best path
        if is_extra_grid(r[1]):
            grids.setdefault(r[1][r[1].index("["):], r)
    for score, label, rho1, sg in grids.values():
        if score <= REFINE_WITHIN * best_score:
            yield score, label, rho1, sg


def best_candidate(candidates):
    """The candidate of least force. One from a further grid (``dp_start_grids_m``) must be
    lower by more than :data:`TIE_ROOM` (relative) than the best of the others: a tie is the same
    optimum reached along another path (seed, all three held: 387.31 N from either grid), and
    keeping the main grid's then leaves the result, stage 2 included, as with the one grid."""
    best = min(candidates, key=lambda c: c[0])
    own = [c for c in candidates if not is_extra_grid(origin(c[1]))]
    if own and is_extra_grid(origin(best[1])):
        first = min(own, key=lambda c: c[0])
        if first[0] <= best[0] * (1 + TIE_ROOM):
            return first
    return best
