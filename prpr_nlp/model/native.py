"""The model's numeric CasADi functions compiled to C, where a C compiler is at hand.

CasADi evaluates an SX function in its virtual machine, one operation at a time, and an MX
function (the PPMP's unrolled Newton iterations with their switches) one node at a time.
The same algorithm generated as C by CasADi's ``CodeGenerator`` and compiled performs the
same floating-point operations in the same order, so its results are bit for bit the
virtual machine's (``tests/test_native.py`` compares them; shown on x86-64 with gcc 12 and
CasADi 3.8): compiling changes the time of a run, never its numbers. Seen on the seed spiral:
64 PPMP passes of 801 poses 3.8 s in the virtual machine, 0.34 s compiled, identical; the
compilation 0.9 s, once per machine: the library is cached on disk, keyed by its source, the
compiler, its target and the flags, with a record of its key and its own hash that is checked
before every use (a library truncated, swapped for another or half written by accident is made
again, never loaded), in a folder that must be this user's alone (no link, no one else may
write into it: else nothing is compiled), and each process loads a private copy.

Only a small per-pose function is compiled (a PPMP step; ``compiled`` takes any), mapped by
CasADi as before: IPOPT's problem functions stay in the virtual
machine (they span every pose, their C would take long to compile, and MUMPS, not they,
is where a solve's time goes: docs/whole_trajectory_evidence.md, section 20).

``PRPR_NLP_COMPILE=0`` (or ``off``, ``no``, ``false``) turns compilation off; ``CC`` names the
compiler (default ``cc``); ``PRPR_NLP_CACHE`` the folder of the compiled libraries (default
``$XDG_CACHE_HOME/prpr_nlp`` or ``~/.cache/prpr_nlp``, else one in the temporary folder). Without
a compiler, or if a compilation fails, the function stays as it is: slower, the same numbers.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path
import shutil
import stat
import subprocess
import tempfile
import time

import casadi as ca

#: The variable that turns compilation off.
ENV = "PRPR_NLP_COMPILE"
#: The compiler's flags. ``-ffp-contract=off``: no fused multiply-adds (where the target has them,
#: a fused ``a*b+c`` rounds once, the virtual machine's twice); no ``-ffast-math`` (it reorders).
#: ``-O1``: seen, a PPMP pass 12 times faster than the virtual machine, compiled in 0.9 s. ``-std=c99``: C99's
#: ``fmin``/``fmax`` (CasADi's C89 fallback treats NaN otherwise than its virtual machine).
FLAGS = ("-std=c99", "-O1", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared")
#: Seconds a compilation may take before the function is left to the virtual machine.
COMPILE_TIMEOUT_S = 120
#: Libraries kept in the cache, the most recently used (a sweep over geometries makes eight a
#: geometry, about 100 kB each): past it the oldest are removed.
MAX_LIBRARIES = 256

#: What happened in this process: functions compiled (or found compiled) and left as they were.
counts = {"compiled": 0, "cached": 0, "failed": 0}


def enabled() -> bool:
    """Whether compilation is on (``PRPR_NLP_COMPILE`` unset, or anything but 0/off/no/false)."""
    return os.environ.get(ENV, "").strip().lower() not in ("0", "off", "no", "false")


@functools.cache
def _compiler(cc: str) -> tuple[str, str, str] | None:
    """``(path, version line, target)`` of the compiler ``cc``, or None if there is none that runs (the
    target is in the cache key: a home folder shared by machines of two kinds keeps a library of each)."""
    path = shutil.which(cc)
    if path is None:
        return None
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
        target = subprocess.run([path, "-dumpmachine"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return (path, out.stdout.splitlines()[0] if out.stdout else "",
            target.stdout.strip() if target.returncode == 0 else "")


def _private(folder: Path) -> bool:
    """Whether ``folder`` is a real folder (not a link) of this user's that no one else may write into: a
    library there is loaded and run, so one another user could plant must not be (its record proves
    nothing against someone who can write a record too)."""
    try:
        st = os.lstat(folder)
    except OSError:
        return False
    mine = not hasattr(os, "getuid") or st.st_uid == os.getuid()
    return stat.S_ISDIR(st.st_mode) and mine and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)


def cache_dir() -> Path | None:
    """The folder of the compiled libraries (made, private, if missing), or None if neither it nor the
    fallback in the temporary folder is a private folder of this user's (then nothing is compiled)."""
    given = os.environ.get("PRPR_NLP_CACHE")
    if given:
        base = Path(given)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = (Path(xdg) if xdg else Path.home() / ".cache") / "prpr_nlp"
    user = os.getuid() if hasattr(os, "getuid") else "user"
    for folder in (base, Path(tempfile.gettempdir()) / f"prpr_nlp-{user}"):
        try:
            folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError:
            continue
        if _private(folder) and os.access(folder, os.W_OK | os.X_OK):
            return folder
    return None


def source(f: ca.Function) -> str:
    """The C source of ``f`` (CasADi's ``CodeGenerator``, the function and what it calls)."""
    cg = ca.CodeGenerator(f.name(), {"with_header": False, "verbose": False})
    cg.add(f)
    return cg.dump()


def library_path(f: ca.Function, code: str, cc: tuple[str, str, str]) -> Path:
    """Where ``f``'s library is cached: named by the function and a hash of its source, the compiler
    (:func:`_compiler`: its path, version and target), the flags and CasADi's version (another version
    may generate other code). Beside it, its record (``.sha256``: the key and the library's own hash),
    written after it."""
    folder = cache_dir()
    if folder is None:
        raise OSError("no private folder for the compiled libraries")
    key = hashlib.sha256("\0".join([code, *cc, *FLAGS, ca.__version__]).encode()).hexdigest()[:20]
    return folder / f"{f.name()}-{key}.so"


def _record(lib: Path) -> Path:
    return lib.with_suffix(".sha256")


def _key(lib: Path) -> str:
    """The key a library's name carries (:func:`library_path`), which its record must name too."""
    return lib.stem.rsplit("-", 1)[-1]


def _cached_bytes(lib: Path) -> bytes | None:
    """The cached library's bytes if its record names this key and their hash: else None (missing,
    truncated, another key's, half written), and the caller makes it again."""
    try:
        key, digest = _record(lib).read_text(encoding="utf-8").split()
        data = lib.read_bytes()
    except (OSError, ValueError):
        return None
    ok = key == _key(lib) and hashlib.sha256(data).hexdigest() == digest
    return data if ok else None


def _load(name: str, data: bytes, folder: Path) -> ca.Function:
    """Load a library from a private copy of its bytes in ``folder`` (the checked cache folder: the
    temporary folder may be mounted without execution), removed once loaded (the mapping stays): the
    process never maps the shared cache's file, which another process may replace or a user truncate."""
    path = None
    try:
        fd, path = tempfile.mkstemp(prefix=f".load-{name}-", suffix=".so", dir=folder)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        return ca.external(name, path)
    finally:
        if path is not None:
            os.unlink(path)


def compiled(f: ca.Function) -> ca.Function:
    """``f`` compiled to C and loaded (``casadi.external``), the same inputs, outputs and results;
    ``f`` itself when compilation is off, there is no compiler, or it fails."""
    if not enabled():
        return f
    cc = _compiler(os.environ.get("CC") or "cc")
    if cc is None:
        counts["failed"] += 1
        return f
    try:
        code = source(f)
        lib = library_path(f, code, cc)
        data = _cached_bytes(lib)
        if data is not None:
            os.utime(lib)  # used: the pruning keeps the most recent
            counts["cached"] += 1
        else:
            data = _build(code, lib, cc[0])
            counts["compiled"] += 1
            _prune(lib.parent)
        return _load(f.name(), data, lib.parent)
    except (OSError, RuntimeError, subprocess.SubprocessError):
        counts["failed"] += 1
        return f


def _build(code: str, lib: Path, cc: str) -> bytes:
    """Compile ``code`` into ``lib`` and its record, returning the library's bytes: in a private
    temporary folder beside them, then each renamed into place (the library first: a reader that
    finds the record finds its library whole)."""
    with tempfile.TemporaryDirectory(dir=lib.parent, prefix=".build-") as tmp:
        c_file, so_file, rec = Path(tmp) / "f.c", Path(tmp) / "f.so", Path(tmp) / "f.sha256"
        c_file.write_text(code, encoding="utf-8")
        subprocess.run([cc, *FLAGS, str(c_file), "-o", str(so_file), "-lm"], check=True, capture_output=True,
                       timeout=COMPILE_TIMEOUT_S)
        data = so_file.read_bytes()
        rec.write_text(f"{_key(lib)} {hashlib.sha256(data).hexdigest()}\n", encoding="utf-8")
        so_file.chmod(0o600)
        rec.chmod(0o600)
        os.replace(so_file, lib)
        os.replace(rec, _record(lib))
    return data


def _prune(folder: Path) -> None:
    """Remove the least recently used libraries past :data:`MAX_LIBRARIES`, and what a process killed
    while it compiled or loaded left behind (older than :data:`COMPILE_TIMEOUT_S`). Another process may be
    removing them too: whatever is already gone is skipped."""
    now = time.time()
    for left in [*folder.glob(".build-*"), *folder.glob(".load-*")]:
        try:
            if now - left.lstat().st_mtime > COMPILE_TIMEOUT_S:
                shutil.rmtree(left) if left.is_dir() and not left.is_symlink() else left.unlink()
        except OSError:
            pass
    try:
        libs = sorted(folder.glob("*.so"), key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for old in libs[MAX_LIBRARIES:]:
        for path in (old, _record(old)):
            try:
                path.unlink()
            except OSError:
                pass
