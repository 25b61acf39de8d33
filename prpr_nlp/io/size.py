"""The largest trajectory a run or a sweep takes without being asked (``max_poses``, ``--max-poses``)."""

from __future__ import annotations

from ..exceptions import ScenarioError
from .scenario import Scenario

#: Poses a run takes without being asked (``max_poses``, ``--max-poses``): the seed scenario has 801.
MAX_POSES = 20_000
#: What an ``evaluate`` case needs per pose, measured (200,000 poses: 4.7 GB, 104 s); the
#: optimising methods need more. Used for the estimate in the refusal.
_BYTES_PER_POSE = 24_000
_SECONDS_PER_POSE = 5.2e-4


def check_size(scenario: Scenario, max_poses: int = MAX_POSES, how: str = "; raise the limit with --max-poses",
               key: str = "trajectory") -> None:
    """Refuse, before anything runs, a trajectory of more than ``max_poses`` poses, with
    an estimate of what one case of it would take; ``how`` says how to raise the limit,
    ``key`` is the error's (a sweep's names its point)."""
    if isinstance(max_poses, bool) or not isinstance(max_poses, int) or max_poses < 2:
        raise ScenarioError("max_poses", "must be an integer of at least 2", max_poses)
    n = scenario.build_trajectory().n_poses
    if n > max_poses:
        gb, s = n * _BYTES_PER_POSE / 1e9, n * _SECONDS_PER_POSE
        raise ScenarioError(key, f"{n} poses exceed the limit of {max_poses} (one evaluate case alone needs about "
                                 f"{gb:.1f} GB and {s:.0f} s, the optimising methods far more){how}", n,
                            show_value=False)
