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


@dataclass(frozen=True)
class GlobalSettings:
    """Method ``global``: the whole-trajectory NLP, its initialiser, stage 2, the segment
    points and the lower bound (docs/formulation.md, docs/whole_trajectory_evidence.md)."""

    formulation: str  # "lifted" (tau2 variables, J2^T tau2 = F) or "condensed" (tau2 = J2^-T F)
    dp_grid_m: float  # cell of the dynamic-programming initialiser (and of the lower bound's coarse grid)
    dp_start_grids_m: tuple  # further DP grids, the best path of each refined by one IPOPT solve
    second_stage: str  # "energy", "tau2" or "none"
    force_slack: float  # stage 2 keeps the max force within (1 + slack) of stage 1's
    ipopt_max_iter: int  # IPOPT budget of a stage-1 solve
    global_refine: int  # starts refined by IPOPT at most
    global_ppmp_step1: bool  # also start from the PPMP's step 1
    stage2_max_iter: int  # IPOPT budget of stage 2
    ipopt_max_wall_s: float  # a wall-time safety net per IPOPT solve
    max_leg_swing_deg: float  # largest turn of a distal leg between two poses
    guard_margin: float  # s det(J2) >= guard_margin at every pose
    between_step_samples: int  # samples of each segment in the checks
    segment_points: int  # interior points per segment in the epigraph (0: the poses only)
    segment_refine: int  # passes of refinement at the segments' peaks
    segment_tol: float  # relative excess a segment may have before it is refined
    segment_dp_grid_m: float  # cell of the segment-aware DP that starts the refinement alone
    lower_bound: bool  # compute the uncoupled lower bound
    bound_grid_m: float  # the lower bound's fine grid of the held lengths
    certify_bound: bool  # prove a lower bound of the relaxation (methods/certificate.py)
    certify_boxes: int  # the certificate's budget of held boxes a sign
    threads: int  # parallel evaluations (0: automatic)

    @classmethod
    def of(cls, scenario) -> "GlobalSettings":
        return cls(**{f: tuple(v) if isinstance(v := scenario.solver[f], list) else v
                      for f in cls.__dataclass_fields__})
