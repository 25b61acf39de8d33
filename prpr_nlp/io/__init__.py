"""Input and output: scenario files (schema, validation) and results folders."""

from .scenario import CaseSpec, ManipulatorSpec, Scenario, from_dict, load

__all__ = ["CaseSpec", "ManipulatorSpec", "Scenario", "from_dict", "load"]
