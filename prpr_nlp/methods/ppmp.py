"""The paper's two-step PPMP (Section 4) and the original method of [16].

* Step 2 (:mod:`prpr_nlp.ppmp_step`): pose by pose, warm-started, minimise ``tau^T tau``.
* Step 1, method ``ppmp`` (Eq. 7): the initial base lengths, held ones included,
  minimise the largest ``|tau|`` over the whole step-2 pass started there. The
  objective is a maximum over a chain of warm-started local solves: non-smooth and
  flat in places, so a seeded multistart (corners, centre, [16]'s start, a Latin
  hypercube), evaluated as parallel passes, is followed by compass searches
  (derivative-free, exact on the bounds) from the best starts.
* Method ``ppmp-initial-pose`` ([16]): the initial configuration minimises
  ``tau^T tau`` at pose 0 alone, by a deterministic grid of local solves (the
  global search), then the same step 2.
"""

from __future__ import annotations

import time

import numpy as np

from ..evaluation.case_result import Solution
from ..evaluation.feasibility import GUARD_MARGIN_SLACK
from ..model.combinations import fixed_tag
from .ppmp_ipopt import Step2Ipopt
from .ppmp_step import Step2
from .settings import PPMPSettings, StepSettings
from .threads import solver_threads

#: A pass that fails scores this (N) in step 1's search.
INFEASIBLE_SCORE = 1e12


def step_settings(scenario) -> StepSettings:
    """Step 2's settings of a scenario (:class:`~prpr_nlp.methods.settings.StepSettings`)."""
    return PPMPSettings.of(scenario).step


class Step2Cache:
    """Step-2 solvers, built once per (model, combination, solver kind) and reused."""

    def __init__(self):
        self._solvers = {}

    def newton(self, model, fixed, settings: StepSettings) -> Step2:
        """The projected-Newton step 2 of a combination, whatever ``solver.step2`` says."""
        key = (id(model), tuple(fixed), "newton", settings)
        if key not in self._solvers:
            self._solvers[key] = Step2(model, fixed, settings)
        return self._solvers[key]

    def get(self, model, fixed, scenario):
        """The step 2 of a combination that the scenario's ``solver.step2`` chooses."""
        p = PPMPSettings.of(scenario)
        key = (id(model), tuple(fixed), p.step2, p.step)
        if key not in self._solvers:
            cls = Step2 if p.step2 == "newton" else Step2Ipopt
            self._solvers[key] = cls(model, fixed, p.step)
        return self._solvers[key]


CACHE = Step2Cache()


def pass_solution(solver, model, tr, F, rho1_0, keep_sign: bool, stats: dict) -> Solution:
    """One step-2 pass turned into a :class:`Solution`, stopped at the first infeasible pose."""
    lo, hi = solver.settings.stroke
    rho2_0 = model.evaluate(tr.P[:1], tr.phi[:1], np.asarray(rho1_0)[None], F[:1])["rho2"][0]
    if np.any(rho2_0 < lo - 1e-12) | np.any(rho2_0 > hi + 1e-12):
        j = int(np.argmax((rho2_0 < lo) | (rho2_0 > hi)))
        return Solution(rho1=np.zeros((0, 3)), status="infeasible at pose 0",
                        message=f"the initial configuration puts rho_{j + 1}2 = {rho2_0[j]:.6f} m outside the "
                                f"stroke [{lo}, {hi}] m", stats=stats)
    t0 = time.perf_counter()
    rho1, feasible, converged, iters, sgn = solver.run(tr, F, rho1_0, keep_sign=keep_sign)
    stats["step2_wall_s"] = time.perf_counter() - t0
    stats["iterations"] = int(iters.sum())
    stats["det_sign_kept"] = int(sgn)
    n = tr.n_poses
    status, message = "ok", ""
    if not feasible.all():
        k = int(np.argmin(feasible)) + 1
        n = k
        status = f"infeasible at pose {k}"
        message = (f"no base lengths meet the strokes and the speed limit at pose {k} from pose {k - 1}; "
                   f"poses 0..{k - 1} kept")
    bad = np.flatnonzero(~converged[: n - 1]) + 1
    stats["unconverged_poses"] = int(bad.size)
    if status == "ok" and bad.size:
        status = f"budget reached: not converged at {bad.size} poses"
        message = (f"the pose solver reached its iteration budget without converging at poses "
                   f"{', '.join(map(str, bad[:10]))}" + (" ..." if bad.size > 10 else "") +
                   "; the last iterate of each pose is kept (it meets every limit)")
    cols = {"solver_converged": np.concatenate([[1], converged.astype(int)]),
            "solver_iterations": np.concatenate([[0], iters])}
    return Solution(rho1=rho1[:n], status=status, message=message, stats=stats, columns=cols)


def batch_max_force(solver, model, tr, F, starts, keep_sign: bool, threads: int) -> np.ndarray:
    """Step 1's objective (Eq. 7) at several starts: the largest |tau| over each pass,
    or :data:`INFEASIBLE_SCORE` where the pass fails or pose 0 is outside the strokes."""
    starts = np.atleast_2d(starts)
    m, N = starts.shape[0], tr.n_poses
    if hasattr(solver, "run_many"):
        rho1, feas, conv = solver.run_many(tr, F, starts, keep_sign, threads)
    else:
        runs = [solver.run(tr, F, x, keep_sign) for x in starts]
        rho1 = np.stack([r[0] for r in runs])
        feas, conv = np.stack([r[1] for r in runs]), np.stack([r[2] for r in runs])
    ev = model.evaluate(np.tile(tr.P, (m, 1)), np.tile(tr.phi, m), rho1.reshape(-1, 3), np.tile(F, (m, 1)))
    tau = np.abs(np.hstack([ev["tau1"], ev["tau2"]])).reshape(m, N, 6)
    lo, hi = solver.settings.stroke
    rho2_0 = ev["rho2"].reshape(m, N, 3)[:, 0]
    ok = feas.all(axis=1) & conv.all(axis=1) & np.all((rho2_0 >= lo) & (rho2_0 <= hi), axis=1)
    score = tau.max(axis=(1, 2))
    score[~ok | ~np.isfinite(score)] = INFEASIBLE_SCORE
    return score


def latin_hypercube(rng: np.random.Generator, n: int, lo: float, hi: float, dim: int = 3) -> np.ndarray:
    """n seeded space-filling points in the cube [lo, hi]^dim."""
    u = (rng.permuted(np.tile(np.arange(n), (dim, 1)), axis=1).T + rng.random((n, dim))) / n
    return lo + (hi - lo) * u


def pattern_search(fun, x0, f0, lo, hi, max_evals: int, step: float, min_step: float = 1e-4):
    """Compass search in the box: poll x +- step e_i (clipped) together, move to the best
    improvement, halve the step when none. Derivative-free, so the non-smooth max of
    Eq. (7) is no obstacle, and bounds are respected exactly (optima often lie on them)."""
    x, f, evals = np.asarray(x0, float), float(f0), 0
    dim = x.size
    while evals < max_evals and step >= min_step:
        polls = np.clip(np.vstack([x + step * e for e in np.vstack([np.eye(dim), -np.eye(dim)])]), lo, hi)
        polls = polls[np.any(np.abs(polls - x) > 0, axis=1)]
        if polls.size == 0:
            step /= 2
            continue
        vals = fun(polls)
        evals += len(polls)
        i = int(np.argmin(vals))
        if vals[i] < f - 1e-9:
            x, f = polls[i], float(vals[i])
        else:
            step /= 2
    return x, f, evals


def step1_initial(solver, model, tr, F, scenario, case, keep_sign: bool, stats: dict) -> np.ndarray:
    """Eq. (7): the start (all three base lengths, held ones included) minimising the
    pass's largest force. Candidates: the box's corners and centre, the start of [16]
    (so that step 1 is never worse than the method it improves on), and a seeded
    Latin hypercube; then compass searches from the best few."""
    p = PPMPSettings.of(scenario)
    lo, hi = p.step.stroke
    threads = solver_threads(p.threads)
    # Seeded from the scenario and the case id, so that every case is reproducible alone.
    rng = np.random.default_rng([p.seed, *map(ord, case.id)])
    corners = np.array(np.meshgrid(*[[lo, hi]] * 3, indexing="ij")).reshape(3, -1).T
    starts = np.vstack([corners, [[(lo + hi) / 2] * 3], initial_pose_start(model, tr, F, scenario, {}),
                        latin_hypercube(rng, p.multistart_points, lo, hi)])
    fun = lambda X: batch_max_force(solver, model, tr, F, X, keep_sign, threads)
    t0 = time.perf_counter()
    scores = fun(starts)
    evals = len(starts)
    best = int(np.argmin(scores))
    best_x, best_f = starts[best], float(scores[best])
    for i in np.argsort(scores, kind="stable")[: p.local_searches]:
        if scores[i] >= INFEASIBLE_SCORE:
            break
        x, f, n = pattern_search(fun, starts[i], scores[i], lo, hi, p.local_evaluations, step=0.02)
        evals += n
        if f < best_f:
            best_x, best_f = x, f
    # the best of the seeded samples alone: what the random part of the multistart found
    sampled = float(np.min(scores[len(corners) + 2:], initial=np.inf))
    stats.update(step1_evaluations=evals, step1_wall_s=time.perf_counter() - t0, step1_best_N=best_f,
                 step1_best_sample_N=sampled)
    return np.asarray(best_x, float)


def initial_pose_start(model, tr, F, scenario, stats: dict) -> np.ndarray:
    """[16]: minimise tau^T tau at pose 0 over all three base lengths (strokes only).

    A global search by a deterministic grid of local solves: the pose-0 problem is
    the step-2 pose problem with no previous pose (a speed limit that never binds).
    """
    p = PPMPSettings.of(scenario)
    pose0 = CACHE.newton(model, (), p.step)
    lo, hi = p.step.stroke
    g = np.linspace(lo, hi, p.initial_pose_grid)
    starts = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    n = starts.shape[0]
    rho2 = model.evaluate(np.repeat(tr.P[:1], n, 0), np.repeat(tr.phi[:1], n), starts, np.repeat(F[:1], n, 0))[
        "rho2"]
    state = np.hstack([starts, rho2])
    forever = 1e9  # s: no speed limit at pose 0
    out = pose0.step.map(n)(state.T, np.repeat(tr.P[:1].T, n, 1), np.full((1, n), tr.phi[0]),
                            np.repeat(F[:1].T, n, 1), np.full((1, n), forever), np.zeros((1, n)))
    cand = np.asarray(out[0])[:3].T
    ok = (np.asarray(out[1]).ravel() > 0.5) & (np.asarray(out[2]).ravel() > 0.5)
    ev = model.evaluate(np.repeat(tr.P[:1], n, 0), np.repeat(tr.phi[:1], n), cand, np.repeat(F[:1], n, 0))
    f = np.sum(ev["tau1"] ** 2 + ev["tau2"] ** 2, axis=1)
    f[~ok] = np.inf
    i = int(np.argmin(f))
    stats.update(initial_pose_starts=n, initial_pose_objective_N2=float(f[i]))
    return cand[i]


def run_ppmp(scenario, case, model, tr, F) -> Solution:
    """Methods ``ppmp`` (step 1 then step 2, or a given start) and ``ppmp-initial-pose``."""
    settings = PPMPSettings.of(scenario)
    solver = CACHE.get(model, case.fixed, scenario)
    keep_sign = case.singularity_guard
    stats = {"dokr": 3 - len(case.fixed), "combination": fixed_tag(case.fixed), "step2": settings.step2}
    if case.method == "ppmp-initial-pose":
        rho1_0 = initial_pose_start(model, tr, F, scenario, stats)
    elif case.initial == "given":
        rho1_0 = np.asarray(case.initial_rho1_m, float)
    else:
        rho1_0 = step1_initial(solver, model, tr, F, scenario, case, keep_sign, stats)
    sol = pass_solution(solver, model, tr, F, rho1_0, keep_sign, stats)
    # the pass compiled to C by now (prpr_nlp.model.native, once step 1's passes pay for it): the same numbers
    stats["step2_compiled"] = bool(getattr(solver, "step", None) is not None and solver.step.is_a("External"))
    return guard_checked(sol, model, tr, F, settings.step.guard_margin) if keep_sign else sol


def guard_checked(sol: Solution, model, tr, F, margin: float) -> Solution:
    """A guarded pass that does not keep its margin (``|det(J2)| >= GUARD_MARGIN_SLACK guard_margin``,
    the guard being a penalty) says so: the status becomes ``infeasible at pose k`` (the first pose
    below), poses 0..k-1 kept."""
    n = np.asarray(sol.rho1).reshape(-1, 3).shape[0]
    if n == 0:
        return sol
    det = model.evaluate(tr.P[:n], tr.phi[:n], np.asarray(sol.rho1).reshape(-1, 3), F[:n])["det_J2"]
    below = ~(np.abs(det) >= GUARD_MARGIN_SLACK * margin)
    sol.stats["guard_min_abs_det_J2"] = float(np.min(np.abs(det)))
    if not below.any():
        return sol
    k = int(np.argmax(below))
    sol.status = f"infeasible at pose {k}"
    floor = GUARD_MARGIN_SLACK * margin
    sol.message = (f"the singularity guard's margin is not met: |det(J2)| = {abs(float(det[k])):.4g} < "
                   f"{GUARD_MARGIN_SLACK:g} x solver.guard_margin = {floor:g} at pose {k}"
                   + (f"; poses 0..{k - 1} kept" if k else "; no pose kept"))
    sol.rho1 = np.asarray(sol.rho1).reshape(-1, 3)[:k]
    sol.columns = {c: np.asarray(v)[:k] for c, v in sol.columns.items()}
    return sol
