"""The PPMP (Section 4): step 2 against IPOPT, constraints, Table 1 rows, step 1, statuses."""

import json

import numpy as np
import pytest
import yaml

from conftest import recheck_case, run_cli, spiral_dict, write_yaml
from prpr_nlp.io import scenario as S
from prpr_nlp.io.files import read_steps_csv
from prpr_nlp.methods import ppmp
from prpr_nlp.methods.ppmp_ipopt import Step2Ipopt
from prpr_nlp.methods.ppmp_step import Step2
from prpr_nlp.model import Model
from prpr_nlp.model.combinations import fixed_tag
from prpr_nlp.reporting.paper import TABLE1

PRINTED = {  # Table 1's printed starts, and what conventions.md recomputes from them (N, J)
    (): ((0.054, 0.202, 0.290), 314.8, 582),
    ("11",): ((0.010, 0.239, 0.280), 378.4, 544),
    ("31",): ((0.019, 0.182, 0.290), 314.8, 397),
    ("11", "21"): ((0.290, 0.290, 0.290), 387.3, 321),
    ("11", "31"): ((0.290, 0.290, 0.290), 387.3, 323),
    ("11", "21", "31"): ((0.290, 0.290, 0.290), 387.3, 197.9),
}
ORIGINAL_16 = ((0.288, 0.288, 0.283), 387.3, 571)


def _setup(poses=801, **solver):
    d = spiral_dict(poses)
    if poses != 801:  # the first poses of the seed spiral, same step pi/400
        d["trajectory"]["beta_end_deg"] = (poses - 1) * 360 / 800
    d["cases"] = [{"method": "ppmp"}]
    d["solver"].update(solver)
    sc = S.from_dict(d)
    tr = sc.build_trajectory()
    return sc, tr, sc.build_wrench(tr), Model(sc.manipulator.geometry)


def _forces(model, tr, F, rho1):
    ev = model.evaluate(tr.P[: len(rho1)], tr.phi[: len(rho1)], rho1, F[: len(rho1)])
    return ev, np.hstack([ev["tau1"], ev["tau2"]])


@pytest.mark.parametrize("fixed", [(), ("11",), ("21", "31")])
def test_newton_step2_matches_ipopt_pose_by_pose(fixed):
    sc, tr, F, model = _setup(101)
    settings = ppmp.step_settings(sc)
    start = PRINTED.get(fixed, ((0.074, 0.118, 0.255),))[0]
    a = Step2(model, fixed, settings).run(tr, F, start)
    b = Step2Ipopt(model, fixed, settings).run(tr, F, start)
    assert a[1].all() and a[2].all() and b[2].all()
    np.testing.assert_allclose(a[0], b[0], atol=2e-6)
    fa, fb = (np.abs(_forces(model, tr, F, r[0])[1]).max() for r in (a, b))
    assert fa == pytest.approx(fb, rel=1e-5)


def test_step2_result_meets_every_constraint_and_equilibrium():
    sc, tr, F, model = _setup(101)
    rho1, feasible, converged, iters, _ = Step2(model, (), ppmp.step_settings(sc)).run(tr, F, (0.15, 0.2, 0.25))
    assert feasible.all() and converged.all()
    ev, tau = _forces(model, tr, F, rho1)
    res = np.einsum("nij,nj->ni", ev["J2T"], ev["tau2"]) - F
    assert np.abs(res).max() / 100.0 < 1e-9
    rho = np.hstack([rho1, ev["rho2"]])
    assert rho.min() >= 0.01 - 1e-9 and rho.max() <= 0.29 + 1e-9
    v = np.diff(rho, axis=0) / tr.dt[:, None]
    assert np.abs(v).max() <= 0.15 + 1e-9
    # step 2 really minimises: no feasible nudge of the free lengths lowers tau^T tau at a pose
    k = 60
    f = lambda r1: float(np.sum(_forces(model, tr, F, np.tile(r1, (tr.n_poses, 1)))[1][k] ** 2))
    base = f(rho1[k])
    for i in range(3):
        for h in (1e-5, -1e-5):
            r = rho1[k].copy()
            r[i] += h
            if 0.01 <= r[i] <= 0.29 and abs(r[i] - rho1[k - 1, i]) <= 0.15 * tr.dt[k - 1]:
                assert f(r) >= base - 1e-6 * base


def test_step1_is_deterministic_and_seeded():
    sc, tr, F, model = _setup(41, multistart_points=8, local_searches=1, local_evaluations=12)
    case = sc.cases[0]
    solver = ppmp.CACHE.get(model, (), sc)
    x1 = ppmp.step1_initial(solver, model, tr, F, sc, case, False, {})
    x2 = ppmp.step1_initial(solver, model, tr, F, sc, case, False, {})
    np.testing.assert_array_equal(x1, x2)
    # the seed chooses the Latin hypercube: another seed samples other starts
    sc2, *_ = _setup(41, multistart_points=8, local_searches=1, local_evaluations=12, seed=7)
    seeded = {}
    for scen, seed in ((sc, 0), (sc2, 7)):
        stats = {}
        ppmp.step1_initial(solver, model, tr, F, scen, case, False, stats)
        seeded[seed] = stats["step1_best_sample_N"]
        assert stats["step1_evaluations"] >= 8 + 2 + 8  # corners, centre, [16]'s start, the samples
    assert seeded[0] != seeded[7]


def test_too_low_speed_limit_stops_at_the_first_infeasible_pose(tmp_path):
    d = spiral_dict(101)
    d["manipulator"]["max_speed_m_s"] = 0.002
    d["cases"] = [{"method": "ppmp", "fixed": ["11", "21", "31"], "initial": "given",
                   "initial_rho1_m": [0.29, 0.29, 0.29]}]
    out = tmp_path / "out"
    p = run_cli("run", write_yaml(tmp_path / "s.yaml", d), "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr
    c = json.loads((out / "summary.json").read_text())["cases"][0]
    assert c["status"] == "infeasible at pose 1"
    assert "pose 1" in c["message"]
    assert len(read_steps_csv(out / c["steps_csv"])["k"]) == 1


@pytest.mark.slow
@pytest.mark.parametrize("fixed", list(PRINTED), ids=lambda f: "-".join(f) or "none")
def test_printed_starts_reproduce_table1_full_trajectory(fixed):
    sc, tr, F, model = _setup(801)
    start, force, energy = PRINTED[fixed]
    rho1, feasible, converged, _, _ = Step2(model, fixed, ppmp.step_settings(sc)).run(tr, F, start)
    assert feasible.all() and converged.all()
    ev, tau = _forces(model, tr, F, rho1)
    rho = np.hstack([rho1, ev["rho2"]])
    assert np.abs(tau).max() == pytest.approx(force, rel=0.01)
    assert np.abs(tau[:-1] * np.diff(rho, axis=0)).sum() == pytest.approx(energy, rel=0.02)


@pytest.fixture(scope="module")
def table1_run(tmp_path_factory):
    """The seed scenario, every case, run through the command line as a user would (several minutes)."""
    root = S.Path(__file__).resolve().parents[1]
    out = tmp_path_factory.mktemp("table1") / "results"
    # the file as it is but for the certified bound (a minute of the run; its figures: tests/test_certificate.py
    # and test_global.test_seed_lower_bound_is_below_a_known_point_of_its_relaxation)
    d = yaml.safe_load((root / "configs" / "spiral.yaml").read_text())
    d["solver"]["certify_bound"] = False
    scenario = out.parent / "spiral.yaml"
    scenario.write_text(yaml.safe_dump(d, sort_keys=False))
    p = run_cli("run", scenario, "--out", out, cwd=str(root), timeout=1200)
    assert p.returncode == 0, p.stderr
    return out, p, {c["case"]: c for c in json.loads((out / "summary.json").read_text())["cases"]}


@pytest.mark.slow
def test_table1_run_step1_no_worse_than_paper(table1_run):
    out, p, cases = table1_run
    # Table 1 prints whole newtons: "no worse than the paper" is <= printed + 0.5 N
    for label, fixed, _, printed, _, _ in TABLE1[1:-1]:
        c = cases[f"ppmp_fixed-{fixed_tag(fixed)}"]
        assert c["status"] == "ok"
        assert c["max_force_N"] <= printed + 0.5, (label, c["max_force_N"])
    assert cases["ppmp-initial-pose_fixed-none"]["max_force_N"] == pytest.approx(387.3, abs=1.0)
    assert cases["printed_16"]["max_force_N"] == pytest.approx(ORIGINAL_16[1], rel=0.01)
    # the printed "none" start crosses a singularity between poses 750 and 751 (conventions.md)
    none = cases["printed_none"]
    assert none["singularity_crossings"] == 1 and none["max_force_between_steps_N"] > 35_000
    s = read_steps_csv(out / none["steps_csv"])
    assert np.sign(s["det_J2"][750]) != np.sign(s["det_J2"][751])
    assert "warning: printed_none crosses a Type-2 singularity" in p.stderr
    # the guard keeps det(J2) of one sign, at a cost
    g = cases["ppmp_fixed-none_guard"]
    assert g["singularity_crossings"] == 0 and g["max_force_N"] >= cases["ppmp_fixed-none"]["max_force_N"]
    table = (out / "table1.md").read_text()
    assert "| None | 0.054, 0.202, 0.290 | 315 | 18.6 | 583 |" in table


@pytest.mark.slow
def test_table1_run_figures_recompute_from_csv_and_meet_constraints(table1_run):
    out, _, cases = table1_run
    scenario = json.loads((out / "summary.json").read_text())["scenario"]
    for c in cases.values():
        if c["status"] != "ok":
            continue
        recheck_case(c, out, scenario)


@pytest.mark.slow
def test_table1_run_global_every_combination(table1_run):
    """global: ok, singularity-consistent, within every limit, no worse than a consistent PPMP."""
    from test_global import _check_csv

    out, _, cases = table1_run
    for _, fixed, *_ in TABLE1[1:-1]:
        tag = fixed_tag(fixed)
        g, pp = cases[f"global_fixed-{tag}"], cases[f"ppmp_fixed-{tag}"]
        assert g["status"] == "ok", (tag, g["status"], g["message"])
        assert g["singularity_crossings"] == 0
        # no dip through det(J2) = 0 within a step either: the force between poses stays of the same order
        assert g["max_force_between_steps_N"] < 1.5 * g["max_force_N"], (tag, g["max_force_between_steps_N"])
        _check_csv(g, out)
        for pp in (pp, cases[f"ppmp_fixed-{tag}_guard"]):
            if pp["status"] == "ok" and pp["singularity_crossings"] == 0:
                # stage 2's cap keeps a relative room of 1e-6 (stage2.CAP_ROOM): no more above it, but
                # for the canonical frame's rounding of the inputs (model/frame.py: the wrench by at
                # most 4.8e-7 N, 5e-9 of it; seen 1.8e-9 more, 11-31 held)
                assert g["max_force_N"] <= pp["max_force_N"] * (1 + 1e-6) * (1 + 1e-8), (tag, pp["case"])
        # stage 2: within 0.5 % of stage 1's force, and no dearer
        st = g["stats"]
        assert g["max_force_N"] <= st["stage1_N"] * 1.005 and g["energy_J"] <= st["stage1_energy_J"] + 1e-9
    # the seed's default refinement bounds the force along the whole path within 1 % of its force at
    # the poses, in every combination, below the poses-only problem's path (none held: 264.1 N)
    for _, fixed, *_ in TABLE1[1:-1]:
        g = cases[f"global_fixed-{fixed_tag(fixed)}"]
        assert g["max_force_between_steps_N"] <= 1.01 * g["max_force_N"], (fixed, g["max_force_between_steps_N"])
    none = cases["global_fixed-none"]
    assert none["max_force_between_steps_N"] < 264.0  # the paper's PPMP: 315 N at the poses, crossing
    # the poses-only optimum, where the refinement starts: a consistent solution below 240 N
    assert none["stats"]["segment_refine"][0]["t_N"] < 240.0
    assert "global: start (m)" in (out / "table1.md").read_text()
