"""Goal spaces: how an outcome is encoded, and how the encoding splits into modules.

A goal space maps a batch of outcomes to encodings ``(N, G)``, once per episode; the meta-policy searches
nearest neighbours among encodings and the goal samplers draw goals in the same coordinates. A module is a
subset of the encoding's dimensions with its own goal sampler; a flat goal space has one module over all of
them. Learned goal spaces (VAE latents) implement the same contract.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from imgep.envs.arm2balls import Outcome
from imgep.sampling import GoalSampler, UniformBox


@dataclass(frozen=True)
class Module:
    """A named group of encoding dimensions and the sampler of goals in them."""

    name: str
    dims: tuple[int, ...]
    sampler: GoalSampler


class GoalSpace(Protocol):
    name: str
    dim: int
    modules: tuple[Module, ...]

    def encode(self, outcome: Outcome) -> np.ndarray:
        """(N,) outcomes -> (N, dim) float64 encodings."""
        ...

    def describe(self) -> dict:
        """JSON-able description for the run record."""
        ...


class EngineeredGoalSpace:
    """The hand-designed goal space of RGE-EFR / MGE-EFR: s = (d_x, d_y, b_x, b_y) at the end of the episode."""

    labels = ("distractor_x", "distractor_y", "ball_x", "ball_y")

    def __init__(self, *, modular: bool = False, low: float = -1.0, high: float = 1.0) -> None:
        self.name = "efr-modular" if modular else "efr-flat"
        self.dim = 4
        self.low, self.high = low, high
        if modular:
            self.modules = (
                Module("distractor", (0, 1), UniformBox(2, low, high)),
                Module("ball", (2, 3), UniformBox(2, low, high)),
            )
        else:
            self.modules = (Module("distractor+ball", (0, 1, 2, 3), UniformBox(4, low, high)),)

    def encode(self, outcome: Outcome) -> np.ndarray:
        return np.concatenate((outcome.distractor, outcome.ball), axis=1)

    def describe(self) -> dict:
        return {
            "name": self.name,
            "dim": self.dim,
            "labels": list(self.labels),
            "modules": [{"name": m.name, "dims": list(m.dims), "sampler": m.sampler.describe()} for m in self.modules],
        }
