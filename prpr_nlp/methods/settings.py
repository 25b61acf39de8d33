"""Typed settings of each method, built once per case from the resolved scenario.

The defaults live in one place, the scenario schema (:mod:`prpr_nlp.io.schema`); these
classes only give the values a method reads a name and a type, so that a method never
reads string keys deep inside.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StepSettings:
    """PPMP step 2, one pose problem (Eqs. 6, 8, 9): limits and the projected-Newton solver."""

    stroke: tuple[float, float]
    max_speed: float
    newton_iterations: int
    trust_radius_m: float  # first step's cap (infinity norm) at every pose
    guard_margin: float  # |det(J2)| margin of the singularity guard
    guard_weight: float = 1e12  # weight of the guard's exterior quadratic penalty (not a setting)


@dataclass(frozen=True)
class PPMPSettings:
    """Methods ``ppmp`` and ``ppmp-initial-pose``: step 2's settings and step 1's search (Eq. 7)."""

    step: StepSettings
    step2: str  # "newton" (projected Newton, one CasADi function) or "ipopt" (reference)
    seed: int
    multistart_points: int
    local_searches: int
    local_evaluations: int
    initial_pose_grid: int
    threads: int

    @classmethod
    def of(cls, scenario) -> "PPMPSettings":
        s, m = scenario.solver, scenario.manipulator
        step = StepSettings(stroke=tuple(m.stroke_m), max_speed=m.max_speed_m_s,
                            newton_iterations=s["newton_iterations"], trust_radius_m=s["trust_radius_m"],
                            guard_margin=s["guard_margin"])
        return cls(step=step, step2=s["step2"], seed=s["seed"], multistart_points=s["multistart_points"],
                   local_searches=s["local_searches"], local_evaluations=s["local_evaluations"],
                   initial_pose_grid=s["initial_pose_grid"], threads=s["threads"])
