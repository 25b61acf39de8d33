"""A results folder before and while a run writes it: checked before any solve, locked
while a run or ``plot`` uses it, cleared with ``force``, tidied so that every file in it
belongs to its ``summary.json`` (the results contract's folder rule, docs/results.md).
"""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path
import shutil
import tempfile

from ..exceptions import ScenarioError
from .folder import LOCK_NAME, RESULT_DIRS, RESULT_FILES, read_json, same_run


def check_writable(out: Path, option: str) -> None:
    """Before any solve, and writing nothing: the results folder is, or can be made, a
    writable folder, and what it holds has the right kind (``cases`` a folder,
    ``summary.json`` a file ...)."""
    if str(out) == "":
        raise ScenarioError(option, "must name a folder", "")
    out = Path(out)
    nearest = next(p for p in (out, *out.parents) if p.exists() or p == Path(p.anchor))
    if not nearest.is_dir():
        problem = "is a file, not a folder" if nearest == out else f"lies under a file ({nearest})"
        raise ScenarioError(option, problem, str(out))
    if not os.access(nearest, os.W_OK | os.X_OK):
        raise ScenarioError(option, f"cannot write into {nearest}", str(out))
    if nearest != out:
        return
    check_kinds(out, RESULT_FILES, RESULT_DIRS, option)
    if not _can_create_in(out):
        raise ScenarioError(option, f"cannot write into {out}", str(out))


def check_kinds(out: Path, files, dirs, option: str) -> None:
    """Each of ``files`` in ``out`` that exists is a regular file (no link), each of ``dirs`` a folder
    (no link) that can be written into."""
    for name in files:
        p = out / name
        if (p.exists() or p.is_symlink()) and (p.is_symlink() or not p.is_file()):
            raise ScenarioError(option, f"{name} in the folder is not a regular file", str(out))
    for name in dirs:
        p = out / name
        if p.is_symlink() or (p.exists() and not p.is_dir()):
            raise ScenarioError(option, f"{name} in the folder is not a folder", str(out))
        if p.is_dir() and not _can_create_in(p):
            raise ScenarioError(option, f"cannot write into {p}", str(out))


def _can_create_in(folder: Path) -> bool:
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".probe.", suffix=".tmp")
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


class FolderLock:
    """``DIR/.lock``, held (``flock``) while a run writes into ``DIR``: a second run into the
    same folder is refused at once. Creates ``DIR`` (and its parents) if missing; on
    :meth:`release` the lock file goes, and so do the folders created here if they stayed empty."""

    def __init__(self, out: Path, option: str):
        self.out, self.option = Path(out), option
        self.created: list[Path] = []
        self.fd: int | None = None

    def acquire(self) -> "FolderLock":
        missing = [p for p in (self.out, *self.out.parents) if not p.exists()]
        try:
            for p in reversed(missing):
                p.mkdir()
                self.created.append(p)
            while True:
                path = self.out / LOCK_NAME
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError as exc:
                    os.close(fd)
                    if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                        raise ScenarioError(self.option, f"is in use by another run (it holds {path})",
                                            str(self.out)) from None
                    raise
                try:
                    same = os.fstat(fd).st_ino == os.stat(path).st_ino
                except FileNotFoundError:
                    same = False
                if same:  # not a lock file that its holder removed meanwhile
                    break
                os.close(fd)
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self.fd = fd
        except OSError as exc:
            self._remove_created()
            raise ScenarioError(self.option, f"cannot write into the folder ({exc.strerror or exc})",
                                str(self.out)) from None
        except BaseException:
            self._remove_created()
            raise
        return self

    def _remove_created(self) -> None:
        for p in reversed(self.created):
            try:
                p.rmdir()
            except OSError:
                pass
        self.created = []

    def release(self, remove_created: bool = False) -> None:
        if self.fd is not None:
            try:
                os.unlink(self.out / LOCK_NAME)
            except OSError:
                pass
            os.close(self.fd)  # closing releases the flock
            self.fd = None
        if remove_created:
            self._remove_created()


def _stray(out: Path) -> list[str]:
    """Entries of ``out`` that a run does not write (temporary files of a killed run aside)."""
    known = set(RESULT_FILES) | set(RESULT_DIRS) | {LOCK_NAME}
    return sorted(p.name for p in out.iterdir() if p.name not in known and not _is_temp(p.name))


def _is_temp(name: str) -> bool:
    return name.startswith(".") and name.endswith(".tmp")


def clear(out: Path) -> None:
    """Remove everything in ``out`` but the lock file (``--force``)."""
    for p in Path(out).iterdir():
        if p.name == LOCK_NAME:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def _check_clearable(out: Path, scenario, option: str) -> None:
    """``--force`` clears a results folder, not the current folder, a home, the root, or a
    folder that holds the scenario's own files."""
    where = out.resolve()
    cwd = Path.cwd().resolve()
    if where == Path(where.anchor) or where == Path.home().resolve() or where == cwd or where in cwd.parents:
        raise ScenarioError("force", "will not clear the current folder, a parent of it, a home or the root",
                            str(out))
    mine = [Path(scenario.base_dir).resolve()]
    if scenario.trajectory.get("kind") == "csv":
        mine.append((Path(scenario.base_dir) / scenario.trajectory["path"]).resolve())
    for p in mine:
        if p == where or where in p.parents:
            raise ScenarioError("force", "will not clear a folder that holds the scenario's own files", str(out))


def prepare(out: Path, scenario, *, resume: bool, force: bool, option: str) -> dict:
    """Apply the folder rule to a locked folder; return its summary.json on a resume.

    * ``force``: clear the folder.
    * A new run: the folder must be empty, or hold results of the same resolved scenario
      (which are then cleared); anything else is refused.
    * A resume: ``summary.json`` must be readable and of the same scenario; stray entries are refused.

    Then the entries that will not belong to the new summary go: the figures, table1.md,
    report.md and, but for the CSVs of the cases kept, ``cases/``.
    """
    out = Path(out)
    if force:
        _check_clearable(out, scenario, option)
        clear(out)
        return {}
    stray = _stray(out)
    f = out / "summary.json"
    if resume:
        try:
            doc = read_json(f)
        except (OSError, ValueError):
            raise ScenarioError(option, "no readable summary.json in the results folder", str(out)) from None
        why = same_run(doc, scenario)
        if why:
            raise ScenarioError(option, why, str(out))
        if stray:
            raise ScenarioError(option, f"the folder holds files that are not results ({stray[0]} ...)", str(out))
        return doc
    if stray:
        raise ScenarioError(option, f"the folder holds files that are not results ({stray[0]} ...); "
                                    "choose another folder, or --force to clear it", str(out))
    if f.exists():
        try:
            doc = read_json(f)
        except (OSError, ValueError):
            doc = None
        why = same_run(doc, scenario)
        if why:
            raise ScenarioError(option, f"holds the results of another run ({why}); choose another folder, "
                                        "--resume it, or --force to clear it", str(out))
    elif any(p.name != LOCK_NAME and not _is_temp(p.name) for p in out.iterdir()):
        raise ScenarioError(option, "holds results without a summary.json; choose another folder, or --force "
                                    "to clear it", str(out))
    clear(out)  # the same scenario again: a new run replaces its results
    return {}


def tidy(out: Path, keep_csvs: set) -> None:
    """Remove what would not belong to the summary about to be written: figures,
    table1.md, report.md, temporary files and the case CSVs not in ``keep_csvs``."""
    out = Path(out)
    for p in out.iterdir():
        if _is_temp(p.name) and p.is_file():
            p.unlink()
    for name in ("table1.md", "report.md"):
        if (out / name).is_file():
            (out / name).unlink()
    if (out / "figures").is_dir():
        shutil.rmtree(out / "figures")
    cases = out / "cases"
    if cases.is_dir():
        for p in cases.iterdir():
            if f"cases/{p.name}" not in keep_csvs:
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()


# --- a resume: what is kept, verified ---------------------------------------------
