"""Scenario files: YAML loading, strict validation and the resolved scenario.

A scenario has the sections ``name``, ``manipulator``, ``trajectory``, ``wrench``,
``cases`` and ``solver``. Every key has a default (:mod:`prpr_nlp.io.schema`;
``configs/spiral.yaml`` lists them all); an unknown key, a wrong type or a value out
of range raises :class:`~prpr_nlp.exceptions.ScenarioError` naming the dotted path
and the value.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import json
from pathlib import Path
import re
import unicodedata

import numpy as np

from ..exceptions import ScenarioError
from ..methods import relaxation
from ..methods.dp_initialiser import knot_poses
from ..methods.registry import METHODS
from ..model import RPR, Geometry, Model, Trajectory
from ..model import trajectory as traj_mod
from ..model.combinations import ALL_FIXED, BASE_ACTUATORS, DOKR_COMBINATIONS, fixed_tag
from ..model.wrench import wrench
from .schema import (
    CASE_KEYS,
    COMMON_TRAJECTORY_KEYS,
    MANIPULATOR_KEYS,
    SOLVER_KEYS,
    TOP_KEYS,
    TRAJECTORY_KEYS,
    WRENCH_KEYS,
    kinded,
    non_empty_str,
    section,
    vector,
)
from .yaml_file import read_yaml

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
    """A validated scenario: the manipulator, the trajectory, the wrench, the cases and
    the solver settings, every default filled in. Frozen: change one with
    :func:`dataclasses.replace` or rebuild it with :meth:`from_dict`.

    Examples
    --------
    >>> import prpr_nlp
    >>> sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "spiral.yaml")
    >>> sc.case("global_fixed-none").method, sc.case(0).id
    ('global', 'rpr_evaluate')
    """
    name: str
    manipulator: ManipulatorSpec
    trajectory: dict
    wrench: dict
    cases: tuple[CaseSpec, ...]
    solver: dict
    base_dir: str = field(default=".", compare=False)
    #: What the files the scenario refers to contain, by key: ``{"trajectory.path": "sha256:..."}``.
    #: Written to summary.json's ``inputs`` and checked by a resume.
    inputs: dict = field(default_factory=dict, compare=False)

    @classmethod
    def from_dict(cls, raw: dict, base_dir=".") -> "Scenario":
        """Validate a scenario given as a mapping (the YAML file's content).

        Parameters
        ----------
        raw : dict
            The sections ``name``, ``manipulator``, ``trajectory``, ``wrench``, ``cases``, ``solver``.
        base_dir : path, optional
            Where the relative paths of the scenario (a waypoint CSV) are resolved from.

        Raises
        ------
        ScenarioError
            A one-line message naming the dotted key and the bad value.
        """
        return from_dict(raw, base_dir)

    def case(self, key: str | int) -> CaseSpec:
        """A case by its id (``"global_fixed-none"``) or by its index in :attr:`cases`."""
        if isinstance(key, int) and not isinstance(key, bool):
            if not -len(self.cases) <= key < len(self.cases):
                raise IndexError(f"case index {key} out of range: the scenario has {len(self.cases)} cases")
            return self.cases[key]
        for c in self.cases:
            if c.id == key:
                return c
        raise KeyError(f"no case {key!r} in scenario {self.name!r} (cases: {', '.join(c.id for c in self.cases)})")

    def to_dict(self) -> dict:
        """The fully resolved scenario, every default filled in, as summary.json holds it
        (lists, not tuples: what JSON reads back)."""
        d = asdict(self)
        d.pop("base_dir")
        d.pop("inputs")
        return json.loads(json.dumps(d))

    def build_trajectory(self) -> Trajectory:
        return build_trajectory(self.trajectory, self.base_dir)

    def build_wrench(self, tr: Trajectory) -> np.ndarray:
        w = dict(self.wrench)
        return wrench(tr, w.pop("kind"), **w)


def build_trajectory(spec: dict, base_dir=".") -> Trajectory:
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


#: The longest case id: it names the case's CSV and figures (``{id}_accelerations.png``) and their temporary
#: files while written (``.{name}.XXXXXXXX.tmp``), 32 characters more at most, within the 255 of a file name.
#: A 240-character id passed, then the run ended in an OSError traceback at its first CSV.
MAX_ID = 200


#: Memory a DP grid may take, about 16 bytes per pose and grid state (two float64 tables, one per
#: sign of det(J2); the states are the cube of the grid points over the stroke). Measured on the
#: seed (801 poses): 0.17 GB at 21 points, 0.93 GB at 41, 1.7 GB at 51. A grid above it is refused
#: before it runs, not left to run out of memory (two workers may each hold one).
DP_MAX_BYTES = 4 * 2**30


#: Values a held length may have in one window of the lower bound (one DP cell either side): with
#: three held, a pose's window is their cube (4.1 million float64 points at 160, several arrays of
#: them at once).
BOUND_WINDOW_MAX = 160
#: Memory of the lower bound's per-leg tables, 120 bytes per pose and grid value.
BOUND_TABLE_BYTES = 2 * 2**30


def _bound_grid(solver: dict, stroke, n_poses: int) -> None:
    """A lower-bound grid so fine against the DP's that one pose's window, or the tables over every
    pose, would not fit in memory (the grids as ``relaxation`` builds them)."""
    if not solver["lower_bound"]:
        return
    coarse, fine = solver["dp_grid_m"], solver["bound_grid_m"]
    points = relaxation.window_size(stroke, coarse, fine)
    if points > BOUND_WINDOW_MAX:
        raise ScenarioError("solver.bound_grid_m", f"a window of one DP cell ({coarse:g} m) either side would hold "
                            f"{points} values a held length (at most {BOUND_WINDOW_MAX})", fine)
    n_u = np.union1d(relaxation.fine_values(stroke, coarse, fine), relaxation.free_values(stroke, coarse, fine, 1)).size
    need = 120.0 * n_poses * n_u
    if need > BOUND_TABLE_BYTES:
        raise ScenarioError("solver.bound_grid_m", f"the lower bound's tables over {n_u} values of a base length need "
                            f"about {need / 2**30:.3g} GiB for {n_poses} poses (at most "
                            f"{BOUND_TABLE_BYTES / 2**30:g} GiB)", fine)


def _dp_grid_sizes(solver: dict, stroke, dt=None, max_speed: float | None = None) -> None:
    """The same grid twice, and (with the trajectory's steps ``dt``, for a scenario with a global case)
    a grid whose DP would need more than :data:`DP_MAX_BYTES`: 16 bytes a grid point and knot, the
    DP's knots (:func:`~prpr_nlp.methods.dp_initialiser.knot_poses`) on the trajectory, or, for the
    segment-aware DPs, on the trajectory with every segment cut in ``m + 1`` (``segment_points`` m;
    with the refinement alone, m 0, in two, on ``dp_grid_m``'s grid and ``segment_dp_grid_m``'s, which
    is checked only then, where it may run: methods/refinement.py, segment_start)."""
    lo, hi = stroke
    m = solver["segment_points"]
    alone = not m and solver["segment_refine"] > 0
    cells = [("solver.dp_grid_m", solver["dp_grid_m"], (1, m + 1) if m else (1, 2) if alone else (1,))]
    cells += [(f"solver.dp_start_grids_m[{i}]", c, (1,)) for i, c in enumerate(solver["dp_start_grids_m"])]
    if alone:
        cells.append(("solver.segment_dp_grid_m", solver["segment_dp_grid_m"], (2,)))

    def knots(cell, parts):
        return 0 if dt is None else len(knot_poses(np.repeat(np.asarray(dt) / parts, parts), max_speed, cell))

    seen = {}
    for path, cell, parts in cells:
        points = round((hi - lo) / cell) + 1
        if points in seen and path != "solver.segment_dp_grid_m":  # the same grid twice: a DP and a solve for nothing
            raise ScenarioError(path, f"gives the same {points}-point grid as {seen[points]}", cell)
        seen.setdefault(points, path)
        need = 16.0 * max(knots(cell, q) for q in parts) * points ** 3
        if need > DP_MAX_BYTES:
            raise ScenarioError(path, f"a DP grid of {points} points over the stroke [{lo}, {hi}] m needs about "
                                f"{need / 2**30:.3g} GiB for {len(dt) + 1} poses (at most "
                                f"{DP_MAX_BYTES / 2**30:g} GiB)", cell)


def _cases(raw, manip: dict, solver: dict) -> list[CaseSpec]:
    if not isinstance(raw, list) or not raw:
        raise ScenarioError("cases", "must be a non-empty list of cases", raw)
    cases, seen = [], {}
    for j, rc in enumerate(raw):
        path = f"cases[{j}]"
        c = section(path, rc, CASE_KEYS)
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
            rho0 = vector(3)(f"{path}.initial_rho1_m", rho0)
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
            if len(cid) > MAX_ID:
                raise ScenarioError(f"{path}.id", f"is {len(cid)} characters long, more than {MAX_ID}: it names the "
                                    "case's files, whose names the file system caps at 255", cid)
            if cid in seen:
                raise ScenarioError(f"{path}.id", f"duplicate case id (also cases[{seen[cid]}]); set a distinct id",
                                    cid)
            seen[cid] = j
            cases.append(CaseSpec(cid, c["manipulator"], c["method"], fixed, initial,
                                  None if rho0 is None else tuple(rho0), bool(guard)))
    return cases


def _check_reachable(sc: Scenario, tr: Trajectory) -> None:
    """Every pose must be reachable by every manipulator kind the cases use."""
    lo, hi = sc.manipulator.stroke_m
    first = None  # (pose, kind, leg, rmin, rmax): the earliest unreachable pose over the kinds used
    for kind in sorted({c.manipulator for c in sc.cases}):
        model = Model.of(sc.manipulator.geometry, kind)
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


def _inputs(trajectory: dict, base_dir) -> dict:
    """The content hash of every file the scenario refers to (the waypoint CSV)."""
    if trajectory.get("kind") != "csv":
        return {}
    try:
        return {"trajectory.path": traj_mod.file_digest(Path(base_dir) / trajectory["path"])}
    except OSError:
        return {}  # reading the waypoints reports it


def from_dict(raw, base_dir=".") -> Scenario:
    if not isinstance(raw, dict):
        raise ScenarioError("scenario", "must be a mapping of sections", raw)
    for k in raw:
        if k not in TOP_KEYS:
            raise ScenarioError(k, f"unknown section (allowed: {', '.join(TOP_KEYS)})", raw[k])
    name = non_empty_str("name", raw.get("name", "scenario"))
    if any(unicodedata.category(ch)[0] == "C" for ch in name):  # a newline would break report.md
        raise ScenarioError("name", "must be one line without control characters", name)
    manip = section("manipulator", raw.get("manipulator"), MANIPULATOR_KEYS)
    if manip["platform_side_m"] >= manip["base_side_m"]:
        raise ScenarioError("manipulator.platform_side_m", "must be smaller than base_side_m",
                            manip["platform_side_m"])
    trajectory = kinded("trajectory", raw.get("trajectory"), TRAJECTORY_KEYS, COMMON_TRAJECTORY_KEYS)
    wrench = kinded("wrench", raw.get("wrench"), WRENCH_KEYS)
    solver = section("solver", raw.get("solver"), SOLVER_KEYS)
    _dp_grid_sizes(solver, manip["stroke_m"])
    cases = _cases(raw.get("cases"), manip, solver)
    sc = Scenario(
        name=name,
        manipulator=ManipulatorSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in manip.items()}),
        trajectory=trajectory, wrench=wrench, cases=tuple(cases), solver=solver, base_dir=str(base_dir),
        inputs=_inputs(trajectory, base_dir))
    try:
        with np.errstate(all="ignore"):  # an overflowing trajectory is reported below, in one line
            tr = sc.build_trajectory()
    except traj_mod.WaypointError as exc:
        raise ScenarioError("trajectory.path", str(exc), trajectory.get("path")) from None
    except (OSError, ValueError) as exc:
        problem = exc.strerror if isinstance(exc, OSError) and exc.strerror else type(exc).__name__
        raise ScenarioError("trajectory.path", f"cannot read waypoints ({problem})", trajectory.get("path")) from None
    if tr.n_poses >= 2 and np.all(np.isfinite(tr.P)) and not np.all(np.isfinite(tr.t)) and "speed_m_s" in trajectory:
        # the poses are fine, their times are not: the path's length over the speed overflows (a tiny
        # speed, or a path of 1e307 m)
        raise ScenarioError("trajectory.speed_m_s", "gives times that are not finite (the path's length over "
                                                    "the speed overflows)", trajectory["speed_m_s"])
    if tr.n_poses < 2 or not np.all(np.isfinite(tr.P)) or not np.all(np.isfinite(tr.t)) or not np.all(tr.dt > 0):
        raise ScenarioError("trajectory", "must have at least 2 distinct, finite, successive poses",
                            trajectory["kind"])
    if tr.n_poses < 3 and any(c.method == "global" for c in cases):
        j = next(j for j, c in enumerate(raw["cases"]) if isinstance(c, dict) and c.get("method") == "global")
        raise ScenarioError(f"cases[{j}].method", f"global needs at least 3 poses, the trajectory has {tr.n_poses}",
                            "global")
    if any(c.method == "global" for c in cases):
        _dp_grid_sizes(solver, manip["stroke_m"], tr.dt, manip["max_speed_m_s"])
        _bound_grid(solver, manip["stroke_m"], tr.n_poses)
    _check_reachable(sc, tr)
    return sc


def load(path) -> Scenario:
    """Load and validate a scenario file (relative paths in it resolve from its folder)."""
    return from_dict(read_yaml(path), base_dir=Path(path).parent)
