"""Command line: ``python -m prpr_nlp run SCENARIO.yaml --out DIR [--plots]`` and ``python -m prpr_nlp plot DIR``.

A scenario error prints one line to stderr and exits with status 2, before
anything is created under ``--out``; so does a results folder that ``plot``
cannot read.
"""

from __future__ import annotations

import argparse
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


def cmd_run(args) -> int:
    from .results import write_case_csv, write_summary, write_table1
    from .runner import run_case

    scenario = load(args.scenario)
    cases = _select(scenario, args.methods)
    tr = scenario.build_trajectory()
    F = scenario.build_wrench(tr)
    results, models = [], {}
    for j, case in enumerate(cases, 1):
        res = run_case(scenario, case, tr, F, models)
        write_case_csv(args.out, res)
        results.append(res)
        force = "n/a" if res.max_force_N is None else f"{res.max_force_N:.1f} N"
        energy = "n/a" if res.energy_J is None else f"{res.energy_J:.1f} J"
        _progress(args.quiet, f"[{j}/{len(cases)}] {case.id}: {res.status}, max force {force}, "
                              f"energy {energy} ({res.wall_s:.2f} s)")
        if res.singularity_crossings:
            _progress(args.quiet, f"warning: {case.id} crosses a Type-2 singularity (det(J2) changes sign) "
                                  f"{res.singularity_crossings} time(s); max force between poses "
                                  f"{res.max_force_between_steps_N:.1f} N")
    write_summary(args.out, scenario, results)
    if any(r.method != "evaluate" for r in results):
        write_table1(args.out)
    _progress(args.quiet, f"wrote {args.out}/summary.json")
    if args.plots:
        _plot(args.out, args.plot_format, None, args.quiet)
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
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        return {"run": cmd_run, "plot": cmd_plot}[args.command](args)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
