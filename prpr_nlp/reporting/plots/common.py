"""What every figure shares: the format, atomic saving, titles, labels, colours and
the marks of a singularity crossing.

No backend is chosen here: ``import prpr_nlp`` leaves matplotlib as the user set it.
The command line picks Agg before it draws (``prpr_nlp.cli``).
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure
import matplotlib.pyplot as plt
import numpy as np

from ...io.files import atomic_path
from ...model import RPR

FORMATS = ("png", "pdf")
DPI = 120

LEG_COLOURS = ("tab:blue", "tab:orange", "tab:green")
ACTUATORS = [(i, j) for j in (1, 2) for i in (1, 2, 3)]  # 11, 21, 31, 12, 22, 32


def new_axes(ax=None, figsize=(9, 5)):
    """``(fig, ax)``: the given axes and its figure, or a new figure of one axes."""
    if ax is not None:
        return ax.figure, ax
    return plt.subplots(figsize=figsize)


def save(fig: Figure, path: Path, fmt: str) -> Path:
    """Write atomically (temporary file in the same folder, then rename) and close."""
    try:
        with atomic_path(path, f".{fmt}") as tmp:
            fig.savefig(tmp, format=fmt, dpi=DPI)
    finally:
        plt.close(fig)
    return path


def describe(case) -> str:
    """What a case is, in words: ``ppmp, 21 held, printed start`` rather than its id."""
    if case.manipulator == RPR:
        return "3-RPR (non-redundant), evaluated"
    held = "nothing held" if not case.fixed else (
        "all three held" if len(case.fixed) == 3 else f"{' and '.join(case.fixed)} held")
    start = {"given": "given start", "optimise": "optimised start"}.get(case.initial, "")
    if case.method == "ppmp" and case.initial == "given":
        start = "printed start" if _printed_start(case) else "given start"
    parts = [case.method, held] + ([start] if case.method in ("ppmp",) else [])
    if case.method == "evaluate":
        parts = ["evaluate", "all three held at " + ", ".join(f"{x:.3f}" for x in case.initial_rho1_m) + " m"]
    if case.singularity_guard:
        parts.append("guarded")
    return ", ".join(parts)


def _printed_start(case) -> bool:
    from ..paper import TABLE1  # the paper's printed starts

    return any(fixed == tuple(case.fixed) and start is not None
               and all(abs(a - b) < 1e-9 for a, b in zip(start, case.initial_rho1_m))
               for _, fixed, start, *_ in TABLE1)


def title(case, what: str) -> str:
    return f"{what}: {describe(case)}\n(case {case.case})"


def actuator_label(case, i, j, sym=r"\rho"):
    held = j == 1 and f"{i}1" in (case.fixed or []) and case.manipulator != RPR
    return f"${sym}_{{{i}{j}}}$" + (" (held)" if held else "")


def actuators_of(case):
    """(i, j) of the actuators to plot: all six, or the three distal ones of the 3-RPR."""
    return [(i, j) for (i, j) in ACTUATORS if j == 2 or case.manipulator != RPR]


def style(i, j):
    return {"color": LEG_COLOURS[i - 1], "linestyle": "-" if j == 1 else "--", "linewidth": 1.4}


def crossing_steps(det_J2) -> np.ndarray:
    """Steps k (between rows k and k+1) where det(J2) changes sign, as the metrics count them."""
    s = np.sign(np.asarray(det_J2, float))
    return np.flatnonzero(s[1:] * s[:-1] <= 0)


def mark_crossings(ax, steps, x_of_step):
    """Vertical line at every det(J2) sign change; ``x_of_step(k)`` is the time of step k -> k+1."""
    ks = crossing_steps(steps["det_J2"])
    for n, k in enumerate(ks):
        ax.axvline(x_of_step(k), color="red", linewidth=1.0, linestyle=":", alpha=0.9,
                   label="det(J2) changes sign" if n == 0 else None, gid=f"crossing_{k}")
    return ks


def pose_axis(ax, steps) -> None:
    """The pose index k as a second x-axis over the time axis (the paper speaks of steps 310 and 618)."""
    t, k = np.asarray(steps["t_s"], float), np.asarray(steps["k"], float)
    if t.size < 2:
        return
    sec = ax.secondary_xaxis("top", functions=(lambda x: np.interp(x, t, k), lambda y: np.interp(y, k, t)))
    sec.set_xlabel("pose index k")


def finish(ax, fig):
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, ncol=1, fontsize="small")
    fig.tight_layout()


def figure_legend(fig, axes, ncol: int) -> None:
    """One legend below the figure for every axes' entries, each label once."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(ncol, max(len(labels), 1)), fontsize="small")


def step_mid(t):
    return lambda k: 0.5 * (t[k] + t[k + 1])


def nrows(steps) -> int:
    return len(steps["k"]) if steps else 0


def pose_inputs(steps, k):
    P = np.array([steps["x_m"][k], steps["y_m"][k]])
    F = np.array([steps["fx_N"][k], steps["fy_N"][k], steps["mz_Nm"][k]])
    rho1 = np.array([steps["rho11_m"][k], steps["rho21_m"][k], steps["rho31_m"][k]])
    return P, float(steps["phi_rad"][k]), rho1, F
