"""Running a sweep on Dask's distributed scheduler.

Without a scheduler address a local cluster of worker processes is started
(``distributed.LocalCluster``, one thread per worker) and closed at the end; with
one (``tcp://host:8786``) the cases are submitted to that scheduler's workers. One
task is one case of one point; the results are gathered as they complete, and a
point's folder ``DIR/points/<point-id>/`` is written, atomically, as soon as all its
cases are in: the same files ``run`` writes, from the same numbers.

Faults: a task that raises becomes a case with a ``failed: ...`` status, one that Dask gives up on
after workers died running it a case whose worker died (run again on resume), and the sweep goes on;
a worker lost mid-task has its tasks rerun elsewhere by Dask. A scheduler lost mid-sweep (taking every
queued task with it), Ctrl-C or SIGTERM: the finished points are kept, :class:`SchedulerLost` or
:class:`SweepInterrupted` raised.
"""

from __future__ import annotations

from concurrent.futures import CancelledError
from contextlib import contextmanager, nullcontext
import json
import logging
from multiprocessing import resource_tracker
import numbers
import os
from pathlib import Path
import shutil
import signal
import threading
import time
import uuid

from .. import interrupt
from ..evaluation.case_result import INTERRUPTED, WORKER_DIED, CaseResult, Status
from ..evaluation.run_result import RunResult
from ..exceptions import PrprError, ResultsError, ScenarioError
from ..io import folder, output_folder
from ..io.files import write_case_csv, write_summary
from ..io.size import check_size
from ..reporting.report import write_report
from ..reporting.table1 import write_table1
from .results import SweepResult, read_manifest, write_manifest, write_markdown, write_tables
from .spec import SweepSpec, load_sweep
from .tasks import run_point_case

#: Seconds to wait for a remote scheduler to answer.
CONNECT_TIMEOUT_S = 20


class SweepInterrupted(PrprError, KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped :func:`sweep`; ``result`` holds the finished points (also on disk)."""

    def __init__(self, result: SweepResult):
        super().__init__("interrupted")
        self.result = result


class SchedulerLost(PrprError):
    """The remote scheduler went away mid-sweep; ``result`` holds the finished points (also on disk)."""

    def __init__(self, scheduler: str, result: SweepResult):
        n = f"{len(result.points)} of {len(result.spec.points)}"
        super().__init__(f"lost the Dask scheduler {scheduler or 'of the local cluster'} mid-sweep: {n} points "
                         f"written to {result.out}/points; rerun with --resume to finish")
        self.result = result


def distributed_module():
    """``distributed``, or a one-line error saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise PrprError("sweep needs Dask's distributed scheduler, which is not installed: "
                        "pip install 'prpr_nlp[sweep]' (or 'dask[distributed]')") from None
    return distributed


@contextmanager
def _workers_ignore_ctrl_c():
    """Worker processes started inside never get SIGINT: Ctrl-C in a terminal reaches the whole process group,
    and the sweep handles it (cancels, keeps what finished, closes the cluster), not each worker with a traceback.
    A signal here is only recorded, and stops the sweep at the end, once the cluster can be closed (one that cut
    its start short left it half started: ``AssertionError: Status.init`` at exit). SIGINT is blocked, not ignored
    (ignored, a Ctrl-C here was lost: the sweep ran to its end, exit 0): the IO-loop thread started here inherits
    the mask, and so do the nannies' threads it starts and the workers they spawn, restarted ones too. CPython's
    resource tracker unblocks SIGINT in the thread that starts it: it is started first. A Ctrl-C held back is
    delivered on unblocking, inside the shield."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    with interrupt.deferred():
        resource_tracker.ensure_running()
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _connect(distributed, scheduler):
    """``distributed.Client(scheduler)``, given up after :data:`CONNECT_TIMEOUT_S` and a few seconds more even
    where Dask's own timeout does not hold: a port that accepts and never answers (seen: an HTTP server, a bare
    listener) held the client's handshake for minutes. The connecting thread is then left behind (a daemon),
    and closes the client should it connect after all (closed, it is no longer Dask's default client). It must
    be the default while the sweep runs: Dask's futures look it up (``as_completed``)."""
    box, given_up = {}, threading.Event()

    def connect():
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc
            return
        box["client"] = client
        if given_up.is_set():
            client.close()

    t = threading.Thread(target=connect, name="prpr-dask-connect", daemon=True)
    t.start()
    t.join(CONNECT_TIMEOUT_S + 5)
    if t.is_alive():
        given_up.set()
        raise TimeoutError(f"no answer within {CONNECT_TIMEOUT_S + 5} s")
    if "error" in box:
        raise box["error"]
    return box["client"]


@contextmanager
def _dask_logs_off():
    """Dask's stderr handlers pass nothing: its client logs a lost scheduler (tracebacks, ``Failed to reconnect
    to scheduler``) then and again while it closes; the sweep says it in one line (:class:`SchedulerLost`)."""
    levels = {h: h.level for name in ("distributed", "tornado") for h in logging.getLogger(name).handlers
              if isinstance(h, logging.StreamHandler)}
    try:
        for h in levels:
            h.setLevel(logging.CRITICAL + 1)
        yield
    finally:
        for h, level in levels.items():
            h.setLevel(level)


@contextmanager
def dask_client(scheduler, workers, say):
    """``(client, threads per task)``: a local cluster started here, or a running scheduler's.
    The client, and the cluster if one was started, are closed on the way out, whatever happens."""
    distributed = distributed_module()
    cluster = client = None
    try:
        if scheduler is None:
            import dask

            n = workers or os.cpu_count() or 1
            # As run --jobs's workers: the user's environment (Dask's nanny would set MALLOC_TRIM_THRESHOLD_ and
            # OMP/MKL/OPENBLAS_NUM_THREADS; prpr_nlp limits IPOPT's BLAS itself), and no statistical profiler
            # (it samples every worker thread each 10 ms, for a dashboard page). The gain is not established on
            # the shared 2-core machine it was tried on (benchmarks/results/sweep.md); the point is to match run.
            with dask.config.set({"distributed.worker.profile.enabled": False,
                                  "distributed.nanny.pre-spawn-environ": {}}), _workers_ignore_ctrl_c():
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                   dashboard_address=":0", silence_logs=logging.ERROR)
            client = distributed.Client(cluster)
            say(f"started a local Dask cluster of {n} worker process(es); dashboard: {cluster.dashboard_link}")
            share = max(1, (os.cpu_count() or 1) // n)
        else:
            try:
                client = _connect(distributed, scheduler)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:  # TypeError: tls:// without its security
                raise ScenarioError("scheduler", f"cannot connect to the Dask scheduler ({type(exc).__name__}: "
                                                 f"{' '.join(str(exc).split())[:120]})", scheduler) from None
            n = len(client.scheduler_info().get("workers", {}))
            say(f"connected to the Dask scheduler {scheduler} ({n} worker(s) now); dashboard: {client.dashboard_link}")
            share = None  # a remote worker's own cores (start workers with --nthreads 1)
        yield client, share
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def failed_case(case, exc: BaseException) -> CaseResult:
    """The result of a task that did not return (a method that raises returns a ``failed: ...`` case of
    its own). Dask gave up on it (``KilledWorker``) or cancelled it (``CancelledError``; a lost scheduler stops
    the sweep instead, :class:`SchedulerLost`): as ``run``'s worker that died, status
    :data:`~prpr_nlp.evaluation.case_result.WORKER_DIED`, and ``--resume`` runs it again. Anything else
    (the task itself raised: a worker without the package, a result that does not pickle) is
    ``failed: <error>``, repeatable, kept. No numbers, no CSV; the message names what was raised."""
    from distributed import KilledWorker

    r = CaseResult.interrupted(case)
    lost = isinstance(exc, (KilledWorker, CancelledError))
    r.status = WORKER_DIED if lost else f"failed: {type(exc).__name__}"
    r.message = (f"{type(exc).__name__}: " + " ".join(str(exc).split()))[:300]
    return r


def write_point(out: Path, point, cases: list) -> RunResult:
    """``DIR/points/<id>/`` as ``run`` writes it, built beside it and renamed into place."""
    points = Path(out) / "points"
    points.mkdir(parents=True, exist_ok=True)
    token = uuid.uuid4().hex[:8]
    tmp, final, old = points / f".{point.id}.tmp-{token}", points / point.id, points / f".{point.id}.old-{token}"
    tmp.mkdir()
    try:
        for r in cases:
            if r.steps_csv:
                write_case_csv(tmp, r)
        write_summary(tmp, point.scenario, cases)
        if any(c.method != "evaluate" for c in cases):
            write_table1(tmp)
        write_report(tmp)
        if final.exists():
            os.rename(final, old)
        os.rename(tmp, final)
    finally:
        for leftover in (tmp, old):
            if leftover.exists():
                shutil.rmtree(leftover, ignore_errors=True)
    return RunResult(scenario=point.scenario.to_dict(), cases=list(cases), out=final)


def finished_points(out: Path, spec: SweepSpec) -> dict:
    """The points already written in ``out`` by this same sweep (``--resume``), by id."""
    try:
        manifest = read_manifest(out)
    except ResultsError:
        raise ScenarioError("resume", "no readable sweep.json in the sweep folder", str(out)) from None
    if manifest["hash"] != spec.hash:
        raise ScenarioError("resume", "the sweep changed since this folder was written (its hash differs); "
                                      "use another --out", str(out))
    done = {}
    for p in spec.points:
        d = Path(out) / "points" / p.id
        if not (d / "summary.json").is_file():
            continue
        try:
            run = folder.load_results(d)
        except ResultsError:
            continue
        if run.scenario != json.loads(json.dumps(p.scenario.to_dict())):
            continue
        # as run --resume: every case of the point, each borne out by its CSV (an edited figure, a cut or
        # altered CSV, a case left out, an interrupted or lost task: the point is run again)
        try:
            verified = folder.resumable(d, p.scenario)
        except (ScenarioError, OSError, ValueError):
            continue
        if all(c.id in verified for c in p.scenario.cases) and all(
                c.status not in (INTERRUPTED, WORKER_DIED) for c in run.cases):
            done[p.id] = RunResult(scenario=run.scenario, cases=[verified[c.id] for c in p.scenario.cases], out=d)
    return done


def _point_line(k: int, n: int, point, run: RunResult, t0: float) -> str:
    ok = [c for c in run.cases if c.ok and c.max_force_N is not None]
    best = min(ok, key=lambda c: c.max_force_N) if ok else None
    low = f"; lowest max force {best.case} {best.max_force_N:.1f} N" if best else ""
    return (f"[{k}/{n}] point {point.id}: {len(ok)} of {len(run.cases)} cases ok{low} "
            f"({time.perf_counter() - t0:.1f} s)")


def _run_points(client, share, todo, out: Path, result: SweepResult, say, scheduler) -> None:
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures = {}
    for p in todo:
        for c in p.scenario.cases:
            fut = client.submit(run_point_case, p.scenario, c.id, share, key=f"prpr-{p.id}-{c.id}-{token}",
                                pure=False, retries=0)
            futures[fut] = (p, c)
    arrived = {p.id: {} for p in todo}
    total, t0 = len(result.spec.points), time.perf_counter()
    try:
        for fut in as_completed(list(futures)):
            p, c = futures.pop(fut)
            try:
                res = fut.result()
            except Exception as exc:  # the task raised, or Dask gave up on it (KilledWorker ...)
                interrupt.check()
                # the client lost its scheduler, and every queued task (going on: all lost cases, exit 0)
                if client.status != "running" or getattr(exc, "reason", None) == "scheduler-connection-lost":
                    write_tables(out, result.spec, result.points)
                    raise SchedulerLost(scheduler, result) from None
                res = failed_case(c, exc)
            if res.kind is Status.FAILED:  # a method that raised comes back as a failed case, too
                say(f"warning: point {p.id}, case {c.id}: {res.status} ({res.message})")
            fut.release()
            arrived[p.id][c.id] = res
            if len(arrived[p.id]) == len(p.scenario.cases):
                run = write_point(out, p, [arrived[p.id][x.id] for x in p.scenario.cases])
                result.points[p.id] = run
                write_tables(out, result.spec, result.points)
                say(_point_line(len(result.points), total, p, run, t0))
    finally:
        if futures and client.status == "running":  # a client that lost its scheduler has nothing to cancel
            client.cancel(list(futures))


def sweep(source, out, scheduler=None, workers=None, resume=False, progress=None) -> SweepResult:
    """Run a sweep: every case of every point, on Dask; write ``out`` as points finish.

    Parameters
    ----------
    source : str, Path, dict or SweepSpec
        A sweep YAML file (see docs/sweeps.md), or its content.
    out : str or Path
        The sweep folder: ``sweep.json``, ``sweep.csv``, ``sweep.md``, ``figures/`` and
        ``points/<point-id>/`` (each an ordinary results folder).
    scheduler : str, optional
        A running Dask scheduler (``tcp://host:8786``); None: start a local cluster.
    workers : int, optional
        Worker processes of the local cluster (default: the machine's cores).
    resume : bool
        Keep the points already written in ``out`` by the same sweep; refuse a changed sweep.
    progress : callable, optional
        Called with one line of text per event (cluster started, point finished, task failed).

    Returns
    -------
    SweepResult
        The spec, the folder and each point's RunResult, by point id.

    Raises
    ------
    ScenarioError
        A bad sweep file, point or option, before anything is written.
    PrprError
        Dask's distributed scheduler is not installed.
    ResultsError
        The sweep's tables cannot be written or read back (``sweep.md``, ``sweep.csv``).
    SchedulerLost
        The remote scheduler went away mid-sweep; ``.result`` holds the finished points (also in ``out``).
    SweepInterrupted
        Ctrl-C or SIGTERM; ``.result`` holds the finished points (also in ``out``).
    """
    spec = source if isinstance(source, SweepSpec) else load_sweep(source)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1):
        raise ScenarioError("workers", "must be at least 1", workers)
    if workers is not None:  # as run's --jobs: no more workers than cases (10**9 asked filled 6 GB in 16 s)
        workers = min(int(workers), max(1, sum(len(p.scenario.cases) for p in spec.points)))
    if scheduler is not None and workers is not None:
        raise ScenarioError("workers", "applies to the local cluster only, not with a scheduler", workers)
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler):
        raise ScenarioError("scheduler", "must be a Dask scheduler address such as tcp://host:8786", scheduler)
    if not str(out).strip():
        raise ScenarioError("resume" if resume else "out", "must name a folder", str(out))
    out = Path(out)
    check_sweep_folder(out, spec, resume)
    for i, p in enumerate(spec.points):
        check_size(p.scenario, how="", key=f"points[{i}] ({p.id}): trajectory")
    distributed_module()
    say = progress or (lambda text: None)
    lock = output_folder.FolderLock(out, "resume" if resume else "out").acquire()
    try:
        return _sweep_locked(spec, out, scheduler, workers, resume, say)
    finally:
        lock.release(remove_created=True)


#: What a sweep writes in its folder: files, then folders.
SWEEP_FILES, SWEEP_DIRS = ("sweep.json", "sweep.csv", "sweep.md"), ("points", "figures")


def check_sweep_folder(out: Path, spec: SweepSpec, resume: bool) -> None:
    """Before anything runs: ``out`` can be a sweep folder (as ``run``'s folder check), its entries of the
    right kind, and it is not a run's results folder nor, without ``resume``, another sweep's."""
    option = "resume" if resume else "out"
    output_folder.check_writable(out, option)
    if not out.is_dir():
        return
    output_folder.check_kinds(out, SWEEP_FILES, SWEEP_DIRS, option)
    if (out / "summary.json").exists() or (out / "cases").exists():
        raise ScenarioError(option, "is a run's results folder (summary.json, cases/), not a sweep's; use another "
                                    "--out", str(out))
    if not resume and (out / "sweep.json").exists():
        try:
            other = read_manifest(out).get("hash")
        except ResultsError:
            other = None
        if other != spec.hash:
            raise ScenarioError(option, "holds another sweep's results (its sweep.json differs); use another --out, "
                                        "or --resume with that sweep", str(out))


def _sweep_locked(spec, out, scheduler, workers, resume, say) -> SweepResult:
    done = finished_points(out, spec) if resume else {}
    result = SweepResult(spec=spec, out=out, points=dict(done))
    if done:
        say(f"resuming: {len(done)} of {len(spec.points)} points already done")
    todo = [p for p in spec.points if p.id not in done]
    started = False
    with interrupt.handling_signals():
        try:
            if todo:
                quiet = _dask_logs_off() if scheduler is not None else nullcontext()
                with quiet, dask_client(scheduler, workers, say) as (client, share):
                    out.mkdir(parents=True, exist_ok=True)  # only now: a scheduler out of reach writes nothing
                    write_manifest(out, spec)
                    started = True
                    _run_points(client, share, todo, out, result, say, scheduler)
        except BaseException:  # the interruption may surface as another type: see prpr_nlp.interrupt
            if not interrupt.requested():
                raise
            result.interrupted = True
            if started:
                write_tables(out, spec, result.points)
            raise SweepInterrupted(result) from None
    if not started:
        out.mkdir(parents=True, exist_ok=True)
        write_manifest(out, spec)
    write_tables(out, spec, result.points)
    from .plots import plot_sweep

    files = plot_sweep(out)
    write_markdown(out, files)
    return result
