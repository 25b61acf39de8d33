"""The result of a whole scenario: its cases, in memory or read back from a folder."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .case_result import CaseResult


@dataclass
class RunResult:
    """Every case of a run and the resolved scenario they belong to.

    The same object comes from :func:`prpr_nlp.run` (in memory) and from
    :func:`prpr_nlp.load_results` (a results folder), so that figures and analyses
    work the same way on both.

    Attributes
    ----------
    scenario : dict
        The fully resolved scenario (``summary.json``'s ``scenario``).
    cases : list of CaseResult
        In the scenario's order; a case the run did not finish has status ``interrupted``.
    out : Path or None
        The results folder, when the run wrote one or was read from one.

    Examples
    --------
    >>> import prpr_nlp
    >>> sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "quickstart.yaml")
    >>> run = prpr_nlp.run(sc, methods=["evaluate"])
    >>> [c.case for c in run]
    ['rpr_evaluate', 'evaluate_fixed-11-21-31']
    """

    scenario: dict
    cases: list[CaseResult] = field(default_factory=list)
    out: Path | None = None
    interrupted: bool = False

    def __iter__(self):
        return iter(self.cases)

    def __len__(self) -> int:
        return len(self.cases)

    @property
    def ok(self) -> bool:
        """True when every case is ``ok``."""
        return bool(self.cases) and all(c.ok for c in self.cases)

    def case(self, key: str | int) -> CaseResult:
        """A case by its id or by its index."""
        if isinstance(key, int) and not isinstance(key, bool):
            return self.cases[key]
        for c in self.cases:
            if c.case == key:
                return c
        raise KeyError(f"no case {key!r} in this run (cases: {', '.join(c.case for c in self.cases)})")

    def summary(self) -> dict:
        """What ``summary.json`` holds: ``{"scenario": ..., "cases": [...]}``."""
        return {"scenario": self.scenario, "cases": [c.summary() for c in self.cases]}

    def table(self) -> str:
        """The cases as a fixed-width text table: id, status, max force, between poses, energy, wall time."""
        head = ("case", "status", "max force N", "between poses N", "energy J", "wall s")
        rows = [(c.case, c.status, _num(c.max_force_N), _num(c.max_force_between_steps_N), _num(c.energy_J),
                 f"{c.wall_s:.2f}") for c in self.cases]
        widths = [max(len(r[i]) for r in (head, *rows)) for i in range(len(head))]
        line = lambda r: "  ".join(v.ljust(w) if i < 2 else v.rjust(w) for i, (v, w) in enumerate(zip(r, widths)))
        return "\n".join([line(head), line(["-" * w for w in widths]), *map(line, rows)])

    def to_pandas(self):
        """One row per case (``summary.json``'s fields) as a ``pandas.DataFrame``; needs pandas."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("RunResult.to_pandas needs pandas, which prpr_nlp does not install: "
                              "pip install pandas") from None
        return pd.DataFrame([{k: v for k, v in c.summary().items() if k != "stats"} for c in self.cases])


def _num(v) -> str:
    return "–" if v is None else f"{v:.1f}" if abs(v) < 1e6 else f"{v:.2e}"
