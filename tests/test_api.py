"""The documented Python API, used as a researcher's script would use it."""

from dataclasses import replace
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SPIRAL, spiral_dict
import prpr_nlp
from prpr_nlp.evaluation.case_result import Status


def test_a_script_using_only_the_documented_api(tmp_path):
    """The issue's script: evaluate at 0.29 m and the 3-RPR on the seed spiral, ppmp on the quick start."""
    sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "spiral.yaml")
    held = prpr_nlp.solve(sc, method="evaluate", fixed=["11", "21", "31"], initial_rho1_m=[0.29, 0.29, 0.29])
    assert held.ok and held.kind is Status.OK
    assert held.max_force_N == pytest.approx(387.3, abs=1.0) and held.energy_J == pytest.approx(197.9, abs=2.0)
    rpr = prpr_nlp.solve(sc, method="evaluate", manipulator="3-RPR")
    assert rpr.max_force_N == pytest.approx(666.4, abs=1.0)
    qs = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "quickstart.yaml")
    res = prpr_nlp.solve(qs, method="ppmp", fixed=["11", "31"])
    assert isinstance(res.tau, np.ndarray) and res.tau.shape == (101, 6)
    assert isinstance(res.rho1, np.ndarray) and res.rho1.shape == (101, 3)
    assert np.ptp(res.rho1[:, [0, 2]], axis=0).max() == 0.0  # 11 and 31 held
    assert res.max_force_N == pytest.approx(np.abs(res.tau).max(), rel=1e-12)
    fig = res.plot("forces")
    fig.savefig(tmp_path / "forces.png")
    assert (tmp_path / "forces.png").stat().st_size > 10_000


def test_load_results_gives_the_numbers_of_the_run_that_wrote_the_folder(tmp_path):
    d = spiral_dict(41)
    d["cases"] = [{"manipulator": "3-RPR", "method": "evaluate"},
                  {"method": "ppmp", "fixed": ["21"], "initial": "given", "initial_rho1_m": [0.259, 0.29, 0.017]}]
    mem = prpr_nlp.run(prpr_nlp.load_scenario(d), out=tmp_path / "out")
    back = prpr_nlp.load_results(tmp_path / "out")
    assert back.scenario == mem.scenario
    for a, b in zip(mem, back):
        assert a.summary() == b.summary()
        for name in ("t", "rho1", "rho2", "tau", "det_J2"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert "ppmp_fixed-21" in back.table() and back.case("ppmp_fixed-21").ok


def test_load_results_from_a_folder_the_command_line_wrote(tmp_path):
    d = spiral_dict(41)
    d["cases"] = [{"method": "ppmp", "fixed": ["11", "31"]}]
    (tmp_path / "s.yaml").write_text(__import__("yaml").safe_dump(d))
    p = subprocess.run([sys.executable, "-m", "prpr_nlp", "run", str(tmp_path / "s.yaml"), "--out",
                        str(tmp_path / "out"), "--quiet"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    import json

    entry = json.loads((tmp_path / "out" / "summary.json").read_text())["cases"][0]
    res = prpr_nlp.load_results(tmp_path / "out").case(0)
    assert (res.max_force_N, res.energy_J, res.status) == (entry["max_force_N"], entry["energy_J"], entry["status"])
    # and equals the same case solved in memory
    again = prpr_nlp.solve(prpr_nlp.load_scenario(d), method="ppmp", fixed=["11", "31"])
    assert again.max_force_N == res.max_force_N and again.energy_J == res.energy_J


def test_import_changes_no_environment_variable_and_no_backend():
    code = ("import os, sys; env = dict(os.environ); import prpr_nlp; "
            "sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / 'quickstart.yaml', "
            "solver={'certify_bound': False}); "  # the environment, not the bound (seconds with three held)
            "prpr_nlp.solve(sc, method='global', fixed=['11', '21', '31']); "
            "assert dict(os.environ) == env, set(os.environ.items()) ^ set(env.items()); "
            "assert 'matplotlib' not in sys.modules, 'solving loads no matplotlib'")
    env = {k: v for k, v in os.environ.items() if k not in ("MPLBACKEND", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    code = ("import matplotlib; matplotlib.use('svg'); import prpr_nlp; "
            "from prpr_nlp.reporting import plots; assert matplotlib.get_backend() == 'svg'")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr


def test_cases_by_id_and_index_and_overrides():
    sc = prpr_nlp.load_scenario(SPIRAL, trajectory={"poses": 41}, solver={"seed": 3})
    assert sc.trajectory["poses"] == 41 and sc.trajectory["kind"] == "spiral" and sc.solver["seed"] == 3
    assert sc.case("global_fixed-none") is sc.cases[[c.id for c in sc.cases].index("global_fixed-none")]
    assert sc.case(0) is sc.cases[0] and sc.case(-1) is sc.cases[-1]
    with pytest.raises(KeyError, match="no case 'nope'"):
        sc.case("nope")
    with pytest.raises(IndexError, match="out of range"):
        sc.case(99)
    assert prpr_nlp.Scenario.from_dict(spiral_dict(41)) == prpr_nlp.load_scenario(spiral_dict(41))
    one = prpr_nlp.solve(sc, method="ppmp", case="printed_21")
    assert one.case == "printed_21" and one.initial == "given"
    # one held actuator may be given as a string
    assert prpr_nlp.solve(sc, method="ppmp", fixed="21", initial="given",
                          initial_rho1_m=[0.259, 0.29, 0.017]).fixed == ["21"]


@pytest.mark.parametrize("call,error,match", [
    (lambda sc: prpr_nlp.solve(sc, method="nope"), prpr_nlp.ScenarioError, r"^method: must be one of"),
    (lambda sc: prpr_nlp.solve(sc, method="ppmp", fixed=["12"]), prpr_nlp.ScenarioError,
     r'^fixed\[0\]: must be "11", "21" or "31"'),
    (lambda sc: prpr_nlp.solve(sc, method="ppmp", bogus=1), prpr_nlp.ScenarioError, r"^bogus: unknown key"),
    (lambda sc: prpr_nlp.solve(sc, method="evaluate"), ValueError, "initial_rho1_m: is required"),
    (lambda sc: prpr_nlp.run(sc, methods=["nope"]), prpr_nlp.ScenarioError, "methods: unknown method"),
    (lambda sc: prpr_nlp.run(sc, jobs=0), prpr_nlp.PrprError, "jobs: must be at least 1"),
    (lambda sc: prpr_nlp.run(sc, jobs=2.0), prpr_nlp.PrprError, "jobs: must be an integer, got 2.0"),
    (lambda sc: prpr_nlp.run(sc, progress=5), TypeError, "run: progress must be callable"),
    (lambda sc: prpr_nlp.solve("r.yaml", method="ppmp"), TypeError, "solve: scenario must be a Scenario.*'r.yaml'"),
    (lambda sc: prpr_nlp.run(None), TypeError, "run: scenario must be a Scenario"),
    (lambda sc: prpr_nlp.load_scenario(SPIRAL, manipulator={"base_side_m": -1}), prpr_nlp.ScenarioError,
     "manipulator.base_side_m: must be positive, got -1"),
    (lambda sc: prpr_nlp.load_results(ROOT / "nowhere"), prpr_nlp.ResultsError, "results: not a folder"),
    (lambda sc: prpr_nlp.solve(sc, method="evaluate", manipulator="3-RPR").plot("nope"), ValueError,
     "kind: must be one of forces, lengths"),
    # a hostile review's (2026-12-24): each was a raw TypeError, KeyError or IndexError, or silently accepted
    (lambda sc: prpr_nlp.run(sc, out="o", force="no"), prpr_nlp.ScenarioError, "^force: must be true or false"),
    (lambda sc: prpr_nlp.run(sc, out="o", resume=1), prpr_nlp.ScenarioError, "^resume: must be true or false"),
    (lambda sc: prpr_nlp.run(sc, resume=True), prpr_nlp.ScenarioError, "^resume: needs out"),
    (lambda sc: prpr_nlp.run(sc, out=5), prpr_nlp.ScenarioError, "^out: must be a folder path"),
    (lambda sc: prpr_nlp.run(sc, out=b"o"), prpr_nlp.ScenarioError, "^out: must be a folder path"),
    (lambda sc: prpr_nlp.run(sc, out="a\0b"), prpr_nlp.ScenarioError, "^out: must not hold a NUL"),
    (lambda sc: prpr_nlp.solve(sc, "ppmp", 11), prpr_nlp.ScenarioError, r"^fixed: must be a list of held"),
    (lambda sc: prpr_nlp.solve(sc, None, case="nope"), prpr_nlp.ScenarioError, "^case: no case of the scenario"),
    (lambda sc: prpr_nlp.solve(sc, None, case=True), prpr_nlp.ScenarioError, "^case: must be a case id"),
    (lambda sc: prpr_nlp.solve(sc, "evaluate", ["11"], manipulator="3-RPR"), prpr_nlp.ScenarioError,
     "^fixed: does not apply to the 3-RPR"),
    (lambda sc: prpr_nlp.load_scenario(None), TypeError, "^load_scenario: source must be a path, a mapping"),
    (lambda sc: prpr_nlp.load_scenario(b"s.yaml"), TypeError, "^load_scenario: source must be a path"),
    (lambda sc: prpr_nlp.run(replace(sc, cases=(replace(sc.cases[0], id="../../x"),)), out="o"),
     prpr_nlp.ScenarioError, r"^cases\[0\]\.id: may only hold"),
    (lambda sc: prpr_nlp.solve(replace(sc, name=None), "ppmp"), prpr_nlp.ScenarioError, "^name: must be"),
    (lambda sc: prpr_nlp.run(replace(sc, cases=["junk"])), prpr_nlp.ScenarioError, r"^cases\[0\]: must be a"),
])
def test_errors_subclass_builtins_and_name_the_key(call, error, match, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sc = prpr_nlp.load_scenario(SPIRAL, trajectory={"poses": 41})
    with pytest.raises(error, match=match):
        call(sc)
    assert not list(tmp_path.iterdir()) and not (tmp_path.parent / "x.csv").exists()  # nothing written


def test_numpy_integers_pass_where_integers_do():
    """``jobs=np.int64(1)`` was refused as not an integer while the scenario's keys take numpy numbers."""
    held = {"method": "evaluate", "fixed": ["11", "21", "31"], "initial_rho1_m": [0.2, 0.2, 0.2]}
    sc = prpr_nlp.load_scenario(SPIRAL, trajectory={"poses": 41}, cases=[held])
    assert prpr_nlp.run(sc, jobs=np.int64(1)).cases[0].ok
    assert prpr_nlp.solve(sc, "ppmp", [np.int64(11)]).fixed == ["11"]


def test_status_kinds_classify_every_status_text():
    assert Status.of("ok") is Status.OK
    assert Status.of("infeasible at pose 3") is Status.INFEASIBLE
    assert Status.of("budget reached (stage 2, Maximum_Iterations_Exceeded): best feasible solution kept") \
        is Status.BUDGET
    assert Status.of("failed: IPOPT Infeasible_Problem_Detected") is Status.FAILED
    assert Status.of("stage 2 failed (Restoration_Failed): best feasible solution kept") is Status.FAILED
    assert Status.of("interrupted") is Status.INTERRUPTED


def test_to_pandas_or_a_clear_import_error():
    sc = prpr_nlp.load_scenario(SPIRAL, trajectory={"poses": 41})
    res = prpr_nlp.solve(sc, method="evaluate", manipulator="3-RPR")
    pd = pytest.importorskip("pandas")
    df = res.to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == 41 and "tau12_N" in df
    code = ("import sys; sys.modules['pandas'] = None; import prpr_nlp; "
            "sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / 'quickstart.yaml'); "
            "r = prpr_nlp.solve(sc, method='evaluate', manipulator='3-RPR')\n"
            "try:\n    r.to_pandas()\nexcept ImportError as e:\n    print(e)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "needs pandas, which prpr_nlp does not install: pip install pandas" in p.stdout, p.stderr


def test_help_shows_numpy_style_docstrings():
    for f in (prpr_nlp.load_scenario, prpr_nlp.solve, prpr_nlp.run, prpr_nlp.load_results):
        doc = f.__doc__
        assert "Parameters" in doc or "Returns" in doc, f.__name__
    for f in (prpr_nlp.load_scenario, prpr_nlp.solve):
        assert "Examples" in f.__doc__


def test_the_api_reference_is_the_docstrings():
    p = subprocess.run([sys.executable, str(ROOT / "docs" / "make_api.py"), "--check"], capture_output=True, text=True)
    assert p.returncode == 0, "docs/api.md is out of date: run python docs/make_api.py"


def test_the_seed_defaults_have_one_source():
    """configs/spiral.yaml lists every key for the reader: each value is the schema's default, and the paper's
    case study (reporting.paper.SEED_CASE_STUDY, a reference) is what the schema resolves by default."""
    import yaml

    from prpr_nlp.io.schema import MANIPULATOR_KEYS, SOLVER_KEYS
    from prpr_nlp.reporting.paper import SEED_CASE_STUDY, differences_from_seed

    listed = yaml.safe_load(SPIRAL.read_text())
    for section, keys in (("manipulator", MANIPULATOR_KEYS), ("solver", SOLVER_KEYS)):
        for k, v in listed[section].items():
            assert v == keys[k][1], f"{section}.{k}: spiral.yaml says {v!r}, the schema's default is {keys[k][1]!r}"
    default = prpr_nlp.load_scenario({"cases": [{"method": "evaluate", "manipulator": "3-RPR"}]}).to_dict()
    assert differences_from_seed(default) == [] and set(SEED_CASE_STUDY) <= set(default)


def test_numpy_scalars_are_numbers_but_numpy_booleans_are_not():
    import numpy as np

    sc = prpr_nlp.load_scenario(SPIRAL, trajectory={"poses": np.int64(41), "speed_m_s": np.float64(0.005)})
    assert sc.to_dict()["trajectory"]["poses"] == 41 and type(sc.to_dict()["trajectory"]["poses"]) is int
    with pytest.raises(prpr_nlp.ScenarioError, match="trajectory.poses: must be a number"):
        prpr_nlp.load_scenario(SPIRAL, trajectory={"poses": np.bool_(True)})


def test_run_with_jobs_in_an_unguarded_script_says_how_to_mend_it(tmp_path):
    """spawn's workers import the calling script again; its top-level run(jobs=2) used to start a run of its own
    in every worker, which failed on the folder's lock, and the cases came back without a word why."""
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text(
        "import prpr_nlp\n"
        f"sc = prpr_nlp.load_scenario({str(SPIRAL)!r}, trajectory={{'poses': 41}},\n"
        "                            cases=[{'method': 'evaluate', 'initial_rho1_m': [0.29, 0.29, 0.29]},\n"
        "                                   {'method': 'ppmp', 'initial': 'given', 'initial_rho1_m': [0.2] * 3}])\n"
        f"print([c.status for c in prpr_nlp.run(sc, out={str(tmp_path / 'out')!r}, jobs=2).cases])\n")
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert "its top level must be guarded by 'if __name__ == \"__main__\":'" in p.stderr, p.stderr[-2000:]
    assert "ok" not in p.stdout  # the cases say their workers died; none is reported as solved
