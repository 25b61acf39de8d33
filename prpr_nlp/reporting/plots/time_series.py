"""Per-case figures against time (the paper's Figs. 4 to 7): forces, lengths,
velocities and accelerations, each with its limits, every singularity crossing,
and the pose index as a second axis.

Every function takes a :class:`~prpr_nlp.evaluation.case_result.CaseResult` (from a
run in memory or from :func:`prpr_nlp.load_results`) and an optional axes, and
returns the Figure. The plotted series are the CSV columns; velocities and
accelerations are their finite differences over ``t_s``.
"""

from __future__ import annotations

import numpy as np

from ...evaluation.metrics import actuator_arrays
from ...io.folder import stroke_of
from .common import (
    ACTUATORS,
    actuator_label,
    actuators_of,
    finish,
    mark_crossings,
    new_axes,
    pose_axis,
    step_mid,
    style,
    title,
)

#: From this force on, a between-pose figure is a singularity crossed: drawn as an unbounded spike.
UNBOUNDED_N = 1e6


def forces_figure(case, ax=None):
    """The actuator forces against time (``tau<ij>_N``), with the case's max force (Table 1's
    metric) and the peak between poses; a crossed singularity shows as the unbounded spike it is."""
    fig, ax = new_axes(ax)
    steps = case.steps
    t = steps["t_s"]
    for i, j in actuators_of(case):
        col = f"tau{i}{j}_N"
        ax.plot(t, steps[col], label=actuator_label(case, i, j, r"\tau"), gid=col, **style(i, j))
    ks = mark_crossings(ax, steps, step_mid(t))
    ax.axhline(0.0, color="black", linewidth=0.6)
    _, tau = actuator_arrays(steps)
    if tau.size:
        k, j = np.unravel_index(int(np.nanargmax(np.abs(tau))), tau.shape)
        fmax = abs(float(tau[k, j]))
        ax.plot([t[k]], [tau[k, j]], marker="o", markersize=9, markerfacecolor="none", markeredgecolor="black",
                linestyle="none", label=f"max force {fmax:.1f} N (pose {int(steps['k'][k])})", gid="max_force")
        between = case.max_force_between_steps_N
        if between is not None and between < UNBOUNDED_N and between > fmax * (1 + 1e-9):
            for sgn in (-1, 1):
                ax.axhline(sgn * between, color="0.3", linestyle=":", linewidth=1.0,
                           label=f"peak between poses {between:.1f} N" if sgn > 0 else None,
                           gid="between_max" if sgn > 0 else "between_min")
        elif between is not None and between >= UNBOUNDED_N and len(ks):
            top = 3 * fmax
            for n, kk in enumerate(ks):
                ax.annotate("", xy=(step_mid(t)(kk), top), xytext=(step_mid(t)(kk), 0),
                            arrowprops=dict(arrowstyle="-|>", color="red", linewidth=1.6), gid=f"spike_{kk}")
            ax.plot([], [], color="red", label=f"unbounded between poses ({between:.1e} N)")
            ax.set_ylim(-top * 1.05, top * 1.05)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("actuator force (N)")
    ax.set_title(title(case, "Actuator forces"))
    pose_axis(ax, steps)
    finish(ax, fig)
    return fig


def lengths_figure(case, ax=None):
    """The actuator lengths against time (``rho<ij>_m``) and the stroke limits."""
    fig, ax = new_axes(ax)
    steps = case.steps
    t = steps["t_s"]
    for i, j in actuators_of(case):
        col = f"rho{i}{j}_m"
        ax.plot(t, steps[col], label=actuator_label(case, i, j), gid=col, **style(i, j))
    lo, hi = stroke_of(case.scenario)
    for n, v in enumerate((lo, hi)):
        ax.axhline(v, color="black", linewidth=1.2, linestyle="-.", label="stroke limits" if n == 0 else None,
                   gid=f"stroke_{'min' if n == 0 else 'max'}")
    mark_crossings(ax, steps, step_mid(t))
    ax.set_ylim(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("actuator length (m)")
    ax.set_title(title(case, "Actuator lengths"))
    pose_axis(ax, steps)
    finish(ax, fig)
    return fig


def velocities(steps: dict) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Forward differences ``(rho(k+1) - rho(k)) / (t(k+1) - t(k))`` at the step midpoints (m/s)."""
    t = steps["t_s"]
    dt = np.diff(t)
    return 0.5 * (t[1:] + t[:-1]), {f"rho{i}{j}_m": np.diff(steps[f"rho{i}{j}_m"]) / dt for i, j in ACTUATORS}


def accelerations(steps: dict) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Differences of the velocities over the step midpoints, at the interior poses (m/s^2)."""
    tm, v = velocities(steps)
    dtm = np.diff(tm)
    return steps["t_s"][1:-1], {c: np.diff(x) / dtm for c, x in v.items()}


def _series_figure(case, ax, times, series: dict, ylabel: str, what: str):
    """The per-actuator curves of a derived series (velocities, accelerations), crossings marked."""
    fig, ax = new_axes(ax)
    for i, j in actuators_of(case):
        col = f"rho{i}{j}_m"
        ax.plot(times, series[col], label=actuator_label(case, i, j), gid=col, **style(i, j))
    mark_crossings(ax, case.steps, step_mid(case.steps["t_s"]))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title(case, what))
    pose_axis(ax, case.steps)
    return fig, ax


def velocities_figure(case, ax=None):
    """The actuator velocities (finite differences) and the speed limits."""
    fig, ax = _series_figure(case, ax, *velocities(case.steps), r"actuator velocity $\dot\rho$ (m/s)",
                             "Actuator velocities")
    vmax = float(case.scenario["manipulator"]["max_speed_m_s"])
    for n, s in enumerate((-vmax, vmax)):
        ax.axhline(s, color="black", linewidth=1.2, linestyle="-.", label="speed limits" if n == 0 else None,
                   gid=f"speed_{'min' if n == 0 else 'max'}")
    finish(ax, fig)
    return fig


def accelerations_figure(case, ax=None):
    """The actuator accelerations (second differences)."""
    fig, ax = _series_figure(case, ax, *accelerations(case.steps), r"actuator acceleration $\ddot\rho$ (m/s$^2$)",
                             "Actuator accelerations")
    ax.axhline(0.0, color="black", linewidth=0.6)
    finish(ax, fig)
    return fig
