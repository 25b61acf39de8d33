"""Threads: how many parallel evaluations a method may use, and the BLAS under IPOPT.

Nothing here touches the environment of the user's process. The number of
threads travels as a value (the scenario's ``solver.threads``, else what the
runner granted this process, else every core), and the BLAS bundled with
CasADi is limited through its own API, where the solver is built.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

#: Threads granted to this process by the runner (a worker of ``run --jobs N`` gets its share).
_granted: int | None = None


def grant(threads: int | None) -> None:
    """Set the threads this process may use (the runner calls it in each worker)."""
    global _granted
    _granted = threads


def solver_threads(setting) -> int:
    """Threads for a method's parallel evaluations: the scenario's ``solver.threads``
    (0: automatic; given as the number or as the solver settings' mapping), else the share
    the runner granted, else every core."""
    n = setting["threads"] if isinstance(setting, dict) else setting
    return n or _granted or (os.cpu_count() or 1)


_blas_limited = False


def limit_ipopt_blas_threads() -> None:
    """One BLAS thread under IPOPT/MUMPS, set once, before the first IPOPT solve.

    The OpenBLAS bundled with CasADi starts a thread per core; on a small machine they
    spend most of a whole-trajectory solve spinning in the kernel (measured: 18 s of
    system time in a 23 s run on 2 cores; 1.5 s with one thread). The setting is made
    through OpenBLAS's own ``openblas_set_num_threads`` on the library CasADi loaded,
    so the process's environment is left as the user set it; a user's own
    ``OPENBLAS_NUM_THREADS`` or ``OMP_NUM_THREADS`` wins.
    """
    global _blas_limited
    if _blas_limited or os.environ.get("OPENBLAS_NUM_THREADS") or os.environ.get("OMP_NUM_THREADS"):
        return
    _blas_limited = True
    import casadi

    for lib in sorted(Path(casadi.__file__).parent.glob("libcasadi-tp-openblas.so*")):
        try:
            ctypes.CDLL(str(lib)).openblas_set_num_threads(1)
            return
        except (OSError, AttributeError):
            continue
