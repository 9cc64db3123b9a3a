"""Goal samplers and the learning-progress choice of module (spec section 3.1).

``GoalSampler.sample(rng)`` draws one goal in a module's coordinates. ``ModuleChooser`` picks the module a block
of episodes targets: ε-uniform, otherwise proportional to each module's interest |EMA of competence progress|.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from imgep.metapolicy import squared_distances


class GoalSampler(Protocol):
    dim: int

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One goal, shape (dim,)."""
        ...

    def describe(self) -> dict: ...


class UniformBox:
    """Goals uniform in [low, high]^dim (explauto's RandomInterest)."""

    def __init__(self, dim: int, low: float | np.ndarray = -1.0, high: float | np.ndarray = 1.0) -> None:
        self.dim, self.low, self.high = dim, low, high  # scalars, or (dim,) bounds per dimension

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.low, self.high, self.dim)

    def describe(self) -> dict:
        return {"kind": "uniform", "dim": self.dim, "low": np.asarray(self.low).tolist(),
                "high": np.asarray(self.high).tolist()}  # fmt: skip


class ClippedNormal:
    """Goals from the VAE prior N(0, I) clipped to [-bound, bound] (the authors' 'normal' interest model)."""

    def __init__(self, dim: int, bound: float = 2.5) -> None:
        self.dim, self.bound = dim, bound

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return np.clip(rng.standard_normal(self.dim), -self.bound, self.bound)

    def describe(self) -> dict:
        return {"kind": "normal", "dim": self.dim, "bound": self.bound}


class KernelDensity:
    """Goals from a Gaussian KDE of encoded outcomes (Algorithm 2's estimate of γ), clipped to ±bound.

    ``codes`` (n, dim) are the encodings the density is fitted on; Scott's rule sets the bandwidth.
    """

    def __init__(self, codes: np.ndarray, bound: float = 2.5) -> None:
        from scipy.stats import gaussian_kde

        self.dim, self.bound, self.n_fitted = codes.shape[1], bound, len(codes)
        self._kde = gaussian_kde(codes.T)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return np.clip(self._kde.resample(1, seed=rng)[:, 0], -self.bound, self.bound)

    def describe(self) -> dict:
        return {"kind": "kde", "dim": self.dim, "bound": self.bound, "fitted_on": self.n_fitted}


class ModuleChooser:
    """Learning-progress interest per module and the ε-greedy proportional choice among modules.

    For each exploit update of module m with goal g and reached outcome s: find the earlier goal of m nearest
    to g and the outcome s_old it reached; the progress sample is c(g, s) - c(g, s_old) with competence
    c(g, s) = -min(‖g - s‖, competence_max); P_m <- P_m + (p - P_m) / window; interest_m = |P_m|.
    The first goal of a module has no earlier goal and only enters the archive.
    """

    def __init__(
        self,
        n_modules: int,
        *,
        capacity: int,
        dims: list[int],
        epsilon: float = 0.1,
        window: int = 1000,
        initial_interest: float = 1e-5,
        competence_max: float = 2.0,
    ) -> None:
        self.n_modules, self.epsilon, self.window = n_modules, epsilon, window
        self.competence_max = competence_max
        self.progress = np.full(n_modules, float(initial_interest))
        self._goals = [np.empty((capacity, d)) for d in dims]
        self._reached = [np.empty((capacity, d)) for d in dims]
        self._count = np.zeros(n_modules, dtype=np.int64)

    @property
    def interest(self) -> np.ndarray:
        """(M,) current interest of each module."""
        return np.abs(self.progress)

    def choose(self, rng: np.random.Generator) -> int:
        """Module index; a single module is chosen without drawing from ``rng``."""
        if self.n_modules == 1:
            return 0
        interest = self.interest
        if rng.random() < self.epsilon or interest.sum() <= 0:
            return int(rng.integers(self.n_modules))
        return int(rng.choice(self.n_modules, p=interest / interest.sum()))

    def update(self, module: int, goal: np.ndarray, reached: np.ndarray) -> None:
        """Record that targeting ``goal`` (d,) in ``module`` reached ``reached`` (d,)."""
        n = self._count[module]
        goals, outcomes = self._goals[module], self._reached[module]
        if n > 0:
            nearest = np.argmin(squared_distances(goals[:n].T, goal))
            sample = self._competence(goal, reached) - self._competence(goal, outcomes[nearest])
            self.progress[module] += (sample - self.progress[module]) / self.window
        goals[n], outcomes[n] = goal, reached
        self._count[module] = n + 1

    def _competence(self, goal: np.ndarray, reached: np.ndarray) -> float:
        distance2 = 0.0  # summed in dimension order, as squared_distances does (no BLAS, no compensated sum())
        for g, r in zip(goal.tolist(), reached.tolist(), strict=True):
            distance2 += (g - r) * (g - r)
        return -min(math.sqrt(distance2), self.competence_max)
