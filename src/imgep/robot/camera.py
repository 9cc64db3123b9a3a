"""The overhead webcam: a synthetic renderer of the arena, the VAE's 64×64 observation, and the camera interface.

World frame (shared with the physics): top-down, the robot base at the origin = the arena centre, x and y in
millimetres, z up in millimetres. The camera is an orthographic top-down view centred on the arena (z only decides
the drawing order), so a world point maps to continuous pixel coordinates

    u = cx + s·x    (column, to the right)
    v = cy − s·y    (row; image rows go down, so world +y points UP in the image)

with s in px/mm. Pixel coordinates follow OpenCV: the centre of pixel (row i, column j) is (u, v) = (j, i).

Frames are 176×144 (QCIF, what the authors' webcam delivered) BGR uint8, the order OpenCV cameras deliver. The VAE
sees the centre 128×128 crop (rows 8:136, cols 24:152) resized to 64×64 with INTER_AREA, in RGB order.

Rendering is cheap (a few µs a frame without noise): the static background (table, board, arena annulus, robot
base) is drawn once per configuration and copied; then the ball and the arm are drawn with OpenCV primitives, the
arm above the ball so that it can hide it, as on the real arena (the paper's tracking failures).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from imgep.errors import check_settings

__all__ = [
    "Camera",
    "CameraConfig",
    "SyntheticCamera",
    "observation",
    "observations",
    "pixel_to_world",
    "render_frame",
    "world_to_pixel",
]

Colour = tuple[int, int, int]
SceneSource = Callable[[], tuple[np.ndarray, np.ndarray | None]]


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
# rendering
# ----------------------------------------------------------------------------------------------------------
def render_frame(
    ball_xy_mm: np.ndarray,
    arm_points_mm: np.ndarray | None,
    config: CameraConfig,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """One raw webcam frame, (height, width, 3) uint8 BGR (default (144, 176, 3)).

    ``ball_xy_mm`` is the ball centre (2,) in mm; ``arm_points_mm`` the arm's (K, 3) chain in mm from the forward
    kinematics (shoulder, m3, m4, m5, m6 origins, tool tip), or None for no arm. Links join consecutive points,
    the last one drawn as the wider head; every point but the tip carries an XL-320 body. The arm's parts are
    drawn lowest first and all above the ball (a part overlapping the ball from above must be higher than it).
    Sensor noise and lighting jitter are applied only when ``rng`` is given and their σ is > 0.
    """
    frame = _background(config).copy()
    k = 1 << config.draw_shift_bits
    s, (cx, cy) = config.scale_px_per_mm, config.centre_px
    bx, by = float(ball_xy_mm[0]), float(ball_xy_mm[1])
    centre = (round((cx + s * bx) * k), round((cy - s * by) * k))
    cv2.circle(frame, centre, round(s * config.ball_radius_mm * k), config.ball_bgr, -1, cv2.LINE_AA,
               config.draw_shift_bits)  # fmt: skip
    if arm_points_mm is not None:
        _draw_arm(frame, np.asarray(arm_points_mm, dtype=np.float64), config)
    return _degrade(frame, config, rng)


def _draw_arm(frame: np.ndarray, points_mm: np.ndarray, config: CameraConfig) -> None:
    """Draw the (K, 3) arm chain (mm) into ``frame`` in place: links and motor bodies sorted by height."""
    if points_mm.ndim != 2 or points_mm.shape[1] != 3 or len(points_mm) < 2:
        raise ValueError(f"arm_points_mm: expected shape (K >= 2, 3), got {points_mm.shape}")
    k, shift = 1 << config.draw_shift_bits, config.draw_shift_bits
    s = config.scale_px_per_mm
    uv = np.rint(world_to_pixel(points_mm[:, :2], config) * k).astype(np.int64).tolist()
    z = points_mm[:, 2].tolist()
    n_links = len(uv) - 1
    parts = []  # (height mm, draw order at equal height, kind, index)
    for i in range(n_links):
        parts.append((0.5 * (z[i] + z[i + 1]), 0, "link", i))
    if config.motor_radius_mm > 0:
        parts.extend((z[i], 1, "motor", i) for i in range(n_links))
    motor_radius = round(s * config.motor_radius_mm * k)
    for _, _, kind, i in sorted(parts):
        if kind == "motor":
            cv2.circle(frame, uv[i], motor_radius, config.motor_bgr, -1, cv2.LINE_AA, shift)
            continue
        half = config.head_half_width_mm if i == n_links - 1 else config.link_half_width_mm
        thickness = max(1, round(2 * half * s))  # OpenCV line thickness is whole pixels
        cv2.line(frame, uv[i], uv[i + 1], config.link_bgr, thickness, cv2.LINE_AA, shift)


def _degrade(frame: np.ndarray, config: CameraConfig, rng: np.random.Generator | None) -> np.ndarray:
    """Blur, lighting gain and sensor noise, in the order light meets them; returns a (H, W, 3) uint8 frame."""
    if config.blur_sigma_px > 0:
        frame = cv2.GaussianBlur(frame, (0, 0), config.blur_sigma_px)
    if rng is None:
        return frame
    if config.gain_jitter > 0:
        # scaling B, G and R alike scales V = max(B, G, R) and leaves H and S unchanged (up to saturation at 255)
        gain = max(0.0, 1.0 + config.gain_jitter * float(rng.standard_normal()))
        frame = cv2.convertScaleAbs(frame, alpha=gain)
    if config.noise_sigma > 0:
        # drawing the normals dominates (≈0.7 ms a frame on a slow core); cv2.add rounds and saturates to uint8
        noise = rng.standard_normal(frame.shape, dtype=np.float32)
        noise *= config.noise_sigma
        frame = cv2.add(frame, noise, dtype=cv2.CV_8U)
    return frame


@lru_cache(maxsize=16)
def _background(config: CameraConfig) -> np.ndarray:
    """The static scene, (H, W, 3) uint8 BGR, read-only: table, board, arena annulus and robot base."""
    frame = np.empty((config.height, config.width, 3), dtype=np.uint8)
    frame[:] = config.table_bgr
    k, shift = 1 << config.draw_shift_bits, config.draw_shift_bits
    s, (cx, cy) = config.scale_px_per_mm, config.centre_px
    half = 0.5 * config.board_size_mm * s
    corners = np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half],
                        [cx - half, cy + half]])  # fmt: skip
    cv2.fillConvexPoly(frame, np.rint(corners * k).astype(np.int32), config.board_bgr, cv2.LINE_AA, shift)
    centre = (round(cx * k), round(cy * k))
    for radius_mm, colour in ((config.arena_outer_mm, config.arena_bgr), (config.arena_inner_mm, config.board_bgr),
                              (config.base_radius_mm, config.base_bgr)):  # fmt: skip
        if radius_mm > 0:
            cv2.circle(frame, centre, round(radius_mm * s * k), colour, -1, cv2.LINE_AA, shift)
    frame.setflags(write=False)
    return frame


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


class SyntheticCamera:
    """A :class:`Camera` rendering the scene that ``scene_source()`` returns at each read.

    ``scene_source() -> (ball_xy_mm (2,), arm_points_mm (K, 3) or None)`` gives the state at capture time (e.g. the
    simulator's current state); ``rng`` drives the sensor noise and lighting jitter; ``clock`` returns ns.
    """

    def __init__(
        self,
        config: CameraConfig,
        scene_source: SceneSource,
        rng: np.random.Generator | None = None,
        *,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config, self.scene_source, self.rng, self.clock = config, scene_source, rng, clock

    def read(self) -> tuple[int, np.ndarray]:
        """The capture time in ns and the rendered (H, W, 3) uint8 BGR frame."""
        t = self.clock()
        ball, arm = self.scene_source()
        return t, render_frame(ball, arm, self.config, self.rng)
