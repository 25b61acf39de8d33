"""The canonical frame (prpr_nlp/model/frame.py): a scene and its turned copies hand the solver the
same numbers, and the rounding changes no input by more than its stated share. Pure numpy: fast."""

from pathlib import Path

import numpy as np
import pytest

from prpr_nlp.model import Geometry, wrench
from prpr_nlp.model.frame import canonical, solved_inputs, steps
from prpr_nlp.model.trajectory import read_waypoints_csv, waypoints

HERE = Path(__file__).parent / "scenarios"
LEGS = (90.0, 210.0, 330.0)


def _turned(xy, deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.column_stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]])


def _scene(xy, legs, force_N=100.0, speed=0.005):
    tr = waypoints(xy, speed_m_s=speed, phi_deg=30.0)
    return Geometry(0.3, 0.05, legs), tr, wrench(tr, "tangential", force_N=force_N, moment_Nm=10.0)


def _lemniscate(n):
    s = np.linspace(0.0, 2 * np.pi, n)
    return np.column_stack([-0.03 + 0.06 * np.sin(s) / 2, 0.06 * np.sin(s) * np.cos(s) / 2])


@pytest.mark.parametrize("legs", [(210.0, 330.0, 450.0), (210.0, 330.0, 90.0), (-150.0, -30.0, 90.0)])
def test_the_turned_legs_have_the_canonical_legs_of_the_original(legs):
    """The same manipulator turned by 120 degrees, however its angles are written."""
    assert canonical(Geometry(0.3, 0.05, legs))[0] == canonical(Geometry(0.3, 0.05, LEGS))[0]
    assert canonical(Geometry(0.3, 0.05, LEGS))[0].leg_angles_deg == LEGS
    assert canonical(Geometry(0.3, 0.05, (450.0, 570.0, 690.0)))[1].theta_rad == 0.0  # 360 degrees on: no turn


@pytest.mark.parametrize("xy,deg,legs", [
    (read_waypoints_csv(HERE / "figure_eight_101.csv"), 120.0, (210.0, 330.0, 90.0)),
    (read_waypoints_csv(HERE / "figure_eight_101.csv"), 37.0, (127.0, 247.0, 367.0)),
    (_lemniscate(801), 200.0, (290.0, 50.0, 170.0)),
])
def test_a_turned_scene_hands_the_solver_the_same_numbers(xy, deg, legs):
    """Bit for bit: positions, tangents, times and wrench of the canonical frame, the geometry too.
    (Not a certainty for long waypoint paths: their times are sums of chords, whose rounding grows
    along the path; of 5,001 times on this lemniscate 1 or 2 differed, of 20,001, 2 to 11.)"""
    g0, tr0, F0 = _scene(xy, LEGS)
    g1, tr1, F1 = _scene(_turned(xy, deg), legs)
    a, b = solved_inputs(g0, tr0, F0), solved_inputs(g1, tr1, F1)
    assert a[0] == b[0]
    for x, y in ((a[1].P, b[1].P), (a[1].tangent, b[1].tangent), (a[1].t, b[1].t), (a[1].phi, b[1].phi),
                 (a[2], b[2])):
        np.testing.assert_array_equal(x, y)
    assert np.abs(tr1.P - tr0.P).max() > 1e-3  # it was turned


@pytest.mark.parametrize("force_N,speed", [(100.0, 0.005), (1e-7, 0.005), (1e-3, 2e7), (5e4, 1e-4)])
def test_the_rounding_moves_no_input_by_more_than_its_share(force_N, speed):
    """Steps relative to the scene's own sizes: a tiny wrench is not zeroed, a tiny step is not
    collapsed; every input within half a step, and the steps within their share of the scales."""
    g, tr, F = _scene(_lemniscate(201), LEGS, force_N=force_N, speed=speed)
    st = steps(g, tr, F)
    _, _, _, tr_u, F_u = solved_inputs(g, tr, F)
    fmax = np.hypot(F[:, 0], F[:, 1]).max()
    assert st["force"] <= fmax * 2.0 ** -26.5 and np.abs(F_u[:, :2] - F[:, :2]).max() <= st["force"] / 2 * 1.001
    np.testing.assert_array_equal(F_u[:, 2], F[:, 2])  # the moment is not turned, nor rounded
    assert st["time"] <= np.diff(tr.t).min() * 2.0 ** -21.5 and np.abs(tr_u.t - tr.t).max() <= st["time"] / 2 * 1.001
    assert np.diff(tr_u.t).min() > 0
    assert np.abs(tr_u.P - tr.P).max() <= st["length"] / 2 * 1.001 and st["length"] <= 0.3 * 2.0 ** -29.5
