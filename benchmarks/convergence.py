"""Convergence study of method ``global`` (issue 13, section 4): does its optimum still move?

    python benchmarks/convergence.py                     # the three studies, none, 31 and 21-31 held
    python benchmarks/convergence.py --quick             # a smoke run: fewer, smaller points
    python benchmarks/convergence.py --fixed none,11-21  # other DOKR combinations
    python benchmarks/convergence.py --studies poses     # some of the studies only

On the seed scenario (configs/spiral.yaml, ``segment_points: 0``), method ``global`` is solved
while one setting at a time moves away from the base case (801 poses, ``dp_grid_m`` 0.014,
``global_refine`` 2, the defaults):

* ``dp_grid_m``: 0.014, 0.010, 0.007 m (the DP initialiser's cell), at 801 poses;
* ``poses``: 401, 801, 1601, 3201 (the velocity limit per step shrinks with the step: the
  discrete problem tends to the continuous one);
* ``global_refine``: 1, 2, 4 starts refined by IPOPT, at 801 poses.

``solver.lower_bound`` is off: the study compares the optimum itself, and the bound (the
problem without coupling between poses) says nothing about whether it moves; ``--lower-bound``
turns it on. Each case runs in a fresh process, one at a time, and is stopped after
``--case-timeout`` seconds (recorded as such). A case is started only if it could still finish
within ``--budget-min`` at that limit; the cases at the largest number of poses for every
combination but the first come last, so they are the first to be dropped.

Prints the table and writes benchmarks/results/convergence.md and .csv (after every case, so a
stopped run leaves what it measured); the note under the table is computed from the rows.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from run import OUT, machine, positive, table_name  # noqa: E402  (benchmarks/run.py: the results folder, ...)

from prpr_nlp.methods.global_starts import REFINE_WITHIN  # noqa: E402
from prpr_nlp.model.combinations import DOKR_COMBINATIONS, fixed_tag  # noqa: E402

CONFIG = ROOT / "configs" / "spiral.yaml"

#: The base case; each study moves one of its settings.
BASE = {"poses": 801, "dp_grid_m": 0.014, "global_refine": 2}
#: Each study's values, coarse to fine (the finest last).
STUDIES = {"dp_grid_m": (0.014, 0.010, 0.007), "poses": (401, 801, 1601, 3201), "global_refine": (1, 2, 4)}
QUICK_BASE = {"poses": 201, "dp_grid_m": 0.014, "global_refine": 2}
QUICK_STUDIES = {"dp_grid_m": (0.014, 0.010), "poses": (101, 201), "global_refine": (1, 2)}
DEFAULT_FIXED = "none,31,21-31"
QUICK_FIXED = "none"

#: A relative change of the min-max optimum between the finest two settings below this counts as settled.
SETTLED = 1e-3

HEADER = ["study", "value", "fixed", "status", "stage1_N", "max_N", "between_steps_N", "energy_J", "lower_bound_N",
          "dp_N", "stage1_from", "solves", "stage1_iterations", "stage2_iterations", "wall_s", "dp_s", "init_s",
          "build_s", "stage1_s", "stage2_s", "checks_s"]
COL = {name: j for j, name in enumerate(HEADER)}


# ---------------------------------------------------------------- one case, in its own process

def run_case(poses: int, grid: float, refine: int, fixed: tuple, lower: bool) -> dict:
    """Solve one case with method global; its figures and phase times as a flat dict."""
    import prpr_nlp

    sc = prpr_nlp.load_scenario(CONFIG, trajectory={"poses": poses},
                                solver={"dp_grid_m": grid, "global_refine": refine, "segment_points": 0,
                                        "segment_refine": 0, "lower_bound": lower})
    res = prpr_nlp.solve(sc, "global", list(fixed))
    st = res.stats
    dp = st.get("dp_N") or {}
    return {
        "status": res.status, "stage1_N": st.get("stage1_N"), "max_N": res.max_force_N,
        "between_steps_N": res.max_force_between_steps_N, "energy_J": res.energy_J,
        "lower_bound_N": st.get("lower_bound_N"), "dp_N": min(dp.values()) if dp else None,
        "stage1_from": st.get("stage1_from", ""), "solves": len(st.get("starts", [])),
        "stage1_iterations": sum(x["iterations"] for x in st.get("starts", [])),
        "stage2_iterations": st.get("stage2", {}).get("iterations"), "wall_s": res.wall_s,
        "dp_s": st.get("dp_s"), "init_s": st.get("initialiser_s"), "build_s": st.get("build_s"),
        "stage1_s": st.get("stage1_solve_s"), "stage2_s": st.get("stage2", {}).get("solve_s"),
        "checks_s": st.get("checks_s"),
    }


def spawn_case(key: tuple, lower: bool, timeout: float) -> dict:
    """:func:`run_case` in a fresh process (its own session, so that a stop ends its children too)."""
    poses, grid, refine, fixed = key
    cmd = [sys.executable, str(Path(__file__).resolve()), "_case", json.dumps([poses, grid, refine, list(fixed),
                                                                             lower])]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the case's own process group, by its id
        proc.communicate()
        return {"status": f"stopped after {timeout:.0f} s (case limit)", "wall_s": time.perf_counter() - t0}
    if proc.returncode:
        last = (err.strip().splitlines() or ["no output"])[-1]
        return {"status": f"error (exit {proc.returncode}): {last}", "wall_s": time.perf_counter() - t0}
    return json.loads(out.strip().splitlines()[-1])


# ---------------------------------------------------------------- the plan and the table

def parse_fixed(text: str) -> list[tuple]:
    tags = {fixed_tag(f): f for f in DOKR_COMBINATIONS}
    out = []
    for tag in filter(None, (t.strip() for t in text.split(","))):
        if tag not in tags:
            raise SystemExit(f"--fixed: unknown combination {tag!r} (one of {', '.join(tags)})")
        out.append(tags[tag])
    return out


def plan(base: dict, studies: dict, fixed: list[tuple]) -> tuple[list, list]:
    """The study rows (study, value, fixed, case key) and the distinct cases in the order they run.

    A case shared by several studies (the base case) runs once. The cases at the largest number
    of poses for every combination but the first come last, so a short budget drops them first."""
    rows = []
    for study, values in studies.items():
        for f in fixed:
            for v in values:
                s = {**base, study: v}
                rows.append((study, v, f, (s["poses"], s["dp_grid_m"], s["global_refine"], f)))
    cases = list(dict.fromkeys(r[3] for r in rows))
    top = max(studies.get("poses", (base["poses"],)))
    late = lambda k: k[0] == top and k[3] != fixed[0]
    return rows, [k for k in cases if not late(k)] + [k for k in cases if late(k)]


def table_rows(rows: list, results: dict) -> list[list]:
    out = []
    for study, v, f, key in rows:
        r = results.get(key, {"status": "not run"})
        out.append([study, v, fixed_tag(f)] + [r.get(h) for h in HEADER[3:]])
    return out


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _series_text(study: str, values: tuple, series: list[list], moves: list) -> str:
    """One combination of one study: its optimum per setting, and how far it moves between the finest two."""
    tag = series[0][2]
    val = lambda r, h: r[COL[h]]
    measured = [r for r in series if _num(val(r, "stage1_N"))]
    seq = ", ".join(f"{r[1]}: {val(r, 'stage1_N'):.2f}" if r in measured else f"{r[1]}: {val(r, 'status')}"
                    for r in series)
    text = f"`{tag}` ({seq} N)"
    last_two = [r for r in measured if r[1] in values[-2:]]
    if len(last_two) == 2:
        a, b = last_two
        d = val(b, "stage1_N") - val(a, "stage1_N")
        rel = d / val(a, "stage1_N")
        moves.append((abs(rel), study, tag, d, rel))
        text += (f": the finest two move it by {d:+.2f} N ({100 * rel:+.2f} %), "
                 f"{'settled' if abs(rel) <= SETTLED else 'still moving'}")
        if _num(val(a, "max_N")) and _num(val(b, "max_N")):
            text += f"; max_N {val(b, 'max_N') - val(a, 'max_N'):+.2f} N"
        if _num(val(a, "energy_J")) and _num(val(b, "energy_J")) and val(a, "energy_J"):
            text += f", energy {100 * (val(b, 'energy_J') / val(a, 'energy_J') - 1):+.1f} %"
    else:
        text += ": the finest two not both measured"
    steps = [math.copysign(1, d) for a, b in zip(measured, measured[1:])
             if abs(d := val(b, "stage1_N") - val(a, "stage1_N")) > SETTLED * val(a, "stage1_N")]
    if len(set(steps)) > 1:  # it goes up and down as the setting is refined: the local optimum changes
        best = min(measured, key=lambda r: val(r, "stage1_N"))
        text += f"; not monotone, the lowest at {best[1]}"
    grid = [str(r[1]) for r in measured if str(val(r, "stage1_from")).startswith("dp")]
    if grid:
        text += "; the DP grid path itself kept (IPOPT found nothing better) at " + ", ".join(grid)
    bad = [f"{r[1]} ({val(r, 'status')})" for r in series if val(r, "status") != "ok"]
    if bad:
        text += "; not ok: " + ", ".join(bad)
    if study == "poses":
        gaps = [f"{r[1]}: {val(r, 'between_steps_N') - val(r, 'max_N'):+.1f}" for r in measured
                if _num(val(r, "between_steps_N")) and _num(val(r, "max_N"))]
        if gaps:
            text += "; between_steps_N - max_N (N) " + ", ".join(gaps)
    return text


def note(rows: list[list], studies: dict, base: dict, info: dict) -> str:
    """What the table shows, from its rows: per study and combination, how far the min-max optimum
    (``stage1_N``) moves between successive settings and between the finest two."""
    lines, verdicts, all_moves = [], [], []
    for study, values in studies.items():
        moves, parts = [], []
        for tag in dict.fromkeys(r[2] for r in rows if r[0] == study):
            parts.append(_series_text(study, values, [r for r in rows if r[0] == study and r[2] == tag], moves))
        line = f"* `{study}` (the finest two: {values[-2]} to {values[-1]}): " + "; ".join(parts) + "."
        if study == "global_refine":
            solves = [r[COL["solves"]] for r in rows if r[0] == study and _num(r[COL["solves"]])]
            if solves and max(solves) < max(values):
                line += (f" The setting never binds above {max(solves)}: at most {max(solves)} IPOPT stage-1 "
                         f"solve(s) per case (a further start is tried only if its own force is within "
                         f"{REFINE_WITHIN} times the best start's and below every verified solution).")
        lines.append(line)
        all_moves += moves
        still = sum(m[0] > SETTLED for m in moves)
        verdicts.append(f"`{study}` {len(moves) - still} of {len(moves)} settled")
    head = ("Does the optimum still move? The min-max optimum is `stage1_N` (stage 1, before stage 2's "
            f"`force_slack`; `max_N` is after stage 2). Between the finest two settings of a study, a combination "
            f"counts as settled if it moves by at most {100 * SETTLED:.1f} %: " + ", ".join(verdicts))
    if all_moves:
        big = max(all_moves)
        head += f"; the largest move is `{big[1]}`, `{big[2]}` held: {big[3]:+.2f} N ({100 * big[4]:+.2f} %)"
    head += "."
    stopped = [f"{r[0]} {r[1]} `{r[2]}`" for r in rows if str(r[COL["status"]]).startswith("stopped")]
    base_txt = ", ".join(f"{k} {v}" for k, v in base.items())
    tail = [f"Base case: {base_txt} (the rows with these values are one run, shown in each study); "
            "`solver.segment_points: 0`, `solver.segment_refine: 0` (the poses only, the paper's problem) and "
            "`solver.lower_bound: "
            f"{str(info['lower']).lower()}`"
            + ("" if info["lower"] else " (not needed here: the study compares the optimum itself, so "
               "`lower_bound_N` is empty)") + ". "
            f"Each case in a fresh process, one at a time, at most {info['timeout']:.0f} s per case ("
            + (("stopped: " + ", ".join(stopped)) if stopped else "no case reached it") + "); "
            f"{info['run']} cases run, whole run {info['wall_s'] / 60:.1f} min (1-min load {info['load0']:.1f} at "
            f"the start, {info['load1']:.1f} at the end; the machine is shared, so times vary with its load). "
            "Times: `wall_s` the case, `dp_s` the DP (inside `init_s`, the DP and the PPMP starts), `build_s` the "
            "NLPs' construction, `stage1_s` every stage-1 IPOPT solve, `stage2_s` the energy stage. `dp_N`: the "
            "best DP grid path's own max force. `stage1_from`: the candidate kept (`dp+`: the grid path itself, "
            "`ipopt[dp+]`: IPOPT's solution from it). `solves`: the IPOPT stage-1 solves made."]
    if info["skipped"]:
        tail.append(f"Not run for lack of time (budget {info['budget']:.0f} min): " + ", ".join(info["skipped"]) + ".")
    return "\n".join([head, ""] + lines + [""] + tail)


def write(name: str, title: str, rows: list[list], text: str, started: str, show: bool) -> None:
    """The layout of benchmarks/run.py's ``write_table``, with forces and energies to 0.01 (its four
    significant digits would hide the changes this study measures); the CSV keeps every digit."""
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / f"{name}.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(HEADER)
        w.writerows([["" if v is None else v for v in r] for r in rows])

    def fmt(h, v):
        if v is None:
            return "-"
        if isinstance(v, float) and h.endswith(("_N", "_J")):
            return f"{v:.2f}"
        if isinstance(v, float) and h.endswith("_s"):
            return f"{v:.1f}"
        return str(v)

    md = [f"# {title}", "", f"Measured {machine()}, started {started}.", "", "| " + " | ".join(HEADER) + " |",
          "|" + "---|" * len(HEADER)] + ["| " + " | ".join(fmt(h, v) for h, v in zip(HEADER, r)) + " |" for r in rows]
    md += ["", text]
    out = "\n".join(md) + "\n"
    (OUT / f"{name}.md").write_text(out, encoding="utf-8")
    if show:
        print(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("command", nargs="?", default="study", choices=["study", "_case"], help=argparse.SUPPRESS)
    p.add_argument("args", nargs="*", help=argparse.SUPPRESS)
    p.add_argument("--fixed", default=None, help=f"DOKR combinations, comma-separated (default: {DEFAULT_FIXED}; "
                                                 f"--quick: {QUICK_FIXED})")
    p.add_argument("--quick", action="store_true", help="two values per study at 101 to 201 poses (a smoke run)")
    p.add_argument("--studies", default=",".join(STUDIES), help="comma-separated (default: %(default)s)")
    p.add_argument("--lower-bound", action="store_true", help="compute the lower bound too (default: off)")
    p.add_argument("--case-timeout", type=positive(float), default=600.0,
                   help="seconds per case (default: %(default)s)")
    p.add_argument("--budget-min", type=positive(float), default=75.0, help="whole-run budget (default: %(default)s)")
    p.add_argument("--name", default=None, type=table_name,
                   help="results file name (default: convergence, convergence-quick)")
    args = p.parse_args(argv)
    if args.command == "_case" and len(args.args) != 1:
        p.error("_case: one argument, the case's JSON")
    if args.command == "_case":
        poses, grid, refine, fixed, lower = json.loads(args.args[0])
        print(json.dumps(run_case(poses, grid, refine, tuple(fixed), lower)))
        return 0
    base, studies = (QUICK_BASE, QUICK_STUDIES) if args.quick else (BASE, STUDIES)
    wanted = [s.strip() for s in args.studies.split(",") if s.strip()]
    for s in wanted:
        if s not in studies:
            raise SystemExit(f"--studies: unknown study {s!r} (one of {', '.join(studies)})")
    studies = {s: studies[s] for s in wanted}
    fixed = parse_fixed(args.fixed or (QUICK_FIXED if args.quick else DEFAULT_FIXED))
    if not fixed or not studies:  # "--fixed ," wrote empty tables over the committed ones
        p.error("--fixed and --studies: at least one combination and one study")
    name = args.name or ("convergence-quick" if args.quick else "convergence")
    title = "Convergence of method global: DP grid, poses, refined starts (configs/spiral.yaml)"
    rows, cases = plan(base, studies, fixed)
    started = f"{datetime.datetime.now(datetime.timezone.utc):%H:%M} UTC"
    load0, t0 = os.getloadavg()[0], time.perf_counter()
    results, skipped = {}, []
    info = lambda: {"lower": args.lower_bound, "timeout": args.case_timeout, "budget": args.budget_min,
                    "run": len(results), "wall_s": time.perf_counter() - t0, "load0": load0,
                    "load1": os.getloadavg()[0], "skipped": skipped}
    for j, key in enumerate(cases):
        label = f"poses {key[0]}, dp_grid_m {key[1]}, global_refine {key[2]}, {fixed_tag(key[3])} held"
        if time.perf_counter() - t0 + args.case_timeout > 60 * args.budget_min:
            skipped.append(label)
            print(f"[{j + 1}/{len(cases)}] {label}: skipped (budget)", file=sys.stderr, flush=True)
            continue
        results[key] = r = spawn_case(key, args.lower_bound, args.case_timeout)
        print(f"[{j + 1}/{len(cases)}] {label}: {r['status']}, stage1 {r.get('stage1_N')}, max {r.get('max_N')}, "
              f"{r['wall_s']:.1f} s (elapsed {(time.perf_counter() - t0) / 60:.1f} min)", file=sys.stderr, flush=True)
        table = table_rows(rows, results)
        write(name, title, table, note(table, studies, base, info()), started, show=False)
    table = table_rows(rows, results)
    write(name, title, table, note(table, studies, base, info()), started, show=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
