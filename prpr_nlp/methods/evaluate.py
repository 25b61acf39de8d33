"""Method ``evaluate``: no optimisation, the given base lengths held along the whole
trajectory (the 3-RPR has none): the reference rows of Table 1."""

from __future__ import annotations

import numpy as np

from ..evaluation.case_result import Solution


def run_evaluate(scenario, case, model, tr, F) -> Solution:
    rho0 = case.initial_rho1_m if model.redundant else (0.0, 0.0, 0.0)
    return Solution(rho1=np.tile(np.asarray(rho0, float), (tr.n_poses, 1)))
