"""Issue 15: a careless or hostile user. Each test reproduces one numbered defect of the
issue through the command line (or the API) and checks the documented behaviour
(docs/results.md): one line and exit 2, an honest status, or exit 130 with the
finished cases kept."""

import json
import os
from pathlib import Path
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT, SIGNAL_WHILE_SPAWNING, run_cli, spiral_dict, write_yaml
import prpr_nlp
from prpr_nlp import api, cli
from prpr_nlp.evaluation.metrics import energy, max_force
from prpr_nlp.io.files import read_steps_csv

EVALUATE = [{"method": "evaluate", "initial_rho1_m": [0.29, 0.29, 0.29]}]
GIVEN = {"method": "ppmp", "initial": "given", "initial_rho1_m": [0.054, 0.202, 0.290]}
CASE_CSV = "cases/evaluate_fixed-11-21-31.csv"


def _summary(out):
    return json.loads((Path(out) / "summary.json").read_text())


def _one_line(p, code=2):
    lines = p.stderr.strip().splitlines()
    assert p.returncode == code, p.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in p.stderr, p.stderr
    return lines[0]


def assert_folder_matches_summary(out):
    """Every file of the folder belongs to its summary, and every entry matches its CSV."""
    out = Path(out)
    doc = _summary(out)
    entries = doc["cases"]
    referenced = {e["steps_csv"] for e in entries if e["steps_csv"]}
    on_disk = {f"cases/{p.name}" for p in (out / "cases").iterdir()} if (out / "cases").is_dir() else set()
    assert on_disk == referenced, (on_disk, referenced)
    allowed = {"summary.json", "summary.csv", "table1.md", "report.md", "cases", "figures"}
    assert {p.name for p in out.iterdir()} <= allowed, sorted(p.name for p in out.iterdir())
    for e in entries:
        if e["status"] == "interrupted":
            assert e["steps_csv"] == "" and e["max_force_N"] is None
            continue
        s = read_steps_csv(out / e["steps_csv"])
        n = len(s["k"])
        assert (e["max_force_N"] is None) == (n == 0), e["case"]
        if n:
            assert e["max_force_N"] == pytest.approx(max_force(s), rel=1e-12), e["case"]
            assert e["energy_J"] == pytest.approx(energy(s), rel=1e-12, abs=1e-12), e["case"]
    return doc


def _evaluate_run(tmp_path, name="out", poses=41, **kw):
    scenario = write_yaml(tmp_path / f"{name}.yaml", spiral_dict(poses, cases=EVALUATE, **kw))
    out = tmp_path / name
    p = run_cli("run", scenario, "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr
    return scenario, out


# --- 1, 11, 23: interrupts wherever they land -----------------------------------------

def _catches(pid: int, sig) -> bool | None:
    """Whether process ``pid`` has a handler of its own for ``sig`` (Linux's /proc; None elsewhere)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    caught = next((line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), None)
    return None if caught is None else bool(int(caught, 16) >> (int(sig) - 1) & 1)


def _signal_after(args, delay, sig=signal.SIGINT, cwd=ROOT, after_handlers=False):
    """``python -m prpr_nlp ARGS``, sent ``sig`` ``delay`` seconds after it starts or, with ``after_handlers``,
    after ``__main__`` put its handlers in place (its SIGTERM handler: Python's own start sets none), which
    must be before CasADi is loaded (Linux: its libraries not yet mapped)."""
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, "-m", "prpr_nlp", *map(str, args)], stderr=subprocess.PIPE,
                            text=True, cwd=cwd, env=env)
    deadline = time.monotonic() + 60
    while after_handlers and _catches(proc.pid, signal.SIGTERM) is False and proc.poll() is None:
        assert time.monotonic() < deadline, "the command never set its handlers"
        time.sleep(0.001)
    if after_handlers and _catches(proc.pid, signal.SIGTERM):
        maps = Path(f"/proc/{proc.pid}/maps").read_text()
        assert "libcasadi" not in maps, "CasADi was loaded before the command's signal handlers were in place"
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=180)
    return proc.returncode, err


def _first_case_s(args) -> float:
    """Seconds from the start of ``python -m prpr_nlp ARGS`` to its first case's progress line (then stopped)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "prpr_nlp", *map(str, args)], stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=dict(os.environ, MPLBACKEND="Agg"))
    try:
        for line in proc.stderr:
            if line.startswith("[1/"):
                return time.perf_counter() - t0
        raise AssertionError("no progress line")
    finally:
        proc.kill()
        proc.communicate()


@pytest.mark.parametrize("where", ["global-stage2", "ppmp-ipopt", "ppmp-newton-pass"])
def test_interrupt_inside_ipopt_stops_the_run(tmp_path, where):
    """Issue 15 #1: CasADi turns a Ctrl-C inside IPOPT into a verdict; the run must stop anyway
    (and inside a CasADi function call, as in a PPMP pass, into a RuntimeError)."""
    d = spiral_dict(101)
    if where == "global-stage2":
        d["cases"] = [{"method": "global", "fixed": ["11"]}, {"method": "ppmp", "fixed": "all-combinations"}]
        delay = None  # three quarters of the way through the global case, timed on this machine (stage 2)
    elif where == "ppmp-newton-pass":
        d["cases"] = [{"method": "ppmp", "fixed": "all-combinations"}]
        delay = 4.0
    else:
        d["solver"]["step2"] = "ipopt"
        d["cases"] = [{"method": "ppmp", "fixed": "all-combinations"}]
        delay = 5.0
    out = tmp_path / "out"
    args = ["run", write_yaml(tmp_path / "s.yaml", d), "--out", out, "--jobs", "1"]
    if delay is None:  # a fixed 9 s once came after the whole run (3.2 s for the global case): timed here
        delay = 0.75 * _first_case_s([*args[:3], tmp_path / "timing", *args[4:]])
    code, err = _signal_after(args, delay)
    assert code == 130, err
    assert "Traceback" not in err and "interrupted:" in err
    doc = assert_folder_matches_summary(out)
    statuses = [c["status"] for c in doc["cases"]]
    assert "interrupted" in statuses
    assert not any("NonIpopt" in s or "Exception" in s for s in statuses), statuses
    assert all(s in ("ok", "interrupted") or s.startswith("budget") for s in statuses), statuses


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_as_the_command_ends_changes_nothing(tmp_path, sig):
    """A signal sent once the run has said it wrote its summary lands at the command's end or in
    the interpreter's shutdown: the status stays 0 and the folder complete (it was killed: -2)."""
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=EVALUATE))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "prpr_nlp", "run", str(scenario), "--out", str(out)],
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=dict(os.environ, MPLBACKEND="Agg"))
    for line in proc.stderr:
        if line.startswith("wrote "):
            proc.send_signal(sig)
            break
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 0, (proc.returncode, err)
    doc = assert_folder_matches_summary(out)
    assert all(c["status"] == "ok" for c in doc["cases"])


@pytest.mark.parametrize("command", ["run", "run --plots"])
def test_a_signal_just_after_the_command_returns_changes_nothing(tmp_path, monkeypatch, command):
    """The CI failure of fd07374, made certain: SIGINT delivered as the command returns (here, at the
    return of cmd_run or of _draw) gave 130 'interrupted' for a finished run; the status stays 0."""
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=EVALUATE))
    last = (cli._draw if "--plots" in command else cli.cmd_run).__code__

    def at_return(frame, event, arg):
        if event == "return" and frame.f_code is last:
            sys.setprofile(None)
            os.kill(os.getpid(), signal.SIGINT)

    say = cli._say

    def say_then_watch(quiet, text):
        say(quiet, text)
        if text.startswith("wrote "):
            sys.setprofile(at_return)

    monkeypatch.setattr(cli, "_say", say_then_watch)
    try:
        code = cli.main([*command.split(), str(scenario), "--out", str(tmp_path / "out"), "--quiet"])
    finally:
        sys.setprofile(None)
    assert code == 0
    assert all(c["status"] == "ok" for c in assert_folder_matches_summary(tmp_path / "out")["cases"])


def _api_scenario(n_cases=3):
    d = spiral_dict(41)
    d["cases"] = [dict(GIVEN, id=f"c{j}") for j in range(n_cases)]
    return prpr_nlp.load_scenario(d)


def test_sigterm_after_every_case_finished_ends_normally(tmp_path):
    """Issue 15 #23: a SIGTERM once every case is done must not turn a finished run into an interrupted one."""
    sc = _api_scenario(2)
    out = tmp_path / "out"

    def progress(res, count):
        if res is not None and count[0] == count[1]:
            os.kill(os.getpid(), signal.SIGTERM)

    result = prpr_nlp.run(sc, out=out, progress=progress)
    assert not result.interrupted and all(c.ok for c in result.cases)
    assert (out / "report.md").is_file() and (out / "table1.md").is_file()
    assert_folder_matches_summary(out)


def test_second_signal_while_the_interruption_is_written(tmp_path, monkeypatch):
    """Issue 15 #11: a second Ctrl-C while the run records the first one changes nothing."""
    sc = _api_scenario(3)
    out = tmp_path / "out"
    real = api.write_summary
    calls = []

    def write_summary(*a, **kw):
        calls.append(1)
        if len(calls) >= 2:  # the first case written; now every write is hit by another signal
            os.kill(os.getpid(), signal.SIGINT)
        return real(*a, **kw)

    monkeypatch.setattr(api, "write_summary", write_summary)
    with pytest.raises(api.RunInterrupted) as stop:
        prpr_nlp.run(sc, out=out)
    statuses = [c.status for c in stop.value.result.cases]
    assert statuses[0] == "ok" and "interrupted" in statuses
    assert_folder_matches_summary(out)


def test_second_signal_while_the_command_line_reports_the_first(tmp_path, monkeypatch, capsys):
    """Issue 15 #11: a second Ctrl-C while the interruption is reported: still exit 130, no traceback."""
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=[dict(GIVEN, id=f"c{j}") for j in range(3)]))
    real_say = cli._say

    def progress_line(quiet):
        def report(res, count):
            if res is not None and count[0] == 1:
                os.kill(os.getpid(), signal.SIGINT)
        return report

    def say(quiet, text):
        if text.startswith("interrupted:"):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)
        real_say(quiet, text)

    monkeypatch.setattr(cli, "_progress_line", progress_line)
    monkeypatch.setattr(cli, "_say", say)
    assert cli.main(["run", str(scenario), "--out", str(tmp_path / "out"), "--jobs", "1"]) == 130
    err = capsys.readouterr().err
    assert "interrupted: 1 of 3 cases" in err and "Traceback" not in err
    assert_folder_matches_summary(tmp_path / "out")


def test_interrupt_while_drawing_the_figures(tmp_path, monkeypatch, capsys):
    """Issue 15 #11: Ctrl-C during --plots: exit 130, no traceback, no half set of figures, report.md kept."""
    _, out = _evaluate_run(tmp_path)
    import prpr_nlp.reporting.plots as plots

    real = plots.plot_results

    def plot_results(out_dir, **kw):
        fig = Path(out_dir) / "figures"
        fig.mkdir(exist_ok=True)
        (fig / "workspace.png").write_bytes(b"half")
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1)
        return real(out_dir, **kw)

    monkeypatch.setattr(plots, "plot_results", plot_results)
    assert cli.main(["plot", str(out)]) == 130
    err = capsys.readouterr().err
    assert "interrupted while drawing the figures" in err and "Traceback" not in err
    assert not (out / "figures").exists()
    assert "figures/" not in (out / "report.md").read_text()
    assert_folder_matches_summary(out)


def test_interrupt_before_the_run_starts_is_130(tmp_path, monkeypatch, capsys):
    """A signal while the scenario is still being read: exit 130, one line, nothing written."""
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=EVALUATE))

    def load_scenario(*a, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1)
        raise AssertionError("not reached")

    monkeypatch.setattr(api, "load_scenario", load_scenario)
    assert cli.main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 130
    assert "Traceback" not in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# --- 2, 3, 5, 9: what a resume keeps --------------------------------------------------

def _csv_run(tmp_path, rows):
    csv = tmp_path / "w.csv"
    csv.write_text("x_m,y_m\n" + "".join(f"{-0.02 + 0.04 * i / (rows - 1)!r},0.0\n" for i in range(rows)))
    d = spiral_dict(cases=EVALUATE)
    d["trajectory"] = {"kind": "csv", "path": "w.csv", "speed_m_s": 0.005, "phi_deg": 30}
    scenario = write_yaml(tmp_path / "csv.yaml", d)
    return scenario, csv


def test_resume_refuses_a_changed_waypoint_file(tmp_path):
    """Issue 15 #2: the resolved scenario's input files are hashed; a changed CSV is refused."""
    scenario, csv = _csv_run(tmp_path, 41)
    out = tmp_path / "out"
    assert run_cli("run", scenario, "--out", out, "--quiet").returncode == 0
    assert _summary(out)["inputs"]["trajectory.path"].startswith("sha256:")
    assert run_cli("run", scenario, "--resume", out, "--quiet").returncode == 0  # unchanged: kept
    _csv_run(tmp_path, 61)
    line = _one_line(run_cli("run", scenario, "--resume", out))
    assert "trajectory.path changed" in line
    assert len(read_steps_csv(out / CASE_CSV)["k"]) == 41


def test_resume_with_methods_keeps_the_other_methods_cases(tmp_path):
    """Issue 15 #3: --resume DIR --methods evaluate must not drop the finished ppmp cases."""
    d = spiral_dict(41, cases=EVALUATE + [dict(GIVEN, id="given")])
    scenario = write_yaml(tmp_path / "s.yaml", d)
    out = tmp_path / "out"
    assert run_cli("run", scenario, "--out", out, "--quiet").returncode == 0
    before = {c["case"]: c for c in _summary(out)["cases"]}
    p = run_cli("run", scenario, "--resume", out, "--methods", "evaluate")
    assert p.returncode == 0, p.stderr
    after = {c["case"]: c for c in assert_folder_matches_summary(out)["cases"]}
    assert list(after) == list(before)
    assert after["given"] == before["given"]


def test_resume_keeps_a_finished_global_case(tmp_path):
    """A global case's CSV holds the rounded inputs of its canonical frame (model/frame.py); --resume
    checks it against those, made again by the same function, and keeps it. Before, its times and
    forces were checked against the scenario's own, differed by 1e-10 and 5e-7, and every finished
    global case (the dearest kind) ran again. Turned by 37 degrees, so that the frame rotates too."""
    d = spiral_dict(41, cases=[{"method": "global", "fixed": ["11", "21", "31"]}])
    d["manipulator"]["leg_angles_deg"] = [127.0, 247.0, 7.0]
    d["solver"]["lower_bound"] = False
    scenario = write_yaml(tmp_path / "s.yaml", d)
    out = tmp_path / "out"
    assert run_cli("run", scenario, "--out", out, "--quiet").returncode == 0
    (before,) = _summary(out)["cases"]
    assert before["status"] == "ok", before["status"]
    p = run_cli("run", scenario, "--resume", out)
    assert p.returncode == 0, p.stderr
    assert "1 of 1 cases already done" in p.stderr, p.stderr
    (after,) = assert_folder_matches_summary(out)["cases"]
    assert after == before  # kept as it was: the same wall_s, not run again


@pytest.mark.parametrize("mutation", ["header-only", "truncated", "edited", "deleted", "empty", "ragged"])
def test_resume_reverifies_kept_cases_against_their_csv(tmp_path, mutation):
    """Issue 15 #5 and #9: a kept case's CSV must bear out its summary entry, else the case runs again."""
    scenario, out = _evaluate_run(tmp_path)
    f = out / CASE_CSV
    lines = f.read_text().splitlines(keepends=True)
    if mutation == "header-only":
        f.write_text(lines[0])
    elif mutation == "truncated":
        f.write_text("".join(lines[:20]) + lines[20][:10])
    elif mutation == "edited":
        cells = lines[5].split(",")
        cells[16] = repr(float(cells[16]) + 1.0)  # a force
        lines[5] = ",".join(cells)
        f.write_text("".join(lines))
    elif mutation == "deleted":
        f.unlink()
    elif mutation == "empty":
        f.write_text("")
    else:
        f.write_text("".join(lines[:3]) + "1,2\n" + "".join(lines[4:]))
    p = run_cli("run", scenario, "--resume", out)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    assert "already done" not in p.stderr  # rerun, not kept
    doc = assert_folder_matches_summary(out)
    assert doc["cases"][0]["status"] == "ok" and len(read_steps_csv(f)["k"]) == 41


@pytest.mark.parametrize("mutation,code", [("list", 2), ("no-energy", 0), ("truncated-json", 2),
                                           ("string-force", 0), ("entry-not-a-dict", 0)])
def test_resume_on_a_corrupted_summary(tmp_path, mutation, code):
    """Issue 15 #9: a corrupted summary.json is one line and exit 2, or its bad entries run again."""
    scenario, out = _evaluate_run(tmp_path)
    f = out / "summary.json"
    doc = json.loads(f.read_text())
    if mutation == "list":
        f.write_text("[]")
    elif mutation == "no-energy":
        del doc["cases"][0]["energy_J"]
        f.write_text(json.dumps(doc))
    elif mutation == "truncated-json":
        f.write_text(f.read_text()[:100])
    elif mutation == "string-force":
        doc["cases"][0]["max_force_N"] = "387"
        f.write_text(json.dumps(doc))
    else:
        doc["cases"][0] = 7
        f.write_text(json.dumps(doc))
    p = run_cli("run", scenario, "--resume", out)
    if code == 2:
        _one_line(p)
    else:
        assert p.returncode == 0 and "already done" not in p.stderr, p.stderr
        assert_folder_matches_summary(out)


# --- 4, 10, 21: the output folder -----------------------------------------------------

def test_a_folder_of_another_scenario_is_refused_unless_force(tmp_path):
    """Issue 15 #4: a second scenario into the same folder must not mix with the first's results."""
    d = spiral_dict(41, cases=[dict(GIVEN, id="given")])
    first = write_yaml(tmp_path / "first.yaml", d)
    out = tmp_path / "out"
    assert run_cli("run", first, "--out", out, "--quiet").returncode == 0
    assert (out / "table1.md").is_file()
    second = write_yaml(tmp_path / "second.yaml", spiral_dict(41, cases=EVALUATE))
    line = _one_line(run_cli("run", second, "--out", out))
    assert "holds the results of another run" in line and "--force" in line
    assert (out / "cases" / "given.csv").is_file()  # untouched
    p = run_cli("run", second, "--out", out, "--force", "--quiet")
    assert p.returncode == 0, p.stderr
    assert not (out / "cases" / "given.csv").exists() and not (out / "table1.md").exists()
    assert "table1.md" not in (out / "report.md").read_text()
    assert_folder_matches_summary(out)


def test_rerun_of_the_same_scenario_leaves_no_stale_file(tmp_path):
    scenario, out = _evaluate_run(tmp_path)
    (out / "figures").mkdir()
    (out / "figures" / "old.png").write_bytes(b"x")
    (out / "cases" / "gone.csv").write_text("k\n")
    p = run_cli("run", scenario, "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr
    assert not (out / "figures").exists() and not (out / "cases" / "gone.csv").exists()
    assert_folder_matches_summary(out)


def test_a_folder_with_other_files_is_refused(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes\n")
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=EVALUATE))
    line = _one_line(run_cli("run", scenario, "--out", out))
    assert "not results" in line
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_a_folder_in_use_is_refused(tmp_path):
    """Issue 15 #4: two runs at once into one folder: the second refuses, one line, exit 2."""
    from prpr_nlp.io.folder import LOCK_NAME
    from prpr_nlp.io.output_folder import FolderLock

    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=EVALUATE))
    out = tmp_path / "out"
    lock = FolderLock(out, "out").acquire()
    try:
        line = _one_line(run_cli("run", scenario, "--out", out))
        assert "in use by another run" in line
        assert [p.name for p in out.iterdir()] == [LOCK_NAME]
    finally:
        lock.release()
    assert run_cli("run", scenario, "--out", out, "--quiet").returncode == 0
    assert not (out / LOCK_NAME).exists()


@pytest.mark.parametrize("problem", ["cases-a-file", "summary-a-folder", "proc", "read-only-cases"])
def test_folder_problems_are_found_before_any_solve(tmp_path, problem):
    """Issue 15 #10."""
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=EVALUATE))
    out = tmp_path / "out"
    if problem == "cases-a-file":
        out.mkdir()
        (out / "cases").write_text("x")
    elif problem == "summary-a-folder":
        (out / "summary.json").mkdir(parents=True)
    elif problem == "proc":
        out = Path("/proc/xyz")
    else:
        if os.geteuid() == 0:
            pytest.skip("root writes into a read-only folder")
        _, out = _evaluate_run(tmp_path)
        (out / "cases").chmod(0o500)
    t0 = time.monotonic()
    line = _one_line(run_cli("run", scenario, "--out", out))
    assert "--out:" in line and time.monotonic() - t0 < 30
    if problem == "proc":
        assert not out.exists()


@pytest.mark.parametrize("args,phrase", [
    (["--out", ""], "--out: must name a folder"),
    (["--resume", "{out}", "--out", "{other}"], "--out: does not go with --resume"),
    (["--resume", "{out}", "--force"], "--force: does not go with --resume"),
])
def test_out_options_that_cannot_be_honoured(tmp_path, args, phrase):
    """Issue 15 #21."""
    scenario, out = _evaluate_run(tmp_path)
    args = [a.format(out=out, other=tmp_path / "other") for a in args]
    line = _one_line(run_cli("run", scenario, *args, cwd=tmp_path))
    assert phrase in line
    assert not (tmp_path / "other").exists() and not (tmp_path / "cases").exists()


# --- 6, 7, 20: honest statuses ---------------------------------------------------------

def test_guard_margin_not_met_is_not_ok(tmp_path):
    """Issue 15 #6: a singularity guard that misses solver.guard_margin says so in the status."""
    d = spiral_dict(41, cases=[dict(GIVEN, id="guarded", singularity_guard=True), dict(GIVEN, id="plain")])
    d["solver"]["guard_margin"] = 1.0
    out = tmp_path / "out"
    p = run_cli("run", write_yaml(tmp_path / "s.yaml", d), "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr
    cases = {c["case"]: c for c in assert_folder_matches_summary(out)["cases"]}
    assert cases["guarded"]["status"].startswith("infeasible at pose")
    assert "guard_margin" in cases["guarded"]["message"]
    assert cases["plain"]["status"] == "ok"


def test_global_at_two_poses_is_one_line(tmp_path):
    """Issue 15 #7."""
    d = spiral_dict(cases=[{"method": "global", "fixed": ["11", "21"]}])
    d["trajectory"].update(poses=2, beta_end_deg=10)
    line = _one_line(run_cli("run", write_yaml(tmp_path / "s.yaml", d), "--out", tmp_path / "out", "--jobs", "2"))
    assert line.startswith("error: cases[0].method: global needs at least 3 poses")


def test_a_method_that_raises_gives_an_honest_status(monkeypatch):
    """Issue 15 #7 (the class): a defect inside a method is the case's status, not the end of the run."""
    from prpr_nlp import runner

    real = runner.registry.method

    def broken(*a):
        raise TypeError("only 0-dimensional arrays can be converted to Python scalars")

    monkeypatch.setattr(runner.registry, "method", lambda name: broken if name == "ppmp" else real(name))
    d = spiral_dict(41, cases=EVALUATE + [dict(GIVEN, id="given")])
    result = prpr_nlp.run(prpr_nlp.load_scenario(d))
    assert result.cases[0].ok
    assert result.cases[1].status == "failed: TypeError in method ppmp"
    assert "0-dimensional" in result.cases[1].message


def test_zero_length_leg_says_so():
    """Issue 15 #20: rho_12 = 0 makes det(J2) NaN, not 'det(J2) = 0 exactly'."""
    from prpr_nlp.model import Model

    sc = prpr_nlp.load_scenario(spiral_dict(41, cases=EVALUATE))
    model = Model(sc.manipulator.geometry)
    ev = model.evaluate(np.zeros((1, 2)), np.radians([30.0]), np.full((1, 3), 0.15), np.zeros((1, 3)))
    P = ev["A"][0, :, 0] - ev["B"][0, :, 0]  # the platform's point B_1 on the base joint A_1: rho_12 = 0
    d = spiral_dict(cases=[{"method": "evaluate", "initial_rho1_m": [0.15, 0.15, 0.15]}])
    d["manipulator"]["stroke_m"] = [0.0, 0.29]
    d["trajectory"] = {"kind": "line", "start_m": [float(P[0]), float(P[1])],
                       "end_m": [float(P[0]) + 0.002, float(P[1])], "poses": 3}
    res = prpr_nlp.solve(prpr_nlp.load_scenario(d), case=None, method="evaluate", fixed=["11", "21", "31"],
                         initial_rho1_m=[0.15, 0.15, 0.15])
    assert res.status == "non-finite forces at pose 0"
    assert "zero length" in res.message and "NaN" in res.message and "= 0 exactly" not in res.message


# --- 8, 12-19: bounded, checked input --------------------------------------------------

def test_non_utf8_scenario_is_one_line(tmp_path):
    """Issue 15 #8."""
    f = tmp_path / "s.yaml"
    write_yaml(f, spiral_dict(41, cases=EVALUATE))
    f.write_bytes(f.read_bytes().replace(b"name: spiral", b"name: caf\xe9"))
    line = _one_line(run_cli("run", f, "--out", tmp_path / "out"))
    assert "not UTF-8" in line and "0xe9" in line and "line 1" in line


def test_plot_of_a_summary_with_a_string_force(tmp_path):
    """Issue 15 #12."""
    _, out = _evaluate_run(tmp_path)
    doc = _summary(out)
    doc["cases"][0]["max_force_N"] = "387.2"
    (out / "summary.json").write_text(json.dumps(doc))
    line = _one_line(run_cli("plot", out))
    assert "max_force_N that is not a number" in line


@pytest.mark.parametrize("kind", ["dev-zero", "fifo", "folder", "too-big"])
def test_scenario_that_is_not_a_small_regular_file(tmp_path, kind):
    """Issue 15 #13 and #16: /dev/zero, a FIFO, a folder, a huge file: one line, before reading it all."""
    if kind == "dev-zero":
        f = Path("/dev/zero")
    elif kind == "fifo":
        f = tmp_path / "fifo"
        os.mkfifo(f)
    elif kind == "folder":
        f = tmp_path
    else:
        f = tmp_path / "big.yaml"
        f.write_text("# " + "x" * (2 * 1024 * 1024) + "\n")
    line = _one_line(run_cli("run", f, "--out", tmp_path / "out", timeout=60))
    assert "regular file" in line or "exceeds the limit" in line


def test_alias_bomb_is_refused_quickly_with_a_short_line(tmp_path):
    """Issue 15 #14."""
    levels = ["a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    for p, c in zip("abcdefgh", "bcdefghi"):
        levels.append(f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]")
    f = tmp_path / "bomb.yaml"
    f.write_text("\n".join(levels) + "\nname: *i\n")
    t0 = time.monotonic()
    line = _one_line(run_cli("run", f, "--out", tmp_path / "out"))
    assert time.monotonic() - t0 < 30 and len(line) < 300
    assert "through aliases" in line


def test_long_values_are_cut_in_messages(tmp_path):
    d = spiral_dict(41, cases=EVALUATE)
    d["trajectory"]["speed_m_s"] = "x" * 100_000
    line = _one_line(run_cli("run", write_yaml(tmp_path / "s.yaml", d), "--out", tmp_path / "out"))
    assert len(line) < 300


def test_size_guard_refuses_a_huge_trajectory_with_an_estimate(tmp_path):
    """Issue 15 #15: estimated before running, refused unless the limit is raised."""
    d = spiral_dict(30_000, cases=EVALUATE)
    f = write_yaml(tmp_path / "s.yaml", d)
    line = _one_line(run_cli("run", f, "--out", tmp_path / "out"))
    assert "30000 poses exceed the limit of 20000" in line and "GB" in line and "--max-poses" in line
    assert not (tmp_path / "out").exists()
    sc = prpr_nlp.load_scenario(f)
    api.check_size(sc, max_poses=30_000)  # raised: accepted
    with pytest.raises(prpr_nlp.exceptions.ScenarioError):
        prpr_nlp.run(sc, methods="evaluate", max_poses=1000)


def test_yaml_12_floats_are_numbers(tmp_path):
    """Issue 15 #17: 5e-3 is a number, as in YAML 1.2."""
    f = tmp_path / "s.yaml"
    write_yaml(f, spiral_dict(41, cases=EVALUATE))
    f.write_text(f.read_text().replace("speed_m_s: 0.005", "speed_m_s: 5e-3"))
    assert prpr_nlp.load_scenario(f).trajectory["speed_m_s"] == 0.005


def test_duplicate_keys_are_refused_naming_key_and_line(tmp_path):
    """Issue 15 #18."""
    f = tmp_path / "s.yaml"
    write_yaml(f, spiral_dict(41, cases=EVALUATE))
    text = f.read_text()
    f.write_text(text + "trajectory:\n  kind: line\n")
    line = _one_line(run_cli("run", f, "--out", tmp_path / "out"))
    n = len(text.splitlines()) + 1
    assert f"duplicate key 'trajectory' at line {n}" in line


@pytest.mark.parametrize("content,phrase", [
    ("y_m,x_m\n0,0\n0.001,0\n", "line 1: the header must be x_m,y_m"),
    ("x_m,y_m,z_m\n0,0,0\n0.001,0,0\n", "line 1: the header must be x_m,y_m"),
    ("x_m,y_m\n0,0\n0.001,0,7\n", "line 3: expected 2 columns"),
    ("x_m,y_m\n0,0\n0.001,0\nnan,0\n", "line 4: x_m and y_m must be finite"),
    ("x_m,y_m\n0,0\n0.001,0\n0.001,0\n", "line 4: repeats the waypoint of line 3"),
    ("root:$6$secret:19000:0:99999:7:::\n", "line 1: the header must be x_m,y_m"),
])
def test_waypoint_csv_errors_name_the_line_and_never_quote_the_file(tmp_path, content, phrase):
    """Issue 15 #19."""
    (tmp_path / "w.csv").write_text(content)
    d = spiral_dict(cases=EVALUATE)
    d["trajectory"] = {"kind": "csv", "path": "w.csv", "speed_m_s": 0.005, "phi_deg": 30}
    line = _one_line(run_cli("run", write_yaml(tmp_path / "s.yaml", d), "--out", tmp_path / "out"))
    assert phrase in line
    assert "secret" not in line and "7" not in line.split("got")[0].split(":", 2)[-1]


# --- 22, 23: files and processes ------------------------------------------------------

@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_output_files_follow_the_umask(tmp_path, umask, mode):
    """Issue 15 #22: not mkstemp's 0600."""
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=EVALUATE))
    out = tmp_path / "out"
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, "-m", "prpr_nlp", "run", str(scenario), "--out", str(out), "--quiet"],
                       env=env, cwd=ROOT, capture_output=True, text=True, preexec_fn=lambda: os.umask(umask))
    assert p.returncode == 0, p.stderr
    for f in (out / "summary.json", out / "summary.csv", out / "report.md", out / CASE_CSV):
        assert stat.S_IMODE(f.stat().st_mode) == mode, f


def test_a_name_with_a_newline_is_refused(tmp_path):
    """Issue 15 #23: report.md's title stays one line."""
    line = _one_line(run_cli("run", write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=EVALUATE,
                                                                                  name="a\n# injected")),
                             "--out", tmp_path / "out"))
    assert line.startswith("error: name: must be one line")


def test_plot_cases_empty_is_refused(tmp_path):
    """Issue 15 #23."""
    _, out = _evaluate_run(tmp_path)
    assert "error: --cases: names no case" in _one_line(run_cli("plot", out, "--cases", ""))
    assert not (out / "figures").exists()


def _children(pid):
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
                cmd = (d / "cmdline").read_bytes()
            except OSError:
                continue
            if int(fields[1]) == pid and b"spawn_main" in cmd:
                kids.append(int(d.name))
    return kids


def test_workers_exit_when_the_parent_is_killed(tmp_path):
    """Issue 15 #23: after SIGKILL of the parent, --jobs 2 workers do not stay behind."""
    d = spiral_dict(101)
    d["cases"] = [{"method": "global", "fixed": ["11"]}, {"method": "global", "fixed": ["21"]}]
    scenario = write_yaml(tmp_path / "s.yaml", d)
    proc = subprocess.Popen([sys.executable, "-m", "prpr_nlp", "run", str(scenario), "--out", str(tmp_path / "o"),
                             "--jobs", "2", "--quiet"], cwd=ROOT, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while len(_children(proc.pid)) < 2:
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.2)
    workers = _children(proc.pid)
    time.sleep(1.0)  # the workers are past their initialiser
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 20
    while any(Path(f"/proc/{w}").exists() and "Z" not in (Path(f"/proc/{w}/stat").read_text().split()[2:3] or [""])
              for w in workers):
        assert time.monotonic() < deadline, "workers outlived their parent"
        time.sleep(0.2)


# --- the results contract is stated once, in docs/results.md ---------------------------

def test_results_contract_names_every_field_column_status_and_limit():
    from prpr_nlp.evaluation.case_result import SUMMARY_FIELDS, Status
    from prpr_nlp.evaluation.metrics import CSV_COLUMNS
    from prpr_nlp.exceptions import MAX_QUOTED
    from prpr_nlp.io import yaml_file
    from prpr_nlp.model import trajectory

    doc = (ROOT / "docs" / "results.md").read_text()
    fields = doc.split("with the fields", 1)[1].split("then `stats`", 1)[0]
    assert [f.strip(" `,\n") for f in fields.split("`") if f.strip(" ,\n")] == list(SUMMARY_FIELDS)
    assert ",".join(CSV_COLUMNS) in doc
    for code in ("`0`", "`2`", "`130`"):
        assert f"| {code} |" in doc
    for kind in Status:
        assert f"| `{kind.name}` |" in doc
    assert f"{api.MAX_POSES:,} per trajectory" in doc
    assert yaml_file.MAX_SCENARIO_BYTES == 1024 * 1024 and "at most 1 MiB" in doc
    assert f"at most {yaml_file.MAX_YAML_NODES:,} values" in doc
    assert trajectory.MAX_WAYPOINT_BYTES == 64 * 1024 * 1024 and "at most 64 MiB" in doc
    assert f"| {MAX_QUOTED} characters |" in doc
    assert "`inputs`" in doc and "DIR/.lock" in doc and "--force" in doc and "--max-poses" in doc


@pytest.mark.parametrize("where", ["cwd", "scenario-folder"])
def test_force_does_not_clear_the_current_folder_or_the_scenarios_own(tmp_path, where):
    """A careless --force: the folder of the scenario (or the current one) is never cleared."""
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=EVALUATE))
    out = "." if where == "cwd" else str(tmp_path)
    line = _one_line(run_cli("run", scenario, "--out", out, "--force", cwd=tmp_path))
    assert line.startswith("error: --force: will not clear")
    assert scenario.is_file()


def test_a_killed_worker_is_an_honest_status_and_resumes(tmp_path):
    """A worker killed (out of memory, kill -9): no traceback, its case says so, --resume reruns it."""
    d = spiral_dict(101)
    d["cases"] = [{"method": "global", "fixed": ["11"]}, {"method": "global", "fixed": ["21"]}]
    scenario = write_yaml(tmp_path / "s.yaml", d)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "prpr_nlp", "run", str(scenario), "--out", str(out),
                             "--jobs", "2"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(_children(proc.pid)) < 2:
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.2)
    time.sleep(1.0)
    os.kill(_children(proc.pid)[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0 and "Traceback" not in err, err
    doc = assert_folder_matches_summary(out)
    assert "failed: its worker process died" in [c["status"] for c in doc["cases"]]
    p = run_cli("run", scenario, "--resume", out, "--jobs", "1", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "failed: its worker process died" not in [c["status"] for c in assert_folder_matches_summary(out)["cases"]]


def test_resume_without_a_folder_is_one_line():
    """``run(resume=True)`` without ``out`` was a NameError, then ran in memory with nothing to resume, silently:
    it is refused (2026-12-24), and without ``resume`` the run is in memory."""
    sc = prpr_nlp.load_scenario(spiral_dict(41, cases=EVALUATE))
    with pytest.raises(prpr_nlp.ScenarioError, match="^resume: needs out, the results folder to resume"):
        prpr_nlp.run(sc, resume=True)
    assert prpr_nlp.run(sc).cases[0].ok


def test_plot_never_reads_outside_the_folder(tmp_path):
    """A summary.json edited to point a case at another file: one line, exit 2, nothing read."""
    _, out = _evaluate_run(tmp_path)
    (tmp_path / "secret.csv").write_text((out / CASE_CSV).read_text())
    doc = _summary(out)
    doc["cases"][0]["case"] = "../../secret"
    doc["cases"][0]["steps_csv"] = "cases/../../secret.csv"
    (out / "summary.json").write_text(json.dumps(doc))
    assert "case id" in _one_line(run_cli("plot", out))


def test_plot_into_a_folder_in_use_is_refused(tmp_path):
    """A run into the folder removes the figures at its start: plot waits for no one, it refuses."""
    from prpr_nlp.io.output_folder import FolderLock

    _, out = _evaluate_run(tmp_path)
    lock = FolderLock(out, "out").acquire()
    try:
        assert "in use by another run" in _one_line(run_cli("plot", out))
    finally:
        lock.release()
    assert not (out / "figures").exists()
    assert run_cli("plot", out, "--quiet").returncode == 0 and (out / "figures").is_dir()
    assert not (out / ".lock").exists()


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_a_signal_while_a_worker_is_spawned_is_a_clean_interruption(tmp_path, sig):
    """A signal while ``--jobs 2`` starts its workers stops the run with 130, the one-line report and
    no worker's traceback (was: ``EOFError: Ran out of input`` from the worker the signal cut off), and
    the folder resumes to the end."""
    cases = EVALUATE + [{"method": "evaluate", "id": "low", "initial_rho1_m": [0.2, 0.2, 0.2]}]
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=cases))
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-c", SIGNAL_WHILE_SPAWNING, sig, "run", str(scenario), "--out", str(out),
                        "--jobs", "2"], capture_output=True, text=True, cwd=ROOT, timeout=120,
                       env=dict(os.environ, MPLBACKEND="Agg"))
    assert p.returncode == 130, p.stderr
    assert "Traceback" not in p.stderr and "Error" not in p.stderr, p.stderr
    assert "interrupted:" in p.stderr
    p = run_cli("run", scenario, "--resume", out, "--quiet")
    assert p.returncode == 0, p.stderr
    assert "interrupted" not in [c["status"] for c in assert_folder_matches_summary(out)["cases"]]


# --- the hostile review of 2026-12-22 ---------------------------------------------------

@pytest.mark.parametrize("delay", [0.1, 0.25, 0.5])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_command_starts_is_130_without_a_traceback(tmp_path, delay, sig):
    """While the package, numpy and CasADi load: ``import prpr_nlp`` imported CasADi before the command's
    handlers were in place, and a signal then was a KeyboardInterrupt traceback (SIGINT) or death by the
    signal (SIGTERM, 143). The package now loads its names on first use, CasADi is imported under the
    command's handlers, and __main__.py sets its own first. The delay counts from then: within Python's own
    start, before any of the package runs, the signal's default action stands, and that start took more
    than 0.1 s on a loaded machine (the test failed 1 time in 13 when it counted from the process's start).
    The run takes seconds: the signal always comes before its end."""
    d = spiral_dict(101, cases=[{"method": "global", "fixed": ["11", "21", "31"]}])
    code, err = _signal_after(["run", write_yaml(tmp_path / "s.yaml", d), "--out", tmp_path / "out"], delay, sig,
                              after_handlers=True)
    assert code == 130 and "Traceback" not in err, (code, err)
    assert err.strip().splitlines()[-1].startswith("interrupted"), err


def test_summary_nested_too_deeply_is_one_line(tmp_path):
    scenario, out = _evaluate_run(tmp_path)
    (out / "summary.json").write_text("[" * 100_000)
    for args in (["plot", out], ["run", scenario, "--resume", out], ["run", scenario, "--out", out]):
        assert "summary.json" in _one_line(run_cli(*args)), args
    with pytest.raises(prpr_nlp.ResultsError):
        prpr_nlp.load_results(out)


@pytest.mark.parametrize("key", ["1", "~", "true"])
def test_a_top_level_key_that_is_not_a_string_is_one_line(tmp_path, key):
    d = spiral_dict(41, cases=EVALUATE)
    f = tmp_path / "s.yaml"
    import yaml

    f.write_text(f"{key}: foo\n" + yaml.safe_dump(d))
    line = _one_line(run_cli("run", f, "--out", tmp_path / "out"))
    assert "unknown section" in line and not (tmp_path / "out").exists(), line


def test_plot_refuses_a_figures_folder_that_is_a_link(tmp_path):
    _, out = _evaluate_run(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "figures").symlink_to(elsewhere)
    assert "figures in the folder is not a folder" in _one_line(run_cli("plot", out))
    assert not list(elsewhere.iterdir())


@pytest.mark.parametrize("text,value", [(".", "."), ("-.", "-."), (".5", 0.5), ("-.5e-1", -0.05), ("1.", 1.0),
                                        ("5e-3", 0.005), (".inf", float("inf"))])
def test_yaml_floats_need_a_digit(text, value):
    """A bare ``.`` is a string (it was resolved as a float, and loading failed without naming the key)."""
    import yaml

    from prpr_nlp.io.yaml_file import _Loader

    assert yaml.load(f"v: {text}", Loader=_Loader)["v"] == value


def test_a_bare_dot_names_its_key(tmp_path):
    d = spiral_dict(41, cases=EVALUATE)
    d["trajectory"]["kind"] = "."
    assert _one_line(run_cli("run", write_yaml(tmp_path / "s.yaml", d), "--out", tmp_path / "o")).startswith(
        "error: trajectory.kind: must be one of")


def test_a_speed_too_small_for_finite_times_names_the_speed(tmp_path):
    d = spiral_dict(41, cases=EVALUATE)
    d["trajectory"]["speed_m_s"] = 1e-320  # positive, but the duration overflows
    line = _one_line(run_cli("run", write_yaml(tmp_path / "s.yaml", d), "--out", tmp_path / "o"))
    assert line == ("error: trajectory.speed_m_s: gives times that are not finite (the path's length over the "
                    "speed overflows), got 1e-320")
    assert not (tmp_path / "o").exists()


def test_landscape_poses_beyond_the_results_are_refused(tmp_path):
    """It drew every figure but the landscapes, which left such poses out without a word."""
    d = spiral_dict(41, cases=[{"method": "ppmp", "fixed": ["11", "31"], "initial": "given",
                                "initial_rho1_m": [0.29, 0.29, 0.29]}])
    scenario = write_yaml(tmp_path / "s.yaml", d)
    out = tmp_path / "out"
    assert run_cli("run", scenario, "--out", out, "--quiet").returncode == 0
    line = _one_line(run_cli("plot", out, "--landscape-poses", "3,99999"))
    assert line == "error: --landscape-poses: must be poses of the results (0 to 40), got 99999", line
    assert not (out / "figures").exists()
    assert run_cli("plot", out, "--landscape-poses", "3,40", "--quiet").returncode == 0


# --- the hostile review of 2026-12-24 ---------------------------------------------------

def test_a_case_id_too_long_for_its_files_is_refused_and_the_longest_runs_and_plots(tmp_path):
    """A 240-character id passed the schema, then the run ended in an ``OSError: File name too long``
    traceback at its first CSV (exit 1, a folder no run would take again). Ids are at most
    ``MAX_ID`` (200) characters: a longer one is one line; one of 200 runs, its figures drawn too."""
    from prpr_nlp.io.scenario import MAX_ID

    case = {"method": "evaluate", "manipulator": "3-RPR"}
    long = write_yaml(tmp_path / "long.yaml", spiral_dict(41, cases=[{**case, "id": "a" * (MAX_ID + 1)}]))
    line = _one_line(run_cli("run", long, "--out", tmp_path / "no"))
    assert line.startswith("error: cases[0].id: is 201 characters long, more than 200"), line
    assert not (tmp_path / "no").exists()
    ok = write_yaml(tmp_path / "ok.yaml", spiral_dict(41, cases=[{**case, "id": "b" * MAX_ID}]))
    p = run_cli("run", ok, "--out", tmp_path / "out", "--plots", "--quiet")
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert (tmp_path / "out" / "cases" / f"{'b' * MAX_ID}.csv").is_file()
    assert any(f.name.startswith("b" * MAX_ID) for f in (tmp_path / "out" / "figures").iterdir())


def _tamper_huge(doc, out):
    doc["cases"][0]["max_force_N"] = 10 ** 400  # made math.isfinite raise OverflowError


def _tamper_manipulator(doc, out):
    doc["cases"][0]["manipulator"] = "6-UPS"


def _tamper_fixed(doc, out):
    doc["cases"][0]["fixed"] = ["99"]


def _tamper_fifo(doc, out):
    (out / CASE_CSV).unlink()
    os.mkfifo(out / CASE_CSV)  # every reader waited for a writer, forever


@pytest.mark.parametrize("tamper,says", [
    (_tamper_huge, "has a max_force_N that is not a number"),
    (_tamper_manipulator, "has a manipulator that is not a scenario's"),
    (_tamper_fixed, "has a fixed that is not a list of held base actuators"),
    (_tamper_fifo, "the CSV of case evaluate_fixed-11-21-31 is not a file"),
], ids=["huge-number", "manipulator", "fixed", "fifo"])
def test_a_tampered_folder_is_one_line_to_plot_and_run_again_on_resume(tmp_path, tamper, says):
    """Each was a traceback (OverflowError, ValueError) or a reader waiting forever (a FIFO as a case's CSV)."""
    scenario, out = _evaluate_run(tmp_path)
    doc = _summary(out)
    tamper(doc, out)
    (out / "summary.json").write_text(json.dumps(doc))
    assert says in _one_line(run_cli("plot", out, timeout=60))
    with pytest.raises(prpr_nlp.ResultsError, match=says):
        prpr_nlp.load_results(out)
    p = run_cli("run", scenario, "--resume", out, "--quiet", timeout=60)
    assert p.returncode == 0, p.stderr
    assert [c["status"] for c in assert_folder_matches_summary(out)["cases"]] == ["ok"]


def test_inputs_that_are_not_a_mapping_refuse_the_resume_in_one_line(tmp_path):
    scenario, out = _evaluate_run(tmp_path)
    doc = _summary(out)
    doc["inputs"] = [1]  # was an AttributeError traceback
    (out / "summary.json").write_text(json.dumps(doc))
    assert "inputs are not a mapping" in _one_line(run_cli("run", scenario, "--resume", out))
