"""The methods, by the name a scenario gives them: the one list of method names.

Each method is a function ``(scenario, case, model, trajectory, F) -> Solution``;
the runner times it and turns its base lengths into a checked
:class:`~prpr_nlp.evaluation.case_result.CaseResult` through the model.
"""

from __future__ import annotations

from importlib import import_module
from typing import Callable

#: Method name -> (module, function). A method's module is imported when it is first used.
_METHODS = {
    "evaluate": ("evaluate", "run_evaluate"),                # no optimisation (Table 1's reference rows)
    "ppmp": ("ppmp", "run_ppmp"),                            # the paper's two-step PPMP (Section 4, Eq. 7)
    "ppmp-initial-pose": ("ppmp", "run_ppmp"),               # the original method of [16]
    "global": ("global_method", "run_global"),               # the whole-trajectory NLP
}

#: The method names, in the order the documentation lists them.
METHODS = tuple(_METHODS)

#: Methods that solve the scene in its canonical frame (:mod:`prpr_nlp.model.frame`): their
#: nonconvex walks must not part on the rounding of a turned copy of the scene.
CANONICAL_FRAME = frozenset({"global"})


def method(name: str) -> Callable:
    """The function of method ``name`` (one of :data:`METHODS`)."""
    module, func = _METHODS[name]
    return getattr(import_module(f"{__package__}.{module}"), func)
