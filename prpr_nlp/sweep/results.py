"""A sweep's results: ``DIR/sweep.json``, ``DIR/sweep.csv`` and ``DIR/sweep.md``.

* ``sweep.json``: the sweep's name, mode, varied keys, points (index, id, values) and hash.
* ``sweep.csv``: one row per point and case: the point's id and varied values, then the
  case, method, fixed, max force, force between poses, energy, crossings, status and wall time.
* ``sweep.md``: per point and method, the combination of the lowest max force, and the figures.

Each point is an ordinary results folder, ``DIR/points/<point-id>/``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
import io
import json
import math
from pathlib import Path

from ..evaluation.run_result import RunResult
from ..exceptions import ResultsError
from ..io.files import atomic_write_text
from ..model.combinations import fixed_tag

CASE_COLUMNS = ("case", "method", "fixed", "max_force_N", "max_force_between_steps_N", "energy_J",
                "singularity_crossings", "status", "wall_s")


@dataclass
class SweepResult:
    """What a sweep made: the spec, the folder, and each finished point's RunResult by id."""
    spec: object
    out: Path
    points: dict = field(default_factory=dict)
    interrupted: bool = False

    def __len__(self) -> int:
        return len(self.points)

    def rows(self) -> list[dict]:
        return rows(self.spec, self.points)


def value_text(v) -> str:
    """A varied value in a CSV cell: numbers and strings as they are, sections as compact JSON."""
    if isinstance(v, (dict, list)) or isinstance(v, bool) or v is None:
        return json.dumps(v, sort_keys=True, separators=(",", ":"))
    return str(v)


def fixed_text(fixed) -> str:
    return fixed_tag(tuple(fixed))


def rows(spec, points: dict) -> list[dict]:
    """One dict per point and case, in the sweep's order (finished points only)."""
    out = []
    for p in spec.points:
        result = points.get(p.id)
        if result is None:
            continue
        for c in result.cases:
            row = {"point": p.id, **{k: p.values[k] for k in spec.keys}}
            row.update(case=c.case, method=c.method, fixed=fixed_text(c.fixed), max_force_N=c.max_force_N,
                       max_force_between_steps_N=c.max_force_between_steps_N, energy_J=c.energy_J,
                       singularity_crossings=c.singularity_crossings, status=c.status, wall_s=c.wall_s)
            out.append(row)
    return out


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return value_text(v) if isinstance(v, (dict, list, bool)) else str(v)


def sweep_csv_text(spec, points: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["point", *spec.keys, *CASE_COLUMNS])
    for r in rows(spec, points):
        w.writerow([_cell(r[k]) for k in ("point", *spec.keys, *CASE_COLUMNS)])
    return buf.getvalue()


def best_cases(table: list[dict]) -> dict:
    """``(point, method) -> row`` of the lowest max force among the ``ok`` cases."""
    best = {}
    for r in table:
        if r["status"] != "ok" or r["max_force_N"] in (None, ""):
            continue
        key = (r["point"], r["method"])
        if key not in best or float(r["max_force_N"]) < float(best[key]["max_force_N"]):
            best[key] = r
    return best


def _num(v) -> str:
    if v in (None, ""):
        return "–"
    v = float(v)
    return f"{v:.1f}" if abs(v) < 1e6 else f"{v:.2e}"


def sweep_markdown(manifest: dict, table: list[dict], figures=()) -> str:
    keys = manifest["keys"]
    ids = [p["id"] for p in manifest["points"]]
    done = sorted({r["point"] for r in table}, key=ids.index)
    methods = list(dict.fromkeys(r["method"] for r in table))
    lines = [f"# Sweep {manifest['name']}", "",
             f"{len(manifest['points'])} points ({manifest['mode']} of {', '.join(f'`{k}`' for k in keys)}), "
             f"{len(done)} finished; {len(table)} cases, {sum(r['status'] == 'ok' for r in table)} ok. "
             "Each point's results folder is `points/<point>/`; every case is in `sweep.csv`.", "",
             "## Lowest max force per point and method", "",
             "Among the `ok` cases of each method; max force and energy of that case.", "",
             "| point | " + " | ".join(keys) + " | " + " | ".join(methods) + " |",
             "|" + "---|" * (1 + len(keys) + len(methods))]
    best = best_cases(table)
    values = {p["id"]: p["values"] for p in manifest["points"]}
    for pid in done:
        cells = []
        for m in methods:
            b = best.get((pid, m))
            cells.append("none ok" if b is None else f"{b['fixed']}: {_num(b['max_force_N'])} N, "
                                                     f"{_num(b['energy_J'])} J")
        lines.append(f"| {pid} | " + " | ".join(value_text(values[pid][k]) for k in keys) + " | "
                     + " | ".join(cells) + " |")
    failed = [r for r in table if r["status"] != "ok"]
    if failed:
        lines += ["", "## Cases that did not succeed", ""]
        lines += [f"- {r['point']} / {r['case']}: {r['status']}" for r in failed]
    if figures:
        lines += ["", "## Figures", ""] + [f"![{Path(f).stem}](figures/{Path(f).name})" for f in figures]
    return "\n".join(lines) + "\n"


def write_manifest(out, spec) -> None:
    atomic_write_text(Path(out) / "sweep.json", json.dumps(spec.manifest(), indent=2) + "\n")


def read_manifest(out) -> dict:
    f = Path(out) / "sweep.json"
    try:
        doc = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ResultsError("sweep", f"cannot read sweep.json ({exc})", str(f)) from None
    if not isinstance(doc, dict) or not {"name", "hash", "mode", "keys", "points"} <= set(doc):
        raise ResultsError("sweep", "sweep.json lacks name, hash, mode, keys or points", str(f))
    keys, points = doc["keys"], doc["points"]
    if not (isinstance(keys, list) and all(isinstance(k, str) for k in keys) and isinstance(points, list)
            and all(isinstance(p, dict) and isinstance(p.get("id"), str) and isinstance(p.get("values"), dict)
                    and set(keys) <= set(p["values"]) for p in points)):
        raise ResultsError("sweep", "sweep.json's keys or points are malformed", str(f))
    return doc


def read_table(out) -> list[dict]:
    """``DIR/sweep.csv`` back as dicts (numbers as floats, empty cells as None)."""
    f = Path(out) / "sweep.csv"
    try:
        with open(f, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            table, header = list(reader), reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ResultsError("sweep", f"cannot read sweep.csv ({getattr(exc, 'strerror', None) or exc})",
                           str(f)) from None
    if not {"point", *CASE_COLUMNS} <= set(header):
        raise ResultsError("sweep", "sweep.csv lacks the columns point, " + ", ".join(CASE_COLUMNS), str(f))
    for j, r in enumerate(table, start=2):
        try:
            if None in r or any(r[k] is None for k in header):
                raise ValueError("a row of another length")
            for k in ("max_force_N", "max_force_between_steps_N", "energy_J", "wall_s"):
                r[k] = float(r[k]) if r.get(k) not in (None, "") else None
            r["singularity_crossings"] = int(r["singularity_crossings"] or 0)
        except ValueError as exc:
            raise ResultsError("sweep", f"sweep.csv line {j} is malformed ({exc})", str(f)) from None
    return table


def read_tables(out) -> tuple:
    """``(sweep.json, sweep.csv)`` of a sweep folder, each row's point one that sweep.json lists."""
    manifest, table = read_manifest(out), read_table(out)
    known = {p["id"] for p in manifest["points"]}
    stray = next((r["point"] for r in table if r["point"] not in known), None)
    if stray is not None:
        raise ResultsError("sweep", "sweep.csv has a row of a point sweep.json does not list", stray)
    return manifest, table


def write_tables(out, spec, points: dict, figures=None) -> None:
    """``sweep.csv`` and ``sweep.md`` of the finished points (atomically; after every point)."""
    out = Path(out)
    atomic_write_text(out / "sweep.csv", sweep_csv_text(spec, points))
    write_markdown(out, figures)


def write_markdown(out, figures=None) -> None:
    out = Path(out)
    if figures is None:
        fig_dir = out / "figures"
        figures = sorted(fig_dir.glob("sweep_*.*")) if fig_dir.is_dir() else []
    manifest, table = read_tables(out)
    try:
        atomic_write_text(out / "sweep.md", sweep_markdown(manifest, table, figures))
    except OSError as exc:
        raise ResultsError("sweep", f"cannot write sweep.md ({exc.strerror or exc})", str(out / "sweep.md")) from None


def load_point(out, point_id: str) -> RunResult:
    from ..io.folder import load_results

    return load_results(Path(out) / "points" / point_id)
