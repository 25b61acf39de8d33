"""The certified lower bound (prpr_nlp/methods/certificate.py): below every point of the
relaxation the model evaluates, near its best and anywhere, and tight."""

import json

import numpy as np
import pytest

from conftest import model_costs, spiral_dict
from prpr_nlp import api
from prpr_nlp.io import scenario as S
from prpr_nlp.methods import certificate
from prpr_nlp.methods import pose_bound as cert
from prpr_nlp.methods.relaxation import best_point
from prpr_nlp.model import Model

STROKE = (0.01, 0.29)
MARGIN = 0.002


def _seed(poses=41):
    d = spiral_dict(poses)
    d["trajectory"]["beta_end_deg"] = (poses - 1) * 360 / 800  # the first poses of the seed spiral
    return d


@pytest.fixture(scope="module")
def seed41():
    sc = S.from_dict(_seed() | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    return Model(sc.manipulator.geometry), tr, np.asarray(sc.build_wrench(tr), float)


@pytest.mark.parametrize("j,sign", [(0, 1.0), (20, 1.0), (40, -1.0)])
def test_a_pose_bound_is_below_every_point_near_its_best_and_anywhere(seed41, j, sign):
    model, tr, F = seed41
    tab = cert.PoseTables(model, tr, F, [j], STROKE)
    lower, upper, best = cert.pose_minimum(tab, 0, sign, MARGIN, STROKE, {}, [0, 1, 2])
    rng = np.random.default_rng(j)
    near = np.clip(best[:, None] + rng.uniform(-0.003, 0.003, (3, 30_000)), *STROKE)
    anywhere = rng.uniform(*STROKE, (3, 30_000))
    c, det = model_costs(model, tr, F, j, np.hstack([near, anywhere, best[:, None]]))
    ok = np.isfinite(c) & (sign * det >= MARGIN)
    assert ok[:30_000].mean() > 0.5  # the samples near the best are mostly feasible: they test the bound there
    assert c[ok].min() >= lower * (1 - 1e-12)
    # the upper value is the model's own at the best centre, and the bound is within the tolerance of it
    assert ok[-1] and c[-1] == pytest.approx(upper, rel=1e-9)
    assert lower >= upper * (1 - cert.TOL) - 1e-9


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_leg_whose_direction_flips_within_a_cell_gives_a_bound_still_below_every_point(sign):
    """A 0.06 m platform: at pose 749 of the seed spiral B_2 is 23 micrometres from side 2's line, and
    n_22 turns by 95 degrees within one cell (the tables raised there: no certificate in five
    combinations). A box holding that cell may point anywhere, and the bound stays below the model's
    points. (The turn is exact below 180 degrees, so here the figures are those of the cell's own arc.)"""
    sc = S.from_dict(spiral_dict(manipulator=spiral_dict()["manipulator"] | {"platform_side_m": 0.06})
                     | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F, model, j = np.asarray(sc.build_wrench(tr), float), Model(sc.manipulator.geometry), 749
    tab = cert.PoseTables(model, tr, F, [j], STROKE)
    flips = np.flatnonzero(np.diff(tab.cum_big[0, :, 1]))
    assert flips.size == 1 and tab.rho2[0, flips[0], 1] < 1e-4  # the cell where A_2 passes B_2
    # a box holding it points anywhere (leg 2: the whole circle), one beside it does not
    boxes = np.array([[[0, 16], [flips[0] - 1, flips[0] + 2], [0, 16]], [[0, 16], [flips[0] - 8, flips[0]], [0, 16]]])
    parts = cert._gather(tab, np.zeros(2, int), boxes)
    span = parts["span"][:, 1]
    assert span[0] == pytest.approx(2 * np.pi) and span[1] < np.pi
    # the coarse tables too: a box holding the cell, on their lengths, may point anywhere
    coarse = cert.PoseTables(model, tr, F, [j], STROKE, cert.COARSE)
    c0 = flips[0] // 16 * 16
    wild = cert._gather(coarse, np.zeros(1, int), np.array([[[0, 16], [c0, c0 + 16], [0, 16]]]))
    assert wild["span"][0, 1] == pytest.approx(2 * np.pi)
    lower, upper, best = cert.pose_minimum(tab, 0, sign, MARGIN, STROKE, {}, [0, 1, 2])
    rng = np.random.default_rng(7)
    near_flip = np.clip(rng.uniform(*STROKE, (3, 20_000)) * [[1], [0], [1]] + [[0], [tab.g[flips[0]]], [0]]
                        + rng.uniform(-0.02, 0.02, (3, 20_000)) * [[0], [1], [0]], *STROKE)  # rho_22 up to 2 cm
    pts = np.hstack([near_flip, rng.uniform(*STROKE, (3, 20_000)), best[:, None]])
    c, det = model_costs(model, tr, F, j, pts)
    ok = np.isfinite(c) & (sign * det >= MARGIN)
    assert ok[:20_000].sum() > 500 and c[ok].min() >= lower * (1 - 1e-12)
    # not within TOL of it here: at this pose and the next (no flip there) the budget of boxes ends first
    assert ok[-1] and c[-1] == pytest.approx(upper, rel=1e-9) and upper * 0.99 <= lower <= upper


def _aligned_boxes(rng, n, step):
    """Boxes as the branch and bound makes them (halves of halves of the stroke's cells), each at least
    ``2 step`` cells wide: their ends and middles are on the coarse tables' lengths."""
    widths = 2 ** rng.integers(int(np.log2(2 * step)), int(np.log2(cert.CELLS)) + 1, (n, 3))
    lo = rng.integers(0, cert.CELLS // widths) * widths
    return np.stack([lo, lo + widths], axis=-1)


def test_a_box_reads_the_same_figures_from_the_coarse_tables_as_from_the_full_ones(seed41):
    """TieredTables: a box whose ends and middle are on every COARSE-th length reads the coarse tables;
    there every figure is the full tables' (the same lengths, the same model), the arcs' ends up to turns
    of 2 pi and rounding, and a narrower box is sent to the full tables."""
    model, tr, F = seed41
    poses = [3, 17, 40]
    full = cert.PoseTables(model, tr, F, poses, STROKE)
    coarse = cert.PoseTables(model, tr, F, poses, STROKE, cert.COARSE)
    assert np.array_equal(coarse.g, full.g[::cert.COARSE])
    rng = np.random.default_rng(3)
    boxes, k = _aligned_boxes(rng, 300, cert.COARSE), rng.integers(0, 3, 300)
    a, b = cert._gather(full, k, boxes), cert._gather(coarse, k, boxes)
    for name in ("A1", "A2", "B", "dmax", "C", "a", "rho2", "M", "F", "n1", "n2"):
        assert np.array_equal(a[name], b[name]), name
    np.testing.assert_allclose(b["span"], a["span"], rtol=0, atol=1e-12)
    # through the tiers: those boxes at the coarse tables, one a cell wide at the full ones
    tiers = cert.TieredTables(model, tr, F, STROKE)
    narrow = np.array([[[0, 1], [0, 4096], [8, 16]]])
    tables, group, index = cert._resolve([(tiers, j) for j in poses], np.concatenate([boxes[:2], narrow]),
                                         np.array([0, 1, 2]))
    assert [t.step for t in tables] == [cert.COARSE, 1] and group.tolist() == [0, 0, 1] and index.tolist() == [0, 1, 0]


@pytest.mark.parametrize("held", [{}, {1: (1024, 1536)}, {0: (0, 2048), 2: (2048, 2560)}])
def test_the_tiered_tables_give_a_poses_bound_of_its_full_tables(seed41, held):
    """pose_minima over TieredTables (the coarse tables for wide boxes, the full ones below) proves the
    bound and finds the value of the full tables alone, at several poses, held lengths or none."""
    model, tr, F = seed41
    free = [i for i in range(3) if i not in held]
    poses = [0, 21, 33]
    width = min((b - a for a, b in held.values()), default=1)
    tiers = cert.TieredTables(model, tr, F, STROKE)
    got = cert.pose_minima([(tiers, j) for j in poses], 1.0, MARGIN, STROKE, held, free, min_width=width)
    full = cert.PoseTables(model, tr, F, poses, STROKE)
    want = cert.pose_minima([(full, q) for q in range(3)], 1.0, MARGIN, STROKE, held, free, min_width=width)
    for (lo_g, up_g, x_g), (lo_w, up_w, x_w) in zip(got, want):
        assert lo_g == pytest.approx(lo_w, rel=1e-12) and up_g == pytest.approx(up_w, rel=1e-12)
        assert np.isfinite(up_w) and np.array_equal(x_g, x_w)


def test_a_held_bound_is_below_the_relaxations_grid_point_and_close_to_it(seed41):
    model, tr, F = seed41
    value = best_point(model, tr, F, ("31",), STROKE, MARGIN, 0.014, 0.002)[1.0][0]
    r = certificate.certified_bound(model, tr, F, ("31",), STROKE, MARGIN, 1.0, 0.014)  # the other sign: 100 s
    assert r["N"] <= value * (1 + 1e-12) and r["N"] <= r["upper_N"]
    assert r["N"] >= value * 0.99, (r, value)  # the grid point's held lengths are near the best ones
    # the relaxation at a held length, from the model alone on a 2 mm grid of the free ones, every pose:
    # never below the proved figure (at the point it found, and at the box it proved last)
    g = np.linspace(*STROKE, 141)
    x1, x2 = np.meshgrid(g, g, indexing="ij")
    for h in (r["upper_h_m"][0], r["weakest_h_m"][0], 0.15):
        pts = np.vstack([x1.ravel(), x2.ravel(), np.full(x1.size, h)])
        worst = 0.0
        for j in range(tr.n_poses):
            c, det = model_costs(model, tr, F, j, pts)
            worst = max(worst, np.where(det >= MARGIN, c, np.inf).min())
        assert worst >= r["N"] * (1 - 1e-12), (h, worst, r["N"])


def test_the_lower_bound_is_the_certificates_and_below_the_result():
    """``lower_bound_N`` is the proved figure (the default), ``relaxation_point_N`` the grid search's
    value of a point; without the certificate no bound is claimed."""
    sc = api.load_scenario(_seed(41), solver={"certify_bound": True})
    res = api.solve(sc, "global", [])  # nothing held: the poses apart, a second (held: test above)
    st = res.stats
    assert res.ok and set(st["lower_bound"]["certified"]["signs"]) == {"+", "-"}
    signs = st["lower_bound"]["certified"]["signs"].values()
    assert st["lower_bound_N"] == min(v["N"] for v in signs) <= res.max_force_N
    assert st["lower_bound_N"] <= min(v["upper_N"] for v in signs)  # a value of a point of the relaxation
    # the grid search and IPOPT's figure is a value of a point on the deciding poses: near the proved one
    assert st["lower_bound_N"] == pytest.approx(st["relaxation_point_N"], rel=0.01)
    assert st["gap"] == pytest.approx((res.max_force_N - st["lower_bound_N"]) / res.max_force_N)
    off = api.solve(api.load_scenario(_seed(41), solver={"certify_bound": False}), "global", []).stats
    assert "certified" not in off["lower_bound"] and off["lower_bound_N"] is None and off["gap"] is None
    assert off["relaxation_point_N"] == st["relaxation_point_N"]


@pytest.mark.parametrize("turn", ["negated", "rotated"])
def test_the_certificate_is_the_same_on_an_equivalent_problem(turn):
    """The wrench negated, or the scene turned by 120 degrees with the legs: the same proved figure."""
    d = _seed() | {"cases": [{"method": "global", "fixed": ["31"]}]}
    d["solver"].update(certify_bound=True, certify_boxes=30, second_stage="none")  # a budget spent: the same too
    other = json.loads(json.dumps(d))
    if turn == "negated":
        other["wrench"].update(force_sign=-other["wrench"].get("force_sign", 1),
                               moment_Nm=-other["wrench"]["moment_Nm"])
    else:
        d["trajectory"] = {"kind": "circle", "center_m": [0.0, 0.0], "radius_m": 0.03, "start_deg": 0.0,
                           "end_deg": 90.0, "poses": 41, "speed_m_s": 0.005, "phi_deg": 30.0}
        other = json.loads(json.dumps(d))
        other["manipulator"]["leg_angles_deg"] = [a + 120.0 for a in d["manipulator"]["leg_angles_deg"]]
        other["trajectory"].update(start_deg=120.0, end_deg=210.0)
    a, b = (api.solve(api.load_scenario(x), "global", ["31"]).stats for x in (d, other))
    assert a["lower_bound"]["certified"]["signs"]["-"]["boxes"] == 30
    assert a["lower_bound_N"] == pytest.approx(b["lower_bound_N"], rel=1e-9)
    assert a["gap"] == pytest.approx(b["gap"], rel=1e-6, abs=1e-9)


def test_a_spent_budget_gives_a_proved_figure_that_only_rises_with_the_budget(seed41):
    """Best first: the figure of a spent budget is the least bound of the boxes left, below the
    closed figure, and a larger budget never lowers it."""
    model, tr, F = seed41
    runs = [certificate.certified_bound(model, tr, F, ("31",), STROKE, MARGIN, 1.0, 0.014, max_held_boxes=b)
            for b in (3, 12, 10_000)]
    assert [r["closed"] for r in runs] == [False, False, True]
    assert [r["boxes"] for r in runs[:2]] == [3, 12]
    assert runs[0]["N"] <= runs[1]["N"] <= runs[2]["N"] <= runs[2]["upper_N"]
    assert runs[0]["N"] < runs[2]["N"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_arcs_extremes_are_those_of_their_points(seed):
    """pose_bound's arcs without angles: the largest |g . n|, and the range of m . n, over an arc of
    any span (below pi, from pi on, the whole circle) are those of the arc's points, sampled finely."""
    rng = np.random.default_rng(seed)
    n = 400
    t0 = rng.uniform(-np.pi, np.pi, n)
    span = np.concatenate([rng.uniform(0, np.pi, n // 2), rng.uniform(np.pi, 2 * np.pi, n // 4),
                           np.full(n // 4, 2 * np.pi)])
    unit = lambda t: np.stack([np.cos(t), np.sin(t)], axis=-1)  # noqa: E731
    n1, n2, g = unit(t0), unit(t0 + span), rng.normal(size=(n, 2))
    ts = t0[:, None] + span[:, None] * np.linspace(0, 1, 20_001)[None, :]
    dots = g[:, 0, None] * np.cos(ts) + g[:, 1, None] * np.sin(ts)
    np.testing.assert_allclose(cert._arc_abs_max(g, n1, n2, span), np.abs(dots).max(axis=1), rtol=1e-6)
    lo, hi = cert._arc_range(g, n1, n2, span)
    np.testing.assert_allclose(lo, dots.min(axis=1), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(hi, dots.max(axis=1), rtol=1e-6, atol=1e-9)


def test_the_poses_of_several_held_boxes_bounded_together_give_each_its_own_figures(seed41):
    """certificate.HELD_BATCH: pose_minima with each item's own held cells, stop and width gives each
    item exactly what it gives alone."""
    model, tr, F = seed41
    tiers = cert.TieredTables(model, tr, F, STROKE)
    asks = [(3, {1: (1024, 1536)}, np.inf, 512), (17, {1: (0, 2048)}, 250.0, 2048), (3, {1: (1536, 1600)}, np.inf, 64)]
    together = cert.pose_minima([(tiers, k) for k, *_ in asks], 1.0, MARGIN, STROKE, [h for _, h, _, _ in asks],
                                [0, 2], stop_above=[s for *_, s, _ in asks], min_width=[w for *_, w in asks])
    for (k, h, stop, w), got in zip(asks, together):
        alone = cert.pose_minima([(tiers, k)], 1.0, MARGIN, STROKE, h, [0, 2], stop_above=stop, min_width=w)[0]
        assert got[:2] == alone[:2] and np.array_equal(got[2], alone[2])


def test_a_batch_of_held_boxes_proves_what_one_at_a_time_proves(seed41):
    """Boxes taken HELD_BATCH at a time, or one at a time: both close, within the tolerance of each other."""
    model, tr, F = seed41
    one, eight = (certificate.certified_bound(model, tr, F, ("11", "21"), STROKE, MARGIN, 1.0, 0.014, batch=b)
                  for b in (1, 8))
    assert one["closed"] and eight["closed"]
    assert eight["N"] == pytest.approx(one["N"], rel=certificate.HELD_TOL[2])


@pytest.mark.parametrize("batch", [0, -1, 2.5])
def test_a_batch_below_one_box_is_refused(seed41, batch):
    model, tr, F = seed41
    with pytest.raises(ValueError, match="batch: must be an integer of at least 1"):
        certificate.certified_bound(model, tr, F, ("11",), STROKE, MARGIN, 1.0, 0.014, batch=batch)


def test_the_poses_where_a_box_centre_is_infeasible_are_spread_over_the_path():
    """The infeasible poses (first, in pose order) come out spread: every part of the path among the
    first few, the same set, and the poses with values after them unchanged."""
    vals = np.r_[np.full(800, np.inf), np.linspace(300.0, 200.0, 40)]
    order = np.argsort(-vals, kind="stable")
    out = certificate._spread_infeasible(order, 800)
    assert sorted(out[:800]) == list(range(800)) and list(out[800:]) == list(order[800:])
    first = np.sort(out[:8])  # eight of 800 around the path: no gap, the wrap included, much above 100
    assert np.diff(np.r_[first, first[0] + 800]).max() < 150, first
    assert list(certificate._spread_infeasible(order, 0)) == list(order)


def test_a_box_looks_for_the_poses_that_exclude_it_all_along_the_path(monkeypatch):
    """All three held: the relaxation is the problem, its feasible held lengths a small region at the
    strokes' end, and a box around it is infeasible at many poses, each excluding another part of it.
    With few poses a box, the first ones by index (the path's start, alike) leave such boxes open: the
    figure stayed at 232.5 N, 40 % below the result, after 300 boxes. Spread over the path, they close
    it within the tolerance of the point found (101 poses of the seed spiral, sign -1)."""
    sc = S.from_dict(spiral_dict(101) | {"cases": [{"method": "global"}]})
    tr = sc.build_trajectory()
    F, model = np.asarray(sc.build_wrench(tr), float), Model(sc.manipulator.geometry)
    monkeypatch.setattr(certificate, "MAX_POSES", 8)
    r = certificate.certified_bound(model, tr, F, ("11", "21", "31"), STROKE, MARGIN, -1.0, 0.014,
                                    max_held_boxes=300)
    assert r["closed"] and r["N"] >= r["upper_N"] * (1 - certificate.HELD_TOL[3]), r
    # the result of this combination (every base length at 0.29 m): never below the proved figure
    c = max(model_costs(model, tr, F, j, np.full((3, 1), 0.29))[0][0] for j in range(tr.n_poses))
    assert r["N"] <= c * (1 + 1e-12) and r["N"] >= 0.99 * c, (r["N"], c)
