"""Physics of the one model: equilibrium, kinematics, singularities."""

import math

import numpy as np
import pytest

from conftest import seed_geometry
from prpr_nlp.evaluation.metrics import (
    max_force,
    max_force_between_steps,
    pose_table,
    segment_forces,
    singularity_crossings,
)
from prpr_nlp.model import PRPR, RPR, Model
from prpr_nlp.model import trajectory as T
from prpr_nlp.model.wrench import wrench

GEO = seed_geometry()


def _spiral(poses=101):
    tr = T.spiral((-0.05, 0.0), 0.03, 75, 0, 360, poses, 0.005, 30)
    return tr, wrench(tr, "tangential", 100.0, 1, 10.0)


@pytest.mark.parametrize("manipulator,rho", [(RPR, 0.0), (PRPR, 0.29), (PRPR, 0.12)])
def test_equilibrium_residual(manipulator, rho):
    tr, F = _spiral()
    ev = Model(GEO, manipulator).evaluate(tr.P, tr.phi, np.full((tr.n_poses, 3), rho), F)
    residual = np.einsum("nij,nj->ni", ev["J2T"], ev["tau2"]) - F
    rel = np.linalg.norm(residual, axis=1) / np.linalg.norm(F, axis=1)
    assert rel.max() < 1e-9


def test_base_forces_are_projections_of_distal_forces():
    tr, F = _spiral(41)
    m = Model(GEO, PRPR)
    ev = m.evaluate(tr.P, tr.phi, np.full((41, 3), 0.2), F)
    n2 = (ev["B"] - ev["A"]) / ev["rho2"][:, None, :]
    proj = np.einsum("nki,ki->ni", n2, m.n1)
    np.testing.assert_allclose(ev["tau1"], proj * ev["tau2"], atol=1e-9)


@pytest.mark.parametrize("outputs", [("J2T", "a_diag", "rho2"), ("a_diag", "A", "B", "J2T"), ("A", "B"), ("det_J2",)])
def test_a_subset_of_the_outputs_is_the_same_numbers(outputs):
    """The bounds' tables evaluate the columns alone: the same expressions, so the same bits."""
    tr, F = _spiral(41)
    m = Model(GEO, PRPR)
    rho1 = np.random.default_rng(3).uniform(0.01, 0.29, (41, 3))
    full, part = m.evaluate(tr.P, tr.phi, rho1, F), m.evaluate(tr.P, tr.phi, rho1, F, outputs)
    assert list(part) == list(outputs)
    for name in outputs:
        assert part[name].shape == full[name].shape and np.array_equal(part[name], full[name])
    for bad, message in [(("tau2", "tau3"), r"outputs: unknown \['tau3'\]"), ((), r"outputs: one or more names"),
                         (("A", "A"), r"each once, got \['A', 'A'\]"),
                         ("rho2", r"a sequence of names, got the string 'rho2'")]:
        with pytest.raises(ValueError, match=message):
            m.evaluate(tr.P, tr.phi, rho1, F, bad)


def test_inverse_kinematics_matches_forward_placement():
    tr, _ = _spiral(41)
    m = Model(GEO, PRPR)
    rho1 = np.random.default_rng(1).uniform(0.01, 0.29, (41, 3))
    ev = m.evaluate(tr.P, tr.phi, rho1, np.zeros((41, 3)))
    A, B = ev["A"], ev["B"]
    # A_i lies on side i of the base at distance rho_i1 from O_i
    np.testing.assert_allclose(np.linalg.norm(A - m.O[None], axis=1), rho1, atol=1e-12)
    # the platform is the equilateral triangle of side 0.05 centred on P, rotated by phi
    for i in range(3):
        np.testing.assert_allclose(np.linalg.norm(B[:, :, i] - B[:, :, (i + 1) % 3], axis=1), 0.05, atol=1e-12)
    np.testing.assert_allclose(B.mean(axis=2), tr.P, atol=1e-12)
    ang = np.arctan2(B[:, 1, 0] - tr.P[:, 1], B[:, 0, 0] - tr.P[:, 0])
    np.testing.assert_allclose(ang, math.radians(90 + 30), atol=1e-12)
    # rho_i2 is the length from A_i to B_i
    np.testing.assert_allclose(np.linalg.norm(B - A, axis=1), ev["rho2"], atol=1e-12)


def test_rpr_is_prpr_with_zero_base_lengths():
    tr, F = _spiral(41)
    a = Model(GEO, RPR).evaluate(tr.P, tr.phi, np.zeros((41, 3)), F)
    b = Model(GEO, PRPR).evaluate(tr.P, tr.phi, np.zeros((41, 3)), F)
    np.testing.assert_allclose(a["tau2"], b["tau2"], rtol=1e-12)
    np.testing.assert_allclose(a["det_J2"], b["det_J2"], rtol=1e-12)


def _concurrent_rho1(m, P, phi):
    """Base lengths whose distal lines all pass through P: a Type-2 singularity
    (the platform cannot resist a moment about P)."""
    B = m.evaluate(P[None], phi, np.zeros((1, 3)), np.zeros((1, 3)))["B"][0]
    rho = []
    for i in range(3):
        PB = B[:, i] - P
        c = lambda a, b: a[0] * b[1] - a[1] * b[0]
        # A_i = O_i + rho n_i1 on the line P + s PB:  c(PB, O_i - P) + rho c(PB, n_i1) = 0
        rho.append(-c(PB, m.O[:, i] - P) / c(PB, m.n1[:, i]))
    return np.array(rho)


def test_det_vanishes_and_force_grows_without_bound_at_concurrent_legs():
    m = Model(GEO, PRPR)
    P, phi = np.array([0.0, -0.01]), math.radians(30)
    rho_s = _concurrent_rho1(m, P, phi)
    assert np.all((rho_s > 0) & (rho_s < 0.3))
    F = np.array([[0.0, 0.0, 10.0]])
    at = m.evaluate(P[None], phi, rho_s[None], F)
    assert abs(at["det_J2"][0]) < 1e-12
    forces = []
    for eps in (1e-2, 1e-3, 1e-4, 1e-5):
        ev = m.evaluate(P[None], phi, (rho_s + eps)[None], F)
        forces.append(np.abs(ev["tau2"]).max())
    assert all(b > 5 * a for a, b in zip(forces, forces[1:]))
    assert forces[-1] > 1e5


def test_force_between_poses_sees_a_singularity_crossed_within_a_step():
    """Two poses at one point, base lengths on either side of a concurrent-legs singularity:
    small forces at both poses, det(J2) changes sign between them, and the figure is huge."""
    m = Model(GEO, PRPR)
    P, phi = np.array([0.0, -0.01]), math.radians(30)
    rho_s = _concurrent_rho1(m, P, phi)
    tr = T.Trajectory(P=np.array([P, P]), phi=np.full(2, phi), tangent=np.array([[1.0, 0.0]] * 2),
                      t=np.array([0.0, 1.0]))
    F = np.array([[0.0, 0.0, 10.0]] * 2)
    rho1 = np.array([rho_s - 0.004, rho_s + 0.006])
    steps = pose_table(m, tr, F, rho1)
    assert singularity_crossings(steps["det_J2"]) == 1
    assert max_force(steps) < 1e4
    assert 1e9 < max_force_between_steps(m, tr, F, rho1, 16) < np.inf


def test_force_between_poses_is_no_less_than_a_dense_sampling():
    tr, F = _spiral(41)
    m = Model(GEO, PRPR)
    rho1 = np.column_stack([np.linspace(0.05, 0.25, 41), np.full(41, 0.2), np.linspace(0.29, 0.1, 41)])
    dense, _ = segment_forces(m, tr, F, rho1, np.arange(40), 4096)
    refined = max_force_between_steps(m, tr, F, rho1, 16)
    assert refined >= dense.max() * (1 - 1e-9)
    assert refined <= dense.max() * (1 + 1e-6)  # a maximum on the segments, not beyond them
