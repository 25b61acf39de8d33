"""Command line: ``python -m prpr_nlp run SCENARIO.yaml --out DIR [--plots]`` and ``python -m prpr_nlp plot DIR``.

A scenario error prints one line to stderr and exits with status 2, before
anything is created under ``--out``; so does a results folder that ``plot``
cannot read.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import sys

from . import __version__
from .exceptions import ScenarioError
from .scenario import METHODS, load

FORMATS = ("png", "pdf")  # as prpr_nlp.plots.FORMATS; not imported here so that run loads no matplotlib


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m prpr_nlp",
                                description="Actuation-force optimisation of the kinematically redundant 3-PRPR.")
    p.add_argument("--version", action="version", version=f"prpr_nlp {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the cases of a scenario file and write the results",
                       description="Run the cases of a scenario file; write summary.json, summary.csv and "
                                   "cases/<case>.csv under --out.")
    r.add_argument("scenario", help="scenario YAML file (see configs/)")
    r.add_argument("--out", default="results", help="results folder (default: %(default)s)")
    r.add_argument("--methods", default=None,
                   help=f"comma-separated methods to run, of {', '.join(METHODS)} (default: every case)")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr")
    r.add_argument("--jobs", type=int, default=None,
                   help="cases run in parallel, in separate processes (default: the machine's cores); "
                        "results equal a serial run's")
    r.add_argument("--resume", metavar="DIR", default=None,
                   help="finish an interrupted run into DIR (instead of --out): cases already done there "
                        "with the same resolved scenario are kept, the others are run")
    r.add_argument("--plots", action="store_true", help="draw the figures into DIR/figures after the run")
    r.add_argument("--plot-format", choices=FORMATS, default="png",
                   help="format of the figures with --plots (default: %(default)s)")
    q = sub.add_parser("plot", help="redraw the figures of a results folder, without solving",
                       description="Draw DIR/figures from DIR/summary.json and DIR/cases/*.csv.")
    q.add_argument("dir", help="results folder written by run --out")
    q.add_argument("--format", choices=FORMATS, default="png", help="figure format (default: %(default)s)")
    q.add_argument("--cases", default=None, help="comma-separated case ids to draw (default: every case)")
    q.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def _select(scenario, methods: str | None):
    if methods is None:
        return list(scenario.cases)
    wanted = [m.strip() for m in methods.split(",") if m.strip()]
    for m in wanted:
        if m not in METHODS:
            raise ScenarioError("--methods", f"unknown method (one of {', '.join(METHODS)})", m)
    chosen = [c for c in scenario.cases if c.method in wanted]
    if not chosen:
        raise ScenarioError("--methods", "no case of the scenario uses these methods", methods)
    return chosen


def _progress(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, file=sys.stderr, flush=True)


def _resumable(out: Path, scenario) -> dict:
    """Finished cases of an earlier run into ``out`` of the same resolved scenario."""
    from .results import INTERRUPTED, CaseResult

    try:
        doc = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        raise ScenarioError("--resume", "no readable summary.json in the results folder", str(out)) from None
    if doc.get("scenario") != json.loads(json.dumps(scenario.to_dict())):
        raise ScenarioError("--resume", "the results come from a different scenario (resolved scenarios differ)",
                            str(out))
    done = {}
    for entry in doc.get("cases", []):
        csv_ok = not entry.get("steps_csv") or (out / entry["steps_csv"]).is_file()
        if entry.get("status") != INTERRUPTED and csv_ok:
            done[entry["case"]] = CaseResult.from_summary(entry, out)
    return done


class _Stop:
    """Set by Ctrl-C or SIGTERM. CasADi polls for signals inside long evaluations and
    turns the handler's KeyboardInterrupt into a RuntimeError or SystemError of its
    own, so the run tells an interruption by this flag, not by the exception's type."""
    requested = False


def _on_signal(signum, frame):
    _Stop.requested = True
    raise KeyboardInterrupt  # handled like Ctrl-C: write what finished, exit 130


def _check_writable(out: Path, option: str) -> None:
    """Before any solve: the results folder is, or can be made, a writable folder."""
    nearest = next(p for p in (out, *out.parents) if p.exists() or p == Path(p.anchor))
    if not nearest.is_dir():
        problem = "is a file, not a folder" if nearest == out else f"lies under a file ({nearest})"
        raise ScenarioError(option, problem, str(out))
    if not os.access(nearest, os.W_OK | os.X_OK):
        raise ScenarioError(option, f"cannot write into {nearest}", str(out))


def cmd_run(args) -> int:
    from .report import write_report
    from .results import CaseResult, write_case_csv, write_summary, write_table1
    from .runner import run_cases

    scenario = load(args.scenario)
    cases = _select(scenario, args.methods)
    if args.jobs is not None and args.jobs < 1:
        raise ScenarioError("--jobs", "must be at least 1", args.jobs)
    out = Path(args.resume if args.resume is not None else args.out)
    _check_writable(out, "--resume" if args.resume is not None else "--out")
    done = _resumable(out, scenario) if args.resume is not None else {}
    tr = scenario.build_trajectory()
    F = scenario.build_wrench(tr)
    results = [done.get(c.id) for c in cases]
    todo = [j for j, r in enumerate(results) if r is None]
    if done:
        _progress(args.quiet, f"resuming {out}: {len(cases) - len(todo)} of {len(cases)} cases already done")

    def summary_now():
        write_summary(out, scenario, [r if r is not None else CaseResult.interrupted(c)
                                      for r, c in zip(results, cases)])

    def on_result(i, res):
        j = todo[i]
        write_case_csv(out, res)
        results[j] = res
        summary_now()  # after every case, so that even a killed run leaves a resumable summary
        force = "n/a" if res.max_force_N is None else f"{res.max_force_N:.1f} N"
        energy = "n/a" if res.energy_J is None else f"{res.energy_J:.1f} J"
        _progress(args.quiet, f"[{j + 1}/{len(cases)}] {res.case}: {res.status}, max force {force}, "
                              f"energy {energy} ({res.wall_s:.2f} s)")
        if res.singularity_crossings:
            _progress(args.quiet, f"warning: {res.case} crosses a Type-2 singularity (det(J2) changes sign) "
                                  f"{res.singularity_crossings} time(s); max force between poses "
                                  f"{res.max_force_between_steps_N:.4g} N")

    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        run_cases(scenario, [cases[j] for j in todo], tr, F, args.jobs or (os.cpu_count() or 1), on_result)
    except BaseException:  # noqa: BLE001 - see _Stop: the interruption may surface as another type
        if not _Stop.requested:
            raise
        summary_now()
        finished = sum(r is not None for r in results)
        _progress(args.quiet, f"interrupted: {finished} of {len(cases)} cases written to {out}/summary.json; "
                              f"rerun with --resume {out} to finish")
        return 130
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    summary_now()
    if any(r.method != "evaluate" for r in results):
        write_table1(out)
    _progress(args.quiet, f"wrote {out}/summary.json")
    if args.plots:
        _plot(out, args.plot_format, None, args.quiet)
    write_report(out)
    return 0


def _plot(out, fmt, cases, quiet) -> None:
    from .plots import ResultsError, plot_results

    try:
        files = plot_results(out, fmt=fmt, cases=cases)
    except OSError as exc:
        raise ResultsError("figures", f"cannot write ({exc.strerror or exc})", str(exc.filename or out)) from None
    _progress(quiet, f"wrote {len(files)} figures to {out}/figures")


def cmd_plot(args) -> int:
    cases = None if args.cases is None else [c.strip() for c in args.cases.split(",") if c.strip()]
    _plot(args.dir, args.format, cases, args.quiet)
    from .report import write_report

    write_report(args.dir)
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        return {"run": cmd_run, "plot": cmd_plot}[args.command](args)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
