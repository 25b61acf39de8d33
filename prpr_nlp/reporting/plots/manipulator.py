"""The manipulator drawn: at a few poses of a case, and as a GIF along the trajectory.
Every joint position comes from the model at the CSV's poses and base lengths."""

from __future__ import annotations

import math
from pathlib import Path

from matplotlib import animation
from matplotlib.figure import Figure
import matplotlib.pyplot as plt
import numpy as np

from ...io.files import atomic_path
from ...io.folder import geometry_of, stroke_of
from ...model import Model
from .common import ACTUATORS, LEG_COLOURS, describe, nrows, title

#: Frames of an animation at most.
MAX_FRAMES = 60
GIF_DPI = 90


def manipulator_geometry(model: Model, steps: dict, ks) -> dict:
    """A_i, B_i (n, 2, 3) at poses ``ks`` through the model, from the CSV's poses and base lengths."""
    ks = np.asarray(ks, int)
    P = np.column_stack([steps["x_m"][ks], steps["y_m"][ks]])
    rho1 = np.column_stack([steps[f"rho{i}1_m"][ks] for i in (1, 2, 3)])
    F = np.column_stack([steps["fx_N"][ks], steps["fy_N"][ks], steps["mz_Nm"][ks]])
    ev = model.evaluate(P, steps["phi_rad"][ks], rho1, F)
    return {"A": ev["A"], "B": ev["B"], "P": P, "F": F}


def _draw_static(ax, model: Model, scenario, steps):
    lo, hi = stroke_of(scenario)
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
        legs = [ax.plot([A[0, i], B[0, i]], [A[1, i], B[1, i]], color=LEG_COLOURS[i], linewidth=2.2,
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
    fmax = float(np.nanmax(np.hypot(steps["fx_N"], steps["fy_N"]))) if nrows(steps) else 1.0
    return max(fmax, 1e-9) / (0.25 * model.geometry.base_radius_m)


def manipulator_poses(steps: dict, count: int = 4) -> list[int]:
    n = nrows(steps)
    return sorted(set(int(round(x)) for x in np.linspace(0, n - 1, min(count, n))))


def manipulator_figure(case, poses=None, ax=None) -> Figure:
    """The manipulator at a few poses of a case (base, rails, A_i, legs A_iB_i, platform,
    applied force); into ``ax`` (one pose, the first of ``poses``) if given."""
    scenario, steps = case.scenario, case.steps
    model = Model.of(geometry_of(scenario), case.manipulator)
    ks = manipulator_poses(steps) if poses is None else list(poses)
    if ax is not None:
        ks = ks[:1]
    geo = manipulator_geometry(model, steps, ks)
    if ax is not None:
        _draw_static(ax, model, scenario, steps)
        _draw_pose(ax, geo, 0, _force_scale(model, steps))
        ax.set_title(f"{describe(case)}: pose k = {ks[0]}, t = {steps['t_s'][ks[0]]:.2f} s", fontsize="medium")
        return ax.figure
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
    fig.suptitle(title(case, "Manipulator"))
    fig.tight_layout()
    return fig


def animate_case(case, path: Path, max_frames: int = MAX_FRAMES) -> Path:
    """``<case>.gif``: the manipulator following the trajectory, at most ``max_frames`` frames."""
    scenario, steps = case.scenario, case.steps
    model = Model.of(geometry_of(scenario), case.manipulator)
    n = nrows(steps)
    ks = np.unique(np.round(np.linspace(0, n - 1, min(max_frames, n))).astype(int))
    geo = manipulator_geometry(model, steps, ks)
    tau = np.column_stack([steps[f"tau{i}{j}_N"] for i, j in ACTUATORS])
    size = (6.4, 6.0)
    # The static part (base, rails, trajectory, axes, title, legend) is drawn once into an image; each
    # frame then draws only that image and the moving parts on a bare axes over the same box.
    bg_fig, bg_ax = plt.subplots(figsize=size, dpi=GIF_DPI)
    _draw_static(bg_ax, model, scenario, steps)
    proxies = _draw_pose(bg_ax, geo, 0, 1.0)  # for the legend, removed below
    bg_ax.set_title(title(case, "Manipulator"), fontsize="medium")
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
