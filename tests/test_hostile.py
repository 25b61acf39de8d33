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

from conftest import ROOT, run_cli, spiral_dict, write_yaml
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

def _signal_after(args, delay, sig=signal.SIGINT, cwd=ROOT):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, "-m", "prpr_nlp", *map(str, args)], stderr=subprocess.PIPE,
                            text=True, cwd=cwd, env=env)
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=180)
    return proc.returncode, err


def _api_scenario(n_cases=3):
    d = spiral_dict(41)
    d["cases"] = [dict(GIVEN, id=f"c{j}") for j in range(n_cases)]
    return prpr_nlp.load_scenario(d)


# --- 2, 3, 5, 9: what a resume keeps --------------------------------------------------

def _csv_run(tmp_path, rows):
    csv = tmp_path / "w.csv"
    csv.write_text("x_m,y_m\n" + "".join(f"{-0.02 + 0.04 * i / (rows - 1)!r},0.0\n" for i in range(rows)))
    d = spiral_dict(cases=EVALUATE)
    d["trajectory"] = {"kind": "csv", "path": "w.csv", "speed_m_s": 0.005, "phi_deg": 30}
    scenario = write_yaml(tmp_path / "csv.yaml", d)
    return scenario, csv


# --- 4, 10, 21: the output folder -----------------------------------------------------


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

