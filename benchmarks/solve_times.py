"""Every IPOPT solve of method ``global`` in results folders, against the median solve.

    python benchmarks/solve_times.py DIR [DIR ...] [--name NAME]

A DIR is a results folder (``run --out``) or a sweep folder (its ``points/*/``). Each
``global`` case's stats list its solves: the stage-1 starts, the segments' starts and
stage 2. The table gives each folder's median and largest solve time and their ratio
(issue 13: no solve above 10 times the median), and the slowest solves with their
IPOPT verdicts and iterations. Written to benchmarks/results/<name>.md and .csv.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import statistics
import sys

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from run import positive, table_name, write_table  # noqa: E402


def summaries(folder: Path) -> list[Path]:
    own = folder / "summary.json"
    return [own] if own.is_file() else sorted(folder.glob("points/*/summary.json"))


def solves(summary: Path):
    """(solve_s, iterations, verdict, point, case, phase) of every IPOPT solve of every global case."""
    point = summary.parent.name
    for c in json.loads(summary.read_text(encoding="utf-8"))["cases"]:
        st = c.get("stats") or {}
        if c.get("method") != "global":
            continue
        for x in st.get("starts", []):
            yield x["solve_s"], x["iterations"], x["ipopt"], point, c["case"], f"stage 1 from {x['start']}"
        for x in (st.get("segments") or {}).get("starts", []):
            yield x["solve_s"], x["iterations"], x["ipopt"], point, c["case"], f"segments from {x['start']}"
        for x in st.get("segment_refine", []) or []:
            if "solve_s" in x:
                yield x["solve_s"], x["iterations"], x["ipopt"], point, c["case"], "refinement pass"
        s2 = st.get("stage2")
        if s2:
            yield s2["solve_s"], s2["iterations"], s2["ipopt"], point, c["case"], "stage 2"
            for x in s2.get("refine", []):
                yield x["solve_s"], x["iterations"], x["ipopt"], point, c["case"], "stage 2 refinement pass"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--name", default="solve_times", type=table_name)
    ap.add_argument("--top", type=positive(int), default=5)
    a = ap.parse_args(argv)
    summary_rows, slow_rows = [], []
    for d in a.dirs:
        if not d.is_dir():
            ap.error(f"{d}: not a folder")
        try:
            rows = sorted((r for s in summaries(d) for r in solves(s)), reverse=True)
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:  # a summary not of a run's
            ap.error(f"{d}: cannot read its summaries ({type(exc).__name__}: {exc})")
        if not rows:
            print(f"{d}: no global solves found", file=sys.stderr)
            continue
        med = statistics.median(r[0] for r in rows)
        summary_rows.append([d.name, len(rows), round(med, 3), round(rows[0][0], 2), round(rows[0][0] / med, 2),
                             sum(r[0] > 10 * med for r in rows)])
        for r in rows[: a.top]:
            slow_rows.append([d.name, round(r[0], 2), round(r[0] / med, 2), r[1], r[2], r[3], r[4], r[5]])
    if not summary_rows:  # nothing to write: the committed tables stay as they are
        print("no global solves in any folder: nothing written", file=sys.stderr)
        return 1
    header = ["folder", "solves", "median_s", "max_s", "max_over_median", "above_10x"]
    write_table(a.name, "IPOPT solves of method global against the median solve", header, summary_rows,
                "Solve times are wall times in the stats (`solve_s`), as measured in the runs that wrote the "
                "folders; the slowest of each folder follow.")
    slow_header = ["folder", "solve_s", "over_median", "iterations", "ipopt", "point", "case", "phase"]
    write_table(f"{a.name}_slowest", "The slowest solves", slow_header, slow_rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
