"""The lower bound's relaxation on a grid (prpr_nlp/methods/relaxation.py), against the model."""

import numpy as np
import pytest

from conftest import model_costs, spiral_dict
from prpr_nlp.io import scenario as S
from prpr_nlp.methods import relaxation as rx
from prpr_nlp.model import Model

STROKE = (0.01, 0.29)
MARGIN = 0.002


@pytest.fixture(scope="module")
def seed41():
    d = spiral_dict(41)
    d["trajectory"]["beta_end_deg"] = 40 * 360 / 800  # the first 41 poses of the seed spiral
    sc = S.from_dict(d | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    return Model(sc.manipulator.geometry), tr, np.asarray(sc.build_wrench(tr), float)


def test_leg_tables_give_the_models_statics_on_uneven_grids(seed41):
    """Each leg on a grid of its own (3, 5 and 4 values), several poses at once: the costs and
    det(J2) equal the model's at every grid point (indices into the tables, batched poses)."""
    model, tr, F = seed41
    values = [np.linspace(0.02, 0.28, 3), np.linspace(0.01, 0.29, 5), np.array([0.05, 0.1, 0.2, 0.27])]
    tab = rx.LegTables(model, tr, F, np.union1d(np.union1d(values[0], values[1]), values[2]), STROKE)
    poses = np.array([0, 7, 40])
    c, det = tab.costs(poses, tab.index(values))
    assert c.shape == det.shape == (3, 3, 5, 4)
    pts = np.array(np.meshgrid(*values, indexing="ij")).reshape(3, -1)
    for p, j in enumerate(poses):
        c0, d0 = model_costs(model, tr, F, j, pts)
        fin = np.isfinite(c0)
        assert fin.any() and np.array_equal(fin, np.isfinite(c[p].ravel()))
        np.testing.assert_allclose(c[p].ravel()[fin], c0[fin], rtol=1e-9)
        np.testing.assert_allclose(det[p].ravel(), d0, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("fixed,h", [(("21",), [0.1234]), (("11", "31"), [0.0517, 0.2666]),
                                     (("11", "21", "31"), [0.2873, 0.2891, 0.2802])])
def test_pose_values_at_held_lengths_off_the_grid_are_the_union_tables(seed41, fixed, h):
    """pose_values tables held lengths off the coarse grid on their own: each pose's minimum over the
    free lengths is the one of tables built on the union of the grid and those lengths, both signs."""
    model, tr, F = seed41
    coarse = rx.coarse_tables(model, tr, F, STROKE, 0.014)
    union = rx.LegTables(model, tr, F, np.union1d(coarse.u, h), STROKE)
    vals = rx.held_at(fixed, h, rx.grid(STROKE, 0.014))
    finite = 0
    for sign in (1.0, -1.0):
        got = rx.pose_values(model, tr, F, fixed, STROKE, MARGIN, 0.014, h, sign, coarse)
        want = rx.pose_minima(union, np.arange(tr.n_poses), MARGIN, vals, sign)[0]
        assert np.array_equal(got, want)
        finite += int(np.isfinite(want).sum())
    assert finite >= tr.n_poses  # a sign where every pose has a feasible point: the comparison means something


def test_pose_values_reuse_the_free_legs_products_for_every_held_leg(seed41):
    """With one held leg, pose_values makes the two free legs' products once per coarse tables and
    reuses them: over one set of tables, each leg held in turn and at two lengths, every pose's value
    is the one of tables built on the union, bit for bit (a product of the wrong pair would not be)."""
    model, tr, F = seed41
    coarse = rx.coarse_tables(model, tr, F, STROKE, 0.014)
    for fixed in (("11",), ("21",), ("31",), ("11",)):
        for h in ([0.1234], [0.2011]):
            union = rx.LegTables(model, tr, F, np.union1d(coarse.u, h), STROKE)
            want = rx.pose_minima(union, np.arange(tr.n_poses), MARGIN, rx.held_at(fixed, h, rx.grid(STROKE, 0.014)),
                                  1.0)[0]
            got = rx.pose_values(model, tr, F, fixed, STROKE, MARGIN, 0.014, h, 1.0, coarse)
            assert np.isfinite(want).sum() >= tr.n_poses // 2 and np.array_equal(got, want)
    assert sorted(coarse.crosses) == ["x12", "x23", "x31"]


@pytest.mark.parametrize("fixed", [("21",), ("11", "31")])
def test_held_table_is_the_max_over_poses_of_each_poses_min(seed41, fixed):
    """r(h) = max_k min_x c_k(h, x), by brute force through the model."""
    model, tr, F = seed41
    g = np.linspace(0.01, 0.29, 6)
    tab = rx.LegTables(model, tr, F, g, STROKE)
    poses = np.arange(tr.n_poses)
    R = rx.held_table(tab, poses, fixed, MARGIN, [g] * 3)
    held = [("11", "21", "31").index(f) for f in fixed]
    pts = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1)
    keys = np.ravel_multi_index(tuple(np.searchsorted(g, pts[i]) for i in held), (6,) * len(held))
    brute = {s: np.full(6 ** len(held), -np.inf) for s in (1.0, -1.0)}
    for j in poses:
        c, d = model_costs(model, tr, F, j, pts)
        for s in brute:
            cs = np.where(s * d >= MARGIN, c, np.inf)
            m = np.full(brute[s].size, np.inf)
            np.minimum.at(m, keys, cs)
            brute[s] = np.maximum(brute[s], m)
    for s in brute:
        np.testing.assert_allclose(R[s], brute[s], rtol=1e-9)


def test_a_small_chunk_changes_nothing(seed41, monkeypatch):
    model, tr, F = seed41
    g = np.linspace(0.01, 0.29, 7)
    tab = rx.LegTables(model, tr, F, g, STROKE)
    poses = np.arange(tr.n_poses)
    whole = rx.held_table(tab, poses, ("11",), MARGIN, [g] * 3)
    monkeypatch.setattr(rx, "CHUNK_POINTS", 50)  # one pose a chunk
    assert all(np.array_equal(whole[s], v) for s, v in rx.held_table(tab, poses, ("11",), MARGIN, [g] * 3).items())


@pytest.mark.parametrize("fixed", [(), ("31",), ("11", "31"), ("11", "21", "31")])
def test_best_point_is_a_point_of_the_relaxation_below_the_grids(seed41, fixed):
    """The value is the largest of the poses' own costs at the returned base lengths, as the model
    computes them; the held lengths are shared by every pose; det(J2) keeps the sign with the
    margin; the value is never above the coarse grid's, and here not above the best of the fine
    grid of the held lengths (with the coarse free ones)."""
    model, tr, F = seed41
    coarse, fine = 0.028, 0.007
    out = rx.best_point(model, tr, F, fixed, STROKE, MARGIN, coarse, fine)
    assert out
    gc, gf = rx.grid(STROKE, coarse), rx.grid(STROKE, fine)
    held = [("11", "21", "31").index(f) for f in fixed]
    free = [i for i in range(3) if i not in held]
    poses = np.arange(tr.n_poses)
    tab = rx.LegTables(model, tr, F, np.union1d(gc, gf), STROKE)
    Rc = rx.held_table(tab, poses, fixed, MARGIN, [gc] * 3)
    Rf = rx.held_table(tab, poses, fixed, MARGIN, [gf if i in held else gc for i in range(3)])
    for s, (value, h, per_pose, x) in out.items():
        assert value == pytest.approx(per_pose.max(), rel=1e-12)
        assert value <= Rc[s].min() * (1 + 1e-12) and value <= Rf[s].min() * (1 + 1e-12)
        np.testing.assert_array_equal(x[:, held], np.tile(h, (tr.n_poses, 1)))
        assert np.isin(x[:, free], np.union1d(gc, gf)).all()
        c, d = (np.array(v) for v in zip(*(model_costs(model, tr, F, j, x[j][:, None]) for j in poses)))
        np.testing.assert_allclose(c.ravel(), per_pose, rtol=1e-9)
        assert np.all(s * d.ravel() >= MARGIN)


def test_the_lazy_value_is_the_fine_grids_maximum(seed41):
    """Stopping once the largest fine minimum reaches the next coarse estimate gives the maximum
    of the fine minima over every pose."""
    model, tr, F = seed41
    gc, gf = rx.grid(STROKE, 0.028), rx.grid(STROKE, 0.007)
    tab = rx.LegTables(model, tr, F, np.union1d(gc, gf), STROKE)
    poses = np.arange(tr.n_poses)
    h, u = np.array([0.15]), np.union1d(gc, gf)
    v, per_pose, x = rx._lazy_value(tab, poses, MARGIN, [gc, gc, h], [u, u, h], 1.0, np.inf)
    full = rx.pose_minima(tab, poses, MARGIN, [u, u, h], 1.0)[0]
    assert np.isfinite(v) and v == pytest.approx(full.max(), rel=1e-12)
    assert np.all(per_pose >= full - 1e-9)  # the coarse estimates where it stopped: never below
    # told to beat a value below the maximum, it stops early: a value at least that, fewer poses fine
    calls = []
    real = rx.pose_minima
    spy = lambda *a: calls.append(len(a[1])) or real(*a)  # noqa: E731
    beat = 0.9 * full.max()
    try:
        rx.pose_minima = spy
        v2 = rx._lazy_value(tab, poses, MARGIN, [gc, gc, h], [u, u, h], 1.0, beat)[0]
    finally:
        rx.pose_minima = real
    assert v2 >= beat and sum(calls[1:]) < tr.n_poses


def test_a_bound_grid_whose_tables_would_not_fit_is_refused():
    """The per-leg tables over every pose: 120 bytes per pose and grid value, at most 2 GiB."""
    from prpr_nlp import api
    from prpr_nlp.exceptions import ScenarioError
    with pytest.raises(ScenarioError, match=r"^solver.bound_grid_m: the lower bound's tables over 2571 values of a "
                                            r"base length need about 5.75 GiB for 20000 poses \(at most 2 GiB\), "
                                            r"got 0.00018$"):
        api.load_scenario(api.configs_dir() / "spiral.yaml", trajectory={"poses": 20000},
                          solver={"bound_grid_m": 0.00018})
    api.load_scenario(api.configs_dir() / "spiral.yaml", trajectory={"poses": 20000},
                      solver={"bound_grid_m": 0.00018, "lower_bound": False})  # no bound, no tables
