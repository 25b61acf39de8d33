"""``DIR/report.md``: what the results of a run say, written from ``summary.json``.

One paragraph per finding, each written only when the run holds the cases it
needs and worded from their numbers (nothing here is a result by itself). The
report links ``table1.md`` and whatever figures ``DIR/figures`` holds, so it can
be rewritten after ``plot`` without solving again.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..io.files import atomic_write_text
from ..model.combinations import DOKR_COMBINATIONS as COMBINATIONS
from ..model.combinations import fixed_tag
from .paper import TABLE1


def _ok(c) -> bool:
    return c is not None and c["status"] == "ok" and c["max_force_N"] is not None


def _label(fixed) -> str:
    return "nothing held (3 DOKR)" if not fixed else f"{', '.join(fixed)} held"


def _pick(cases, method, fixed, guard=False, initial="optimise"):
    for c in cases:
        if (c["method"] == method and tuple(c["fixed"]) == tuple(fixed) and c["manipulator"] == "3-PRPR"
                and bool(c["singularity_guard"]) == guard and (method == "global" or c["initial"] == initial)):
            return c
    return None


def _pct(a, b) -> float:
    return 100.0 * (1.0 - a / b)


def _redundancy(cases) -> list[str]:
    rpr = next((c for c in cases if c["manipulator"] == "3-RPR" and _ok(c)), None)
    best = min((c for c in cases if c["manipulator"] == "3-PRPR" and _ok(c) and not c["singularity_crossings"]),
               key=lambda c: c["max_force_N"], default=None)
    if rpr is None or best is None:
        return []
    return [f"**Redundancy pays.** The non-redundant 3-RPR needs {rpr['max_force_N']:.1f} N along this trajectory. "
            f"The best 3-PRPR result that never jumps a singularity, `{best['case']}` ({best['method']}; "
            f"{_label(best['fixed'])}), needs {best['max_force_N']:.1f} N: "
            f"{_pct(best['max_force_N'], rpr['max_force_N']):.1f} % less, with an energy of "
            f"{best['energy_J']:.1f} J against {rpr['energy_J']:.1f} J."]


def _step1(cases) -> list[str]:
    ref, ours = _pick(cases, "ppmp-initial-pose", ()), _pick(cases, "ppmp", ())
    if not (_ok(ref) and _ok(ours)):
        return []
    return [f"**The initial configuration matters.** With nothing held, choosing the start for pose 0 alone "
            f"(the method of [16]) gives {ref['max_force_N']:.1f} N; choosing it for the whole trajectory "
            f"(step 1, Eq. 7) gives {ours['max_force_N']:.1f} N, a reduction of "
            f"{_pct(ours['max_force_N'], ref['max_force_N']):.1f} % (paper: {TABLE1[1][3]} N, "
            f"{TABLE1[1][4]:.1f} %)" + (", though that solution jumps a singularity between poses (below)."
                                        if ours["singularity_crossings"] else ".")]


def _crossings(cases) -> list[str]:
    bad = [c for c in cases if c["singularity_crossings"] and c["max_force_N"] is not None]
    if not bad:
        ppmp = [c for c in cases if c["method"].startswith("ppmp")]
        which = "The PPMP case does not" if len(ppmp) == 1 else f"None of the {len(ppmp)} PPMP cases"
        return [f"**No singularity jumped.** {which} change the sign of det(J2) between two poses."] if ppmp else []
    worst = max(bad, key=lambda c: c["max_force_between_steps_N"] or 0.0)
    names = ", ".join(f"`{c['case']}`" for c in bad)
    return [f"**Singularities jumped between poses.** {len(bad)} case(s) change the sign of det(J2) between two "
            f"consecutive poses: {names}. Their force is small at every pose yet not along the motion: the worst, "
            f"`{worst['case']}`, reports {worst['max_force_N']:.1f} N at the poses and "
            f"{worst['max_force_between_steps_N']:.3g} N on the straight segment between them, so its pose-level "
            "figure is not a force the manipulator can follow."]


def _guard(cases) -> list[str]:
    rows = []
    for fixed in COMBINATIONS:
        plain, guarded = _pick(cases, "ppmp", fixed), _pick(cases, "ppmp", fixed, guard=True)
        if _ok(plain) and _ok(guarded) and plain["singularity_crossings"]:
            rows.append(f"{_label(fixed)}: {plain['max_force_N']:.1f} N / {plain['energy_J']:.1f} J with the jump, "
                        f"{guarded['max_force_N']:.1f} N / {guarded['energy_J']:.1f} J without")
    if not rows:
        return []
    return ["**What keeping the sign costs the PPMP.** Where the PPMP jumps a singularity, the singularity guard "
            "(each step keeps the sign of det(J2)) gives: " + "; ".join(rows) + "."]


def _global(cases) -> list[str]:
    rows, better, n = [], 0, 0
    for fixed in COMBINATIONS:
        g, p = _pick(cases, "global", fixed), _pick(cases, "ppmp", fixed)
        if not (_ok(g) and _ok(p)):
            continue
        n += 1
        better += g["max_force_N"] <= p["max_force_N"] + 1e-6
        note = " (the PPMP jumps a singularity)" if p["singularity_crossings"] else ""
        rows.append(f"{fixed_tag(fixed)}: {g['max_force_N']:.1f} N against {p['max_force_N']:.1f} N{note}")
    if not rows:
        return []
    gs = [_pick(cases, "global", f) for f in COMBINATIONS]
    consistent = all(c["singularity_crossings"] == 0 for c in gs if _ok(c))
    return [f"**The whole-trajectory NLP against the PPMP.** In {better} of {n} combinations the global solution "
            f"is no worse than the PPMP's: " + "; ".join(rows) + ". " +
            ("Every global solution keeps one sign of det(J2) at every pose." if consistent else
             "Some global solutions change the sign of det(J2): see table1.md.")]


def _best_dokr(cases) -> list[str]:
    out = []
    for method in ("ppmp", "global"):
        ok = [c for f in COMBINATIONS if _ok(c := _pick(cases, method, f)) and not c["singularity_crossings"]]
        if len(ok) >= 2:
            best = min(ok, key=lambda c: c["max_force_N"])
            cheap = min(ok, key=lambda c: c["energy_J"])
            out.append(f"with `{method}`, the lowest force without a singularity jump is {_label(best['fixed'])} "
                       f"({best['max_force_N']:.1f} N) and the lowest energy {_label(cheap['fixed'])} "
                       f"({cheap['energy_J']:.1f} J)")
    return [f"**Which base joints to move.** Over the DOKR combinations, {'; '.join(out)}."] if out else []


def _failures(cases) -> list[str]:
    bad = [c for c in cases if c["status"] != "ok"]
    if not bad:
        return [f"**Every case succeeded** ({len(cases)} cases, status `ok`)."]
    return ["**Cases that did not succeed**, reported as they came out: " +
            "; ".join(f"`{c['case']}`: {c['status']}" for c in bad) + "."]


FINDINGS = (_redundancy, _step1, _crossings, _guard, _global, _best_dokr, _failures)


PER_CASE = ("forces", "lengths", "velocities", "accelerations")


def _figure_list(figures: list[str], case_ids: list[str]) -> list[str]:
    """Figures of the whole run first, then one line per case with its four figures."""
    link = lambda f, text=None: f"[{text or f}](figures/{f})"
    per_case = {cid: [f for f in figures if f.rsplit(".", 1)[0] in {f"{cid}_{k}" for k in PER_CASE}]
                for cid in case_ids}
    taken = {f for fs in per_case.values() for f in fs}
    lines = [f"- {link(f)}" for f in figures if f not in taken]
    for cid, fs in per_case.items():
        if fs:
            lines.append(f"- `{cid}`: " + ", ".join(link(f, f.rsplit(".", 1)[0][len(cid) + 1:]) for f in fs))
    return lines


def report_markdown(summary: dict, figures: list[str], has_table1: bool) -> str:
    cases = summary["cases"]
    lines = [f"# Report: scenario `{summary['scenario']['name']}`", "",
             f"{len(cases)} cases; every figure below is computed from this folder's summary.json and per-pose CSVs."]
    if has_table1:
        lines += ["", "The paper's Table 1 beside these results: [table1.md](table1.md)."]
    lines += ["", "## Findings", ""]
    for finding in FINDINGS:
        for paragraph in finding(cases):
            lines += [paragraph, ""]
    if figures:
        lines += ["## Figures", ""] + _figure_list(figures, [c["case"] for c in cases]) + [""]
    return "\n".join(lines)


def write_report(out_dir) -> None:
    out = Path(out_dir)
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    fig_dir = out / "figures"
    figures = sorted(p.name for p in fig_dir.iterdir() if p.is_file()) if fig_dir.is_dir() else []
    atomic_write_text(out / "report.md", report_markdown(summary, figures, (out / "table1.md").is_file()))
