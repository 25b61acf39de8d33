"""Benchmark suite: prints a table and writes benchmarks/results/<suite>.md and .csv.

    python benchmarks/run.py step2      # one 801-pose PPMP step-2 pass per combination
    python benchmarks/run.py table1     # the whole seed run, --jobs 1 and 2; per-case table (methods.md)
    python benchmarks/run.py global     # method global per DOKR combination
    python benchmarks/run.py formulations  # condensed versus lifted, warm and cold starts
    python benchmarks/run.py scaling    # build/solve time and peak memory against the number of poses
    python benchmarks/run.py case_scaling  # the whole global case (every phase) against the poses (about 15 min)
    python benchmarks/run.py all

Figures are medians over repeated runs, with min and max. Results are measured on
the machine that runs this script; benchmarks/results/reference.md keeps one
committed table with the date and machine it came from.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
from pathlib import Path
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from prpr_nlp.io import scenario as S  # noqa: E402
from prpr_nlp.methods import ppmp  # noqa: E402
from prpr_nlp.methods.ppmp_ipopt import Step2Ipopt  # noqa: E402
from prpr_nlp.model import Model  # noqa: E402
from prpr_nlp.model.combinations import DOKR_COMBINATIONS, fixed_tag  # noqa: E402
from prpr_nlp.reporting.paper import TABLE1  # noqa: E402

OUT = ROOT / "benchmarks" / "results"


def machine() -> str:
    return (f"{datetime.date.today().isoformat()}, {platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}")


def positive(kind):
    """An argparse type: a number of ``kind`` (int or float) above 0 (``--repeats 0`` became the default)."""
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {'an integer' if kind is int else 'a number'}, "
                                             f"got {text!r}") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"must be above 0, got {text!r}")
        return v
    return parse


def table_name(text: str) -> str:
    """An argparse type: a table's file name in benchmarks/results (``--name ../../x`` wrote outside it)."""
    if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", text):
        raise argparse.ArgumentTypeError(f"must be a file name of letters, digits and _ . - (no folder), got {text!r}")
    return text


def write_table(name: str, title: str, header: list[str], rows: list[list], note: str = "") -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / f"{name}.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)
    md = [f"# {title}", "", f"Measured {machine()}.", "", "| " + " | ".join(header) + " |",
          "|" + "---|" * len(header)] + ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    if note:
        md += ["", note]
    text = "\n".join(md) + "\n"
    (OUT / f"{name}.md").write_text(text, encoding="utf-8")
    print(text)


def _seed():
    sc = S.load(ROOT / "configs" / "spiral.yaml")
    tr = sc.build_trajectory()
    return sc, tr, sc.build_wrench(tr), Model(sc.manipulator.geometry)


def _median_min_max(xs):
    return statistics.median(xs), min(xs), max(xs)


def bench_step2(repeats: int) -> None:
    """One 801-pose step-2 pass from Table 1's printed start of each combination."""
    sc, tr, F, model = _seed()
    starts = {tuple(f): s for _, f, s, *_ in TABLE1[1:-1]}
    rows = []
    for fixed in DOKR_COMBINATIONS:
        t0 = time.perf_counter()
        solver = ppmp.Step2(model, fixed, ppmp.step_settings(sc), compile_after=None)  # the VM, however many runs
        build = time.perf_counter() - t0
        solver.run(tr, F, starts[fixed])  # first call allocates the mapped pass
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            rho1, feas, conv, iters, _ = solver.run(tr, F, starts[fixed])
            times.append(time.perf_counter() - t0)
        # the same step compiled to C (prpr_nlp.model.native; once a library is cached, this loads it)
        t0 = time.perf_counter()
        compiled = solver.compile()
        compile_s = time.perf_counter() - t0
        first = solver.run(tr, F, starts[fixed])
        fast = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            solver.run(tr, F, starts[fixed])
            fast.append(time.perf_counter() - t0)
        same = all(np.array_equal(a, b) for a, b in zip(first[:4], (rho1, feas, conv, iters)))
        ref = Step2Ipopt(model, fixed, ppmp.step_settings(sc))
        t0 = time.perf_counter()
        rho_ref = ref.run(tr, F, starts[fixed])[0]
        t_ipopt = time.perf_counter() - t0
        med, lo, hi = _median_min_max(times)
        rows.append([fixed_tag(fixed), build, med, lo, hi, compiled, compile_s, statistics.median(fast), same,
                     int(iters.sum()), int((~conv).sum()), t_ipopt, t_ipopt / med, float(np.abs(rho1 - rho_ref).max())])
    write_table("step2", "PPMP step 2: one 801-pose pass",
                ["fixed", "build_s", "pass_median_s", "pass_min_s", "pass_max_s", "compiled", "compile_s",
                 "compiled_pass_median_s", "bit_identical", "newton_iterations", "unconverged_poses", "ipopt_loop_s",
                 "speed-up", "max_diff_vs_ipopt_m"], rows,
                f"Median of {repeats} passes from the printed start of each row, in CasADi's virtual machine "
                "(`pass_*`) and compiled to C (`compiled_pass_median_s`; `compile_s` makes or loads the library, "
                "`bit_identical` compares the two passes' every output); `ipopt_loop_s` is the same pass "
                "with an IPOPT nlpsol per pose in a Python loop (one run).")


def _case_row(runs, j) -> list:
    """Case ``j`` of serial runs of the same scenario: its figures (the same in every run)
    and its times, the median over the runs with the wall time's min and max."""
    c, st = runs[-1][j], runs[-1][j]["stats"]
    iters = (sum(x["iterations"] for x in st["starts"]) if "starts" in st else st.get("iterations", 0))
    times = lambda f: statistics.median(f(r[j]["stats"]) for r in runs)
    build = times(lambda st: st.get("build_s", 0.0))
    solve = times(lambda st: st.get("final_solve_s", st.get("step1_wall_s", 0.0) + st.get("step2_wall_s", 0.0)))
    return [c["case"], c["method"], fixed_tag(c["fixed"]), c["status"], c["max_force_N"],
            c["max_force_between_steps_N"], c["energy_J"], c["singularity_crossings"], build, solve, iters,
            *_median_min_max([r[j]["wall_s"] for r in runs])]


def bench_table1(repeats: int) -> None:
    """The whole seed scenario from the command line: wall time with --jobs 1 and 2, and per case every figure."""
    rows, serial = [], None
    first = {}
    for methods in ("ppmp,ppmp-initial-pose,evaluate,global",):
        for jobs in ("1", "2"):
            walls, runs = [], []
            for _ in range(repeats):
                with tempfile.TemporaryDirectory() as tmp:
                    t0 = time.perf_counter()
                    subprocess.run([sys.executable, "-m", "prpr_nlp", "run", str(ROOT / "configs" / "spiral.yaml"),
                                    "--out", tmp, "--methods", methods, "--quiet", "--jobs", jobs], check=True,
                                   cwd=ROOT)
                    walls.append(time.perf_counter() - t0)
                    runs.append(json.loads((Path(tmp) / "summary.json").read_text(encoding="utf-8"))["cases"])
            cases = runs[-1]
            serial = serial or runs  # per-case times from the --jobs 1 runs: no other case shares the cores
            key = lambda r: [(c["case"], c["max_force_N"], c["energy_J"], c["initial_rho1_m"]) for c in r]
            first.setdefault(methods, key(runs[0]))
            same = all(key(r) == first[methods] for r in runs)  # across repeats and across --jobs
            med, lo, hi = _median_min_max(walls)
            step1 = sum(c["stats"].get("step1_wall_s", 0.0) for c in cases)
            glob = sum(c["wall_s"] for c in cases if c["method"] == "global")
            rows.append([methods, jobs, len(cases), med, lo, hi, step1, glob, same])
    write_table("table1", "The whole Table 1 run (configs/spiral.yaml)",
                ["methods", "jobs", "cases", "wall_median_s", "wall_min_s", "wall_max_s", "step1_total_s",
                 "global_total_s", "identical_to_first_run"], rows,
                f"Whole process, {repeats} run(s) each; includes step 1 for the eight combinations, with and "
                "without the singularity guard, and the printed starts. `global_total_s`: the eight global cases' "
                "own wall times (initialiser, build, solves, stage 2).")
    write_table("methods", "Per method and DOKR combination (configs/spiral.yaml, every case)",
                ["case", "method", "fixed", "status", "max_N", "between_steps_N", "energy_J", "crossings",
                 "build_s", "solve_s", "iterations", "wall_median_s", "wall_min_s", "wall_max_s"],
                [_case_row(serial, j) for j in range(len(serial[-1]))],
                f"The --jobs 1 runs above ({repeats}): forces, energies and iterations are the same in each; times "
                "are medians. `solve_s`: global, the stage-1 IPOPT solve kept; ppmp, step 1 plus the "
                "final step-2 pass. `iterations`: global, IPOPT's stage-1 iterations; ppmp, Newton iterations "
                "of the final pass.")


def _global_case(sc, fixed):
    from prpr_nlp.io.scenario import CaseSpec

    return CaseSpec(f"global_fixed-{fixed_tag(fixed)}", "3-PRPR", "global", tuple(fixed), "optimise", None)


def _global_settings() -> dict:
    """Solver overrides for the global suite, from ``PRPR_BENCH_SOLVER`` (``key=value,...``),
    e.g. ``segment_refine=0`` for the poses-only problem (the default refines at the segments' peaks)."""
    out = {}
    for item in filter(None, os.environ.get("PRPR_BENCH_SOLVER", "").split(",")):
        k, v = item.split("=")
        out[k] = yaml.safe_load(v)
    return out


CASE_SCALING_HEADER = ["poses", "status", "max_N", "between_steps_N", "energy_J", "lower_bound_N", "init_s",
                       "build_s", "stage1_s", "stage2_s", "bound_s", "bound_wait_s", "checks_s", "stage1_iterations",
                       "stage2_iterations", "stage2_s_per_iteration", "wall_median_s", "wall_min_s", "wall_max_s",
                       "peak_rss_MiB"]
#: the phases of a case, from its stats, in the order of CASE_SCALING_HEADER
CASE_PHASES = ("init_s", "build_s", "stage1_s", "stage2_s", "bound_s", "bound_wait_s", "checks_s")


def _stage2_s(st) -> float:
    """Stage 2's IPOPT time: its solve and its refinement's passes."""
    s2 = st.get("stage2") or {}
    return s2.get("solve_s", 0.0) + sum(x["solve_s"] for x in s2.get("refine", []))


def _stage2_iterations(st) -> int:
    """Stage 2's IPOPT iterations: its solve's and its refinement passes'."""
    s2 = st.get("stage2") or {}
    return (s2.get("iterations") or 0) + sum(x["iterations"] for x in s2.get("refine", []))


def _phases(st) -> list[float]:
    bound = st.get("lower_bound") or {}  # the grid search, and the certificate after it
    return [st.get("initialiser_s", 0.0), st.get("build_s", 0.0), st.get("stage1_solve_s", 0.0),
            _stage2_s(st),
            bound.get("s", 0.0) + (bound.get("certified") or {}).get("s", 0.0),
            (bound.get("process") or {}).get("wait_s", 0.0), st.get("checks_s", 0.0)]


def _closed(st) -> str:
    """Whether the certificate closed for every sign ("" without one)."""
    signs = ((st.get("lower_bound") or {}).get("certified") or {}).get("signs")
    return "" if not signs else ("yes" if all(v["closed"] for v in signs.values()) else "no")


def bench_global(repeats: int) -> None:
    """Method global per combination (``--jobs 1`` conditions: one case at a time in this
    process): every phase's time, the forces at and between the poses, the lower bound."""
    from prpr_nlp.runner import run_case  # as the command line runs it: in the canonical frame, checked

    sc, tr, F, model = _seed()
    over = _global_settings()
    if over:
        import dataclasses

        sc = dataclasses.replace(sc, solver={**sc.solver, **over})
    rows = []
    for fixed in DOKR_COMBINATIONS:
        case = _global_case(sc, fixed)
        walls, cpus, phases, res = [], [], [], None
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            res = run_case(sc, case, tr, F)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            st = res.stats
            phases.append(_phases(st))
        st = res.stats
        med, lo, hi = _median_min_max(walls)
        ph = [statistics.median(p[q] for p in phases) for q in range(len(CASE_PHASES))]
        where = (st.get("lower_bound") or {}).get("process", {}).get("ran", "")
        rows.append([fixed_tag(fixed), res.status, res.max_force_N, res.max_force_between_steps_N, res.energy_J,
                     res.singularity_crossings, st.get("lower_bound_N"), st.get("gap"), _closed(st),
                     st.get("relaxation_point_N"), st.get("segment_points", 0), where, *ph,
                     sum(x["iterations"] for x in st.get("starts", [])), _stage2_iterations(st),
                     med, lo, hi, statistics.median(cpus)])
    note = (f"{repeats} run(s) per combination, one at a time in one process (--jobs 1 conditions); medians. "
            "Phases: `init_s` the DP and the PPMP starts, `build_s` symbolic construction and nlpsol creation "
            "(refinement rebuilds included), `stage1_s` every stage-1 IPOPT solve (refinement included), "
            "`stage2_s` the stage-2 solve (its refinement passes included), `bound_s` the uncoupled lower bound "
            "(the grid search and the certificate), in the process `bound_in` names (`child`: beside the refinement "
            "and stage 2, `bound_wait_s` the time the case then waited for it at its end; `case`: in the case, at "
            "its end), `checks_s` the checks through the model. "
            "`lower_bound_N`: the certificate's proved "
            "bound, `closed` whether it closed within its budget (else proved but lower), `point_N` the grid "
            "search's value of a point of the relaxation (`relaxation_point_N`, not a bound). "
            "`points`: interior segment points in the final NLP. `cpu_s`: this process's CPU time, a child's not "
            "counted (the machine is shared: wall time depends on the load).")
    if over:
        note += f" Solver overrides: {over}."
    write_table("global", "Method global: the whole-trajectory NLP per combination",
                ["fixed", "status", "max_N", "between_steps_N", "energy_J", "crossings", "lower_bound_N", "gap",
                 "closed", "point_N", "points", "bound_in", "init_s", "build_s", "stage1_s", "stage2_s", "bound_s",
                 "bound_wait_s", "checks_s",
                 "stage1_iterations",
                 "stage2_iterations", "wall_median_s", "wall_min_s", "wall_max_s", "cpu_s"], rows, note)


#: Wall-time budget of one solve in the formulations suite: cold starts can run for many minutes.
FORMULATION_WALL_S = 60.0


def bench_formulations(repeats: int) -> None:
    """Condensed versus lifted, none fixed: from the DP start (warm) and from poor starts (cold)."""
    from prpr_nlp.evaluation.metrics import max_force, pose_table, singularity_crossings
    from prpr_nlp.methods.dp_initialiser import dp_paths, within_speed_limit
    from prpr_nlp.methods.whole_trajectory import WholeTrajectoryNLP

    sc, tr, F, model = _seed()
    man, s = sc.manipulator, sc.solver
    dp = dp_paths(model, tr, F, (), man.stroke_m, man.max_speed_m_s, s["dp_grid_m"], s["guard_margin"], 2,
                  s["max_leg_swing_deg"])
    sign, (dp_rho, _) = min(dp.items(), key=lambda kv: kv[1][1])
    dp_rho = within_speed_limit(dp_rho, tr.dt, man.max_speed_m_s, ())
    starts = {"dp (warm)": (dp_rho, True), "constant 0.15 m (cold)": (np.full((tr.n_poses, 3), 0.15), False),
              "constant 0.25 m (cold)": (np.full((tr.n_poses, 3), 0.25), False)}
    rows = []
    for form in ("condensed", "lifted"):
        t0 = time.perf_counter()
        nlp = WholeTrajectoryNLP(model, (), tr, F, man.stroke_m, man.max_speed_m_s, s["guard_margin"], form, "none",
                                 {"ipopt.max_iter": 3000, "ipopt.max_wall_time": FORMULATION_WALL_S},
                                 s["max_leg_swing_deg"])
        nlp.solver(True), nlp.solver(False)
        build = time.perf_counter() - t0
        for label, (rho0, warm) in starts.items():
            times = []
            for _ in range(repeats):
                r, t, st = nlp.solve(rho0, sign, warm=warm)
                times.append(st["solve_s"])
            steps = pose_table(model, tr, F, r)
            med, lo, hi = _median_min_max(times)
            rows.append([form, label, nlp.n_w, nlp.n_g, build, st["return_status"], st["iterations"], med, lo, hi,
                         max_force(steps), singularity_crossings(steps["det_J2"])])
    write_table("formulations", "Condensed versus lifted (none fixed, stage 1)",
                ["formulation", "start", "variables", "constraints", "build_s", "ipopt", "iterations",
                 "solve_median_s", "solve_min_s", "solve_max_s", "max_N", "crossings"], rows,
                f"{repeats} solve(s) each, at most {FORMULATION_WALL_S:.0f} s and 3,000 iterations per solve; the "
                "sign of det(J2) is the DP's best. Warm: IPOPT's warm-start options from the DP path; cold: "
                "IPOPT's defaults from a constant start.")


SCALING_POSES = (101, 201, 401, 801, 1601, 3201)


def _scale_one(method: str, poses: int, repeats: int) -> dict:
    """One measurement, run in a fresh process so that its peak memory is its own."""
    import resource

    from prpr_nlp.methods.dp_initialiser import dp_paths, within_speed_limit
    from prpr_nlp.methods.whole_trajectory import WholeTrajectoryNLP

    raw = yaml.safe_load((ROOT / "configs" / "spiral.yaml").read_text(encoding="utf-8"))
    raw["trajectory"]["poses"] = poses
    sc = S.from_dict(raw)
    tr = sc.build_trajectory()
    F, model = sc.build_wrench(tr), Model(sc.manipulator.geometry)
    man, s = sc.manipulator, sc.solver
    out = {"poses": poses}
    if method == "ppmp":  # a step-2 pass from the printed "none" start (step 1 is repeated passes of it)
        t0 = time.perf_counter()
        solver = ppmp.Step2(model, (), ppmp.step_settings(sc))
        solver.run(tr, F, TABLE1[1][2])
        out["build_s"] = time.perf_counter() - t0
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            _, feas, conv, iters, _ = solver.run(tr, F, TABLE1[1][2])
            times.append(time.perf_counter() - t0)
        out.update(solve_s=statistics.median(times), iterations=int(iters.sum()), status="ok" if feas.all() else
                   "infeasible")
    else:  # global, none fixed: the DP initialiser, then one warm stage-1 IPOPT solve from its best path
        t0 = time.perf_counter()
        dp = dp_paths(model, tr, F, (), man.stroke_m, man.max_speed_m_s, s["dp_grid_m"], s["guard_margin"], 2,
                      s["max_leg_swing_deg"])
        out["initialiser_s"] = time.perf_counter() - t0
        sign, (rho, _) = min(dp.items(), key=lambda kv: kv[1][1])
        rho = within_speed_limit(rho, tr.dt, man.max_speed_m_s, ())
        t0 = time.perf_counter()
        nlp = WholeTrajectoryNLP(model, (), tr, F, man.stroke_m, man.max_speed_m_s, s["guard_margin"],
                                 s["formulation"], "none", {"ipopt.max_iter": 3000, "ipopt.max_wall_time": 1800.0},
                                 s["max_leg_swing_deg"])
        nlp.solver(True)
        out["build_s"] = time.perf_counter() - t0
        times = []
        for _ in range(repeats):
            _, t, st = nlp.solve(rho, sign, warm=True)
            times.append(st["solve_s"])
        out.update(solve_s=statistics.median(times), iterations=st["iterations"], status=st["return_status"],
                   max_N=t, variables=nlp.n_w, constraints=nlp.n_g)
    out["peak_rss_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


SCALING_HEADER = ["method", "poses", "initialiser_s", "build_s", "solve_s", "iterations", "s_per_iteration",
                  "peak_rss_MiB", "status"]


def bench_scaling(repeats: int, poses=SCALING_POSES) -> None:
    """Build and solve time and peak memory of ppmp (a step-2 pass) and global against the poses."""
    rows = []
    for method in ("ppmp", "global"):
        for n in poses:
            p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "_scale_one", method, str(n),
                                "--repeats", str(repeats)], capture_output=True, text=True, cwd=ROOT, check=True)
            r = json.loads(p.stdout.strip().splitlines()[-1])
            rows.append([method, n, r.get("initialiser_s", 0.0), r["build_s"], r["solve_s"], r["iterations"],
                         r["solve_s"] / max(r["iterations"], 1), r["peak_rss_MiB"], r["status"]])
            print(rows[-1], file=sys.stderr, flush=True)
    scaling_table(rows, repeats)


def _exponent(rows, key) -> float:
    """Least-squares slope of log(key) against log(poses)."""
    j = SCALING_HEADER.index(key)
    x, y = zip(*[(r[1], r[j]) for r in rows if r[j] > 0])
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def scaling_table(rows, repeats) -> None:
    """The scaling table and its fitted exponents, said in words where growth is not about linear."""
    fits, verdicts = [], []
    for method in ("ppmp", "global"):
        mine = [r for r in rows if r[0] == method]
        keys = ["build_s", "solve_s", "iterations", "s_per_iteration", "peak_rss_MiB"]
        keys += ["initialiser_s"] if method == "global" else []
        e = {k: _exponent(mine, k) for k in keys}
        fits.append(f"`{method}`: " + ", ".join(f"{k} N^{v:.2f}" for k, v in e.items()))
        if e["solve_s"] > 1.2:
            verdicts.append(f"`{method}` solve time grows faster than linearly (N^{e['solve_s']:.2f}): iterations "
                            f"grow as N^{e['iterations']:.2f} and the time per iteration as "
                            f"N^{e['s_per_iteration']:.2f}.")
        else:
            verdicts.append(f"`{method}` solve time grows about linearly or slower (N^{e['solve_s']:.2f}).")
    write_table("scaling", "Scaling with the number of poses (the seed spiral, none fixed)", SCALING_HEADER, rows,
                f"Each row a fresh process; solve time the median of {repeats} run(s). `ppmp`: one step-2 pass from "
                "the printed start (step 1 is repeated passes); `global`: the DP initialiser, then one warm stage-1 "
                "IPOPT solve from its best path. Fitted growth exponents (least squares on log-log): "
                + "; ".join(fits) + ". " + " ".join(verdicts))


def _case_one(poses: int, repeats: int) -> dict:
    """The whole ``global`` case with nothing held on the seed spiral at ``poses`` poses, every
    default setting, ``repeats`` times in this (fresh) process: what a user's run costs."""
    import resource

    from prpr_nlp.runner import run_case  # as the command line runs it: in the canonical frame, checked

    raw = yaml.safe_load((ROOT / "configs" / "spiral.yaml").read_text(encoding="utf-8"))
    raw["trajectory"]["poses"] = poses
    sc = S.from_dict(raw)
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    case = _global_case(sc, ())
    walls, phases, runs = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = run_case(sc, case, tr, F)
        walls.append(time.perf_counter() - t0)
        phases.append(_phases(res.stats))
        runs.append((res.status, res.max_force_N, res.energy_J))
    st = res.stats
    it2 = _stage2_iterations(st)
    ph = [statistics.median(p[q] for p in phases) for q in range(len(CASE_PHASES))]
    return {"poses": poses, "status": res.status, "max_N": res.max_force_N,
            "between_steps_N": res.max_force_between_steps_N, "energy_J": res.energy_J,
            "lower_bound_N": st.get("lower_bound_N"), **dict(zip(CASE_PHASES, ph)),
            "stage1_iterations": sum(x["iterations"] for x in st.get("starts", [])), "stage2_iterations": it2,
            "stage2_s_per_iteration": ph[3] / max(it2, 1), "wall_median_s": statistics.median(walls),
            "wall_min_s": min(walls), "wall_max_s": max(walls),
            "peak_rss_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "same_every_run": len(set(runs)) == 1}


def bench_case_scaling(repeats: int, poses=SCALING_POSES) -> None:
    """The whole ``global`` case (nothing held, defaults) against the number of poses, every
    phase, each size in its own process: the growth of what a user waits for, not only of the
    solve (issue 13, section 2)."""
    rows = []
    for n in poses:
        p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "_case_one", str(n),
                            "--repeats", str(repeats)], capture_output=True, text=True, cwd=ROOT, check=True)
        r = json.loads(p.stdout.strip().splitlines()[-1])
        rows.append([r[k] for k in CASE_SCALING_HEADER] + [r["same_every_run"]])
        print(rows[-1], file=sys.stderr, flush=True)
    case_scaling_table(rows, repeats)


def case_scaling_table(rows, repeats) -> None:
    header = CASE_SCALING_HEADER + ["same_every_run"]
    fit = lambda key: float(np.polyfit(np.log([r[0] for r in rows]),
                                       np.log([max(r[header.index(key)], 1e-9) for r in rows]), 1)[0])
    keys = ["wall_median_s", *CASE_PHASES, "stage2_iterations", "stage2_s_per_iteration", "peak_rss_MiB"]
    write_table("case_scaling", "The whole global case against the number of poses (seed spiral, none fixed)",
                header, rows,
                f"Each row a fresh process running the case {repeats} time(s), every default setting; times are "
                "medians, `same_every_run` whether status, force and energy were the same in every run. The "
                "trajectory is the seed spiral sampled at that many poses (the velocity limit per step shrinks "
                "with the step). Fitted growth exponents (least squares on log-log, all rows): "
                + ", ".join(f"{k} N^{fit(k):.2f}" for k in keys) + ".")


def bench_sweep(repeats: int) -> None:
    """Sweeps on Dask against ``run --jobs`` for the same cases (benchmarks/sweep.py)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import sweep as sweep_bench

    sweep_bench.main(["--repeats", str(repeats)])


SUITES = {"step2": bench_step2, "table1": bench_table1, "global": bench_global, "formulations": bench_formulations,
          "scaling": bench_scaling, "case_scaling": bench_case_scaling, "sweep": bench_sweep}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("suite", choices=[*SUITES, "all", "_scale_one", "_case_one", "_scaling_table"])
    p.add_argument("args", nargs="*", help=argparse.SUPPRESS)
    p.add_argument("--repeats", type=positive(int), default=None,
                   help="runs per figure (default: 11 for step2, 3 else)")
    args = p.parse_args(argv)
    if args.suite == "_scale_one":  # internal: one scaling measurement in its own process
        print(json.dumps(_scale_one(args.args[0], int(args.args[1]), args.repeats or 1)))
        return 0
    if args.suite == "_case_one":  # internal: one whole case in its own process
        print(json.dumps(_case_one(int(args.args[0]), args.repeats or 1)))
        return 0
    if args.suite == "_scaling_table":  # internal: the table again from benchmarks/results/scaling.csv
        with open(OUT / "scaling.csv", newline="", encoding="utf-8") as fh:
            body = list(csv.reader(fh))[1:]
        rows = [[r[0], int(r[1]), *map(float, r[2:5]), int(r[5]), *map(float, r[6:8]), r[8]] for r in body]
        scaling_table(rows, args.repeats or 1)
        return 0
    for name in SUITES if args.suite == "all" else [args.suite]:
        SUITES[name](args.repeats or (11 if name == "step2" else 3))
    return 0


if __name__ == "__main__":
    sys.exit(main())
