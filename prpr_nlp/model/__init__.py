"""The model and its inputs: geometry, kinematics and statics (written once, in
CasADi), trajectories, wrenches and the DOKR combinations."""

from .combinations import BASE_ACTUATORS, DOKR_COMBINATIONS, fixed_tag, free_indices, held_indices
from .geometry import MANIPULATORS, PRPR, RPR, Geometry
from .statics import Model, statics_expressions
from .trajectory import Trajectory
from .wrench import wrench

__all__ = ["BASE_ACTUATORS", "DOKR_COMBINATIONS", "MANIPULATORS", "PRPR", "RPR", "Geometry", "Model", "Trajectory",
           "fixed_tag", "free_indices", "held_indices", "statics_expressions", "wrench"]
