"""Environments, by name. A new environment is one module holding an ``Environment`` subclass and one line here."""

from imgep.envs.arm2balls import Arm2Balls, Arm2BallsConfig
from imgep.envs.base import Environment, Field, GoalModule, Outcome
from imgep.envs.ergojr import ErgoJrSim, ErgoJrSimConfig
from imgep.errors import ImgepError

ENVIRONMENTS: dict[str, type[Environment]] = {
    "arm2balls": Arm2Balls,
    "ergojr-sim": ErgoJrSim,
}


def environment_class(name: str) -> type[Environment]:
    """The registered environment ``name``; an unknown name is an ImgepError listing the known ones."""
    try:
        return ENVIRONMENTS[name]
    except KeyError:
        raise ImgepError(f"unknown environment {name!r}; known: {', '.join(sorted(ENVIRONMENTS))}") from None


def make_env(name: str, config: dict | None = None) -> Environment:
    """An instance of environment ``name`` with the constants of ``config`` (a dict of its Config's fields)."""
    cls = environment_class(name)
    return cls(cls.Config(**(config or {})))


__all__ = ["ENVIRONMENTS", "Arm2Balls", "Arm2BallsConfig", "Environment", "ErgoJrSim", "ErgoJrSimConfig", "Field",
           "GoalModule", "Outcome",
           "environment_class", "make_env"]  # fmt: skip
