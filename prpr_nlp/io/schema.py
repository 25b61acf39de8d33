"""The scenario schema: every key, its check and its default, in one place.

Each key is ``(checker, default)``; a checker returns the value normalised or raises
:class:`~prpr_nlp.exceptions.ScenarioError` naming the dotted path and the value.
These tables are the one source of defaults: ``configs/spiral.yaml`` lists the
same values for the reader, and a test checks that the two agree.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from ..exceptions import ScenarioError
from ..methods.registry import METHODS
from ..model import MANIPULATORS, PRPR

# --- a small schema: each key is (checker, default) -------------------------------

def number(positive=False, nonneg=False, lo=None, hi=None, integer=False):
    def check(path, v):
        if isinstance(v, (np.integer, np.floating)):  # numpy's scalars, from a user's script: as Python's
            v = v.item()
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ScenarioError(path, "must be a number", v)
        if isinstance(v, int) and abs(v) > 1.7976931348623157e308:  # beyond the largest float
            raise ScenarioError(path, "must be finite", v)
        if integer and not float(v).is_integer():
            raise ScenarioError(path, "must be an integer", v)
        if not math.isfinite(v):
            raise ScenarioError(path, "must be finite", v)
        if positive and v <= 0:
            raise ScenarioError(path, "must be positive", v)
        if nonneg and v < 0:
            raise ScenarioError(path, "must not be negative", v)
        if lo is not None and v < lo or hi is not None and v > hi:
            bound = (f"must be within [{lo}, {hi}]" if lo is not None and hi is not None
                     else f"must be at least {lo}" if lo is not None else f"must be at most {hi}")
            raise ScenarioError(path, bound, v)
        return int(v) if integer else float(v)
    return check


def vector(n, **kw):
    item = number(**kw)

    def check(path, v):
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise ScenarioError(path, f"must be a list of {n} numbers", v)
        return [item(f"{path}[{i}]", x) for i, x in enumerate(v)]
    return check


def cells(max_items: int, hi: float):
    """A list of at most ``max_items`` grid cells in metres, each positive and at most ``hi``."""
    item = number(positive=True, hi=hi)

    def check(path, v):
        if not isinstance(v, (list, tuple)) or len(v) > max_items:
            raise ScenarioError(path, f"must be a list of at most {max_items} numbers", v)
        return [item(f"{path}[{i}]", x) for i, x in enumerate(v)]
    return check


def choice(*choices):
    def check(path, v):
        if v not in choices or isinstance(v, bool) and not any(v is c for c in choices):  # True == 1
            raise ScenarioError(path, f"must be one of {', '.join(map(str, choices))}", v)
        return v
    return check


def non_empty_str(path, v):
    if not isinstance(v, str) or not v:
        raise ScenarioError(path, "must be a non-empty string", v)
    return v


def boolean(path, v):
    if not isinstance(v, bool):
        raise ScenarioError(path, "must be true or false", v)
    return v


def _stroke(path, v):
    lo, hi = vector(2, nonneg=True)(path, v)
    if lo >= hi:
        raise ScenarioError(path, "min must be below max", v)
    return [lo, hi]


def _leg_angles(path, v):
    a = vector(3, lo=-720.0, hi=720.0)(path, v)
    if any(abs(math.remainder(a[i] - a[j], 360.0)) < 1e-9 for i, j in ((0, 1), (1, 2), (0, 2))):
        raise ScenarioError(path, "must be three distinct angles (mod 360)", v)  # else n_i1 = 0/0
    return a


MANIPULATOR_KEYS: dict[str, tuple[Callable, Any]] = {
    "base_side_m": (number(positive=True, hi=100.0), 0.3),
    "platform_side_m": (number(positive=True, hi=100.0), 0.05),
    "leg_angles_deg": (_leg_angles, [90.0, 210.0, 330.0]),
    "stroke_m": (_stroke, [0.01, 0.29]),
    "max_speed_m_s": (number(positive=True), 0.15),
}

_POSES = (number(integer=True, lo=2, hi=200_000), 801)
COMMON_TRAJECTORY_KEYS = {
    "speed_m_s": (number(positive=True), 0.005),
    "phi_deg": (number(lo=-360.0, hi=360.0), 30.0),
}
TRAJECTORY_KEYS = {
    "spiral": {
        "center_m": (vector(2), [-0.05, 0.0]),
        "a_m": (number(positive=True), 0.03),
        "psi_deg": (number(lo=1.0, hi=89.0), 75.0),
        "beta_start_deg": (number(lo=-3600.0, hi=3600.0), 0.0),
        "beta_end_deg": (number(lo=-3600.0, hi=3600.0), 360.0),
        "poses": _POSES,
    },
    "circle": {
        "center_m": (vector(2), [0.0, 0.0]),
        "radius_m": (number(positive=True), 0.03),
        "start_deg": (number(lo=-3600.0, hi=3600.0), 0.0),
        "end_deg": (number(lo=-3600.0, hi=3600.0), 360.0),
        "poses": _POSES,
    },
    "line": {
        "start_m": (vector(2), [-0.03, 0.0]),
        "end_m": (vector(2), [0.03, 0.0]),
        "poses": _POSES,
    },
    "csv": {"path": (non_empty_str, None)},
}

WRENCH_KEYS = {
    "tangential": {
        "force_N": (number(nonneg=True, hi=1e7), 100.0),
        "force_sign": (choice(1, -1), 1),
        "moment_Nm": (number(lo=-1e7, hi=1e7), 10.0),
    },
    "constant": {
        "force_xy_N": (vector(2, lo=-1e7, hi=1e7), [0.0, 0.0]),
        "moment_Nm": (number(lo=-1e7, hi=1e7), 10.0),
    },
}

SOLVER_KEYS = {
    "seed": (number(integer=True, nonneg=True), 0),
    "between_step_samples": (number(integer=True, lo=1, hi=1000), 16),
    # PPMP step 2 (ppmp_step.py): projected Newton, or IPOPT pose by pose (reference)
    "step2": (choice("newton", "ipopt"), "newton"),
    "newton_iterations": (number(integer=True, lo=1, hi=1000), 40),
    "trust_radius_m": (number(positive=True, hi=1.0), 0.002),
    # PPMP step 1 (Eq. 7): seeded multistart, then compass searches from the best starts
    "multistart_points": (number(integer=True, lo=1, hi=100_000), 64),
    "local_searches": (number(integer=True, nonneg=True, hi=1000), 4),
    "local_evaluations": (number(integer=True, lo=4, hi=100_000), 120),
    "threads": (number(integer=True, nonneg=True, hi=256), 0),  # passes evaluated in parallel; 0: all cores
    # ppmp-initial-pose: grid of local solves per axis at pose 0
    "initial_pose_grid": (number(integer=True, lo=1, hi=50), 5),
    # whole-trajectory NLP (whole_trajectory.py)
    "formulation": (choice("condensed", "lifted"), "lifted"),
    "dp_grid_m": (number(positive=True, hi=0.1), 0.014),  # cell of the dynamic-programming initialiser
    # global: further DP grids; the best path of each is refined by one more stage-1 IPOPT solve.
    # [0.009] on the seed (docs/whole_trajectory_evidence.md, section 8): 11 held 293.7 -> 271.1 N,
    # 31 held 252.4 -> 239.1 N, none 240.5 -> 237.9 N (but 435 J), 21 held 254.6 -> 251.4 N; but
    # the force between poses rises (none 264 -> 292 N, 11 held 294 -> 423 N) and with 11 and 31 held
    # stage 2 diverges (stopped by ipopt_monitor: "stage 2 failed"); default [] (one grid, as before)
    "dp_start_grids_m": (cells(4, 0.1), []),
    "second_stage": (choice("energy", "tau2", "none"), "energy"),
    "force_slack": (number(nonneg=True, hi=1.0), 0.005),  # second stage keeps max force <= (1 + slack) t*
    "ipopt_max_iter": (number(integer=True, lo=1, hi=100_000), 500),
    "global_refine": (number(integer=True, lo=1, hi=100), 2),  # best starts refined by IPOPT
    "global_ppmp_step1": (boolean, False),  # also start from the full PPMP (step 1) of the combination
    # IPOPT budget of the second stage (the seed's eight combinations: 10 to 390 iterations; the
    # quickstart's 571 to 1,009 under rounding-level changes of its inputs, docs/formulation.md)
    "stage2_max_iter": (number(integer=True, lo=1, hi=100_000), 2000),
    # per IPOPT solve: a safety net far above the iteration budgets. A wall-time limit that
    # binds makes the result depend on the machine's speed and load (seen: another optimum
    # under load with 30 s); the iteration budgets are what make runs repeatable.
    "ipopt_max_wall_s": (number(positive=True), 600.0),
    # global: largest turn of a distal leg between two poses; keeps the straight segment
    # between poses away from rho_i2 = 0 and from the det(J2) = 0 it brings
    "max_leg_swing_deg": (number(positive=True, hi=90.0), 90.0),
    # global: interior points per segment between poses where |tau| <= t too (0: none on every
    # segment), and passes of mesh refinement adding a point at the peak of every segment whose
    # between-pose force exceeds t by more than segment_tol (with segment_points 0, the points of
    # the refinement alone), for stage 1 and then for stage 2. Default 6 passes alone: on the seed
    # every combination's force along the whole path within 0.26 % of its force at the poses (none
    # fixed 263.0 N along the path; the poses-only problem, the paper's, segment_refine 0: 264.1 N
    # between poses for 240.5 N at them); 6 is what the quickstart's 101 poses need (0.2 %; 6.1 %
    # after 4). With 1 point and 4 passes (configs/spiral_path.yaml) none fixed 250.35 N along the
    # path, at 2.4 times the time (docs/whole_trajectory_evidence.md, sections 11, 14 and 17); since
    # 2026-12-24 the refinement alone starts from that DP's basin too where bounding the path costs
    # force: none fixed 250.11 N at the poses and along the path (section 24)
    "segment_points": (number(integer=True, nonneg=True, hi=50), 0),
    "segment_refine": (number(integer=True, nonneg=True, hi=20), 6),
    "segment_tol": (number(nonneg=True, hi=1.0), 0.002),
    # global, the refinement alone: cell of the DP that charges one interior point a segment, run where
    # bounding the path cost force (methods/refinement.py, segment_start). On the seed, nothing held:
    # 14 mm (dp_grid_m) 250.11 N along the path, 10 mm 241.85 N (docs/whole_trajectory_evidence.md, section 24)
    "segment_dp_grid_m": (number(positive=True, hi=0.1), 0.010),
    # global: the problem without coupling between poses: the value of its best point found in stats
    # (relaxation_point_N), and with certify_bound its proved bound (lower_bound_N, gap)
    "lower_bound": (boolean, True),
    # its fine grid of the held base lengths, around the DP grid's best points: the relaxation's
    # value moves steeply with them (seed, 11 and 31 held: 395.65 N on the 14 mm grid, 373.48 N
    # on 2 mm; the reported bound was 387.31 N, above a point of the relaxation)
    "bound_grid_m": (number(positive=True, hi=0.1), 0.002),
    # global: prove a lower bound of the same relaxation by branch and bound on the base lengths
    # (stats lower_bound_N, gap; methods/certificate.py): seconds with none or one held, up to a
    # minute with more (docs/whole_trajectory_evidence.md, section 16); false: no bound is claimed
    "certify_bound": (boolean, True),
    # its budget: boxes of held lengths a sign of det(J2), taken best first; once spent the figure is
    # the least bound of the boxes left, proved but lower (stats lower_bound.certified: closed false)
    "certify_boxes": (number(integer=True, positive=True, hi=1_000_000), 500),
    # keep the sign of det(J2) in every PPMP step, |det(J2)| >= guard_margin
    "singularity_guard": (boolean, False),
    "guard_margin": (number(positive=True, hi=1.0), 0.002),
}

CASE_KEYS = {
    "id": (non_empty_str, None),
    "manipulator": (choice(*MANIPULATORS), PRPR),
    "method": (choice(*METHODS), None),
    "fixed": (None, None),  # checked in _case
    "initial": (choice("given", "optimise"), None),
    "initial_rho1_m": (None, None),
    "singularity_guard": (boolean, None),  # default: solver.singularity_guard
}

TOP_KEYS = ("name", "manipulator", "trajectory", "wrench", "cases", "solver")


def section(path: str, raw, keys: dict) -> dict:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(path, "must be a mapping", raw)
    for k in raw:
        if k not in keys:
            raise ScenarioError(f"{path}.{k}", f"unknown key (allowed: {', '.join(keys)})", raw[k])
    out = {}
    for k, (check, default) in keys.items():
        if k in raw and check is not None:
            out[k] = check(f"{path}.{k}", raw[k])
        elif k in raw:
            out[k] = raw[k]
        else:
            out[k] = default
    return out


def kinded(path: str, raw, table: dict, common: dict | None = None) -> dict:
    raw = {} if raw is None else raw
    if not isinstance(raw, dict):
        raise ScenarioError(path, "must be a mapping", raw)
    kind = raw.get("kind", next(iter(table)))
    choice(*table)(f"{path}.kind", kind)
    keys = {"kind": (None, kind), **table[kind], **(common or {})}
    out = section(path, raw, keys)
    for k, (_, default) in keys.items():
        if out[k] is None:
            raise ScenarioError(f"{path}.{k}", "is required", None, show_value=False)
    return out
