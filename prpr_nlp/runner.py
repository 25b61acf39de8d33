"""Run the cases of a scenario: one entry per method, one result type out.

Each method is a function ``(scenario, case, model, trajectory, F) -> Solution``;
:func:`run_case` times it and turns its base lengths into a
:class:`~prpr_nlp.results.CaseResult` through the model.
"""

from __future__ import annotations

import time

import numpy as np

from .model import Model
from .results import CaseResult, Solution, build_case_result


def evaluate(scenario, case, model: Model, tr, F) -> Solution:
    """No optimisation: the given base lengths held along the whole trajectory
    (the 3-RPR has none)."""
    rho0 = case.initial_rho1_m if model.redundant else (0.0, 0.0, 0.0)
    return Solution(rho1=np.tile(np.asarray(rho0, float), (tr.n_poses, 1)))


def method_table() -> dict:
    """Method name -> function. Imported lazily so that a method's module loads only when used."""
    from .global_method import run_global
    from .ppmp import run_ppmp

    return {"evaluate": evaluate, "ppmp": run_ppmp, "ppmp-initial-pose": run_ppmp, "global": run_global}


def run_case(scenario, case, tr, F, models: dict | None = None) -> CaseResult:
    models = {} if models is None else models
    key = case.manipulator
    if key not in models:
        models[key] = Model(scenario.manipulator.geometry, case.manipulator)
    model = models[key]
    t0 = time.perf_counter()
    sol = method_table()[case.method](scenario, case, model, tr, F)
    wall = time.perf_counter() - t0
    return build_case_result(case, model, tr, F, sol, scenario, wall)
