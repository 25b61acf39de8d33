"""A sweep's figures, drawn from ``DIR/sweep.json`` and ``DIR/sweep.csv`` alone (``plot DIR`` redraws them).

* ``figures/sweep_<key>``: for each varied key, the max force and the energy against it, one
  line per method and combination (and per value of the other keys, if several vary);
* ``figures/sweep_best``: at each point, the combination of the lowest max force, per method.

Only ``ok`` cases are drawn. The figures are plain :class:`matplotlib.figure.Figure` objects,
saved to files: no pyplot, and no backend chosen.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..exceptions import ResultsError
from ..io.files import atomic_path
from ..model.combinations import DOKR_COMBINATIONS, fixed_tag
from .results import best_cases, read_tables, value_text, write_markdown
from .spec import _short

FORMATS = ("png", "pdf")
DPI = 120
METHOD_STYLES = ("-", "--", ":", "-.")
MARKERS = ("o", "s", "^", "D", "v")


def _save(fig, path: Path, fmt: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, f".{fmt}") as tmp:
        fig.savefig(tmp, format=fmt, dpi=DPI)
    return path


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _axis(values: list):
    """(x of each distinct value, tick positions or None, tick labels)."""
    distinct = list(dict.fromkeys(value_text(v) for v in values))
    if _numeric(values):
        return {value_text(v): float(v) for v in values}, None, None
    return {t: float(i) for i, t in enumerate(distinct)}, list(range(len(distinct))), [
        _short(json.loads(t)) if t[:1] in "{[" else t for t in distinct]


def key_figure(manifest: dict, table: list[dict], key: str):
    from matplotlib.figure import Figure

    points = {p["id"]: p["values"] for p in manifest["points"]}
    xmap, ticks, labels = _axis([p["values"][key] for p in manifest["points"]])
    others = [k for k in manifest["keys"] if k != key]
    methods = list(dict.fromkeys(r["method"] for r in table))
    fixeds = list(dict.fromkeys(r["fixed"] for r in table))
    fig = Figure(figsize=(11, 4.8), layout="constrained")
    axes = fig.subplots(1, 2)
    groups: dict = {}
    for r in table:
        if r["status"] != "ok" or r["max_force_N"] is None:
            continue
        vals = points[r["point"]]
        rest = ", ".join(f"{k.rsplit('.', 1)[-1]}={_short(vals[k])}" for k in others)
        groups.setdefault((r["method"], r["fixed"], rest), []).append(
            (xmap[value_text(vals[key])], r["max_force_N"], r["energy_J"]))
    colours = {f: f"C{i % 10}" for i, f in enumerate(fixeds)}
    for (method, fixed, rest), pts in groups.items():
        pts.sort()
        label = f"{method}, fixed {fixed}" + (f" ({rest})" if rest else "")
        style = METHOD_STYLES[methods.index(method) % len(METHOD_STYLES)]
        for ax, j in zip(axes, (1, 2)):
            ax.plot([p[0] for p in pts], [p[j] for p in pts], style, marker=MARKERS[methods.index(method) % 5],
                    color=colours[fixed], label=label, ms=4)
    for ax, what in zip(axes, ("max force (N)", "energy (J)")):
        ax.set_xlabel(key)
        ax.set_ylabel(what)
        ax.grid(alpha=0.3)
        if ticks is not None:
            ax.set_xticks(ticks, labels)
    axes[0].set_title(f"max force against {key}")
    axes[1].set_title(f"energy against {key}")
    if groups:
        axes[1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle(f"sweep {manifest['name']}: ok cases only")
    return fig


def best_figure(manifest: dict, table: list[dict]):
    """At each point (x), the combination (y) with the lowest max force, one marker per method."""
    from matplotlib.figure import Figure

    ids = [p["id"] for p in manifest["points"]]
    labels = [", ".join(f"{k.rsplit('.', 1)[-1]}={_short(p['values'][k])}" for k in manifest["keys"])
              for p in manifest["points"]]
    combos = [fixed_tag(c) for c in DOKR_COMBINATIONS]
    combos += sorted({r["fixed"] for r in table} - set(combos))
    methods = list(dict.fromkeys(r["method"] for r in table))
    fig = Figure(figsize=(max(6.0, 1.1 * len(ids) + 3), 4.8), layout="constrained")
    ax = fig.subplots()
    best = best_cases(table)
    offsets = {m: (i - (len(methods) - 1) / 2) * 0.2 for i, m in enumerate(methods)}
    for m in methods:
        pts = [(ids.index(pid), combos.index(r["fixed"]), r["max_force_N"]) for (pid, mm), r in best.items() if mm == m]
        ax.scatter([p[0] + offsets[m] for p in pts], [p[1] for p in pts], marker=MARKERS[methods.index(m) % 5],
                   s=60, label=m)
        above = methods.index(m) % 2 == 0
        for x, y, f in pts:
            ax.annotate(f"{f:.0f} N", (x + offsets[m], y), textcoords="offset points", xytext=(0, 7 if above else -12),
                        ha="center", fontsize=7)
    ax.set_yticks(range(len(combos)), [f"fixed {c}" for c in combos])
    ax.set_xticks(range(len(ids)), labels, rotation=30, ha="right", fontsize=8)
    ax.set_xlim(-0.6, len(ids) - 0.4)
    ax.set_ylim(-0.6, len(combos) - 0.4)
    ax.grid(alpha=0.3)
    if methods:
        ax.legend(fontsize=8)
    ax.set_title(f"sweep {manifest['name']}: lowest max force per point (ok cases)", fontsize=10)
    return fig


def plot_sweep(out, fmt: str = "png") -> list[Path]:
    """Draw ``DIR/figures/sweep_*`` from the sweep's tables; returns the files written."""
    if fmt not in FORMATS:
        raise ResultsError("format", f"must be one of {', '.join(FORMATS)}", fmt)
    out = Path(out)
    manifest, table = read_tables(out)
    fig_dir = out / "figures"
    files = []
    leaves = [k.rsplit(".", 1)[-1] for k in manifest["keys"]]
    for key, leaf in zip(manifest["keys"], leaves):
        name = leaf if leaves.count(leaf) == 1 else key.replace(".", "_")
        files.append(_save(key_figure(manifest, table, key), fig_dir / f"sweep_{name}.{fmt}", fmt))
    files.append(_save(best_figure(manifest, table), fig_dir / f"sweep_best.{fmt}", fmt))
    return files


def replot(out, fmt: str, say) -> list[Path]:
    """``plot DIR`` on a sweep folder: the figures, then ``sweep.md`` listing them."""
    try:
        files = plot_sweep(out, fmt)
    except OSError as exc:
        raise ResultsError("figures", f"cannot write ({exc.strerror or exc})", str(exc.filename or out)) from None
    write_markdown(out, files)
    say(f"wrote {len(files)} figures to {out}/figures")
    return files
