"""The constant-orientation workspace of the 3-RPR with the trajectory (the paper's Fig. 3)."""

from __future__ import annotations

import math

from matplotlib.figure import Figure
import matplotlib.pyplot as plt
import numpy as np

from ...io.folder import geometry_of, stroke_of
from ...model import RPR, Model


def workspace_grid(scenario: dict, phi: float, n: int = 241):
    """3-RPR constant-orientation workspace on an ``n x n`` grid, through the model: (X, Y, margin, det_J2, model).

    ``margin`` is the smallest distance (m) of the three ``rho_i2`` to the ends of the stroke, negative
    outside the stroke: the workspace is ``margin >= 0``."""
    model = Model.of(geometry_of(scenario), RPR)
    lo, hi = stroke_of(scenario)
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


def workspace_figure(run, case=None) -> Figure:
    """The 3-RPR's constant-orientation workspace (Fig. 3) with the trajectory of ``case``
    (default: the run's case with the most poses)."""
    scenario = run.scenario
    if case is None:
        case = max(run.cases, key=lambda c: c.n_poses)
    steps, case_name = case.steps, case.case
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
    lo, hi = stroke_of(scenario)
    ax.set_title(f"Constant-orientation workspace of the 3-RPR, $\\varphi$ = {math.degrees(phi):.1f}°\n"
                 f"scenario {scenario.get('name', '')}, stroke [{lo}, {hi}] m"
                 + (f", trajectory of case {case_name}" if case_name else ""))
    ax.grid(True, alpha=0.3)
    fig.legend(loc="outside lower center", ncol=2, fontsize="small")
    return fig
