"""Running cases: one at a time, or in worker processes (``jobs > 1``).

Each method is a function ``(scenario, case, model, trajectory, F) -> Solution``
(:mod:`prpr_nlp.methods.registry`); :func:`run_case` times it and turns its base
lengths into a checked :class:`~prpr_nlp.evaluation.case_result.CaseResult`
through the model.
"""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
import multiprocessing
import os
import signal
import threading
import time

import numpy as np

from . import interrupt
from .evaluation.case_result import WORKER_DIED, CaseResult, Solution, build_case_result
from .methods import registry
from .methods import threads as threads_mod
from .model import Model
from .model.frame import solved_inputs


def run_case(scenario, case, tr, F) -> CaseResult:
    """Solve one case of ``scenario`` on trajectory ``tr`` under the wrench ``F`` (N, 3).

    The wall time is the case's whole time: the method and the checks of its result. A method of
    :data:`~prpr_nlp.methods.registry.CANONICAL_FRAME` solves the scene in its canonical frame
    (:mod:`prpr_nlp.model.frame`), and its result is reported on the inputs it solved, turned back.
    """
    model = Model.of(scenario.manipulator.geometry, case.manipulator)
    t0 = time.perf_counter()
    solver_model, tr_s, F_s = model, tr, F
    if case.method in registry.CANONICAL_FRAME:
        geometry, tr_s, F_s, tr, F = solved_inputs(scenario.manipulator.geometry, tr, F)
        solver_model = Model.of(geometry, case.manipulator)
    try:
        sol = registry.method(case.method)(scenario, case, solver_model, tr_s, F_s)
    except Exception as exc:  # noqa: BLE001 - a method's defect becomes the case's status, not the run's end
        interrupt.check()  # CasADi reports an interruption as a RuntimeError of its own
        text = " ".join(str(exc).split())
        sol = Solution(rho1=np.zeros((0, 3)), status=f"failed: {type(exc).__name__} in method {case.method}",
                       message=(text[:200] + " ...") if len(text) > 200 else text)
    interrupt.check()
    res = build_case_result(case, model, tr, F, sol, scenario, 0.0)
    res.wall_s = time.perf_counter() - t0
    return res


#: Seconds between two looks of a worker at its parent (it exits when the parent is gone).
WATCHDOG_S = 0.5


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(WATCHDOG_S)
        if os.getppid() != parent:  # the parent died (even by SIGKILL): nobody will read our result
            os._exit(1)




def worker_died(scenario, case, tr, F) -> CaseResult:
    """The result of a case whose worker process died: no poses, and the status says so."""
    model = Model(scenario.manipulator.geometry, case.manipulator)
    sol = Solution(rho1=np.zeros((0, 3)), status=WORKER_DIED,
                   message="the process running this case ended without a result (killed, or out of memory); "
                           "--resume runs it again")
    return build_case_result(case, model, tr, F, sol, scenario, 0.0)


#: The signals a run stops on: held back while the pool starts its workers (:func:`_spawning`).
STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


@contextmanager
def _spawning():
    """The section where the pool starts its workers: a signal there stops the run at its end.

    ``spawn`` launches a worker, then writes it the data it starts from; a signal whose handler
    raised in between left the worker reading a closed pipe, and its traceback (``EOFError: Ran
    out of input``) followed the run's 130 (SIGTERM 0.6 s after the start, ``--jobs 2``,
    tests/test_fuzz.py). So the handler only records it here (:func:`interrupt.deferred`), and
    the two signals are blocked in this thread, which a worker inherits: a Ctrl-C reaches the
    whole process group, and a worker still starting would die of it with a traceback of its
    own; :func:`_worker_init` unblocks them once SIGINT is ignored. (CPython starts its
    resource tracker the same way.)"""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        with interrupt.deferred():
            yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _worker_init(threads: int, parent: int | None = None) -> None:
    # The parent owns Ctrl-C and SIGTERM: it records what finished and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # blocked while the parent spawned it
    threads_mod.grant(threads)
    threading.Thread(target=_watch_parent, args=(parent or os.getppid(),), daemon=True,
                     name="prpr_nlp-parent-watchdog").start()


def _run_one(scenario, case):
    tr = scenario.build_trajectory()
    return run_case(scenario, case, tr, scenario.build_wrench(tr))


#: Relative cost of a case by method, for the order in which a parallel run submits them: the
#: longest first, so that no long case starts last while the other workers idle (LPT). Seed
#: spiral, 801 poses, one core: ``global`` 5 to 31 s a case, ``ppmp`` with step 1 2 to 8 s,
#: a given start, ``ppmp-initial-pose`` and ``evaluate`` under half a second.
_COST_RANK = {"global": 0, "ppmp": 1}


def submission_order(cases) -> list[int]:
    """Indices of ``cases``, the expected longest first (:data:`_COST_RANK`), the scenario's
    order kept within a rank. Only when cases run in parallel: results do not depend on it."""
    def rank(j):
        c = cases[j]
        r = _COST_RANK.get(c.method, 2)
        return r if not (c.method == "ppmp" and c.initial == "given") else 2
    return sorted(range(len(cases)), key=rank)


def run_cases(scenario, cases, tr, F, jobs: int, on_result) -> None:
    """Run ``cases``, calling ``on_result(index, CaseResult)`` as each one finishes.

    With ``jobs > 1`` the cases run in that many processes (``spawn``: a fresh
    interpreter each, no CasADi state inherited), each granted its share of the
    cores, and the cases are submitted the expected longest first (:func:`submission_order`).
    Every case is a deterministic function of the scenario alone, so the results equal a
    serial run's. A KeyboardInterrupt stops the workers and
    propagates; what finished has been handed to ``on_result``.
    """
    if jobs <= 1 or len(cases) <= 1:
        for j, case in enumerate(cases):
            on_result(j, run_case(scenario, case, tr, F))
        return
    jobs = min(jobs, len(cases))
    share = max(1, (os.cpu_count() or 1) // jobs)
    pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(share, os.getpid()))
    try:
        with _spawning():  # submit starts the workers (spawn: one a submit while there are fewer than jobs)
            pending = {pool.submit(_run_one, scenario, cases[j]): j for j in submission_order(cases)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=pending.get):
                j = pending.pop(fut)
                try:
                    res = fut.result()
                except BrokenProcessPool:  # a worker was killed (out of memory, kill -9): no result
                    interrupt.check()
                    res = worker_died(scenario, cases[j], tr, F)
                on_result(j, res)
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown()


#: Seconds an interrupted run waits for the pool's manager thread to release the pool.
POOL_RELEASE_S = 10.0


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop an interrupted pool now: its workers terminated, its pending cases cancelled.

    Why wait for the manager thread: it closes the pool's wake-up pipe, and at exit
    ``concurrent.futures`` writes to that pipe without the lock the closing holds
    (CPython 3.11); a run interrupted early (the pool just started) then ended with
    ``OSError: Bad file descriptor`` and a traceback after its 130. Once the thread has
    ended, the pipe is marked closed and the exit hook leaves it alone. Terminated workers
    release it at once; the bound keeps a stuck pool from delaying the interruption's own
    report (at exit Python joins the thread anyway).
    """
    manager = getattr(pool, "_executor_manager_thread", None)
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    if manager is not None:
        manager.join(POOL_RELEASE_S)
