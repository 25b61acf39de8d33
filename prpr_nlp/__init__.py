"""prpr_nlp: actuation-force optimisation of a kinematically redundant 3-PRPR
planar parallel manipulator along a trajectory under a load."""

__version__ = "0.1.0"

from .exceptions import ScenarioError  # noqa: E402
from .model import Geometry, Model  # noqa: E402
from .scenario import Scenario, load  # noqa: E402

__all__ = ["Geometry", "Model", "Scenario", "ScenarioError", "load", "__version__"]
