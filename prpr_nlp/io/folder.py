"""A results folder: checked before a run writes into it, and read back after."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..evaluation.case_result import INTERRUPTED, SUMMARY_FIELDS, CaseResult
from ..evaluation.metrics import CSV_COLUMNS
from ..evaluation.run_result import RunResult
from ..exceptions import ResultsError, ScenarioError
from ..model import Geometry
from .files import read_steps_csv


def load_summary(out_dir) -> dict:
    """``DIR/summary.json``, checked enough to rebuild the cases and the geometry from."""
    out = Path(out_dir)
    if not out.is_dir():
        raise ResultsError("results", "not a folder", str(out_dir))
    f = out / "summary.json"
    if not f.is_file():
        raise ResultsError("results", "not a results folder (no summary.json)", str(out_dir))
    try:
        doc = json.loads(f.read_text())
    except (OSError, ValueError) as exc:
        raise ResultsError("results", f"cannot read summary.json ({exc})", str(f)) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cases"), list) or not isinstance(
            doc.get("scenario"), dict) or "manipulator" not in doc["scenario"]:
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
        missing = [k for k in SUMMARY_FIELDS if k not in entry]
        if missing:
            raise ResultsError(f"cases[{j}]", f"summary.json case lacks {', '.join(missing)}",
                               str(Path(out_dir) / "summary.json"))
        steps = load_steps(out_dir, entry) if entry.get("steps_csv") else {}
        cases.append(CaseResult(**{k: entry[k] for k in SUMMARY_FIELDS}, stats=entry.get("stats") or {},
                                steps=steps, scenario=doc["scenario"]))
    return RunResult(scenario=doc["scenario"], cases=cases, out=Path(out_dir))


def check_writable(out: Path, option: str) -> None:
    """Before any solve: the results folder is, or can be made, a writable folder."""
    out = Path(out)
    nearest = next(p for p in (out, *out.parents) if p.exists() or p == Path(p.anchor))
    if not nearest.is_dir():
        problem = "is a file, not a folder" if nearest == out else f"lies under a file ({nearest})"
        raise ScenarioError(option, problem, str(out))
    if not os.access(nearest, os.W_OK | os.X_OK):
        raise ScenarioError(option, f"cannot write into {nearest}", str(out))


def resumable(out: Path, scenario) -> dict:
    """Finished cases of an earlier run into ``out`` of the same resolved scenario, by id."""
    try:
        doc = json.loads((Path(out) / "summary.json").read_text())
    except (OSError, ValueError):
        raise ScenarioError("resume", "no readable summary.json in the results folder", str(out)) from None
    if doc.get("scenario") != json.loads(json.dumps(scenario.to_dict())):
        raise ScenarioError("resume", "the results come from a different scenario (resolved scenarios differ)",
                            str(out))
    done = {}
    for entry in doc.get("cases", []):
        csv_ok = not entry.get("steps_csv") or (Path(out) / entry["steps_csv"]).is_file()
        if entry.get("status") != INTERRUPTED and csv_ok:
            steps = read_steps_csv(Path(out) / entry["steps_csv"]) if entry.get("steps_csv") else {}
            done[entry["case"]] = CaseResult(**{k: entry[k] for k in SUMMARY_FIELDS}, stats=entry.get("stats", {}),
                                             steps=steps, scenario=doc["scenario"])
    return done
