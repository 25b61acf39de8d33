"""Write docs/api.md from the docstrings of the public API (what ``help()`` shows).

    python docs/make_api.py          # rewrite docs/api.md
    python docs/make_api.py --check  # exit 1 if docs/api.md is out of date (the tests run this)
"""

from __future__ import annotations

import inspect
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import prpr_nlp  # noqa: E402

FUNCTIONS = ("load_scenario", "solve", "run", "load_results", "configs_dir")
CLASSES = ("Scenario", "CaseResult", "RunResult", "Status", "CaseSpec", "ScenarioError", "ResultsError", "PrprError",
           "RunInterrupted")
OUT = Path(__file__).with_name("api.md")


def _doc(obj) -> str:
    return inspect.cleandoc(obj.__doc__ or "(no docstring)")


def _members(cls) -> list[str]:
    out = []
    for name, member in vars(cls).items():
        if name.startswith("_") or not (callable(member) or isinstance(member, (property, classmethod))):
            continue
        target = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
        if not getattr(target, "__doc__", None):
            continue
        sig = "" if isinstance(member, property) else str(inspect.signature(getattr(cls, name)))
        out += [f"#### `{cls.__name__}.{name}{sig}`", "", "```text", _doc(target), "```", ""]
    return out


def render() -> str:
    lines = ["# The Python API", "",
             "Generated from the docstrings by `python docs/make_api.py` (a test keeps it in step); "
             "`help(prpr_nlp.solve)` shows the same text.", "", "```python", "import prpr_nlp", "```", "",
             "## Functions", ""]
    for name in FUNCTIONS:
        f = getattr(prpr_nlp, name)
        lines += [f"### `prpr_nlp.{name}{inspect.signature(f)}`", "", "```text", _doc(f), "```", ""]
    from prpr_nlp.sweep.engine import sweep  # prpr_nlp.sweep(...) calls it; the engine loads Dask on use only

    lines += [f"### `prpr_nlp.sweep{inspect.signature(sweep)}`", "", "```text", _doc(sweep), "```", ""]
    lines += ["## Classes", ""]
    for name in CLASSES:
        cls = getattr(prpr_nlp, name)
        lines += [f"### `prpr_nlp.{name}`", "", "```text", _doc(cls), "```", ""] + _members(cls)
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    text = render()
    if "--check" in sys.argv:
        sys.exit(0 if OUT.read_text(encoding="utf-8") == text else 1)
    OUT.write_text(text, encoding="utf-8")
    print(f"wrote {OUT}")
