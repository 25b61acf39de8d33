"""Objective landscapes (the paper's Figs. 8 and 9): ``tau^T tau`` against the free base
length(s) of a 1- or 2-DOKR combination at chosen poses, with the singularity loci,
the stroke-infeasible region shaded and every case of that combination marked."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np

from ...io.folder import geometry_of, stroke_of
from ...model import PRPR, Model
from ...model.combinations import fixed_tag, free_indices
from .common import ACTUATORS, describe, figure_legend, nrows, pose_inputs

_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
_MARKER_COLOURS = ("orange", "magenta", "cyan", "white", "lime", "tomato", "gold", "pink")
_NAMES = [f"$\\rho_{{{i + 1}1}}$" for i in range(3)]


def default_poses(steps: dict) -> list[int]:
    """Pose 0, the middle pose and the pose of the largest force (|tau| over the six actuators)."""
    n = nrows(steps)
    if n == 0:
        return []
    tau = np.column_stack([steps[f"tau{i}{j}_N"] for i, j in ACTUATORS])
    kmax = int(np.nanargmax(np.nanmax(np.abs(tau), axis=1)))
    out = []
    for k in (0, (n - 1) // 2, kmax):
        if k not in out:
            out.append(k)
    return out


def primary_case(cases):
    """The case whose held lengths and poses a landscape uses: ppmp first, unguarded, optimised start first."""
    rank = {"ppmp": 0, "global": 1, "ppmp-initial-pose": 2}
    return min(cases, key=lambda c: (rank.get(c.method, 9), bool(c.singularity_guard), c.initial != "optimise"))


def _objective_grid(model: Model, steps, k, rho1_grid):
    """tau^T tau (six forces), det(J2) and the distal lengths at pose k, for base lengths ``rho1_grid`` (M, 3)."""
    P, phi, _, F = pose_inputs(steps, k)
    M = rho1_grid.shape[0]
    ev = model.evaluate(np.tile(P, (M, 1)), phi, rho1_grid, np.tile(F, (M, 1)))
    obj = np.sum(ev["tau1"] ** 2, axis=1) + np.sum(ev["tau2"] ** 2, axis=1)
    return obj, ev["det_J2"], ev["rho2"]


def _grid(model, steps, k, free, lo, hi, n1, n2):
    """One pose's landscape: (base lengths, axes A, B (None in 1-D), objective, det(J2), stroke-infeasible)."""
    base = np.array([steps[f"rho{i + 1}1_m"][k] for i in range(3)])
    if len(free) == 1:
        A, B = np.linspace(lo, hi, n1), None
        R = np.tile(base, (n1, 1))
        R[:, free[0]] = A
    else:
        A, B = np.meshgrid(np.linspace(lo, hi, n2), np.linspace(lo, hi, n2))  # A: first free length (x)
        R = np.tile(base, (A.size, 1))
        R[:, free[0]], R[:, free[1]] = A.ravel(), B.ravel()
    obj, det, rho2 = _objective_grid(model, steps, k, R)
    bad = ~np.all((rho2 >= lo - 1e-9) & (rho2 <= hi + 1e-9), axis=1)
    if B is not None:
        obj, det, bad = obj.reshape(A.shape), det.reshape(A.shape), bad.reshape(A.shape)
    return base, A, B, obj, det, bad


def _draw_1d(ax, k, A, obj, det, bad, free):
    ax.semilogy(A, obj, color="tab:blue", linewidth=1.5, label=r"$\tau^T\tau$", gid=f"objective_k{k}")
    s = np.sign(det)
    for n, z in enumerate(np.flatnonzero(s[1:] * s[:-1] <= 0)):
        # zero of det(J2) by linear interpolation on the grid
        x = A[z] - det[z] * (A[z + 1] - A[z]) / (det[z + 1] - det[z]) if det[z + 1] != det[z] else A[z]
        ax.axvline(x, color="red", linestyle="--", linewidth=1.2,
                   label="singularity (det(J2) = 0)" if n == 0 else None, gid=f"singular_k{k}_{n}")
    if bad.any():
        ax.fill_between(A, 0, 1, where=bad, transform=ax.get_xaxis_transform(), color="grey",
                        alpha=0.3, label=r"stroke-infeasible (a $\rho_{i2}$ outside the stroke)", step="mid",
                        gid=f"infeasible_k{k}")
    ax.set_xlabel(f"free base length {_NAMES[free[0]]} (m)")
    ax.set_ylabel(r"objective $\tau^T\tau$ (N$^2$)")
    top = 10 ** (np.log10(max(np.nanmin(obj), 1e-9)) + 4)
    ax.set_ylim(top=min(top, np.nanmax(obj) * 2))


def _draw_2d(ax, k, A, B, obj, det, bad, free, vmin, vmax):
    L = np.log10(np.clip(obj, 1e-9, None))
    levels = np.linspace(vmin, vmax, 25)
    cs = ax.contourf(A, B, np.clip(L, vmin, vmax), levels=levels, cmap="viridis", extend="max")
    lines = ax.contour(A, B, L, levels=levels[::4], colors="white", linewidths=0.5, alpha=0.8)
    ax.clabel(lines, fmt=lambda v: f"$10^{{{v:.1f}}}$", fontsize="x-small")  # tau^T tau in N^2
    if np.nanmin(det) < 0 < np.nanmax(det):
        ax.contour(A, B, det, levels=[0.0], colors="red", linewidths=1.6, linestyles="--")
        ax.plot([], [], color="red", linestyle="--", label="singularity locus (det(J2) = 0)")
    if bad.any():
        ax.contourf(A, B, bad.astype(float), levels=[0.5, 1.5], colors=["0.55"], alpha=0.75)
        ax.fill([], [], facecolor="0.55", alpha=0.75, label=r"stroke-infeasible (a $\rho_{i2}$ outside the stroke)")
    ax.set_xlabel(f"free base length {_NAMES[free[0]]} (m)")
    ax.set_ylabel(f"free base length {_NAMES[free[1]]} (m)")
    ax.set_aspect("equal")
    return cs


def _mark_cases(ax, k, same, base, free, one_d):
    """Every case of the combination at its CSV configuration of pose k (the primary first, largest)."""
    held = [i for i in range(3) if i not in free]
    for m, c in enumerate(same):
        if k >= c.n_poses:
            continue
        r = c.rho1[k]
        lab = describe(c)
        if not np.allclose(r[held], base[held], atol=1e-9):
            lab += " (other held lengths)"
        kw = dict(marker=_MARKERS[m % len(_MARKERS)], markersize=13 if m == 0 else 8, markeredgecolor="black",
                  linestyle="none", label=lab, gid=f"case_{c.case}_k{k}", clip_on=False, zorder=6 + m,
                  color=_MARKER_COLOURS[m % len(_MARKER_COLOURS)])
        y = float(np.sum(c.tau[k] ** 2)) if one_d else r[free[1]]
        ax.plot([r[free[0]]], [y], **kw)


def landscape_figure(run, fixed, poses=None, n1: int = 401, n2: int = 141):
    """``tau^T tau`` over the free base lengths of combination ``fixed`` at ``poses``.

    One free length (two held, 1-DOKR): a curve; two free lengths (2-DOKR): labelled
    contours. The held lengths are those of the combination's primary case
    (:func:`primary_case`) at that pose; ``poses`` default to pose 0, the middle pose and
    the pose of its largest force. Returns None when the combination is not 1- or
    2-DOKR or has no case with poses.
    """
    fixed = tuple(fixed)
    free = free_indices(fixed)
    same = [c for c in run.cases if c.manipulator == PRPR and tuple(c.fixed) == fixed and c.n_poses]
    if len(free) not in (1, 2) or not same:
        return None
    primary = primary_case(same)
    same.sort(key=lambda c: c.case != primary.case)  # the primary case first: the largest marker, below
    steps = primary.steps
    poses = default_poses(steps) if poses is None else [k for k in poses if 0 <= k < nrows(steps)]
    if not poses:
        return None
    model = Model.of(geometry_of(run.scenario), PRPR)
    lo, hi = stroke_of(run.scenario)
    grids = [(k, *_grid(model, steps, k, free, lo, hi, n1, n2)) for k in poses]
    finite = np.concatenate([g[4][np.isfinite(g[4])].ravel() for g in grids])
    vmin = float(np.log10(max(finite.min(), 1e-9))) if finite.size else 0.0
    vmax = vmin + 3.0
    npan = len(poses)
    fig, axes = plt.subplots(1, npan, figsize=(5.0 * npan + (0.6 if len(free) == 1 else 1.4),
                                               5.4 if len(free) == 1 else 6.0), squeeze=False, layout="constrained")
    axes = axes[0]
    cs = None
    for ax, (k, base, A, B, obj, det, bad) in zip(axes, grids):
        if B is None:
            _draw_1d(ax, k, A, obj, det, bad, free)
        else:
            cs = _draw_2d(ax, k, A, B, obj, det, bad, free, vmin, vmax)
        _mark_cases(ax, k, same, base, free, B is None)
        held_txt = ", ".join(f"{_NAMES[i]} = {base[i]:.3f} m" for i in range(3) if i not in free)
        ax.set_title(f"pose k = {k} (t = {steps['t_s'][k]:.2f} s)\n{held_txt}", fontsize="medium", pad=10)
        ax.grid(True, alpha=0.3)
    figure_legend(fig, axes, 3)
    if cs is not None:
        cb = fig.colorbar(cs, ax=list(axes), shrink=0.9, pad=0.02)
        cb.set_ticks(np.arange(math.ceil(vmin * 2) / 2, vmax + 1e-9, 0.5))
        cb.set_label(r"$\log_{10}(\tau^T\tau$ / N$^2)$")
    sep = ": " if npan > 1 else "\n"
    fig.suptitle(f"Objective $\\tau^T\\tau$ (all six forces) with {fixed_tag(fixed)} held ({len(free)}-DOKR)"
                 f"{sep}held lengths of {describe(primary)}")
    return fig


__all__ = ["default_poses", "landscape_figure", "primary_case"]
