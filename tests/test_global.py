"""The whole-trajectory NLP (method global): constraints, singularity consistency, formulations."""

import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from conftest import recheck_case, run_cli, spiral_dict, write_yaml
from prpr_nlp.evaluation.metrics import max_force, pose_table, singularity_crossings
from prpr_nlp.io import scenario as S
from prpr_nlp.methods.dp_initialiser import dp_paths, knot_poses, knot_windows, subdivided, within_speed_limit
from prpr_nlp.methods.lower_bound import BOUND_ROUNDS
from prpr_nlp.methods.whole_trajectory import WholeTrajectoryNLP
from prpr_nlp.model import Model


def _short(poses=101):
    d = spiral_dict(poses)
    d["trajectory"]["beta_end_deg"] = (poses - 1) * 360 / 800  # the first poses of the seed spiral
    return d


def _check_csv(c, out):
    """The case against its CSV (conftest.recheck_case), the sign of det(J2) kept at every pose."""
    scenario = json.loads((out / "summary.json").read_text())["scenario"]
    return recheck_case(c, out, scenario, consistent=True)


@pytest.mark.parametrize("formulation", ["condensed", "lifted"])
def test_global_short_trajectory_beats_or_matches_ppmp(tmp_path, formulation):
    d = _short()
    d["cases"] = [{"method": "global", "fixed": ["31"]},
                  {"method": "ppmp", "fixed": ["31"], "initial": "given", "initial_rho1_m": [0.019, 0.182, 0.290]},
                  {"method": "ppmp", "fixed": ["31"], "singularity_guard": True}]
    d["solver"].update(formulation=formulation)
    out = tmp_path / "out"
    p = run_cli("run", write_yaml(tmp_path / "s.yaml", d), "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr
    g, *ppmps = json.loads((out / "summary.json").read_text())["cases"]
    assert g["status"] == "ok" and g["singularity_crossings"] == 0
    _check_csv(g, out)
    for pp in ppmps:  # both PPMPs keep the sign of det(J2) on these poses: global is no worse than either
        assert pp["status"] == "ok" and pp["singularity_crossings"] == 0, pp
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


def test_dp_grid_costs_are_the_models_statics():
    """The DP's grid costs (Cramer's rule on the model's per-leg columns of J2^T) equal the
    model's own |tau| and det(J2) at every grid point."""
    from prpr_nlp.methods.dp_initialiser import cost_function, grid_costs, leg_columns
    sc = S.from_dict(_short(41) | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    model = Model(sc.manipulator.geometry)
    g = np.linspace(0.01, 0.29, 8)
    cols, a, rho2 = leg_columns(model, tr, F, g)
    grid = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1)
    f = cost_function(model, (0.01, 0.29)).map(grid.shape[1])
    for j in (0, 20, 40):
        c0, d0 = (np.asarray(x).reshape(8, 8, 8) for x in f(grid, np.repeat(tr.P[j][:, None], grid.shape[1], 1),
                                                              tr.phi[j], np.repeat(F[j][:, None], grid.shape[1], 1)))
        c1, d1 = grid_costs(cols[j], a[j], rho2[j], F[j], (0.01, 0.29))
        fin = np.isfinite(c0)
        assert np.array_equal(fin, np.isfinite(c1)) and fin.any()
        np.testing.assert_allclose(c1[fin], c0[fin], rtol=1e-9)
        np.testing.assert_allclose(d1, d0, rtol=1e-9, atol=1e-15)


def test_segment_points_zero_is_the_poses_only_problem():
    sc = S.from_dict(_short(41) | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    model = Model(sc.manipulator.geometry)
    base = WholeTrajectoryNLP(model, (), tr, F, (0.01, 0.29), 0.15, 0.002, "lifted", "energy")
    zero = WholeTrajectoryNLP(model, (), tr, F, (0.01, 0.29), 0.15, 0.002, "lifted", "energy", None, 90.0, 0)
    two = WholeTrajectoryNLP(model, (), tr, F, (0.01, 0.29), 0.15, 0.002, "lifted", "energy", None, 90.0, 2,
                             (np.array([3]), np.array([0.25])))
    assert zero.constraint_groups == base.constraint_groups and zero.n_w == base.n_w
    assert not any(name.startswith("segments") for name, _ in zero.constraint_groups)
    M = two.n_segment_points
    assert M == 2 * 40 + 1
    # lifted: the points' tau2 are variables, with J2^T tau2 = F there; -t <= tau_i2 <= t, three actuators
    # (|tau_i1| <= |tau_i2|, Eq. 4: the base forces' rows would be redundant)
    assert two.n_w == base.n_w + 3 * M and two.n_g == base.n_g + 3 * M + 6 * M
    cond = WholeTrajectoryNLP(model, (), tr, F, (0.01, 0.29), 0.15, 0.002, "condensed", "energy", None, 90.0, 2,
                              (np.array([3]), np.array([0.25])))
    cond0 = WholeTrajectoryNLP(model, (), tr, F, (0.01, 0.29), 0.15, 0.002, "condensed", "energy")
    assert cond.n_w == cond0.n_w and cond.n_g == cond0.n_g + 6 * M  # condensed: tau2 = adj(J2^T) F / det
    assert "segments J2^T tau2 = F (Eq. 2)" in dict(two.constraint_groups)


def test_stage_1_has_no_cap_and_stage_2_its_own():
    """Stage 1's problem has no cap on ``t``: the cap's row is unbounded there, not ``t <= 1e9``, whose slack
    of 1e9 stayed in IPOPT's linear systems (a restoration phase of configs/spiral_opposite.yaml then made
    MUMPS's factors 25 times larger and single iterations take minutes). Stage 2 bounds it by its cap."""
    sc = S.from_dict(_short(41) | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    model = Model(sc.manipulator.geometry)
    nlp = WholeTrajectoryNLP(model, ("21",), tr, F, (0.01, 0.29), 0.15, 0.002, "lifted", "energy")
    assert nlp.constraint_groups[-1] == ("stage 2: t <= t_cap", 1)
    calls, real = [], nlp.solver(True)  # the warm solver of both solves below: what IPOPT is given

    def spy(**kw):
        calls.append(kw)
        return real(**kw)
    spy.stats = real.stats
    nlp._solvers[(True, None, True, ())] = spy
    rho1 = np.column_stack([np.linspace(0.10, 0.16, tr.n_poses), np.full(tr.n_poses, 0.14), np.full(tr.n_poses, 0.2)])
    sign = float(np.sign(model.evaluate(tr.P, tr.phi, rho1, F)["det_J2"][0]))
    r, t, st = nlp.solve(rho1, sign, warm=True)
    assert st["success"]
    nlp.solve(r, sign, stage=1, t_cap=1.01 * t, warm=True)
    first, second = calls
    assert first["ubg"][-1] == np.inf and np.isfinite(first["ubg"][:-1]).sum() == np.isfinite(nlp.ubg[:-1]).sum()
    assert np.all(np.isfinite(np.asarray(first["p"], float)))
    assert second["ubg"][-1] == 0 and second["p"][2] == pytest.approx(1.01 * t) and nlp.ubg[-1] == 0
    with pytest.raises(ValueError, match="cap"):
        nlp.solve(r, sign, stage=1, warm=True)


def test_segment_grid_keeps_each_point_once():
    """A refinement's points that are there already (an even point, a segment refined again) are
    not added twice: the same rows twice would be degenerate constraints."""
    from prpr_nlp.methods.whole_trajectory import segment_grid
    k, u = segment_grid(5, 1, (np.array([2, 2, 2, 2, 3, 2]), np.array([0.7, 0.25, 0.5, 0.75, 0.5, 0.7])))
    assert list(zip(k.tolist(), u.tolist())) == [(0, 0.5), (1, 0.5), (2, 0.5), (3, 0.5), (2, 0.7), (2, 0.25),
                                                 (2, 0.75)]


@pytest.mark.parametrize("formulation", ["lifted", "condensed"])
def test_segment_points_are_where_the_checks_look(formulation):
    """The NLP's interior points are the model's configurations at the interpolated pose and
    base lengths (what forces_at and max_force_between_steps evaluate), at evenly spaced and at
    refinement points alike; the start meets the points' statics (lifted)."""
    from prpr_nlp.evaluation.metrics import forces_at
    sc = S.from_dict(_short(41) | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    model = Model(sc.manipulator.geometry)
    nlp = WholeTrajectoryNLP(model, ("21",), tr, F, (0.01, 0.29), 0.15, 0.002, formulation, "energy", None, 90.0,
                             2, (np.array([3, 30]), np.array([0.25, 0.9])))
    k = np.arange(tr.n_poses)
    rho1 = np.column_stack([0.12 + 0.002 * k, np.full(k.size, 0.14), 0.2 - 0.03 * np.sin(k / 7)])
    x0 = nlp.start_vector(rho1)
    g = np.asarray(ca.Function("g", [nlp.nlp["x"], nlp.nlp["p"]], [nlp.nlp["g"]])(x0, [1, 0, 1e9])).ravel()
    nf, nh, _ = nlp._n
    t = x0[nf * tr.n_poses + nh]
    tau, _ = forces_at(model, tr, F, rho1, nlp.segment_k, nlp.segment_u)  # the largest |tau_j| a point
    at, offset = {}, 0
    for name, n in nlp.constraint_groups:
        at[name] = g[offset:offset + n]
        offset += n
    # "segments tau2 <= t" holds tau_i2 - t, three actuators a point: the largest of the six forces
    np.testing.assert_allclose(np.abs(at["segments tau2 <= t"] + t).reshape(-1, 3).max(axis=1), tau, rtol=1e-9)
    if formulation == "lifted":
        assert np.abs(at["segments J2^T tau2 = F (Eq. 2)"]).max() < 1e-9


def test_segment_points_bound_the_force_between_poses():
    """t bounds |tau| at the interior points too, evaluated through the model."""
    from prpr_nlp.evaluation.metrics import forces_at
    sc = S.from_dict(_short(61) | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    model = Model(sc.manipulator.geometry)
    (sign, (rho0, _)), *_ = sorted(dp_paths(model, tr, F, ("31",), (0.01, 0.29), 0.15, 0.02, 0.002).items(),
                                    key=lambda kv: kv[1][1])
    nlp = WholeTrajectoryNLP(model, ("31",), tr, F, (0.01, 0.29), 0.15, 0.002, "lifted", "none", None, 90.0, 3)
    rho1, t, st = nlp.solve(within_speed_limit(rho0, tr.dt, 0.15, ("31",)), sign, warm=True)
    assert st["success"], st
    tau, det = forces_at(model, tr, F, rho1, nlp.segment_k, nlp.segment_u)
    assert tau.max() <= t * (1 + 1e-6) and np.all(sign * det > 0)
    assert max_force(pose_table(model, tr, F, rho1)) <= t * (1 + 1e-6)


def _global_cases(d, combos):
    from prpr_nlp.runner import run_case
    d = dict(d, cases=[{"method": "global", "fixed": list(f)} for f in combos])
    sc = S.from_dict(d)
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    return [run_case(sc, c, tr, F) for c in sc.cases]


def _assert_same_results(a, b):
    for x, y in zip(a, b, strict=True):
        assert x.status == y.status, (x.case, x.status, y.status)
        for k in ("max_force_N", "max_force_between_steps_N", "energy_J"):
            assert getattr(x, k) == pytest.approx(getattr(y, k), rel=1e-9), (x.case, k)
        assert x.singularity_crossings == y.singularity_crossings == 0
        # the relaxation's point is a figure of the same problem too (its grids are in base lengths)
        assert x.stats["relaxation_point_N"] is not None
        assert x.stats["relaxation_point_N"] == pytest.approx(y.stats["relaxation_point_N"], rel=1e-9), x.case


#: the combination whose stage 2 failed on the negated seed wrench, and one with every base joint free
TRANSFORM_COMBOS = [(), ("21", "31")]


@pytest.mark.parametrize("kind", ["constant", "tangential"])
def test_negated_wrench_gives_identical_results(kind):
    """The statics are linear in the wrench: F and -F give the same |tau|, energy and status."""
    d = _short(101)
    if kind == "constant":
        d["wrench"] = {"kind": "constant", "force_xy_N": [60.0, -80.0], "moment_Nm": 5.0}
    neg = json.loads(json.dumps(d))
    if kind == "constant":
        neg["wrench"].update(force_xy_N=[-60.0, 80.0], moment_Nm=-5.0)
    else:
        neg["wrench"].update(force_sign=-1, moment_Nm=-d["wrench"]["moment_Nm"])
    _assert_same_results(_global_cases(d, TRANSFORM_COMBOS), _global_cases(neg, TRANSFORM_COMBOS))


def test_rotated_scenario_gives_identical_results():
    """A circle about the base's centre, the manipulator, the platform and the wrench all
    turned by 120 degrees: the same problem, the same results. ``phi_deg`` stays: the
    platform joints sit at ``theta_i + phi`` with the base's ``theta_i`` (conventions.md),
    so turning ``leg_angles_deg`` already turns the platform; ``phi + 120`` would turn it twice."""
    d = spiral_dict(101)
    d["trajectory"] = {"kind": "circle", "center_m": [0.0, 0.0], "radius_m": 0.03, "start_deg": 0.0,
                       "end_deg": 90.0, "poses": 101, "speed_m_s": 0.005, "phi_deg": 30.0}
    d["wrench"] = {"kind": "tangential", "force_N": 100.0, "force_sign": 1, "moment_Nm": 10.0}
    rot = json.loads(json.dumps(d))
    rot["manipulator"]["leg_angles_deg"] = [a + 120.0 for a in d["manipulator"]["leg_angles_deg"]]
    rot["trajectory"].update(start_deg=120.0, end_deg=210.0)
    _assert_same_results(_global_cases(d, TRANSFORM_COMBOS), _global_cases(rot, TRANSFORM_COMBOS))


def test_segments_and_refinement_bound_the_whole_path():
    """With segment_points >= 1 the segments' NLP starts from the DP that charges the interior
    points, and stage 2 keeps the force along the whole path (as max_force_between_steps finds
    it) within force_slack and segment_tol of stage 1's."""
    d = _short(61)
    d["solver"].update(segment_points=1, segment_refine=1)
    (r,) = _global_cases(d, [("31",)])
    st = r.stats
    assert r.status == "ok" and st["segments"]["kept"] and len(st["segment_refine"]) >= 1
    # the kept NLP's sizes: lifted, 3 tau2 variables, 3 equalities and 6 epigraph rows a point
    M = st["segment_points"]
    assert st["segments"]["n_variables"] == st["n_variables"] + 3 * M
    assert st["segments"]["n_constraints"] == st["n_constraints"] + 9 * M
    starts = st["segments"]["starts"]
    assert any(x["start"].startswith("dp-segments") for x in starts)
    # never worse than the best start it was given, measured as its t is (poses and points)
    assert st["segments"]["result_N"] <= min(x["start_N"] for x in starts) + 1e-9
    assert st["segment_points"] >= 60 and st["stage1_N"] <= st["stage1_between_N"] + 1e-9
    bound = st["stage1_between_N"] * (1 + d["solver"]["force_slack"]) * (1 + d["solver"]["segment_tol"])
    assert r.max_force_between_steps_N <= bound * (1 + 1e-9)
    assert r.max_force_N <= r.max_force_between_steps_N + 1e-9


def test_refinement_alone_keeps_the_pass_of_lowest_force_along_the_path():
    """``segment_points: 0`` with ``segment_refine``: no point on every segment, only at the peaks
    of the segments above ``t`` (and REFINE_DENSE more there), pass after pass, from the poses'
    optimum; the pass kept is the one of lowest force along the path (the passes' are not
    monotone). The quickstart (101 poses of the whole spiral): the poses' optimum has 3,389 N
    between two poses (docs/whole_trajectory_evidence.md, section 14)."""
    from prpr_nlp import configs_dir, load_scenario, solve
    sc = load_scenario(configs_dir() / "quickstart.yaml", solver={"segment_refine": 6, "lower_bound": False})
    r = solve(sc, "global", [])
    st, slack, tol = r.stats, sc.solver["force_slack"], sc.solver["segment_tol"]
    passes, kept = st["segment_refine"], st["segment_refine_kept"]
    assert r.status == "ok" and "segments" not in st  # no uniform points
    assert passes[0]["segments_above"] >= 1 and passes[0]["between_N"] > 2 * passes[0]["t_N"]
    assert all(p["ipopt"] == "Solve_Succeeded" and p["points"] >= 4 for p in passes)
    # every pass's path looked at, the lowest kept: the start's (the poses' optimum) or a pass's
    paths = [passes[0]["between_N"]] + [p["after_N"] for p in passes]
    assert 1 <= kept <= len(passes) and st["stage1_between_N"] == pytest.approx(min(paths), rel=1e-12)
    assert paths[kept] == min(paths) and st["segment_points"] == passes[kept - 1]["points"]
    assert st["stage1_between_N"] < 1.2 * st["stage1_N"]
    assert r.max_force_between_steps_N <= st["stage1_between_N"] * (1 + slack) * (1 + tol) * (1 + 1e-9)


def test_stage2_refines_where_it_raises_the_path(monkeypatch):
    """With ``segment_refine``, stage 2's energy optimum may move a peak to a segment without a
    point: stage 2 then adds points at its own peaks and solves again (``stats.stage2.refine``),
    instead of being turned down at once (seen: the seed, nothing held, stage 1 refined five times:
    259.0 J kept, 103.2 J refined). 101 poses of the seed under the opposite force, 21 and 31 held:
    one pass, kept, cheaper than its start, the path within stage 1's by the cap's room and
    ``segment_tol``. (Which combination's stage 2 raises the path moves with its walk: 21 held's
    did until MUMPS ran unscaled, 2026-12-22; then, of the 101 and 81-pose seeds under either force
    in seven combinations, five did. Since stage 1 pins the segments beside a peak too, this one's does not:
    the case is stage 1's peak points alone, ``REFINE_NEIGHBOURS`` 0.)"""
    from prpr_nlp import api
    from prpr_nlp.methods import refinement
    monkeypatch.setattr(refinement, "REFINE_NEIGHBOURS", 0)
    d = spiral_dict(101, refine=True)
    d["wrench"]["force_sign"] = -1
    d["solver"].update(lower_bound=False)
    r = api.solve(S.from_dict(d), "global", ["21", "31"])
    st, slack, tol = r.stats, d["solver"]["force_slack"], d["solver"]["segment_tol"]
    s2 = st["stage2"]
    passes = s2["refine"]
    assert r.ok and s2["kept"], (r.status, s2)
    assert passes and all(p["segments_above"] >= 1 for p in passes)
    # its N: the largest force at the poses and its points, the result's force at the poses among them
    assert passes[-1]["success"] and r.max_force_N <= passes[-1]["N"] * (1 + 1e-12)
    assert passes[0]["points"] > st["segment_points"] and "refined 1 times" in r.message
    assert r.energy_J < s2["start_energy_J"]
    assert r.max_force_between_steps_N <= st["stage1_between_N"] * (1 + slack) * (1 + tol) * (1 + 1e-9)
    # the passes share stage 2's budget with its first solve: given half the pass's iterations, the pass
    # ends there and says so, and the result is the start's
    n1, n2 = s2["iterations"], passes[0]["iterations"]
    assert n1 + sum(p["iterations"] for p in passes) <= d["solver"]["stage2_max_iter"] and n2 >= 2
    d["solver"]["stage2_max_iter"] = n1 + n2 // 2
    cut = api.solve(S.from_dict(d), "global", ["21", "31"])
    c2 = cut.stats["stage2"]
    assert c2["iterations"] == n1 and [p["iterations"] for p in c2["refine"]] == [n2 // 2], c2
    assert c2["refine"][0]["ipopt"] == "Maximum_Iterations_Exceeded" and not c2["kept"]
    assert cut.status == ("budget reached (stage 2, refinement, Maximum_Iterations_Exceeded): "
                          "best feasible solution kept"), cut.status
    assert cut.energy_J == pytest.approx(c2["start_energy_J"], rel=1e-12)


def test_a_refinement_pass_that_crosses_a_singularity_pins_that_segment_too(monkeypatch):
    """A pass whose solution changes the sign of det(J2) on a segment without points is not kept, and the
    next pass, from the last verified solution, puts points on that segment too. Seen on 201 poses of the
    seed with 21 held (1,912 N along the path for 242.1 N at the poses), which no longer crosses since the
    canonical frame's rounding: here the first pass's solution is made to fail its check and to cross on
    segment 50 of 101 poses, far from the peaks the refinement pins."""
    from prpr_nlp import api
    from prpr_nlp.methods import refinement
    calls, built = [], []
    check, build = refinement.check, refinement.build

    def failing_once(*a, **k):  # the first pass's solution, the first check refine makes
        calls.append(1)
        return None if len(calls) == 1 else check(*a, **k)

    def spy(scenario, case, model, tr, F, extra=None, points=None):
        if extra is not None:  # a pass's NLP (not the poses' own)
            built.append(np.asarray(extra[0]))
        return build(scenario, case, model, tr, F, extra, points)

    monkeypatch.setattr(refinement, "check", failing_once)
    monkeypatch.setattr(refinement, "build", spy)
    monkeypatch.setattr(refinement, "crossing_segments", lambda *a, **k: np.array([50]))
    d = spiral_dict(101, refine=True)
    d["solver"].update(lower_bound=False, second_stage="none")
    r = api.solve(S.from_dict(d), "global", [])
    first, second = r.stats["segment_refine"][:2]
    assert first["crossing"] == [50] and first["after_N"] is None and first["result_N"] is None
    assert second["points"] > first["points"]
    # the first pass's NLP has no point on segments 49 to 51; the second's has its own and those
    assert not np.isin([49, 50, 51], built[0]).any() and np.isin([49, 50, 51], built[1]).all()
    assert r.ok and np.isfinite(r.max_force_N)


@pytest.mark.parametrize("poses,parts", [(2, 1), (2, 3), (41, 2), (41, 5)])
def test_subdivided_keeps_the_poses_and_interpolates_between_them(poses, parts):
    tr = S.from_dict(_short(41)).build_trajectory().subset(np.arange(poses))
    F = np.arange(3 * poses, dtype=float).reshape(poses, 3)
    fine, F_fine = subdivided(tr, F, parts)
    assert fine.n_poses == parts * (poses - 1) + 1
    np.testing.assert_array_equal(fine.P[::parts], tr.P)
    np.testing.assert_array_equal(fine.t[::parts], tr.t)
    np.testing.assert_array_equal(F_fine[::parts], F)
    if parts > 1:  # the first interior point of segment 0, a fraction 1/parts along it
        np.testing.assert_allclose(fine.P[1], tr.P[0] + (tr.P[1] - tr.P[0]) / parts, rtol=1e-12)


def test_a_stalled_restoration_phase_is_reported(monkeypatch):
    """An infeasible scenario whose IPOPT solve enters the restoration phase, with the cap at 3
    iterations: the solve says Restoration_Stalled (IPOPT: Maximum_Iterations_Exceeded before its
    budget), no feasible start exists, so the case fails and says why; with segment points the
    stats stay plain data (the segment starts are arrays, never left in them)."""
    from prpr_nlp.methods import whole_trajectory as wt
    from prpr_nlp.runner import run_case
    monkeypatch.setattr(wt, "IPOPT_DEFAULTS", {**wt.IPOPT_DEFAULTS, "ipopt.max_resto_iter": 3})
    d = S.load(Path(__file__).parent / "scenarios" / "speed_too_low.yaml").to_dict()
    d["cases"] = [{"method": "global"}]
    d["solver"]["segment_points"] = 1
    sc = S.from_dict(d)
    tr = sc.build_trajectory()
    r = run_case(sc, sc.cases[0], tr, sc.build_wrench(tr))
    assert r.status == "failed: IPOPT Restoration_Stalled", r.status
    assert all(x["ipopt"] == "Restoration_Stalled" for x in r.stats["starts"]), r.stats["starts"]
    json.dumps(r.summary())  # no array left in the stats


@pytest.mark.parametrize("fixed", [[], ["21", "31"]])
def test_lower_bound_is_given_and_never_above_the_result(fixed):
    """The relaxation without coupling between poses: the result is one of its points, so the
    refined value is at most the result's force (stage 1's here: second_stage none), and the gap
    is (result - bound) / result; every sign's entry holds the documented fields."""
    from prpr_nlp import api
    d = _short()
    d["solver"].update(lower_bound=True, second_stage="none")
    sc = S.from_dict(d | {"cases": [{"method": "global", "fixed": fixed}]})
    res = api.solve(sc, "global", fixed)
    assert res.ok, res.status
    st = res.stats
    point = st["relaxation_point_N"]
    assert point is not None and 0 < point <= res.max_force_N * (1 + 1e-9)
    assert st["lower_bound_N"] is None and st["gap"] is None  # no certificate asked: no bound claimed
    signs = st["lower_bound"]["signs"]
    assert min(e["N"] for e in signs.values()) == point
    for e in signs.values():
        assert {"grid_N", "N", "iterations", "solves", "rounds", "poses_refined", "ipopt", "solve_s",
                "every_pose"} <= set(e)
        assert e["rounds"] >= 1 and e["solves"] >= 1 and e["poses_refined"] >= 1
        assert isinstance(e["every_pose"], bool) and e["rounds"] <= BOUND_ROUNDS
        assert e["grid_N"] is None or e["N"] <= e["grid_N"] * (1 + 1e-12)  # the grid point is a value too
    assert st["lower_bound"]["bound_grid_m"] == 0.002


def test_lower_bound_is_never_above_a_verified_trajectory(monkeypatch):
    """With a grid point far too high and no refinement converging, the figure still comes from the
    trajectories the method verified: the result and the other candidates of each sign."""
    from prpr_nlp import api
    from prpr_nlp.methods import lower_bound as lb
    monkeypatch.setattr(lb, "BOUND_MAX_ITER", 1)
    real = lb.best_point

    def too_high(*a, **k):  # every grid point's cost made 10 times larger
        return {sg: (10 * v, h, 10 * pp, x) for sg, (v, h, pp, x) in real(*a, **k).items()}
    monkeypatch.setattr(lb, "best_point", too_high)
    d = _short(41)
    d["solver"].update(lower_bound=True, second_stage="none")
    sc = S.from_dict(d | {"cases": [{"method": "global", "fixed": ["31"]}]})
    res = api.solve(sc, "global", ["31"])
    assert res.ok, res.status
    assert res.stats["relaxation_point_N"] <= res.max_force_N * (1 + 1e-9)
    own = res.stats["lower_bound"]["signs"]["+" if res.stats["det_sign"] > 0 else "-"]
    assert own["grid_N"] is None or own["N"] < own["grid_N"]  # the result's sign: below the grid point


def test_lower_bound_keeps_the_results_own_value_when_every_refinement_fails(monkeypatch):
    """With one IPOPT iteration a solve, no refinement converges: the result's own force on the
    refined poses, a point of the relaxation, is still a value, never above the result."""
    from prpr_nlp import api
    from prpr_nlp.methods import lower_bound as lb
    monkeypatch.setattr(lb, "BOUND_MAX_ITER", 1)
    d = _short(41)
    d["solver"].update(lower_bound=True, second_stage="none")
    sc = S.from_dict(d | {"cases": [{"method": "global", "fixed": ["31"]}]})
    res = api.solve(sc, "global", ["31"])
    assert res.ok, res.status
    own = res.stats["lower_bound"]["signs"]["+" if res.stats["det_sign"] > 0 else "-"]
    assert "Maximum_Iterations_Exceeded" in own["ipopt"] and own["N"] is not None
    assert own["N"] <= res.max_force_N * (1 + 1e-9)


_FAKE_LIBC = """
import ctypes, json, sys
from prpr_nlp.methods import threads
calls = []
class Libc:
    def gnu_get_libc_version(self):
        return b"2.36"
    def mallopt(self, param, value):
        calls.append([param, value])
        return int(value <= int(sys.argv[1]))
ctypes.CDLL = lambda name: Libc()
threads.keep_factor_memory()
threads.keep_factor_memory()
print(json.dumps([calls, threads.malloc_kept]))
"""


@pytest.mark.parametrize("env, limit, calls, kept", [
    ({}, 1 << 30, [[-3, 1 << 30], [-1, 1 << 30]], True),  # mmap then trim threshold, once
    ({}, 32 << 20, [[-3, 1 << 30]], False),  # glibc < 2.35 refuses 1 GiB: nothing else is changed
    ({"MALLOC_TRIM_THRESHOLD_": "131072"}, 1 << 30, [], False),  # the user's own settings win
    ({"MALLOC_MMAP_THRESHOLD_": "131072"}, 1 << 30, [], False),
    ({"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=131072"}, 1 << 30, [], False)])
def test_malloc_thresholds_are_set_once_and_never_over_the_users(env, limit, calls, kept):
    """keep_factor_memory (glibc's mallopt, before the first IPOPT solve), through a stand-in C library."""
    import os
    import subprocess
    import sys

    base = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_TUNABLES"))}
    p = subprocess.run([sys.executable, "-c", _FAKE_LIBC, str(limit)], env={**base, **env}, capture_output=True,
                       text=True)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout) == [calls, kept]


def test_a_further_grid_is_refined_whatever_is_in_hand_and_wins_only_by_more_than_a_tie():
    """``to_refine``: the main starts as before (at most the budget, stopping at one no better
    than a verified solution), then the best path of each further grid; ``best_candidate``: a further
    grid's candidate wins only if lower by more than TIE_ROOM (a tie keeps the main one)."""
    from prpr_nlp.methods.global_starts import TIE_ROOM
    from prpr_nlp.methods.global_starts import best_candidate as _best
    from prpr_nlp.methods.global_starts import to_refine as _to_refine
    scored = [(250.0, "dp+[9 mm]", None, 1.0), (251.0, "dp+", None, 1.0), (255.0, "ppmp[dp+]", None, 1.0),
              (252.0, "dp-[9 mm]", None, -1.0), (400.0, "dp+[5 mm]", None, 1.0)]
    candidates, solved, order = [], [], []
    for score, label, _, _ in _to_refine(scored, 2, 250.0, candidates, solved):
        order.append(label)
        candidates.append((240.0, f"ipopt[{label}]", None, None))  # every solve verified at 240 N
        solved.append(True)
    # dp+ solved; ppmp[dp+] (255 N) is no better than 240 N in hand; then the 9 mm grid's best path;
    # the 5 mm grid's (400 N) is more than 1.2 times the best start's
    assert order == ["dp+", "dp+[9 mm]"]
    main = (300.0, "ipopt[dp+]", "main", None)
    assert _best([main, (300.0 * (1 - TIE_ROOM / 2), "ipopt[dp+[9 mm]]", "grid", None)])[2] == "main"
    assert _best([main, (299.0, "ipopt[dp+[9 mm]]", "grid", None)])[2] == "grid"
    assert _best([main, (299.0, "dp-[9 mm]", "grid", None)])[2] == "grid"
    assert _best([main, (300.0 * (1 - TIE_ROOM / 2), "dp-[9 mm]", "grid", None)])[2] == "main"  # a raw path too
    # a further grid's start far better than the main ones leaves the main ones judged among themselves
    scored = [(200.0, "dp+[9 mm]", None, 1.0), (245.0, "dp+", None, 1.0)]
    candidates, solved = [(200.0, "dp+[9 mm]", None, None)], []
    assert [r[1] for r in _to_refine(scored, 2, 200.0, candidates, solved)] == ["dp+", "dp+[9 mm]"]


def test_further_dp_grids_are_starts_and_never_raise_stage_1():
    """``dp_start_grids_m``: the further grid's best path is refined too (its label in the
    stats), and stage 1's optimum is no higher than with the one grid."""
    from prpr_nlp.runner import run_case
    results = {}
    for grids in ([], [0.02]):
        d = _short(41) | {"cases": [{"method": "global", "fixed": ["31"], "initial": "optimise"}]}
        d["solver"] = {"dp_start_grids_m": grids, "lower_bound": False, "second_stage": "none", "segment_refine": 0}
        sc = S.from_dict(d)
        tr = sc.build_trajectory()
        results[len(grids)] = run_case(sc, sc.cases[0], tr, sc.build_wrench(tr))
    one, two = results[0], results[1]
    assert one.status == "ok" and two.status == "ok", (one.status, two.status)
    assert [g["grid_m"] for g in two.stats["dp_grids"]] == [0.02] and one.stats["dp_grids"] == []
    assert any(x["start"].endswith("[20 mm]") for x in two.stats["starts"]), two.stats["starts"]
    assert two.stats["stage1_N"] <= one.stats["stage1_N"] * (1 + 1e-9)


@pytest.mark.parametrize("cap, stopped", [(1e10, True), (1e14, False)])
def test_the_divergence_monitor_stops_a_solve_only_beyond_its_cap(cap, stopped):
    """min 1e12 x s.t. x >= 1: the bound's multiplier is 1e12. Beyond the cap IPOPT is asked to
    stop (User_Requested_Stop); below it the solve is IPOPT's own, to the same optimum."""
    import casadi as ca

    from prpr_nlp.methods.ipopt_monitor import DivergenceMonitor
    x = ca.SX.sym("x")
    monitor = DivergenceMonitor(1, 1, 0, cap)
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "iteration_callback": monitor}
    solver = ca.nlpsol("s", "ipopt", {"x": x, "f": 1e12 * x, "g": x}, opts)
    monitor.reset()
    sol = solver(x0=3.0, lbg=1.0, ubg=ca.inf)
    assert monitor.fired is stopped
    assert (solver.stats()["return_status"] == "User_Requested_Stop") is stopped
    if not stopped:
        assert float(sol["x"]) == pytest.approx(1.0) and monitor.largest == pytest.approx(1e12, rel=1e-3)


def test_diverging_multipliers_are_reported_and_never_called_a_success(monkeypatch):
    """With the cap patched to 1e-3, stage 2 of a 41-pose case is stopped (stage 1 is not
    watched): its verdict says Multipliers_Diverging and the status says stage 2 failed."""
    from prpr_nlp.methods import ipopt_monitor
    from prpr_nlp.runner import run_case
    monkeypatch.setattr(ipopt_monitor, "MULTIPLIER_CAP", 1e-3)
    d = _short(41) | {"cases": [{"method": "global"}]}
    d["solver"] = {"lower_bound": False, "segment_refine": 0}
    sc = S.from_dict(d)
    tr = sc.build_trajectory()
    r = run_case(sc, sc.cases[0], tr, sc.build_wrench(tr))
    assert r.stats["starts"][0]["ipopt"] == "Solve_Succeeded", r.stats["starts"]
    assert r.stats["stage2"]["ipopt"] == "Multipliers_Diverging", r.stats["stage2"]
    assert r.status == "stage 2 failed (Multipliers_Diverging): best feasible solution kept", r.status
    assert not r.ok


def _stage2_case(monkeypatch=None, fixed=("21", "31"), **patch):
    """The seed spiral at 101 poses, 21 and 31 held: without CAP_MARGIN its stage 2 came out above
    the cap by a hair and only a step halfway back to stage 1 passed (167.6 J instead of 121.2 J)."""
    from prpr_nlp.methods import stage2
    from prpr_nlp.runner import run_case
    for name, value in patch.items():
        monkeypatch.setattr(stage2, name, value)
    d = spiral_dict(101) | {"cases": [{"method": "global", "fixed": list(fixed)}]}
    d["solver"] = {"lower_bound": False, "segment_refine": 0}
    sc = S.from_dict(d)
    tr = sc.build_trajectory()
    return run_case(sc, sc.cases[0], tr, sc.build_wrench(tr))


def test_stage2_is_kept_whole_and_never_raises_the_path_beyond_its_allowance():
    """Stage 2's NLP holds t below the cap by CAP_MARGIN, so its own solution passes the check
    (no step back toward stage 1), and the force along the path stays within PATH_RISE of
    stage 1's."""
    from prpr_nlp.methods.stage2 import PATH_RISE
    r = _stage2_case()
    st2 = r.stats["stage2"]
    assert r.ok and st2["kept"] and st2["step_toward_stage2"] == 1.0, st2
    assert r.energy_J < r.stats["stage1_energy_J"]
    assert r.max_force_between_steps_N <= r.stats["stage1_between_N"] * (1 + PATH_RISE) + 1e-9


def test_stage2_that_raises_the_path_too_far_is_not_kept(monkeypatch):
    """With no rise allowed below stage 1's own path (PATH_RISE patched to -0.5), no stage-2
    solution nor step back passes: stage 1's solution is the result, and the message says why."""
    r = _stage2_case(monkeypatch, PATH_RISE=-0.5)
    assert r.ok and not r.stats["stage2"]["kept"], r.stats["stage2"]
    assert r.energy_J == pytest.approx(r.stats["stage1_energy_J"], rel=1e-12)
    assert r.max_force_N == pytest.approx(r.stats["stage1_N"], rel=1e-12)
    assert r.stats["stage2"]["N"] is None and r.stats["stage2"]["ipopt"] == "Solve_Succeeded", r.stats["stage2"]


@pytest.mark.slow
def test_seed_lower_bound_is_below_a_known_point_of_its_relaxation():
    """Seed, 11 and 31 held: the bound was 387.31 N (gap 0) while the relaxation has a point far
    lower (its held lengths found on a 2 mm grid). The bound must not be above that point's value,
    computed here from the model on a 5 mm grid of the free length."""
    from prpr_nlp import api
    from prpr_nlp.methods import relaxation as rx
    from prpr_nlp.methods.global_method import canonical_wrench
    sc = api.load_scenario(api.configs_dir() / "spiral.yaml", solver={"second_stage": "none"})
    tr = sc.build_trajectory()
    F = canonical_wrench(sc.build_wrench(tr))
    model = Model(sc.manipulator.geometry)
    g = rx.grid(sc.manipulator.stroke_m, 0.005)
    h = [np.array([0.286]), g, np.array([0.022])]
    tab = rx.LegTables(model, tr, F, np.union1d(g, [0.022, 0.286]), sc.manipulator.stroke_m)
    point = rx.pose_minima(tab, np.arange(tr.n_poses), 0.002, h, 1.0)[0].max()
    assert point < 370  # the point itself: far below the 387.31 N once reported
    res = api.solve(sc, "global", ["11", "31"])
    assert res.ok, res.status
    assert res.stats["lower_bound_N"] <= point
    assert res.stats["gap"] > 0.04


def test_table1_says_when_global_bounds_the_whole_path(tmp_path):
    """With segment points, or the refinement alone, Table 1's global column is not the paper's
    (poses-only) problem: the report says so; without them it does not."""
    import prpr_nlp
    for points, passes in ((0, 0), (1, 0), (0, 2)):
        d = _short(41) | {"cases": [{"method": "global", "fixed": ["11", "21", "31"]}]}
        d["solver"] = dict(d.get("solver", {}), segment_points=points, segment_refine=passes, lower_bound=False)
        out = tmp_path / f"{points}-{passes}"
        prpr_nlp.run(S.from_dict(d), out=out)
        said = "bounds the forces along the whole path" in (out / "table1.md").read_text()
        assert said == bool(points or passes)


def test_stage2_starts_from_the_cheapest_verified_candidate_within_its_cap():
    """tests/scenarios/figure_eight.yaml: the wrench sets the largest force, the same in every
    combination, and stage 1's optimum is not the cheapest path at it. Stage 2 starts from the
    cheapest verified candidate within its cap, and its result is never dearer than that start:
    every combination ok, and freeing a joint never costs energy (a path that holds a length is
    one that leaves it free). Before, nothing held ran out of stage 2's iterations, 21-31 held
    ended Infeasible_Problem_Detected at 218.6 J, and 11 held cost 82.2 J against 11-31's 78.8 J."""
    import prpr_nlp
    from prpr_nlp.methods.settings import GlobalSettings

    sc = prpr_nlp.load_scenario(Path(__file__).parent / "scenarios" / "figure_eight.yaml",
                                solver={"lower_bound": False})
    res = {frozenset(case.fixed): r for case, r in zip(sc.cases, prpr_nlp.run(sc, jobs=2))}
    assert len(res) == 8
    force = res[frozenset()].max_force_N
    for held, r in res.items():
        st2 = r.stats["stage2"]
        assert r.ok, (sorted(held), r.status)
        assert r.max_force_N <= r.stats["stage1_N"] * (1 + GlobalSettings.of(sc).force_slack) + 1e-9
        assert r.max_force_N == pytest.approx(force, rel=1e-5)
        assert r.energy_J <= st2["start_energy_J"] * (1 + 1e-12) <= r.stats["stage1_energy_J"] * (1 + 1e-12)
        assert r.stats["det_sign"] == np.sign(r.det_J2[0]) and np.all(np.sign(r.det_J2) == r.stats["det_sign"])
        for more, q in res.items():
            if held < more:
                assert r.energy_J <= q.energy_J, (sorted(held), r.energy_J, sorted(more), q.energy_J)
    # stage 1's optimum was not the cheapest start in at least one combination (else this tests nothing)
    assert any(r.stats["stage2"]["start"] != r.stats["stage1_from"] for r in res.values())


def test_the_candidate_check_applies_the_nlps_leg_swing_limit():
    """A start that turns a leg by more than ``max_leg_swing_deg`` between two poses is not a point
    of the NLP, so the check turns it down (it may not become the result nor stage 2's start). The
    quickstart's optimum (a leg turned by 90 degrees, to IPOPT's tolerance, when this was written)
    passes at 90 degrees and fails at 45."""
    import prpr_nlp
    from prpr_nlp.methods.candidate_check import SWING_TOL_M2, check, swing_violation
    from prpr_nlp.methods.settings import GlobalSettings

    sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "quickstart.yaml",
                                solver={"lower_bound": False, "segment_refine": 0})  # the poses' optimum
    r = prpr_nlp.solve(sc, "global", [])
    tr = sc.build_trajectory()
    F = sc.build_wrench(tr)
    model = Model.of(sc.manipulator.geometry, "3-PRPR")
    margin = GlobalSettings.of(sc).guard_margin
    assert r.ok and swing_violation(model, tr, F, r.rho1, 90.0) <= SWING_TOL_M2
    assert check(model, tr, F, r.rho1, sc, margin) is not None
    narrow = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "quickstart.yaml", solver={"max_leg_swing_deg": 45.0})
    assert swing_violation(model, tr, F, r.rho1, 45.0) > 1e-4
    assert check(model, tr, F, r.rho1, narrow, margin) is None


@pytest.mark.slow  # 25 s at 120 degrees: CI's turned scene is test_rotated_scenario_gives_identical_results's circle
@pytest.mark.parametrize("turn_deg,legs", [(120.0, [210.0, 330.0, 90.0]), (37.0, [127.0, 247.0, 367.0])])
def test_a_turned_figure_eight_gives_the_same_numbers(tmp_path, turn_deg, legs):
    """tests/scenarios/figure_eight.yaml through the 101 waypoints of figure_eight_101.csv, turned
    about the base's centre with its legs (waypoints and ``leg_angles_deg``; the tangential wrench
    turns with the path, ``phi`` and the moment stay): the same statuses, forces, energies, stage-2
    walks and bounds, to 1e-9. Stage 2 walks hundreds of iterations through a nonconvex landscape,
    and before the canonical frame (prpr_nlp/model/frame.py) the inputs' rounding sent it to other
    optima: nothing held 76.11 J against 76.41 J (120 degrees) and 76.56 J (37 degrees), 31 held
    78.16 J against 78.14 J and 78.18 J. The turned legs are written as a user might: 90 for 450."""
    import yaml

    here = Path(__file__).parent / "scenarios"
    d = yaml.safe_load((here / "figure_eight.yaml").read_text())
    d.setdefault("solver", {})["certify_bound"] = False  # the certificate's turn: tests/test_certificate.py
    d["trajectory"]["path"] = str(here / "figure_eight_101.csv")
    xy = np.loadtxt(here / "figure_eight_101.csv", delimiter=",", skiprows=1)
    c, s = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
    turned = np.column_stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]])
    np.savetxt(tmp_path / "turned.csv", turned, delimiter=",", header="x_m,y_m", comments="", fmt="%.17g")
    rot = json.loads(json.dumps(d))
    rot["trajectory"]["path"] = str(tmp_path / "turned.csv")
    rot["manipulator"]["leg_angles_deg"] = legs
    combos = [(), ("31",)]
    for x, y in zip(_global_cases(d, combos), _global_cases(rot, combos), strict=True):
        assert x.ok and x.status == y.status, (x.case, x.status, y.status)
        assert x.stats["relaxation_point_N"] is not None
        for k in ("max_force_N", "max_force_between_steps_N", "energy_J"):
            assert getattr(x, k) == pytest.approx(getattr(y, k), rel=1e-9), (x.case, k)
        assert x.stats["stage2"]["iterations"] == y.stats["stage2"]["iterations"], x.case
        assert x.stats["relaxation_point_N"] == pytest.approx(y.stats["relaxation_point_N"], rel=1e-9), x.case


@pytest.mark.slow  # 801 poses (25 s): CI's 15 minutes
def test_a_stage1_solve_that_ends_above_its_start_is_retried_with_the_adaptive_update(monkeypatch):
    """A monotone stage-1 solve that ends above its start's own force (or off its checks) is solved again
    from the same start with the adaptive update, and the better kept. Seen on configs/spiral_opposite.yaml
    with 31 held, in the canonical frame: the monotone solve from the DP path (275.98 N) ended at 288.10 N
    and the adaptive one reached 268.67 N; without the retry the case kept the DP path's 275.98 N. That
    walk moved since (the monotone solve reaches 268.67 N in a fresh process, and did not in the suite's,
    which passed for a reason of its own): here the first monotone solve's 3rd iterate is returned, moved
    off the velocity limit at one pose."""
    import prpr_nlp
    from prpr_nlp.methods import whole_trajectory as wt

    real, cut = wt.WholeTrajectoryNLP.solve, []

    def cut_first(self, rho1_start, sign, stage=0, t_cap=None, **kw):
        if cut or stage != 0 or not kw.get("monotone", True):
            return real(self, rho1_start, sign, stage=stage, t_cap=t_cap, **kw)
        rho1, t, st = real(self, rho1_start, sign, stage=stage, t_cap=t_cap, **{**kw, "max_iter": 3})
        rho1 = rho1.copy()
        j = self.free[0]  # a jump across the stroke in one step: far above the base's velocity limit
        rho1[400, j] = self.stroke[0] if rho1[400, j] > sum(self.stroke) / 2 else self.stroke[1]
        cut.append(st)
        return rho1, t, st

    monkeypatch.setattr(wt.WholeTrajectoryNLP, "solve", cut_first)
    sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "spiral_opposite.yaml",
                                solver={"lower_bound": False, "second_stage": "none", "segment_refine": 0})
    r = prpr_nlp.solve(sc, "global", ["31"])
    (first, *_) = r.stats["starts"]
    assert cut and r.ok and first["update"] == "adaptive", first
    assert first["monotone"]["iterations"] == 3 and first["monotone"]["result_N"] is None  # off its checks
    assert first["start_N"] > first["result_N"]
    assert r.max_force_N == pytest.approx(first["result_N"], rel=1e-9) and r.max_force_N < 270.0


def test_the_path_is_never_above_a_verified_candidates_path():
    """tests/scenarios/path_below_ppmp.yaml: the refinement from the poses' best candidate ended at
    380.2 N along the path (362.6 N after stage 2), above the PPMP case's 346.2 N and a PPMP pass's
    313.2 N (a start of the method). The refinement now runs from the candidate of lowest path too,
    and keeps the lower."""
    import prpr_nlp

    sc = prpr_nlp.load_scenario(Path(__file__).parent / "scenarios" / "path_below_ppmp.yaml",
                                solver={"lower_bound": False})
    ppmp, glob = (prpr_nlp.solve(sc, m, []) for m in ("ppmp", "global"))
    assert ppmp.ok and ppmp.singularity_crossings == 0 and glob.ok
    assert glob.max_force_between_steps_N <= ppmp.max_force_between_steps_N
    assert glob.stats["stage1_N"] <= ppmp.max_force_N * (1 + 1e-6)  # stage 2 may then spend its slack
    came = glob.stats["segment_refine_from"]
    assert came["path_N"] <= came["start_path_N"] * (1 + 1e-12) < came["poses_best_path_N"]
    assert glob.stats["stage1_between_N"] <= came["start_path_N"] * (1 + 1e-12)


def test_a_refinement_pass_that_fails_is_solved_again_with_the_adaptive_update(monkeypatch):
    """A refinement pass IPOPT does not finish (its monotone update) is solved again with the adaptive
    one, as stage 1's starts are; before, the refinement stopped there and kept the last solution
    (configs/spiral_opposite.yaml, 31 held: 2.6 % above its poses along the path, now 0.0 %)."""
    import prpr_nlp
    from prpr_nlp.methods import whole_trajectory as wt

    solve = wt.WholeTrajectoryNLP.solve
    calls = []

    def flaky(self, *a, **k):
        r, t, st = solve(self, *a, **k)
        if self.n_segment_points and k.get("monotone", True) and k.get("stage", 0) == 0:
            calls.append("monotone")
            st = dict(st, success=False, return_status="Maximum_Iterations_Exceeded")
        elif self.n_segment_points and k.get("stage", 0) == 0:
            calls.append("adaptive")
        return r, t, st

    monkeypatch.setattr(wt.WholeTrajectoryNLP, "solve", flaky)
    sc = prpr_nlp.load_scenario(spiral_dict(101), solver={"lower_bound": False, "second_stage": "none",
                                                           "segment_refine": 6})
    res = prpr_nlp.solve(sc, "global", [])
    passes = res.stats["segment_refine"]
    assert calls[:2] == ["monotone", "adaptive"] and passes, (calls, passes)
    first = passes[0]
    assert first["monotone"]["ipopt"] == "Maximum_Iterations_Exceeded" and first["update"] == "adaptive"
    assert len(passes) > 1 and res.ok  # the refinement went on from the retried pass


def test_the_refinement_pins_the_segments_beside_a_peak_too():
    """A pinned peak moves to the next segment (configs/spiral_opposite.yaml, nothing held: 716, 717,
    718, then 722 in successive passes, 277.9 N along the path after four): the points of a segment
    the refinement picks go on the segments beside it as well, each at its own peak."""
    from types import SimpleNamespace

    from prpr_nlp.methods.refinement import REFINE_DENSE, REFINE_NEIGHBOURS, with_peaks
    assert REFINE_NEIGHBOURS == 1
    nlp = SimpleNamespace(segment_k=np.array([3]), segment_u=np.array([0.5]))
    u = np.linspace(0.05, 0.95, 10)  # each segment's peak
    k, uu = with_peaks(nlp, np.array([0, 6]), u)
    assert k[0] == 3 and uu[0] == 0.5  # the NLP's own points first
    assert sorted(set(k[1:].tolist())) == [0, 1, 5, 6, 7]  # no segment -1: the first has one neighbour
    for seg in (0, 1, 5, 6, 7):
        on = uu[1:][k[1:] == seg]
        assert on.size == 1 + REFINE_DENSE and u[seg] in on


def test_no_segment_aware_dp_where_the_refinement_costs_no_force():
    """The first 61 poses of the seed, nothing held: the refinement's path is within SEGMENT_START_RISE of the
    poses' optimum, and the segment-aware DP does not run (no ``segment_dp`` in the stats)."""
    d = spiral_dict(61, refine=True)
    d["trajectory"]["beta_end_deg"] = 60 * 360 / 800
    d["solver"].update(lower_bound=False, second_stage="none")
    r = _global_cases(d, [()])[0]
    assert r.ok and "segment_dp" not in r.stats and r.stats["segment_refine"]
    assert r.max_force_between_steps_N <= 1.01 * r.stats["segment_refine"][0]["t_N"]
    # the result is the poses' own solution: final_solve_s is its solve's time
    start = next(x for x in r.stats["starts"] if f"ipopt[{x['start']}]" == r.stats["stage1_from"])
    assert r.stats["final_solve_s"] == start["solve_s"] > 0


def test_final_solve_s_is_the_time_of_the_refinement_pass_kept():
    """101 poses of the seed, nothing held: the result is a refinement pass's solution (``refined[...]``),
    and ``final_solve_s`` that pass's IPOPT time (it was 0.0 for every refined result)."""
    d = spiral_dict(101, refine=True)
    d["solver"].update(lower_bound=False, second_stage="none")
    r = _global_cases(d, [()])[0]
    kept = [p for p in r.stats["segment_refine"] if p.get("solution") == r.stats["stage1_from"]]
    assert r.ok and r.stats["stage1_from"].startswith("refined[") and len(kept) == 1
    assert r.stats["final_solve_s"] == kept[0]["solve_s"] > 0


def test_the_segment_dps_path_is_solved_refined_and_kept_when_its_path_is_lower():
    """refinement.segment_start on 101 poses of the whole spiral, 31 held, given as the path so far the DP's
    path of the other sign (387.3 N along the path): the DP path that charges the interior points, of lower
    path, is solved with points on its near-active segments, refined, and kept; its path is never above
    its start's, and its force is its own, through the model."""
    from types import SimpleNamespace

    from prpr_nlp.methods.candidate_check import check, points
    from prpr_nlp.methods.global_starts import segment_starts
    from prpr_nlp.methods.refinement import build, path_force, segment_start
    d = spiral_dict(101, refine=True)
    d["solver"].update(lower_bound=False, second_stage="none")
    sc, case = S.from_dict(d), SimpleNamespace(fixed=("31",))
    tr = sc.build_trajectory()
    F, model = np.asarray(sc.build_wrench(tr), float), Model(sc.manipulator.geometry)
    (lab_a, r_a, _), (lab_b, r_b, _) = segment_starts(sc, case, model, tr, F, 1)
    base = build(sc, case, model, tr, F, points=0)
    margin = sc.solver["guard_margin"]
    worse = check(model, tr, F, r_b, sc, margin, points(base))
    kept, samples = (base, worse[0], lab_b, r_b, worse[1]), sc.solver["between_step_samples"]
    own = path_force(model, tr, F, r_b, samples)
    # its path within SEGMENT_START_RISE of the poses' optimum given: nothing runs, nothing is recorded
    stats = {"dp_s": 0.0, "initialiser_s": 0.0, "stage1_solve_s": 0.0}
    assert segment_start(sc, case, model, tr, F, base, own / 1.005, kept, stats) is kept and "segment_dp" not in stats
    # a poses' optimum far below its path: the DP runs
    nlp, force, label, rho1, sg = segment_start(sc, case, model, tr, F, base, own / 2, kept, stats)
    sd = stats["segment_dp"]
    assert sd["kept_path_N"] == pytest.approx(own, rel=1e-12) and sd["poses_N"] == own / 2
    assert sd["grids_m"] == [sc.solver["segment_dp_grid_m"], sc.solver["dp_grid_m"]] and sd["dp_s"] > 0
    labels = [e["start"] for e in sd["starts"]]
    assert sorted(labels[:2]) == ["dp-segments+[10 mm]", "dp-segments-[10 mm]"] and sorted(labels[2:]) == [lab_a, lab_b]
    won = next(e for e in sd["starts"] if e["start"] == sd["kept"])
    assert won["verified"] and won["iterations"] > 0 and won["near_segments"] >= 1 and won["start"] in label
    assert stats["stage1_solve_s"] > 0
    path = path_force(model, tr, F, rho1, samples)
    assert path == pytest.approx(won["path_N"], rel=1e-12) and path <= won["start_path_N"] < sd["kept_path_N"]
    # solved in order of their paths, each only while below the lowest so far: the first solved is the lowest start
    solved = [e for e in sd["starts"] if "iterations" in e]
    lowest = min((e for e in sd["starts"] if e["verified"]), key=lambda e: e["start_path_N"])
    assert solved[0]["start"] == lowest["start"]
    assert all(path <= e["start_path_N"] for e in sd["starts"] if e["verified"])
    assert check(model, tr, F, rho1, sc, margin, points(nlp))[0] == pytest.approx(force, rel=1e-12)


@pytest.mark.slow  # 201 poses: the unit tests' are 41 to 101
def test_the_segment_dps_path_is_refined_when_bounding_the_path_costs_force():
    """When the refinement raises the force at the poses by more than SEGMENT_START_RISE, the path of the
    DP that charges one interior point a segment is refined too, and kept when its path is lower (seed,
    nothing held: 262.3 N along the path before, 250.1 N since). 201 poses of the whole spiral, 21 held:
    the refinement from the poses' optimum (242.1 N, 1,912 N along the path) walked to 353.7 N along the
    path; from the DP's path (257.7 N, 264.2 N along it) 255.4 N."""
    from prpr_nlp.methods.refinement import SEGMENT_START_RISE
    d = spiral_dict(201, refine=True)
    d["solver"].update(lower_bound=False, second_stage="none")
    from prpr_nlp import api
    r = api.solve(S.from_dict(d), "global", ["21"])
    st = r.stats
    sd = st["segment_dp"]
    assert r.ok and sd["poses_N"] == pytest.approx(st["segment_refine"][0]["t_N"], rel=1e-12)
    assert sd["kept_path_N"] > sd["poses_N"] * (1 + SEGMENT_START_RISE)
    verified = [e for e in sd["starts"] if e["verified"]]
    path = r.max_force_between_steps_N
    assert sd["kept"] == "dp-segments+" and path < 0.8 * sd["kept_path_N"]
    assert all(path <= e["start_path_N"] for e in verified) and path <= 1.01 * r.max_force_N
