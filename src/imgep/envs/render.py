"""The agent's observation of Arm-2-Balls states: :func:`render_observations` draws a batch of small RGB images
(default 64x64) of the ball (yellow disk) and the distractor (blue disk, drawn over the ball) on a black
background. The arm is not drawn. Pure numpy, batched, anti-aliased. (``imgep.envs.human_view`` draws the larger
picture for people, in the same conventions.)

Conventions (shared by both): world coordinates ``x, y`` in ``[-1, 1]``; ``size / 2`` pixels per world unit
with the world origin at the image centre, i.e. continuous pixel coordinates
``col = size/2 + size/2 * x`` and ``row = size/2 + size/2 * y`` (world ``+y`` points DOWN in the image).
Pixel ``(i, j)`` covers ``[i, i+1) x [j, j+1)``; its centre is ``(i + 0.5, j + 0.5)``.

Anti-aliasing: a disk of pixel radius ``r`` covers a pixel with
``a = clip(r - dist(pixel centre, disk centre) + 0.5, 0, 1)`` and is composited as
``new = old * (1 - a) + colour * a``, rounded to uint8 after each disk.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["as_point", "check_radius", "check_size", "render_observations"]

_CHUNK = 4096


# ----------------------------------------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------------------------------------
def _as_positions(value: object, name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (N, 2) or raise ValueError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot be converted to a float array ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (N, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values (nan or inf)")
    return arr


def as_point(value: object, name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (2,) or raise ValueError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot be converted to a float array ({exc})") from None
    if arr.shape != (2,):
        raise ValueError(f"{name}: expected shape (2,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values (nan or inf)")
    return arr


def check_size(size: object, name: str = "size") -> int:
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise ValueError(f"{name}: expected a positive integer, got {size!r}")
    return int(size)


def check_radius(radius: object, name: str) -> float:
    try:
        r = float(radius)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a positive finite number, got {radius!r}") from None
    if not math.isfinite(r) or r <= 0.0:
        raise ValueError(f"{name}: expected a positive finite number, got {radius!r}")
    return r


def _check_colour(colour: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(colour, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 3 values in [0, 255], got {colour!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr < 0) or np.any(arr > 255):
        raise ValueError(f"{name}: expected 3 values in [0, 255], got {colour!r}")
    return arr


# ----------------------------------------------------------------------------------------------------------
# agent observation
# ----------------------------------------------------------------------------------------------------------
def _disk_window(
    centres: np.ndarray, r_px: float, size: int, base: np.ndarray, trash: int
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel window of a batch of disks.

    Args:
        centres: (M, 2) world positions (x, y).
        r_px: disk radius in pixels.
        size: image side in pixels.
        base: (M,) int64 flat pixel offset of each image in the output buffer.
        trash: flat pixel index used for window pixels that fall outside the image.

    Returns:
        flat: (M, k, k) int64 flat pixel indices (out-of-image pixels -> ``trash``).
        cover: (M, k, k) float64 coverage in [0, 1].
    """
    half = size / 2.0
    # Clip far-away centres (finite but huge) to a range where the disk is still fully invisible;
    # keeps the integer conversion safe and does not change the picture.
    lim = r_px + 2.0
    col_c = np.clip(half + half * centres[:, 0], -lim, size + lim)
    row_c = np.clip(half + half * centres[:, 1], -lim, size + lim)
    # Pixels with non-zero coverage satisfy c - r - 1 < j < c + r: at most ceil(2r + 1) integers.
    k = math.ceil(2.0 * r_px + 1.0)
    offs = np.arange(k)
    col0 = np.floor(col_c - r_px - 1.0).astype(np.int64) + 1
    row0 = np.floor(row_c - r_px - 1.0).astype(np.int64) + 1
    cols = col0[:, None] + offs  # (M, k)
    rows = row0[:, None] + offs  # (M, k)
    dx2 = np.square(cols + 0.5 - col_c[:, None])
    dy2 = np.square(rows + 0.5 - row_c[:, None])
    dist = np.sqrt(dy2[:, :, None] + dx2[:, None, :])
    cover = np.clip(r_px - dist + 0.5, 0.0, 1.0)
    col_ok = (cols >= 0) & (cols < size)
    row_ok = (rows >= 0) & (rows < size)
    flat = (base[:, None, None] + rows[:, :, None] * size) + cols[:, None, :]
    ok = row_ok[:, :, None] & col_ok[:, None, :]
    flat = np.where(ok, flat, trash)
    return flat, cover


def render_observations(
    ball: np.ndarray,
    distractor: np.ndarray,
    *,
    size: int = 64,
    ball_radius: float = 0.17,
    distractor_radius: float = 0.15,
    ball_colour: Sequence[float] = (255, 255, 0),
    distractor_colour: Sequence[float] = (0, 0, 255),
) -> np.ndarray:
    """Render a batch of agent observations.

    Args:
        ball: (N, 2) float world positions (x, y) of the ball.
        distractor: (N, 2) float world positions (x, y) of the distractor.
        size: image side in pixels (scale ``size / 2`` px per world unit, origin at the centre, +y down).
        ball_radius: ball radius in world units.
        distractor_radius: distractor radius in world units.
        ball_colour: RGB colour of the ball (3 values in [0, 255]).
        distractor_colour: RGB colour of the distractor (drawn after, i.e. over, the ball).

    Returns:
        (N, size, size, 3) uint8 RGB images on a black background.

    Raises:
        ValueError: on malformed shapes, non-finite positions or bad options.
    """
    ball_arr = _as_positions(ball, "ball")
    dist_arr = _as_positions(distractor, "distractor")
    if ball_arr.shape[0] != dist_arr.shape[0]:
        raise ValueError(f"distractor: batch size {dist_arr.shape[0]} differs from ball batch size {ball_arr.shape[0]}")
    size = check_size(size)
    rb = check_radius(ball_radius, "ball_radius") * size / 2.0
    rd = check_radius(distractor_radius, "distractor_radius") * size / 2.0
    cb = _check_colour(ball_colour, "ball_colour")
    cd = _check_colour(distractor_colour, "distractor_colour")

    n = ball_arr.shape[0]
    npix = size * size
    # One extra "trash" pixel at the end receives writes of window pixels outside the image.
    buf = np.zeros((n * npix + 1, 3), dtype=np.uint8)
    trash = n * npix
    ball_vals = np.ascontiguousarray(cb)  # (3,)
    for start in range(0, n, _CHUNK):
        stop = min(start + _CHUNK, n)
        base = np.arange(start, stop, dtype=np.int64) * npix
        # Ball onto black: old = 0, so new = colour * a.
        flat, cover = _disk_window(ball_arr[start:stop], rb, size, base, trash)
        buf[flat] = (cover[..., None] * ball_vals + 0.5).astype(np.uint8)
        # Distractor over whatever is there.
        flat, cover = _disk_window(dist_arr[start:stop], rd, size, base, trash)
        a = cover[..., None]
        old = buf[flat]
        buf[flat] = (old * (1.0 - a) + cd * a + 0.5).astype(np.uint8)
    return buf[:trash].reshape(n, size, size, 3)
