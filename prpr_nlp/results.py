"""One result type for every method, its figures, and its files on disk.

Every figure reported (max force, energy, crossings, between-step force) is
computed here from the per-pose arrays that are written to the case's CSV, and
those arrays come from :class:`~prpr_nlp.model.Model`. A method only supplies
base lengths ``rho1`` per pose and its solver's verdict.

Files (``DIR`` is ``--out``):

* ``DIR/cases/<case>.csv``: one row per pose, columns :data:`CSV_COLUMNS` first.
* ``DIR/summary.json``: ``{"scenario": ..., "cases": [...]}``.
* ``DIR/summary.csv``: the cases as a table.

All are written atomically (temporary file in the same folder, then rename).
"""

from __future__ import annotations

import csv
from contextlib import contextmanager
from dataclasses import dataclass, field
import io
import json
import math
import os
from pathlib import Path
import tempfile

import numpy as np

from .model import Model, RPR
from .trajectory import Trajectory

CSV_COLUMNS = (
    "k,t_s,x_m,y_m,phi_rad,fx_N,fy_N,mz_Nm,rho11_m,rho21_m,rho31_m,rho12_m,rho22_m,rho32_m,"
    "tau11_N,tau21_N,tau31_N,tau12_N,tau22_N,tau32_N,det_J2"
).split(",")

SUMMARY_FIELDS = (
    "case", "manipulator", "method", "fixed", "initial", "singularity_guard", "initial_rho1_m", "max_force_N", "energy_J",
    "singularity_crossings", "max_force_between_steps_N", "status", "message", "wall_s", "steps_csv",
)

#: Status of a case that an interrupted run did not finish.
INTERRUPTED = "interrupted"

#: Tolerance on strokes and velocity limits when a result is checked (m, m/s).
FEASIBILITY_TOL = 1e-6


@dataclass
class Solution:
    """What a method hands back: base lengths along the poses it reached, and its verdict.

    ``rho1`` has one row per pose solved (fewer than the trajectory's poses when the
    method stopped early); ``status`` is ``"ok"`` or a short description of what
    went wrong; ``stats`` holds solver statistics (iterations, per-pose success ...).
    ``columns`` are extra per-pose columns (name -> array) appended to the CSV.
    """
    rho1: np.ndarray
    status: str = "ok"
    message: str = ""
    stats: dict = field(default_factory=dict)
    columns: dict = field(default_factory=dict)


@dataclass
class CaseResult:
    """The same fields whichever method made them (python-control style)."""
    case: str
    manipulator: str
    method: str
    fixed: list
    initial: str  # "given" or "optimise": where initial_rho1_m came from
    singularity_guard: bool
    initial_rho1_m: list
    max_force_N: float | None
    energy_J: float | None
    singularity_crossings: int
    max_force_between_steps_N: float | None
    status: str
    message: str
    wall_s: float
    steps_csv: str
    stats: dict = field(default_factory=dict)
    steps: dict = field(default_factory=dict, repr=False)  # per-pose arrays, CSV_COLUMNS

    @property
    def success(self) -> bool:
        return self.status == "ok"

    @classmethod
    def interrupted(cls, case) -> "CaseResult":
        """A case the run did not finish: no numbers, no CSV."""
        return cls(case=case.id, manipulator=case.manipulator, method=case.method, fixed=list(case.fixed),
                   initial=case.initial, singularity_guard=case.singularity_guard,
                   initial_rho1_m=list(case.initial_rho1_m or ()), max_force_N=None, energy_J=None,
                   singularity_crossings=0, max_force_between_steps_N=None, status=INTERRUPTED,
                   message="the run was interrupted before this case finished", wall_s=0.0, steps_csv="")

    @classmethod
    def from_summary(cls, entry: dict, out_dir) -> "CaseResult":
        """A finished case read back from ``summary.json`` and its CSV (``run --resume``)."""
        steps = read_steps_csv(Path(out_dir) / entry["steps_csv"]) if entry.get("steps_csv") else {}
        return cls(**{k: entry[k] for k in SUMMARY_FIELDS}, stats=entry.get("stats", {}), steps=steps)

    def summary(self) -> dict:
        d = {k: getattr(self, k) for k in SUMMARY_FIELDS}
        d["stats"] = self.stats
        return _finite_or_none(d)


def _finite_or_none(obj):
    """JSON never gets NaN or infinity: a value that cannot be computed becomes null."""
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def pose_table(model: Model, tr: Trajectory, F: np.ndarray, rho1: np.ndarray) -> dict:
    """Per-pose table (CSV_COLUMNS) of the poses ``0..len(rho1)-1``, through the model."""
    n = rho1.shape[0]
    if n == 0:  # a method that solved no pose: an empty table, header only
        return {c: np.zeros(0) for c in CSV_COLUMNS}
    ev = model.evaluate(tr.P[:n], tr.phi[:n], rho1, F[:n])
    rho1 = rho1 if model.redundant else np.zeros_like(rho1)
    cols = [np.arange(n), tr.t[:n], tr.P[:n, 0], tr.P[:n, 1], tr.phi[:n], F[:n, 0], F[:n, 1], F[:n, 2],
            *rho1.T, *ev["rho2"].T, *ev["tau1"].T, *ev["tau2"].T, ev["det_J2"]]
    return dict(zip(CSV_COLUMNS, cols))


def actuator_arrays(steps: dict) -> tuple[np.ndarray, np.ndarray]:
    """(n, 6) lengths and forces of the six actuators, 11..31 then 12..32."""
    rho = np.column_stack([steps[f"rho{i}{j}_m"] for j in (1, 2) for i in (1, 2, 3)])
    tau = np.column_stack([steps[f"tau{i}{j}_N"] for j in (1, 2) for i in (1, 2, 3)])
    return rho, tau


def max_force(steps: dict) -> float:
    return float(np.max(np.abs(actuator_arrays(steps)[1])))


def energy(steps: dict) -> float:
    """Table 1's energy: ``sum_k sum_j |tau_j(k) (rho_j(k+1) - rho_j(k))|`` (conventions.md)."""
    rho, tau = actuator_arrays(steps)
    return float(np.sum(np.abs(tau[:-1] * np.diff(rho, axis=0))))


def singularity_crossings(det_J2: np.ndarray) -> int:
    """Sign changes of det(J2) between consecutive poses (a zero counts as a change)."""
    s = np.sign(det_J2)
    return int(np.count_nonzero(s[1:] * s[:-1] <= 0))


def segment_forces(model: Model, tr: Trajectory, F, rho1, steps: np.ndarray, samples: int):
    """|tau| max and det(J2) at ``samples`` interior points (endpoints included) of the
    straight segments from pose k to k+1, k in ``steps``: (len(steps), samples + 2) each."""
    u = np.arange(0, samples + 2) / (samples + 1)
    tau, det = _forces_at(model, tr, F, rho1, np.repeat(steps, u.size), np.tile(u, len(steps)))
    return tau.reshape(len(steps), -1), det.reshape(len(steps), -1)


#: Bisection steps on a segment where det(J2) changes sign: the bracket shrinks to 2^-60 of a step.
ROOT_STEPS = 60
#: Golden-section steps refining the largest sample of each segment (the bracket shrinks by 0.618 each).
PEAK_STEPS = 40


def _forces_at(model: Model, tr: Trajectory, F, rho1, steps: np.ndarray, u: np.ndarray):
    """|tau| max and det(J2) at fraction ``u[j]`` of segment ``steps[j]`` (one point each)."""
    lerp = lambda X: X[steps] * (1 - u)[:, None] + X[steps + 1] * u[:, None]
    ev = model.evaluate(lerp(tr.P), lerp(tr.phi[:, None])[:, 0], lerp(rho1), lerp(F))
    return np.abs(np.hstack([ev["tau1"], ev["tau2"]])).max(axis=1), ev["det_J2"]


def _finite_max(x: np.ndarray) -> float:
    return float(np.max(x[np.isfinite(x)], initial=0.0))


def segment_peaks(model: Model, tr: Trajectory, F, rho1, samples: int):
    """Per segment (pose k to k+1) the largest |tau| found along it and where: ``(peak, u)``,
    each of length ``n - 1``. Sampled at ``samples`` interior points and the endpoints, the
    largest sample refined by a golden-section search between its neighbours. Non-finite
    values (det(J2) exactly 0 at a sample) count as 0 here; see :func:`max_force_between_steps`."""
    n = rho1.shape[0]
    seg = np.arange(n - 1)
    tau, det = segment_forces(model, tr, F, rho1, seg, samples)
    tau = np.where(np.isfinite(tau), tau, 0.0)
    du = 1.0 / (samples + 1)
    j = np.argmax(tau, axis=1)
    peak, where = tau[seg, j], j * du
    a, b = np.clip((j - 1) * du, 0, 1), np.clip((j + 1) * du, 0, 1)
    r = (np.sqrt(5) - 1) / 2
    for _ in range(PEAK_STEPS):
        c, d = b - r * (b - a), a + r * (b - a)
        fc, _ = _forces_at(model, tr, F, rho1, seg, c)
        fd, _ = _forces_at(model, tr, F, rho1, seg, d)
        fc, fd = np.where(np.isfinite(fc), fc, 0.0), np.where(np.isfinite(fd), fd, 0.0)
        for f, x in ((fc, c), (fd, d)):
            up = f > peak
            peak, where = np.where(up, f, peak), np.where(up, x, where)
        left = fc >= fd
        a, b = np.where(left, a, c), np.where(left, d, b)
    return peak, where, det


def max_force_between_steps(model: Model, tr: Trajectory, F: np.ndarray, rho1: np.ndarray,
                            samples: int) -> float:
    """Largest |tau| along the straight segments between consecutive poses.

    Pose, wrench and base lengths are interpolated linearly. Each segment is sampled
    at ``samples`` interior points and its endpoints; then the largest sample is
    refined by a golden-section search between its neighbours, so that a denser
    sampling finds no more unless the segment has a second, narrow peak
    (:func:`segment_peaks`). Where
    det(J2) changes sign between two samples (a singularity crossed between the
    poses, where the force is small at both) the sign change is bisected to 2^-60 of
    the step and the force is taken at its ends: the true supremum is unbounded, and
    the figure, huge, says so.
    """
    n = rho1.shape[0]
    if n < 2:
        return max_force(pose_table(model, tr, F, rho1))
    peak, _, det = segment_peaks(model, tr, F, rho1, samples)
    best = float(np.max(peak))
    du = 1.0 / (samples + 1)
    # a crossing: bisect the first sign change of det(J2) on each such segment
    flips = np.sign(det[:, 1:]) * np.sign(det[:, :-1]) <= 0
    cross = np.flatnonzero(np.any(flips, axis=1))
    if cross.size:
        first = np.argmax(flips[cross], axis=1)
        lo, hi = first * du, (first + 1) * du
        _, det_lo = _forces_at(model, tr, F, rho1, cross, lo)
        for _ in range(ROOT_STEPS):
            mid = (lo + hi) / 2
            _, det_mid = _forces_at(model, tr, F, rho1, cross, mid)
            same = np.sign(det_mid) == np.sign(det_lo)
            lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
        for u in (lo, hi):
            f, _ = _forces_at(model, tr, F, rho1, cross, u)
            best = max(best, _finite_max(f))
    return best


def feasibility_violation(steps: dict, tr: Trajectory, stroke, max_speed, manipulator: str):
    """First constraint violated, as ``(pose, text)``, or None. Strokes at every pose,
    velocity limits on every step (finite differences, conventions.md)."""
    rho, _ = actuator_arrays(steps)
    names = ["rho11", "rho21", "rho31", "rho12", "rho22", "rho32"]
    cols = range(3, 6) if manipulator == RPR else range(6)
    lo, hi = stroke
    n = rho.shape[0]
    v = np.diff(rho, axis=0) / tr.dt[: n - 1, None]
    for k in range(n):
        for j in cols:
            if not lo - FEASIBILITY_TOL <= rho[k, j] <= hi + FEASIBILITY_TOL:
                return k, f"{names[j]} = {rho[k, j]:.6f} m outside stroke [{lo}, {hi}] m"
            if k > 0 and abs(v[k - 1, j]) > max_speed + FEASIBILITY_TOL:
                return k, f"speed of {names[j]} = {v[k - 1, j]:.6f} m/s beyond +-{max_speed} m/s"
    return None


def build_case_result(case, model: Model, tr: Trajectory, F: np.ndarray, sol: Solution, scenario,
                      wall_s: float) -> CaseResult:
    """Evaluate a method's solution through the model and check it."""
    rho1 = np.asarray(sol.rho1, float).reshape(-1, 3)
    steps = pose_table(model, tr, F, rho1)
    for name, col in sol.columns.items():
        steps[name] = np.asarray(col)[: rho1.shape[0]]
    status, message = sol.status, sol.message
    finite = np.all(np.isfinite(np.column_stack([steps[c] for c in CSV_COLUMNS])), axis=1)
    if not finite.all():
        k = int(np.argmin(finite))
        status, message = f"non-finite forces at pose {k}", "det(J2) = 0 exactly: a singular configuration"
        rho1 = rho1[:k]
        steps = {c: v[:k] for c, v in steps.items()}
    n = rho1.shape[0]
    if status == "ok" and n < tr.n_poses:
        status = f"incomplete: {n} of {tr.n_poses} poses"
    if n and not status.startswith(("infeasible", "non-finite")):
        # every kept solution is checked, also one kept at the end of a budget
        bad = feasibility_violation(steps, tr, scenario.manipulator.stroke_m, scenario.manipulator.max_speed_m_s,
                                    model.manipulator)
        if bad is not None and status == "ok":
            status, message = f"infeasible at pose {bad[0]}", bad[1]
        elif bad is not None:
            message += f"; and infeasible at pose {bad[0]}: {bad[1]}"
    ok_rows = n > 0
    crossings = singularity_crossings(steps["det_J2"]) if ok_rows else 0
    return CaseResult(
        case=case.id, manipulator=case.manipulator, method=case.method, fixed=list(case.fixed),
        initial=case.initial, singularity_guard=case.singularity_guard,
        initial_rho1_m=[float(x) for x in (rho1[0] if ok_rows and model.redundant else
                                           (case.initial_rho1_m or (0.0, 0.0, 0.0)))],
        max_force_N=max_force(steps) if ok_rows else None,
        energy_J=energy(steps) if ok_rows else None,
        singularity_crossings=crossings,
        max_force_between_steps_N=(max_force_between_steps(model, tr, F, rho1, scenario.solver["between_step_samples"])
                                   if ok_rows else None),
        status=status, message=message, wall_s=float(wall_s), steps_csv=f"cases/{case.id}.csv",
        stats=dict(sol.stats), steps=steps,
    )


# --- files ------------------------------------------------------------------------

@contextmanager
def atomic_path(path, suffix: str = ".tmp"):
    """Yield a temporary path beside ``path``; on success rename it onto ``path``, so that
    readers see the old file or the new one, never half. On any error (an interruption
    included) the temporary file is removed and ``path`` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_path`), flushed to disk."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def _fmt(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    return repr(v) if math.isfinite(v) else ""


def steps_csv_text(steps: dict) -> str:
    buf = io.StringIO()
    names = list(CSV_COLUMNS) + [c for c in steps if c not in CSV_COLUMNS]
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    cols = [steps[c] for c in names]
    n = len(cols[0]) if cols else 0
    for k in range(n):
        w.writerow([_fmt(c[k]) for c in cols])
    return buf.getvalue()


def summary_csv_text(results) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_FIELDS)
    for r in results:
        d = r.summary()
        row = []
        for k in SUMMARY_FIELDS:
            v = d[k]
            if isinstance(v, list):
                v = " ".join(_fmt(x) if not isinstance(x, str) else x for x in v)
            elif isinstance(v, float):
                v = _fmt(v)
            elif v is None:
                v = ""
            row.append(v)
        w.writerow(row)
    return buf.getvalue()


def write_case_csv(out_dir, result: CaseResult) -> None:
    atomic_write_text(Path(out_dir) / result.steps_csv, steps_csv_text(result.steps))


def write_summary(out_dir, scenario, results) -> None:
    out = Path(out_dir)
    doc = {"scenario": scenario.to_dict(), "cases": [r.summary() for r in results]}
    atomic_write_text(out / "summary.csv", summary_csv_text(results))
    atomic_write_text(out / "summary.json", json.dumps(_finite_or_none(doc), indent=2, allow_nan=False) + "\n")


def read_steps_csv(path) -> dict[str, np.ndarray]:
    """Read a per-pose CSV back into arrays (empty cells become NaN)."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    return {h: np.array([float(r[i]) if r[i] != "" else np.nan for r in body]) for i, h in enumerate(head)}


def write_table1(out_dir) -> None:
    """``DIR/table1.md`` from ``DIR/summary.json`` (so it can be redrawn without solving)."""
    from .table1 import table1_markdown

    out = Path(out_dir)
    summary = json.loads((out / "summary.json").read_text())
    atomic_write_text(out / "table1.md", table1_markdown(summary))
