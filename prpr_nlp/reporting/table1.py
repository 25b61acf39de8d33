"""``table1.md``: the paper's Table 1 beside ours, written from the results' summary.

For each printed row: the paper's values; the recomputation from the printed start
(a ``ppmp`` case with ``initial: given`` at that start); our step 1 (``ppmp``); the
same with the singularity guard; and the global NLP when it was run. Reductions
are relative to the row "Original result [16]" of the same column.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..io.files import atomic_write_text
from .paper import TABLE1, differences_from_seed


def _path_setting(solver: dict) -> str:
    """How method ``global`` bounds the path in this scenario (``""``: at the poses only)."""
    points, passes = solver.get("segment_points", 0), solver.get("segment_refine", 0)
    if points:
        return f"`solver.segment_points: {points}`" + (f", `segment_refine: {passes}`" if passes else "")
    return f"`solver.segment_refine: {passes}`, points only where a pass adds them" if passes else ""

def _fmt(v, nd=1):
    """A figure to ``nd`` decimals; from 1e6 on (a singularity crossed between poses) in powers of ten."""
    return "–" if v is None else f"{v:.{nd}f}" if abs(v) < 1e6 else f"{v:.2e}"


def _start(c):
    return "–" if c is None or c["manipulator"] == "3-RPR" else ", ".join(f"{x:.3f}" for x in c["initial_rho1_m"])


def _find(cases, **want):
    for c in cases:
        if all((tuple(c[k]) if isinstance(c[k], list) else c[k]) == v for k, v in want.items()):
            return c
    return None


def _reduction(c, ref):
    if c is None or ref is None or c["max_force_N"] is None or ref["max_force_N"] is None:
        return None
    return 100.0 * (1 - c["max_force_N"] / ref["max_force_N"])


def _cell(c, ref, with_start=True):
    """start | force | reduction | energy | crossings | between-step force | status."""
    if c is None:
        return ["–"] * (7 if with_start else 6)
    cells = [_start(c)] if with_start else []
    cells += [_fmt(c["max_force_N"]), _fmt(_reduction(c, ref)), _fmt(c["energy_J"]),
              str(c["singularity_crossings"]), _fmt(c["max_force_between_steps_N"]), c["status"]]
    return cells


def _given(cases, fixed, start):
    for c in cases:
        if (c["method"] == "ppmp" and tuple(c["fixed"]) == fixed and c["initial_rho1_m"] is not None
                and c.get("initial") == "given"
                and all(abs(a - b) < 1e-9 for a, b in zip(c["initial_rho1_m"], start))):
            return c
    return None


def table1_markdown(summary: dict) -> str:
    cases = summary["cases"]
    plain = [c for c in cases if not c["singularity_guard"]]
    guarded = [c for c in cases if c["singularity_guard"]]
    ref_given = _given(cases, (), TABLE1[0][2])
    ref_ours = _find(plain, method="ppmp-initial-pose", fixed=())
    ref_guard = _find(guarded, method="ppmp-initial-pose", fixed=())
    head = ["Fixed actuator", "paper start (m)", "paper N", "paper red. %", "paper J",
            "printed start: N", "red. %", "J", "crossings", "between-steps N", "status",
            "ours: start (m)", "N", "red. %", "J", "crossings", "between-steps N", "status",
            "guarded: N", "red. %", "J", "crossings", "between-steps N", "status"]
    has_global = any(c["method"] == "global" for c in cases)
    differs = ", ".join(f"`{k}`" for k in differences_from_seed(summary["scenario"]))
    if has_global:
        head += ["global: start (m)", "N", "red. %", "J", "crossings", "between-steps N", "status"]
    lines = ["# Table 1: the paper beside prpr_nlp", "",
             f"Scenario `{summary['scenario']['name']}`. The paper's values are for the seed case study "
             "(configs/spiral.yaml). Forces in N over all six actuators at the poses; energy in J "
             "(conventions.md); *crossings* are sign changes of det(J2) between poses; *between-steps N* is the "
             "largest force on the straight segments between poses. Reductions are relative to the "
             "\"Original result [16]\" row of the same column. Every number below comes from this run's "
             "summary.json.", "",
             *([f"**This scenario is not the paper's case study** (it differs in {differs}): the paper's "
                "columns are printed for reference and do not compare with the others.", ""] if differs else []),
             *([f"Method `global` here bounds the forces along the whole path ({bounded}), not only at the "
                "poses as the paper's problem does: its force at the poses may be above the poses-only "
                "optimum's, its between-steps force is what it bounds.", ""]
               if has_global and (bounded := _path_setting(summary["scenario"].get("solver", {}))) else []),
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, fixed, start, pN, pred, pJ in TABLE1:
        row = [label, "Not applicable" if start is None else ", ".join(f"{x:.3f}" for x in start),
               str(pN), f"{pred:.1f}", str(pJ)]
        if fixed is None:  # the 3-RPR
            rpr = _find(cases, manipulator="3-RPR")
            row += _cell(rpr, ref_given, with_start=False) + ["–"] + _cell(rpr, ref_ours, with_start=False)
            row += ["–"] * 6 + (["–"] * 7 if has_global else [])
        elif label.startswith("Original"):
            row += _cell(ref_given, ref_given, with_start=False)
            row += _cell(ref_ours, ref_ours)
            row += _cell(ref_guard, ref_guard, with_start=False)
            if has_global:
                row += ["–"] * 7
        else:
            row += _cell(_given(cases, fixed, start), ref_given, with_start=False)
            row += _cell(_find(plain, method="ppmp", fixed=fixed, initial="optimise"), ref_ours)
            row += _cell(_find(guarded, method="ppmp", fixed=fixed, initial="optimise"), ref_guard,
                         with_start=False)
            if has_global:
                row += _cell(_find(cases, method="global", fixed=fixed), ref_ours)
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Rows whose printed start does not reproduce the printed values are reported as they come out."]
    return "\n".join(lines) + "\n"


def write_table1(out_dir) -> None:
    """``DIR/table1.md`` from ``DIR/summary.json`` (so it can be redrawn without solving)."""
    out = Path(out_dir)
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    atomic_write_text(out / "table1.md", table1_markdown(summary))
