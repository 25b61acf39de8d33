"""The wrench the platform applies along a trajectory (Eq. 11, Section 5.2)."""

from __future__ import annotations

import numpy as np

from .trajectory import Trajectory


def wrench(traj: Trajectory, kind: str, force_N=0.0, force_sign=1.0, moment_Nm=0.0,
           force_xy_N=(0.0, 0.0)) -> np.ndarray:
    """(N, 3) wrench ``F = [f_x, f_y, m_z]`` applied by the manipulator (Eq. 11).

    ``tangential``: force of magnitude ``force_N`` along the direction of motion,
    times ``force_sign`` (-1 reverses the force and keeps the moment: Section 5.2).
    ``constant``: the same ``[force_xy_N, moment_Nm]`` at every pose.
    """
    N = traj.n_poses
    if kind == "tangential":
        f = force_sign * force_N * traj.tangent
    else:
        f = np.tile(np.asarray(force_xy_N, float), (N, 1))
    return np.column_stack([f, np.full(N, float(moment_Nm))])
