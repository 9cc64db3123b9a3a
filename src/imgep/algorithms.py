"""The paper's algorithms as configurations of the same pieces: each name builds its goal space (or none)."""

from __future__ import annotations

from collections.abc import Callable

from imgep.envs.arm2balls import Arm2Balls
from imgep.goalspaces import EngineeredGoalSpace, GoalSpace

# name -> (description, builder of the goal space from the environment; None for random parameter exploration)
ALGORITHMS: dict[str, tuple[str, Callable[[Arm2Balls], GoalSpace] | None]] = {
    "rpe": ("Random Parameter Exploration: θ ~ U[-1, 1]^P every episode", None),
    "rge-efr": (
        "Random Goal Exploration, engineered goal space (distractor, ball), goals U[-1, 1]^4",
        lambda env: EngineeredGoalSpace(modular=False),
    ),
    "mge-efr": (
        "Modular Goal Exploration, engineered modules distractor / ball, module by learning progress",
        lambda env: EngineeredGoalSpace(modular=True),
    ),
}


def build_goal_space(algo: str, env: Arm2Balls) -> GoalSpace | None:
    """The goal space ``algo`` explores in, or None for RPE."""
    try:
        builder = ALGORITHMS[algo][1]
    except KeyError:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGORITHMS)}") from None
    return builder(env) if builder is not None else None
