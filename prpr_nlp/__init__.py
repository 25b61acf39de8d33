"""prpr_nlp: actuation-force optimisation of a kinematically redundant 3-PRPR planar
parallel manipulator along a trajectory under a load: the paper's two-step PPMP and a
whole-trajectory NLP in CasADi/IPOPT.

The API in one screen (see ``help(prpr_nlp.solve)`` and docs/api.md)::

    import prpr_nlp
    sc = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "quickstart.yaml")
    res = prpr_nlp.solve(sc, method="ppmp", fixed=["11", "31"])
    res.ok, res.max_force_N, res.tau        # the status, Table 1's metric, (N, 6) forces
    res.plot("forces").savefig("forces.png")
    run = prpr_nlp.run(sc, out="results")    # every case; prpr_nlp.load_results("results") reads it back

Importing the package changes no environment variable and no matplotlib backend.
"""

from typing import TYPE_CHECKING

__version__ = "0.2.0"

# The names are loaded on first use (PEP 562): ``import prpr_nlp`` itself imports no CasADi, numpy or
# matplotlib, so that ``python -m prpr_nlp`` (which imports this package first) has its signal handlers
# in place within milliseconds: a Ctrl-C while CasADi loads is exit 130, not a traceback (__main__.py).
_LAZY = {
    "RunInterrupted": ".api", "configs_dir": ".api", "load_results": ".api", "load_scenario": ".api",
    "run": ".api", "solve": ".api", "CaseResult": ".evaluation", "RunResult": ".evaluation",
    "Status": ".evaluation", "PrprError": ".exceptions", "ResultsError": ".exceptions",
    "ScenarioError": ".exceptions", "CaseSpec": ".io.scenario", "Scenario": ".io.scenario",
    "METHODS": ".methods.registry", "Geometry": ".model", "Model": ".model",
}

__all__ = [
    "CaseResult", "CaseSpec", "Geometry", "METHODS", "Model", "PrprError", "ResultsError", "RunInterrupted",
    "RunResult", "Scenario", "ScenarioError", "Status", "__version__", "configs_dir", "load_results",
    "load_scenario", "run", "solve", "sweep",
]


#: The subpackages and modules, reachable as attributes as when the package imported them all
#: (``prpr_nlp.model.Model``), each imported on first use.
_SUBMODULES = {"api", "cli", "evaluation", "exceptions", "interrupt", "io", "methods", "model", "reporting",
               "runner", "sweep"}

if TYPE_CHECKING:  # what a type checker or an IDE reads: the names as they are
    from . import sweep  # noqa: F401
    from .api import RunInterrupted, configs_dir, load_results, load_scenario, run, solve  # noqa: F401
    from .evaluation import CaseResult, RunResult, Status  # noqa: F401
    from .exceptions import PrprError, ResultsError, ScenarioError  # noqa: F401
    from .io.scenario import CaseSpec, Scenario  # noqa: F401
    from .methods.registry import METHODS  # noqa: F401
    from .model import Geometry, Model  # noqa: F401


def __getattr__(name):
    import importlib

    if name in _SUBMODULES:  # prpr_nlp.sweep(...) runs a sweep: that package is callable (Dask only then)
        return importlib.import_module(f".{name}", __name__)
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name], __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
