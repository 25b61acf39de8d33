"""Failure modes through the command line, interrupted and resumed runs, parallel and repeated runs."""

import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT, run_cli, spiral_dict, write_yaml
from prpr_nlp.io.files import read_steps_csv

SCENARIOS = Path(__file__).parent / "scenarios"


def _summary(out):
    return {c["case"]: c for c in json.loads((Path(out) / "summary.json").read_text())["cases"]}


def _no_nan_anywhere(out):
    text = (Path(out) / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    for f in (Path(out) / "cases").glob("*.csv"):
        s = read_steps_csv(f)
        assert all(np.all(np.isfinite(v)) for v in s.values()), f


def test_unreachable_pose_is_a_scenario_error_naming_the_pose(tmp_path):
    out = tmp_path / "out"
    p = run_cli("run", SCENARIOS / "unreachable_pose.yaml", "--out", out)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        "error: trajectory: pose 28 at (0.2650, 0.0000) m is outside the reachable workspace of the 3-PRPR: "
        "leg 1 needs rho_12 in [0.2912, 0.4087] m, stroke [0.01, 0.29] m"]
    assert "Traceback" not in p.stderr and not out.exists()


# scenario file, case, exact status, a phrase of the message, poses kept in the CSV
FAILURES = [
    ("speed_too_low", "ppmp_given", "infeasible at pose 1", "at pose 1 from pose 0; poses 0..0 kept", 1),
    ("speed_too_low", "global_none", "failed: IPOPT Infeasible_Problem_Detected",
     "no feasible, singularity-consistent start", 0),
    ("held_base_unreachable", "evaluate_held", "infeasible at pose 25", "rho12 = 0.007548 m outside stroke", 41),
    ("held_base_unreachable", "ppmp_held", "infeasible at pose 25", "poses 0..24 kept", 25),
    ("budget", "global_none", "budget reached (Maximum_Iterations_Exceeded): best feasible solution kept",
     "best feasible solution kept: IPOPT converged from no start", 41),
    ("budget", "ppmp_given", "budget reached: not converged at 40 poses",
     "the last iterate of each pose is kept", 41),
    ("stage2_budget", "global_none",
     "budget reached (stage 2, Maximum_Iterations_Exceeded): best feasible solution kept",
     "stage 2 (energy, IPOPT Maximum_Iterations_Exceeded after 1 iterations)", 41),
]


@pytest.fixture(scope="module")
def failure_runs(tmp_path_factory):
    runs = {}
    for name in sorted({f[0] for f in FAILURES}):
        out = tmp_path_factory.mktemp(name) / "out"
        p = run_cli("run", SCENARIOS / f"{name}.yaml", "--out", out, "--quiet", "--jobs", "1")
        runs[name] = (p, out)
    return runs


@pytest.mark.parametrize("name,case,status,phrase,rows", FAILURES, ids=[f"{f[0]}-{f[1]}" for f in FAILURES])
def test_failure_modes_have_a_precise_status(failure_runs, name, case, status, phrase, rows):
    p, out = failure_runs[name]
    assert p.returncode == 0 and p.stderr == "", p.stderr
    c = _summary(out)[case]
    assert c["status"] == status
    assert phrase in c["message"]
    assert len(read_steps_csv(out / c["steps_csv"])["k"]) == rows
    assert (c["max_force_N"] is None) == (rows == 0)
    _no_nan_anywhere(out)


def test_budget_solution_kept_is_feasible(failure_runs):
    _, out = failure_runs["budget"]
    s = read_steps_csv(out / "cases" / "global_none.csv")
    rho = np.column_stack([s[f"rho{i}{j}_m"] for j in (1, 2) for i in (1, 2, 3)])
    assert rho.min() >= 0.01 - 1e-6 and rho.max() <= 0.29 + 1e-6
    assert np.abs(np.diff(rho, axis=0) / np.diff(s["t_s"])[:, None]).max() <= 0.15 + 1e-6
    assert len(set(np.sign(s["det_J2"]))) == 1


def _many_cases(tmp_path, n=6):
    d = spiral_dict(41)
    d["cases"] = [{"id": f"c{j}", "method": "ppmp", "initial": "given",
                   "initial_rho1_m": [0.054 + 0.01 * j, 0.202, 0.290]} for j in range(n)]
    # a slower case, so that the signal always finds work unfinished: last with --jobs 1, and with --jobs 2
    # submitted first (runner.submission_order), still running while the others finish one by one
    d["cases"].append({"id": "last", "method": "global", "fixed": ["11", "21"]})
    return write_yaml(tmp_path / "many.yaml", d)


def _interrupt(tmp_path, sig, jobs):
    """Start a run, send ``sig`` once its first case is in summary.json, return (process, out)."""
    scenario, out = _many_cases(tmp_path), tmp_path / f"out_{sig}_{jobs}"
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, "-m", "prpr_nlp", "run", str(scenario), "--out", str(out),
                             "--jobs", str(jobs)], stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    deadline = time.monotonic() + 300
    while not (out / "summary.json").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "the run ended before the first case"
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc, out, err, scenario


@pytest.mark.parametrize("sig,jobs", [(signal.SIGINT, 1), (signal.SIGTERM, 1), (signal.SIGTERM, 2)])
def test_interrupted_run_keeps_finished_cases_and_resumes(tmp_path, sig, jobs):
    proc, out, err, scenario = _interrupt(tmp_path, sig, jobs)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted:" in err
    cases = _summary(out)
    assert list(cases) == [f"c{j}" for j in range(6)] + ["last"]
    finished = [c for c in cases.values() if c["status"] != "interrupted"]
    unfinished = [c for c in cases.values() if c["status"] == "interrupted"]
    assert finished and unfinished
    for c in finished:
        assert c["status"] == "ok" and (out / c["steps_csv"]).is_file()
    for c in unfinished:
        assert c["max_force_N"] is None and c["steps_csv"] == ""
    assert not list(out.glob("**/*.tmp"))
    before = {c["case"]: c["wall_s"] for c in finished}
    p = run_cli("run", scenario, "--resume", out, "--jobs", "1", cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert f"{len(finished)} of 7 cases already done" in p.stderr
    after = _summary(out)
    assert all(c["status"] == "ok" for c in after.values())
    assert {k: after[k]["wall_s"] for k in before} == before  # kept, not rerun
    # the resumed results equal an uninterrupted run's
    ref = tmp_path / "ref"
    assert run_cli("run", scenario, "--out", ref, "--quiet", "--jobs", "1").returncode == 0
    for cid, c in _summary(ref).items():
        assert after[cid]["max_force_N"] == c["max_force_N"] and after[cid]["energy_J"] == c["energy_J"]


def test_resume_refuses_another_scenario(tmp_path):
    d = spiral_dict(41)
    d["cases"] = [{"method": "evaluate", "initial_rho1_m": [0.29, 0.29, 0.29]}]
    out = tmp_path / "out"
    assert run_cli("run", write_yaml(tmp_path / "a.yaml", d), "--out", out, "--quiet").returncode == 0
    d["wrench"]["force_N"] = 50
    p = run_cli("run", write_yaml(tmp_path / "b.yaml", d), "--resume", out)
    assert p.returncode == 2
    assert p.stderr.strip() == (f"error: --resume: the results come from a different scenario: the resolved "
                                f"scenarios differ, got {str(out)!r}")
    p = run_cli("run", write_yaml(tmp_path / "b.yaml", d), "--resume", tmp_path / "nowhere")
    assert p.returncode == 2 and "no readable summary.json" in p.stderr
    assert not (tmp_path / "nowhere").exists()


def _configurations(out):
    """Per case: the CSV's lengths and forces (everything but timings)."""
    res = {}
    for cid, c in _summary(out).items():
        s = read_steps_csv(Path(out) / c["steps_csv"])
        res[cid] = (c["status"], c["max_force_N"], c["energy_J"], c["initial_rho1_m"],
                    np.column_stack([v for k, v in s.items() if k.endswith(("_m", "_N")) or k == "det_J2"]))
    return res


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k][:4] == b[k][:4], k
        np.testing.assert_array_equal(a[k][4], b[k][4])


def test_jobs_and_repeated_runs_give_identical_results_and_the_seed_matters(tmp_path):
    d = spiral_dict(41)
    d["solver"].update(multistart_points=8, local_searches=1, local_evaluations=16)
    d["cases"] = [{"method": "ppmp", "fixed": ["21"]}, {"method": "ppmp-initial-pose"},
                  {"method": "global", "fixed": ["11", "21"]}, {"manipulator": "3-RPR", "method": "evaluate"}]
    scenario = write_yaml(tmp_path / "s.yaml", d)
    runs = {}
    for label, jobs in (("serial", "1"), ("again", "1"), ("parallel", "2")):
        p = run_cli("run", scenario, "--out", tmp_path / label, "--quiet", "--jobs", jobs)
        assert p.returncode == 0, p.stderr
        runs[label] = _configurations(tmp_path / label)
    _same(runs["serial"], runs["again"])
    _same(runs["serial"], runs["parallel"])
    _report_is_written_from_the_summary(tmp_path / "serial")
    d["solver"]["seed"] = 12345
    p = run_cli("run", write_yaml(tmp_path / "s2.yaml", d), "--out", tmp_path / "seeded", "--quiet",
                "--methods", "ppmp", "--jobs", "1")
    assert p.returncode == 0, p.stderr
    other = _configurations(tmp_path / "seeded")
    cid = "ppmp_fixed-21"
    # another seed, other multistart samples (the corners of step 1 may still win)
    sample = lambda out: _summary(out)[cid]["stats"]["step1_best_sample_N"]
    assert sample(tmp_path / "serial") == sample(tmp_path / "again") == sample(tmp_path / "parallel")
    assert sample(tmp_path / "seeded") != sample(tmp_path / "serial")
    assert math.isfinite(other[cid][1])


def _report_is_written_from_the_summary(out):
    cases = _summary(out)
    report = (out / "report.md").read_text()
    assert "[table1.md](table1.md)" in report
    rpr = cases["rpr_evaluate"]
    assert f"The non-redundant 3-RPR needs {rpr['max_force_N']:.1f} N" in report
    best = min((c for c in cases.values() if c["manipulator"] == "3-PRPR" and c["status"] == "ok"
                and not c["singularity_crossings"]), key=lambda c: c["max_force_N"])
    assert f"`{best['case']}` ({best['method']}" in report
    ref = cases["ppmp-initial-pose_fixed-none"]
    assert f"(the method of [16]) gives {ref['max_force_N']:.1f} N" not in report  # no step 1 with nothing held
    if all(c["status"] == "ok" for c in cases.values()):
        assert f"**Every case succeeded** ({len(cases)} cases" in report and "did not succeed" not in report
    else:
        assert "**Cases that did not succeed**" in report and "Every case succeeded" not in report


def test_bad_jobs_is_one_line_and_status_2(tmp_path):
    out = tmp_path / "out"
    p = run_cli("run", ROOT / "configs" / "spiral.yaml", "--out", out, "--jobs", "0")
    assert p.returncode == 2 and p.stderr.strip() == "error: --jobs: must be at least 1, got 0"
    assert not out.exists()


@pytest.mark.parametrize("where,message", [
    ("file", "error: --out: is a file, not a folder, got '{out}'"),
    ("under", "error: --out: lies under a file ({file}), got '{out}'"),
])
def test_out_on_a_file_is_one_line_and_status_2_before_any_solve(tmp_path, where, message):
    file = tmp_path / "afile"
    file.write_text("keep me\n")
    out = file if where == "file" else file / "sub" / "res"
    p = run_cli("run", ROOT / "configs" / "spiral.yaml", "--out", out, "--methods", "evaluate")
    assert p.returncode == 2 and p.stderr.strip() == message.format(out=out, file=file)
    assert file.read_text() == "keep me\n"


def test_a_parallel_run_submits_the_longest_cases_first():
    """LPT: the whole-trajectory NLP, then the PPMP with its step-1 search, then the rest
    (given starts, the original method, evaluations), each group in the scenario's order."""
    import prpr_nlp
    from prpr_nlp.runner import submission_order

    cases = prpr_nlp.load_scenario(ROOT / "configs" / "spiral.yaml").cases
    order = submission_order(cases)
    assert sorted(order) == list(range(len(cases)))
    ranks = [0 if cases[j].method == "global" else
             1 if cases[j].method == "ppmp" and cases[j].initial != "given" else 2 for j in order]
    assert ranks == sorted(ranks) and ranks.count(0) == 8 and ranks.count(1) == 16
    for r in (0, 1, 2):
        group = [j for j, k in zip(order, ranks) if k == r]
        assert group == sorted(group)


def test_a_parallel_run_returns_every_case_in_the_scenarios_order():
    """The cases go to the workers in another order (longest first); the results come back in the scenario's."""
    import prpr_nlp

    d = spiral_dict(41)
    d["cases"] = [{"id": "given", "method": "ppmp", "initial": "given", "initial_rho1_m": [0.054, 0.202, 0.290]},
                  {"id": "evaluate", "method": "evaluate", "fixed": ["11", "21", "31"],
                   "initial_rho1_m": [0.29, 0.29, 0.29]},
                  {"id": "step1", "method": "ppmp", "fixed": ["11", "31"]},
                  {"id": "global", "method": "global", "fixed": ["11", "21", "31"]}]
    sc = prpr_nlp.load_scenario(d)
    parallel, serial = prpr_nlp.run(sc, jobs=2), prpr_nlp.run(sc, jobs=1)
    assert [c.case for c in parallel] == ["given", "evaluate", "step1", "global"]
    assert [c.method for c in parallel] == ["ppmp", "evaluate", "ppmp", "global"]
    for a, b in zip(parallel, serial):
        assert (a.case, a.status, a.max_force_N, a.energy_J) == (b.case, b.status, b.max_force_N, b.energy_J)


def test_an_interrupted_parallel_run_releases_its_pool_before_it_raises():
    """The pool's manager thread has ended when the interruption leaves ``run_cases``: at exit
    ``concurrent.futures`` writes to the pipe that thread closes, without the lock, and a run
    stopped just after its pool started once printed ``OSError: Bad file descriptor`` after its 130."""
    from concurrent.futures.process import _ExecutorManagerThread
    import threading

    import prpr_nlp
    from prpr_nlp.runner import run_cases

    d = spiral_dict(41)
    d["cases"] = [{"id": f"e{k}", "method": "evaluate", "fixed": ["11", "21", "31"],
                   "initial_rho1_m": [0.29, 0.29, 0.29]} for k in range(4)]
    sc = prpr_nlp.load_scenario(d)
    tr = sc.build_trajectory()
    seen = []

    def stop(j, res):
        seen.append(j)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_cases(sc, sc.cases, tr, sc.build_wrench(tr), 2, stop)
    assert len(seen) == 1
    assert not [t for t in threading.enumerate() if isinstance(t, _ExecutorManagerThread) and t.is_alive()]


def test_a_non_ascii_name_is_written_as_utf8_under_an_ascii_locale(tmp_path):
    # the scenario is read as UTF-8 whatever the locale; its name reaches report.md, which was written in the
    # locale's encoding: under LC_ALL=C (no coercion, no UTF-8 mode) a UnicodeEncodeError and a traceback
    scenario = tmp_path / "s.yaml"
    scenario.write_bytes("name: essai-é-ü\ntrajectory: {kind: spiral, poses: 41}\ncases:\n"
                         "  - {method: evaluate, initial_rho1_m: [0.29, 0.29, 0.29]}\n".encode("utf-8"))
    out = tmp_path / "out"
    env = dict(os.environ, MPLBACKEND="Agg", LC_ALL="C", LANG="C", PYTHONUTF8="0", PYTHONCOERCECLOCALE="0")
    p = subprocess.run([sys.executable, "-m", "prpr_nlp", "run", str(scenario), "--out", str(out)],
                       capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    assert "essai-é-ü" in (out / "report.md").read_bytes().decode("utf-8")
    assert json.loads((out / "summary.json").read_bytes().decode("utf-8"))["scenario"]["name"] == "essai-é-ü"
