"""Command line: ``python -m prpr_nlp run SCENARIO.yaml --out DIR [--plots]``, ``plot DIR``
and ``configs``. A thin layer over :mod:`prpr_nlp.api`: argument parsing, progress
lines, signals and exit codes.

Exit status: 0 done; 2 a bad scenario, option or results folder (one line on
stderr, nothing written); 130 interrupted (the finished cases are kept). The
results contract, with the folder rule, resume and limits: docs/results.md.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import shutil
import signal
import sys

from . import __version__, interrupt

FORMATS = ("png", "pdf")  # as prpr_nlp.reporting.plots.FORMATS; not imported, so that run loads no matplotlib
#: Python API parameter -> command-line option, for the one-line errors.
_OPTION = {"out": "--out", "resume": "--resume", "methods": "--methods", "jobs": "--jobs", "force": "--force",
           "max_poses": "--max-poses"}
DEFAULT_OUT = "results"


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line as every other (it printed the usage first, five lines)."""

    def error(self, message):
        named = re.fullmatch(r"argument ([^:]+): (.*)", message, re.S)  # "argument --jobs: ..." as "--jobs: ..."
        text = f"{named[1]}: {named[2]}" if named else message
        self.exit(2, f"error: {' '.join(text.split())} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    from .methods.registry import METHODS

    p = _Parser(prog="python -m prpr_nlp",
                description="Actuation-force optimisation of the kinematically redundant 3-PRPR.")
    p.add_argument("--version", action="version", version=f"prpr_nlp {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the cases of a scenario file and write the results",
                       description="Run the cases of a scenario file; write summary.json, summary.csv, "
                                   "cases/<case>.csv, table1.md and report.md under --out.")
    r.add_argument("scenario", help="scenario YAML file (see 'python -m prpr_nlp configs')")
    r.add_argument("--out", default=None,
                   help=f"results folder (default: {DEFAULT_OUT}); it must be missing, empty or hold the results of "
                        "the same scenario (docs/results.md)")
    r.add_argument("--force", action="store_true",
                   help="clear the --out folder first, whatever it holds")
    r.add_argument("--max-poses", type=int, default=None, metavar="N",
                   help="the largest trajectory run (default: 20000); a larger one is refused before it runs")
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
    q.add_argument("--landscape-poses", default=None, metavar="K,K",
                   help="poses of the landscape figures, e.g. 310,618 (default: 0, the middle pose and the pose "
                        "of the largest force)")
    q.add_argument("--quiet", action="store_true", help="no progress on stderr")
    sub.add_parser("configs", help="print the folder of the bundled scenario files",
                   description="Print the folder of the bundled scenarios (spiral.yaml, quickstart.yaml ...).")
    from .sweep.cli import add_parser as add_sweep_parser  # the sweep subcommand (prpr_nlp/sweep/cli.py)

    add_sweep_parser(sub)
    return p


def _say(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, file=sys.stderr, flush=True)


def _progress_line(quiet: bool):
    def report(res, count):
        if res is None:
            _say(quiet, f"resuming: {count[0]} of {count[1]} cases already done")
            return
        force = "n/a" if res.max_force_N is None else f"{res.max_force_N:.1f} N"
        energy = "n/a" if res.energy_J is None else f"{res.energy_J:.1f} J"
        _say(quiet, f"[{count[0]}/{count[1]}] {res.case}: {res.status}, max force {force}, energy {energy} "
                    f"({res.wall_s:.2f} s)")
        if res.singularity_crossings:
            _say(quiet, f"warning: {res.case} crosses a Type-2 singularity (det(J2) changes sign) "
                        f"{res.singularity_crossings} time(s); max force between poses "
                        f"{res.max_force_between_steps_N:.4g} N")
    return report


def cmd_run(args) -> int:
    from . import api
    from .exceptions import ScenarioError

    if args.resume is not None and args.out is not None and Path(args.out) != Path(args.resume):
        raise ScenarioError("--out", "does not go with --resume, which finishes the run in its own folder",
                            args.out)
    if args.resume is not None and args.force:
        raise ScenarioError("--force", "does not go with --resume (it would clear what the resume keeps)", True)
    for option, value in (("--out", args.out), ("--resume", args.resume)):
        if value is not None and value.strip() == "":
            raise ScenarioError(option, "must name a folder", value)
    scenario = api.load_scenario(args.scenario)
    methods = None if args.methods is None else [m.strip() for m in args.methods.split(",") if m.strip()]
    out = Path(args.resume if args.resume is not None else args.out if args.out is not None else DEFAULT_OUT)
    try:
        jobs = (os.cpu_count() or 1) if args.jobs is None else args.jobs
        result = api.run(scenario, out=out, methods=methods, jobs=jobs,
                         progress=_progress_line(args.quiet), resume=args.resume is not None, force=args.force,
                         max_poses=api.MAX_POSES if args.max_poses is None else args.max_poses)
    except api.RunInterrupted as stop:
        finished = sum(c.status != "interrupted" for c in stop.result.cases)
        _say(args.quiet, f"interrupted: {finished} of {len(stop.result.cases)} cases written to {out}/summary.json; "
                         f"rerun with --resume {out} to finish")
        return 130
    if not args.plots:  # every case is written and nothing follows: a signal from here changes nothing
        interrupt.settle()
        _say(args.quiet, f"wrote {out}/summary.json ({len(result.cases)} cases)")
        return 0
    with interrupt.shielded():  # a signal while this is said stops the figures that follow
        _say(args.quiet, f"wrote {out}/summary.json ({len(result.cases)} cases)")
    _plot(out, args.plot_format, None, None, args.quiet)
    return 0


def _plot(out, fmt, cases, poses, quiet) -> None:
    from .exceptions import ScenarioError

    lock = None
    if Path(out).is_dir():  # a run writing into the folder would remove the figures drawn meanwhile
        from .io.output_folder import FolderLock

        lock = FolderLock(Path(out), "dir")
        try:
            lock.acquire()
        except ScenarioError as exc:
            if "in use" in exc.problem:
                raise
            lock = None  # a folder we may read but not write: plot_results says so below
    try:
        figures = Path(out) / "figures"
        if figures.is_symlink() or (figures.exists() and not figures.is_dir()):  # as run --out refuses it
            raise ScenarioError("results", "figures in the folder is not a folder", str(out))
        _draw(out, fmt, cases, poses, quiet)
    finally:
        if lock is not None:
            lock.release()


def _draw(out, fmt, cases, poses, quiet) -> None:
    import matplotlib

    matplotlib.use("Agg")  # the command line draws to files only
    if (Path(out) / "sweep.json").is_file():  # a sweep folder has figures of its own
        from .sweep.plots import replot

        replot(out, fmt, lambda text: _say(quiet, text))
        return
    from .exceptions import ResultsError
    from .reporting.plots import plot_results
    from .reporting.report import write_report

    try:
        files = plot_results(out, fmt=fmt, cases=cases, landscape_poses=poses)
    except OSError as exc:
        raise ResultsError("figures", f"cannot write ({exc.strerror or exc})", str(exc.filename or out)) from None
    except BaseException:
        if interrupt.requested():  # no half set of figures: the report lists none
            with interrupt.shielded():
                shutil.rmtree(Path(out) / "figures", ignore_errors=True)
                write_report(out)
            raise KeyboardInterrupt(f"interrupted while drawing the figures: none kept; {out}/summary.json is "
                                    f"complete (draw them with: python -m prpr_nlp plot {out})") from None
        raise
    with interrupt.shielded():
        write_report(out)
    interrupt.settle()  # the figures and the report are written: the command's outcome is decided
    _say(quiet, f"wrote {len(files)} figures to {out}/figures")


def _poses(text: str | None):
    from .exceptions import ScenarioError

    if text is None:
        return None
    try:
        poses = [int(k) for k in text.split(",") if k.strip()]
    except ValueError:
        raise ScenarioError("--landscape-poses", "must be comma-separated pose indices", text) from None
    if not poses or min(poses) < 0:
        raise ScenarioError("--landscape-poses", "must be comma-separated pose indices, 0 or more", text)
    return poses


def cmd_plot(args) -> int:
    from .exceptions import ScenarioError

    if not args.dir.strip():  # "" was read as the current folder
        raise ScenarioError("dir", "must name a results folder", args.dir)
    if (Path(args.dir) / "sweep.json").is_file():  # a sweep's figures are its own: these options were ignored
        for given, option in ((args.cases, "--cases"), (args.landscape_poses, "--landscape-poses")):
            if given is not None:
                raise ScenarioError(option, "applies to a results folder, not a sweep's (plot DIR/points/ID "
                                    f"{option} ...)", given)
    cases = None if args.cases is None else [c.strip() for c in args.cases.split(",") if c.strip()]
    _plot(args.dir, args.format, cases, _poses(args.landscape_poses), args.quiet)
    return 0


def cmd_configs(args) -> int:
    from .api import configs_dir

    print(configs_dir())
    return 0


def main(argv=None, process: bool = False) -> int:
    """The command line; ``process``: this is the process's own entry (``python -m prpr_nlp``), whose
    signals are then ignored once the command is over, up to the exit."""
    args = _parser().parse_args(argv)
    from .exceptions import PrprError, ScenarioError
    from .sweep.cli import cmd_sweep

    try:
        # one handler for the whole command: a signal anywhere is exit 130; once it is over, none changes the status
        with interrupt.handling_signals(then=signal.SIG_IGN if process else None):
            try:
                code = {"run": cmd_run, "plot": cmd_plot, "configs": cmd_configs,
                        "sweep": cmd_sweep}[args.command](args)
            except KeyboardInterrupt as stop:
                if not interrupt.requested():
                    raise
                print(str(stop) or "interrupted", file=sys.stderr)
                return 130
            interrupt.settle()  # the command is over: its status stands
            return code
    except KeyboardInterrupt:  # only a signal that came while the handlers were being put back
        print("interrupted", file=sys.stderr)
        return 130
    except ScenarioError as exc:
        path = _OPTION.get(exc.path, exc.path)
        print(f"error: {path}{str(exc)[len(exc.path):]}", file=sys.stderr)
        return 2
    except PrprError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def exit_process(code: int):
    """End the process with ``code``. After an interrupt (130) the exit handlers run and the process ends
    at once: a KeyboardInterrupt that passed through C code running Python (an extension module's import,
    numpy's or CasADi's, while the command loads them) marks the interpreter, which then ends by raising
    SIGINT on itself (status -2) whatever the command returned. Seen: a signal 0.1 to 0.5 s into a run, 4
    times in 72 (tests/test_hostile.py, test_a_signal_while_the_command_starts_is_130_without_a_traceback)."""
    if code != 130:
        sys.exit(code)
    import atexit

    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(130)


def entry() -> int:
    """The ``prpr-nlp`` script: :func:`main` as the process's own entry."""
    exit_process(main(process=True))
