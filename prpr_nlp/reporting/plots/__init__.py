"""Figures of a run, from memory or redrawn from a results folder without solving.

Every figure function takes the result objects (a
:class:`~prpr_nlp.evaluation.case_result.CaseResult` per case, the
:class:`~prpr_nlp.evaluation.run_result.RunResult` for figures over cases), so that
they work the same on a run in memory and on :func:`prpr_nlp.load_results`.
:func:`plot_results` writes ``DIR/figures/``:

* ``workspace``: the 3-RPR's constant-orientation workspace with the trajectory (Fig. 3);
* per case ``<case>_forces``, ``_lengths``, ``_velocities``, ``_accelerations`` (Figs. 4 to 7);
* ``landscape_fixed-<combination>``: ``tau^T tau`` over the free base lengths (Figs. 8, 9);
* ``comparison``: every combination and method, with the paper's Table 1;
* ``manipulator`` and ``<case>.gif``: the best whole-trajectory solution drawn and animated.

Geometry (workspace, drawings, landscapes) comes from :class:`~prpr_nlp.model.Model`;
nothing here recomputes a result.
"""

from __future__ import annotations

from pathlib import Path

from ...exceptions import ResultsError
from ...io.folder import load_results
from ...model import PRPR
from ...model.combinations import fixed_tag, free_indices
from .common import FORMATS, crossing_steps, save
from .comparison import comparison_figure
from .landscape import default_poses, landscape_figure
from .manipulator import MAX_FRAMES, animate_case, manipulator_figure
from .time_series import (
    accelerations,
    accelerations_figure,
    forces_figure,
    lengths_figure,
    velocities,
    velocities_figure,
)
from .workspace import workspace_figure, workspace_grid

#: ``CaseResult.plot(kind)``: the per-case figures by name.
CASE_FIGURES = {"forces": forces_figure, "lengths": lengths_figure, "velocities": velocities_figure,
                "accelerations": accelerations_figure, "manipulator": manipulator_figure}


def plot_case(case, kind: str = "forces", ax=None):
    """The figure ``kind`` (one of :data:`CASE_FIGURES`) of one case; returns the Figure."""
    if kind not in CASE_FIGURES:
        raise ValueError(f"kind: must be one of {', '.join(CASE_FIGURES)}, got {kind!r}")
    if not case.n_poses:
        raise ValueError(f"case {case.case} has no poses to plot (status: {case.status})")
    return CASE_FIGURES[kind](case, ax=ax)


def showcase(cases):
    """The case drawn and animated: the best ``ok`` whole-trajectory solution, else the best
    ``ok`` optimised 3-PRPR case, else the first 3-PRPR case."""
    for want in (lambda c: c.method == "global" and c.ok, lambda c: c.method != "evaluate" and c.ok,
                 lambda c: c.manipulator == PRPR, lambda c: True):
        pool = [c for c in cases if want(c)]
        if pool:
            return min(pool, key=lambda c: (c.max_force_N is None, c.max_force_N or 0.0))
    return None


def plot_results(out_dir, fmt: str = "png", cases=None, animate=None, landscape_poses=None) -> list[Path]:
    """Draw every figure of the results folder ``out_dir`` into ``out_dir/figures``; return the files written.

    Parameters
    ----------
    cases : list of str, optional
        Case ids to draw per-case figures for (default: every case).
    animate : list of str, optional
        Case ids to animate (default: the case :func:`showcase` picks among those drawn).
    landscape_poses : list of int, optional
        Poses of the landscape figures (default: 0, the middle pose and the pose of the largest force).
    """
    if fmt not in FORMATS:
        raise ResultsError("--format", f"must be one of {', '.join(FORMATS)}", fmt)
    out = Path(out_dir)
    run = load_results(out)
    ids = [c.case for c in run.cases]
    if cases is not None:
        if not cases:
            raise ResultsError("--cases", "names no case", ",".join(cases))
        unknown = [c for c in cases if c not in ids]
        if unknown:
            raise ResultsError("--cases", f"no such case in {out / 'summary.json'}", unknown[0])
    with_rows = [c for c in run.cases if c.n_poses and (cases is None or c.case in cases)]
    n = max((c.n_poses for c in with_rows), default=0)
    beyond = [k for k in landscape_poses or () if not 0 <= k < n]
    if beyond and with_rows:  # else every landscape left it out without a word
        raise ResultsError("--landscape-poses", f"must be poses of the results (0 to {n - 1})", beyond[0])
    fig_dir = out / "figures"
    written: list[Path] = []

    def keep(fig, name):
        if fig is not None:
            written.append(save(fig, fig_dir / f"{name}.{fmt}", fmt))

    if with_rows:
        keep(workspace_figure(run, max(with_rows, key=lambda c: c.n_poses)), "workspace")
    for c in with_rows:
        keep(forces_figure(c), f"{c.case}_forces")
        keep(lengths_figure(c), f"{c.case}_lengths")
        if c.n_poses >= 2:
            keep(velocities_figure(c), f"{c.case}_velocities")
        if c.n_poses >= 3:
            keep(accelerations_figure(c), f"{c.case}_accelerations")
    combos = list(dict.fromkeys(tuple(c.fixed) for c in with_rows
                                if c.manipulator == PRPR and len(free_indices(c.fixed)) in (1, 2)))
    drawn = type(run)(scenario=run.scenario, cases=with_rows, out=run.out)
    for f in combos:
        keep(landscape_figure(drawn, f, poses=landscape_poses), f"landscape_fixed-{fixed_tag(f)}")
    keep(comparison_figure(run), "comparison")
    show = showcase(with_rows)
    if show is not None:
        keep(manipulator_figure(show), "manipulator")
    for cid in ([show.case] if show is not None else []) if animate is None else list(animate):
        c = next((c for c in with_rows if c.case == cid), None)
        if c is None:
            raise ResultsError("animate", "no such case with poses among those drawn", cid)
        written.append(animate_case(c, fig_dir / f"{cid}.gif"))
    return written


__all__ = [
    "CASE_FIGURES", "FORMATS", "MAX_FRAMES", "accelerations", "accelerations_figure", "animate_case",
    "comparison_figure", "crossing_steps", "default_poses", "forces_figure", "landscape_figure", "lengths_figure",
    "manipulator_figure", "plot_case", "plot_results", "showcase", "velocities", "velocities_figure",
    "workspace_figure", "workspace_grid",
]
