"""The authors' hand-crafted ball tracker (APEX poppimage ``nodes/utils.py`` ``BallTracker``), on OpenCV.

Pipeline, for the ball and for the arena alike: convert the frame to HSV, threshold it with ``inRange``, erode then
dilate (3×3 kernel, several iterations), take the largest external contour and its minimum enclosing circle, and
accept it when the circle's radius exceeds W·H/20000 px (ball) or W·H/2000 px (arena), W×H the frame size.

Differences from APEX, all deliberate:

* A failed detection reports ``detected=False`` with a NaN centre; the tracker keeps no state and never hands back
  an earlier centre (APEX kept the previous one, so its learner consumed stale states; spec pitfall 1).
* The centre is the enclosing circle's float centre (APEX cast it to int; ``round_centre`` restores that).
* A confidence: contour area / enclosing-circle area.
* The arena is meant to be found once at run start (:meth:`BallTracker.find_arena`) and then kept fixed.
* The input channel order is a setting. Pitfall 11: the APEX nodes disagreed on BGR vs RGB before HSV; converting
  with the wrong order swaps red and blue, which moves hue (the optic-yellow ball, H ≈ 36, reads as H ≈ 84, cyan,
  and falls outside its threshold).

Note on accuracy: the 10 dilations grow the blob by ≈10 px (more along the diagonals: the kernel is square), so the
radius is inflated; the centre of an isolated, unoccluded ball stays accurate by symmetry (well under 1 px). Nearby
yellow things merge with the ball.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from imgep.errors import check_settings
from imgep.portable import atan2, hypot

__all__ = ["BallTracker", "Detection", "TrackerConfig", "ball_features", "polar", "wrapped_angle_change"]

HSV = tuple[int, int, int]
_TO_HSV = {"bgr": cv2.COLOR_BGR2HSV, "rgb": cv2.COLOR_RGB2HSV}


@dataclass(frozen=True)
class TrackerConfig:
    """Every constant of the tracker; defaults are APEX's (``config/environment.json``, ``nodes/utils.py``).

    HSV bounds use OpenCV's 8-bit ranges: H in [0, 180), S and V in [0, 255], both bounds inclusive.
    """

    ball_hsv_low: HSV = (27, 45, 70)  # yellow-green tennis ball
    ball_hsv_high: HSV = (38, 255, 255)
    arena_hsv_low: HSV = (95, 40, 25)  # blue printed arena
    arena_hsv_high: HSV = (130, 255, 255)
    ball_erode: int = 2  # iterations (the legacy streaming node used 4)
    ball_dilate: int = 10
    arena_erode: int = 4
    arena_dilate: int = 10
    kernel_size: int = 3  # square structuring element, px
    ball_min_radius_divisor: float = 20000.0  # accept radius > W·H / divisor: 1.27 px on 176×144
    arena_min_radius_divisor: float = 2000.0  # 12.7 px on 176×144
    colour_order: str = "bgr"  # channel order of the input frames: "bgr" (OpenCV cameras) or "rgb"
    round_centre: bool = False  # truncate centres to int as APEX did
    elongation_offset_px: float = 2.236  # the learner's normalisation (r − offset) / scale (mugllearning.py)
    elongation_scale_px: float = 97.243

    def __post_init__(self) -> None:
        bounds = ("ball_hsv_low", "ball_hsv_high", "arena_hsv_low", "arena_hsv_high")
        check_settings(
            {
                **{name: (_is_hsv(getattr(self, name)), "must be an (H, S, V) triple, H in 0..179") for name in bounds},
                "ball_erode": (self.ball_erode >= 0, "must be an integer >= 0"),
                "ball_dilate": (self.ball_dilate >= 0, "must be an integer >= 0"),
                "arena_erode": (self.arena_erode >= 0, "must be an integer >= 0"),
                "arena_dilate": (self.arena_dilate >= 0, "must be an integer >= 0"),
                "kernel_size": (self.kernel_size >= 1 and self.kernel_size % 2 == 1, "must be an odd integer >= 1"),
                "ball_min_radius_divisor": (self.ball_min_radius_divisor > 0, "must be > 0"),
                "arena_min_radius_divisor": (self.arena_min_radius_divisor > 0, "must be > 0"),
                "colour_order": (self.colour_order in _TO_HSV, f"choose one of {', '.join(_TO_HSV)}"),
                "elongation_scale_px": (self.elongation_scale_px > 0, "must be > 0"),
            },
            self,
        )

    def to_dict(self) -> dict:
        """The settings as JSON-ready plain values (tuples become lists), for the run's manifest."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


def _is_hsv(value: object) -> bool:
    if not (isinstance(value, tuple) and len(value) == 3 and all(isinstance(c, int) for c in value)):
        return False
    return 0 <= value[0] <= 179 and 0 <= value[1] <= 255 and 0 <= value[2] <= 255


@dataclass(frozen=True, eq=False)
class Detection:
    """One tracking result in pixel coordinates of the frame (u column, v row; OpenCV's convention).

    ``centre_px`` (2,) float64 and ``radius_px`` are NaN and ``confidence`` 0 when ``detected`` is False.
    ``confidence`` is the contour's area over its enclosing circle's area, in [0, 1].
    """

    detected: bool
    centre_px: np.ndarray
    radius_px: float
    confidence: float

    @classmethod
    def missing(cls) -> Detection:
        """The result of a failed detection."""
        return cls(False, np.full(2, np.nan), float("nan"), 0.0)


class BallTracker:
    """Finds the ball (each frame) and the arena (once at run start) in raw frames; stateless between calls."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._kernel = np.ones((self.config.kernel_size, self.config.kernel_size), dtype=np.uint8)
        self._to_hsv = _TO_HSV[self.config.colour_order]

    def find_ball(self, frame: np.ndarray) -> Detection:
        """The ball in one (H, W, 3) uint8 frame of the config's channel order."""
        c = self.config
        mask = self._mask(frame, c.ball_hsv_low, c.ball_hsv_high)
        return self._largest_circle(mask, c.ball_erode, c.ball_dilate, c.ball_min_radius_divisor)

    def find_arena(self, frame: np.ndarray) -> Detection:
        """The arena's enclosing circle in one (H, W, 3) uint8 frame; estimate it once per run and keep it."""
        c = self.config
        mask = self._mask(frame, c.arena_hsv_low, c.arena_hsv_high)
        return self._largest_circle(mask, c.arena_erode, c.arena_dilate, c.arena_min_radius_divisor)

    def ball_mask(self, frame: np.ndarray) -> np.ndarray:
        """The ball's thresholded and morphed mask, (H, W) uint8 in {0, 255}, for debug overlays."""
        c = self.config
        return self._morph(self._mask(frame, c.ball_hsv_low, c.ball_hsv_high), c.ball_erode, c.ball_dilate)

    def _mask(self, frame: np.ndarray, low: HSV, high: HSV) -> np.ndarray:
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frame: expected an (H, W, 3) uint8 image, got {frame.shape} {frame.dtype}")
        return cv2.inRange(cv2.cvtColor(frame, self._to_hsv), low, high)

    def _morph(self, mask: np.ndarray, erode: int, dilate: int) -> np.ndarray:
        if erode:
            mask = cv2.erode(mask, self._kernel, iterations=erode)
        if dilate:
            mask = cv2.dilate(mask, self._kernel, iterations=dilate)
        return mask

    def _largest_circle(self, mask: np.ndarray, erode: int, dilate: int, divisor: float) -> Detection:
        """Morph the (H, W) mask, then fit the largest external contour's enclosing circle and test its radius."""
        contours = cv2.findContours(self._morph(mask, erode, dilate), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[-2]
        if not contours:
            return Detection.missing()
        largest = max(contours, key=cv2.contourArea)
        (u, v), radius = cv2.minEnclosingCircle(largest)
        height, width = mask.shape
        if not radius > width * height / divisor:
            return Detection.missing()
        if self.config.round_centre:
            u, v = int(u), int(v)
        confidence = min(1.0, cv2.contourArea(largest) / (np.pi * radius * radius))
        return Detection(True, np.array([u, v], dtype=np.float64), float(radius), float(confidence))


def polar(ball_px: np.ndarray, arena_centre_px: np.ndarray) -> np.ndarray:
    """Polar state of the ball about the arena centre in image axes (v rows go down): (..., 2) float64.

    ``ball_px`` (..., 2) and ``arena_centre_px`` (2,) in px; returns (elongation |b − a| px, angle
    atan2(b_v − a_v, b_u − a_u) rad in [−π, π]). NaN centres give NaN.
    """
    d = np.asarray(ball_px, dtype=np.float64) - np.asarray(arena_centre_px, dtype=np.float64)
    return np.stack([hypot(d[..., 0], d[..., 1]), atan2(d[..., 1], d[..., 0])], axis=-1)


def ball_features(ball_px: np.ndarray, arena_centre_px: np.ndarray, config: TrackerConfig | None = None) -> np.ndarray:
    """The learner's normalised ball state, (..., 2) float64: ((r − 2.236)/97.243, (θ + π)/(2π)), r px, θ rad."""
    c = config or TrackerConfig()
    r, theta = np.moveaxis(polar(ball_px, arena_centre_px), -1, 0)
    return np.stack([(r - c.elongation_offset_px) / c.elongation_scale_px, (theta + np.pi) / (2 * np.pi)], axis=-1)


def wrapped_angle_change(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray | float:
    """The signed angle from ``a`` to ``b`` in rad, wrapped into (−π, π]; same shape as the broadcast inputs.

    The authors' settle rule compared raw angles, so a ball crossing θ = ±π looked like a jump of ≈2π (pitfall 6).
    """
    return np.pi - np.mod(np.pi - (np.subtract(b, a)), 2 * np.pi)
