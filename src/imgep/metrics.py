"""Exploration metrics. They read only true final ball positions, never a goal space.

Coverage is the fraction of cells of a regular grid over [low, high]² that at least one final ball position
falls in, bootstrap episodes included (spec section 6). Cells follow ``np.histogramdd``'s convention exactly:
half-open bins, the last bin closed on the right, points outside the box ignored.
"""

from __future__ import annotations

import numpy as np

DEFAULT_GRID = 30


def cell_indices(points: np.ndarray, grid: int = DEFAULT_GRID, low: float = -1.0, high: float = 1.0) -> np.ndarray:
    """Flat cell index of each (N, 2) point on a grid×grid partition of [low, high]², -1 outside. Shape (N,)."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {points.shape}")
    if grid < 1:
        raise ValueError(f"grid must be a positive number of cells per axis, got {grid}")
    edges = np.linspace(low, high, grid + 1)
    idx = np.searchsorted(edges, points, side="right") - 1
    idx[points == high] = grid - 1
    inside = ((idx >= 0) & (idx < grid)).all(axis=1)
    return np.where(inside, idx[:, 0] * grid + idx[:, 1], -1)


def coverage(points: np.ndarray, grid: int = DEFAULT_GRID, low: float = -1.0, high: float = 1.0) -> float:
    """Fraction of the grid×grid cells reached by the (N, 2) points."""
    cells = cell_indices(points, grid, low, high)
    return np.unique(cells[cells >= 0]).size / grid**2


def coverage_curve(
    points: np.ndarray,
    episodes: np.ndarray,
    grid: int = DEFAULT_GRID,
    low: float = -1.0,
    high: float = 1.0,
) -> np.ndarray:
    """Coverage of the first n points for each n in ``episodes`` (K,), in one pass. Returns (K,) floats."""
    cells = cell_indices(points, grid, low, high)
    first_visit = np.full(grid * grid, np.iinfo(np.int64).max)
    reached = cells >= 0
    np.minimum.at(first_visit, cells[reached], np.flatnonzero(reached))
    first_visit = np.sort(first_visit[first_visit < len(points)])
    return np.searchsorted(first_visit, np.asarray(episodes), side="left") / grid**2


def checkpoints(n_episodes: int, every: int = 100) -> np.ndarray:
    """Episode counts at which a curve is reported: every ``every`` episodes, and always the last one."""
    if every < 1:
        raise ValueError(f"checkpoint interval must be positive, got {every}")
    marks = np.arange(every, n_episodes + 1, every)
    if marks.size == 0 or marks[-1] != n_episodes:
        marks = np.append(marks, n_episodes)
    return marks


def coverage_record(
    ball: np.ndarray, low: float = -1.0, high: float = 1.0, grid: int = DEFAULT_GRID, every: int = 100
) -> dict:
    """The run record's coverage entry over [low, high]²: {"grid", "episodes", "ratio"} as plain JSON lists, and
    "bounds" where they are not the default [-1, 1]."""
    marks = checkpoints(len(ball), every)
    record = {"grid": grid, "episodes": marks.tolist(), "ratio": coverage_curve(ball, marks, grid, low, high).tolist()}
    return record if (low, high) == (-1.0, 1.0) else {**record, "bounds": [low, high]}


def reachable_ratio(reach: float = 1.0, grid: int = DEFAULT_GRID, low: float = -1.0, high: float = 1.0) -> float:
    """Fraction of the grid's cells that hold at least one point within ``reach`` of the origin.

    A cell [x0, x1] x [y0, y1] touches the disk when its point closest to the origin does; on a 30x30 grid over
    [-1, 1]^2 this is a little above the disk's area ratio π/4, because the boundary cells count whole.
    """
    edges = np.linspace(low, high, grid + 1)
    nearest = np.where((edges[:-1] <= 0) & (edges[1:] >= 0), 0.0, np.minimum(np.abs(edges[:-1]), np.abs(edges[1:])))
    return float((nearest[:, None] ** 2 + nearest[None, :] ** 2 <= reach**2).mean())
