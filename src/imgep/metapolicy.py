"""Population-based meta-policy: exact nearest neighbour over reached encodings, plus Gaussian noise.

The archive grows in place (preallocated to the run's budget) and is stored dimension-major, so a query over a
module's dimensions touches contiguous memory and never rebuilds an index. Ties go to the earliest episode.
"""

from __future__ import annotations

import numpy as np


class NearestNeighbourPolicy:
    """Archive of (θ, encoding) pairs; proposes the θ whose encoding is nearest to a goal, perturbed."""

    def __init__(
        self, *, capacity: int, n_params: int, dim: int, noise: float, low: float = -1.0, high: float = 1.0
    ) -> None:
        self.noise, self.low, self.high = noise, low, high
        self.params = np.empty((capacity, n_params))
        self._codes = np.empty((dim, capacity))  # dimension-major copy of the encodings
        self._scratch = np.empty((1, capacity))
        self._norm_cache: dict[tuple[int, ...], tuple[np.ndarray, int]] = {}
        self.size = 0
        self._varied: set[tuple[int, ...]] = set()

    def add(self, params: np.ndarray, codes: np.ndarray) -> None:
        """Append (k, P) parameters and their (k, G) encodings."""
        stop = self.size + len(params)
        self.params[self.size : stop] = params
        self._codes[:, self.size : stop] = codes.T
        self.size = stop

    def varied(self, dims: tuple[int, ...]) -> bool:
        """Whether the archive holds two different encodings in ``dims`` (explauto's ``bootstrapped_s``)."""
        if dims not in self._varied:
            codes = self._codes[list(dims), : self.size]
            if self.size > 1 and (codes != codes[:, :1]).any():
                self._varied.add(dims)
        return dims in self._varied

    def nearest(
        self, goal: np.ndarray, dims: tuple[int, ...], start: int = 0, best: tuple[int, float] | None = None
    ) -> tuple[int, float]:
        """Index and squared distance of the archived encoding nearest to ``goal`` (d,) over ``dims``.

        Searches rows [start, size) and keeps ``best`` (from an earlier search of rows [0, start)) unless a
        newer row is strictly nearer, which equals a full search over [0, size). The candidate is found with
        ‖x‖² - 2 x·g (one BLAS call) and its distance recomputed exactly; only distances equal to ~1e-15
        relative could be ordered differently from a direct computation.
        """
        rows = self._rows(dims)
        codes = self._codes[rows, start : self.size]
        scores = self._scratch[0, : self.size - start]
        np.dot(goal, codes, out=scores)
        scores *= -2.0
        scores += self._norms(dims, rows)[start : self.size]
        i = int(np.argmin(scores))
        diff = codes[:, i] - goal
        dist = float(diff @ diff)
        if best is not None and not dist < best[1]:
            return best
        return start + i, dist

    def _rows(self, dims: tuple[int, ...]) -> slice | list[int]:
        """Consecutive dimensions as a slice, so the archive is read as a strided view, not copied."""
        if dims == tuple(range(dims[0], dims[0] + len(dims))):
            return slice(dims[0], dims[0] + len(dims))
        return list(dims)

    def _norms(self, dims: tuple[int, ...], rows: slice | list[int]) -> np.ndarray:
        """Squared norms of the archived encodings over ``dims``, extended to new rows as the archive grows."""
        norms, filled = self._norm_cache.get(dims, (None, 0))
        if norms is None:
            norms = np.empty(self._codes.shape[1])
        if filled < self.size:
            block = self._codes[rows, filled : self.size]
            norms[filled : self.size] = np.einsum("ij,ij->j", block, block)
        self._norm_cache[dims] = (norms, self.size)
        return norms

    def perturb(self, index: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """n noisy copies of θ[index]: clip(θ + N(0, σ² I)), shape (n, P)."""
        out = rng.standard_normal((n, self.params.shape[1]))
        out *= self.noise
        out += self.params[index]
        np.clip(out, self.low, self.high, out=out)
        return out
