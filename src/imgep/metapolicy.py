"""Population-based meta-policy: exact nearest neighbour over reached encodings, plus Gaussian noise.

The policy reads the run's archive in place (``imgep.history.History``: its parameters and its dimension-major
keys, preallocated to the budget), so a query over a module's dimensions touches contiguous memory, never rebuilds
an index and nothing is copied as the archive grows. Ties go to the earliest episode. Distances are
``squared_distances``: summed in dimension order by elementwise operations, so the neighbour found is the same on
every CPU (a BLAS product would round differently from one machine to another, and goal exploration amplifies a
changed neighbour into a changed run).
"""

from __future__ import annotations

import numpy as np


class NearestNeighbourPolicy:
    """Proposes the θ whose key is nearest to a goal, perturbed, over an archive it reads and does not own.

    ``params`` (capacity, P) and ``keys`` (D, capacity), one row per key dimension, are the archive's arrays; its
    rows [0, size) are filled, and ``grow(stop)`` says that rows up to ``stop`` now are.
    """

    def __init__(
        self, params: np.ndarray, keys: np.ndarray, *, noise: float, low: float = -1.0, high: float = 1.0
    ) -> None:
        if len(params) != keys.shape[1]:
            raise ValueError(f"policy: {len(params)} rows of parameters for {keys.shape[1]} keys")
        self.params, self.keys = params, keys
        self.noise, self.low, self.high = noise, low, high
        self.size = 0
        self._varied: set[tuple[int, ...]] = set()

    def grow(self, stop: int) -> None:
        """Rows [0, stop) of ``params`` and ``keys`` are now archived episodes."""
        self.size = stop

    def forget(self) -> None:
        """The archive's keys were rewritten (a goal space retrained): what was known of them is forgotten."""
        self._varied.clear()

    def varied(self, dims: tuple[int, ...]) -> bool:
        """Whether the archive holds two different keys in ``dims`` (explauto's ``bootstrapped_s``)."""
        if dims not in self._varied:
            codes = self.keys[list(dims), : self.size]
            if self.size > 1 and (codes != codes[:, :1]).any():
                self._varied.add(dims)
        return dims in self._varied

    def nearest(
        self, goal: np.ndarray, dims: tuple[int, ...], start: int = 0, best: tuple[int, float] | None = None
    ) -> tuple[int, float]:
        """Index and squared distance of the archived key nearest to ``goal`` (d,) over ``dims``.

        Searches rows [start, size) and keeps ``best`` (from an earlier search of rows [0, start)) unless a
        newer row is strictly nearer, which equals a full search over [0, size).
        """
        codes = self.keys[self._rows(dims), start : self.size]
        scores = squared_distances(codes, goal)
        i = int(np.argmin(scores))
        dist = float(scores[i])
        if best is not None and not dist < best[1]:
            return best
        return start + i, dist

    def _rows(self, dims: tuple[int, ...]) -> slice | list[int]:
        """Consecutive dimensions as a slice, so the archive is read as a strided view, not copied."""
        if dims == tuple(range(dims[0], dims[0] + len(dims))):
            return slice(dims[0], dims[0] + len(dims))
        return list(dims)

    def uniform(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n parameter vectors uniform in [low, high]^P: (n, P)."""
        return rng.uniform(self.low, self.high, (n, self.params.shape[1]))

    def repeat(self, index: int) -> np.ndarray:
        """θ[index] itself, without noise: (1, P), a copy."""
        return self.params[index][None].copy()

    def perturb(self, index: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """n noisy copies of θ[index]: clip(θ + N(0, σ² I)), shape (n, P)."""
        out = rng.standard_normal((n, self.params.shape[1]))
        out *= self.noise
        out += self.params[index]
        np.clip(out, self.low, self.high, out=out)
        return out


def squared_distances(points: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Σ_d (points[d] − goal[d])² for (D, S) points and a (D,) goal, summed in dimension order: (S,).

    All the differences and squares in two calls, then one addition per dimension: few calls, whatever D.
    """
    terms = points - goal[:, None]
    terms *= terms
    out = terms[0]
    for term in terms[1:]:
        out += term
    return out
