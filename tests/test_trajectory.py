"""Trajectories, timing and wrenches (Eqs. 10, 11; conventions.md)."""

import math

import numpy as np
import pytest

from prpr_nlp.model import trajectory as T
from prpr_nlp.model.wrench import wrench


def test_spiral_timing_matches_conventions():
    tr = T.spiral((-0.05, 0.0), 0.03, 75, 0, 360, 801, 0.005, 30)
    assert tr.n_poses == 801
    assert tr.dt[0] == pytest.approx(0.0488, abs=5e-4)
    assert tr.dt[-1] == pytest.approx(0.2624, abs=5e-4)
    assert tr.t[-1] == pytest.approx(101.65, abs=0.01)
    # constant speed: the chord of each step, divided by its time, is at most v and close to it
    chord = np.linalg.norm(np.diff(tr.P, axis=0), axis=1)
    np.testing.assert_allclose(chord / tr.dt, 0.005, rtol=1e-4)


def test_spiral_tangent_is_the_direction_of_motion():
    tr = T.spiral((-0.05, 0.0), 0.03, 75, 0, 360, 801, 0.005, 30)
    mid = np.diff(tr.P, axis=0)
    mid /= np.linalg.norm(mid, axis=1)[:, None]
    avg = tr.tangent[:-1] + tr.tangent[1:]
    avg /= np.linalg.norm(avg, axis=1)[:, None]
    np.testing.assert_allclose(mid, avg, atol=1e-4)  # chord vs mean tangent: O(dbeta^2)


def test_tangential_wrench_and_its_reversal():
    tr = T.spiral((-0.05, 0.0), 0.03, 75, 0, 360, 41, 0.005, 30)
    F = wrench(tr, "tangential", 100.0, 1, 10.0)
    beta = np.linspace(0, 2 * math.pi, 41)
    np.testing.assert_allclose(F[:, 0], 100 * np.cos(beta + math.radians(75)), atol=1e-12)
    np.testing.assert_allclose(F[:, 2], 10.0)
    Fr = wrench(tr, "tangential", 100.0, -1, 10.0)
    np.testing.assert_allclose(Fr[:, :2], -F[:, :2])
    np.testing.assert_allclose(Fr[:, 2], F[:, 2])


def test_circle_line_and_waypoints(tmp_path):
    c = T.circle((0.0, 0.0), 0.02, 0, 180, 41, 0.01, 30)
    assert c.t[-1] == pytest.approx(math.pi * 0.02 / 0.01)
    assert np.allclose(np.einsum("ni,ni->n", c.tangent, c.P), 0)
    ln = T.line((0, 0), (0.03, 0.04), 51, 0.005, 30)
    assert ln.t[-1] == pytest.approx(10.0)
    f = tmp_path / "w.csv"
    f.write_text("x_m,y_m\n0,0\n0.03,0\n0.03,0.04\n")
    w = T.waypoints(T.read_waypoints_csv(f), 0.01, 30)
    np.testing.assert_allclose(w.t, [0, 3, 7])
    np.testing.assert_allclose(w.tangent, [[1, 0], [0, 1], [0, 1]])
    F = wrench(w, "constant", force_xy_N=(1.0, 2.0), moment_Nm=3.0)
    np.testing.assert_allclose(F, [[1, 2, 3]] * 3)
