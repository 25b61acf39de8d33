"""Threads: how many parallel evaluations a method may use; and the process under IPOPT
(its BLAS threads, and where glibc puts MUMPS's factors: :func:`prepare_ipopt`).

Nothing here touches the environment variables of the user's process. The number of
threads travels as a value (the scenario's ``solver.threads``, else what the
runner granted this process, else every core), and the BLAS bundled with
CasADi is limited through its own API, where the solver is built. Two settings
are process-wide, made once before the first IPOPT solve and kept for the
process's life: OpenBLAS's thread count and, on Linux with glibc, glibc's malloc
thresholds (:func:`keep_factor_memory`).
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path
import sys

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


_malloc_tried = False
#: Whether :func:`keep_factor_memory` changed glibc's thresholds in this process.
malloc_kept = False

#: glibc's ``mallopt`` parameters (malloc.h) and the value set for both: allocations up to
#: 1 GiB come from the heap, and up to 1 GiB free at its top stays there for the next one.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_KEEP_BYTES = 1 << 30


def keep_factor_memory() -> None:
    """Let glibc keep MUMPS's freed factors for the next factorisation, set once.

    MUMPS allocates each factorisation's factors anew (10 to 40 MB at 801 poses, two or
    three factorisations an IPOPT iteration). Above glibc's mmap threshold (32 MiB at most,
    adjusted as blocks are freed) every such block is mapped and unmapped, and the kernel
    zeroes its pages each time: measured, 2.0 to 2.2 s of system time in a 15 s stage 2
    (seed, none held), none with this setting (12.0 s, the same 239 iterations and
    energy).

    The price, for the whole process and its whole life (the user's interpreter too, when
    it calls :func:`prpr_nlp.solve` or ``run`` with one job): every allocation under 1 GiB
    comes from the heap, so memory freed below the heap's top is reused by the process
    rather than returned to the system, and up to 1 GiB free at its top is kept. Only on
    Linux with glibc; glibc before 2.35 refuses an mmap threshold above 32 MiB, and then
    nothing is changed (the trim threshold alone would stop glibc raising its mmap
    threshold, which is worse). A user's own ``MALLOC_MMAP_THRESHOLD_``,
    ``MALLOC_TRIM_THRESHOLD_`` or ``GLIBC_TUNABLES`` wins: nothing is changed then either.
    """
    global _malloc_tried, malloc_kept
    if _malloc_tried or any(os.environ.get(v) for v in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_",
                                                          "GLIBC_TUNABLES")):
        return
    _malloc_tried = True
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None)
    except (OSError, TypeError):
        return
    # glibc only: the parameters' numbers are glibc's, another C library's mallopt means other things
    if not (hasattr(libc, "gnu_get_libc_version") and hasattr(libc, "mallopt")):
        return
    if libc.mallopt(_M_MMAP_THRESHOLD, _KEEP_BYTES):  # 0: refused
        libc.mallopt(_M_TRIM_THRESHOLD, _KEEP_BYTES)
        malloc_kept = True


def prepare_ipopt() -> None:
    """What the process needs before its first IPOPT solve: one BLAS thread
    (:func:`limit_ipopt_blas_threads`) and MUMPS's factors kept (:func:`keep_factor_memory`)."""
    limit_ipopt_blas_threads()
    keep_factor_memory()
