"""Property tests of the one model (hypothesis): statics, the 3-RPR limit, symmetries.

Every quantity comes from :class:`prpr_nlp.model.Model`; an independent check is
computed from the model's own outputs (``A``, ``B``, ``rho2``, ``J2T``, ``O``,
``n1``), never from a second copy of the physics.

What the symmetries of this model are (the platform joints sit at the polar angles
``leg_angles_deg + phi`` about ``P``, and ``n_i1`` runs from ``O_i`` towards
``O_{i+1}``, whatever the order of the labels):

* Rotation by 120 deg: ``leg_angles_deg + 120`` already turns the platform with the
  base, so the rigid rotation of a configuration is ``(R P, phi)`` in the rotated
  geometry, legs unrelabelled. Turning ``phi`` by 120 deg as well gives the rotation
  of the configuration at ``phi + 120 deg``, not at ``phi`` (for an equilateral
  platform, ``phi + 120 deg`` attaches every leg to the next platform joint: another
  configuration). Since the rotated base is the same triangle, the rotation is also a
  symmetry of one model: ``(R P, phi)``, base lengths moved to the next leg and the
  force rotated give ``tau'_{i+1} = tau_i``.
* Mirror about the x axis: negating the leg angles mirrors every ``O_i``, and because
  ``n_i1`` is built from the labels it becomes the mirrored direction (clockwise now):
  the mirrored configuration has the same base lengths, ``A`` and ``B`` mirrored, and
  the same forces with no relabelling. Relabelling the mirrored base
  counterclockwise instead builds the other hand of the 3-PRPR (it is chiral): its
  forces are not the mirrored ones, except at ``rho_i1 = 0`` (the 3-RPR, which is not
  chiral), where ``tau2`` is the mirrored one with legs 2 and 3 swapped.
"""

import math

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
import numpy as np

from conftest import seed_geometry
from prpr_nlp.model import PRPR, RPR, Geometry, Model

SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])

S = np.diag([1.0, -1.0])  # reflection about the x axis
SW = np.diag([1.0, -1.0, -1.0])  # its action on a wrench [fx, fy, mz]


def rot(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


_models: dict = {}


def model(geometry, manipulator=PRPR):
    key = (geometry, manipulator)
    if key not in _models:
        if len(_models) > 2000:
            _models.clear()
        _models[key] = Model(geometry, manipulator)
    return _models[key]


def one(m, P, phi, rho1, F):
    """The model at one pose, rows dropped."""
    ev = m.evaluate(np.asarray(P, float)[None], phi, np.asarray(rho1, float)[None], np.asarray(F, float)[None])
    return {k: v[0] for k, v in ev.items()}


# --- strategies -------------------------------------------------------------------

@st.composite
def geometries(draw, regular=False):
    """Base side 0.15 to 0.6 m, platform 5 to 40 % of it; leg angles 120 deg apart
    from a random offset, or (not regular) each moved by up to 30 deg."""
    side = draw(st.floats(0.15, 0.6))
    plat = side * draw(st.floats(0.05, 0.4))
    off = draw(st.floats(-180.0, 180.0))
    d = [0.0, 0.0] if regular else [draw(st.floats(-30.0, 30.0)) for _ in range(2)]
    return Geometry(side, plat, (off, off + 120.0 + d[0], off + 240.0 + d[1]))


@st.composite
def configurations(draw, regular=False, manipulator=PRPR, det_floor=1e-3):
    """(geometry, P, phi, rho1, F): a reachable, non-singular pose of the 3-PRPR.

    The strokes are those of the seed scaled to the base side ([0.01, 0.29] m for
    0.3 m): base and distal lengths inside them, ``|det(J2)| > det_floor r_p`` (the
    third row of ``J2^T`` scales with the platform radius ``r_p``), ``|F| > 0``.
    """
    g = draw(geometries(regular))
    lo, hi = g.base_side_m * 0.01 / 0.3, g.base_side_m * 0.29 / 0.3
    r, a = g.base_radius_m * draw(st.floats(0.0, 0.6)), draw(st.floats(-math.pi, math.pi))
    P = np.array([r * math.cos(a), r * math.sin(a)])
    phi = draw(st.floats(-math.pi, math.pi))
    rho1 = np.array([draw(st.floats(lo, hi)) for _ in range(3)])
    if manipulator == RPR:
        rho1 = np.zeros(3)
    F = np.array([draw(st.floats(-1000.0, 1000.0)), draw(st.floats(-1000.0, 1000.0)),
                  draw(st.floats(-100.0, 100.0))])
    assume(np.linalg.norm(F) > 1e-3)
    ev = one(model(g, manipulator), P, phi, rho1, F)
    assume(np.all((ev["rho2"] >= lo) & (ev["rho2"] <= hi)))
    assume(abs(ev["det_J2"]) > det_floor * g.platform_radius_m)
    return g, P, phi, rho1, F


def close(a, b, scale, rel=1e-9):
    np.testing.assert_allclose(a, b, rtol=0, atol=rel * max(scale, 1e-300))


# --- statics ----------------------------------------------------------------------

@settings(max_examples=300, **SETTINGS)
@given(configurations())
def test_equilibrium_residual(cfg):
    """J2^T tau2 = F (Eq. 2) to 1e-9 relative, with tau2 from Eq. (5)."""
    g, P, phi, rho1, F = cfg
    ev = one(model(g), P, phi, rho1, F)
    assert np.all(np.isfinite(ev["tau2"]))
    residual = ev["J2T"] @ ev["tau2"] - F
    assert np.linalg.norm(residual) / np.linalg.norm(F) < 1e-9


@settings(max_examples=150, **SETTINGS)
@given(configurations())
def test_base_forces_are_distal_forces_projected_on_the_base_joints(cfg):
    """tau_i1 = tau_i2 (n_i2 . n_i1), n_i2 = (B_i - A_i) / rho_i2 from the outputs (Eq. 4)."""
    g, P, phi, rho1, F = cfg
    m = model(g)
    ev = one(m, P, phi, rho1, F)
    n2 = (ev["B"] - ev["A"]) / ev["rho2"][None, :]
    np.testing.assert_allclose(np.linalg.norm(n2, axis=0), 1.0, atol=1e-12)
    # A_i lies on the base joint line of leg i, rho_i1 from O_i
    np.testing.assert_allclose(ev["A"], m.O + rho1[None, :] * m.n1, atol=1e-12)
    proj = np.einsum("ki,ki->i", n2, m.n1)
    np.testing.assert_allclose(ev["a_diag"], proj, atol=1e-12)
    close(ev["tau1"], ev["tau2"] * proj, np.abs(ev["tau2"]).max())
    # what method global's epigraph relies on: the largest of the six forces is a distal one
    assert np.all(np.abs(ev["tau1"]) <= np.abs(ev["tau2"]) * (1 + 1e-12))


@settings(max_examples=100, **SETTINGS)
@given(configurations(manipulator=RPR))
def test_prpr_with_zero_base_lengths_is_the_rpr(cfg):
    g, P, phi, _, F = cfg
    a = one(model(g, RPR), P, phi, np.zeros(3), F)
    b = one(model(g, PRPR), P, phi, np.zeros(3), F)
    for k in ("rho2", "A", "B", "J2T"):
        np.testing.assert_allclose(a[k], b[k], rtol=0, atol=1e-14, err_msg=k)
    close(a["tau2"], b["tau2"], np.abs(a["tau2"]).max(), 1e-12)
    assert a["det_J2"] == b["det_J2"] or abs(a["det_J2"] - b["det_J2"]) <= 1e-12 * abs(a["det_J2"])
    # the 3-RPR has no base actuators; its base joints sit on the vertices
    np.testing.assert_array_equal(a["tau1"], 0.0)
    np.testing.assert_allclose(a["A"], model(g, RPR).O, atol=1e-15)


# --- rotation by 120 deg -----------------------------------------------------------

@settings(max_examples=100, **SETTINGS)
@given(configurations(regular=True))
def test_rotating_everything_by_120_deg(cfg):
    """Geometry +120 deg, P -> R P, F -> (R f, m): the same forces, the same labels."""
    g, P, phi, rho1, F = cfg
    R = rot(120.0)
    g_rot = Geometry(g.base_side_m, g.platform_side_m, tuple(a + 120.0 for a in g.leg_angles_deg))
    m, m_rot = model(g), model(g_rot)
    np.testing.assert_allclose(m_rot.O, R @ m.O, atol=1e-14)
    np.testing.assert_allclose(m_rot.n1, R @ m.n1, atol=1e-14)
    FR = np.r_[R @ F[:2], F[2]]
    ev, ev_rot = one(m, P, phi, rho1, F), one(m_rot, R @ P, phi, rho1, FR)
    np.testing.assert_allclose(ev_rot["A"], R @ ev["A"], atol=1e-14)
    np.testing.assert_allclose(ev_rot["B"], R @ ev["B"], atol=1e-14)
    np.testing.assert_allclose(ev_rot["rho2"], ev["rho2"], atol=1e-14)
    scale = np.abs(ev["tau2"]).max()
    close(ev_rot["tau2"], ev["tau2"], scale)
    close(ev_rot["tau1"], ev["tau1"], scale)
    assert math.isclose(ev_rot["det_J2"], ev["det_J2"], rel_tol=1e-9)
    # The literal map of the issue (phi + 120 deg too) is the rotation of the
    # configuration at phi + 120 deg: same labels again.
    phi2 = phi + 2 * math.pi / 3
    ev2, ev2_rot = one(m, P, phi2, rho1, F), one(m_rot, R @ P, phi2, rho1, FR)
    if abs(ev2["det_J2"]) > 1e-3 * g.platform_radius_m:
        close(ev2_rot["tau2"], ev2["tau2"], np.abs(ev2["tau2"]).max())


@settings(max_examples=100, **SETTINGS)
@given(configurations(regular=True))
def test_threefold_symmetry_permutes_the_legs(cfg):
    """One model: the rotated base is the same triangle with O_i -> O_{i+1}, so
    (R P, phi), rho'_{i+1} = rho_i and (R f, m) give tau'_{i+1} = tau_i."""
    g, P, phi, rho1, F = cfg
    R = rot(120.0)
    m = model(g)
    nxt = [2, 0, 1]  # x'[i] = x[i - 1]: leg i - 1 becomes leg i
    np.testing.assert_allclose(m.O[:, [1, 2, 0]], R @ m.O, atol=1e-14)  # R O_i = O_{i+1}
    np.testing.assert_allclose(m.n1[:, [1, 2, 0]], R @ m.n1, atol=1e-14)
    ev = one(m, P, phi, rho1, F)
    ev_rot = one(m, R @ P, phi, rho1[nxt], np.r_[R @ F[:2], F[2]])
    np.testing.assert_allclose(ev_rot["B"], (R @ ev["B"])[:, nxt], atol=1e-14)
    np.testing.assert_allclose(ev_rot["A"], (R @ ev["A"])[:, nxt], atol=1e-14)
    scale = np.abs(ev["tau2"]).max()
    close(ev_rot["tau2"], ev["tau2"][nxt], scale)
    close(ev_rot["tau1"], ev["tau1"][nxt], scale)
    assert math.isclose(ev_rot["det_J2"], ev["det_J2"], rel_tol=1e-9)  # an even permutation


# --- mirror about the x axis ---------------------------------------------------------

@settings(max_examples=100, **SETTINGS)
@given(configurations())
def test_mirror_image_about_the_x_axis(cfg):
    """Leg angles negated, (x, -y), -phi, (fx, -fy, -mz): the same forces, same labels.

    The mirrored base is labelled clockwise and n_i1 (O_i towards O_{i+1}) is the
    mirror of the original n_i1, so the base lengths need no relabelling.
    """
    g, P, phi, rho1, F = cfg
    g_m = Geometry(g.base_side_m, g.platform_side_m, tuple(-a for a in g.leg_angles_deg))
    m, m_m = model(g), model(g_m)
    np.testing.assert_allclose(m_m.O, S @ m.O, atol=1e-14)
    np.testing.assert_allclose(m_m.n1, S @ m.n1, atol=1e-14)
    # the orientation of the base triangle is reversed
    def area(O):
        u, v = O[:, 1] - O[:, 0], O[:, 2] - O[:, 0]
        return u[0] * v[1] - u[1] * v[0]
    assert np.sign(area(m_m.O)) == -np.sign(area(m.O))
    ev, ev_m = one(m, P, phi, rho1, F), one(m_m, S @ P, -phi, rho1, SW @ F)
    np.testing.assert_allclose(ev_m["A"], S @ ev["A"], atol=1e-14)
    np.testing.assert_allclose(ev_m["B"], S @ ev["B"], atol=1e-14)
    np.testing.assert_allclose(ev_m["rho2"], ev["rho2"], atol=1e-14)
    np.testing.assert_allclose(ev_m["J2T"], SW @ ev["J2T"], atol=1e-13)
    scale = np.abs(ev["tau2"]).max()
    close(ev_m["tau2"], ev["tau2"], scale)
    close(ev_m["tau1"], ev["tau1"], scale)
    assert math.isclose(ev_m["det_J2"], ev["det_J2"], rel_tol=1e-9)  # det(SW) = 1


@settings(max_examples=50, **SETTINGS)
@given(configurations(regular=True, manipulator=RPR))
def test_mirror_relabelled_counterclockwise_is_the_rpr_with_legs_2_and_3_swapped(cfg):
    """Relabel the mirrored base counterclockwise (legs 2 and 3 swapped): for the 3-RPR
    (rho_i1 = 0) the distal forces are the mirrored ones, legs 2 and 3 swapped."""
    g, P, phi, _, F = cfg
    a1, a2, a3 = g.leg_angles_deg
    g_ccw = Geometry(g.base_side_m, g.platform_side_m, (-a1, -a3, -a2))
    swap = [0, 2, 1]
    m, m_ccw = model(g, RPR), model(g_ccw, RPR)
    np.testing.assert_allclose(m_ccw.O, (S @ m.O)[:, swap], atol=1e-14)
    ev, ev_m = one(m, P, phi, np.zeros(3), F), one(m_ccw, S @ P, -phi, np.zeros(3), SW @ F)
    np.testing.assert_allclose(ev_m["B"], (S @ ev["B"])[:, swap], atol=1e-14)
    close(ev_m["tau2"], ev["tau2"][swap], np.abs(ev["tau2"]).max())
    assert math.isclose(ev_m["det_J2"], -ev["det_J2"], rel_tol=1e-9)  # an odd permutation


def test_the_3prpr_is_chiral():
    """The counterclockwise-relabelled mirror of the 3-PRPR is another manipulator: its
    base joints run along other sides, so no choice of base lengths reproduces the
    mirrored forces in general. One example of the seed: the forces differ."""
    g = seed_geometry()
    g_ccw = Geometry(g.base_side_m, g.platform_side_m, (-90.0, -330.0, -210.0))
    m, m_ccw = model(g), model(g_ccw)
    # mirrored n_i1 run clockwise; the relabelled model's run counterclockwise
    np.testing.assert_allclose(-(S @ m.n1)[:, [2, 1, 0]], m_ccw.n1, atol=1e-14)
    P, phi, rho1, F = np.array([0.01, -0.02]), 0.3, np.array([0.1, 0.15, 0.2]), np.array([10.0, -5.0, 2.0])
    ev = one(m, P, phi, rho1, F)
    ev_m = one(m_ccw, S @ P, -phi, rho1[[0, 2, 1]], SW @ F)
    assert np.abs(ev_m["tau2"] - ev["tau2"][[0, 2, 1]]).max() > 1.0
