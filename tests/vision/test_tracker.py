"""The APEX ball tracker on synthetic frames: accuracy, occlusion, the arena, channel order and the polar state."""

import json

import numpy as np
import pytest

from imgep.envs.ergojr.camera import render_frame
from imgep.errors import SettingError
from imgep.vision.camera import CameraConfig, world_to_pixel
from imgep.vision.tracker import BallTracker, Detection, TrackerConfig, ball_features, polar, wrapped_angle_change

CFG = CameraConfig()
TRACKER = BallTracker()
ZERO_POSE = np.array([[0, 0, 57], [0, 0, 111], [0, 0, 141], [0, -48, 156], [0, -102, 156], [0, -172, 156.0]])


def track_positions(rng: np.random.Generator, n: int = 300) -> np.ndarray:
    """(n, 2) ball positions in mm on the annulus, r in [105, 185] mm, any angle."""
    r, theta = rng.uniform(105, 185, n), rng.uniform(-np.pi, np.pi, n)
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)


def assert_missing(d: Detection) -> None:
    assert not d.detected and np.isnan(d.centre_px).all() and np.isnan(d.radius_px) and d.confidence == 0


@pytest.mark.parametrize(
    "camera", [CFG, CameraConfig(noise_sigma=3.0), CameraConfig(noise_sigma=3.0, gain_jitter=0.15, blur_sigma_px=0.8)]
)
def test_ball_is_found_within_2_px(camera):
    rng = np.random.default_rng(7)
    balls = track_positions(rng)
    errors = []
    for ball in balls:
        d = TRACKER.find_ball(render_frame(ball, None, camera, rng))
        assert d.detected and 0.5 < d.confidence <= 1
        errors.append(np.hypot(*(d.centre_px - world_to_pixel(ball, CFG))))
    assert max(errors) < 2.0
    assert np.mean(errors) < 0.5


def test_ball_is_found_beside_the_resting_arm():
    ball = np.array([145.0, 0.0])
    d = TRACKER.find_ball(render_frame(ball, ZERO_POSE, CFG))
    assert d.detected and np.hypot(*(d.centre_px - world_to_pixel(ball, CFG))) < 2.0


def test_a_hidden_ball_is_reported_missing():
    ball = np.array([145.0, 0.0])
    # the arm folded flat over the ball: three parallel strips at y = -22, 0, 22 mm cover it whole
    zigzag = np.array([[100, -22, 80], [190, -22, 80], [100, 0, 80], [190, 0, 80], [100, 22, 80], [190, 22, 80.0]])
    assert_missing(TRACKER.find_ball(render_frame(ball, zigzag, CFG)))


def test_a_partly_hidden_ball_is_found_now_or_reported_missing_never_stale():
    ball = np.array([145.0, 0.0])
    link = np.array([[145.0, -80, 80], [145.0, 80, 80]])  # one link across the ball's centre
    occluded = render_frame(ball, link, CFG)
    fresh = TRACKER.find_ball(occluded)
    TRACKER.find_ball(render_frame(np.array([-145.0, 30.0]), None, CFG))  # an earlier, different detection
    d = TRACKER.find_ball(occluded)
    np.testing.assert_array_equal(d.centre_px, fresh.centre_px)  # no state carried between calls
    if d.detected:  # the visible part's centre: inside this ball's disc, possibly off its centre (pitfall 1)
        assert np.hypot(*(d.centre_px - world_to_pixel(ball, CFG))) < CFG.ball_radius_mm * CFG.scale_px_per_mm
    else:
        assert_missing(d)


def test_no_ball_no_detection():
    frame = render_frame(np.array([145.0, 0.0]), None, CFG)
    frame[:] = CFG.board_bgr
    assert_missing(TRACKER.find_ball(frame))


def test_the_radius_test_needs_more_than_1_27_px():
    no_morphology = BallTracker(TrackerConfig(ball_erode=0, ball_dilate=0))
    for side, found in ((1, False), (2, False), (3, True)):  # enclosing radii 0, √2/2 and √2 px
        frame = np.full((144, 176, 3), 200, np.uint8)
        frame[70 : 70 + side, 80 : 80 + side] = CFG.ball_bgr
        assert no_morphology.find_ball(frame).detected is found
    assert_missing(TRACKER.find_ball(frame))  # the 3×3 blob does not survive 2 erosions


def test_arena_centre_and_radius():
    for arm in (None, ZERO_POSE):
        d = TRACKER.find_arena(render_frame(np.array([145.0, 0.0]), arm, CFG))
        assert d.detected and np.hypot(*(d.centre_px - (88, 72))) <= 1.0
        # the raw enclosing circle of the morphed mask, as APEX returned it: erode 4 then dilate 10 with a square
        # kernel grow the 61.7 px disc by 6 px along the axes and up to 6·√2 px along the diagonals
        true = 231 * 0.267
        assert true < d.radius_px < true + 6 * np.sqrt(2) + 1


def test_rgb_frame_given_to_a_bgr_tracker_loses_the_ball():
    """Pitfall 11: with the channels swapped before HSV, optic yellow (H 36) reads as cyan (H 84)."""
    ball = np.array([145.0, 0.0])
    rgb = render_frame(ball, None, CFG)[..., ::-1].copy()
    assert_missing(TRACKER.find_ball(rgb))
    d = BallTracker(TrackerConfig(colour_order="rgb")).find_ball(rgb)
    assert d.detected and np.hypot(*(d.centre_px - world_to_pixel(ball, CFG))) < 2.0


def test_round_centre_truncates_like_apex():
    ball = np.array([146.3, 1.7])
    d = BallTracker(TrackerConfig(round_centre=True)).find_ball(render_frame(ball, None, CFG))
    assert d.detected and (d.centre_px == np.floor(d.centre_px)).all()


def test_ball_mask_is_the_morphed_threshold():
    mask = TRACKER.ball_mask(render_frame(np.array([145.0, 0.0]), None, CFG))
    assert mask.shape == (144, 176) and set(np.unique(mask)) == {0, 255}


def test_frames_of_the_wrong_shape_are_refused():
    with pytest.raises(ValueError, match="frame"):
        TRACKER.find_ball(np.zeros((144, 176), np.uint8))


def test_config_to_dict_is_json_ready():
    d = TrackerConfig().to_dict()
    assert d["ball_hsv_low"] == [27, 45, 70] and d["colour_order"] == "bgr"
    assert TrackerConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(json.dumps(d)).items()})


@pytest.mark.parametrize(
    "overrides",
    [{"colour_order": "hsv"}, {"ball_hsv_high": (200, 255, 255)}, {"kernel_size": 4}, {"ball_dilate": -1},
     {"arena_min_radius_divisor": 0.0}],
)  # fmt: skip
def test_bad_settings_are_refused(overrides):
    with pytest.raises(SettingError) as info:
        TrackerConfig(**overrides)
    assert info.value.setting == next(iter(overrides))


def test_polar_in_image_axes():
    centre = np.array([88.0, 72.0])
    balls = np.array([[98.0, 72.0], [88.0, 82.0], [78.0, 72.0], [88.0, 62.0]])  # right, down, left, up in the image
    np.testing.assert_allclose(polar(balls, centre), [[10, 0], [10, np.pi / 2], [10, np.pi], [10, -np.pi / 2]])
    assert np.isnan(polar(np.full(2, np.nan), centre)).all()


def test_ball_features_normalisation():
    centre = np.array([88.0, 72.0])
    f = ball_features(np.array([[88.0 + 2.236, 72.0], [88.0, 72.0 + 2.236 + 97.243]]), centre)
    np.testing.assert_allclose(f, [[0.0, 0.5], [1.0, 0.75]], atol=1e-12)
    assert ball_features(np.zeros((3, 5, 2)), centre).shape == (3, 5, 2)


def test_wrapped_angle_change():
    assert wrapped_angle_change(np.pi - 0.01, -np.pi + 0.01) == pytest.approx(0.02)
    assert wrapped_angle_change(-np.pi + 0.01, np.pi - 0.01) == pytest.approx(-0.02)
    assert wrapped_angle_change(0.0, np.pi) == pytest.approx(np.pi)
    assert wrapped_angle_change(0.0, -np.pi) == pytest.approx(np.pi)  # the interval is (−π, π]
    a, b = np.random.default_rng(0).uniform(-10, 10, (2, 1000))
    d = wrapped_angle_change(a, b)
    assert ((d > -np.pi) & (d <= np.pi)).all()
    np.testing.assert_allclose(np.cos(d), np.cos(b - a), atol=1e-9)
    np.testing.assert_allclose(np.sin(d), np.sin(b - a), atol=1e-9)
