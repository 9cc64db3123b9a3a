"""Environments, by name. Each rolls out a batch (N, P) of parameters and returns the true final states."""

from imgep.envs.arm2balls import Arm2Balls, Arm2BallsConfig, Outcome

ENVIRONMENTS = {"arm2balls": Arm2Balls}

__all__ = ["ENVIRONMENTS", "Arm2Balls", "Arm2BallsConfig", "Outcome"]
