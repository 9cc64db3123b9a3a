"""Run-start calibration: the arena circle on rendered frames, the JSON file and its errors, the overlays."""

import json

import cv2
import numpy as np
import pytest

from imgep.envs.ergojr.camera import render_frame
from imgep.hardware.calibrate import (
    CalibrationError,
    calibrate,
    load_calibration,
    overlay,
    save_calibration,
    save_overlays,
)
from imgep.vision.camera import CameraConfig
from imgep.vision.perception import Calibration
from imgep.vision.tracker import BallTracker, TrackerConfig

CFG = CameraConfig()
NOISY = CameraConfig(noise_sigma=3.0, gain_jitter=0.1)
TRACKER_CFG = TrackerConfig()


def frames(n: int = 6, config: CameraConfig = NOISY, seed: int = 0) -> list[np.ndarray]:
    """n rendered frames, the ball at distinct angles on the track, with sensor noise."""
    rng = np.random.default_rng(seed)
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return [render_frame(150 * np.array([np.cos(a), np.sin(a)]), None, config, rng) for a in angles]


def test_calibrate_finds_the_arena_centre_within_1_px():
    calib = calibrate(frames(), TRACKER_CFG, CFG, camera_info={"source": "synthetic"})
    assert np.hypot(*(np.array(calib["arena"]["centre_px"]) - (88, 72))) < 1
    assert calib["arena"]["frames"] == 6 and calib["ball_found"] == 1.0
    assert calib["arena"]["radius_px"] > CFG.arena_outer_mm * CFG.scale_px_per_mm - 1
    assert calib["tracker"] == TRACKER_CFG.to_dict() and calib["camera"]["source"] == "synthetic"
    json.dumps(calib, allow_nan=False)


def test_calibrate_refuses_frames_without_arena():
    blank = [np.full((144, 176, 3), 90, np.uint8)] * 4
    with pytest.raises(CalibrationError, match="no arena .* in 4 of 5 frames"):
        calibrate(frames(1) + blank, TRACKER_CFG, CFG)
    with pytest.raises(CalibrationError, match="no frames"):
        calibrate([], TRACKER_CFG, CFG)
    with pytest.raises(CalibrationError, match=r"frame 0 is \(240, 320, 3\)"):
        calibrate([np.zeros((240, 320, 3), np.uint8)], TRACKER_CFG, CFG)


def test_save_load_round_trip(tmp_path):
    tracker_cfg = TrackerConfig(ball_hsv_low=(25, 50, 60), ball_erode=3)
    calib = calibrate(frames(), tracker_cfg, CFG)
    path = tmp_path / "calibration.json"
    save_calibration(path, calib)
    loaded_tracker, loaded = load_calibration(path)
    assert loaded_tracker == tracker_cfg
    assert isinstance(loaded, Calibration)
    assert loaded.centre_px == tuple(calib["arena"]["centre_px"]) and loaded.radius_px == calib["arena"]["radius_px"]


def _edit(doc: dict, where: str, value) -> dict:
    doc = json.loads(json.dumps(doc))
    *parents, key = where.split(".")
    node = doc
    for p in parents:
        node = node[p]
    if value is KeyError:
        del node[key]
    else:
        node[key] = value
    return doc


@pytest.mark.parametrize(
    ("where", "value", "message"),
    [
        ("arena", KeyError, "missing key 'arena'"),
        ("tracker", KeyError, "missing key 'tracker'"),
        ("arena.centre_px", KeyError, "missing key 'arena.centre_px'"),
        ("arena.radius_px", -3.0, "arena.radius_px -3.0 must be a finite number > 0"),
        ("arena.centre_px", [1, "a"], "arena.centre_px .* must be two finite numbers"),
        ("tracker.ball_erode", KeyError, "missing key 'tracker.ball_erode'"),
        ("tracker.colour", "bgr", "unknown key 'tracker.colour'"),
        ("tracker.ball_hsv_low", [200, 0, 0], r"tracker.ball_hsv_low \(200, 0, 0\): must be an \(H, S, V\) triple"),
        ("tracker.kernel_size", 4, "tracker.kernel_size 4: must be an odd integer"),
        ("tracker.ball_dilate", "ten", "tracker has a value of the wrong type"),
    ],
)
def test_bad_calibration_files_name_the_file(tmp_path, where, value, message):
    good = calibrate(frames(2), TRACKER_CFG, CFG)
    path = tmp_path / "calib.json"
    path.write_text(json.dumps(_edit(good, where, value)))
    with pytest.raises(CalibrationError, match=f"calibration file {path}: {message}") as info:
        load_calibration(path)
    assert "\n" not in str(info.value)


def test_missing_and_non_json_files(tmp_path):
    with pytest.raises(CalibrationError, match=r"calibration file .*nope.json: no such file"):
        load_calibration(tmp_path / "nope.json")
    for name, text in (("bad.json", "{not json"), ("list.json", "[1, 2]")):
        (tmp_path / name).write_text(text)
        with pytest.raises(CalibrationError, match=f"calibration file .*{name}: (not JSON|expected a JSON object)"):
            load_calibration(tmp_path / name)


def test_overlay_shape_and_circles(tmp_path):
    frame = frames(1, CFG)[0]
    tracker = BallTracker(TRACKER_CFG)
    calib = Calibration((88.0, 72.0), 61.7)
    image = overlay(frame, tracker, calib)
    assert image.shape == (144, 3 * 176, 3) and image.dtype == np.uint8
    assert np.array_equal(image[:, :176][0], frame[0])  # far from any circle the frame is untouched
    ball = tracker.find_ball(frame)
    angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    for (u, v), r in (((88.0, 72.0), 61.7), (ball.centre_px, ball.radius_px)):
        cols = np.clip(np.rint(u + r * np.cos(angles)).astype(int), 0, 175)
        rows = np.clip(np.rint(v + r * np.sin(angles)).astype(int), 0, 143)
        changed = np.any(image[rows, cols] != frame[rows, cols], axis=-1)
        assert changed.mean() > 0.8  # the circle is drawn on the frame
        for panel in (1, 2):  # and on both (grey) masks, in colour
            pixels = image[rows, cols + panel * 176].astype(int)
            assert (pixels[:, 1] != pixels[:, 2]).mean() > 0.8
    paths = save_overlays(frames(3, CFG), tmp_path / "overlays", tracker, calib)
    assert [p.name for p in paths] == ["overlay_000.png", "overlay_001.png", "overlay_002.png"]
    assert cv2.imread(str(paths[1])).shape == (144, 528, 3)
