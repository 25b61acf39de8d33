"""The whole-trajectory NLP (method global): constraints, singularity consistency, formulations."""

import json

import numpy as np
import pytest

from conftest import run_cli, spiral_dict, write_yaml
from prpr_nlp.evaluation.metrics import max_force, pose_table, singularity_crossings
from prpr_nlp.io import scenario as S
from prpr_nlp.io.files import read_steps_csv
from prpr_nlp.methods.dp_initialiser import dp_paths, knot_poses, knot_windows, within_speed_limit
from prpr_nlp.methods.whole_trajectory import WholeTrajectoryNLP
from prpr_nlp.model import Model


def _short(poses=101):
    d = spiral_dict(poses)
    d["trajectory"]["beta_end_deg"] = (poses - 1) * 360 / 800  # the first poses of the seed spiral
    return d


def _check_csv(c, out, stroke=(0.01, 0.29), vmax=0.15):
    s = read_steps_csv(out / c["steps_csv"])
    rho = np.column_stack([s[f"rho{i}{j}_m"] for j in (1, 2) for i in (1, 2, 3)])
    tau = np.column_stack([s[f"tau{i}{j}_N"] for j in (1, 2) for i in (1, 2, 3)])
    assert rho.min() >= stroke[0] - 1e-6 and rho.max() <= stroke[1] + 1e-6
    v = np.diff(rho, axis=0) / np.diff(s["t_s"])[:, None]
    assert np.abs(v).max() <= vmax + 1e-6
    assert len(set(np.sign(s["det_J2"]))) == 1
    held = [int(f[0]) - 1 for f in c["fixed"]]
    assert np.ptp(rho[:, held], axis=0).max(initial=0) == 0.0
    assert c["max_force_N"] == pytest.approx(np.abs(tau).max(), rel=1e-12)
    return s


@pytest.mark.parametrize("formulation", ["condensed", "lifted"])
def test_global_short_trajectory_beats_or_matches_ppmp(tmp_path, formulation):
    d = _short()
    d["cases"] = [{"method": "global", "fixed": ["31"]}, {"method": "ppmp", "fixed": ["31"], "initial": "given",
                                                          "initial_rho1_m": [0.019, 0.182, 0.290]}]
    d["solver"].update(formulation=formulation)
    out = tmp_path / "out"
    p = run_cli("run", write_yaml(tmp_path / "s.yaml", d), "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr
    g, pp = json.loads((out / "summary.json").read_text())["cases"]
    assert g["status"] == "ok" and g["singularity_crossings"] == 0
    _check_csv(g, out)
    if pp["singularity_crossings"] == 0 and pp["status"] == "ok":
        assert g["max_force_N"] <= pp["max_force_N"] + 1e-6
    st = g["stats"]
    assert st["formulation"] == formulation and st["build_s"] > 0 and st["starts"]


def test_dp_paths_are_singularity_consistent_and_track_the_grid():
    sc = S.from_dict(_short(61) | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    model = Model(sc.manipulator.geometry)
    paths = dp_paths(model, tr, F, (), (0.01, 0.29), 0.15, 0.02, 0.002)
    knots = knot_poses(tr.dt, 0.15, 0.02)
    nearest = np.repeat(knots, np.diff(knot_windows(knots)))  # the knot that stands for each pose
    assert len(knots) < tr.n_poses and nearest.shape == (tr.n_poses,)
    assert paths
    for sign, (rho1, value) in paths.items():
        held = pose_table(model, tr, F, rho1[nearest])
        assert np.all(sign * held["det_J2"] >= 0.002)
        assert max_force(held) == pytest.approx(value, rel=1e-9)  # the DP's value: its knots' largest force
        fixed = within_speed_limit(rho1, tr.dt, 0.15, ())
        assert np.all(np.abs(np.diff(fixed, axis=0)) <= 0.15 * tr.dt[:, None] + 1e-12)
        # no leg turns by 90 degrees or more between poses: d_i(k) . d_i(k+1) >= 0
        ev = model.evaluate(tr.P, tr.phi, rho1, F)
        d = ev["B"] - ev["A"]
        assert np.all(np.sum(d[1:] * d[:-1], axis=1) >= -1e-15)


@pytest.mark.parametrize("poses", [41, 801, 3201])
def test_knots_leave_at_least_one_grid_cell_of_motion(poses):
    """The DP decides the path where the speed limit allows one cell since the last knot:
    at 3,201 poses a step allows a quarter of a cell, so most poses are no knot."""
    tr = S.from_dict(spiral_dict(poses) | {"cases": [{"method": "global"}]}).build_trajectory()
    knots = knot_poses(tr.dt, 0.15, 0.014)
    assert knots[0] == 0 and knots[-1] == poses - 1 and np.all(np.diff(knots) >= 1)
    allowed = 0.15 * np.diff(tr.t[knots])
    assert allowed.min() >= 0.014 * (1 - 1e-9)
    # a knot closes its interval at the first pose that allows a cell (the last one may be longer)
    assert np.all(allowed[:-1] - 0.15 * tr.dt[knots[1:-1] - 1] < 0.014)
    if poses == 3201:
        assert len(knots) < poses / 3


def test_nlp_keeps_every_leg_turn_below_the_swing_limit():
    """The NLP's leg-swing constraint, checked through the model on the solution."""
    sc = S.from_dict(_short(61) | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    model = Model(sc.manipulator.geometry)
    (sign, (rho0, _)), *_ = sorted(dp_paths(model, tr, F, (), (0.01, 0.29), 0.15, 0.02, 0.002, 1, 30.0).items(),
                                    key=lambda kv: kv[1][1])
    nlp = WholeTrajectoryNLP(model, (), tr, F, (0.01, 0.29), 0.15, 0.002, "lifted", "none", None, 30.0)
    rho1, _, st = nlp.solve(within_speed_limit(rho0, tr.dt, 0.15, ()), sign, warm=True)
    assert st["success"], st
    ev = model.evaluate(tr.P, tr.phi, rho1, F)
    d = ev["B"] - ev["A"]
    cos = np.sum(d[1:] * d[:-1], axis=1) / (ev["rho2"][1:] * ev["rho2"][:-1])
    assert cos.min() >= np.cos(np.radians(30.0)) - 1e-6


def test_nlp_never_returns_worse_than_a_feasible_start():
    """Started at a feasible, consistent trajectory, stage 1 ends no higher."""
    sc = S.from_dict(_short(41) | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    model = Model(sc.manipulator.geometry)
    start = np.full((tr.n_poses, 3), 0.29)
    start_N = max_force(pose_table(model, tr, F, start))
    sign = float(np.sign(pose_table(model, tr, F, start)["det_J2"][0]))
    nlp = WholeTrajectoryNLP(model, (), tr, F, (0.01, 0.29), 0.15, 0.002, "condensed", "none")
    rho1, t, st = nlp.solve(start, sign, warm=True)
    steps = pose_table(model, tr, F, rho1)
    assert st["success"] and singularity_crossings(steps["det_J2"]) == 0
    assert max_force(steps) <= start_N + 1e-6
    assert t == pytest.approx(max_force(steps), rel=1e-6)
