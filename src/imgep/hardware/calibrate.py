"""Run-start calibration of the tracker on live frames: the arena circle, the ball's visibility, debug overlays.

The arena's enclosing circle is measured on several frames (median centre and radius over the frames where it is
found) and stored with the tracker's thresholds in a JSON file, so that a run uses fixed, recorded values (spec
robot.md pitfall 2: thresholds depend on the plastic and the room light). ``overlay`` shows the frame beside the
ball and arena masks with the detected circles, for tuning thresholds without a display.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np

from imgep.errors import ImgepError, SettingError
from imgep.fileio import atomic_write, write_json
from imgep.vision.camera import CameraConfig
from imgep.vision.perception import Calibration
from imgep.vision.tracker import BallTracker, Detection, TrackerConfig

__all__ = ["CalibrationError", "calibrate", "load_calibration", "overlay", "save_calibration", "save_overlays"]

_ARENA_COLOUR = (255, 0, 255)  # BGR magenta: the arena circle
_BALL_COLOUR = (0, 0, 255)  # BGR red: the ball circle
_SHIFT = 4  # fractional bits for sub-pixel drawing
_TO_HSV = {"bgr": cv2.COLOR_BGR2HSV, "rgb": cv2.COLOR_RGB2HSV}


class CalibrationError(ImgepError):
    """Frames on which the arena cannot be measured, or a calibration file that cannot be used."""


# ----------------------------------------------------------------------------------------------------------
# measuring
# ----------------------------------------------------------------------------------------------------------
def calibrate(
    frames: list[np.ndarray],
    tracker_config: TrackerConfig,
    camera_config: CameraConfig,
    camera_info: dict | None = None,
) -> dict:
    """Measure the arena circle and the ball's detection rate on N (H, W, 3) uint8 frames; a JSON-able dict.

    Refuses (CalibrationError) when fewer than half the frames show the arena. ``camera_info`` (e.g. a camera's
    ``describe()``) is stored under "camera" beside the expected frame geometry.
    """
    n = len(frames)
    if n == 0:
        raise CalibrationError("calibration: no frames given")
    shape = (camera_config.height, camera_config.width, 3)
    for i, frame in enumerate(frames):
        if frame.shape != shape or frame.dtype != np.uint8:
            raise CalibrationError(f"calibration: frame {i} is {frame.shape} {frame.dtype}, expected {shape} uint8")
    tracker = BallTracker(tracker_config)
    arenas = [d for d in (tracker.find_arena(f) for f in frames) if d.detected]
    if 2 * len(arenas) < n:
        raise CalibrationError(f"calibration: no arena (blue annulus) in {n - len(arenas)} of {n} frames; check "
                               "the camera, the light and the arena thresholds")  # fmt: skip
    centres = np.array([d.centre_px for d in arenas])
    radii = np.array([d.radius_px for d in arenas])
    centre = np.median(centres, axis=0)
    balls = sum(tracker.find_ball(f).detected for f in frames)
    return {
        "arena": {
            "centre_px": [float(centre[0]), float(centre[1])],
            "radius_px": float(np.median(radii)),
            "frames": len(arenas),
            "centre_spread_px": float(np.max(np.hypot(*(centres - centre).T))),
            "radius_spread_px": float(np.ptp(radii)),
        },
        "tracker": tracker_config.to_dict(),
        "camera": {"width": camera_config.width, "height": camera_config.height, **(camera_info or {})},
        "frames": n,
        "ball_found": balls / n,
    }


# ----------------------------------------------------------------------------------------------------------
# the file
# ----------------------------------------------------------------------------------------------------------
def save_calibration(path: str | Path, calib: dict) -> None:
    """Write ``calib`` (from :func:`calibrate`) as JSON, atomically."""
    write_json(Path(path), calib)


def load_calibration(path: str | Path) -> tuple[TrackerConfig, Calibration]:
    """The tracker settings and the arena circle stored in a calibration file; CalibrationError naming the file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CalibrationError(f"calibration file {path}: no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CalibrationError(f"calibration file {path}: not JSON ({_first_line(e)})") from None
    if not isinstance(doc, dict):
        raise CalibrationError(f"calibration file {path}: expected a JSON object, got {type(doc).__name__}")
    return _tracker_config(doc, path), _arena(doc, path)


def _first_line(e: Exception) -> str:
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def _section(doc: dict, key: str, path: Path) -> dict:
    if key not in doc:
        raise CalibrationError(f"calibration file {path}: missing key {key!r}")
    if not isinstance(doc[key], dict):
        raise CalibrationError(f"calibration file {path}: {key!r} must be an object")
    return doc[key]


def _tracker_config(doc: dict, path: Path) -> TrackerConfig:
    """The "tracker" section as a TrackerConfig: every field present, none unknown, lists back to tuples."""
    section = _section(doc, "tracker", path)
    fields = {f.name: f for f in dataclasses.fields(TrackerConfig)}
    missing, unknown = sorted(set(fields) - set(section)), sorted(set(section) - set(fields))
    if missing or unknown:
        what = f"missing key 'tracker.{missing[0]}'" if missing else f"unknown key 'tracker.{unknown[0]}'"
        raise CalibrationError(f"calibration file {path}: {what}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in section.items()}
    try:
        return TrackerConfig(**values)
    except SettingError as e:
        raise CalibrationError(f"calibration file {path}: tracker.{e}") from None
    except TypeError as e:
        raise CalibrationError(f"calibration file {path}: tracker has a value of the wrong type ({e})") from None


def _arena(doc: dict, path: Path) -> Calibration:
    """The "arena" section as a Calibration: a finite (u, v) centre and a finite radius > 0, in px."""
    arena = _section(doc, "arena", path)
    for key in ("centre_px", "radius_px"):
        if key not in arena:
            raise CalibrationError(f"calibration file {path}: missing key 'arena.{key}'")
    centre, radius = arena["centre_px"], arena["radius_px"]
    if not (isinstance(centre, list) and len(centre) == 2 and all(_is_finite(c) for c in centre)):
        raise CalibrationError(f"calibration file {path}: arena.centre_px {centre!r} must be two finite numbers")
    if not (_is_finite(radius) and radius > 0):
        raise CalibrationError(f"calibration file {path}: arena.radius_px {radius!r} must be a finite number > 0")
    return Calibration((float(centre[0]), float(centre[1])), float(radius))


def _is_finite(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


# ----------------------------------------------------------------------------------------------------------
# overlays
# ----------------------------------------------------------------------------------------------------------
def overlay(frame: np.ndarray, tracker: BallTracker, calibration: Calibration | None) -> np.ndarray:
    """(H, W, 3) uint8 BGR frame -> (H, 3W, 3) uint8 BGR: [frame | ball mask | arena mask], circles drawn on each.

    Red: the ball detected in this frame; magenta: the calibrated arena circle (or, without a calibration, the
    arena detected in this frame).
    """
    c = tracker.config
    ball = tracker.find_ball(frame)
    if calibration is not None:
        arena = Detection(True, np.asarray(calibration.centre_px, dtype=np.float64), calibration.radius_px, 1.0)
    else:
        arena = tracker.find_arena(frame)
    hsv = cv2.cvtColor(frame, _TO_HSV[c.colour_order])
    arena_mask = _morph(cv2.inRange(hsv, c.arena_hsv_low, c.arena_hsv_high), c.arena_erode, c.arena_dilate, c)
    panels = [frame.copy(), cv2.cvtColor(tracker.ball_mask(frame), cv2.COLOR_GRAY2BGR),
              cv2.cvtColor(arena_mask, cv2.COLOR_GRAY2BGR)]  # fmt: skip
    if c.colour_order == "rgb":
        panels[0] = cv2.cvtColor(panels[0], cv2.COLOR_RGB2BGR)
    for panel in panels:
        _draw(panel, arena, _ARENA_COLOUR)
        _draw(panel, ball, _BALL_COLOUR)
    return np.hstack(panels)


def _morph(mask: np.ndarray, erode: int, dilate: int, c: TrackerConfig) -> np.ndarray:
    kernel = np.ones((c.kernel_size, c.kernel_size), dtype=np.uint8)
    if erode:
        mask = cv2.erode(mask, kernel, iterations=erode)
    return cv2.dilate(mask, kernel, iterations=dilate) if dilate else mask


def _draw(panel: np.ndarray, d: Detection, colour: tuple[int, int, int]) -> None:
    """A 1 px circle and a centre cross for a detection, in place; nothing for a missing one."""
    if not d.detected:
        return
    k = 1 << _SHIFT
    centre = (round(float(d.centre_px[0]) * k), round(float(d.centre_px[1]) * k))
    cv2.circle(panel, centre, round(d.radius_px * k), colour, 1, cv2.LINE_AA, _SHIFT)
    cv2.drawMarker(panel, (round(float(d.centre_px[0])), round(float(d.centre_px[1]))), colour, cv2.MARKER_CROSS, 5)


def save_overlays(
    frames: list[np.ndarray], folder: str | Path, tracker: BallTracker, calibration: Calibration | None
) -> list[Path]:
    """Write :func:`overlay` of each frame as ``folder/overlay_000.png``, ...; returns the paths written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, frame in enumerate(frames):
        ok, png = cv2.imencode(".png", overlay(frame, tracker, calibration))
        if not ok:
            raise CalibrationError(f"overlay {i}: OpenCV cannot encode it as PNG")
        path = folder / f"overlay_{i:03d}.png"
        atomic_write(path, lambda f, data=png: f.write(data.tobytes()))
        paths.append(path)
    return paths
