"""The methods: ``evaluate``, the paper's PPMP (step 1 and step 2), the method of [16]
and the whole-trajectory NLP (``global``), behind one registry."""

from .registry import METHODS, method

__all__ = ["METHODS", "method"]
