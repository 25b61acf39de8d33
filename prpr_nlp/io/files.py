"""Result files: per-case CSVs, ``summary.json``, ``summary.csv``, written atomically.

Files (``DIR`` is ``--out``):

* ``DIR/cases/<case>.csv``: one row per pose, columns :data:`~prpr_nlp.evaluation.metrics.CSV_COLUMNS` first.
* ``DIR/summary.json``: ``{"scenario": ..., "cases": [...]}``.
* ``DIR/summary.csv``: the cases as a table.

All are written atomically (temporary file in the same folder, then rename), with the
mode a plain ``open`` would give (``0o666`` less the umask), not ``mkstemp``'s 0600.
"""

from __future__ import annotations

from contextlib import contextmanager
import csv
import io
import json
import math
import os
from pathlib import Path
import tempfile
from typing import TYPE_CHECKING

import numpy as np

from ..evaluation.case_result import SUMMARY_FIELDS, finite_or_none
from ..evaluation.metrics import CSV_COLUMNS

if TYPE_CHECKING:
    from ..evaluation.case_result import CaseResult


@contextmanager
def atomic_path(path, suffix: str = ".tmp"):
    """Yield a temporary path beside ``path``; on success rename it onto ``path``, so that
    readers see the old file or the new one, never half. On any error (an interruption
    included) the temporary file is removed and ``path`` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0o022)  # the only portable way to read it: set, then put back
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_path`), flushed to disk."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def _fmt(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    return repr(v) if math.isfinite(v) else ""


def steps_csv_text(steps: dict) -> str:
    buf = io.StringIO()
    names = list(CSV_COLUMNS) + [c for c in steps if c not in CSV_COLUMNS]
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    cols = [steps[c] for c in names]
    n = len(cols[0]) if cols else 0
    for k in range(n):
        w.writerow([_fmt(c[k]) for c in cols])
    return buf.getvalue()


def summary_csv_text(results) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_FIELDS)
    for r in results:
        d = r.summary()
        row = []
        for k in SUMMARY_FIELDS:
            v = d[k]
            if isinstance(v, list):
                v = " ".join(_fmt(x) if not isinstance(x, str) else x for x in v)
            elif isinstance(v, float):
                v = _fmt(v)
            elif v is None:
                v = ""
            row.append(v)
        w.writerow(row)
    return buf.getvalue()


def write_case_csv(out_dir, result: CaseResult) -> None:
    atomic_write_text(Path(out_dir) / result.steps_csv, steps_csv_text(result.steps))


def write_summary(out_dir, scenario, results) -> None:
    """``summary.json`` (``scenario``, ``cases`` and ``inputs``: the content hash of each file
    the scenario refers to) and ``summary.csv``."""
    out = Path(out_dir)
    doc = {"scenario": scenario.to_dict(), "cases": [r.summary() for r in results],
           "inputs": dict(getattr(scenario, "inputs", {}) or {})}
    atomic_write_text(out / "summary.csv", summary_csv_text(results))
    atomic_write_text(out / "summary.json", json.dumps(finite_or_none(doc), indent=2, allow_nan=False) + "\n")


def read_steps_csv(path) -> dict[str, np.ndarray]:
    """Read a per-pose CSV back into arrays (empty cells become NaN)."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError("empty file, not even a header")
    head, body = rows[0], rows[1:]
    for j, r in enumerate(body, 2):
        if len(r) != len(head):
            raise ValueError(f"line {j} has {len(r)} columns, the header {len(head)}")
    return {h: np.array([float(r[i]) if r[i] != "" else np.nan for r in body]) for i, h in enumerate(head)}
