"""Every combination and method side by side: max force and energy as bars (from the
run's cases), the paper's Table 1 as markers when the scenario is its case study."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ...model import RPR
from ...model.combinations import DOKR_COMBINATIONS, fixed_tag
from ..paper import TABLE1, differences_from_seed
from .common import figure_legend

#: Bar series in a fixed order, which gives each its colour.
SERIES_ORDER = ("evaluate (3-RPR)", "evaluate", "ppmp-initial-pose", "ppmp", "ppmp, given start", "global",
                "ppmp-initial-pose + guard", "ppmp + guard", "ppmp, given start + guard", "evaluate + guard")
_GROUPS = [fixed_tag(f) for f in DOKR_COMBINATIONS] + ["3-RPR"]


def series_of(c) -> str:
    """Bar series of a case: its method, and how it was started."""
    if c.manipulator == RPR:
        return "evaluate (3-RPR)"
    s = c.method + (", given start" if c.method == "ppmp" and c.initial == "given" else "")
    return s + (" + guard" if c.singularity_guard else "")


def _group(c) -> str:
    return "3-RPR" if c.manipulator == RPR else fixed_tag(tuple(c.fixed))


def _paper_rows(scenario) -> dict[str, list]:
    """The paper's values per combination: for its case study only."""
    rows: dict[str, list] = {}
    for label, fixed, _start, pN, _red, pJ in ([] if differences_from_seed(scenario) else TABLE1):
        g = "3-RPR" if fixed is None else fixed_tag(fixed)
        rows.setdefault(g, []).append(("[16]" if label.startswith("Original") else "paper", pN, pJ))
    return rows


def _bars(ax, key, used, cases, series, colours, paper_rows, shown):
    """The bars of one metric and the paper's markers; returns every value drawn and the bars' (x, value)."""
    vals, bars = [], []
    for x, g in enumerate(used):
        here = sorted((c for c in cases if _group(c) == g), key=lambda c: series.index(series_of(c)))
        width = 0.8 / max(len(here), 1)
        for n, c in enumerate(here):
            v, s = getattr(c, key), series_of(c)
            xpos = x - 0.4 + width * (n + 0.5)
            if v is None:  # not computable: a red cross on the axis
                ax.plot([xpos], [0], marker="x", color="red", linestyle="none", clip_on=False)
                continue
            vals.append(v)
            bars.append((xpos, v))
            ax.bar(xpos, v, width=width * 0.9, color=colours[s], edgecolor="black", linewidth=0.5,
                   label=s if s not in shown else None, gid=f"bar_{key}_{c.case}")
            shown.add(s)
        for kind, pN, pJ in paper_rows.get(g, []):
            pv = pN if key == "max_force_N" else pJ
            vals.append(pv)
            lab = "paper, Table 1" if kind == "paper" else "paper, original [16]"
            ax.plot([x + (0.2 if kind == "[16]" else 0.0)], [pv], marker="D" if kind == "paper" else "^",
                    markersize=9, color="black", markerfacecolor="white" if kind == "paper" else "gold",
                    linestyle="none", label=lab if lab not in shown else None, zorder=5,
                    gid=f"paper_{key}_{g}_{kind}")
            shown.add(lab)
    return vals, bars


def _cut_outliers(ax, vals, bars) -> None:
    """A bar far above the others (more than 3 times the median) is cut at the top and labelled."""
    if not vals:
        return
    med = float(np.median(vals))
    normal = [v for v in vals if v <= 3 * med]
    if len(normal) < len(vals) and normal:
        top = 1.2 * max(normal)
        ax.set_ylim(0, top)
        for xpos, v in bars:
            if v > top:
                ax.text(xpos, 0.98 * top, f"{v:.0f}" if v < 1e6 else f"{v:.1e}", rotation=90, ha="center",
                        va="top", fontsize="small", bbox=dict(facecolor="white", edgecolor="none", alpha=0.8))


def comparison_figure(run):
    """Max force and energy per combination and method, with the paper's Table 1 as markers."""
    cases = run.cases
    series = list(dict.fromkeys(series_of(c) for c in cases))
    # one colour per series whatever the scenario runs, so that figures of two runs compare
    colours = {s: plt.cm.tab10(SERIES_ORDER.index(s) % 10 if s in SERIES_ORDER else (len(SERIES_ORDER) + n) % 10)
               for n, s in enumerate(series)}
    paper_rows = _paper_rows(run.scenario)
    used = sorted({_group(c) for c in cases} | set(paper_rows), key=_GROUPS.index)
    fig, axes = plt.subplots(1, 2, figsize=(15, 6.4), layout="constrained")
    shown: set = set()
    for ax, key, unit, what in ((axes[0], "max_force_N", "max force (N)", "Max force"),
                                (axes[1], "energy_J", "energy (J)", "Energy")):
        _cut_outliers(ax, *_bars(ax, key, used, cases, series, colours, paper_rows, shown))
        ax.set_xticks(range(len(used)))
        ax.set_xticklabels([g if g == "3-RPR" else f"fixed\n{g}" for g in used], fontsize="small")
        ax.set_xlabel("held base actuators")
        ax.set_ylabel(unit)
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_title(f"{what} per combination and method")
    if "3-RPR" in paper_rows:
        axes[1].set_title("Energy per combination and method\n(3-RPR: the paper's 666 J repeats its force, a misprint)")
    figure_legend(fig, axes, 4)
    differs = differences_from_seed(run.scenario)
    name = run.scenario.get("name", "")
    if differs:
        fig.suptitle(f"Scenario {name}: every case (not the paper's case study, it differs in "
                     f"{', '.join(differs[:3])}{', ...' if len(differs) > 3 else ''}: no Table 1 markers)")
    else:
        fig.suptitle(f"Scenario {name}: every case beside the paper's Table 1 (the seed case study)")
    return fig
