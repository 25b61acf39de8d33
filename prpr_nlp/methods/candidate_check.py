"""A candidate of method ``global`` checked through the model: the stroke and speed limits,
the leg-swing limit, one sign of ``det(J2)`` at the poses and between them, and its largest force (what the NLP's
``t`` bounds). Every start, every IPOPT solution and stage 2's result pass here; the time spent
is the stats' ``checks_s``."""

from __future__ import annotations

import time

import numpy as np

from ..evaluation.feasibility import GUARD_MARGIN_SLACK, feasibility_violation
from ..evaluation.metrics import forces_at, max_force, pose_table, segment_forces, segment_peaks, singularity_crossings
from .settings import GlobalSettings

#: Time spent in :func:`check` (through the model), reset per case: the stats' ``checks_s``.
CHECK_TIME = [0.0]


def check(model, tr, F, rho1, scenario, margin: float, points=None):
    """(max force, sign of det(J2)) of a candidate, through the model: None if it breaks
    a stroke or a speed limit by more than 1e-6, turns a leg by more than the swing limit
    between two poses (:func:`swing_violation`), or changes the sign of det(J2) at a
    pose or at any sample of the straight segments between poses. With ``points``
    (segment, fraction) the force is the largest at the poses and at those points:
    what the NLP's ``t`` bounds."""
    t0 = time.perf_counter()
    try:
        return check_untimed(model, tr, F, rho1, scenario, margin, points)
    finally:
        CHECK_TIME[0] += time.perf_counter() - t0


def check_untimed(model, tr, F, rho1, scenario, margin, points):
    steps = pose_table(model, tr, F, rho1)
    if not np.all(np.isfinite(steps["det_J2"])):
        return None
    man = scenario.manipulator
    if feasibility_violation(steps, tr, man.stroke_m, man.max_speed_m_s, model.manipulator) is not None:
        return None
    if singularity_crossings(steps["det_J2"]) or np.min(np.abs(steps["det_J2"])) < GUARD_MARGIN_SLACK * margin:
        return None
    settings = GlobalSettings.of(scenario)
    if swing_violation(model, tr, F, rho1, settings.max_leg_swing_deg) > SWING_TOL_M2:
        return None
    samples = settings.between_step_samples
    _, det = segment_forces(model, tr, F, rho1, np.arange(tr.n_poses - 1), samples)
    if np.any(np.sign(det) != np.sign(steps["det_J2"][0])):
        return None
    force = max_force(steps)
    if points is not None and points[0].size:
        tau_s, det_s = forces_at(model, tr, F, rho1, points[0], points[1])
        if not np.all(np.isfinite(tau_s)) or np.any(np.sign(det_s) != np.sign(steps["det_J2"][0])):
            return None
        force = max(force, float(tau_s.max()))
    return force, float(np.sign(steps["det_J2"][0]))


def crossing_segments(model, tr, F, rho1, sign: float, samples: int) -> np.ndarray:
    """The segments on which ``det(J2)``, sampled as :func:`check_untimed` samples it, leaves ``sign``."""
    _, det = segment_forces(model, tr, F, rho1, np.arange(tr.n_poses - 1), samples)
    return np.flatnonzero(np.any(np.sign(det) != sign, axis=1))


#: Tolerance of the leg-swing check (m^2). The constraint compares products of leg vectors of about
#: 1e-2 m^2, so this is 1e-6 of them, as the other limits' 1e-6. It is active at optima (seen:
#: quickstart, nothing held, -5.9e-9 m^2: a leg turned by 90 degrees to IPOPT's tolerance).
SWING_TOL_M2 = 1e-8


def swing_violation(model, tr, F, rho1, max_leg_swing_deg: float) -> float:
    """How far the NLP's leg-swing limit is broken, at most over legs and steps (m^2; <= 0 when
    it holds): ``cos(swing) rho_i2(k) rho_i2(k+1) - d_i(k).d_i(k+1)``, ``d_i = B_i - A_i``, as
    :class:`~prpr_nlp.methods.whole_trajectory.WholeTrajectoryNLP` imposes it. Why checked here too:
    a start (a DP path, a PPMP pass) that breaks it is not a point of the NLP, so it must not
    become the result nor stage 2's start."""
    if tr.n_poses < 2:
        return -np.inf
    ev = model.evaluate(tr.P, tr.phi, rho1, F)
    d = ev["B"] - ev["A"]  # (N, 2, 3): leg vectors, legs in the last axis
    dots = np.einsum("kji,kji->ki", d[1:], d[:-1])
    cos_swing = float(np.cos(np.radians(max_leg_swing_deg)))
    lim = cos_swing * ev["rho2"][1:] * ev["rho2"][:-1] if abs(cos_swing) > 1e-12 else 0.0
    return float(np.max(lim - dots))


def peaks(model, tr, F, rho1, samples: int):
    """:func:`~prpr_nlp.evaluation.metrics.segment_peaks`, its time counted in :data:`CHECK_TIME` (the stats'
    ``checks_s``)."""
    t0 = time.perf_counter()
    try:
        return segment_peaks(model, tr, F, rho1, samples)
    finally:
        CHECK_TIME[0] += time.perf_counter() - t0


def path_force(model, tr, F, rho1, samples: int) -> float:
    """The largest force along the whole path (the poses and the segments between them), timed as :func:`peaks`."""
    return float(peaks(model, tr, F, rho1, samples)[0].max())


def points(nlp):
    """The NLP's segment points ``(k, u)``: where its ``t`` bounds the force between poses."""
    return nlp.segment_k, nlp.segment_u
