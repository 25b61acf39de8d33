"""Degrees of kinematic redundancy (Section 4.2): which base actuators are held.

A combination is a sorted tuple of held base actuators, named as in the paper:
``"11"``, ``"21"``, ``"31"`` (``rho_11``, ``rho_21``, ``rho_31``). DOKR = 3 - held.
"""

from __future__ import annotations

BASE_ACTUATORS = ("11", "21", "31")
ALL_FIXED = BASE_ACTUATORS

#: The eight combinations, in the order of the paper's Table 1.
DOKR_COMBINATIONS: tuple[tuple[str, ...], ...] = (
    (), ("11",), ("21",), ("31",), ("11", "21"), ("11", "31"), ("21", "31"), ALL_FIXED,
)


def fixed_tag(fixed) -> str:
    """Short id of a combination: ``none``, ``11``, ``11-21`` ..."""
    return "-".join(fixed) if fixed else "none"


def held_indices(fixed) -> list[int]:
    """Leg indices (0, 1, 2) of the held base actuators."""
    return [BASE_ACTUATORS.index(f) for f in fixed]


def free_indices(fixed) -> list[int]:
    """Leg indices of the base actuators that move (the redundancy)."""
    return [i for i in range(3) if BASE_ACTUATORS[i] not in fixed]
