"""The simulated overhead webcam: renders the arena, the ball and the arm as the real webcam sees them.

Rendering is cheap (a few µs a frame without noise): the static background (table, board, arena annulus, robot
base) is drawn once per configuration and copied; then the ball and the arm are drawn with OpenCV primitives, the
arm above the ball so that it can hide it, as on the real arena (the paper's tracking failures). Frames, colours
and geometry are those of ``imgep.vision.camera.CameraConfig``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import lru_cache

import cv2
import numpy as np

from imgep.vision.camera import CameraConfig, world_to_pixel

SceneSource = Callable[[], tuple[np.ndarray, np.ndarray | None]]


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
