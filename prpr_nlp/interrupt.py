"""Stopping a run: Ctrl-C or SIGTERM, wherever it lands.

CasADi polls for signals inside long evaluations. Inside an IPOPT solve it turns
the KeyboardInterrupt into a solver verdict (``NonIpopt_Exception_Thrown``) and
returns as if the problem had failed; inside a function call it raises a
RuntimeError of its own. So a run does not tell an interruption by the
exception's type: the signal handler sets a flag, and every method calls
:func:`check` after each solve, which raises :class:`KeyboardInterrupt` when the
flag is set (the runner checks again after every case).

Writing what finished must not be cut short: inside :func:`shielded` a signal only
sets the flag, and the next :func:`check` outside the shield raises. A second signal
never raises (the first one already asked to stop), so the code that records an
interruption is not itself interrupted.
"""

from __future__ import annotations

from contextlib import contextmanager
import signal
import threading

_requested = threading.Event()
_shield = 0  # depth of shielded() sections in the main thread
_depth = 0  # depth of handling_signals() sections
_settled = False  # the command's outcome is decided (settle()): a signal only sets the flag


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
    if first and not _shield and not _settled:  # a second signal, one while results are written, or once
        # the outcome is settled, only sets the flag
        raise KeyboardInterrupt


@contextmanager
def shielded():
    """A section that a signal does not cut (writing a case's files): the signal is
    recorded and raised by the next :func:`check` after the section."""
    global _shield
    _shield += 1
    try:
        yield
    finally:
        _shield -= 1


@contextmanager
def deferred():
    """A :func:`shielded` section that raises the signal it recorded at its end (starting
    worker processes: a cut there leaves a worker, or a cluster, that cannot be stopped cleanly)."""
    with shielded():
        yield
    check()


def settle() -> None:
    """The command's outcome is decided (everything is written and only its last message is left):
    from here to the end of the outer :func:`handling_signals`, a signal only sets the flag.

    A shield around the last message alone left a window between its end and the caller's return,
    where a signal still raised: a run that had said 'wrote' then exited 130 'interrupted'.
    """
    global _settled
    if _depth:
        _settled = True


@contextmanager
def handling_signals(then=None):
    """SIGINT and SIGTERM stop the run (main thread only; elsewhere signals are left alone).

    Nested sections share the outer one's handlers and flag: the command line holds one
    for its whole command, so a signal after the run (while it reports, or draws the
    figures) is handled the same way. On leaving the outer section the handlers before it
    are put back, or ``then`` for both signals: the command line passes ``signal.SIG_IGN``,
    so that a signal between the command's end and the process's exit (the interpreter's
    shutdown) changes nothing; it had killed the process (status -2) after a finished run.
    """
    global _depth, _settled
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _depth:
        _depth += 1
        try:
            yield
        finally:
            _depth -= 1
        return
    _requested.clear()
    _settled = False
    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    _depth = 1
    try:
        yield
    finally:
        for sig, handler in previous.items():  # first: a settled outcome stays so until both are put back
            signal.signal(sig, handler if then is None else then)
        _depth = 0
        _settled = False
