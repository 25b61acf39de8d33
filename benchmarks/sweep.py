"""Sweep benchmark (issue 14): prints a table and writes benchmarks/results/sweep.md and .csv.

    python benchmarks/sweep.py [--sweep configs/sweep_quick.yaml] [--repeats 1]

For a fixed sweep (default: configs/sweep_quick.yaml, 3 points x 4 cases at 101 poses):

* the wall time of ``prpr_nlp.sweep`` on a local Dask cluster of 1 and 2 worker processes
  (cluster start and shutdown included);
* the wall time of the same cases through ``prpr_nlp.run(point scenario, jobs=N)``, point after
  point, as one would without sweeps; the overhead of Dask is the ratio of the two (target: within 10 %).

Every timing is also checked for equal results: the sweep's points against the runs'.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import os
from pathlib import Path
import platform
import statistics
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from run import positive  # noqa: E402  (benchmarks/run.py: a positive number's argparse type)

import prpr_nlp  # noqa: E402
from prpr_nlp.exceptions import ScenarioError  # noqa: E402
from prpr_nlp.sweep.spec import load_sweep  # noqa: E402

OUT = ROOT / "benchmarks" / "results"


def machine() -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.machine()}, "
            f"{os.cpu_count()} cores (1-min load {load:.1f} at the start), Python {platform.python_version()}")


def time_sweep(path, workers: int) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = prpr_nlp.sweep(path, Path(tmp) / "out", workers=workers)
        wall = time.perf_counter() - t0
        numbers = {(pid, c.case): (c.max_force_N, c.energy_J, c.status) for pid, r in res.points.items() for c in r}
        cases = sum(c.wall_s for r in res.points.values() for c in r)
    return wall, cases, numbers


def time_runs(path, jobs: int) -> tuple[float, dict]:
    spec = load_sweep(path)
    t0 = time.perf_counter()
    numbers, cases = {}, 0.0
    for p in spec.points:
        for c in prpr_nlp.run(p.scenario, jobs=jobs):
            numbers[(p.id, c.case)] = (c.max_force_N, c.energy_J, c.status)
            cases += c.wall_s
    return time.perf_counter() - t0, cases, numbers


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default=str(ROOT / "configs" / "sweep_quick.yaml"))
    ap.add_argument("--repeats", type=positive(int), default=1)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default: %(default)s)")
    args = ap.parse_args(argv)
    try:
        counts = [positive(int)(x) for x in args.workers.split(",")]
    except argparse.ArgumentTypeError as exc:
        ap.error(f"--workers: {exc}")
    try:
        spec = load_sweep(args.sweep)
    except ScenarioError as exc:
        ap.error(f"--sweep: {exc}")
    n_cases = sum(len(p.scenario.cases) for p in spec.points)
    header = ["workers / jobs", "sweep (Dask) s", "run --jobs s", "Dask overhead %", "sweep: sum of case walls s",
              "run: sum of case walls s", "same numbers"]
    rows = []
    started = machine()
    for n in counts:
        dask_t, run_t, dask_c, run_c, same = [], [], [], [], True
        for _ in range(args.repeats):  # interleaved, so that a change of the machine's load hits both
            t, c, a = time_sweep(args.sweep, n)
            dask_t.append(t)
            dask_c.append(c)
            t, c, b = time_runs(args.sweep, n)
            run_t.append(t)
            run_c.append(c)
            same &= a == b
        d, r = statistics.median(dask_t), statistics.median(run_t)
        rows.append([n, round(d, 1), round(r, 1), round(100 * (d / r - 1), 1), round(statistics.median(dask_c), 1),
                     round(statistics.median(run_c), 1), "yes" if same else "NO"])
        print(" | ".join(map(str, rows[-1])), flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / "sweep.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    md = [f"# Sweeps on Dask against run --jobs: {Path(args.sweep).name}", "",
          f"Measured {started}; median of {args.repeats} run(s) each.", "",
          f"The sweep: {len(spec.points)} points x {n_cases // len(spec.points)} cases = {n_cases} cases "
          f"({spec.points[0].scenario.trajectory['poses']} poses). `sweep (Dask)`: `prpr_nlp.sweep(..., "
          "workers=N)` on a local cluster of N worker processes, cluster start and shutdown included. "
          "`run --jobs`: `prpr_nlp.run(point scenario, jobs=N)` for each point in turn (a pool of N "
          "processes per point). Overhead: sweep / run - 1 (target: within 10 %). The sums of the cases' own "
          "wall times tell a per-case cost (a slower worker) from a fixed one (cluster start, figures). "
          "`same numbers`: every case's max force, energy and status equal.", "",
          "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    end_load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    md += ["", f"1-min load average {end_load:.1f} at the end. With 2 workers the sweep spreads every point's "
               "cases over both workers at once, while `run --jobs 2` runs the points one after another, each "
               "pool idle once its point has one case left: a negative overhead is that, not a faster solver "
               "(the sums of the cases' own wall times show it). On a loaded machine single timings vary by tens "
               "of percent from one run to the next; take `--repeats 3` on a quiet one.", ""]
    (OUT / "sweep.md").write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
