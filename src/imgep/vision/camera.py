"""The overhead webcam's geometry, the VAE's 64×64 observation of a frame, and the camera interface.

World frame (shared with the physics): top-down, the robot base at the origin = the arena centre, x and y in
millimetres, z up in millimetres. The camera is an orthographic top-down view centred on the arena (z only decides
the drawing order), so a world point maps to continuous pixel coordinates

    u = cx + s·x    (column, to the right)
    v = cy − s·y    (row; image rows go down, so world +y points UP in the image)

with s in px/mm. Pixel coordinates follow OpenCV: the centre of pixel (row i, column j) is (u, v) = (j, i).

Frames are 176×144 (QCIF, what the authors' webcam delivered) BGR uint8, the order OpenCV cameras deliver. The VAE
sees the centre 128×128 crop (rows 8:136, cols 24:152) resized to 64×64 with INTER_AREA, in RGB order. The
simulator's renderer of such frames is ``imgep.envs.ergojr.camera``; the real ones are in ``imgep.hardware``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from imgep.errors import check_settings

__all__ = ["Camera", "CameraConfig", "observation", "observations", "pixel_to_world", "world_to_pixel"]

Colour = tuple[int, int, int]


@dataclass(frozen=True)
class CameraConfig:
    """Every constant of the synthetic webcam; geometry from the APEX arena files (spec robot.md §2.1, §2.6).

    Colours are BGR uint8 triples (OpenCV's order); the comments give the RGB the spec names. All of them fall
    inside (ball, arena) or outside (everything else) the APEX HSV thresholds.
    """

    width: int = 176  # px, QCIF as the authors' webcam delivered
    height: int = 144  # px
    scale_px_per_mm: float = 0.267  # the 450 mm arena fills ≈120 px of the 128 px crop (estimate)
    centre_px: tuple[float, float] = (88.0, 72.0)  # (u, v) of the arena centre = world origin, the image centre
    board_size_mm: float = 610.0  # square laser-cut board; the table shows around it
    table_bgr: Colour = (90, 90, 90)  # dark grey table beyond the board (estimate)
    board_bgr: Colour = (200, 200, 200)  # light grey
    arena_bgr: Colour = (200, 110, 40)  # RGB (40, 110, 200) blue, HSV (107, 204, 200)
    arena_inner_mm: float = 43.0  # the printed annulus covers r = 43..231 mm
    arena_outer_mm: float = 231.0
    ball_bgr: Colour = (0, 255, 204)  # RGB (204, 255, 0) optic yellow, HSV (36, 255, 255)
    ball_radius_mm: float = 33.5  # ITF tennis ball, Ø 65.4–68.6 mm
    base_bgr: Colour = (50, 50, 50)  # dark robot base disc (estimate)
    base_radius_mm: float = 28.0  # the base mount circle of board.svg
    link_bgr: Colour = (235, 235, 235)  # white/light grey printed links
    link_half_width_mm: float = 12.0  # (estimate)
    head_half_width_mm: float = 15.0  # the last link, m6 → tool tip (estimate)
    motor_bgr: Colour = (40, 40, 40)  # dark grey XL-320 bodies
    motor_radius_mm: float = 13.0  # disc drawn at each joint for an XL-320 body, 24 × 36 mm (estimate)
    noise_sigma: float = 0.0  # σ of additive Gaussian sensor noise, in grey levels (0 = off)
    gain_jitter: float = 0.0  # σ of a per-frame brightness gain 1 + σ·N(0, 1) on V (0 = off)
    blur_sigma_px: float = 0.0  # σ of a Gaussian defocus blur, px (0 = off)
    draw_shift_bits: int = 4  # fractional bits of OpenCV's sub-pixel drawing (1/16 px)
    crop_rows: tuple[int, int] = (8, 136)  # the VAE's centre 128×128 crop, [start, stop)
    crop_cols: tuple[int, int] = (24, 152)
    observation_size: int = 64  # px, the VAE's input side

    def __post_init__(self) -> None:
        (r0, r1), (c0, c1) = self.crop_rows, self.crop_cols
        colours = {name: (_is_colour(getattr(self, name)), "must be a BGR triple in 0..255") for name in _COLOURS}
        check_settings(
            {
                "width": (self.width > 0, "must be a positive integer"),
                "height": (self.height > 0, "must be a positive integer"),
                "scale_px_per_mm": (self.scale_px_per_mm > 0, "must be > 0"),
                "centre_px": (len(self.centre_px) == 2, "must be a (u, v) pair"),
                "board_size_mm": (self.board_size_mm > 0, "must be > 0"),
                "arena_inner_mm": (0 <= self.arena_inner_mm < self.arena_outer_mm, "must be in [0, arena_outer_mm)"),
                "ball_radius_mm": (self.ball_radius_mm > 0, "must be > 0"),
                "base_radius_mm": (self.base_radius_mm >= 0, "must be >= 0"),
                "link_half_width_mm": (self.link_half_width_mm > 0, "must be > 0"),
                "head_half_width_mm": (self.head_half_width_mm > 0, "must be > 0"),
                "motor_radius_mm": (self.motor_radius_mm >= 0, "must be >= 0"),
                "noise_sigma": (self.noise_sigma >= 0, "must be >= 0"),
                "gain_jitter": (self.gain_jitter >= 0, "must be >= 0"),
                "blur_sigma_px": (self.blur_sigma_px >= 0, "must be >= 0"),
                "draw_shift_bits": (0 <= self.draw_shift_bits <= 8, "must be an integer in [0, 8]"),
                "crop_rows": (0 <= r0 < r1 <= self.height, "must be 0 <= start < stop <= height"),
                "crop_cols": (0 <= c0 < c1 <= self.width, "must be 0 <= start < stop <= width"),
                "observation_size": (self.observation_size > 0, "must be a positive integer"),
                **colours,
            },
            self,
        )


_COLOURS = ("table_bgr", "board_bgr", "arena_bgr", "ball_bgr", "base_bgr", "link_bgr", "motor_bgr")


def _is_colour(value: object) -> bool:
    return isinstance(value, tuple) and len(value) == 3 and all(isinstance(c, int) and 0 <= c <= 255 for c in value)


# ----------------------------------------------------------------------------------------------------------
# geometry
# ----------------------------------------------------------------------------------------------------------
def world_to_pixel(xy_mm: np.ndarray, config: CameraConfig) -> np.ndarray:
    """World (..., 2) float positions in mm -> (..., 2) float64 continuous pixel coordinates (u column, v row)."""
    xy = np.asarray(xy_mm, dtype=np.float64)
    s, (cx, cy) = config.scale_px_per_mm, config.centre_px
    return np.stack([cx + s * xy[..., 0], cy - s * xy[..., 1]], axis=-1)


def pixel_to_world(uv_px: np.ndarray, config: CameraConfig) -> np.ndarray:
    """Pixel (..., 2) float coordinates (u column, v row) -> (..., 2) float64 world positions in mm (z = 0 plane)."""
    uv = np.asarray(uv_px, dtype=np.float64)
    s, (cx, cy) = config.scale_px_per_mm, config.centre_px
    return np.stack([(uv[..., 0] - cx) / s, (cy - uv[..., 1]) / s], axis=-1)


# ----------------------------------------------------------------------------------------------------------
# the VAE's observation
# ----------------------------------------------------------------------------------------------------------
def observation(frame_bgr: np.ndarray, config: CameraConfig | None = None) -> np.ndarray:
    """The VAE's input from one raw frame: (H, W, 3) uint8 BGR -> (S, S, 3) uint8 RGB (default S = 64).

    The config's centre crop (rows 8:136, cols 24:152), area-averaged down to S×S, then BGR → RGB.
    """
    cfg = config or CameraConfig()
    if frame_bgr.shape != (cfg.height, cfg.width, 3):
        raise ValueError(f"frame_bgr: expected shape {(cfg.height, cfg.width, 3)}, got {frame_bgr.shape}")
    (r0, r1), (c0, c1) = cfg.crop_rows, cfg.crop_cols
    size = cfg.observation_size
    small = cv2.resize(frame_bgr[r0:r1, c0:c1], (size, size), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(small, cv2.COLOR_BGR2RGB)


def observations(frames_bgr: np.ndarray, config: CameraConfig | None = None) -> np.ndarray:
    """Batched :func:`observation`: (N, H, W, 3) uint8 BGR -> (N, S, S, 3) uint8 RGB."""
    cfg = config or CameraConfig()
    if frames_bgr.ndim != 4:
        raise ValueError(f"frames_bgr: expected shape (N, {cfg.height}, {cfg.width}, 3), got {frames_bgr.shape}")
    out = np.empty((len(frames_bgr), cfg.observation_size, cfg.observation_size, 3), dtype=np.uint8)
    for i, frame in enumerate(frames_bgr):
        out[i] = observation(frame, cfg)
    return out


# ----------------------------------------------------------------------------------------------------------
# cameras
# ----------------------------------------------------------------------------------------------------------
@runtime_checkable
class Camera(Protocol):
    """A source of timestamped frames: the webcam on hardware, the renderer in simulation."""

    def read(self) -> tuple[int, np.ndarray]:
        """The capture time (``time.monotonic_ns()``, ns) and the newest frame, (H, W, 3) uint8 BGR."""
        ...
