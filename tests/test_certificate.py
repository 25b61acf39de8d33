"""The certified lower bound (prpr_nlp/methods/certificate.py): below every point of the
relaxation the model evaluates, near its best and anywhere, and tight."""

import numpy as np
import pytest

from conftest import model_costs, spiral_dict
from prpr_nlp import api
from prpr_nlp.io import scenario as S
from prpr_nlp.methods import certificate as cert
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


def test_a_held_bound_is_below_the_relaxations_grid_point_and_close_to_it(seed41):
    model, tr, F = seed41
    value = best_point(model, tr, F, ("31",), STROKE, MARGIN, 0.014, 0.002)[1.0][0]
    r = cert.certified_bound(model, tr, F, ("31",), STROKE, MARGIN, 1.0, 0.014)  # the other sign: 100 s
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


def test_the_certified_bound_is_in_the_stats_and_below_the_result():
    sc = api.load_scenario(_seed(41), solver={"certify_bound": True})
    res = api.solve(sc, "global", [])  # nothing held: the poses apart, a second (held: test above)
    st = res.stats
    assert res.ok and set(st["lower_bound"]["certified"]["signs"]) == {"+", "-"}
    assert st["certified_bound_N"] <= res.max_force_N
    signs = st["lower_bound"]["certified"]["signs"].values()
    assert st["certified_bound_N"] <= min(v["upper_N"] for v in signs)  # a value of a point of the relaxation
    # the grid search and IPOPT's figure is a value of a point on the deciding poses: near the proved one
    assert st["certified_bound_N"] == pytest.approx(st["lower_bound_N"], rel=0.01)
    assert st["certified_gap"] == pytest.approx((res.max_force_N - st["certified_bound_N"]) / res.max_force_N)
    assert "certified" not in api.solve(api.load_scenario(_seed(41)), "global", []).stats["lower_bound"]
