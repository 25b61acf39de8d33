"""Method global's lower bound in a child process beside the case (prpr_nlp.methods.bound_process)."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from conftest import ROOT, spiral_dict, write_yaml
from prpr_nlp import api
from prpr_nlp.io import scenario as S
from prpr_nlp.methods import bound_process


def _without_times(x):
    if isinstance(x, dict):
        return {k: _without_times(v) for k, v in x.items() if k != "s" and not k.endswith("_s") and k != "process"}
    if isinstance(x, list):
        return [_without_times(v) for v in x]
    return x


def _solve(monkeypatch, enabled: bool, full: bool = True):
    """21 held: 101 poses with the refinement, stage 2 and the certificate on (the child runs while they run),
    or 41 poses without them (the child's failures: MIN_POSES lowered)."""
    monkeypatch.setattr(bound_process, "ENABLED", enabled)
    monkeypatch.setattr(bound_process, "_cores", lambda: 2)  # a child even on a one-core machine
    monkeypatch.setattr(bound_process, "MIN_POSES", 41)
    d = spiral_dict(101 if full else 41, certify=full, refine=full)
    d["solver"].update(threads=2)
    if not full:
        d["solver"]["second_stage"] = "none"
    return api.solve(S.from_dict(d), "global", ["21"])


def _in_the_case(full: bool):
    mp = pytest.MonkeyPatch()
    try:
        return _solve(mp, False, full)
    finally:
        mp.undo()


@pytest.fixture(scope="module")
def in_the_case():
    return _in_the_case(True)


@pytest.fixture(scope="module")
def short_in_the_case():
    return _in_the_case(False)


def test_the_bound_beside_the_case_gives_the_figures_it_gives_in_the_case(monkeypatch, in_the_case):
    """The same inputs, the same code in another interpreter: every figure of the bound the same."""
    child = _solve(monkeypatch, True)
    assert child.stats["lower_bound"]["process"]["ran"] == "child"
    assert in_the_case.stats["lower_bound"]["process"] == {"ran": "case", "wait_s": 0.0}
    for key in ("lower_bound_N", "relaxation_point_N", "gap"):
        assert child.stats[key] == in_the_case.stats[key] and child.stats[key] is not None
    assert _without_times(child.stats["lower_bound"]) == _without_times(in_the_case.stats["lower_bound"])
    assert child.max_force_N == in_the_case.max_force_N


def test_a_child_that_fails_leaves_the_bound_to_the_case(monkeypatch, short_in_the_case):
    fails = "import sys; sys.stderr.write('no bound here\\n'); sys.exit(3)"
    monkeypatch.setattr(bound_process, "CHILD_CODE", fails)
    res = _solve(monkeypatch, True, full=False)
    process = res.stats["lower_bound"]["process"]
    assert process["ran"] == "case" and process["child_error"] == "no bound here (status 3)"
    assert res.stats["relaxation_point_N"] == short_in_the_case.stats["relaxation_point_N"] is not None


@pytest.mark.parametrize("answer", [b"", b"not a pickle", b"\x80\x04N."], ids=["none", "garbage", "not-three"])
def test_a_child_whose_answer_is_not_one_leaves_the_bound_to_the_case(monkeypatch, short_in_the_case, answer):
    code = ("import os, sys; sys.stdin.buffer.read(); "
            f"os.write(int(sys.argv[1]), {answer!r}); os.close(int(sys.argv[1]))")
    monkeypatch.setattr(bound_process, "CHILD_CODE", code)
    res = _solve(monkeypatch, True, full=False)
    process = res.stats["lower_bound"]["process"]
    assert process["ran"] == "case" and "status 0" in process["child_error"], process
    assert res.stats["relaxation_point_N"] == short_in_the_case.stats["relaxation_point_N"] is not None


def test_the_child_ends_with_the_case_however_the_case_ends(monkeypatch):
    """A case that raises (an interrupt, a defect) while its child runs: the child is stopped on the spot."""
    monkeypatch.setattr(bound_process, "CHILD_CODE", "import time; time.sleep(60)")
    monkeypatch.setattr(bound_process, "wanted", lambda *a: True)
    d = spiral_dict(41)
    sc = S.from_dict(d)
    tr = sc.build_trajectory()
    from prpr_nlp.model import Model
    model = Model(sc.manipulator.geometry)
    rho1 = np.full((tr.n_poses, 3), 0.15)
    with pytest.raises(KeyboardInterrupt):
        with bound_process.Beside() as bound:
            bound.start(sc, sc.cases[0], model, tr, sc.build_wrench(tr), (rho1, 1.0), [(rho1, 1.0)])
            proc = bound.proc._proc
            assert proc.poll() is None
            raise KeyboardInterrupt
    assert proc.returncode is not None  # reaped, not left to the lifeline


def test_no_child_off_the_main_thread_below_min_poses_or_on_one_core(monkeypatch):
    monkeypatch.setattr(bound_process, "ENABLED", True)
    monkeypatch.setattr(bound_process, "_cores", lambda: 2)
    assert bound_process.wanted(2, 801) and not bound_process.wanted(1, 801)
    assert not bound_process.wanted(2, bound_process.MIN_POSES - 1)
    seen = []
    t = threading.Thread(target=lambda: seen.append(bound_process.wanted(2, 801)))
    t.start()
    t.join()
    assert seen == [False]  # a Dask worker's task
    monkeypatch.setattr(bound_process, "_cores", lambda: 1)  # taskset -c 0: cpu_count still says 2
    assert not bound_process.wanted(2, 801)


def test_stop_ends_the_child(monkeypatch):
    monkeypatch.setattr(bound_process, "CHILD_CODE", "import time; time.sleep(60)")
    proc = bound_process.BoundProcess({"x": 1})
    pid = proc._proc.pid
    t0 = time.perf_counter()
    proc.stop()
    proc.stop()  # idempotent
    assert proc._proc.returncode is not None and time.perf_counter() - t0 < 5
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")  # a zombie no parent reaps yet has ended


def _children_bound(parent: int) -> list:
    found = []
    for d in Path("/proc").iterdir():
        try:
            if (d.name.isdigit() and b"prpr_nlp.methods.bound_process" in (d / "cmdline").read_bytes()
                    and int((d / "stat").read_text().split(")")[-1].split()[1]) == parent):
                found.append(int(d.name))
        except (OSError, ValueError, IndexError):
            pass
    return found


PARENT = """
import os, signal, sys, time
sys.path.insert(0, sys.argv[1])
from conftest import spiral_dict
from prpr_nlp.io import scenario as S
from prpr_nlp.methods import bound_process
from prpr_nlp.model import Model
d = spiral_dict(801, certify=True)
d["solver"]["threads"] = 2
sc = S.from_dict(d)
tr = sc.build_trajectory()
F = sc.build_wrench(tr)
case = sc.cases[0]
proc = bound_process.BoundProcess({"scenario": sc, "case": case, "geometry": sc.manipulator.geometry,
                                   "manipulator": "3-PRPR", "tr": tr, "F": F, "result": None, "known": []})
print(proc._proc.pid, flush=True)
time.sleep(2.0)
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the child runs on Linux only")
def test_the_child_ends_when_the_case_process_is_killed():
    p = subprocess.run([sys.executable, "-c", PARENT, str(ROOT / "tests")], capture_output=True, text=True,
                       timeout=60, cwd=ROOT)
    assert p.returncode == -signal.SIGKILL, p.stderr
    pid = int(p.stdout.split()[0])
    deadline = time.time() + 10
    while not _gone(pid) and time.time() < deadline:
        time.sleep(0.2)
    assert _gone(pid)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the child runs on Linux only")
def test_an_interrupted_case_stops_its_bound_and_exits_130(tmp_path):
    """Ctrl-C while the bound's child runs beside a case (``run --jobs 1``): the run exits 130 and no
    child is left."""
    d = spiral_dict(801, certify=True)
    d["solver"]["threads"] = 2
    d["cases"] = [{"method": "global", "fixed": ["21"]}]
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "prpr_nlp", "run", str(write_yaml(tmp_path / "s.yaml", d)),
                          "--out", str(out), "--jobs", "1", "--quiet"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=dict(os.environ, MPLBACKEND="Agg"))
    deadline, kids = time.time() + 120, []
    while not kids and time.time() < deadline and p.poll() is None:
        time.sleep(0.1)
        kids = _children_bound(p.pid)
    assert kids, "the bound's child never started"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    deadline = time.time() + 10
    while not all(_gone(k) for k in kids) and time.time() < deadline:
        time.sleep(0.2)
    assert all(_gone(k) for k in kids)
