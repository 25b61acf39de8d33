"""The canonical frame of a scene: one numerical problem for a scene and its turned copies.

Turning the whole scene about the base's centre (``leg_angles_deg``, the trajectory and the wrench's
force by the same angle; ``phi`` and the moment stay, conventions.md) is the same problem: every
``|tau|``, length and energy is the same. But the inputs of the turned copy differ from the
original's in their last bits (the trajectory generated at shifted angles, tangents of rotated
chords: seen 3e-17 m, 3e-14 s and 1.4e-12 N on a figure-eight of 200 waypoints), and a nonconvex
solve of hundreds of iterations can part on such rounding and end in another local optimum (seen:
stage 2's energy 8e-4 and 1.4e-3 apart, docs/whole_trajectory_evidence.md, section 12).

So a method that must not part (``global``) solves the scene turned back until leg 1 sits at
:data:`LEG1_DEG`, with every input rounded to a fixed grid of powers of two (:data:`QUANTA`): a
scene and its turned copies then give the same numbers to the solver, unless one of them lies
within its rounding error of a midpoint between two grid values (per number, the odds are that
error over the grid step: about 1e-7 for lengths, 3e-5 for times, 1.5e-6 for forces on that
figure-eight). The rounding moves the problem by less than the solver's tolerances (2.3e-10 m,
9.3e-10 s, 9.5e-7 N: 1e-8 of the seed's 100 N), and the result is reported on the rounded inputs
turned back (:meth:`Frame.to_user`), so every reported figure is of the problem solved.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np

from .geometry import Geometry
from .trajectory import Trajectory

#: Where the canonical frame puts leg 1 (deg): the seed's angle, so the seed is not turned.
LEG1_DEG = 90.0

#: Grid steps of the rounded inputs, powers of two (rounding to them is exact arithmetic).
QUANTA = {"length_m": 2.0 ** -32, "time_s": 2.0 ** -30, "force_N": 2.0 ** -20, "angle_deg": 2.0 ** -30}


def snap(x, step: float) -> np.ndarray:
    """``x`` rounded to multiples of ``step`` (a power of two), with ``-0.0`` made ``0.0``."""
    return np.round(np.asarray(x, float) / step) * step + 0.0


@dataclass(frozen=True)
class Frame:
    """The canonical frame of one scene: turned by ``-theta`` from the user's."""

    theta_rad: float

    def _turn(self, xy, angle):
        xy = np.asarray(xy, float)
        if angle == 0.0:
            return xy.copy()
        c, s = math.cos(angle), math.sin(angle)
        return np.column_stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]])

    def to_canonical(self, tr: Trajectory, F) -> tuple[Trajectory, np.ndarray]:
        """The trajectory and wrench ``(N, 3)`` turned into this frame and rounded (:data:`QUANTA`)."""
        q = QUANTA
        tc = Trajectory(P=snap(self._turn(tr.P, -self.theta_rad), q["length_m"]), phi=np.array(tr.phi, float),
                        tangent=self._turn(tr.tangent, -self.theta_rad), t=snap(tr.t, q["time_s"]))
        F = np.asarray(F, float)
        Fc = snap(np.column_stack([self._turn(F[:, :2], -self.theta_rad), F[:, 2]]), q["force_N"])
        return tc, Fc

    def to_user(self, tr: Trajectory, F) -> tuple[Trajectory, np.ndarray]:
        """A trajectory and wrench of this frame turned back into the user's (not rounded again)."""
        F = np.asarray(F, float)
        return (replace(tr, P=self._turn(tr.P, self.theta_rad), tangent=self._turn(tr.tangent, self.theta_rad)),
                np.column_stack([self._turn(F[:, :2], self.theta_rad), F[:, 2]]))


def canonical(geometry: Geometry) -> tuple[Geometry, Frame]:
    """The geometry in its canonical frame (leg 1 at :data:`LEG1_DEG`, the other legs where they
    were relative to it, rounded to ``QUANTA["angle_deg"]``) and the frame."""
    a = geometry.leg_angles_deg
    turn = a[0] - LEG1_DEG
    legs = tuple(float(x) for x in snap([x - turn for x in a], QUANTA["angle_deg"]))
    return replace(geometry, leg_angles_deg=legs), Frame(math.radians(turn))
