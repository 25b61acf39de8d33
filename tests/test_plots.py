"""Figures of a results folder: files written, valid images, and the plotted data are the results' data."""

import dataclasses
import shutil

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402
import pytest  # noqa: E402

from conftest import run_cli, spiral_dict, write_yaml  # noqa: E402
import prpr_nlp  # noqa: E402
from prpr_nlp.reporting import plots  # noqa: E402
from prpr_nlp.reporting.paper import SEED_CASE_STUDY, TABLE1  # noqa: E402

CASES = [
    {"manipulator": "3-RPR", "method": "evaluate"},
    {"method": "evaluate", "initial_rho1_m": [0.29, 0.29, 0.29]},
    {"method": "ppmp", "fixed": ["11", "21"], "initial": "given", "initial_rho1_m": [0.29, 0.29, 0.29]},
    {"method": "ppmp", "fixed": ["11"], "initial": "given", "initial_rho1_m": [0.01, 0.239, 0.28]},
]
IDS = ["rpr_evaluate", "evaluate_fixed-11-21-31", "ppmp_fixed-11-21", "ppmp_fixed-11"]
PER_CASE = ("forces", "lengths", "velocities", "accelerations")
FIGURES = ({"workspace.png", "comparison.png", "manipulator.png", "landscape_fixed-11-21.png",
            "landscape_fixed-11.png"} | {f"{c}_{w}.png" for c in IDS for w in PER_CASE})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plots")
    d = spiral_dict(poses=101, cases=CASES)
    d["trajectory"]["beta_end_deg"] = 45
    f = write_yaml(tmp / "short.yaml", d)
    out = tmp / "results"
    p = run_cli("run", f, "--out", out, "--plots")
    assert p.returncode == 0, p.stderr
    return out, p, prpr_nlp.load_results(out)


def _expected(res):
    """Every figure, and the GIF of the case the figures show off: the best ok optimised case here."""
    show = min((c for c in res.cases if c.ok and c.method != "evaluate"), key=lambda c: c.max_force_N)
    return FIGURES | {f"{show.case}.gif"}


def _by_gid(fig):
    return {line.get_gid(): line for ax in fig.axes for line in ax.get_lines() if line.get_gid()}


def _check_png(path):
    raw = path.read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n", path
    assert len(raw) > 10_000, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[1] >= 400 and img.shape[0] >= 300, (path, img.shape)
    assert img[..., :3].std() > 0.05, f"{path.name} looks empty"


def test_run_with_plots_writes_every_figure(run):
    out, p, res = run
    figs = out / "figures"
    expected = _expected(res)
    assert {f.name for f in figs.iterdir()} == expected  # no temporary file left either
    for f in sorted(figs.glob("*.png")):
        _check_png(f)
    gif = next(figs.glob("*.gif"))
    assert gif.read_bytes()[:6] == b"GIF89a"
    with Image.open(gif) as im:
        assert 2 <= im.n_frames <= plots.MAX_FRAMES and im.size[0] >= 400
    # run's own messages are kept; the figures add one line
    err = p.stderr.splitlines()
    # one progress line per case, counted as cases finish (with --jobs, in any order)
    progress = [line for line in err if line.startswith("[")]
    assert sorted(line.split("]")[0] for line in progress) == ["[1/4", "[2/4", "[3/4", "[4/4"]
    assert sorted(line.split(" ")[1].rstrip(":") for line in progress) == sorted(IDS)
    assert err[-2] == f"wrote {out}/summary.json (4 cases)"
    assert err[-1] == f"wrote {len(expected)} figures to {out}/figures"


@pytest.mark.parametrize("cid", IDS)
def test_per_case_figures_plot_the_csv_columns(run, cid):
    _, _, res = run
    case = res.case(cid)
    steps = case.steps
    t = steps["t_s"]
    cols = [f"{i}{j}" for j in (1, 2) for i in (1, 2, 3)]
    if case.manipulator == "3-RPR":
        cols = cols[3:]
    fig = plots.forces_figure(case)
    lines = _by_gid(fig)
    for c in cols:
        assert np.array_equal(lines[f"tau{c}_N"].get_xdata(), t)
        assert np.array_equal(lines[f"tau{c}_N"].get_ydata(), steps[f"tau{c}_N"])
    assert "N" in fig.axes[0].get_ylabel() and "(s)" in fig.axes[0].get_xlabel() and cid in fig.axes[0].get_title()
    # Table 1's metric is marked where it is reached
    mark = lines["max_force"]
    assert abs(mark.get_ydata()[0]) == pytest.approx(case.max_force_N, rel=1e-12)
    assert f"max force {case.max_force_N:.1f} N" in mark.get_label()
    plt.close(fig)

    fig = plots.lengths_figure(case)
    lines = _by_gid(fig)
    for c in cols:
        assert np.array_equal(lines[f"rho{c}_m"].get_ydata(), steps[f"rho{c}_m"])
    assert set(lines["stroke_min"].get_ydata()) == {0.01} and set(lines["stroke_max"].get_ydata()) == {0.29}
    plt.close(fig)

    v = {c: np.diff(steps[f"rho{c}_m"]) / np.diff(t) for c in cols}
    fig = plots.velocities_figure(case)
    lines = _by_gid(fig)
    for c in cols:
        assert np.array_equal(lines[f"rho{c}_m"].get_ydata(), v[c])
        assert np.array_equal(lines[f"rho{c}_m"].get_xdata(), (t[1:] + t[:-1]) / 2)
    assert set(lines["speed_max"].get_ydata()) == {0.15} and set(lines["speed_min"].get_ydata()) == {-0.15}
    assert "m/s" in fig.axes[0].get_ylabel()
    plt.close(fig)

    tm = (t[1:] + t[:-1]) / 2
    fig = plots.accelerations_figure(case)
    lines = _by_gid(fig)
    for c in cols:
        assert np.array_equal(lines[f"rho{c}_m"].get_ydata(), np.diff(v[c]) / np.diff(tm))
        assert np.array_equal(lines[f"rho{c}_m"].get_xdata(), t[1:-1])
    plt.close(fig)


def test_time_figures_carry_the_pose_index_and_say_what_a_case_is(run):
    _, _, res = run
    case = res.case("ppmp_fixed-11")
    fig = case.plot("forces")
    ax = fig.axes[0]
    top = [c for c in ax.get_children() if type(c).__name__ == "SecondaryAxis"]
    assert len(top) == 1 and top[0].get_xlabel() == "pose index k"
    # the second axis maps time to the pose index: pose 60 sits at t_60
    assert top[0]._functions[0](case.t[60]) == pytest.approx(60.0)
    assert "ppmp, 11 held, printed start" in ax.get_title()
    plt.close(fig)
    assert "3-RPR" in plots.forces_figure(res.case("rpr_evaluate")).axes[0].get_title()
    plt.close("all")


def test_singularity_crossings_are_marked(run):
    """A sign change of det(J2) between rows k and k+1 is a vertical line at the middle of that step,
    and on the forces figure a crossing's unbounded force is an arrow, not a number on the axis."""
    _, _, res = run
    case = res.case("ppmp_fixed-11")
    assert case.singularity_crossings == 0
    fig = plots.forces_figure(case)
    assert not [g for g in _by_gid(fig) if g.startswith("crossing_")]
    plt.close(fig)
    steps = dict(case.steps)
    det = steps["det_J2"].copy()
    det[40:] = -det[40:]
    steps["det_J2"] = det
    crossed = dataclasses.replace(case, steps=steps, singularity_crossings=1, max_force_between_steps_N=3e16)
    t = steps["t_s"]
    for make in (plots.forces_figure, plots.lengths_figure, plots.velocities_figure, plots.accelerations_figure):
        fig = make(crossed)
        marks = {g: line for g, line in _by_gid(fig).items() if g.startswith("crossing_")}
        assert list(marks) == ["crossing_39"]
        assert np.allclose(marks["crossing_39"].get_xdata(), (t[39] + t[40]) / 2)
        plt.close(fig)
    fig = plots.forces_figure(crossed)
    ax = fig.axes[0]
    assert [a.get_gid() for a in ax.texts] == ["spike_39"]
    assert any("unbounded between poses" in lab for lab in ax.get_legend_handles_labels()[1])
    assert ax.get_ylim()[1] < 1e4  # the axis stays readable
    plt.close(fig)


def test_workspace_and_manipulator(run):
    _, _, res = run
    case = res.case("ppmp_fixed-11")
    steps = case.steps
    fig = plots.workspace_figure(res, case)
    traj = _by_gid(fig)["trajectory"]
    assert np.array_equal(traj.get_xdata(), steps["x_m"]) and np.array_equal(traj.get_ydata(), steps["y_m"])
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    plt.close(fig)
    # every pose of the trajectory is in the 3-RPR workspace (the scenario checked it when it ran)
    X, Y, margin, _, _ = plots.workspace_grid(res.scenario, float(steps["phi_rad"][0]))
    ix = np.clip(np.searchsorted(X[0], steps["x_m"]), 0, X.shape[1] - 1)
    iy = np.clip(np.searchsorted(Y[:, 0], steps["y_m"]), 0, Y.shape[0] - 1)
    assert np.all(margin[iy, ix] > -0.005)
    fig = plots.manipulator_figure(case)
    assert len([a for a in fig.axes if a.get_visible()]) == 4
    plt.close(fig)
    fig, ax = plt.subplots()
    assert case.plot("manipulator", ax=ax) is fig and len(fig.axes) == 1
    plt.close(fig)


def test_showcase_is_the_best_whole_trajectory_solution(run):
    _, _, res = run
    cases = list(res.cases)
    best = min((c for c in cases if c.ok and c.method != "evaluate"), key=lambda c: c.max_force_N)
    assert plots.showcase(cases) is best
    g1 = dataclasses.replace(best, case="global_a", method="global", max_force_N=300.0)
    g2 = dataclasses.replace(best, case="global_b", method="global", max_force_N=250.0)
    assert plots.showcase(cases + [g1, g2]) is g2


def test_landscapes_mark_the_csv_configuration(run):
    _, _, res = run
    one = res.case("ppmp_fixed-11-21")
    st = one.steps
    tau = one.tau
    kmax = int(np.argmax(np.abs(tau).max(axis=1)))
    assert plots.default_poses(st) == [0, 50] + ([kmax] if kmax not in (0, 50) else [])
    fig = plots.landscape_figure(res, ("11", "21"), poses=[0, 50])
    lines = _by_gid(fig)
    for k in (0, 50):
        mark = lines[f"case_ppmp_fixed-11-21_k{k}"]
        assert mark.get_xdata()[0] == st["rho31_m"][k]
        assert mark.get_ydata()[0] == pytest.approx(np.sum(tau[k] ** 2), rel=1e-12)
        # the model's landscape passes through the case's configuration
        curve = lines[f"objective_k{k}"]
        on_curve = np.interp(st["rho31_m"][k], curve.get_xdata(), curve.get_ydata())
        assert on_curve == pytest.approx(np.sum(tau[k] ** 2), rel=2e-3)
        assert any(g.startswith(f"singular_k{k}_") for g in lines)  # this pose has a singular rho31
    assert "(m)" in fig.axes[0].get_xlabel() and "N$^2$" in fig.axes[0].get_ylabel()
    plt.close(fig)
    fig = plots.landscape_figure(res, ("11",), poses=[0])
    mark = _by_gid(fig)["case_ppmp_fixed-11_k0"]
    assert (mark.get_xdata()[0], mark.get_ydata()[0]) == (0.239, 0.28)
    ax = fig.axes[0]
    assert ax.collections, "contours drawn"
    assert ax.texts, "contours labelled"
    plt.close(fig)
    # the stroke-infeasible part of a grid is shaded (none on this short spiral: a made-up one)
    from prpr_nlp.reporting.plots import landscape

    A, B = np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 5))
    fig, ax = plt.subplots()
    landscape._draw_2d(ax, 0, A, B, 1e4 + A + B, A - 0.5, A > 0.7, [1, 2], 4.0, 7.0)
    assert any("stroke-infeasible" in lab for lab in ax.get_legend_handles_labels()[1])
    plt.close(fig)
    # no landscape for 0 or 3 DOKR
    assert plots.landscape_figure(res, ("11", "21", "31")) is None
    assert plots.landscape_figure(res, ()) is None


def test_comparison_bars_are_the_summary(run):
    _, _, res = run
    fig = plots.comparison_figure(res)
    bars = {p.get_gid(): p for ax in fig.axes for p in ax.patches if p.get_gid()}
    for c in res.cases:
        assert bars[f"bar_max_force_N_{c.case}"].get_height() == c.max_force_N
        assert bars[f"bar_energy_J_{c.case}"].get_height() == c.energy_J
    # this short spiral is not the paper's case study: no Table 1 markers, and the title says why
    assert not [g for g in _by_gid(fig) if g.startswith("paper_")]
    assert "not the paper's case study, it differs in trajectory." in fig.get_suptitle()
    plt.close(fig)
    seed = prpr_nlp.RunResult(scenario={**res.scenario, **SEED_CASE_STUDY}, cases=res.cases)
    fig = plots.comparison_figure(seed)
    paper = _by_gid(fig)
    assert paper["paper_max_force_N_11-21_paper"].get_ydata()[0] == next(r[3] for r in TABLE1 if r[1] == ("11", "21"))
    assert paper["paper_energy_J_none_[16]"].get_ydata()[0] == TABLE1[0][5]
    plt.close(fig)


def test_plot_subcommand_redraws(run, tmp_path):
    out, _, res = run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("figures"))
    p = run_cli("plot", copy, "--quiet")
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert {f.name for f in (copy / "figures").iterdir()} == _expected(res)
    p = run_cli("plot", copy, "--format", "pdf", "--cases", "ppmp_fixed-11")
    assert p.returncode == 0, p.stderr
    pdfs = sorted(f.name for f in (copy / "figures").glob("*.pdf"))
    assert pdfs == sorted({"workspace.pdf", "comparison.pdf", "manipulator.pdf", "landscape_fixed-11.pdf"}
                          | {f"ppmp_fixed-11_{w}.pdf" for w in PER_CASE})
    for f in pdfs:
        assert (copy / "figures" / f).read_bytes()[:5] == b"%PDF-"
    assert p.stderr.strip() == f"wrote {len(pdfs) + 1} figures to {copy}/figures"


def test_landscape_poses_from_the_command_line(run, tmp_path):
    out, _, _ = run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("figures"))
    p = run_cli("plot", copy, "--quiet", "--cases", "ppmp_fixed-11-21", "--landscape-poses", "10,70")
    assert p.returncode == 0, p.stderr
    for bad in ("x", "", "-1"):
        p = run_cli("plot", copy, "--landscape-poses", bad)
        assert p.returncode == 2 and p.stderr.startswith("error: --landscape-poses:"), p.stderr
    p = run_cli("plot", copy, "--cases", "")
    assert p.returncode == 2 and p.stderr.startswith("error: --cases: names no case"), p.stderr


def test_bad_results_folder_is_one_line_and_status_2(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "summary.json").write_text("{not json")
    cases = {
        tmp_path / "nope": f"error: results: not a folder, got '{tmp_path / 'nope'}'",
        tmp_path / "empty": f"error: results: not a results folder (no summary.json), got '{tmp_path / 'empty'}'",
        tmp_path / "broken": "error: results: cannot read summary.json",
    }
    for d, message in cases.items():
        p = run_cli("plot", d)
        assert p.returncode == 2, p.stderr
        assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
        assert p.stderr.strip().startswith(message)
    assert not (tmp_path / "empty" / "figures").exists()
