"""Goal samplers and the learning-progress choice of module (spec section 3.1).

``GoalSampler.sample(rng)`` draws one goal in a module's coordinates. ``ModuleChooser`` picks the module a block
of episodes targets: ε-uniform, otherwise proportional to each module's interest |EMA of competence progress|.

``RareGoals`` (beyond the paper: the rarity-biased goal selection its Discussion envisions) follows the archive as
it grows: before each draw the schedule asks it whether it is ``stale`` and, every ``rare_refit`` new episodes,
refits it on the module's archived encodings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from imgep import portable
from imgep.configs import setting
from imgep.errors import check_settings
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


@dataclass(frozen=True)
class RareConfig:
    """The rarity-biased sampler's settings (``--goal-sampler rare``); defaults are Skew-Fit's α = -1 (Pong et al.
    2020) on Scott's bandwidth."""

    rare_exponent: float = setting(-1.0, "α: goals weigh by the archive density raised to α (< 0: rare first)")
    rare_bandwidth: float = setting(1.0, "kernel width, in units of Scott's rule on each dimension's spread")
    rare_refit: int = setting(500, "archived episodes between refits of the skewed density")
    rare_points: int = setting(2000, "at most this many archived encodings (evenly spaced) enter the density")

    def __post_init__(self) -> None:
        check_settings(
            {
                "rare_exponent": (math.isfinite(self.rare_exponent) and self.rare_exponent <= 0, "must be <= 0"),
                "rare_bandwidth": (math.isfinite(self.rare_bandwidth) and self.rare_bandwidth > 0, "must be > 0"),
                "rare_refit": (self.rare_refit > 0, "must be a positive integer"),
                "rare_points": (self.rare_points > 1, "must be an integer > 1"),
            },
            self,
        )  # fmt: skip


class RareGoals:
    """Goals biased toward rarely reached outcomes: the skewed density q(g) ∝ Σ_i w_i K_h(g − x_i) over archived
    encodings x_i (n, d) with weights w_i ∝ p̂(x_i)^α, p̂ the Gaussian kernel density of the archive itself.

    With α = 0 it is the archive's kernel density (the KDE sampler's γ); α = -1 flattens it toward uniform over the
    region reached (Skew-Fit). Goals are clipped to [low, high]. The bandwidth per dimension is ``rare_bandwidth`` ×
    Scott's factor n^(-1/(d+4)) × the dimension's standard deviation (0 spread: 1e-3). Every float is computed by
    elementwise operations, ``math.fsum`` and ``imgep.portable.exp``, so the goals are the same on every CPU.
    """

    def __init__(self, dim: int, low: float | np.ndarray, high: float | np.ndarray, config: RareConfig) -> None:
        self.dim, self.low, self.high, self.config = dim, low, high, config
        self.points: np.ndarray | None = None  # (m, d) the density's centres
        self.cdf: np.ndarray | None = None  # (m,) cumulative weights
        self.width: np.ndarray | None = None  # (d,) bandwidth
        self.fitted_on = 0
        self.fits = 0

    def stale(self, n: int) -> bool:
        """Whether an archive of ``n`` episodes calls for a refit: ``rare_refit`` added since the last, or none yet."""
        return self.points is None or n - self.fitted_on >= self.config.rare_refit

    def fit(self, archive: np.ndarray) -> None:
        """Fit the skewed density on archived encodings, dimension-major (d, n)."""
        n, cap = archive.shape[1], self.config.rare_points
        rows = np.arange(n) if n <= cap else (np.arange(cap) * n) // cap  # evenly spaced, first row included
        points = np.ascontiguousarray(archive[:, rows].T, dtype=np.float64)  # (m, d)
        self.width = _bandwidth(points, self.config.rare_bandwidth)
        density = kernel_density(points, points, self.width)
        weights = _skew(density, self.config.rare_exponent)
        self.points, self.cdf = points, np.cumsum(weights)
        self.fitted_on, self.fits = n, self.fits + 1

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        if self.points is None:
            raise RuntimeError("RareGoals: fit() it on the archive before sampling")
        i = int(np.searchsorted(self.cdf, rng.random() * self.cdf[-1], side="right"))
        i = min(i, len(self.points) - 1)
        goal = self.points[i] + self.width * rng.standard_normal(self.dim)
        return np.clip(goal, self.low, self.high)

    def weights(self) -> np.ndarray:
        """(m,) the normalised weight of each centre of the last fit."""
        w = np.diff(self.cdf, prepend=0.0)
        return w / self.cdf[-1]

    def describe(self) -> dict:
        return {"kind": "rare", "dim": self.dim, "low": np.asarray(self.low).tolist(),
                "high": np.asarray(self.high).tolist(), "exponent": self.config.rare_exponent,
                "bandwidth": self.config.rare_bandwidth, "refit": self.config.rare_refit,
                "points": self.config.rare_points, "fits": self.fits, "fitted_on": self.fitted_on}  # fmt: skip


def _skew(density: np.ndarray, alpha: float) -> np.ndarray:
    """density^α: exact IEEE operations for α in {0, -0.5, -1}; libm's pow otherwise (its last bit may differ
    between CPUs, which changes a draw only when the uniform number falls within an ulp of a weight's edge)."""
    if alpha == 0:
        return np.ones_like(density)
    if alpha == -1:
        return 1.0 / density
    if alpha == -0.5:
        return 1.0 / np.sqrt(density)
    return np.power(density, alpha)


def _bandwidth(points: np.ndarray, scale: float) -> np.ndarray:
    """(d,) Scott's rule per dimension of (m, d) points, times ``scale``; sums by math.fsum (exactly rounded)."""
    m, d = points.shape
    columns = points.T.tolist()
    spread = []
    for col in columns:
        mean = math.fsum(col) / m
        var = math.fsum((v - mean) * (v - mean) for v in col) / max(m - 1, 1)
        spread.append(math.sqrt(var) if var > 0 else 1e-3)
    factor = float(f"{m ** (-1.0 / (d + 4)):.9g}")  # rounded: libm's pow may differ in its last bit between CPUs
    return np.array(spread) * (factor * scale)


def kernel_density(queries: np.ndarray, points: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Unnormalised Gaussian kernel density Σ_j exp(-½ Σ_d ((q_d − x_jd) / h_d)²) at each of (k, d) ``queries`` over
    (m, d) ``points``: (k,). Distances summed in dimension order, densities over points in their order, one
    elementwise addition each (blocks of points at once measured slower: the temporaries outweigh the calls)."""
    q = (queries / width).T.copy()  # (d, k)
    x = points / width  # (m, d)
    total = np.zeros(q.shape[1])
    for row in x:
        total += portable.exp(np.maximum(-0.5 * squared_distances(q, row), -700.0))
    return total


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
