"""The lower bound of method ``global`` in a process of its own, beside the rest of the case.

The bound (:func:`~prpr_nlp.methods.lower_bound.lower_bound`) is evidence, not the solution: its inputs
are fixed once stage 1 on the poses is solved (that optimum and the verified candidates), and nothing
after it reads its figures. So where a case may use two cores (``--jobs 1``, or the API's ``solve``, on
a machine of two or more), it runs in a child process while the refinement and stage 2 run here, and
the case waits for it at its end; elsewhere it runs here, at the end, from the same inputs, so the
figures do not depend on where it ran. Seed, paired runs: 11 held 18.5 s against 28.1 s, 21 held 25.2
against 38.7 s (docs/whole_trajectory_evidence.md, section 25).

Why a process and not a thread: CasADi releases the GIL in its numeric calls, but building symbols and
matrices is not thread-safe (casadi/casadi#3518), and both sides build NLPs. The child is a fresh
interpreter, isolated (``-I``) with the parent's ``sys.path``, so that it imports the same package
(run with ``-m`` from another folder, it imported that folder's); not a fork (IPOPT's and the BLAS's
state) nor ``multiprocessing`` (which imports the user's unguarded script again). It reads its inputs
pickled on stdin and writes its answer pickled on a pipe of its own (IPOPT may print on stdout); it
runs in a session of its own (a Ctrl-C reaches the case, which stops it) and ends when the read end of
a lifeline pipe the case holds sees the case gone (killed included, through a wrapper too).
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from .lower_bound import lower_bound
from .settings import GlobalSettings
from .threads import solver_threads

#: Run the bound beside the case when it may (False: always here, at the case's end).
ENABLED = True

#: Fewer poses than this and the child's start costs more than it saves (41 poses, stage 2 off: 1.43 s
#: with the child against 1.00 s; 101 poses, 21 held: 9.6 s against 11.4 s).
MIN_POSES = 101

#: The child's code (``python -I -c``): the parent's ``sys.path``, then :func:`main`. A test replaces it.
CHILD_CODE = ("import json, os, sys; sys.path[:] = json.loads(os.environ['PRPR_NLP_SYS_PATH']); "
              "from prpr_nlp.methods.bound_process import main; main(sys.argv[1:])")


def _cores() -> int:
    """The cores this process may run on (its affinity: ``taskset`` and cgroups' cpusets; cpu_count ignores them)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def wanted(setting, n_poses: int) -> bool:
    """Whether the bound runs in a child: two threads or more for this case (the scenario's ``solver.threads``,
    the runner's grant, or every core) and two cores to run them, on the main thread (a Dask worker runs its
    tasks on threads of its own), from a plain interpreter (not a frozen app, whose executable is the app), on
    Linux, and at least :data:`MIN_POSES` poses."""
    return (ENABLED and n_poses >= MIN_POSES and solver_threads(setting) >= 2 and _cores() >= 2
            and threading.current_thread() is threading.main_thread() and sys.platform.startswith("linux")
            and bool(sys.executable) and not getattr(sys, "frozen", False))


def _close(fd) -> None:
    if fd is not None:
        try:
            os.close(fd)
        except OSError:
            pass


class BoundProcess:
    """The child computing ``lower_bound`` from ``payload``; :meth:`result` waits for its answer, :meth:`stop`
    ends it (idempotent). Any failure to start it raises, with nothing left open or running."""

    def __init__(self, payload: dict):
        data = pickle.dumps({**payload, "package": os.path.realpath(__file__)})  # before anything opens
        self._proc, self._read, self._life, self._err = None, None, None, None
        self.t0 = time.perf_counter()
        write = life_r = None
        try:
            self._err = tempfile.TemporaryFile()  # a file, not a pipe: a full pipe nobody reads would block the child
            self._read, write = os.pipe()
            life_r, self._life = os.pipe()  # the case holds the write end: its end (even by SIGKILL) is the child's EOF
            env = dict(os.environ, PRPR_NLP_SYS_PATH=json.dumps(sys.path))
            self._proc = subprocess.Popen([sys.executable, "-I", "-c", CHILD_CODE, str(write), str(life_r)],
                                          stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._err,
                                          pass_fds=(write, life_r), env=env, start_new_session=True)
            # the inputs from a thread of their own: a pipe holds 64 KiB, the inputs hundreds
            threading.Thread(target=self._send, args=(data,), daemon=True).start()
        except BaseException:
            self.stop()
            raise
        finally:
            _close(write)  # the child's copies alone: end of file here once it exits
            _close(life_r)

    def _send(self, data: bytes) -> None:
        try:
            self._proc.stdin.write(data)
            self._proc.stdin.close()
        except (OSError, ValueError):  # the child is gone, or stopped: result() says so
            pass

    def result(self):
        """``((point, proved, stats_lower_bound), seconds waited)``; RuntimeError, with the child's status and
        its last line of error, if it gave no answer or not one of that form."""
        t0 = time.perf_counter()
        try:
            fd, self._read = self._read, None
            with os.fdopen(fd, "rb") as fh:
                data = fh.read()
            try:  # end of file: the child wrote and closed its answer, and is ending (or was stopped)
                code = self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:  # stuck in its interpreter's shutdown: the answer is in hand
                code = None
            self._err.seek(0)
            err = self._err.read().decode("utf-8", "replace").strip().splitlines()
        finally:
            self.stop()
        try:
            point, proved, lb = pickle.loads(data)
            if not isinstance(lb, dict):
                raise TypeError("not a dict of stats")
        except Exception as exc:  # noqa: BLE001 - no answer, a cut one, or another: the case computes it
            why = err[-1] if err else f"{type(exc).__name__}: {exc}" if data else "no answer"
            raise RuntimeError(f"{why} (status {code if code is not None else self._proc.returncode})") from None
        return (point, proved, lb), time.perf_counter() - t0

    def stop(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        if self._proc is not None and self._proc.stdin is not None:
            try:
                self._proc.stdin.close()
            except (OSError, ValueError):
                pass
        read, self._read, life, self._life = self._read, None, self._life, None
        _close(read)
        _close(life)
        if self._err is not None:
            self._err.close()


class Beside:
    """The case's lower bound: :meth:`start` once stage 1 on the poses is solved, :meth:`finish` at the
    case's end; a context manager that stops the child however the case ends (an interrupt included)."""

    def __init__(self):
        self.proc, self.args, self.error, self.waited = None, None, None, 0.0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.proc is not None:
            self.proc.stop()
            self.proc = None

    def start(self, scenario, case, model, tr, F, result, known) -> None:
        """The bound of stage 1's optimum ``result`` ``(rho1, sign)`` and the verified ``known`` trajectories
        (copied: the figures are the inputs' of this moment wherever it runs), in a child if :func:`wanted`."""
        result = (np.array(result[0]), result[1])
        known = [(np.array(r), sg) for r, sg in known]
        self.args = (scenario, case, model, tr, F, result, known)
        if wanted(GlobalSettings.of(scenario).threads, tr.n_poses):
            payload = {"scenario": scenario, "case": case, "geometry": model.geometry,
                       "manipulator": model.manipulator, "tr": tr, "F": F, "result": result, "known": known}
            try:
                self.proc = BoundProcess(payload)
            except Exception as exc:  # noqa: BLE001 - no child (it could not start): here, at the end
                self.error = f"{type(exc).__name__}: {exc}"

    def finish(self, stats) -> tuple:
        """``(point, proved)`` as :func:`~prpr_nlp.methods.lower_bound.lower_bound` returns them, its
        ``stats["lower_bound"]`` with ``process``: where it ran (``child`` or ``case``), the seconds the case
        waited for the child, and why a child failed (then it runs here)."""
        if self.proc is not None:
            proc, self.proc = self.proc, None
            t0 = time.perf_counter()
            try:
                (point, proved, lb), wait = proc.result()
                stats["lower_bound"] = {**lb, "process": {"ran": "child", "wait_s": wait}}
                return point, proved
            except RuntimeError as exc:
                self.error, self.waited = str(exc), time.perf_counter() - t0
        scenario, case, model, tr, F, result, known = self.args
        point, proved = lower_bound(scenario, case, model, tr, F, stats, result, known)
        stats["lower_bound"]["process"] = {"ran": "case", "wait_s": self.waited,
                                           **({"child_error": self.error} if self.error else {})}
        return point, proved


def _lifeline(fd: int) -> None:
    try:
        os.read(fd, 1)  # blocks until the case's process ends: its end of the pipe closes then
    finally:
        os._exit(1)


def main(argv) -> None:
    """The child: inputs on stdin, ``(point, proved, stats["lower_bound"])`` pickled on fd ``argv[0]``; it
    ends when fd ``argv[1]``, the lifeline, reads end of file."""
    out, life = int(argv[0]), int(argv[1])
    threading.Thread(target=_lifeline, args=(life,), daemon=True).start()
    from ..model import Model

    p = pickle.loads(sys.stdin.buffer.read())
    mine = os.path.realpath(__file__)
    if mine != p["package"]:  # another package's figures would pass for this one's
        raise RuntimeError(f"the child imports {mine}, the case {p['package']}")
    stats = {}
    point, proved = lower_bound(p["scenario"], p["case"], Model.of(p["geometry"], p["manipulator"]), p["tr"],
                                p["F"], stats, p["result"], p["known"])
    with os.fdopen(out, "wb") as fh:
        fh.write(pickle.dumps((point, proved, stats["lower_bound"])))
