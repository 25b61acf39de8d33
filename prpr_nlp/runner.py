"""Run the cases of a scenario: one entry per method, one result type out.

Each method is a function ``(scenario, case, model, trajectory, F) -> Solution``;
:func:`run_case` times it and turns its base lengths into a
:class:`~prpr_nlp.results.CaseResult` through the model.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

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


def solver_threads(settings: dict) -> int:
    """Threads for a method's parallel evaluations: the scenario's ``threads``, else the
    cores left to this process (all of them, or a share when cases run in parallel)."""
    return settings["threads"] or int(os.environ.get("PRPR_NLP_THREADS", 0)) or (os.cpu_count() or 1)


def _worker_init(threads: int) -> None:
    # The parent owns Ctrl-C and SIGTERM: it records what finished and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["PRPR_NLP_THREADS"] = str(threads)


#: Models built in this worker process, reused by its later cases (as a serial run does).
_WORKER_MODELS: dict = {}


def _run_one(scenario, case):
    tr = scenario.build_trajectory()
    return run_case(scenario, case, tr, scenario.build_wrench(tr), _WORKER_MODELS)


def run_cases(scenario, cases, tr, F, jobs: int, on_result) -> None:
    """Run ``cases``, calling ``on_result(index, CaseResult)`` as each one finishes.

    With ``jobs > 1`` the cases run in that many processes (``spawn``: a fresh
    interpreter each, no CasADi state inherited). Every case is a deterministic
    function of the scenario alone, so the results equal a serial run's. A
    KeyboardInterrupt (Ctrl-C, or SIGTERM turned into one by the command line)
    stops the workers and propagates; what finished has been handed to ``on_result``.
    """
    if jobs <= 1 or len(cases) <= 1:
        models = {}
        for j, case in enumerate(cases):
            on_result(j, run_case(scenario, case, tr, F, models))
        return
    jobs = min(jobs, len(cases))
    threads = max(1, (os.cpu_count() or 1) // jobs)
    pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(threads,))
    try:
        pending = {pool.submit(_run_one, scenario, case): j for j, case in enumerate(cases)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=pending.get):
                on_result(pending.pop(fut), fut.result())
    except BaseException:
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
