"""Sweeps on Dask (issue 14): the sweep file's validation, a real scheduler and two workers
as separate processes, a worker killed mid-sweep, resume and Ctrl-C.

Points are 101-pose spirals with light solver settings and four cases (ppmp and global,
two combinations), so that the whole module runs in about a minute and a half on 2 cores.
"""

import json
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT, SIGNAL_WHILE_SPAWNING, write_yaml

pytest.importorskip("distributed")

import prpr_nlp  # noqa: E402
from prpr_nlp.cli import main  # noqa: E402
from prpr_nlp.exceptions import ScenarioError  # noqa: E402
from prpr_nlp.io.files import read_steps_csv  # noqa: E402
from prpr_nlp.sweep.spec import load_sweep, point_id  # noqa: E402

#: A light base: 101 poses, few multistarts, no energy stage, no certified bound, the poses only (a case
#: solves in about a second).
BASE = {
    "name": "sweep_test",
    "trajectory": {"kind": "spiral", "poses": 101},
    "solver": {"multistart_points": 8, "local_searches": 1, "local_evaluations": 40, "global_refine": 1,
               "dp_grid_m": 0.03, "second_stage": "none", "certify_bound": False, "segment_refine": 0},
    "cases": [{"method": "ppmp", "fixed": ["11", "31"]}, {"method": "ppmp", "fixed": ["21"]},
              {"method": "global", "fixed": ["11", "31"]}, {"method": "global", "fixed": ["21"]}],
}
SIDES = [0.04, 0.05, 0.06]


def sweep_dict(**over):
    d = {"name": "t", "base": json.loads(json.dumps(BASE)), "vary": {"manipulator.platform_side_m": SIDES}}
    d.update(over)
    return d


def env():
    return dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(procs) -> None:
    """Terminate the processes this test started, by their pid; kill what does not exit."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


def assert_point_equals_run(point_dir: Path, scenario) -> None:
    """A sweep's point folder holds what ``run`` gives for the point's scenario (but the wall times)."""
    plain = prpr_nlp.run(scenario)
    got = prpr_nlp.load_results(point_dir)
    assert got.scenario == json.loads(json.dumps(scenario.to_dict()))
    summary = json.loads((point_dir / "summary.json").read_text())
    assert summary["scenario"] == json.loads(json.dumps(scenario.to_dict()))
    assert [c.case for c in got] == [c.case for c in plain]
    for a, b in zip(plain, got):
        assert (a.max_force_N, a.energy_J, a.status) == (b.max_force_N, b.energy_J, b.status), a.case
        assert a.max_force_between_steps_N == b.max_force_between_steps_N
        steps = read_steps_csv(point_dir / b.steps_csv)
        for col, values in a.steps.items():
            assert np.array_equal(np.asarray(values, float), steps[col], equal_nan=True), (a.case, col)


# --- the sweep file ---------------------------------------------------------------------------


def test_points_product_zip_and_stable_ids(tmp_path):
    spec = load_sweep(sweep_dict(vary={"manipulator.platform_side_m": [0.04, 0.05], "wrench.moment_Nm": [0, 5]}))
    assert [p.id for p in spec.points] == ["platform_side_m=0.04_moment_Nm=0", "platform_side_m=0.04_moment_Nm=5",
                                           "platform_side_m=0.05_moment_Nm=0", "platform_side_m=0.05_moment_Nm=5"]
    assert spec.points[3].scenario.wrench["moment_Nm"] == 5.0
    assert spec.points[3].scenario.manipulator.platform_side_m == 0.05
    zipped = load_sweep(sweep_dict(mode="zip", vary={"manipulator.platform_side_m": [0.04, 0.05],
                                                     "wrench.moment_Nm": [0, 5]}))
    assert [p.values for p in zipped.points] == [{"manipulator.platform_side_m": 0.04, "wrench.moment_Nm": 0},
                                                 {"manipulator.platform_side_m": 0.05, "wrench.moment_Nm": 5}]
    # an id depends on the values only: adding values to a list keeps the others' ids
    longer = load_sweep(sweep_dict(vary={"manipulator.platform_side_m": [0.03, 0.04, 0.05]}))
    assert {p.id for p in load_sweep(sweep_dict()).points} - {p.id for p in longer.points} == {
        "platform_side_m=0.06"}
    # a whole section as a value replaces the section
    sections = load_sweep(sweep_dict(vary={"trajectory": [{"kind": "circle", "poses": 41}, {"kind": "spiral",
                                                                                               "poses": 41}]}))
    assert [p.scenario.trajectory["kind"] for p in sections.points] == ["circle", "spiral"]
    assert sections.points[0].id.startswith("trajectory=circle-")
    assert point_id({"a.b": 1, "c.b": 2}) == "a.b=1_c.b=2"
    # methods: keeps the base's cases of those methods; set: applies to every point
    only = load_sweep(sweep_dict(methods=["global"], set={"trajectory.poses": 41}))
    assert {c.method for p in only.points for c in p.scenario.cases} == {"global"}
    assert {p.scenario.trajectory["poses"] for p in only.points} == {41}
    # base: a file relative to the sweep file
    (tmp_path / "sub").mkdir()
    write_yaml(tmp_path / "sub" / "base.yaml", BASE)
    from_file = load_sweep(write_yaml(tmp_path / "sub" / "s.yaml", sweep_dict(base="base.yaml")))
    assert from_file.hash == load_sweep(sweep_dict()).hash
    assert len(load_sweep(ROOT / "configs" / "sweep_platform.yaml").points) == 4
    assert sum(len(p.scenario.cases) for p in load_sweep(ROOT / "configs" / "sweep_platform.yaml").points) == 64


BAD = [
    ("unknown key", {"varry": {}}, "error: varry: unknown key of a sweep"),
    ("vary not a list", {"vary": {"manipulator.platform_side_m": 0.04}},
     "error: vary.manipulator.platform_side_m: must be a non-empty list of values, got 0.04"),
    ("vary the cases", {"vary": {"cases": [[]]}}, "error: vary.cases: must be a dotted key under"),
    ("bad point", {"vary": {"manipulator.platform_side_m": [0.05, 0.4]}},
     "error: points[1].manipulator.platform_side_m: must be smaller than base_side_m, got 0.4 "
     "(at manipulator.platform_side_m=0.4)"),
    ("unknown scenario key", {"vary": {"manipulator.platform_sid": [0.05]}},
     "error: points[0].manipulator.platform_sid: unknown key"),
    ("zip lengths", {"mode": "zip", "vary": {"manipulator.platform_side_m": [0.04, 0.05], "wrench.moment_Nm": [1]}},
     "error: vary: mode zip needs lists of one length"),
    ("mode", {"mode": "grid"}, "error: mode: must be one of product, zip, got 'grid'"),
    ("base missing", {"base": "nowhere.yaml"}, "error: base: file not found"),
    ("method", {"methods": ["fast"]}, "error: methods[0]: unknown method"),
    ("duplicate point", {"vary": {"manipulator.platform_side_m": [0.05, 0.05]}},
     "error: points[1]: has the same values as points[0]"),
    ("resolve alike", {"vary": {"solver.seed": [1, 1.0]}},
     "error: points[1]: resolves to the scenario of points[0] (solver.seed=1.0)"),
    ("set and varied", {"vary": {"solver.seed": [1, 2]}, "set": {"solver.seed": 3}},
     "error: set.solver.seed: is varied too (vary.solver.seed): set it in one place"),
    ("ids collide", {"vary": {"name": ["a/b", "a_b"]}},
     "error: points[1]: has the id 'name=a_b' of points[0] (name=a_b, there name=a/b): an id keeps letters, digits "
     "and _ . + = - of the values alone, so they must differ there"),
]


@pytest.mark.parametrize("label,change,message", BAD, ids=[b[0] for b in BAD])
def test_bad_sweeps_give_one_line_status_2_and_write_nothing(tmp_path, capsys, label, change, message):
    f = write_yaml(tmp_path / "s.yaml", sweep_dict(**change))
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message), err
    assert err.count("\n") == 1
    assert not out.exists()


def test_bad_options(tmp_path, capsys):
    f = write_yaml(tmp_path / "s.yaml", sweep_dict())
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert capsys.readouterr().err == "error: --workers: must be at least 1, got 0\n"
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--resume"]) == 2
    assert capsys.readouterr().err.startswith("error: --resume: no readable sweep.json")
    assert not (tmp_path / "o").exists()
    with pytest.raises(ScenarioError, match="workers: applies to the local cluster only"):
        prpr_nlp.sweep(sweep_dict(), tmp_path / "o", scheduler="tcp://127.0.0.1:1", workers=2)


def test_a_scheduler_out_of_reach_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    from prpr_nlp.sweep import engine

    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 2)
    f = write_yaml(tmp_path / "s.yaml", sweep_dict())
    address = f"tcp://127.0.0.1:{free_port()}"
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--scheduler", address, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --scheduler: cannot connect to the Dask scheduler") and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


def test_without_dask_one_line_and_import_prpr_nlp_loads_no_dask(tmp_path):
    f = write_yaml(tmp_path / "s.yaml", sweep_dict())
    code = ("import sys; sys.modules['distributed'] = None; sys.modules['dask'] = None\n"
            "from prpr_nlp.cli import main; sys.exit(main(sys.argv[1:]))")
    r = subprocess.run([sys.executable, "-c", code, "sweep", str(f), "--out", str(tmp_path / "o")], env=env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.startswith("error: sweep needs Dask's distributed scheduler, which is not installed: pip install")
    assert r.stderr.count("\n") == 1
    assert not (tmp_path / "o").exists()
    r = subprocess.run([sys.executable, "-c", "import sys, prpr_nlp; print(callable(prpr_nlp.sweep), "
                        "[m for m in ('dask', 'distributed', 'matplotlib') if m in sys.modules])"],
                       env=env(), capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "True []", r.stderr


# --- a real scheduler and two workers -----------------------------------------------------------


@pytest.fixture
def dask_processes():
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1 (a random free port),
    stopped by their pids at the end, whatever happens."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = []
    try:
        procs.append(subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                      env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--host", "127.0.0.1"],
                env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        deadline = time.time() + 60
        with Client(address, timeout=60) as client:
            while len(client.scheduler_info()["workers"]) < 2:
                assert time.time() < deadline, "the two workers did not register"
                time.sleep(0.2)
        yield address, procs
    finally:
        # the workers first, while their scheduler still answers: without it each took 10 s to give in
        stop(procs[1:])
        stop(procs[:1])


def _sweep_past_its_first_point(tmp_path, address):
    """The sweep of :func:`sweep_dict` on the scheduler at ``address``, once its first point is written."""
    f = write_yaml(tmp_path / "s.yaml", sweep_dict())
    out = tmp_path / "out"
    sweep = subprocess.Popen([sys.executable, "-m", "prpr_nlp", "sweep", str(f), "--out", str(out),
                              "--scheduler", address], env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        deadline = time.time() + 120
        while not (out / "points" / "platform_side_m=0.04" / "summary.json").is_file():
            assert sweep.poll() is None, sweep.communicate()
            assert time.time() < deadline
            time.sleep(0.1)
    except BaseException:
        stop([sweep])
        raise
    return f, out, sweep


def test_sweep_on_a_scheduler_with_a_worker_killed_equals_plain_runs(tmp_path, dask_processes):
    address, procs = dask_processes
    f, out, sweep = _sweep_past_its_first_point(tmp_path, address)
    try:
        victim = procs[1]
        victim.kill()  # a worker lost mid-sweep: Dask reruns its task on the other worker
        victim.wait(timeout=10)
        _, err = sweep.communicate(timeout=240)
    finally:
        stop([sweep])
    assert sweep.returncode == 0, err
    assert "connected to the Dask scheduler" in err
    table = (out / "sweep.csv").read_text().splitlines()
    keys = [tuple(line.split(",")[:1] + line.split(",")[2:3]) for line in table[1:]]
    assert len(keys) == len(set(keys)) == 3 * 4  # nothing lost, nothing doubled
    assert sorted(p.name for p in (out / "points").iterdir()) == [f"platform_side_m={s}" for s in SIDES]
    assert "failed" not in (out / "sweep.csv").read_text()
    for point in load_sweep(f).points:
        assert_point_equals_run(out / "points" / point.id, point.scenario)


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM], ids=["killed", "stopped"])
def test_a_scheduler_lost_mid_sweep_is_one_line_and_keeps_the_finished_points(tmp_path, dask_processes, how):
    """The scheduler killed (or stopped) after the first point: exit 2 and one line of the sweep's own, the
    finished points kept (was: Dask's tracebacks and log lines, every case left marked lost, figures drawn
    and exit 0)."""
    address, procs = dask_processes
    _, out, sweep = _sweep_past_its_first_point(tmp_path, address)
    try:
        procs[0].send_signal(how)
        _, err = sweep.communicate(timeout=120)
    finally:
        stop([sweep])
        for worker in procs[1:]:  # workers without a scheduler take 10 s each to give in to SIGTERM
            worker.kill()
    assert sweep.returncode == 2, err
    assert "Traceback" not in err and "distributed." not in err, err
    done = sorted(d.name for d in (out / "points").iterdir())
    assert "platform_side_m=0.04" in done and len(done) < 3
    lines = err.strip().splitlines()
    assert lines[-1] == (f"error: lost the Dask scheduler {address} mid-sweep: {len(done)} of 3 points written to "
                         f"{out}/points; rerun with --resume to finish"), err
    assert all(line.startswith(("connected to", "[")) for line in lines[:-1]), err  # no warning of lost cases
    assert len((out / "sweep.csv").read_text().splitlines()) == 1 + 4 * len(done)
    assert not (out / "figures").exists()  # the sweep stopped there: no figures drawn


# --- a local cluster: resume, plot and Ctrl-C ----------------------------------------------------------


def test_local_cluster_resume_and_plot(tmp_path):
    f = write_yaml(tmp_path / "s.yaml", sweep_dict(vary={"manipulator.platform_side_m": [0.05, 0.06]},
                                                   methods=["ppmp"]))
    out = tmp_path / "out"
    lines = []
    first = prpr_nlp.sweep(f, out, workers=1, progress=lines.append)
    assert len(first) == 2 and not first.interrupted
    assert "started a local Dask cluster of 1 worker process(es); dashboard: " in lines[0]
    assert lines[-1].startswith("[2/2] point platform_side_m=0.06: 2 of 2 cases ok")
    spec = load_sweep(f)
    assert_point_equals_run(out / "points" / spec.points[1].id, spec.points[1].scenario)
    kept = out / "points" / "platform_side_m=0.05" / "summary.json"
    stamp = kept.stat().st_mtime_ns
    before = (out / "sweep.csv").read_text()
    import shutil

    shutil.rmtree(out / "points" / "platform_side_m=0.06")
    lines.clear()
    again = prpr_nlp.sweep(f, out, workers=1, resume=True, progress=lines.append)
    assert lines[0] == "resuming: 1 of 2 points already done"
    assert kept.stat().st_mtime_ns == stamp
    assert len(again) == 2
    strip = lambda text: [line.rsplit(",", 1)[0] for line in text.splitlines()]  # but the wall times
    assert strip((out / "sweep.csv").read_text()) == strip(before)
    # a changed sweep is refused, and nothing is touched
    changed = write_yaml(tmp_path / "s.yaml", sweep_dict(vary={"manipulator.platform_side_m": [0.05, 0.07]},
                                                         methods=["ppmp"]))
    with pytest.raises(ScenarioError, match="resume: the sweep changed since this folder was written"):
        prpr_nlp.sweep(changed, out, workers=1, resume=True)
    assert kept.stat().st_mtime_ns == stamp
    # plot DIR redraws the sweep's figures
    for fig in (out / "figures").iterdir():
        fig.unlink()
    assert main(["plot", str(out), "--quiet"]) == 0
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["sweep_best.png", "sweep_platform_side_m.png"]
    assert "![sweep_best](figures/sweep_best.png)" in (out / "sweep.md").read_text()


def _processes(field: int, value: int, zombies: bool = True) -> list[int]:
    """Processes whose ``/proc/<pid>/stat`` field after the name (1: the parent, 3: the session) is ``value``."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[field]) == value and (zombies or fields[0] != "Z"):
                found.append(int(d.name))
    return found


def _children(pid: int) -> list[int]:
    return _processes(1, pid)


def _alive(pid: int) -> bool:
    try:
        return (Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]) != "Z"
    except OSError:
        return False


def test_ctrl_c_exits_130_keeps_finished_points_and_stops_the_cluster(tmp_path):
    f = write_yaml(tmp_path / "s.yaml", sweep_dict(vary={"manipulator.platform_side_m": [0.04, 0.05, 0.06, 0.07]},
                                                   methods=["ppmp"]))
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "prpr_nlp", "sweep", str(f), "--out", str(out), "--workers", "1"],
                         env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.time() + 120
        while not (out / "points" / "platform_side_m=0.04").is_dir():
            assert p.poll() is None, p.communicate()
            assert time.time() < deadline
            time.sleep(0.1)
        children = _children(p.pid)
        assert children  # the local cluster's worker process(es)
        os.killpg(p.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the sweep and its cluster's workers
        _, err = p.communicate(timeout=60)
    finally:
        stop([p])
    assert p.returncode == 130, err
    assert "interrupted: " in err and "rerun with --resume" in err
    assert "Traceback" not in err and "WARNING" not in err, err  # the workers leave Ctrl-C to the sweep
    done = sorted(d.name for d in (out / "points").iterdir())
    assert "platform_side_m=0.04" in done and len(done) < 4  # finished points kept, no temporary folder left
    rows = (out / "sweep.csv").read_text().splitlines()[1:]
    assert len(rows) == 2 * len(done)
    deadline = time.time() + 20
    while any(_alive(c) for c in children):
        assert time.time() < deadline, "the local cluster's workers outlived the sweep"
        time.sleep(0.2)


def test_a_failing_task_is_recorded_and_the_sweep_goes_on(tmp_path):
    from dataclasses import replace

    from prpr_nlp.io.scenario import CaseSpec
    from prpr_nlp.sweep.spec import Point, SweepSpec

    spec = load_sweep(sweep_dict(vary={"manipulator.platform_side_m": [0.05]}, methods=["ppmp"]))
    good = spec.points[0].scenario.cases[0]
    bad = CaseSpec("no_such_method", good.manipulator, "no-such-method", good.fixed, good.initial, None)
    point = replace(spec.points[0], scenario=replace(spec.points[0].scenario, cases=(bad, good)))
    broken = SweepSpec(name="broken", keys=spec.keys, mode=spec.mode, points=(point,), hash="x")
    assert isinstance(point, Point)
    lines = []
    res = prpr_nlp.sweep(broken, tmp_path / "out", workers=1, progress=lines.append)
    cases = res.points[point.id].cases
    assert cases[0].status.startswith("failed: ") and cases[0].kind is prpr_nlp.Status.FAILED
    assert cases[1].ok
    assert any(line.startswith("warning: point platform_side_m=0.05, case no_such_method: failed: ")
               for line in lines)
    on_disk = prpr_nlp.load_results(tmp_path / "out" / "points" / point.id)
    assert [c.status for c in on_disk] == [c.status for c in cases]
    assert "failed: " in (tmp_path / "out" / "sweep.csv").read_text()


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT:group"])
def test_a_signal_while_the_local_cluster_starts_stops_the_sweep(tmp_path, sig):
    """A SIGTERM while the local cluster launches its worker stops the sweep with 130 and one line, and the
    cluster is closed (was: a cluster half started, whose closing at exit failed with a traceback). A Ctrl-C
    there, to the whole process group, the same (was: ignored there, the sweep ran to its end, exit 0); that the
    workers never get SIGINT is test_ctrl_c_exits_130_keeps_finished_points_and_stops_the_cluster's."""
    f = write_yaml(tmp_path / "s.yaml", sweep_dict(methods=["ppmp"]))
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", SIGNAL_WHILE_SPAWNING, sig, "sweep", str(f), "--out", str(out),
                          "--workers", "1"], env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        _, err = p.communicate(timeout=120)
    finally:
        stop([p])
    assert p.returncode == 130, err
    assert err.strip().splitlines() == [f"interrupted: 0 of 3 points written to {out}/points; rerun with --resume "
                                        "to finish"], err
    deadline = time.time() + 20
    while _processes(3, p.pid, zombies=False):  # the cluster's worker and nanny processes, by the sweep's session
        assert time.time() < deadline, f"left running: {_processes(3, p.pid, zombies=False)}"
        time.sleep(0.2)


def test_resume_runs_again_a_point_whose_files_no_longer_bear_out_its_figures(tmp_path):
    """As run --resume: an edited figure in a point's summary.json, or a cut CSV, and the point is run
    again (before, both were kept: the edited figure went into sweep.csv as the lowest force)."""
    f = write_yaml(tmp_path / "s.yaml", sweep_dict(vary={"manipulator.platform_side_m": [0.05, 0.06]},
                                                   methods=["ppmp"]))
    out = tmp_path / "out"
    prpr_nlp.sweep(f, out, workers=1)
    strip = lambda text: [line.rsplit(",", 1)[0] for line in text.splitlines()]  # but the wall times
    before = strip((out / "sweep.csv").read_text())
    a, b = (out / "points" / pid for pid in ("platform_side_m=0.05", "platform_side_m=0.06"))
    doc = json.loads((a / "summary.json").read_text())
    doc["cases"][0]["max_force_N"] = 1.0
    (a / "summary.json").write_text(json.dumps(doc))
    csv = b / json.loads((b / "summary.json").read_text())["cases"][1]["steps_csv"]
    csv.write_text("".join(csv.read_text().splitlines(keepends=True)[:11]))
    lines = []
    prpr_nlp.sweep(f, out, workers=1, resume=True, progress=lines.append)
    assert not any(line.startswith("resuming:") for line in lines), lines  # no point kept
    assert strip((out / "sweep.csv").read_text()) == before


def test_a_task_dask_lost_is_a_case_whose_worker_died_and_another_failure_is_kept():
    """A task Dask gave up on (KilledWorker) or lost with its scheduler (FutureCancelledError) is a case whose
    worker died, as with run (resume runs it again: verified_case never keeps one); a task that raised is
    ``failed: <error>``, repeatable."""
    from distributed import KilledWorker
    from distributed.client import FutureCancelledError

    from prpr_nlp.io.folder import WORKER_DIED
    from prpr_nlp.sweep.engine import failed_case

    case = load_sweep(sweep_dict()).points[0].scenario.cases[0]
    from types import SimpleNamespace

    lost = (KilledWorker("prpr-x", SimpleNamespace(address="tcp://w"), 3),
            FutureCancelledError("prpr-x", "scheduler-connection-lost"))
    for exc in lost:
        r = failed_case(case, exc)
        assert r.status == WORKER_DIED and r.message.startswith(type(exc).__name__ + ": ") and not r.steps_csv
    r = failed_case(case, ModuleNotFoundError("No module named 'prpr_nlp'"))
    assert r.status == "failed: ModuleNotFoundError" and "prpr_nlp" in r.message


@pytest.mark.parametrize("make,message", [
    (lambda out: (out / "summary.json").write_text("{}"), r"out: is a run's results folder"),
    (lambda out: (out / "sweep.json").write_text(json.dumps({"name": "t", "hash": "another", "mode": "product",
                                                             "keys": [], "points": []})),
     r"out: holds another sweep's results"),
    (lambda out: (out / "sweep.json").write_text('{"hash": "another"}'), r"out: holds another sweep's results"),
    (lambda out: (out / "points").write_text(""), r"out: points in the folder is not a folder"),
    (lambda out: (out / "sweep.csv").mkdir(), r"out: sweep.csv in the folder is not a regular file"),
])
def test_a_sweep_folder_of_the_wrong_kind_is_refused_and_left_alone(tmp_path, make, message):
    out = tmp_path / "out"
    out.mkdir()
    make(out)
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(ScenarioError, match=message):
        prpr_nlp.sweep(sweep_dict(methods=["ppmp"]), out, workers=1)
    assert sorted(p.name for p in out.iterdir()) == before


def test_a_sweep_folder_in_use_an_empty_name_and_too_many_poses_are_refused(tmp_path):
    from prpr_nlp.io.output_folder import FolderLock

    out = tmp_path / "out"
    lock = FolderLock(out, "out").acquire()
    try:
        with pytest.raises(ScenarioError, match="out: is in use by another run"):
            prpr_nlp.sweep(sweep_dict(methods=["ppmp"]), out, workers=1)
    finally:
        lock.release()
    for name in ("", " "):
        with pytest.raises(ScenarioError, match="out: must name a folder"):
            prpr_nlp.sweep(sweep_dict(methods=["ppmp"]), name, workers=1)
    with pytest.raises(ScenarioError, match=r"points\[0\] \(poses=30000\): trajectory: 30000 poses exceed"):
        prpr_nlp.sweep(sweep_dict(vary={"trajectory.poses": [30000]}, methods=["ppmp"]), tmp_path / "big", workers=1)
    assert not (tmp_path / "big").exists()


@pytest.fixture(scope="module")
def finished_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("finished") / "out"
    prpr_nlp.sweep(sweep_dict(vary={"manipulator.platform_side_m": [0.05, 0.06]}, methods=["ppmp"]), out, workers=1)
    return out


def _csv_edit(f):
    def edit(out):
        lines = (out / "sweep.csv").read_text().splitlines()
        (out / "sweep.csv").write_text("\n".join(f(lines)) + "\n")
    return edit


@pytest.mark.parametrize("damage", [
    lambda out: (out / "sweep.csv").write_text(""),
    lambda out: (out / "sweep.csv").write_text("garbage,here\n1,2\n"),
    lambda out: (out / "sweep.csv").write_bytes(b"\xff\xfe\x00bad"),
    _csv_edit(lambda ls: [ls[0], ls[1].replace(",ok,", ",ok,extra,")] + ls[2:]),
    _csv_edit(lambda ls: [ls[0], ",".join("many" if name == "max_force_N" else v for name, v in
                                          zip(ls[0].split(","), ls[1].split(",")))] + ls[2:]),
    _csv_edit(lambda ls: [ls[0], "no_such_point" + ls[1][ls[1].index(","):]] + ls[2:]),
    lambda out: (out / "sweep.json").write_text(json.dumps(
        json.loads((out / "sweep.json").read_text()) | {"points": [{"id": 5}]})),
])
def test_plot_of_a_damaged_sweep_folder_is_one_line_and_leaves_its_files(tmp_path, finished_sweep, capsys, damage):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(finished_sweep, out)
    damage(out)
    md = (out / "sweep.md").read_text()
    assert main(["plot", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert (out / "sweep.md").read_text() == md


def test_a_port_that_never_answers_is_given_up_in_bounded_time(tmp_path, monkeypatch):
    """A listener that accepts and never speaks Dask's protocol held the client's handshake for minutes;
    now the sweep gives up a few seconds after its connect timeout, one line, nothing written."""
    import socket as sock

    from prpr_nlp.sweep import engine

    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 1)
    with sock.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(5)
        t0 = time.time()
        with pytest.raises(ScenarioError, match="scheduler: cannot connect to the Dask scheduler"):
            prpr_nlp.sweep(sweep_dict(methods=["ppmp"]), tmp_path / "o", scheduler=f"tcp://127.0.0.1:{s.getsockname()[1]}")
        assert time.time() - t0 < 30
    assert not (tmp_path / "o").exists()


def test_workers_are_capped_at_the_cases_and_numpy_integers_pass(tmp_path):
    """``--workers 1000000000`` started that many Dask workers (6 GB in 16 s, SIGTERM unheard); as ``run --jobs``,
    the local cluster has no more workers than the sweep has cases. ``workers=np.int64(1)`` was refused."""
    import numpy as np

    one = sweep_dict(vary={"manipulator.platform_side_m": [0.05]}, methods=["ppmp"])
    one["base"]["cases"] = [{"method": "ppmp", "fixed": ["11", "31"]}]
    lines = []
    res = prpr_nlp.sweep(one, tmp_path / "a", workers=10 ** 9, progress=lines.append)
    assert all(c.ok for p in res.points.values() for c in p.cases)
    assert any(line.startswith("started a local Dask cluster of 1 worker process(es)") for line in lines), lines
    res = prpr_nlp.sweep(one, tmp_path / "b", workers=np.int64(1))
    assert all(c.ok for p in res.points.values() for c in p.cases)
