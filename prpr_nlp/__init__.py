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

__version__ = "0.2.0"

from . import sweep  # noqa: E402, F401  (prpr_nlp.sweep(...) runs a sweep; Dask is imported only then)
from .api import RunInterrupted, configs_dir, load_results, load_scenario, run, solve  # noqa: E402
from .evaluation import CaseResult, RunResult, Status  # noqa: E402
from .exceptions import PrprError, ResultsError, ScenarioError  # noqa: E402
from .io.scenario import CaseSpec, Scenario  # noqa: E402
from .methods.registry import METHODS  # noqa: E402
from .model import Geometry, Model  # noqa: E402

__all__ = [
    "CaseResult", "CaseSpec", "Geometry", "METHODS", "Model", "PrprError", "ResultsError", "RunInterrupted",
    "RunResult", "Scenario", "ScenarioError", "Status", "__version__", "configs_dir", "load_results",
    "load_scenario", "run", "solve",
]
