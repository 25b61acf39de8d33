"""The lower bound of method ``global`` in a process of its own, beside the rest of the case.

The bound (:func:`~prpr_nlp.methods.lower_bound.lower_bound`) is evidence, not the solution: its inputs
are fixed once stage 1 on the poses is solved (that optimum and the verified candidates), and nothing
after it reads its figures. So where a case may use two cores (``--jobs 1``, or the API's ``solve``, on
a machine of two or more), it runs in a child process while the refinement and stage 2 run here, and
the case waits for it at its end; elsewhere it runs here, at the end, from the same inputs, so the
figures do not depend on where it ran (seed, ``--jobs 1``: the bound took 1.5 to 14.5 s a combination,
58 s of the eight's 229 s; benchmarks/results/reference.md).

Why a process and not a thread: CasADi releases the GIL in its numeric calls, but building symbols and
matrices is not thread-safe (casadi/casadi#3518), and both sides build NLPs. The child is a fresh
interpreter (``python -m prpr_nlp.methods.bound_process``), not a fork (IPOPT's and the BLAS's state)
nor ``multiprocessing`` (which imports the user's unguarded script again): it reads its inputs
pickled on stdin, writes its answer pickled on a pipe of its own (IPOPT may print on stdout), runs in
a session of its own (a Ctrl-C reaches the case, which stops it) and exits when its parent dies.
"""

from __future__ import annotations

import os
from pathlib import Path
import pickle
import subprocess
import sys
import tempfile
import threading
import time

from .lower_bound import lower_bound
from .settings import GlobalSettings
from .threads import solver_threads

#: Seconds between two looks of the child at its parent (it exits when the parent is gone).
WATCH_S = 0.5

#: Run the bound beside the case when it may use two cores (False: always here, at the case's end).
ENABLED = True

#: The child's command after the interpreter (a test replaces it by one that fails).
CHILD_ARGS = ("-m", "prpr_nlp.methods.bound_process")


def wanted(setting) -> bool:
    """Whether the bound runs in a child: two threads or more for this case (the scenario's
    ``solver.threads``, the runner's grant, or every core), on the main thread (a Dask worker runs
    its tasks on threads of its own: a child per task is not what its user sized the cluster for)."""
    return (ENABLED and solver_threads(setting) >= 2 and threading.current_thread() is threading.main_thread()
            and sys.platform.startswith("linux"))


class BoundProcess:
    """The child computing ``lower_bound(scenario, case, Model.of(geometry, kind), tr, F, stats, result,
    known)``; :meth:`result` waits for its answer, :meth:`stop` ends it (idempotent)."""

    def __init__(self, payload: dict):
        self._read, write = os.pipe()
        root = str(Path(__file__).resolve().parents[2])  # the folder holding this prpr_nlp: the child imports it
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])]))
        # its errors in a file, not a pipe: a full pipe nobody reads until the end would block the child
        self._err = tempfile.TemporaryFile()
        try:
            self._proc = subprocess.Popen(
                [sys.executable, *CHILD_ARGS, str(write), str(os.getpid())],
                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._err, pass_fds=(write,),
                env=env, start_new_session=True)
        except BaseException:
            os.close(self._read)
            self._err.close()
            raise
        finally:
            os.close(write)  # the child's copy alone: end of file here once it exits
        self.t0 = time.perf_counter()
        # the inputs go in a thread of their own: a pipe holds 64 KiB, the inputs hundreds
        self._feed = threading.Thread(target=self._send, args=(pickle.dumps(payload),), daemon=True)
        self._feed.start()

    def _send(self, data: bytes) -> None:
        try:
            self._proc.stdin.write(data)
            self._proc.stdin.close()
        except OSError:  # the child is gone: result() says so
            pass

    def result(self):
        """``(point, proved, stats_lower_bound)`` from the child, and the seconds the case waited;
        raises RuntimeError with the child's last line of error if it gave none."""
        t0 = time.perf_counter()
        try:
            with os.fdopen(self._read, "rb") as fh:
                self._read = None
                data = fh.read()
            self._proc.wait()
            self._err.seek(0)
            err = self._err.read().decode("utf-8", "replace").strip().splitlines()
        finally:
            self.stop()
        if not data:
            raise RuntimeError(err[-1] if err else f"the bound's process ended with status {self._proc.returncode}")
        return pickle.loads(data), time.perf_counter() - t0

    def stop(self) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        for f in (self._proc.stdin, self._err):
            try:
                f.close()
            except OSError:
                pass
        if self._read is not None:
            os.close(self._read)
            self._read = None


class Beside:
    """The case's lower bound: :meth:`start` once stage 1 on the poses is solved, :meth:`finish` at the
    case's end; a context manager that stops the child however the case ends (an interrupt included)."""

    def __init__(self):
        self.proc, self.args, self.error = None, None, None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.proc is not None:
            self.proc.stop()

    def start(self, scenario, case, model, tr, F, result, known) -> None:
        """The bound of stage 1's optimum ``result`` ``(rho1, sign)`` and the verified ``known`` trajectories,
        in a child if :func:`wanted`."""
        self.args = (scenario, case, model, tr, F, result, list(known))
        if wanted(GlobalSettings.of(scenario).threads):
            payload = {"scenario": scenario, "case": case, "geometry": model.geometry,
                       "manipulator": model.manipulator, "tr": tr, "F": F, "result": result, "known": list(known)}
            try:
                self.proc = BoundProcess(payload)
            except (OSError, pickle.PicklingError, ValueError) as exc:  # no child: here, at the end
                self.error = f"{type(exc).__name__}: {exc}"

    def finish(self, stats) -> tuple:
        """``(point, proved)`` as :func:`~prpr_nlp.methods.lower_bound.lower_bound` returns them, its
        ``stats["lower_bound"]`` with ``process``: where it ran (``child`` or ``case``), the seconds the case
        waited for the child, and why a child failed (then it runs here)."""
        if self.proc is not None:
            try:
                (point, proved, lb), wait = self.proc.result()
                stats["lower_bound"] = {**lb, "process": {"ran": "child", "wait_s": wait}}
                return point, proved
            except RuntimeError as exc:
                self.error = str(exc)
            finally:
                self.proc = None
        scenario, case, model, tr, F, result, known = self.args
        point, proved = lower_bound(scenario, case, model, tr, F, stats, result, known)
        stats["lower_bound"]["process"] = {"ran": "case", "wait_s": 0.0, **({"child_error": self.error}
                                                                             if self.error else {})}
        return point, proved


def _watch(parent: int) -> None:
    while True:
        time.sleep(WATCH_S)
        if os.getppid() != parent:  # the case's process died (even by SIGKILL): nobody reads the answer
            os._exit(1)


def main(argv) -> None:
    """The child: inputs on stdin, ``(point, proved, stats["lower_bound"])`` pickled on fd ``argv[0]``."""
    out, parent = int(argv[0]), int(argv[1])
    threading.Thread(target=_watch, args=(parent,), daemon=True).start()
    from ..model import Model
    from . import threads
    p = pickle.loads(sys.stdin.buffer.read())
    threads.grant(1)
    stats = {}
    point, proved = lower_bound(p["scenario"], p["case"], Model.of(p["geometry"], p["manipulator"]), p["tr"],
                                p["F"], stats, p["result"], p["known"])
    with os.fdopen(out, "wb") as fh:
        fh.write(pickle.dumps((point, proved, stats["lower_bound"])))


if __name__ == "__main__":
    main(sys.argv[1:])
