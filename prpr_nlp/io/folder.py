"""A results folder: checked before a run writes into it, locked while it does, and read back after.

The rules are the results contract's (docs/results.md): a run writes only into a folder
that is missing, empty, or holds the results of the same resolved scenario (or with
``force``, which clears it first); one run at a time holds a folder (``DIR/.lock``);
every file in the folder belongs to its ``summary.json``.
"""

from __future__ import annotations

import errno
import fcntl
import json
import math
import os
from pathlib import Path
import re
import shutil
import tempfile

import numpy as np

from ..evaluation.case_result import INTERRUPTED, SUMMARY_FIELDS, CaseResult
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
from ..model import Geometry, Model
from .files import read_steps_csv

#: A case whose worker process died: not finished, a resume runs it again (as prpr_nlp.runner.WORKER_DIED).
WORKER_DIED = "failed: its worker process died"
#: The entries a run writes into its folder (and only these, with the lock file).
RESULT_FILES = ("summary.json", "summary.csv", "table1.md", "report.md")
RESULT_DIRS = ("cases", "figures")
LOCK_NAME = ".lock"
#: Largest summary.json read back (bytes): a run of 10,000 cases stays far below.
MAX_SUMMARY_BYTES = 64 * 1024 * 1024

_NUMBER_FIELDS = ("max_force_N", "energy_J", "max_force_between_steps_N")


def _read_json(f: Path):
    if f.stat().st_size > MAX_SUMMARY_BYTES:
        raise ValueError(f"larger than {MAX_SUMMARY_BYTES} bytes")
    return json.loads(f.read_bytes().decode("utf-8"))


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
        v = entry[k]
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
            return f"has a {k} that is not a number"
    v = entry["wall_s"]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "has a wall_s that is not a number"
    if isinstance(entry["singularity_crossings"], bool) or not isinstance(entry["singularity_crossings"], int):
        return "has a singularity_crossings that is not an integer"
    if not isinstance(entry["fixed"], list) or not isinstance(entry["initial_rho1_m"], list):
        return "has a fixed or initial_rho1_m that is not a list"
    if not isinstance(entry["singularity_guard"], bool):
        return "has a singularity_guard that is not true or false"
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
        doc = _read_json(f)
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

def check_writable(out: Path, option: str) -> None:
    """Before any solve, and writing nothing: the results folder is, or can be made, a
    writable folder, and what it holds has the right kind (``cases`` a folder,
    ``summary.json`` a file ...)."""
    if str(out) == "":
        raise ScenarioError(option, "must name a folder", "")
    out = Path(out)
    nearest = next(p for p in (out, *out.parents) if p.exists() or p == Path(p.anchor))
    if not nearest.is_dir():
        problem = "is a file, not a folder" if nearest == out else f"lies under a file ({nearest})"
        raise ScenarioError(option, problem, str(out))
    if not os.access(nearest, os.W_OK | os.X_OK):
        raise ScenarioError(option, f"cannot write into {nearest}", str(out))
    if nearest != out:
        return
    for name in RESULT_FILES:
        p = out / name
        if (p.exists() or p.is_symlink()) and (p.is_symlink() or not p.is_file()):
            raise ScenarioError(option, f"{name} in the folder is not a regular file", str(out))
    for name in RESULT_DIRS:
        p = out / name
        if p.is_symlink() or (p.exists() and not p.is_dir()):
            raise ScenarioError(option, f"{name} in the folder is not a folder", str(out))
        if p.is_dir() and not _can_create_in(p):
            raise ScenarioError(option, f"cannot write into {p}", str(out))
    if not _can_create_in(out):
        raise ScenarioError(option, f"cannot write into {out}", str(out))


def _can_create_in(folder: Path) -> bool:
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".probe.", suffix=".tmp")
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


class FolderLock:
    """``DIR/.lock``, held (``flock``) while a run writes into ``DIR``: a second run into the
    same folder is refused at once. Creates ``DIR`` (and its parents) if missing; on
    :meth:`release` the lock file goes, and so do the folders created here if they stayed empty."""

    def __init__(self, out: Path, option: str):
        self.out, self.option = Path(out), option
        self.created: list[Path] = []
        self.fd: int | None = None

    def acquire(self) -> "FolderLock":
        missing = [p for p in (self.out, *self.out.parents) if not p.exists()]
        try:
            for p in reversed(missing):
                p.mkdir()
                self.created.append(p)
            while True:
                path = self.out / LOCK_NAME
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError as exc:
                    os.close(fd)
                    if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                        raise ScenarioError(self.option, f"is in use by another run (it holds {path})",
                                            str(self.out)) from None
                    raise
                try:
                    same = os.fstat(fd).st_ino == os.stat(path).st_ino
                except FileNotFoundError:
                    same = False
                if same:  # not a lock file that its holder removed meanwhile
                    break
                os.close(fd)
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self.fd = fd
        except OSError as exc:
            self._remove_created()
            raise ScenarioError(self.option, f"cannot write into the folder ({exc.strerror or exc})",
                                str(self.out)) from None
        except BaseException:
            self._remove_created()
            raise
        return self

    def _remove_created(self) -> None:
        for p in reversed(self.created):
            try:
                p.rmdir()
            except OSError:
                pass
        self.created = []

    def release(self, remove_created: bool = False) -> None:
        if self.fd is not None:
            try:
                os.unlink(self.out / LOCK_NAME)
            except OSError:
                pass
            os.close(self.fd)  # closing releases the flock
            self.fd = None
        if remove_created:
            self._remove_created()


def _stray(out: Path) -> list[str]:
    """Entries of ``out`` that a run does not write (temporary files of a killed run aside)."""
    known = set(RESULT_FILES) | set(RESULT_DIRS) | {LOCK_NAME}
    return sorted(p.name for p in out.iterdir() if p.name not in known and not _is_temp(p.name))


def _is_temp(name: str) -> bool:
    return name.startswith(".") and name.endswith(".tmp")


def _same_run(doc, scenario) -> str | None:
    """Why the summary ``doc`` is not from ``scenario`` (None: it is)."""
    if not isinstance(doc, dict) or not isinstance(doc.get("scenario"), dict) or not isinstance(
            doc.get("cases"), list):
        return "its summary.json is not a results summary"
    if doc["scenario"] != json.loads(json.dumps(scenario.to_dict())):
        return "the results come from a different scenario (resolved scenarios differ)"
    if doc.get("inputs", {}) != scenario.inputs:
        changed = sorted(k for k in set(scenario.inputs) | set(doc.get("inputs") or {})
                         if (doc.get("inputs") or {}).get(k) != scenario.inputs.get(k))
        return (f"the input file of {', '.join(changed) or 'the scenario'} changed since the results were written "
                "(content hashes differ)")
    return None


def clear(out: Path) -> None:
    """Remove everything in ``out`` but the lock file (``--force``)."""
    for p in Path(out).iterdir():
        if p.name == LOCK_NAME:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def _check_clearable(out: Path, scenario, option: str) -> None:
    """``--force`` clears a results folder, not the current folder, a home, the root, or a
    folder that holds the scenario's own files."""
    where = out.resolve()
    cwd = Path.cwd().resolve()
    if where == Path(where.anchor) or where == Path.home().resolve() or where == cwd or where in cwd.parents:
        raise ScenarioError("force", "will not clear the current folder, a parent of it, a home or the root",
                            str(out))
    mine = [Path(scenario.base_dir).resolve()]
    if scenario.trajectory.get("kind") == "csv":
        mine.append((Path(scenario.base_dir) / scenario.trajectory["path"]).resolve())
    for p in mine:
        if p == where or where in p.parents:
            raise ScenarioError("force", "will not clear a folder that holds the scenario's own files", str(out))


def prepare(out: Path, scenario, *, resume: bool, force: bool, option: str) -> dict:
    """Apply the folder rule to a locked folder; return its summary.json on a resume.

    * ``force``: clear the folder.
    * A new run: the folder must be empty, or hold results of the same resolved scenario
      (which are then cleared); anything else is refused.
    * A resume: ``summary.json`` must be readable and of the same scenario; stray entries are refused.

    Then the entries that will not belong to the new summary go: the figures, table1.md,
    report.md and, but for the CSVs of the cases kept, ``cases/``.
    """
    out = Path(out)
    if force:
        _check_clearable(out, scenario, option)
        clear(out)
        return {}
    stray = _stray(out)
    f = out / "summary.json"
    if resume:
        try:
            doc = _read_json(f)
        except (OSError, ValueError):
            raise ScenarioError(option, "no readable summary.json in the results folder", str(out)) from None
        why = _same_run(doc, scenario)
        if why:
            raise ScenarioError(option, why, str(out))
        if stray:
            raise ScenarioError(option, f"the folder holds files that are not results ({stray[0]} ...)", str(out))
        return doc
    if stray:
        raise ScenarioError(option, f"the folder holds files that are not results ({stray[0]} ...); "
                                    "choose another folder, or --force to clear it", str(out))
    if f.exists():
        try:
            doc = _read_json(f)
        except (OSError, ValueError):
            doc = None
        why = _same_run(doc, scenario)
        if why:
            raise ScenarioError(option, f"holds the results of another run ({why}); choose another folder, "
                                        "--resume it, or --force to clear it", str(out))
    elif any(p.name != LOCK_NAME and not _is_temp(p.name) for p in out.iterdir()):
        raise ScenarioError(option, "holds results without a summary.json; choose another folder, or --force "
                                    "to clear it", str(out))
    clear(out)  # the same scenario again: a new run replaces its results
    return {}


def tidy(out: Path, keep_csvs: set) -> None:
    """Remove what would not belong to the summary about to be written: figures,
    table1.md, report.md, temporary files and the case CSVs not in ``keep_csvs``."""
    out = Path(out)
    for p in out.iterdir():
        if _is_temp(p.name) and p.is_file():
            p.unlink()
    for name in ("table1.md", "report.md"):
        if (out / name).is_file():
            (out / name).unlink()
    if (out / "figures").is_dir():
        shutil.rmtree(out / "figures")
    cases = out / "cases"
    if cases.is_dir():
        for p in cases.iterdir():
            if f"cases/{p.name}" not in keep_csvs:
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()


# --- a resume: what is kept, verified ---------------------------------------------

def verified_case(out: Path, entry: dict, scenario, tr, F, models: dict) -> CaseResult | None:
    """The finished case ``entry`` of a summary, if its CSV bears out every figure;
    None (the case is run again) otherwise."""
    if entry_problem(entry) or entry["status"] in (INTERRUPTED, WORKER_DIED):
        return None
    try:
        spec = scenario.case(entry["case"])
    except KeyError:
        return None
    if [entry["manipulator"], entry["method"], list(entry["fixed"]), entry["initial"], entry["singularity_guard"]] != [
            spec.manipulator, spec.method, list(spec.fixed), spec.initial, spec.singularity_guard]:
        return None
    if not entry["steps_csv"]:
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
    rho1 = np.column_stack([steps["rho11_m"], steps["rho21_m"], steps["rho31_m"]])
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
            doc = _read_json(out / "summary.json")
        except (OSError, ValueError):
            raise ScenarioError("resume", "no readable summary.json in the results folder", str(out)) from None
        why = _same_run(doc, scenario)
        if why:
            raise ScenarioError("resume", why, str(out))
    tr = scenario.build_trajectory() if tr is None else tr
    F = scenario.build_wrench(tr) if F is None else F
    done, models = {}, {}
    for entry in doc.get("cases", []):
        res = verified_case(out, entry, scenario, tr, F, models)
        if res is not None and res.case not in done:
            done[res.case] = res
    return done
