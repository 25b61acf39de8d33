"""Stopping a run: Ctrl-C or SIGTERM, wherever it lands.

CasADi polls for signals inside long evaluations. Inside an IPOPT solve it turns
the KeyboardInterrupt into a solver verdict (``NonIpopt_Exception_Thrown``) and
returns as if the problem had failed; inside a function call it raises a
RuntimeError of its own. So a run does not tell an interruption by the
exception's type: the signal handler sets a flag, and every method calls
:func:`check` after each solve, which raises :class:`KeyboardInterrupt` when the
flag is set.
"""

from __future__ import annotations

from contextlib import contextmanager
import signal
import threading

_requested = threading.Event()


def requested() -> bool:
    """True once Ctrl-C or SIGTERM arrived during the current run."""
    return _requested.is_set()


def check() -> None:
    """Raise KeyboardInterrupt if the run was asked to stop (call it after every solve)."""
    if _requested.is_set():
        raise KeyboardInterrupt


def _on_signal(signum, frame):
    first = not _requested.is_set()
    _requested.set()
    if first:  # a second Ctrl-C while the run writes what finished changes nothing
        raise KeyboardInterrupt


@contextmanager
def handling_signals():
    """SIGINT and SIGTERM stop the run (main thread only; elsewhere signals are left alone)."""
    _requested.clear()
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
