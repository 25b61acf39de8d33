"""The manipulator's geometry (Section 5.1) and its kinds.

The numbers of the seed case study are not repeated here: they are the defaults of
the scenario schema (:mod:`prpr_nlp.io.schema`), the one place where defaults live.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

#: Manipulator kinds, as written in scenarios and results.
PRPR = "3-PRPR"
RPR = "3-RPR"
MANIPULATORS = (PRPR, RPR)


@dataclass(frozen=True)
class Geometry:
    """Every geometric number of the manipulator (Section 5.1)."""

    base_side_m: float
    platform_side_m: float
    leg_angles_deg: tuple[float, float, float]

    @property
    def base_radius_m(self) -> float:
        return self.base_side_m / math.sqrt(3.0)

    @property
    def platform_radius_m(self) -> float:
        return self.platform_side_m / math.sqrt(3.0)
