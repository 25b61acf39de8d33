"""One result type for every method: what a method returns, and the checked result.

A method only supplies base lengths ``rho1`` per pose and its solver's verdict
(:class:`Solution`); :func:`build_case_result` turns that into a
:class:`CaseResult` through the model, with every figure computed by
:mod:`~prpr_nlp.evaluation.metrics` and checked by
:mod:`~prpr_nlp.evaluation.feasibility`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
import math

import numpy as np

from ..model import Model, Trajectory, held_indices
from .feasibility import feasibility_violation
from .metrics import CSV_COLUMNS, energy, max_force, max_force_between_steps, pose_table, singularity_crossings

SUMMARY_FIELDS = (
    "case", "manipulator", "method", "fixed", "initial", "singularity_guard", "initial_rho1_m", "max_force_N",
    "energy_J", "singularity_crossings", "max_force_between_steps_N", "status", "message", "wall_s", "steps_csv",
)

#: Status of a case that an interrupted run did not finish.
INTERRUPTED = "interrupted"
#: Status of a case whose worker process died before it returned (a resume runs it again).
WORKER_DIED = "failed: its worker process died"


class Status(str, Enum):
    """What became of a case, for code to test (``result.kind is Status.BUDGET``).

    The results contract keeps the status as text (``summary.json``'s ``status``:
    ``ok``, ``infeasible at pose 12``, ``budget reached (...)`` ...); :meth:`of`
    classifies that text by its documented prefix (docs/results.md).
    """

    OK = "ok"
    INFEASIBLE = "infeasible"
    BUDGET = "budget"
    FAILED = "failed"
    INTERRUPTED = "interrupted"

    @classmethod
    def of(cls, status: str) -> "Status":
        if status == "ok":
            return cls.OK
        if status.startswith("infeasible"):
            return cls.INFEASIBLE
        if status.startswith("budget reached"):
            return cls.BUDGET
        if status == INTERRUPTED:
            return cls.INTERRUPTED
        return cls.FAILED  # failed: ..., ipopt failed ..., stage 2 failed ..., non-finite ..., incomplete ...


@dataclass
class Solution:
    """What a method hands back: base lengths along the poses it reached, and its verdict.

    ``rho1`` has one row per pose solved (fewer than the trajectory's poses when the
    method stopped early); ``status`` is ``"ok"`` or a short description of what
    went wrong; ``stats`` holds solver statistics (iterations, per-pose success ...).
    ``columns`` are extra per-pose columns (name -> array) appended to the CSV.
    """
    rho1: np.ndarray
    status: str = "ok"
    message: str = ""
    stats: dict = field(default_factory=dict)
    columns: dict = field(default_factory=dict)


@dataclass
class CaseResult:
    """The result of one case, the same fields whichever method made it.

    Attributes
    ----------
    case, manipulator, method, fixed, initial, singularity_guard, initial_rho1_m
        What the case is (the scenario's case keys, resolved).
    max_force_N : float or None
        Table 1's metric: the largest ``|tau|`` of the six actuators at the poses.
    energy_J : float or None
        ``sum_k sum_j |tau_j(k) (rho_j(k+1) - rho_j(k))|`` (conventions.md).
    singularity_crossings : int
        Sign changes of ``det(J2)`` between consecutive poses.
    max_force_between_steps_N : float or None
        The largest ``|tau|`` on the straight segments between poses (1e9 N or more: a
        singularity crossed).
    status, message : str
        ``"ok"`` or what went wrong (see :attr:`kind`), and the details.
    wall_s : float
        The case's wall time (s).
    stats : dict
        Solver statistics of the method (iterations, phases' times ...).

    The per-pose arrays (:attr:`t`, :attr:`rho1`, :attr:`rho2`, :attr:`tau`,
    :attr:`det_J2`) are views of the table written to the case's CSV.

    Examples
    --------
    >>> import prpr_nlp
    >>> sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "spiral.yaml", trajectory={"poses": 41})
    >>> res = prpr_nlp.solve(sc, method="evaluate", manipulator="3-RPR")
    >>> res.ok, res.kind, res.tau.shape
    (True, <Status.OK: 'ok'>, (41, 6))
    """
    case: str
    manipulator: str
    method: str
    fixed: list
    initial: str  # "given" or "optimise": where initial_rho1_m came from
    singularity_guard: bool
    initial_rho1_m: list
    max_force_N: float | None
    energy_J: float | None
    singularity_crossings: int
    max_force_between_steps_N: float | None
    status: str
    message: str
    wall_s: float
    steps_csv: str
    stats: dict = field(default_factory=dict)
    steps: dict = field(default_factory=dict, repr=False)  # per-pose arrays, CSV_COLUMNS
    #: The resolved scenario (``Scenario.to_dict()``) the case belongs to: its limits, for the figures.
    scenario: dict | None = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        """True when the method succeeded and the result meets every limit."""
        return self.status == "ok"

    success = ok  # python-control's name

    @property
    def kind(self) -> Status:
        """The status as a :class:`Status`, for code (the text stays in :attr:`status`)."""
        return Status.of(self.status)

    def _cols(self, names) -> np.ndarray:
        if not self.steps:
            return np.zeros((0, len(names)))
        return np.column_stack([np.asarray(self.steps[c], float) for c in names])

    @property
    def n_poses(self) -> int:
        """Poses in the result (fewer than the trajectory's when a method stopped early)."""
        return len(self.steps.get("k", ())) if self.steps else 0

    @property
    def t(self) -> np.ndarray:
        """(N,) time of each pose (s)."""
        return self._cols(["t_s"])[:, 0]

    @property
    def rho1(self) -> np.ndarray:
        """(N, 3) base lengths ``rho_11, rho_21, rho_31`` (m); zeros for the 3-RPR."""
        return self._cols(["rho11_m", "rho21_m", "rho31_m"])

    @property
    def rho2(self) -> np.ndarray:
        """(N, 3) distal lengths ``rho_12, rho_22, rho_32`` (m)."""
        return self._cols(["rho12_m", "rho22_m", "rho32_m"])

    @property
    def tau(self) -> np.ndarray:
        """(N, 6) actuator forces ``tau_11, tau_21, tau_31, tau_12, tau_22, tau_32`` (N)."""
        return self._cols(["tau11_N", "tau21_N", "tau31_N", "tau12_N", "tau22_N", "tau32_N"])

    @property
    def det_J2(self) -> np.ndarray:
        """(N,) ``det(J2)`` at each pose (m: the columns of ``J2^T`` are a unit vector and a moment arm)."""
        return self._cols(["det_J2"])[:, 0]

    def to_pandas(self):
        """The per-pose table (the CSV's columns) as a ``pandas.DataFrame``; needs pandas."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("CaseResult.to_pandas needs pandas, which prpr_nlp does not install: "
                              "pip install pandas") from None
        return pd.DataFrame({k: np.asarray(v) for k, v in self.steps.items()})

    def plot(self, kind: str = "forces", ax=None):
        """A figure of this case: ``kind`` is ``forces``, ``lengths``, ``velocities``,
        ``accelerations`` or ``manipulator``; drawn into ``ax`` if given. Returns the Figure.

        The figures live in :mod:`prpr_nlp.reporting.plots`, which is imported here, on use,
        so that solving loads no matplotlib.
        """
        from ..reporting.plots import plot_case

        return plot_case(self, kind, ax=ax)

    @classmethod
    def interrupted(cls, case) -> "CaseResult":
        """A case the run did not finish: no numbers, no CSV."""
        return cls(case=case.id, manipulator=case.manipulator, method=case.method, fixed=list(case.fixed),
                   initial=case.initial, singularity_guard=case.singularity_guard,
                   initial_rho1_m=list(case.initial_rho1_m or ()), max_force_N=None, energy_J=None,
                   singularity_crossings=0, max_force_between_steps_N=None, status=INTERRUPTED,
                   message="the run was interrupted before this case finished", wall_s=0.0, steps_csv="")

    def summary(self) -> dict:
        """The case's entry in ``summary.json`` (the results contract)."""
        d = {k: getattr(self, k) for k in SUMMARY_FIELDS}
        d["stats"] = self.stats
        return finite_or_none(d)


def finite_or_none(obj):
    """JSON never gets NaN or infinity: a value that cannot be computed becomes null."""
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _non_finite_reason(steps: dict, k: int) -> str:
    """Why the forces at pose ``k`` cannot be computed, in words."""
    rho2 = [float(steps[f"rho{i}2_m"][k]) for i in (1, 2, 3)]
    for i, r in enumerate(rho2):
        if r == 0.0:
            return (f"leg {i + 1} has zero length at pose {k} (rho_{i + 1}2 = 0): its direction, and with it "
                    "det(J2) and the forces, are undefined (NaN)")
    det = float(steps["det_J2"][k])
    if math.isnan(det):
        return f"det(J2) is undefined (NaN) at pose {k}"
    if det == 0.0:
        return f"det(J2) = 0 exactly at pose {k}: a singular configuration"
    bad = [c for c in CSV_COLUMNS if not math.isfinite(float(steps[c][k]))]
    return f"{', '.join(bad)} not finite at pose {k}"


def case_constraints(case) -> dict:
    """What a case fixes besides the limits, as :func:`feasibility_violation`'s ``held`` and ``start``:
    its held base actuators, and a given initial configuration (``initial: given``, as ``evaluate`` and
    the printed starts have it)."""
    given = case.initial_rho1_m if case.initial == "given" else None
    return {"held": held_indices(case.fixed), "start": None if given is None else [float(x) for x in given]}


def build_case_result(case, model: Model, tr: Trajectory, F: np.ndarray, sol: Solution, scenario,
                      wall_s: float) -> CaseResult:
    """Evaluate a method's solution through the model and check it."""
    rho1 = np.asarray(sol.rho1, float).reshape(-1, 3)
    steps = pose_table(model, tr, F, rho1)
    for name, col in sol.columns.items():
        steps[name] = np.asarray(col)[: rho1.shape[0]]
    status, message = sol.status, sol.message
    finite = np.all(np.isfinite(np.column_stack([steps[c] for c in CSV_COLUMNS])), axis=1)
    if not finite.all():
        k = int(np.argmin(finite))
        status, message = f"non-finite forces at pose {k}", _non_finite_reason(steps, k)
        rho1 = rho1[:k]
        steps = {c: v[:k] for c, v in steps.items()}
    n = rho1.shape[0]
    if status == "ok" and n < tr.n_poses:
        status = f"incomplete: {n} of {tr.n_poses} poses"
    if n and not status.startswith(("infeasible", "non-finite")):
        # every kept solution is checked, also one kept at the end of a budget
        bad = feasibility_violation(steps, tr, scenario.manipulator.stroke_m, scenario.manipulator.max_speed_m_s,
                                    model.manipulator, **case_constraints(case))
        if bad is not None and status == "ok":
            status, message = f"infeasible at pose {bad[0]}", bad[1]
        elif bad is not None:
            message += f"; and infeasible at pose {bad[0]}: {bad[1]}"
    ok_rows = n > 0
    crossings = singularity_crossings(steps["det_J2"]) if ok_rows else 0
    return CaseResult(
        case=case.id, manipulator=case.manipulator, method=case.method, fixed=list(case.fixed),
        initial=case.initial, singularity_guard=case.singularity_guard,
        initial_rho1_m=[float(x) for x in (rho1[0] if ok_rows and model.redundant else
                                           (case.initial_rho1_m or (0.0, 0.0, 0.0)))],
        max_force_N=max_force(steps) if ok_rows else None,
        energy_J=energy(steps) if ok_rows else None,
        singularity_crossings=crossings,
        max_force_between_steps_N=(max_force_between_steps(model, tr, F, rho1, scenario.solver["between_step_samples"])
                                   if ok_rows else None),
        status=status, message=message, wall_s=float(wall_s), steps_csv=f"cases/{case.id}.csv",
        stats=dict(sol.stats), steps=steps, scenario=scenario.to_dict(),
    )
