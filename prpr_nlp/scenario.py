"""Scenario files: YAML loading, strict validation and the resolved scenario.

A scenario has the sections ``name``, ``manipulator``, ``trajectory``, ``wrench``,
``cases`` and ``solver``. Every key has a default (``configs/spiral.yaml`` lists
them all); an unknown key, a wrong type or a value out of range raises
:class:`~prpr_nlp.exceptions.ScenarioError` naming the dotted path and the value.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math
from pathlib import Path
import re
from typing import Any, Callable

import numpy as np
import yaml

from . import trajectory as traj_mod
from .dokr import ALL_FIXED, BASE_ACTUATORS, DOKR_COMBINATIONS, fixed_tag
from .exceptions import ScenarioError
from .model import MANIPULATORS, PRPR, RPR, Geometry, Model

METHODS = ("evaluate", "ppmp", "ppmp-initial-pose", "global")


# --- a small schema: each key is (checker, default) -------------------------------

def _num(positive=False, nonneg=False, lo=None, hi=None, integer=False):
    def check(path, v):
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


def _vec(n, **kw):
    item = _num(**kw)

    def check(path, v):
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise ScenarioError(path, f"must be a list of {n} numbers", v)
        return [item(f"{path}[{i}]", x) for i, x in enumerate(v)]
    return check


def _choice(*choices):
    def check(path, v):
        if v not in choices or isinstance(v, bool) and not any(v is c for c in choices):  # True == 1
            raise ScenarioError(path, f"must be one of {', '.join(map(str, choices))}", v)
        return v
    return check


def _str(path, v):
    if not isinstance(v, str) or not v:
        raise ScenarioError(path, "must be a non-empty string", v)
    return v


def _bool(path, v):
    if not isinstance(v, bool):
        raise ScenarioError(path, "must be true or false", v)
    return v


def _stroke(path, v):
    lo, hi = _vec(2, nonneg=True)(path, v)
    if lo >= hi:
        raise ScenarioError(path, "min must be below max", v)
    return [lo, hi]


def _leg_angles(path, v):
    a = _vec(3, lo=-720.0, hi=720.0)(path, v)
    if any(abs(math.remainder(a[i] - a[j], 360.0)) < 1e-9 for i, j in ((0, 1), (1, 2), (0, 2))):
        raise ScenarioError(path, "must be three distinct angles (mod 360)", v)  # else n_i1 = 0/0
    return a


MANIPULATOR_KEYS: dict[str, tuple[Callable, Any]] = {
    "base_side_m": (_num(positive=True, hi=100.0), 0.3),
    "platform_side_m": (_num(positive=True, hi=100.0), 0.05),
    "leg_angles_deg": (_leg_angles, [90.0, 210.0, 330.0]),
    "stroke_m": (_stroke, [0.01, 0.29]),
    "max_speed_m_s": (_num(positive=True), 0.15),
}

_POSES = (_num(integer=True, lo=2, hi=200_000), 801)
_COMMON_TRAJ = {
    "speed_m_s": (_num(positive=True), 0.005),
    "phi_deg": (_num(lo=-360.0, hi=360.0), 30.0),
}
TRAJECTORY_KEYS = {
    "spiral": {
        "center_m": (_vec(2), [-0.05, 0.0]),
        "a_m": (_num(positive=True), 0.03),
        "psi_deg": (_num(lo=1.0, hi=89.0), 75.0),
        "beta_start_deg": (_num(lo=-3600.0, hi=3600.0), 0.0),
        "beta_end_deg": (_num(lo=-3600.0, hi=3600.0), 360.0),
        "poses": _POSES,
    },
    "circle": {
        "center_m": (_vec(2), [0.0, 0.0]),
        "radius_m": (_num(positive=True), 0.03),
        "start_deg": (_num(lo=-3600.0, hi=3600.0), 0.0),
        "end_deg": (_num(lo=-3600.0, hi=3600.0), 360.0),
        "poses": _POSES,
    },
    "line": {
        "start_m": (_vec(2), [-0.03, 0.0]),
        "end_m": (_vec(2), [0.03, 0.0]),
        "poses": _POSES,
    },
    "csv": {"path": (_str, None)},
}

WRENCH_KEYS = {
    "tangential": {
        "force_N": (_num(nonneg=True, hi=1e7), 100.0),
        "force_sign": (_choice(1, -1), 1),
        "moment_Nm": (_num(lo=-1e7, hi=1e7), 10.0),
    },
    "constant": {
        "force_xy_N": (_vec(2, lo=-1e7, hi=1e7), [0.0, 0.0]),
        "moment_Nm": (_num(lo=-1e7, hi=1e7), 10.0),
    },
}

SOLVER_KEYS = {
    "seed": (_num(integer=True, nonneg=True), 0),
    "between_step_samples": (_num(integer=True, lo=1, hi=1000), 16),
    # PPMP step 2 (ppmp_step.py): projected Newton, or IPOPT pose by pose (reference)
    "step2": (_choice("newton", "ipopt"), "newton"),
    "newton_iterations": (_num(integer=True, lo=1, hi=1000), 40),
    "trust_radius_m": (_num(positive=True, hi=1.0), 0.002),
    # PPMP step 1 (Eq. 7): seeded multistart, then compass searches from the best starts
    "multistart_points": (_num(integer=True, lo=1, hi=100_000), 64),
    "local_searches": (_num(integer=True, nonneg=True, hi=1000), 4),
    "local_evaluations": (_num(integer=True, lo=4, hi=100_000), 120),
    "threads": (_num(integer=True, nonneg=True, hi=256), 0),  # passes evaluated in parallel; 0: all cores
    # ppmp-initial-pose: grid of local solves per axis at pose 0
    "initial_pose_grid": (_num(integer=True, lo=1, hi=50), 5),
    # whole-trajectory NLP (whole_trajectory.py)
    "formulation": (_choice("condensed", "lifted"), "lifted"),
    "dp_grid_m": (_num(positive=True, hi=0.1), 0.014),  # cell of the dynamic-programming initialiser
    "second_stage": (_choice("energy", "tau2", "none"), "energy"),
    "force_slack": (_num(nonneg=True, hi=1.0), 0.005),  # second stage keeps max force <= (1 + slack) t*
    "ipopt_max_iter": (_num(integer=True, lo=1, hi=100_000), 500),
    "global_refine": (_num(integer=True, lo=1, hi=100), 2),  # best starts refined by IPOPT
    "global_ppmp_step1": (_bool, False),  # also start from the full PPMP (step 1) of the combination
    # IPOPT budget of the second stage (the seed spiral's eight combinations: 12 to 571 iterations)
    "stage2_max_iter": (_num(integer=True, lo=1, hi=100_000), 1000),
    # per IPOPT solve: a safety net far above the iteration budgets. A wall-time limit that
    # binds makes the result depend on the machine's speed and load (seen: another optimum
    # under load with 30 s); the iteration budgets are what make runs repeatable.
    "ipopt_max_wall_s": (_num(positive=True), 600.0),
    # global: largest turn of a distal leg between two poses; keeps the straight segment
    # between poses away from rho_i2 = 0 and from the det(J2) = 0 it brings
    "max_leg_swing_deg": (_num(positive=True, hi=90.0), 90.0),
    # global: interior points per segment between poses where |tau| <= t too (0: at the poses only,
    # the paper's problem), and passes of mesh refinement adding a point at the peak of every
    # segment whose between-pose force exceeds t by more than segment_tol (only with segment_points
    # >= 1). Default 0, by measurement: on the seed, none fixed, 1 point and 3 passes bound the
    # whole path at 263.8 N (poses only: 264.1 N between poses) for 250 N at the poses and 2.3
    # times the energy (docs/whole_trajectory_evidence.md)
    "segment_points": (_num(integer=True, nonneg=True, hi=50), 0),
    "segment_refine": (_num(integer=True, nonneg=True, hi=20), 3),
    "segment_tol": (_num(nonneg=True, hi=1.0), 0.002),
    # global: the problem without coupling between poses, its value in stats (lower_bound_N, gap)
    "lower_bound": (_bool, True),
    # keep the sign of det(J2) in every PPMP step, |det(J2)| >= guard_margin
    "singularity_guard": (_bool, False),
    "guard_margin": (_num(positive=True, hi=1.0), 0.002),
}

CASE_KEYS = {
    "id": (_str, None),
    "manipulator": (_choice(*MANIPULATORS), PRPR),
    "method": (_choice(*METHODS), None),
    "fixed": (None, None),  # checked in _case
    "initial": (_choice("given", "optimise"), None),
    "initial_rho1_m": (None, None),
    "singularity_guard": (_bool, None),  # default: solver.singularity_guard
}

_TOP_KEYS = ("name", "manipulator", "trajectory", "wrench", "cases", "solver")


def _section(path: str, raw, keys: dict) -> dict:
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


def _kinded(path: str, raw, table: dict, common: dict | None = None) -> dict:
    raw = {} if raw is None else raw
    if not isinstance(raw, dict):
        raise ScenarioError(path, "must be a mapping", raw)
    kind = raw.get("kind", next(iter(table)))
    _choice(*table)(f"{path}.kind", kind)
    keys = {"kind": (None, kind), **table[kind], **(common or {})}
    out = _section(path, raw, keys)
    for k, (_, default) in keys.items():
        if out[k] is None:
            raise ScenarioError(f"{path}.{k}", "is required", None, show_value=False)
    return out


# --- typed, frozen scenario -------------------------------------------------------

@dataclass(frozen=True)
class ManipulatorSpec:
    base_side_m: float
    platform_side_m: float
    leg_angles_deg: tuple
    stroke_m: tuple
    max_speed_m_s: float

    @property
    def geometry(self) -> Geometry:
        return Geometry(self.base_side_m, self.platform_side_m, tuple(self.leg_angles_deg))


@dataclass(frozen=True)
class CaseSpec:
    """One case: a manipulator, a method, the held base actuators and the start."""
    id: str
    manipulator: str
    method: str
    fixed: tuple[str, ...]
    initial: str
    initial_rho1_m: tuple | None
    singularity_guard: bool = False


@dataclass(frozen=True)
class Scenario:
    name: str
    manipulator: ManipulatorSpec
    trajectory: dict
    wrench: dict
    cases: tuple[CaseSpec, ...]
    solver: dict
    base_dir: str = field(default=".", compare=False)

    def to_dict(self) -> dict:
        """The fully resolved scenario, every default filled in (JSON-ready)."""
        d = asdict(self)
        d.pop("base_dir")
        return d

    def build_trajectory(self) -> traj_mod.Trajectory:
        return build_trajectory(self.trajectory, self.base_dir)

    def build_wrench(self, tr: traj_mod.Trajectory) -> np.ndarray:
        w = dict(self.wrench)
        return traj_mod.wrench(tr, w.pop("kind"), **w)


def build_trajectory(spec: dict, base_dir=".") -> traj_mod.Trajectory:
    p = dict(spec)
    kind = p.pop("kind")
    if kind == "csv":
        pts = traj_mod.read_waypoints_csv(Path(base_dir) / p.pop("path"))
        return traj_mod.waypoints(pts, **p)
    return getattr(traj_mod, kind)(**p)


def _fixed(path, v) -> list[tuple[str, ...]]:
    """``fixed`` is a list of "11"/"21"/"31", or "all-combinations" (the 8 DOKR cases)."""
    if v == "all-combinations":
        return list(DOKR_COMBINATIONS)
    if v is None:
        v = []
    if not isinstance(v, (list, tuple)):
        raise ScenarioError(path, 'must be a list of "11", "21", "31" or "all-combinations"', v)
    out = []
    for i, x in enumerate(v):
        s = str(x) if isinstance(x, (int, str)) and not isinstance(x, bool) else None
        if s not in BASE_ACTUATORS:
            raise ScenarioError(f"{path}[{i}]", 'must be "11", "21" or "31"', x)
        if s in out:
            raise ScenarioError(f"{path}[{i}]", "is listed twice", x)
        out.append(s)
    return [tuple(sorted(out))]


def _cases(raw, manip: dict, solver: dict) -> list[CaseSpec]:
    if not isinstance(raw, list) or not raw:
        raise ScenarioError("cases", "must be a non-empty list of cases", raw)
    cases, seen = [], {}
    for j, rc in enumerate(raw):
        path = f"cases[{j}]"
        c = _section(path, rc, CASE_KEYS)
        if c["method"] is None:
            raise ScenarioError(f"{path}.method", f"is required (one of {', '.join(METHODS)})", None,
                                show_value=False)
        combos = _fixed(f"{path}.fixed", c["fixed"])
        rpr = c["manipulator"] == RPR
        if rpr and (c["fixed"] or c["initial_rho1_m"] is not None):
            key = "fixed" if c["fixed"] else "initial_rho1_m"
            raise ScenarioError(f"{path}.{key}", "does not apply to the 3-RPR (it has no base joints)", c[key])
        if rpr and c["method"] not in ("evaluate",):
            raise ScenarioError(f"{path}.method", "the 3-RPR is non-redundant: only evaluate applies", c["method"])
        rho0 = c["initial_rho1_m"]
        if rho0 is not None:
            rho0 = _vec(3)(f"{path}.initial_rho1_m", rho0)
            lo, hi = manip["stroke_m"]
            for i, r in enumerate(rho0):
                if not lo <= r <= hi:
                    raise ScenarioError(f"{path}.initial_rho1_m[{i}]", f"must be within the stroke [{lo}, {hi}]", r)
        initial = c["initial"]
        guard = solver["singularity_guard"] if c["singularity_guard"] is None else c["singularity_guard"]
        if guard and c["method"] not in ("ppmp", "ppmp-initial-pose"):  # global always keeps the sign
            raise ScenarioError(f"{path}.singularity_guard", "applies to the PPMP methods only", guard)
        if guard and solver["step2"] == "ipopt":
            raise ScenarioError(f"{path}.singularity_guard", "needs solver.step2: newton", guard)
        if c["method"] == "evaluate":
            if initial == "optimise":
                raise ScenarioError(f"{path}.initial", "evaluate optimises nothing: the start must be given", initial)
            initial = "given"
            if not rpr:
                if c["fixed"] is not None and combos != [ALL_FIXED]:
                    raise ScenarioError(f"{path}.fixed", "evaluate holds every base actuator", c["fixed"])
                combos = [ALL_FIXED]
                if rho0 is None:
                    raise ScenarioError(f"{path}.initial_rho1_m", "is required for evaluate of the 3-PRPR", None,
                                        show_value=False)
        else:
            if initial is None:
                initial = "optimise"
            if c["method"] in ("ppmp-initial-pose", "global") and initial == "given":
                raise ScenarioError(f"{path}.initial", f"{c['method']} chooses its own start", initial)
            if initial == "given" and rho0 is None:
                raise ScenarioError(f"{path}.initial_rho1_m", "is required when initial is given", None,
                                    show_value=False)
            if initial == "optimise" and rho0 is not None:
                raise ScenarioError(f"{path}.initial_rho1_m", "is only used when initial is given", rho0)
        for fixed in combos:
            if c["id"] is None:
                cid = f"rpr_{c['method']}" if rpr else f"{c['method']}_fixed-{fixed_tag(fixed)}"
            else:
                cid = c["id"] if len(combos) == 1 else f"{c['id']}_fixed-{fixed_tag(fixed)}"
            if guard and c["id"] is None:
                cid += "_guard"
            if not re.fullmatch(r"[A-Za-z0-9_.+-]+", cid):
                raise ScenarioError(f"{path}.id", "may only hold letters, digits and _ . + -", cid)
            if cid in seen:
                raise ScenarioError(f"{path}.id", f"duplicate case id (also cases[{seen[cid]}]); set a distinct id",
                                    cid)
            seen[cid] = j
            cases.append(CaseSpec(cid, c["manipulator"], c["method"], fixed, initial,
                                  None if rho0 is None else tuple(rho0), bool(guard)))
    return cases


def _check_reachable(sc: Scenario, tr: traj_mod.Trajectory) -> None:
    """Every pose must be reachable by every manipulator kind the cases use."""
    lo, hi = sc.manipulator.stroke_m
    first = None  # (pose, kind, leg, rmin, rmax): the earliest unreachable pose over the kinds used
    for kind in sorted({c.manipulator for c in sc.cases}):
        model = Model(sc.manipulator.geometry, kind)
        rmin, rmax = model.reach_bounds(tr.P, tr.phi, (lo, hi))
        bad = (rmin > hi + 1e-12) | (rmax < lo - 1e-12) | ~np.isfinite(rmin)
        if bad.any():
            k, leg = np.argwhere(bad)[0]
            if first is None or k < first[0]:
                first = (k, kind, leg, rmin[k, leg], rmax[k, leg])
    if first is not None:
        k, kind, leg, r0, r1 = first
        x, y = tr.P[k]
        need = f"= {r0:.4f} m" if r0 == r1 else f"in [{r0:.4f}, {r1:.4f}] m"
        raise ScenarioError(
            "trajectory", f"pose {k} at ({x:.4f}, {y:.4f}) m is outside the reachable workspace of the "
            f"{kind}: leg {leg + 1} needs rho_{leg + 1}2 {need}, stroke [{lo}, {hi}] m",
            f"pose {k}", show_value=False)


def from_dict(raw, base_dir=".") -> Scenario:
    if not isinstance(raw, dict):
        raise ScenarioError("scenario", "must be a mapping of sections", raw)
    for k in raw:
        if k not in _TOP_KEYS:
            raise ScenarioError(k, f"unknown section (allowed: {', '.join(_TOP_KEYS)})", raw[k])
    name = _str("name", raw.get("name", "scenario"))
    manip = _section("manipulator", raw.get("manipulator"), MANIPULATOR_KEYS)
    if manip["platform_side_m"] >= manip["base_side_m"]:
        raise ScenarioError("manipulator.platform_side_m", "must be smaller than base_side_m",
                            manip["platform_side_m"])
    trajectory = _kinded("trajectory", raw.get("trajectory"), TRAJECTORY_KEYS, _COMMON_TRAJ)
    wrench = _kinded("wrench", raw.get("wrench"), WRENCH_KEYS)
    solver = _section("solver", raw.get("solver"), SOLVER_KEYS)
    cases = _cases(raw.get("cases"), manip, solver)
    sc = Scenario(
        name=name,
        manipulator=ManipulatorSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in manip.items()}),
        trajectory=trajectory, wrench=wrench, cases=tuple(cases), solver=solver, base_dir=str(base_dir))
    try:
        with np.errstate(all="ignore"):  # an overflowing trajectory is reported below, in one line
            tr = sc.build_trajectory()
    except (OSError, ValueError) as exc:
        raise ScenarioError("trajectory.path", f"cannot read waypoints ({exc})", trajectory.get("path")) from None
    if tr.n_poses < 2 or not np.all(np.isfinite(tr.P)) or not np.all(np.isfinite(tr.t)) or not np.all(tr.dt > 0):
        raise ScenarioError("trajectory", "must have at least 2 distinct, finite, successive poses",
                            trajectory["kind"])
    _check_reachable(sc, tr)
    return sc


def load(path) -> Scenario:
    """Load and validate a scenario file."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ScenarioError("scenario", "file not found", str(path)) from None
    except OSError as exc:
        raise ScenarioError("scenario", f"cannot read file ({exc.strerror})", str(path)) from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "cannot parse"
        raise ScenarioError("scenario", f"invalid YAML{where}: {problem}", str(path)) from None
    except ValueError as exc:  # not a YAMLError: e.g. an integer over Python's 4,300-digit limit
        raise ScenarioError("scenario", f"invalid YAML: {exc}", str(path)) from None
    return from_dict(raw, base_dir=p.parent)
