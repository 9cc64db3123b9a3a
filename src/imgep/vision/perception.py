"""What the robot sees in one camera frame: the tracked ball in the run's frames of reference and the VAE's image.

Shared by the simulated arena and real hardware: a raw BGR frame goes through the ball tracker and the crop to
64×64, and the ball's pixel centre is expressed about the arena centre measured once at the start of the run
(``calibrate``), never refitted frame by frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imgep.errors import ImgepError
from imgep.vision.camera import CameraConfig, observation
from imgep.vision.tracker import BallTracker, TrackerConfig, ball_features


@dataclass(frozen=True)
class Calibration:
    """The arena's enclosing circle in pixels, measured at the start of a run and then kept fixed."""

    centre_px: tuple[float, float]
    radius_px: float

    def to_dict(self) -> dict:
        return {"centre_px": list(self.centre_px), "radius_px": self.radius_px}


@dataclass(frozen=True)
class Sighting:
    """The ball in one frame. Positions are NaN when the tracker did not find it (``detected`` False).

    ``px`` (2,) its centre in pixels; ``xy`` (2,) about the arena centre in arena radii, x to the right and y up
    (the world's axes); ``features`` (2,) the authors' normalised polar state ((r − 2.236)/97.24, (θ + π)/2π) in
    image axes; ``image`` (64, 64, 3) uint8 RGB, the VAE's observation of the frame.
    """

    detected: bool
    px: np.ndarray
    xy: np.ndarray
    features: np.ndarray
    radius_px: float
    confidence: float
    image: np.ndarray


class Perception:
    """Tracker, calibration and crop of one run: ``see(frame)`` for every frame after ``calibrate``."""

    def __init__(self, camera: CameraConfig, tracker: TrackerConfig, calibration: Calibration | None = None) -> None:
        self.camera, self.tracker_config = camera, tracker
        self.tracker = BallTracker(tracker)
        self.calibration = calibration

    def calibrate(self, frame_bgr: np.ndarray) -> Calibration:
        """Measure the arena's centre and radius on ``frame_bgr`` (H, W, 3) and keep them for the run."""
        arena = self.tracker.find_arena(frame_bgr)
        if not arena.detected:
            raise ImgepError("calibration: the tracker finds no arena (blue annulus) in the first frame; check the "
                             "camera and the arena thresholds")  # fmt: skip
        self.calibration = Calibration((float(arena.centre_px[0]), float(arena.centre_px[1])), float(arena.radius_px))
        return self.calibration

    def see(self, frame_bgr: np.ndarray) -> Sighting:
        """The ball and the observation in one raw frame (H, W, 3) uint8 BGR."""
        if self.calibration is None:
            raise RuntimeError("Perception.see before calibrate")
        found = self.tracker.find_ball(frame_bgr)
        centre = np.asarray(self.calibration.centre_px)
        px = np.asarray(found.centre_px, dtype=np.float64)
        xy = (px - centre) / self.calibration.radius_px * np.array([1.0, -1.0])
        return Sighting(
            detected=bool(found.detected),
            px=px,
            xy=xy,
            features=np.asarray(ball_features(px, centre), dtype=np.float64),
            radius_px=float(found.radius_px),
            confidence=float(found.confidence),
            image=observation(frame_bgr, self.camera),
        )
