"""Figures of a results folder, redrawn from its files without solving.

``plot_results(DIR)`` reads ``DIR/summary.json`` (the resolved scenario and the
cases) and ``DIR/cases/<case>.csv``, and writes ``DIR/figures/``:

* ``workspace.png``: constant-orientation workspace of the 3-RPR with the trajectory (the paper's Fig. 3);
* per case ``<case>_forces``, ``_lengths``, ``_velocities``, ``_accelerations`` (Fig. 4 to 7), with every
  sign change of det(J2) between poses as a vertical line;
* ``landscape_fixed-<combination>``: ``tau^T tau`` against the free base length(s) at chosen poses, for the
  1-DOKR (Fig. 8) and 2-DOKR (Fig. 9) combinations, with the singularity loci and the cases found there;
* ``comparison``: max force and energy of every combination and method, with the paper's Table 1;
* ``manipulator``: the manipulator drawn at a few poses, and ``<case>.gif`` following the trajectory.

Plotted series are the CSV columns (velocities and accelerations are their finite
differences over ``t_s``). Geometry (workspace, drawings, landscapes) comes from
:class:`~prpr_nlp.model.Model`, rebuilt from the scenario's manipulator; nothing
here recomputes a result.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
import numpy as np  # noqa: E402

from .dokr import DOKR_COMBINATIONS, fixed_tag, free_indices  # noqa: E402
from .exceptions import ScenarioError  # noqa: E402
from .model import PRPR, RPR, Geometry, Model  # noqa: E402
from .paper import TABLE1, differences_from_seed  # noqa: E402
from .results import CSV_COLUMNS, atomic_path, read_steps_csv  # noqa: E402

FORMATS = ("png", "pdf")
DPI = 120
#: Frames of an animation at most.
MAX_FRAMES = 60
GIF_DPI = 90

_LEG_COLOURS = ("tab:blue", "tab:orange", "tab:green")
_ACTUATORS = [(i, j) for j in (1, 2) for i in (1, 2, 3)]  # 11, 21, 31, 12, 22, 32


class ResultsError(ScenarioError):
    """A results folder that cannot be plotted; one line, like a scenario error."""


# --- reading ------------------------------------------------------------------------

def load_summary(out_dir) -> dict:
    """``DIR/summary.json``, checked enough to plot from."""
    out = Path(out_dir)
    if not out.is_dir():
        raise ResultsError("results", "not a folder", str(out_dir))
    f = out / "summary.json"
    if not f.is_file():
        raise ResultsError("results", "not a results folder (no summary.json)", str(out_dir))
    try:
        doc = json.loads(f.read_text())
    except (OSError, ValueError) as exc:
        raise ResultsError("results", f"cannot read summary.json ({exc})", str(f)) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cases"), list) or not isinstance(
            doc.get("scenario"), dict) or "manipulator" not in doc["scenario"]:
        raise ResultsError("results", "summary.json has no scenario.manipulator or no cases", str(f))
    for j, c in enumerate(doc["cases"]):
        missing = [k for k in ("case", "manipulator", "method", "fixed") if not isinstance(c, dict) or k not in c]
        if missing:
            raise ResultsError(f"cases[{j}]", f"summary.json case lacks {', '.join(missing)}", str(f))
    m = doc["scenario"]["manipulator"]
    try:
        geometry_of(doc["scenario"]), _stroke(doc["scenario"]), float(m["max_speed_m_s"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ResultsError("scenario.manipulator", f"summary.json cannot rebuild the geometry ({exc!r})",
                           str(f)) from None
    return doc


def load_steps(out_dir, case: dict) -> dict[str, np.ndarray]:
    """The per-pose columns of one case, as written by the run."""
    f = Path(out_dir) / case.get("steps_csv", f"cases/{case.get('case')}.csv")
    try:
        steps = read_steps_csv(f)
    except (OSError, ValueError, IndexError) as exc:
        raise ResultsError("results", f"cannot read the CSV of case {case.get('case')} ({exc})", str(f)) from None
    missing = [c for c in CSV_COLUMNS if c not in steps]
    if missing:
        raise ResultsError("results", f"{f.name} lacks the columns {', '.join(missing)}", str(f))
    return steps


def geometry_of(scenario: dict) -> Geometry:
    m = scenario["manipulator"]
    return Geometry(float(m["base_side_m"]), float(m["platform_side_m"]),
                    tuple(float(a) for a in m["leg_angles_deg"]))


def _stroke(scenario):
    lo, hi = scenario["manipulator"]["stroke_m"]
    return float(lo), float(hi)


def _pose_inputs(steps, k):
    P = np.array([steps["x_m"][k], steps["y_m"][k]])
    F = np.array([steps["fx_N"][k], steps["fy_N"][k], steps["mz_Nm"][k]])
    rho1 = np.array([steps["rho11_m"][k], steps["rho21_m"][k], steps["rho31_m"][k]])
    return P, float(steps["phi_rad"][k]), rho1, F


def crossing_steps(det_J2) -> np.ndarray:
    """Steps k (between rows k and k+1) where det(J2) changes sign, as results.singularity_crossings counts."""
    s = np.sign(np.asarray(det_J2, float))
    return np.flatnonzero(s[1:] * s[:-1] <= 0)


def _nrows(steps) -> int:
    return len(steps["k"])


# --- figure helpers ------------------------------------------------------------------

def _save(fig: Figure, path: Path, fmt: str) -> Path:
    """Write atomically (temporary file in the same folder, then rename) and close."""
    try:
        with atomic_path(path, f".{fmt}") as tmp:
            fig.savefig(tmp, format=fmt, dpi=DPI)
    finally:
        plt.close(fig)
    return path


def _case_title(case: dict, what: str) -> str:
    fixed = case.get("fixed") or []
    if case.get("manipulator") == RPR:
        kind = "3-RPR"
    else:
        kind = f"{case['method']}, fixed {fixed_tag(fixed)}" + (", guarded" if case.get("singularity_guard") else "")
    return f"{what}: case {case['case']} ({kind})"


def _actuator_label(case, i, j, sym=r"\rho"):
    held = j == 1 and str(i) + "1" in (case.get("fixed") or []) and case.get("manipulator") != RPR
    return f"${sym}_{{{i}{j}}}$" + (" (held)" if held else "")


def _actuators_of(case):
    """(i, j) of the actuators to plot: all six, or the three distal ones of the 3-RPR."""
    return [(i, j) for (i, j) in _ACTUATORS if j == 2 or case.get("manipulator") != RPR]


def _style(i, j):
    return {"color": _LEG_COLOURS[i - 1], "linestyle": "-" if j == 1 else "--", "linewidth": 1.4}


def _mark_crossings(ax, steps, x_of_step):
    """Vertical line at every det(J2) sign change; ``x_of_step(k)`` is the time of step k -> k+1."""
    ks = crossing_steps(steps["det_J2"])
    for n, k in enumerate(ks):
        ax.axvline(x_of_step(k), color="red", linewidth=1.0, linestyle=":", alpha=0.9,
                   label="det(J2) changes sign" if n == 0 else None, gid=f"crossing_{k}")
    return ks


def _finish(ax, fig):
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, ncol=1, fontsize="small")
    fig.tight_layout()


def _step_mid(t):
    return lambda k: 0.5 * (t[k] + t[k + 1])


# --- per-case figures ----------------------------------------------------------------

def forces_figure(steps: dict, case: dict, scenario: dict | None = None) -> Figure:
    """The actuator forces vs time, straight from the CSV (``tau<ij>_N``)."""
    fig, ax = plt.subplots(figsize=(9, 5))
    t = steps["t_s"]
    for i, j in _actuators_of(case):
        col = f"tau{i}{j}_N"
        ax.plot(t, steps[col], label=_actuator_label(case, i, j, r"\tau"), gid=col, **_style(i, j))
    _mark_crossings(ax, steps, _step_mid(t))
    ax.axhline(0.0, color="black", linewidth=0.6)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("actuator force (N)")
    ax.set_title(_case_title(case, "Actuator forces"))
    _finish(ax, fig)
    return fig


def lengths_figure(steps: dict, case: dict, scenario: dict) -> Figure:
    """The actuator lengths vs time (``rho<ij>_m``) and the stroke limits."""
    fig, ax = plt.subplots(figsize=(9, 5))
    t = steps["t_s"]
    for i, j in _actuators_of(case):
        col = f"rho{i}{j}_m"
        ax.plot(t, steps[col], label=_actuator_label(case, i, j), gid=col, **_style(i, j))
    lo, hi = _stroke(scenario)
    for n, v in enumerate((lo, hi)):
        ax.axhline(v, color="black", linewidth=1.2, linestyle="-.", label="stroke limits" if n == 0 else None,
                   gid=f"stroke_{'min' if n == 0 else 'max'}")
    _mark_crossings(ax, steps, _step_mid(t))
    ax.set_ylim(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("actuator length (m)")
    ax.set_title(_case_title(case, "Actuator lengths"))
    _finish(ax, fig)
    return fig


def velocities(steps: dict) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Forward differences ``(rho(k+1) - rho(k)) / (t(k+1) - t(k))`` at the step midpoints (m/s)."""
    t = steps["t_s"]
    dt = np.diff(t)
    return 0.5 * (t[1:] + t[:-1]), {f"rho{i}{j}_m": np.diff(steps[f"rho{i}{j}_m"]) / dt for i, j in _ACTUATORS}


def accelerations(steps: dict) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Differences of the velocities over the step midpoints, at the interior poses (m/s^2)."""
    tm, v = velocities(steps)
    dtm = np.diff(tm)
    return steps["t_s"][1:-1], {c: np.diff(x) / dtm for c, x in v.items()}


def _series_figure(steps: dict, case: dict, times, series: dict, ylabel: str, title: str) -> tuple[Figure, Axes]:
    """The per-actuator curves of a derived series (velocities, accelerations), crossings marked."""
    fig, ax = plt.subplots(figsize=(9, 5))
    for i, j in _actuators_of(case):
        col = f"rho{i}{j}_m"
        ax.plot(times, series[col], label=_actuator_label(case, i, j), gid=col, **_style(i, j))
    _mark_crossings(ax, steps, _step_mid(steps["t_s"]))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(_case_title(case, title))
    return fig, ax


def velocities_figure(steps: dict, case: dict, scenario: dict) -> Figure:
    fig, ax = _series_figure(steps, case, *velocities(steps), r"actuator velocity $\dot\rho$ (m/s)",
                             "Actuator velocities")
    vmax = float(scenario["manipulator"]["max_speed_m_s"])
    for n, s in enumerate((-vmax, vmax)):
        ax.axhline(s, color="black", linewidth=1.2, linestyle="-.", label="speed limits" if n == 0 else None,
                   gid=f"speed_{'min' if n == 0 else 'max'}")
    _finish(ax, fig)
    return fig


def accelerations_figure(steps: dict, case: dict, scenario: dict) -> Figure:
    fig, ax = _series_figure(steps, case, *accelerations(steps), r"actuator acceleration $\ddot\rho$ (m/s$^2$)",
                             "Actuator accelerations")
    ax.axhline(0.0, color="black", linewidth=0.6)
    _finish(ax, fig)
    return fig


# --- workspace (Fig. 3) ------------------------------------------------------------------

def workspace_grid(scenario: dict, phi: float, n: int = 241):
    """3-RPR constant-orientation workspace on an ``n x n`` grid, through the model: (X, Y, margin, det_J2, model).

    ``margin`` is the smallest distance (m) of the three ``rho_i2`` to the ends of the stroke, negative
    outside the stroke: the workspace is ``margin >= 0``."""
    model = Model(geometry_of(scenario), RPR)
    lo, hi = _stroke(scenario)
    g = model.geometry
    reach = hi + g.platform_radius_m
    O = model.O
    x0, x1 = np.max(O[0] - reach), np.min(O[0] + reach)
    y0, y1 = np.max(O[1] - reach), np.min(O[1] + reach)
    pad = 0.05 * max(x1 - x0, y1 - y0)
    xs = np.linspace(min(x0, O[0].min()) - pad, max(x1, O[0].max()) + pad, n)
    ys = np.linspace(min(y0, O[1].min()) - pad, max(y1, O[1].max()) + pad, n)
    X, Y = np.meshgrid(xs, ys)
    P = np.column_stack([X.ravel(), Y.ravel()])
    ev = model.evaluate(P, phi, np.zeros((P.shape[0], 3)), np.zeros((P.shape[0], 3)))
    margin = np.min(np.minimum(ev["rho2"] - lo, hi - ev["rho2"]), axis=1).reshape(X.shape)
    return X, Y, margin, ev["det_J2"].reshape(X.shape), model


def workspace_figure(summary: dict, steps: dict, case_name: str = "") -> Figure:
    scenario = summary["scenario"]
    phi = float(steps["phi_rad"][0])
    X, Y, margin, det, model = workspace_grid(scenario, phi)
    inside = margin >= 0
    fig, ax = plt.subplots(figsize=(7.5, 8), layout="constrained")
    ax.contourf(X, Y, margin, levels=[0.0, max(float(margin.max()), 1e-9)], colors=["#cfe3f5"])
    ax.contour(X, Y, margin, levels=[0.0], colors=["#4a7fb0"], linewidths=1.0)
    det_in = np.where(inside, det, np.nan)
    if np.nanmin(det_in) < 0 < np.nanmax(det_in):
        ax.contour(X, Y, det_in, levels=[0.0], colors=["red"], linewidths=1.2, linestyles="--")
    O = model.O
    tri = np.column_stack([O, O[:, :1]])
    ax.plot(tri[0], tri[1], color="0.35", linewidth=1.2, label="base triangle")
    for i in range(3):
        ax.annotate(f"$O_{i + 1}$", O[:, i], textcoords="offset points", xytext=(6, 6))
    ax.plot(steps["x_m"], steps["y_m"], color="black", linewidth=2.2, gid="trajectory",
            label=f"trajectory ({len(steps['x_m'])} poses)")
    ax.plot(steps["x_m"][:1], steps["y_m"][:1], "o", color="black", markersize=6, label="start")
    # proxies for the filled area and the singularity locus
    ax.fill([], [], color="#cfe3f5", label="3-RPR workspace (all $\\rho_{i2}$ within the stroke)")
    ax.plot([], [], color="red", linestyle="--", label="3-RPR singularity locus (det(J2) = 0)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    lo, hi = _stroke(scenario)
    ax.set_title(f"Constant-orientation workspace of the 3-RPR, $\\varphi$ = {math.degrees(phi):.1f}°\n"
                 f"scenario {scenario.get('name', '')}, stroke [{lo}, {hi}] m"
                 + (f", trajectory of case {case_name}" if case_name else ""))
    ax.grid(True, alpha=0.3)
    fig.legend(loc="outside lower center", ncol=2, fontsize="small")
    return fig


# --- objective landscapes (Figs. 8, 9) --------------------------------------------------

def default_poses(steps: dict) -> list[int]:
    """Pose 0, the middle pose and the pose of the largest force (|tau| over the six actuators)."""
    n = _nrows(steps)
    if n == 0:
        return []
    tau = np.column_stack([steps[f"tau{i}{j}_N"] for i, j in _ACTUATORS])
    kmax = int(np.nanargmax(np.nanmax(np.abs(tau), axis=1)))
    out = []
    for k in (0, (n - 1) // 2, kmax):
        if k not in out:
            out.append(k)
    return out


def _objective_grid(model: Model, steps, k, rho1_grid):
    """tau^T tau (six forces), det(J2) and feasibility of rho2 at pose k, for base lengths ``rho1_grid`` (M, 3)."""
    P, phi, _, F = _pose_inputs(steps, k)
    M = rho1_grid.shape[0]
    ev = model.evaluate(np.tile(P, (M, 1)), phi, rho1_grid, np.tile(F, (M, 1)))
    obj = np.sum(ev["tau1"] ** 2, axis=1) + np.sum(ev["tau2"] ** 2, axis=1)
    return obj, ev["det_J2"], ev["rho2"]


def _csv_objective(steps, k):
    return float(sum(steps[f"tau{i}{j}_N"][k] ** 2 for i, j in _ACTUATORS))


def _marker_label(c, same_method_count):
    lab = c["method"] + (" + guard" if c.get("singularity_guard") else "")
    if same_method_count.get(lab, 0) > 1:
        lab += f" ({c['case']})"
    return lab


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
_MARKER_COLOURS = ("orange", "magenta", "cyan", "white", "lime", "tomato", "gold", "pink")


def landscape_figure(summary: dict, primary: dict, steps_of: dict, poses=None, n1: int = 401,
                     n2: int = 141) -> Figure | None:
    """tau^T tau over the free base lengths of ``primary``'s combination at ``poses``.

    One free length (two held, 1-DOKR): a curve; two free lengths (2-DOKR): contours. The held
    lengths are the primary case's CSV values at that pose. det(J2) = 0 on the same grid is
    drawn (singularity loci) and every case of the same combination found in ``steps_of`` is
    marked at its CSV configuration. Returns None for other DOKR.
    """
    scenario = summary["scenario"]
    fixed = tuple(primary["fixed"])
    free = free_indices(fixed)
    if len(free) not in (1, 2) or primary.get("manipulator") == RPR:
        return None
    steps = steps_of[primary["case"]]
    poses = default_poses(steps) if poses is None else [k for k in poses if 0 <= k < _nrows(steps)]
    if not poses:
        return None
    model = Model(geometry_of(scenario), PRPR)
    lo, hi = _stroke(scenario)
    same = [c for c in summary["cases"] if c.get("manipulator", PRPR) == PRPR and tuple(c["fixed"]) == fixed
            and c["case"] in steps_of]
    same.sort(key=lambda c: c["case"] != primary["case"])  # the primary case first: the largest marker, below
    counts: dict[str, int] = {}
    for c in same:
        lab = c["method"] + (" + guard" if c.get("singularity_guard") else "")
        counts[lab] = counts.get(lab, 0) + 1
    names = [f"$\\rho_{{{i + 1}1}}$" for i in range(3)]
    npan = len(poses)
    if len(free) == 1:
        fig, axes = plt.subplots(1, npan, figsize=(5.0 * npan + 0.6, 5.4), squeeze=False, layout="constrained")
    else:
        fig, axes = plt.subplots(1, npan, figsize=(5.0 * npan + 1.4, 6.0), squeeze=False, layout="constrained")
    axes = axes[0]
    cs_last = None
    grids = []
    for k in poses:
        base = np.array([steps[f"rho{i + 1}1_m"][k] for i in range(3)])
        if len(free) == 1:
            g = np.linspace(lo, hi, n1)
            R = np.tile(base, (n1, 1))
            R[:, free[0]] = g
            obj, det, rho2 = _objective_grid(model, steps, k, R)
            grids.append((k, base, g, None, obj, det, rho2))
        else:
            g = np.linspace(lo, hi, n2)
            A, B = np.meshgrid(g, g)  # A: first free length (x), B: second (y)
            R = np.tile(base, (A.size, 1))
            R[:, free[0]] = A.ravel()
            R[:, free[1]] = B.ravel()
            obj, det, rho2 = _objective_grid(model, steps, k, R)
            grids.append((k, base, A, B, obj.reshape(A.shape), det.reshape(A.shape), rho2))
    finite = np.concatenate([gr[4][np.isfinite(gr[4])].ravel() for gr in grids])
    vmin = float(np.log10(max(finite.min(), 1e-9))) if finite.size else 0.0
    vmax = vmin + 3.0
    for ax, (k, base, A, B, obj, det, rho2) in zip(axes, grids):
        held_txt = ", ".join(f"{names[i]} = {base[i]:.3f} m" for i in range(3) if i not in free)
        bad2 = ~np.all((rho2 >= lo - 1e-9) & (rho2 <= hi + 1e-9), axis=1)
        if B is None:
            ax.semilogy(A, obj, color="tab:blue", linewidth=1.5, label=r"$\tau^T\tau$", gid=f"objective_k{k}")
            s = np.sign(det)
            zs = np.flatnonzero(s[1:] * s[:-1] <= 0)
            for n, z in enumerate(zs):
                # zero of det(J2) by linear interpolation on the grid
                x = A[z] - det[z] * (A[z + 1] - A[z]) / (det[z + 1] - det[z]) if det[z + 1] != det[z] else A[z]
                ax.axvline(x, color="red", linestyle="--", linewidth=1.2,
                           label="singularity (det(J2) = 0)" if n == 0 else None, gid=f"singular_k{k}_{n}")
            if bad2.any():
                ax.fill_between(A, 0, 1, where=bad2, transform=ax.get_xaxis_transform(), color="grey",
                                alpha=0.25, label=r"a $\rho_{i2}$ outside the stroke", step="mid")
            ax.set_xlabel(f"free base length {names[free[0]]} (m)")
            ax.set_ylabel(r"objective $\tau^T\tau$ (N$^2$)")
            top = 10 ** (np.log10(max(np.nanmin(obj), 1e-9)) + 4)
            ax.set_ylim(top=min(top, np.nanmax(obj) * 2))
        else:
            L = np.log10(np.clip(obj, 1e-9, None))
            levels = np.linspace(vmin, vmax, 25)
            cs_last = ax.contourf(A, B, np.clip(L, vmin, vmax), levels=levels, cmap="viridis", extend="max")
            ax.contour(A, B, L, levels=levels[::4], colors="white", linewidths=0.4, alpha=0.6)
            if np.nanmin(det) < 0 < np.nanmax(det):
                ax.contour(A, B, det, levels=[0.0], colors="red", linewidths=1.6, linestyles="--")
                ax.plot([], [], color="red", linestyle="--", label="singularity locus (det(J2) = 0)")
            badg = bad2.reshape(A.shape)
            if badg.any():
                ax.contourf(A, B, badg.astype(float), levels=[0.5, 1.5], colors="none", hatches=["//"])
                ax.fill([], [], facecolor="none", hatch="//", edgecolor="black",
                        label=r"a $\rho_{i2}$ outside the stroke")
            ax.set_xlabel(f"free base length {names[free[0]]} (m)")
            ax.set_ylabel(f"free base length {names[free[1]]} (m)")
            ax.set_aspect("equal")
        for m, c in enumerate(same):
            cst = steps_of[c["case"]]
            if k >= _nrows(cst):
                continue
            r = np.array([cst[f"rho{i + 1}1_m"][k] for i in range(3)])
            lab = _marker_label(c, counts)
            if not np.allclose(r[[i for i in range(3) if i not in free]],
                               base[[i for i in range(3) if i not in free]], atol=1e-9):
                lab += " (other held lengths)"
            kw = dict(marker=_MARKERS[m % len(_MARKERS)], markersize=13 if m == 0 else 8, markeredgecolor="black",
                      linestyle="none", label=lab, gid=f"case_{c['case']}_k{k}", clip_on=False, zorder=6 + m)
            colour = _MARKER_COLOURS[m % len(_MARKER_COLOURS)]
            if B is None:
                ax.plot([r[free[0]]], [_csv_objective(cst, k)], color=colour, **kw)
            else:
                ax.plot([r[free[0]]], [r[free[1]]], color=colour, **kw)
        ax.set_title(f"pose k = {k} (t = {steps['t_s'][k]:.2f} s)\n{held_txt}", fontsize="medium", pad=10)
        ax.grid(True, alpha=0.3)
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(labels)), fontsize="small")
    if cs_last is not None:
        cb = fig.colorbar(cs_last, ax=list(axes), shrink=0.9, pad=0.02)
        cb.set_ticks(np.arange(math.ceil(vmin * 2) / 2, vmax + 1e-9, 0.5))
        cb.set_label(r"$\log_{10}(\tau^T\tau$ / N$^2)$")
    sep = ": " if npan > 1 else "\n"
    fig.suptitle(f"Objective $\\tau^T\\tau$ (all six forces) with {fixed_tag(fixed)} held ({len(free)}-DOKR)"
                 f"{sep}case {primary['case']}")
    return fig


# --- comparison with Table 1 ------------------------------------------------------------

#: Bar series in a fixed order, which gives each its colour.
SERIES_ORDER = ("evaluate (3-RPR)", "evaluate", "ppmp-initial-pose", "ppmp", "ppmp, given start", "global",
                "ppmp-initial-pose + guard", "ppmp + guard", "ppmp, given start + guard", "evaluate + guard")


def _series(c) -> str:
    """Bar series of a case: its method, and how it was started."""
    if c.get("manipulator") == RPR:
        return "evaluate (3-RPR)"
    s = c["method"]
    if c["method"] in ("ppmp",) and c.get("initial") == "given":
        s += ", given start"
    if c.get("singularity_guard"):
        s += " + guard"
    return s


def comparison_figure(summary: dict) -> Figure:
    """Max force and energy per combination and method (bars, from summary.json), the paper's Table 1 as markers.

    A bar far above the others (more than 3 times the median) is cut at the top of the axes and
    labelled with its value.
    """
    cases = summary["cases"]
    groups = [fixed_tag(f) for f in DOKR_COMBINATIONS] + ["3-RPR"]

    def group_of(c):
        return "3-RPR" if c.get("manipulator") == RPR else fixed_tag(tuple(c["fixed"]))

    series = []
    for c in cases:
        if _series(c) not in series:
            series.append(_series(c))
    # one colour per series whatever the scenario runs, so that figures of two runs compare
    colours = {s: plt.cm.tab10(SERIES_ORDER.index(s) % 10 if s in SERIES_ORDER else (len(SERIES_ORDER) + n) % 10)
               for n, s in enumerate(series)}
    differs = differences_from_seed(summary["scenario"])
    paper_rows: dict[str, list] = {}
    for label, fixed, _start, pN, _red, pJ in ([] if differs else TABLE1):  # the paper's values: its case study only
        g = "3-RPR" if fixed is None else fixed_tag(fixed)
        paper_rows.setdefault(g, []).append(("[16]" if label.startswith("Original") else "paper", pN, pJ))
    used = sorted({group_of(c) for c in cases} | set(paper_rows), key=groups.index)
    fig, axes = plt.subplots(1, 2, figsize=(15, 6.4), layout="constrained")
    for ax, key, unit, title in ((axes[0], "max_force_N", "max force (N)", "Max force"),
                                 (axes[1], "energy_J", "energy (J)", "Energy")):
        shown, vals, bars = set(), [], []
        for x, g in enumerate(used):
            here = sorted((c for c in cases if group_of(c) == g), key=lambda c: series.index(_series(c)))
            width = 0.8 / max(len(here), 1)
            for n, c in enumerate(here):
                v, s = c.get(key), _series(c)
                xpos = x - 0.4 + width * (n + 0.5)
                if v is None:  # not computable: a red cross on the axis
                    ax.plot([xpos], [0], marker="x", color="red", linestyle="none", clip_on=False)
                    continue
                vals.append(v)
                bars.append((xpos, v))
                ax.bar(xpos, v, width=width * 0.9, color=colours[s], edgecolor="black", linewidth=0.5,
                       label=s if s not in shown else None, gid=f"bar_{key}_{c['case']}")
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
        if vals:
            med = float(np.median(vals))
            normal = [v for v in vals if v <= 3 * med]
            if len(normal) < len(vals) and normal:
                top = 1.2 * max(normal)
                ax.set_ylim(0, top)
                for xpos, v in bars:
                    if v > top:
                        ax.text(xpos, 0.98 * top, f"{v:.0f}", rotation=90, ha="center", va="top",
                                fontsize="small", bbox=dict(facecolor="white", edgecolor="none", alpha=0.8))
        ax.set_xticks(range(len(used)))
        ax.set_xticklabels([g if g == "3-RPR" else f"fixed\n{g}" for g in used], fontsize="small")
        ax.set_xlabel("held base actuators")
        ax.set_ylabel(unit)
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_title(f"{title} per combination and method")
    if "3-RPR" in paper_rows:
        axes[1].set_title("Energy per combination and method\n(3-RPR: the paper's 666 J repeats its force, a misprint)")
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(4, max(len(labels), 1)), fontsize="small")
    name = summary['scenario'].get('name', '')
    if differs:
        fig.suptitle(f"Scenario {name}: every case (not the paper's case study, it differs in "
                     f"{', '.join(differs[:3])}{', ...' if len(differs) > 3 else ''}: no Table 1 markers)")
    else:
        fig.suptitle(f"Scenario {name}: every case beside the paper's Table 1 (the seed case study)")
    return fig


# --- the manipulator drawn ----------------------------------------------------------------

def manipulator_geometry(model: Model, steps: dict, ks) -> dict:
    """A_i, B_i (n, 2, 3) at poses ``ks`` through the model, from the CSV's poses and base lengths."""
    ks = np.asarray(ks, int)
    P = np.column_stack([steps["x_m"][ks], steps["y_m"][ks]])
    rho1 = np.column_stack([steps[f"rho{i}1_m"][ks] for i in (1, 2, 3)])
    F = np.column_stack([steps["fx_N"][ks], steps["fy_N"][ks], steps["mz_Nm"][ks]])
    ev = model.evaluate(P, steps["phi_rad"][ks], rho1, F)
    return {"A": ev["A"], "B": ev["B"], "P": P, "F": F}


def _draw_static(ax, model: Model, scenario, steps):
    lo, hi = _stroke(scenario)
    O = model.O
    tri = np.column_stack([O, O[:, :1]])
    ax.plot(tri[0], tri[1], color="0.3", linewidth=1.0)
    if model.redundant:
        for i in range(3):
            rail = O[:, i:i + 1] + model.n1[:, i:i + 1] * np.array([[lo, hi]])
            ax.plot(rail[0], rail[1], color="0.55", linewidth=5, solid_capstyle="butt", alpha=0.6,
                    label="base prismatic strokes" if i == 0 else None)
    ax.plot(O[0], O[1], "s", color="black", markersize=5, label="$O_i$")
    ax.plot(steps["x_m"], steps["y_m"], color="0.35", linewidth=1.2, linestyle=":", label="trajectory of P")
    # the base, the platform anywhere on the trajectory, and room for the force arrows
    R, r = model.geometry.base_radius_m, model.geometry.platform_radius_m
    xs = np.concatenate([O[0], steps["x_m"] - r, steps["x_m"] + r])
    ys = np.concatenate([O[1], steps["y_m"] - r, steps["y_m"] + r])
    pad = 0.12 * R
    ax.set_xlim(np.nanmin(xs) - pad, np.nanmax(xs) + pad)
    ax.set_ylim(np.nanmin(ys) - pad, np.nanmax(ys) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.25)


def _draw_pose(ax, geo, n, force_scale, artists=None):
    """Legs, base joints, platform and the applied force of pose n of ``geo``; reuse ``artists`` if given."""
    A, B, P, F = geo["A"][n], geo["B"][n], geo["P"][n], geo["F"][n]
    plat = np.column_stack([B, B[:, :1]])
    if artists is None:
        legs = [ax.plot([A[0, i], B[0, i]], [A[1, i], B[1, i]], color=_LEG_COLOURS[i], linewidth=2.2,
                        label=f"leg {i + 1}: $A_{i + 1}B_{i + 1}$")[0] for i in range(3)]
        joints = ax.plot(A[0], A[1], "o", color="black", markerfacecolor="white", markersize=7,
                         label="base joints $A_i$")[0]
        platform = ax.fill(plat[0], plat[1], facecolor="#f4c27a", edgecolor="black", linewidth=1.2,
                           label="platform $B_1B_2B_3$")[0]
        centre = ax.plot([P[0]], [P[1]], "k+", markersize=8)[0]
        arrow = ax.quiver([P[0]], [P[1]], [F[0]], [F[1]], angles="xy", scale_units="xy", scale=force_scale,
                          color="crimson", width=0.006, label="applied force")
        return {"legs": legs, "joints": joints, "platform": platform, "centre": centre, "arrow": arrow}
    for i, line in enumerate(artists["legs"]):
        line.set_data([A[0, i], B[0, i]], [A[1, i], B[1, i]])
    artists["joints"].set_data(A[0], A[1])
    artists["platform"].set_xy(plat.T)
    artists["centre"].set_data([P[0]], [P[1]])
    artists["arrow"].set_offsets([P])
    artists["arrow"].set_UVC([F[0]], [F[1]])
    return artists


def _force_scale(model, steps):
    """N per metre for the force arrows: the largest force drawn 0.25 base radius long."""
    fmax = float(np.nanmax(np.hypot(steps["fx_N"], steps["fy_N"]))) if _nrows(steps) else 1.0
    return max(fmax, 1e-9) / (0.25 * model.geometry.base_radius_m)


def manipulator_poses(steps: dict, count: int = 4) -> list[int]:
    n = _nrows(steps)
    return sorted(set(int(round(x)) for x in np.linspace(0, n - 1, min(count, n))))


def manipulator_figure(summary: dict, case: dict, steps: dict, poses=None) -> Figure:
    """The manipulator at a few poses of a case (base, rails, A_i, legs A_iB_i, platform)."""
    scenario = summary["scenario"]
    model = Model(geometry_of(scenario), case.get("manipulator", PRPR))
    ks = manipulator_poses(steps) if poses is None else list(poses)
    geo = manipulator_geometry(model, steps, ks)
    ncol = min(len(ks), 2)
    nrow = math.ceil(len(ks) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.4 * ncol + 2.2, 5.0 * nrow), squeeze=False)
    scale = _force_scale(model, steps)
    for ax in axes.ravel()[len(ks):]:
        ax.set_visible(False)
    for n, (ax, k) in enumerate(zip(axes.ravel(), ks)):
        _draw_static(ax, model, scenario, steps)
        _draw_pose(ax, geo, n, scale)
        ax.set_title(f"pose k = {k}, t = {steps['t_s'][k]:.2f} s", fontsize="medium")
    axes.ravel()[ncol - 1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small", borderaxespad=0)
    fig.suptitle(_case_title(case, "Manipulator"))
    fig.tight_layout()
    return fig


def animate_case(summary: dict, case: dict, steps: dict, path: Path, max_frames: int = MAX_FRAMES) -> Path:
    """``<case>.gif``: the manipulator following the trajectory, at most ``max_frames`` frames."""
    scenario = summary["scenario"]
    model = Model(geometry_of(scenario), case.get("manipulator", PRPR))
    n = _nrows(steps)
    ks = np.unique(np.round(np.linspace(0, n - 1, min(max_frames, n))).astype(int))
    geo = manipulator_geometry(model, steps, ks)
    tau = np.column_stack([steps[f"tau{i}{j}_N"] for i, j in _ACTUATORS])
    size = (6.4, 6.0)
    # The static part (base, rails, trajectory, axes, title, legend) is drawn once into an image; each
    # frame then draws only that image and the moving parts on a bare axes over the same box.
    bg_fig, bg_ax = plt.subplots(figsize=size, dpi=GIF_DPI)
    _draw_static(bg_ax, model, scenario, steps)
    proxies = _draw_pose(bg_ax, geo, 0, 1.0)  # for the legend, removed below
    bg_ax.set_title(_case_title(case, "Manipulator"), fontsize="medium")
    handles, labels = bg_ax.get_legend_handles_labels()
    bg_fig.legend(handles, labels, loc="lower center", ncol=3, fontsize="small", frameon=False)
    bg_fig.tight_layout(rect=(0, 0.15, 1, 1))
    for a in [*proxies["legs"], proxies["joints"], proxies["platform"], proxies["centre"], proxies["arrow"]]:
        a.remove()
    bg_fig.canvas.draw()
    background = np.asarray(bg_fig.canvas.buffer_rgba()).copy()
    box, xlim, ylim = bg_ax.get_position(original=False), bg_ax.get_xlim(), bg_ax.get_ylim()
    plt.close(bg_fig)

    fig = plt.figure(figsize=size, dpi=GIF_DPI)
    fig.figimage(background, 0, 0, origin="upper", zorder=-1)
    ax = fig.add_axes(box.bounds)
    ax.set_xlim(xlim)
    ax.set_ylim(ylim)
    ax.set_axis_off()
    art = _draw_pose(ax, geo, 0, _force_scale(model, steps))
    text = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top",
                   bbox=dict(facecolor="white", alpha=0.85, edgecolor="none"))
    moving = [*art["legs"], art["joints"], art["platform"], art["centre"], art["arrow"], text]

    def update(m):
        _draw_pose(ax, geo, m, None, art)
        k = ks[m]
        text.set_text(f"pose k = {k}, t = {steps['t_s'][k]:.2f} s\nmax |force| = {np.nanmax(np.abs(tau[k])):.1f} N")
        return moving

    try:
        # PillowWriter driven directly: one draw per frame (Animation.save draws each frame twice)
        writer = animation.PillowWriter(fps=12)
        with atomic_path(path, ".gif") as tmp, writer.saving(fig, tmp, GIF_DPI):
            for m in range(len(ks)):
                update(m)
                writer.grab_frame()
    finally:
        plt.close(fig)
    return path


# --- everything -------------------------------------------------------------------------

def _showcase(cases: list[dict]) -> dict | None:
    """The case drawn and animated by default: the first optimised 3-PRPR case that succeeded."""
    for want in (lambda c: c["method"] != "evaluate" and c.get("status") == "ok",
                 lambda c: c.get("manipulator") == PRPR,
                 lambda c: True):
        for c in cases:
            if want(c):
                return c
    return None


def _primary(cases: list[dict]) -> dict:
    """The case whose held lengths and poses a landscape uses: ppmp first, unguarded, optimised start first."""
    rank = {"ppmp": 0, "global": 1, "ppmp-initial-pose": 2}
    return min(cases, key=lambda c: (rank.get(c["method"], 9), bool(c.get("singularity_guard")),
                                     c.get("initial") != "optimise"))


def plot_results(out_dir, fmt: str = "png", cases=None, animate=None, landscape_poses=None) -> list[Path]:
    """Draw every figure of the results folder ``out_dir`` into ``out_dir/figures``; return the files written.

    ``cases``: case ids to draw per-case figures for (default: every case). ``animate``: case ids to
    animate (default: the first optimised case among those drawn). ``landscape_poses``: poses of the
    landscape figures (default: 0, the middle pose and the pose of the largest force).
    """
    if fmt not in FORMATS:
        raise ResultsError("--format", f"must be one of {', '.join(FORMATS)}", fmt)
    out = Path(out_dir)
    summary = load_summary(out)
    scenario = summary["scenario"]
    all_cases = summary["cases"]
    ids = [c["case"] for c in all_cases]
    if cases is None:
        chosen = list(all_cases)
    else:
        unknown = [c for c in cases if c not in ids]
        if unknown:
            raise ResultsError("--cases", f"no such case in {out / 'summary.json'}", unknown[0])
        chosen = [c for c in all_cases if c["case"] in cases]
    chosen = [c for c in chosen if c.get("steps_csv", None) != ""]  # an interrupted case has no CSV
    steps_of = {c["case"]: load_steps(out, c) for c in chosen}
    fig_dir = out / "figures"
    written: list[Path] = []

    def save(fig, name):
        if fig is not None:
            written.append(_save(fig, fig_dir / f"{name}.{fmt}", fmt))

    # workspace with the trajectory of the longest case
    with_rows = [c for c in chosen if _nrows(steps_of[c["case"]]) > 0]
    if with_rows:
        longest = max(with_rows, key=lambda c: _nrows(steps_of[c["case"]]))
        save(workspace_figure(summary, steps_of[longest["case"]], longest["case"]), "workspace")
    for c in with_rows:
        st = steps_of[c["case"]]
        save(forces_figure(st, c, scenario), f"{c['case']}_forces")
        save(lengths_figure(st, c, scenario), f"{c['case']}_lengths")
        if _nrows(st) >= 2:
            save(velocities_figure(st, c, scenario), f"{c['case']}_velocities")
        if _nrows(st) >= 3:
            save(accelerations_figure(st, c, scenario), f"{c['case']}_accelerations")
    # landscapes: one figure per 1- or 2-DOKR combination that has a case
    combos = []
    for c in with_rows:
        f = tuple(c["fixed"])
        if c.get("manipulator", PRPR) == PRPR and len(free_indices(f)) in (1, 2) and f not in combos:
            combos.append(f)
    for f in combos:
        group = [c for c in with_rows if c.get("manipulator", PRPR) == PRPR and tuple(c["fixed"]) == f]
        rows_of = {c["case"]: steps_of[c["case"]] for c in group}
        save(landscape_figure(summary, _primary(group), rows_of, poses=landscape_poses),
             f"landscape_fixed-{fixed_tag(f)}")
    save(comparison_figure(summary), "comparison")
    show = _showcase(with_rows)
    if show is not None:
        save(manipulator_figure(summary, show, steps_of[show["case"]]), "manipulator")
    to_animate = ([show["case"]] if show is not None else []) if animate is None else list(animate)
    for cid in to_animate:
        c = next((c for c in with_rows if c["case"] == cid), None)
        if c is None:
            raise ResultsError("animate", "no such case with poses among those drawn", cid)
        written.append(animate_case(summary, c, steps_of[cid], fig_dir / f"{cid}.gif"))
    return written


__all__ = [
    "plot_results", "load_summary", "load_steps", "geometry_of", "forces_figure", "lengths_figure",
    "velocities_figure", "accelerations_figure", "velocities", "accelerations", "workspace_figure",
    "workspace_grid", "landscape_figure", "comparison_figure", "manipulator_figure", "animate_case",
    "default_poses", "crossing_steps", "ResultsError", "FORMATS", "MAX_FRAMES",
]
