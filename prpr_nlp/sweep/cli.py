"""``python -m prpr_nlp sweep SWEEP.yaml --out DIR [--scheduler ADDRESS] [--workers N] [--resume] [--quiet]``.

Registered by :mod:`prpr_nlp.cli` (``add_parser``) and dispatched to :func:`cmd_sweep`.
Exit status as for ``run``: 0 done, 2 a bad sweep file, point or option (one line,
nothing written), Dask not installed or the scheduler lost mid-sweep (one line, finished
points kept), 130 interrupted (finished points kept).
"""

from __future__ import annotations

import sys

from .. import interrupt
from ..exceptions import ScenarioError

#: API parameter -> command-line option, for the one-line errors.
_OPTION = {"workers": "--workers", "scheduler": "--scheduler"}


def add_parser(subparsers) -> None:
    s = subparsers.add_parser(
        "sweep", help="run a design sweep (many scenarios) on Dask, locally or on a cluster",
        description="Run every case of every point of a sweep file on Dask's distributed scheduler; write "
                    "DIR/points/<point>/ (ordinary results folders), DIR/sweep.csv, DIR/sweep.md and "
                    "DIR/figures (docs/sweeps.md).")
    s.add_argument("sweep", help="sweep YAML file: base scenario, vary: keys and values")
    s.add_argument("--out", default="sweep", help="sweep folder (default: %(default)s)")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://host:8786 (default: start a local cluster)")
    s.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local cluster (default: the machine's cores)")
    s.add_argument("--resume", action="store_true",
                   help="keep the points already finished in --out by the same sweep, run the others")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")


def cmd_sweep(args) -> int:
    from .engine import SweepInterrupted, sweep

    say = (lambda text: None) if args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    try:
        result = sweep(args.sweep, args.out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                       progress=say)
    except SweepInterrupted as stop:
        say(f"interrupted: {len(stop.result.points)} of {len(stop.result.spec.points)} points written to "
            f"{args.out}/points; rerun with --resume to finish")
        return 130
    except ScenarioError as exc:
        if exc.path in _OPTION:
            raise ScenarioError(_OPTION[exc.path], exc.problem, exc.value) from None
        raise
    interrupt.settle()  # every point is written: a signal from here changes nothing
    say(f"wrote {args.out}/sweep.csv ({len(result.points)} points, "
        f"{sum(len(r.cases) for r in result.points.values())} cases)")
    return 0
