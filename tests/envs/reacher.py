"""A toy environment for the tests and the README: a 2-joint planar reacher, written as a new environment is.

It is one file: the ``Environment`` subclass with its Config; registering it is one line
(``imgep.envs.register("reacher", "envs.reacher:Reacher")``; the tests do it with monkeypatch). Parameters are two
waypoints of the two joints, (N, 4) in [-1, 1]; the arm moves through them to the second; the final joint angles
get Gaussian noise from the environment's own seeded stream, one draw per episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imgep.contract import Environment, Field, GoalModule, Outcome
from imgep.errors import check_settings


@dataclass(frozen=True)
class ReacherConfig:
    link_lengths: tuple[float, float] = (0.6, 0.4)
    joint_noise: float = 0.02  # σ of the final joint angles, in units of π

    def __post_init__(self) -> None:
        check_settings({"joint_noise": (self.joint_noise >= 0, "must be >= 0")}, self)


class Reacher(Environment):
    name = "reacher"
    Config = ReacherConfig
    outcome_fields = (Field("hand", (2,), doc="final hand position"),)
    evaluated = "hand"
    engineered = (GoalModule("hand", ("hand",)),)
    observation_shape = None  # no camera: only engineered goal spaces

    n_params = 4

    def seed(self, seed, *, after: Outcome | None = None) -> Reacher:
        self._rng = np.random.default_rng(seed)
        if after is not None:
            self._rng.standard_normal((len(after), 2))  # skip the episodes already run: one draw each
        return self

    def rollout(self, params: np.ndarray) -> Outcome:
        angles = np.pi * np.cumsum(params[:, 2:], axis=1)
        angles += np.pi * self.config.joint_noise * self._rng.standard_normal((len(params), 2))
        lengths = np.asarray(self.config.link_lengths)  # elementwise sums: a matrix product's rounding may depend on N
        hand = np.stack([(np.cos(angles) * lengths).sum(1), (np.sin(angles) * lengths).sum(1)], axis=1)
        return Outcome({"hand": hand})

    def observe(self, outcome: Outcome) -> np.ndarray:
        raise TypeError("the reacher has no observations")
