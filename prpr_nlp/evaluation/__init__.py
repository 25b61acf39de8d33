"""Results and the figures they are judged by, computed through the one model:
the per-pose table, max force, energy, crossings, the force between poses, and
the feasibility check."""

from .case_result import CaseResult, Solution, Status, build_case_result
from .metrics import CSV_COLUMNS
from .run_result import RunResult

__all__ = ["CSV_COLUMNS", "CaseResult", "RunResult", "Solution", "Status", "build_case_result"]
