"""A results folder read back: ``summary.json`` checked, the cases' CSVs, and the cases a
resume may keep (each re-verified against its CSV). Writing into a folder, its lock and
its rules are in :mod:`prpr_nlp.io.output_folder` (docs/results.md).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import re

import numpy as np

from ..evaluation.case_result import INTERRUPTED, SUMMARY_FIELDS, WORKER_DIED, CaseResult, case_constraints
from ..evaluation.feasibility import feasibility_violation
from ..evaluation.metrics import (
    CSV_COLUMNS,
    energy,
    max_force,
    max_force_between_steps,
    pose_table,
    singularity_crossings,
)
from ..evaluation.run_result import RunResult
from ..exceptions import ResultsError, ScenarioError
from ..methods.registry import CANONICAL_FRAME
from ..model import MANIPULATORS, PRPR, Geometry, Model
from ..model.combinations import BASE_ACTUATORS
from ..model.frame import solved_inputs
from .files import read_steps_csv

#: The entries a run writes into its folder (and only these, with the lock file).
RESULT_FILES = ("summary.json", "summary.csv", "table1.md", "report.md")
RESULT_DIRS = ("cases", "figures")
LOCK_NAME = ".lock"
#: Largest summary.json read back (bytes): a run of 10,000 cases stays far below.
MAX_SUMMARY_BYTES = 64 * 1024 * 1024

_NUMBER_FIELDS = ("max_force_N", "energy_J", "max_force_between_steps_N")


def read_json(f: Path):
    if f.stat().st_size > MAX_SUMMARY_BYTES:
        raise ValueError(f"larger than {MAX_SUMMARY_BYTES} bytes")
    try:
        return json.loads(f.read_bytes().decode("utf-8"))
    except RecursionError:  # nested deeper than the parser's stack (seen: 100,000 '[')
        raise ValueError("nested too deeply to be a results summary") from None


def _number(v) -> bool:
    """A finite JSON number (an integer of 400 digits made ``math.isfinite`` raise ``OverflowError``)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def entry_problem(entry) -> str | None:
    """What is wrong with one case entry of summary.json (None: nothing)."""
    if not isinstance(entry, dict):
        return "is not a mapping"
    missing = [k for k in SUMMARY_FIELDS if k not in entry]
    if missing:
        return f"lacks {', '.join(missing)}"
    for k in ("case", "manipulator", "method", "initial", "status", "message", "steps_csv"):
        if not isinstance(entry[k], str):
            return f"has a {k} that is not a string"
    for k in _NUMBER_FIELDS:
        if entry[k] is not None and not _number(entry[k]):
            return f"has a {k} that is not a number"
    if not _number(entry["wall_s"]):
        return "has a wall_s that is not a number"
    if isinstance(entry["singularity_crossings"], bool) or not isinstance(entry["singularity_crossings"], int):
        return "has a singularity_crossings that is not an integer"
    if not isinstance(entry["fixed"], list) or not isinstance(entry["initial_rho1_m"], list):
        return "has a fixed or initial_rho1_m that is not a list"
    if not isinstance(entry["singularity_guard"], bool):
        return "has a singularity_guard that is not true or false"
    # as a scenario's cases: what the figures and a resume rebuild the case from (an unknown manipulator
    # or actuator was loaded, then `plot` ended in a ValueError traceback; a method's name is only shown)
    if entry["manipulator"] not in MANIPULATORS:
        return "has a manipulator that is not a scenario's"
    if entry["initial"] not in ("given", "optimise"):
        return "has an initial that is not given or optimise"
    held = entry["fixed"]
    if any(not isinstance(f, str) or f not in BASE_ACTUATORS for f in held) or len(set(held)) < len(held) or (
            held and entry["manipulator"] != PRPR):
        return "has a fixed that is not a list of held base actuators"
    rho = entry["initial_rho1_m"]
    if rho and (len(rho) != 3 or not all(_number(x) for x in rho)):
        return "has an initial_rho1_m that is not three lengths"
    if not re.fullmatch(r"[A-Za-z0-9_.+-]+", entry["case"]):  # as the scenario's case ids: no path in it
        return "has a case id that is not a scenario's"
    if entry["steps_csv"] and entry["steps_csv"] != f"cases/{entry['case']}.csv":
        return "has a steps_csv outside cases/"
    if not isinstance(entry.get("stats", {}), dict):
        return "has stats that are not a mapping"
    return None


def load_summary(out_dir) -> dict:
    """``DIR/summary.json``, checked enough to rebuild the cases and the geometry from."""
    out = Path(out_dir)
    if not out.is_dir():
        raise ResultsError("results", "not a folder", str(out_dir))
    f = out / "summary.json"
    if not f.is_file():
        raise ResultsError("results", "not a results folder (no summary.json)", str(out_dir))
    try:
        doc = read_json(f)
    except (OSError, ValueError) as exc:
        raise ResultsError("results", f"cannot read summary.json ({exc})", str(f)) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cases"), list) or not isinstance(
            doc.get("scenario"), dict) or not isinstance(doc["scenario"].get("manipulator"), dict):
        raise ResultsError("results", "summary.json has no scenario.manipulator or no cases", str(f))
    for j, c in enumerate(doc["cases"]):
        missing = [k for k in ("case", "manipulator", "method", "fixed") if not isinstance(c, dict) or k not in c]
        if missing:
            raise ResultsError(f"cases[{j}]", f"summary.json case lacks {', '.join(missing)}", str(f))
    m = doc["scenario"]["manipulator"]
    try:
        geometry_of(doc["scenario"]), stroke_of(doc["scenario"]), float(m["max_speed_m_s"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ResultsError("scenario.manipulator", f"summary.json cannot rebuild the geometry ({exc!r})",
                           str(f)) from None
    return doc


def load_steps(out_dir, case: dict) -> dict[str, np.ndarray]:
    """The per-pose columns of one case, as written by the run."""
    f = Path(out_dir) / case.get("steps_csv", f"cases/{case.get('case')}.csv")
    if not f.is_file():  # a FIFO in its place made every reader wait forever
        raise ResultsError("results", f"the CSV of case {case.get('case')} is not a file", str(f))
    try:
        steps = read_steps_csv(f)
    except (OSError, ValueError, IndexError) as exc:
        raise ResultsError("results", f"cannot read the CSV of case {case.get('case')} ({exc})", str(f)) from None
    missing = [c for c in CSV_COLUMNS if c not in steps]
    if missing:
        raise ResultsError("results", f"{f.name} lacks the columns {', '.join(missing)}", str(f))
    return steps


def geometry_of(scenario: dict) -> Geometry:
    """The geometry of a resolved scenario given as a dict (``summary.json``'s ``scenario``)."""
    m = scenario["manipulator"]
    return Geometry(float(m["base_side_m"]), float(m["platform_side_m"]),
                    tuple(float(a) for a in m["leg_angles_deg"]))


def stroke_of(scenario: dict) -> tuple[float, float]:
    lo, hi = scenario["manipulator"]["stroke_m"]
    return float(lo), float(hi)


def load_results(out_dir) -> RunResult:
    """A results folder written by ``run`` (or :func:`prpr_nlp.run` with ``out``), read back.

    Every case is a :class:`~prpr_nlp.evaluation.case_result.CaseResult` with the numbers of
    ``summary.json`` and the per-pose arrays of its CSV: the same objects a run in memory gives.

    Raises
    ------
    ResultsError
        The folder, its summary.json or a case's CSV cannot be read (one line).
    """
    doc = load_summary(out_dir)
    cases = []
    for j, entry in enumerate(doc["cases"]):
        problem = entry_problem(entry)
        if problem:
            raise ResultsError(f"cases[{j}]", f"summary.json case {problem}", str(Path(out_dir) / "summary.json"))
        steps = load_steps(out_dir, entry) if entry.get("steps_csv") else {}
        cases.append(CaseResult(**{k: entry[k] for k in SUMMARY_FIELDS}, stats=entry.get("stats") or {},
                                steps=steps, scenario=doc["scenario"]))
    return RunResult(scenario=doc["scenario"], cases=cases, out=Path(out_dir))


# --- before a run: the folder, checked and locked ------------------------------------

def same_run(doc, scenario) -> str | None:
    """Why the summary ``doc`` is not from ``scenario`` (None: it is)."""
    if not isinstance(doc, dict) or not isinstance(doc.get("scenario"), dict) or not isinstance(
            doc.get("cases"), list):
        return "its summary.json is not a results summary"
    if doc["scenario"] != json.loads(json.dumps(scenario.to_dict())):
        return "the results come from a different scenario: the resolved scenarios differ"
    if not isinstance(doc.get("inputs", {}), dict):
        return "its summary.json's inputs are not a mapping of file hashes"
    if doc.get("inputs", {}) != scenario.inputs:
        changed = sorted(k for k in set(scenario.inputs) | set(doc.get("inputs") or {})
                         if (doc.get("inputs") or {}).get(k) != scenario.inputs.get(k))
        return (f"the input file of {', '.join(changed) or 'the scenario'} changed since the results were written "
                "(content hashes differ)")
    return None


def verified_case(out: Path, entry: dict, scenario, tr, F, models: dict, solved=None) -> CaseResult | None:
    """The finished case ``entry`` of a summary, if its CSV bears out every figure;
    None (the case is run again) otherwise. ``solved``: the ``(tr, F)`` a method of
    ``CANONICAL_FRAME`` solved and reported (:func:`~prpr_nlp.model.frame.solved_inputs`)."""
    if entry_problem(entry) or entry["status"] in (INTERRUPTED, WORKER_DIED):
        return None
    try:
        spec = scenario.case(entry["case"])
    except KeyError:
        return None
    if [entry["manipulator"], entry["method"], list(entry["fixed"]), entry["initial"], entry["singularity_guard"]] != [
            spec.manipulator, spec.method, list(spec.fixed), spec.initial, spec.singularity_guard]:
        return None
    if not entry["steps_csv"] or not (out / entry["steps_csv"]).is_file():  # a FIFO there would hold the resume
        return None  # a finished case always has its CSV, header only when no pose was solved
    try:
        steps = read_steps_csv(out / entry["steps_csv"])
    except (OSError, ValueError, IndexError, UnicodeDecodeError):
        return None
    if any(c not in steps for c in CSV_COLUMNS):
        return None
    n = len(steps["k"])
    if n > tr.n_poses or (entry["status"] == "ok" and n != tr.n_poses):
        return None
    if (entry["max_force_N"] is None) != (n == 0):
        return None
    if spec.manipulator not in models:
        models[spec.manipulator] = Model(scenario.manipulator.geometry, spec.manipulator)
    model = models[spec.manipulator]
    if spec.method in CANONICAL_FRAME:  # its CSV holds the rounded inputs it solved (model/frame.py)
        tr, F = solved if solved is not None else solved_inputs(scenario.manipulator.geometry, tr, F)[3:]
    rho1 = np.column_stack([steps["rho11_m"], steps["rho21_m"], steps["rho31_m"]])
    man = scenario.manipulator
    if entry["status"] == "ok" and n and feasibility_violation(steps, tr, man.stroke_m, man.max_speed_m_s,
                                                               spec.manipulator, **case_constraints(spec)):
        return None  # an ok that breaks a limit, moves a held actuator or leaves its given start
    with np.errstate(all="ignore"):
        again = pose_table(model, tr, F, rho1)
        for c in CSV_COLUMNS:
            if not np.allclose(steps[c], again[c], rtol=1e-9, atol=1e-12, equal_nan=False):
                return None
        if n:
            figures = (max_force(steps), energy(steps), max_force_between_steps(
                model, tr, F, rho1, scenario.solver["between_step_samples"]))
            for name, v in zip(_NUMBER_FIELDS, figures):
                if entry[name] is None or not math.isclose(entry[name], v, rel_tol=1e-9, abs_tol=1e-9):
                    return None
            if entry["singularity_crossings"] != singularity_crossings(steps["det_J2"]):
                return None
    return CaseResult(**{k: entry[k] for k in SUMMARY_FIELDS}, stats=entry.get("stats") or {}, steps=steps,
                      scenario=scenario.to_dict())


def resumable(out: Path, scenario, doc: dict | None = None, tr=None, F=None) -> dict:
    """Finished cases of an earlier run into ``out`` of the same resolved scenario, by id,
    each verified against its CSV (:func:`verified_case`); the others are to be run again."""
    out = Path(out)
    if doc is None:
        try:
            doc = read_json(out / "summary.json")
        except (OSError, ValueError):
            raise ScenarioError("resume", "no readable summary.json in the results folder", str(out)) from None
        why = same_run(doc, scenario)
        if why:
            raise ScenarioError("resume", why, str(out))
    tr = scenario.build_trajectory() if tr is None else tr
    F = scenario.build_wrench(tr) if F is None else F
    done, models = {}, {}
    solved = solved_inputs(scenario.manipulator.geometry, tr, F)[3:]
    for entry in doc.get("cases", []):
        res = verified_case(out, entry, scenario, tr, F, models, solved)
        if res is not None and res.case not in done:
            done[res.case] = res
    return done
