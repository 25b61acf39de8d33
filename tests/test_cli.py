"""The command line: the seed scenario's numbers, the results contract, bad input."""

import json

import numpy as np
import pytest

from conftest import SPIRAL, recheck_case, run_cli, spiral_dict, write_yaml
from prpr_nlp.cli import main
from prpr_nlp.evaluation.case_result import SUMMARY_FIELDS
from prpr_nlp.evaluation.metrics import CSV_COLUMNS
from prpr_nlp.io import scenario as S
from prpr_nlp.io.files import read_steps_csv


@pytest.fixture(scope="module")
def seed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("seed") / "results"
    p = run_cli("run", SPIRAL, "--out", out, "--methods", "evaluate")
    assert p.returncode == 0, p.stderr
    return out, p


def _cases(out):
    return {c["case"]: c for c in json.loads((out / "summary.json").read_text())["cases"]}


def test_seed_scenario_reproduces_table1_evaluated_rows(seed_run):
    out, _ = seed_run
    cases = _cases(out)
    rpr, held = cases["rpr_evaluate"], cases["evaluate_fixed-11-21-31"]
    # Table 1: 666 N (printed energy is a misprint; 345 J recomputed), 387 N / 198 J.
    assert rpr["max_force_N"] == pytest.approx(666.4, abs=1.0)
    assert rpr["energy_J"] == pytest.approx(345.0, abs=2.0)
    assert held["max_force_N"] == pytest.approx(387.3, abs=1.0)
    assert held["energy_J"] == pytest.approx(197.9, abs=2.0)
    for c in (rpr, held):
        assert c["status"] == "ok" and c["singularity_crossings"] == 0


def test_results_contract(seed_run):
    out, p = seed_run
    doc = json.loads((out / "summary.json").read_text())
    sc = doc["scenario"]
    assert sc["manipulator"]["stroke_m"] == [0.01, 0.29] and sc["trajectory"]["poses"] == 801
    assert sc["solver"]["seed"] == 0
    for c in doc["cases"]:
        assert set(SUMMARY_FIELDS) <= set(c)
        assert c["manipulator"] in ("3-PRPR", "3-RPR")
        steps = read_steps_csv(out / c["steps_csv"])
        assert list(steps)[: len(CSV_COLUMNS)] == CSV_COLUMNS
        assert len(steps["k"]) == 801
    rpr = read_steps_csv(out / "cases" / "rpr_evaluate.csv")
    assert np.all(rpr["rho11_m"] == 0) and np.all(rpr["tau31_N"] == 0)
    header = (out / "summary.csv").read_text().splitlines()[0].split(",")
    assert header == list(SUMMARY_FIELDS)
    assert not list(out.rglob("*.tmp")), "no temporary file may be left behind"
    assert "[2/2]" in p.stderr


def test_reported_figures_recompute_from_the_csv(seed_run):
    """Max force and energy from the CSV alone, by the paper's definitions."""
    out, _ = seed_run
    scenario = json.loads((out / "summary.json").read_text())["scenario"]
    for c in _cases(out).values():
        s = recheck_case(c, out, scenario)
        F = np.column_stack([s["fx_N"], s["fy_N"], s["mz_Nm"]])
        assert np.all(np.isfinite(F))


def test_quiet_and_help(tmp_path):
    p = run_cli("run", SPIRAL, "--out", tmp_path / "r", "--quiet", "--methods", "evaluate")
    assert p.returncode == 0 and p.stderr == ""
    h = run_cli("run", "--help")
    assert h.returncode == 0 and "--methods" in h.stdout and "--quiet" in h.stdout


def _bad(d, *path_value):
    """Set nested key path (tuple) to value in the seed dict."""
    path, value = path_value
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


BAD = [
    ("unknown key", (("manipulator", "base_sid_m"), 0.3),
     "error: manipulator.base_sid_m: unknown key (allowed: base_side_m, platform_side_m, leg_angles_deg, "
     "stroke_m, max_speed_m_s), got 0.3"),
    ("wrong type", (("manipulator", "base_side_m"), "wide"),
     "error: manipulator.base_side_m: must be a number, got 'wide'"),
    ("min >= max", (("manipulator", "stroke_m"), [0.29, 0.01]),
     "error: manipulator.stroke_m: min must be below max, got [0.29, 0.01]"),
    ("negative length", (("manipulator", "platform_side_m"), -0.05),
     "error: manipulator.platform_side_m: must be positive, got -0.05"),
    ("nan", (("trajectory", "a_m"), float("nan")),
     "error: trajectory.a_m: must be finite, got nan"),
    ("unreachable pose", (("trajectory", "a_m"), 0.06),
     "error: trajectory: pose 276 at (-0.1103, 0.0887) m is outside the reachable workspace of the 3-RPR: "
     "leg 3 needs rho_32 = 0.2903 m, stroke [0.01, 0.29] m"),
    ("bad method", (("cases", 0, "method"), "magic"),
     "error: cases[0].method: must be one of evaluate, ppmp, ppmp-initial-pose, global, got 'magic'"),
    ("bad actuator", (("cases", 1, "fixed"), [11, 41]),
     "error: cases[1].fixed[1]: must be \"11\", \"21\" or \"31\", got 41"),
    ("start outside stroke", (("cases", 1, "initial_rho1_m"), [0.29, 0.29, 0.3]),
     "error: cases[1].initial_rho1_m[2]: must be within the stroke [0.01, 0.29], got 0.3"),
    ("start chosen by the method", (("cases", 2, "initial"), "given"),
     "error: cases[2].initial: ppmp-initial-pose chooses its own start, got 'given'"),
    ("guard on evaluate", (("cases", 1, "singularity_guard"), True),
     "error: cases[1].singularity_guard: applies to the PPMP methods only, got True"),
    ("missing section value", (("wrench", "force_sign"), 2),
     "error: wrench.force_sign: must be one of 1, -1, got 2"),
    ("grid list not a list", (("solver", "dp_start_grids_m"), 0.009),
     "error: solver.dp_start_grids_m: must be a list of at most 4 numbers, got 0.009"),
    ("grid cell negative", (("solver", "dp_start_grids_m"), [0.009, -0.01]),
     "error: solver.dp_start_grids_m[1]: must be positive, got -0.01"),
    ("grid too fine", (("solver", "dp_start_grids_m"), [1e-9]),
     "error: solver.dp_start_grids_m[0]: a DP grid of 280000001 points over the stroke [0.01, 0.29] m needs about "
     "2.62e+20 GiB for 801 poses (at most 4 GiB), got 1e-09"),
    ("grid twice", (("solver", "dp_start_grids_m"), [0.014]),
     "error: solver.dp_start_grids_m[0]: gives the same 21-point grid as solver.dp_grid_m, got 0.014"),
    ("main grid too fine", (("solver", "dp_grid_m"), 0.003),
     "error: solver.dp_grid_m: a DP grid of 94 points over the stroke [0.01, 0.29] m needs about "
     "9.91 GiB for 801 poses (at most 4 GiB), got 0.003"),
    ("segment DP grid zero", (("solver", "segment_dp_grid_m"), 0),
     "error: solver.segment_dp_grid_m: must be positive, got 0"),
    ("bound grid too fine", (("solver", "bound_grid_m"), 0.0001),
     "error: solver.bound_grid_m: a window of one DP cell (0.014 m) either side would hold 281 values a held "
     "length (at most 160), got 0.0001"),
    ("bound grid negative", (("solver", "bound_grid_m"), -0.002),
     "error: solver.bound_grid_m: must be positive, got -0.002"),
    ("certificate budget zero", (("solver", "certify_boxes"), 0),
     "error: solver.certify_boxes: must be positive, got 0"),
    ("certificate budget fractional", (("solver", "certify_boxes"), 2.5),
     "error: solver.certify_boxes: must be an integer, got 2.5"),
]


@pytest.mark.parametrize("label,change,message", BAD, ids=[b[0] for b in BAD])
def test_bad_scenarios_give_one_line_and_status_2(tmp_path, label, change, message):
    f = write_yaml(tmp_path / "bad.yaml", _bad(spiral_dict(), *change))
    out = tmp_path / "out"
    p = run_cli("run", f, "--out", out)
    assert p.returncode == 2
    assert p.stderr.strip() == message
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("refine, key, message", [
    (6, "segment_dp_grid_m", "error: solver.segment_dp_grid_m: a DP grid of 94 points over the stroke [0.01, 0.29] m "
                             "needs about 19.8 GiB for 801 poses (at most 4 GiB), got 0.003"),
    # with the refinement alone dp_grid_m's segment-aware DP runs too, on twice the knots
    (6, "dp_grid_m", "error: solver.dp_grid_m: a DP grid of 94 points over the stroke [0.01, 0.29] m needs about "
                     "19.8 GiB for 801 poses (at most 4 GiB), got 0.003"),
    (0, "dp_grid_m", "error: solver.dp_grid_m: a DP grid of 94 points over the stroke [0.01, 0.29] m needs about "
                     "9.91 GiB for 801 poses (at most 4 GiB), got 0.003"),
])
def test_a_segment_aware_dp_too_large_is_refused_where_it_runs(tmp_path, refine, key, message):
    """The segment-aware DPs run on the trajectory with every segment cut in two (the refinement alone): their
    knots are counted. Without the refinement ``segment_dp_grid_m`` never runs, and is not checked."""
    d = spiral_dict(refine=True)
    d["solver"].update({key: 0.003, "segment_refine": refine})
    out = tmp_path / "out"
    p = run_cli("run", write_yaml(tmp_path / "bad.yaml", d), "--out", out)
    assert (p.returncode, p.stderr.strip()) == (2, message) and not out.exists()
    d["solver"].update(segment_dp_grid_m=0.003, segment_refine=0, dp_grid_m=0.014)
    S.from_dict(d)  # accepted: nothing runs on that grid


def test_missing_file_and_invalid_yaml(tmp_path):
    out = tmp_path / "out"
    p = run_cli("run", tmp_path / "nope.yaml", "--out", out)
    assert (p.returncode, p.stderr.strip()) == (2, f"error: scenario: file not found, got '{tmp_path / 'nope.yaml'}'")
    f = tmp_path / "broken.yaml"
    f.write_text("name: x\nmanipulator: [1, 2\n")
    p = run_cli("run", f, "--out", out)
    assert p.returncode == 2
    assert p.stderr.strip() == (f"error: scenario: invalid YAML at line 3, column 1: expected ',' or ']', "
                                f"but got '<stream end>', got '{f}'")
    assert not out.exists()


def test_unknown_method_on_command_line(tmp_path):
    p = run_cli("run", SPIRAL, "--out", tmp_path / "o", "--methods", "evaluate,foo")
    assert p.returncode == 2
    assert p.stderr.strip() == ("error: --methods: unknown method (one of evaluate, ppmp, ppmp-initial-pose, "
                                "global), got 'foo'")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv,line", [
    (["run", "s.yaml", "--jobs", "abc"], "error: --jobs: invalid int value: 'abc' (see python -m prpr_nlp run --help)"),
    (["bogus"], "error: command: invalid choice: 'bogus'"),
    ([], "error: the following arguments are required: command (see python -m prpr_nlp --help)"),
    (["sweep"], "error: the following arguments are required: sweep"),
    (["run", "s.yaml", "--plot-format", "gif"], "error: --plot-format: invalid choice: 'gif'"),
])
def test_argument_errors_are_one_line(argv, line, capsys):
    """argparse's own errors printed the usage first (five lines for run): one line, as every other error."""
    with pytest.raises(SystemExit) as stop:
        main(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.startswith(line) and err.count("\n") == 1, err


def test_plot_of_no_folder_or_of_a_sweep_with_a_results_option_is_one_line(tmp_path, capsys):
    """``plot ""`` drew the current folder's figures; ``plot SWEEP --cases X`` ignored ``--cases``."""
    assert main(["plot", ""]) == 2
    assert capsys.readouterr().err == "error: dir: must name a results folder, got ''\n"
    (tmp_path / "sweep.json").write_text("{}")
    for option in ("--cases", "--landscape-poses"):
        assert main(["plot", str(tmp_path), option, "1"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {option}: applies to a results folder, not a sweep's") and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.json"]
