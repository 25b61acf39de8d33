"""prpr_nlp: actuation-force optimisation of a kinematically redundant 3-PRPR
planar parallel manipulator along a trajectory under a load."""

__version__ = "0.1.0"

import os as _os

# The IPOPT/MUMPS bundled with CasADi spins OpenMP threads that, on a small machine,
# spend most of a whole-trajectory solve in the kernel (measured: 18 s of system time
# in a 23 s run on 2 cores; 1.5 s with one thread). Set before casadi loads; a user's
# own setting wins.
_os.environ.setdefault("OMP_NUM_THREADS", "1")

from .exceptions import ScenarioError  # noqa: E402
from .model import Geometry, Model  # noqa: E402
from .scenario import Scenario, load  # noqa: E402

__all__ = ["Geometry", "Model", "Scenario", "ScenarioError", "load", "__version__"]
