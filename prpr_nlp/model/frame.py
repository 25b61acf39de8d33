"""The canonical frame of a scene: one numerical problem for a scene and its turned copies.

Turning the whole scene about the base's centre (``leg_angles_deg``, the trajectory and the wrench's
force by the same angle; ``phi`` and the moment stay, conventions.md) is the same problem: every
``|tau|``, length and energy is the same. But the inputs of the turned copy differ from the
original's in their last bits (the trajectory generated at shifted angles, tangents of rotated
chords: seen 3e-17 m, 3e-14 s and 1.4e-12 N on a figure-eight of 200 waypoints), and a nonconvex
solve of hundreds of iterations can part on such rounding and end in another local optimum (seen:
stage 2's energy 8e-4 and 1.4e-3 apart, docs/whole_trajectory_evidence.md, section 12).

So a method that must not part (``global``) solves the scene turned back until leg 1 sits at
:data:`LEG1_DEG`, with its inputs rounded to grids of powers of two whose steps are relative to the
scene's own sizes (:func:`steps`): a scene and its turned copies then hand the solver the same
numbers, unless one of them lies within its rounding error of a midpoint between two grid values.
Per number, the odds are its error over the step: on a small figure-eight of waypoints turned four
ways, no position or force of 5,001 poses differed, and 1 of 20,001 in two of the turns; the times,
sums of chords whose rounding grows along the path, differed in 1 or 2 of 5,001 and 2 to 11 of
20,001 (tests/test_frame.py).

The rounding moves each input by at most half a step: about 2^-31 of the base's side for positions
(1.2e-10 m on the seed), 2^-28 of the largest force for forces (4.8e-7 N), 2^-38 of the duration
for times (4.7e-10 s; never more than 2^-23 of the shortest step, so no step is lost), 2^-21 for
the tangents (which the solve does not read); the moments are not rotated and stay as they are. On
the configurations in ``configs/`` the steps are 2^-32 m, 2^-20 N and 2^-30 s. The case is
reported on the rounded inputs turned back into the user's frame (:func:`solved_inputs`), with the
scenario's geometry.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np

from .geometry import Geometry
from .trajectory import Trajectory

#: Where the canonical frame puts leg 1 (deg): the seed's angle, so the seed is not turned.
LEG1_DEG = 90.0

#: Bits below each scale at which the inputs are rounded (:func:`steps`): positions against the
#: base's side, forces against the largest force, times against the duration (``time``) and never
#: coarser than the shortest step allows (``step``), tangents (unit vectors) and leg angles
#: (degrees) absolutely.
#: The coarser the grid, the rarer a number whose two versions fall on either side of a midpoint:
#: the odds per number are its rounding error over the step. The errors of forces and tangents follow
#: those of the chords of a waypoint path (relative 1e-13 for chords of 4e-5 m at 0.03 m from the
#: centre), those of times grow along it (sums of chords), those of positions are the coordinates'
#: own (1e-17 m).
BITS = {"length": 30, "force": 27, "time": 37, "step": 22, "tangent": 20, "angle_deg": 30}


def snap(x, step: float) -> np.ndarray:
    """``x`` rounded to multiples of ``step`` (a power of two), with ``-0.0`` made ``0.0``."""
    return np.round(np.asarray(x, float) / step) * step + 0.0


def _power_below(scale: float, bits: int) -> float:
    """``2^(round(log2 scale) - bits)``: a power of two relative to ``scale``. Rounding the
    logarithm (not flooring it) keeps a scale that is itself a power of two, such as 1 N or 64 N,
    from falling on either side of the choice by rounding; it flips only next to ``2^(k + 1/2)``."""
    return 2.0 ** (round(math.log2(scale)) - bits) if scale > 0 and math.isfinite(scale) else 1.0


def steps(geometry: Geometry, tr: Trajectory, F) -> dict[str, float]:
    """The grid steps of one scene's inputs: sizes a turn does not change (the base's side exactly;
    the largest force and the shortest step to their rounding)."""
    F = np.asarray(F, float)
    dt = np.diff(tr.t)
    # times against the whole duration, but fine enough for the shortest step to stay a step
    time = min(_power_below(float(tr.t[-1] - tr.t[0]), BITS["time"]),
               _power_below(float(dt.min()) if dt.size else 0.0, BITS["step"]))
    return {"length": _power_below(geometry.base_side_m, BITS["length"]),
            "force": _power_below(float(np.hypot(F[:, 0], F[:, 1]).max(initial=0.0)), BITS["force"]),
            "time": time, "tangent": 2.0 ** -BITS["tangent"]}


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

    def to_canonical(self, tr: Trajectory, F, step: dict[str, float]) -> tuple[Trajectory, np.ndarray]:
        """The trajectory and wrench ``(N, 3)`` turned into this frame and rounded to ``step``
        (:func:`steps`)."""
        t = snap(tr.t, step["time"])
        tc = Trajectory(P=snap(self._turn(tr.P, -self.theta_rad), step["length"]), phi=np.array(tr.phi, float),
                        tangent=snap(self._turn(tr.tangent, -self.theta_rad), step["tangent"]), t=t)
        F = np.asarray(F, float)
        Fc = np.column_stack([snap(self._turn(F[:, :2], -self.theta_rad), step["force"]), F[:, 2]])
        return tc, Fc

    def to_user(self, tr: Trajectory, F) -> tuple[Trajectory, np.ndarray]:
        """A trajectory and wrench of this frame turned back into the user's (not rounded again)."""
        F = np.asarray(F, float)
        return (replace(tr, P=self._turn(tr.P, self.theta_rad), tangent=self._turn(tr.tangent, self.theta_rad)),
                np.column_stack([self._turn(F[:, :2], self.theta_rad), F[:, 2]]))


def canonical(geometry: Geometry) -> tuple[Geometry, Frame]:
    """The geometry in its canonical frame and the frame: leg 1 at :data:`LEG1_DEG`, the other
    legs where they were relative to it, every angle in [0, 360) (so that ``-30`` and ``330``, the
    same leg, are one number) and rounded to ``2^-BITS["angle_deg"]`` degree."""
    a = geometry.leg_angles_deg
    turn = math.remainder(a[0] - LEG1_DEG, 360.0)  # exact; 0 for a scene written 360 degrees on
    legs = tuple(float(x) for x in snap([(x - turn) % 360.0 for x in a], 2.0 ** -BITS["angle_deg"]) % 360.0)
    return replace(geometry, leg_angles_deg=legs), Frame(math.radians(turn))


def solved_inputs(geometry: Geometry, tr: Trajectory, F):
    """What a canonical-frame method solves and what its case is reported on: ``(geometry_c, tr_c,
    F_c, tr_u, F_u)``, the canonical geometry, trajectory and wrench, and the latter two turned back
    into the user's frame. The one place that makes them, for the runner and for ``--resume``'s check."""
    geometry_c, frame = canonical(geometry)
    tr_c, F_c = frame.to_canonical(tr, F, steps(geometry, tr, F))
    tr_u, F_u = frame.to_user(tr_c, F_c)
    return geometry_c, tr_c, F_c, tr_u, F_u
