"""Is a result within every limit? Strokes at every pose and the velocity limits on
every step (finite differences, conventions.md), checked on the per-pose table."""

from __future__ import annotations

import numpy as np

from ..model import RPR, Trajectory
from .metrics import actuator_arrays

#: A result keeps the singularity margin when ``|det(J2)| >= GUARD_MARGIN_SLACK * guard_margin`` at every
#: pose. The PPMP's guard is an exterior penalty, met to within a fraction of the margin (on the seed: 0.00192 to
#: 0.0019998 for a margin of 0.002), not exactly; what matters is that det(J2) keeps its sign well away from 0.
#: Method global's checks use the same rule.
GUARD_MARGIN_SLACK = 0.5

#: Tolerance on strokes and velocity limits when a result is checked (m, m/s).
FEASIBILITY_TOL = 1e-6


def feasibility_violation(steps: dict, tr: Trajectory, stroke, max_speed, manipulator: str, held=(), start=None):
    """First constraint violated, as ``(pose, text)``, or None. Strokes at every pose,
    velocity limits on every step (finite differences, conventions.md); with ``held`` (leg indices,
    :func:`~prpr_nlp.model.combinations.held_indices`) those base lengths the same at every pose as at
    pose 0, and with ``start`` (three lengths: a given initial configuration) pose 0 at it, each to
    :data:`FEASIBILITY_TOL` (a method that moved a held actuator solved another problem)."""
    rho, _ = actuator_arrays(steps)
    names = ["rho11", "rho21", "rho31", "rho12", "rho22", "rho32"]
    cols = range(3, 6) if manipulator == RPR else range(6)
    lo, hi = stroke
    n = rho.shape[0]
    v = np.diff(rho, axis=0) / tr.dt[: n - 1, None]
    if manipulator != RPR and n:
        for j in range(3) if start is not None else ():
            if not abs(rho[0, j] - start[j]) <= FEASIBILITY_TOL:
                return 0, f"{names[j]} = {rho[0, j]:.6f} m at pose 0, not the given initial {start[j]} m"
        for j in held:
            moved = np.flatnonzero(~(np.abs(rho[:, j] - rho[0, j]) <= FEASIBILITY_TOL))
            if moved.size:
                k = int(moved[0])
                return k, f"{names[j]} is held, but {rho[k, j]:.6f} m at pose {k} against {rho[0, j]:.6f} m at pose 0"
    for k in range(n):
        for j in cols:
            if not lo - FEASIBILITY_TOL <= rho[k, j] <= hi + FEASIBILITY_TOL:
                return k, f"{names[j]} = {rho[k, j]:.6f} m outside stroke [{lo}, {hi}] m"
            if k > 0 and abs(v[k - 1, j]) > max_speed + FEASIBILITY_TOL:
                return k, f"speed of {names[j]} = {v[k - 1, j]:.6f} m/s beyond +-{max_speed} m/s"
    return None
