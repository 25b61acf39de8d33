"""The unit of work of a sweep: one case of one point, run on a Dask worker.

A worker process keeps the models it built, one per geometry and kind
(:meth:`prpr_nlp.model.Model.of`), for the whole sweep: every case of a combination
after the first reuses its CasADi functions and PPMP's step-2 solvers (cached by
model in :data:`prpr_nlp.methods.ppmp.CACHE`). Each case builds its trajectory and
wrench from the point's scenario, as ``run`` does, so a case's numbers do not depend
on which worker ran it or what it ran before.
"""

from __future__ import annotations

from ..methods import threads as threads_mod
from ..runner import run_case


def run_point_case(scenario, case_id: str, threads: int | None = None):
    """Solve the case ``case_id`` of a point's ``scenario``; returns its CaseResult."""
    if threads is not None:
        threads_mod.grant(threads)
    case = scenario.case(case_id)
    tr = scenario.build_trajectory()
    return run_case(scenario, case, tr, scenario.build_wrench(tr))
