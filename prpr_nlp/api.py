"""The Python API: load a scenario, solve one case or run them all, read results back.

Everything the command line does goes through these functions; ``python -m
prpr_nlp run`` only adds argument parsing, progress lines, signals and exit codes.
"""

from __future__ import annotations

import copy
import multiprocessing
import numbers
import os
from pathlib import Path

import numpy as np

from . import interrupt
from .evaluation.case_result import CaseResult
from .evaluation.run_result import RunResult
from .exceptions import PrprError, ScenarioError
from .io import folder, output_folder, yaml_file
from .io import scenario as scenario_io
from .io.files import write_case_csv, write_summary
from .io.scenario import Scenario
from .io.size import MAX_POSES, check_size
from .methods.registry import METHODS
from .reporting.report import write_report
from .reporting.table1 import write_table1
from .runner import run_case, run_cases


class RunInterrupted(PrprError, KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped :func:`run`. ``result`` holds what finished (the other
    cases have status ``interrupted``), and the results folder, if any, says the same."""

    def __init__(self, result: RunResult):
        super().__init__("interrupted")
        self.result = result


def configs_dir() -> Path:
    """The folder of the bundled scenarios (``spiral.yaml``, ``quickstart.yaml`` ...), in a
    source checkout or an installed package alike.

    Examples
    --------
    >>> import prpr_nlp
    >>> (prpr_nlp.configs_dir() / "spiral.yaml").is_file()
    True
    """
    installed = Path(__file__).resolve().parent / "configs"  # pip install: configs/ ships as prpr_nlp/configs
    if (installed / "spiral.yaml").is_file():
        return installed
    return Path(__file__).resolve().parents[1] / "configs"  # a source checkout on sys.path


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def load_scenario(source, **overrides) -> Scenario:
    """Load and validate a scenario.

    Parameters
    ----------
    source : str, Path or dict
        A scenario YAML file, or its content as a mapping (relative paths then resolve
        from the current folder).
    **overrides
        Sections merged into the scenario before it is validated, key by key:
        ``trajectory={"poses": 101}``, ``solver={"seed": 3}``, ``cases=[...]``.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        One line naming the offending key and value.

    Examples
    --------
    >>> import prpr_nlp
    >>> sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "spiral.yaml", trajectory={"poses": 101})
    >>> sc.trajectory["poses"], len(sc.cases)
    (101, 37)
    """
    if isinstance(source, Scenario):
        raw, base_dir = _as_dict(source, "load_scenario"), source.base_dir
    elif isinstance(source, dict):
        raw, base_dir = copy.deepcopy(source), "."
    elif isinstance(source, (str, os.PathLike)) and not isinstance(source, bytes):
        raw, base_dir = yaml_file.read_yaml(source), Path(source).parent
    else:
        raise TypeError(f"load_scenario: source must be a path, a mapping or a Scenario, got "
                        f"{type(source).__name__} {str(source)[:80]!r}")
    if overrides:
        if not isinstance(raw, dict):
            raise ScenarioError("scenario", "must be a mapping of sections", raw)
        raw = _merge(raw, overrides)
    return scenario_io.from_dict(raw, base_dir=base_dir)


def solve(scenario: Scenario, method: str, fixed=(), *, case: str | None = None, **options) -> CaseResult:
    """Solve one case built in code (or one of the scenario's cases, by id).

    Parameters
    ----------
    scenario : Scenario
        From :func:`load_scenario`; its trajectory, wrench, limits and solver settings are used.
    method : str
        One of ``evaluate``, ``ppmp``, ``ppmp-initial-pose``, ``global``.
    fixed : sequence of str, optional
        The held base actuators, e.g. ``["11", "31"]`` (default: none held).
    case : str, optional
        Instead of ``method`` and the options: the id of one of the scenario's cases.
    **options
        The other keys of a case: ``manipulator`` (``"3-PRPR"`` or ``"3-RPR"``), ``initial``
        (``"given"`` or ``"optimise"``), ``initial_rho1_m``, ``singularity_guard``, ``id``.

    Returns
    -------
    CaseResult
        ``.ok``, ``.kind``, ``.max_force_N``, ``.energy_J``, the per-pose arrays ``.tau``,
        ``.rho1`` ... Nothing is written to disk.

    Examples
    --------
    >>> import prpr_nlp
    >>> sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "spiral.yaml")
    >>> res = prpr_nlp.solve(sc, method="evaluate", fixed=["11", "21", "31"], initial_rho1_m=[0.29, 0.29, 0.29])
    >>> round(res.max_force_N, 1), round(res.energy_J, 1)
    (387.3, 197.9)
    """
    scenario = _check_scenario(scenario, "solve")
    if case is not None:
        if isinstance(case, bool) or not isinstance(case, (str, numbers.Integral)):
            raise ScenarioError("case", "must be a case id (or index) of the scenario", case)
        try:
            spec = scenario.case(case)
        except (KeyError, IndexError):
            raise ScenarioError("case", "no case of the scenario has this id (or index)", case) from None
    else:
        raw = {"method": method, **options}
        if isinstance(fixed, str):
            fixed = [fixed]
        elif isinstance(fixed, (dict, bytes)) or not hasattr(fixed, "__iter__"):
            raise ScenarioError("fixed", "must be a list of held base actuators, e.g. ['11', '31']", fixed)
        fixed = [int(f) if isinstance(f, numbers.Integral) and not isinstance(f, bool) else f for f in fixed]
        if options.get("manipulator") == "3-RPR":
            if fixed:  # as in a scenario's case: no base joint to hold
                raise ScenarioError("fixed", "does not apply to the 3-RPR", fixed)
        elif fixed or method != "evaluate":
            raw["fixed"] = fixed
        try:
            one = scenario_io.from_dict({**scenario.to_dict(), "cases": [raw]}, base_dir=scenario.base_dir)
        except ScenarioError as exc:  # name the keyword argument, not the case list solve() made
            if exc.path.startswith("cases[0]."):
                raise ScenarioError(exc.path[len("cases[0]."):], exc.problem, exc.value,
                                    show_value=", got " in str(exc)) from None
            raise
        spec = one.cases[0]
    tr = scenario.build_trajectory()
    with interrupt.handling_signals():
        return run_case(scenario, spec, tr, scenario.build_wrench(tr))


def _as_dict(scenario: Scenario, where: str) -> dict:
    """``scenario.to_dict()``, or one line if it cannot be read back (a field replaced by hand)."""
    try:
        return scenario.to_dict()
    except (AttributeError, TypeError, ValueError) as exc:
        raise ScenarioError("scenario", f"is not a valid Scenario ({where}; changed without validation? use "
                            f"prpr_nlp.load_scenario(scenario, section=...)): {exc}", show_value=False) from None


def _check_scenario(scenario, where: str) -> Scenario:
    """``scenario`` validated again: a ``TypeError`` unless it is a :class:`Scenario` (a path or a mapping is
    loaded first), a :class:`ScenarioError` if it no longer passes the schema. A Scenario is a frozen
    dataclass, and ``dataclasses.replace`` makes one without the schema: a case id of ``../x`` so made wrote
    its CSV outside the results folder."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"{where}: scenario must be a Scenario, from prpr_nlp.load_scenario(path or dict), "
                        f"got {type(scenario).__name__} {str(scenario)[:80]!r}")
    return scenario_io.from_dict(_as_dict(scenario, where), base_dir=scenario.base_dir)


def _flag(name: str, value) -> bool:
    """A true-or-false option: ``force="no"`` was taken as true, and cleared the folder."""
    if not isinstance(value, (bool, np.bool_)):
        raise ScenarioError(name, "must be true or false", value)
    return bool(value)


def _folder(name: str, out):
    """``out`` as a Path (None stays None), or one line naming the option."""
    if out is None:
        return None
    if isinstance(out, bytes) or not isinstance(out, (str, os.PathLike)):
        raise ScenarioError(name, "must be a folder path (str or Path)", out)
    if str(out) == "":
        raise ScenarioError(name, "must name a folder", "")
    if "\0" in str(out):
        raise ScenarioError(name, "must not hold a NUL character", out)
    return Path(out)


def _select(scenario: Scenario, methods) -> list:
    if methods is None:
        return list(scenario.cases)
    wanted = [methods] if isinstance(methods, str) else list(methods)
    for m in wanted:
        if m not in METHODS:
            raise ScenarioError("methods", f"unknown method (one of {', '.join(METHODS)})", m)
    chosen = [c for c in scenario.cases if c.method in wanted]
    if not chosen:
        raise ScenarioError("methods", "no case of the scenario uses these methods", ",".join(wanted))
    return chosen


def run(scenario: Scenario, out=None, methods=None, jobs: int = 1, progress=None, resume: bool = False, *,
        force: bool = False, max_poses: int = MAX_POSES) -> RunResult:
    """Run the cases of a scenario; with ``out``, write the results folder as they finish.

    Parameters
    ----------
    scenario : Scenario
    out : str or Path, optional
        The results folder (``summary.json``, ``summary.csv``, ``cases/*.csv``,
        ``table1.md``, ``report.md``), written atomically after every case. None: in memory only.
        The folder rule (docs/results.md): missing, empty, or holding the results of the same
        resolved scenario (replaced); anything else is refused unless ``force``. One run at a
        time holds a folder.
    methods : sequence of str, optional
        Keep only the cases of these methods (a resume keeps the other cases of the folder too).
    jobs : int
        Cases run in parallel, in separate processes, submitted the expected longest first
        (``global``, then ``ppmp`` with step 1, then the rest); results equal a serial run's and
        keep the scenario's order. The workers are spawned and import the calling script again: in a
        script, call ``run`` under ``if __name__ == "__main__":`` (a worker raises ``RuntimeError`` otherwise).
    progress : callable, optional
        Called with each finished :class:`CaseResult` and the count ``(done, total)``; on a
        resume, first with ``None`` and the count of the cases kept.
    resume : bool
        Keep the cases already finished in ``out`` by a run of the same resolved scenario
        and input files, each verified against its CSV (the others run again).
    force : bool
        Clear ``out`` first, whatever it holds.
    max_poses : int
        The largest trajectory run (:data:`MAX_POSES`).

    Returns
    -------
    RunResult

    Raises
    ------
    ScenarioError
        A bad option or results folder, before anything runs.
    RunInterrupted
        Ctrl-C or SIGTERM; ``.result`` holds the finished cases (also in ``out``).
    """
    scenario = _check_scenario(scenario, "run")
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        # a worker process importing the user's script (spawn runs it again, as __mp_main__): its top-level
        # run() would start a run of its own, into a folder the parent may hold (whatever its jobs: a serial
        # run before a parallel one in the same script runs in every worker too)
        raise RuntimeError("prpr_nlp.run was called while a worker process was starting: the workers "
                           "import the script again, so its top level must be guarded by "
                           "'if __name__ == \"__main__\":' (Python's multiprocessing, 'spawn')")
    cases = _select(scenario, methods)
    if isinstance(jobs, bool) or not isinstance(jobs, numbers.Integral):
        raise ScenarioError("jobs", "must be an integer", jobs)
    jobs = int(jobs)
    if jobs < 1:
        raise ScenarioError("jobs", "must be at least 1", jobs)
    resume, force = _flag("resume", resume), _flag("force", force)
    if progress is not None and not callable(progress):  # else it fails after the first case, the folder written
        raise TypeError(f"run: progress must be callable (or None), got {type(progress).__name__} {progress!r:.80}")
    option = "resume" if resume else "out"
    if resume and force:
        raise ScenarioError("force", "does not go with resume (it would clear what the resume keeps)", True)
    out = _folder(option, out)
    if resume and out is None:
        raise ScenarioError("resume", "needs out, the results folder to resume", True)
    check_size(scenario, max_poses)
    if out is not None:
        output_folder.check_writable(out, option)
        if resume and not (out / "summary.json").is_file():
            raise ScenarioError("resume", "no readable summary.json in the results folder", str(out))
    with interrupt.handling_signals():
        lock = None if out is None else output_folder.FolderLock(out, option)
        doc: dict = {}
        try:
            if lock is not None:
                lock.acquire()
                try:
                    doc = output_folder.prepare(out, scenario, resume=resume, force=force, option=option)
                except BaseException:
                    lock.release(remove_created=True)
                    lock = None
                    raise
            return _run_locked(scenario, out, cases, jobs, progress, resume, doc)
        finally:
            if lock is not None:
                lock.release()


def _run_locked(scenario, out, cases, jobs, progress, resume, doc) -> RunResult:
    tr = scenario.build_trajectory()
    F = scenario.build_wrench(tr)
    selected = {c.id for c in cases}
    if resume and out is not None:
        done = folder.resumable(out, scenario, doc, tr, F)
        present = {e.get("case") for e in doc.get("cases", []) if isinstance(e, dict)}
        listed = [c for c in scenario.cases if c.id in selected or c.id in present]  # other methods' cases stay
    else:
        done, listed = {}, list(cases)
    results = [done.get(c.id) for c in listed]
    todo = [j for j, (r, c) in enumerate(zip(results, listed)) if r is None and c.id in selected]
    resolved = scenario.to_dict()

    def now() -> RunResult:
        return RunResult(scenario=resolved, out=out,
                         cases=[r if r is not None else CaseResult.interrupted(c) for r, c in zip(results, listed)])

    if out is not None and resume:
        with interrupt.shielded():  # the folder holds what its summary lists, and only that, from the start
            output_folder.tidy(out, {r.steps_csv for r in done.values() if r.steps_csv})
            write_summary(out, scenario, now().cases)
    if done and progress is not None:
        progress(None, (len(listed) - len(todo), len(listed)))
    interrupt.check()

    def on_result(i, res):
        j = todo[i]
        with interrupt.shielded():  # a signal now waits until this case is on disk
            if out is not None:
                write_case_csv(out, res)
            results[j] = res
            if out is not None:
                write_summary(out, scenario, now().cases)  # after every case: a killed run leaves a resumable summary
            if progress is not None:
                progress(res, (sum(r is not None for r in results), len(listed)))
        if any(results[t] is None for t in todo):
            interrupt.check()

    try:
        run_cases(scenario, [listed[j] for j in todo], tr, F, jobs, on_result)
    except BaseException:  # the interruption may surface as another type: see prpr_nlp.interrupt
        if not interrupt.requested():
            raise
        if any(results[t] is None for t in todo):
            with interrupt.shielded():
                partial = now()
                partial.interrupted = True
                if out is not None:
                    write_summary(out, scenario, partial.cases)
            raise RunInterrupted(partial) from None
        # every case had finished when the signal came: the run ends as it would have
    with interrupt.shielded():
        result = now()
        if out is not None:
            write_summary(out, scenario, result.cases)
            if any(c.method != "evaluate" for c in listed):
                write_table1(out)
            write_report(out)
    return result


def load_results(out_dir) -> RunResult:
    """Read a results folder back (written by ``python -m prpr_nlp run`` or :func:`run`).

    Returns
    -------
    RunResult
        The same objects, with the same numbers, as the run that wrote the folder.

    Raises
    ------
    ResultsError
        The folder cannot be read (one line).
    """
    return folder.load_results(out_dir)


__all__ = ["MAX_POSES", "RunInterrupted", "check_size", "configs_dir", "load_results", "load_scenario", "run", "solve"]
