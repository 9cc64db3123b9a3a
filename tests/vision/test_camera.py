"""The webcam and its simulation: geometry, drawing order, degradations, the VAE's observation, the camera interface."""

import numpy as np
import pytest

from imgep.envs.ergojr.camera import SyntheticCamera, render_frame
from imgep.errors import SettingError
from imgep.vision.camera import Camera, CameraConfig, observation, observations, pixel_to_world, world_to_pixel

CFG = CameraConfig()
BALL = np.array([145.0, 0.0])  # on the track, to the right of the robot
ZERO_POSE = np.array([[0, 0, 57], [0, 0, 111], [0, 0, 141], [0, -48, 156], [0, -102, 156], [0, -172, 156.0]])


def test_world_to_pixel_puts_the_origin_at_the_centre_and_world_y_up():
    uv = world_to_pixel(np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]]), CFG)
    np.testing.assert_allclose(uv, [[88, 72], [88 + 26.7, 72], [88, 72 - 26.7]])


def test_pixel_to_world_inverts_world_to_pixel(rng):
    xy = rng.uniform(-300, 300, (5, 7, 2))
    np.testing.assert_allclose(pixel_to_world(world_to_pixel(xy, CFG), CFG), xy)


def test_frame_shape_dtype_and_colours():
    frame = render_frame(BALL, None, CFG)
    assert frame.shape == (144, 176, 3) and frame.dtype == np.uint8
    u, v = np.rint(world_to_pixel(BALL, CFG)).astype(int)
    assert tuple(frame[v, u]) == CFG.ball_bgr
    assert tuple(frame[72, 88]) == CFG.base_bgr
    assert tuple(frame[72, 88 + 20]) == CFG.arena_bgr  # r = 75 mm, inside the annulus
    assert tuple(frame[72, 88 - 70]) == CFG.board_bgr  # r = 262 mm, beyond the annulus
    assert tuple(frame[72, 2]) == CFG.table_bgr  # beyond the 610 mm board


def test_background_is_not_modified_by_rendering():
    first = render_frame(BALL, ZERO_POSE, CFG)
    render_frame(np.array([-145.0, 0.0]), None, CFG)
    np.testing.assert_array_equal(render_frame(BALL, ZERO_POSE, CFG), first)


def test_arm_is_drawn_above_the_ball():
    link = np.array([[145.0, -60, 80], [145.0, 60, 80]])  # one link straight over the ball centre
    frame = render_frame(BALL, link, CFG)
    u, v = np.rint(world_to_pixel(BALL, CFG)).astype(int)
    assert tuple(frame[v, u]) == CFG.motor_bgr or tuple(frame[v, u]) == CFG.link_bgr
    assert tuple(frame[v, u + 6]) == CFG.ball_bgr  # the ball still shows beside the link


def test_higher_arm_parts_are_drawn_last():
    low, high = [[100.0, 0, 50], [100.0, 0, 50]], [[80.0, 0, 150], [120.0, 0, 150]]
    frame = render_frame(BALL, np.array([*high, *low]), CFG)  # the chain's links: high, joining, low
    u, v = np.rint(world_to_pixel(np.array([100.0, 0.0]), CFG)).astype(int)
    assert tuple(frame[v, u]) == CFG.link_bgr  # the high link hides the low motor body at (100, 0)


def test_bad_arm_shape_is_refused():
    with pytest.raises(ValueError, match="arm_points_mm"):
        render_frame(BALL, np.zeros((4, 2)), CFG)


def test_noise_needs_an_rng_and_is_reproducible():
    cfg = CameraConfig(noise_sigma=3.0, gain_jitter=0.1)
    clean = render_frame(BALL, ZERO_POSE, CFG)
    np.testing.assert_array_equal(render_frame(BALL, ZERO_POSE, cfg), clean)
    a = render_frame(BALL, ZERO_POSE, cfg, np.random.default_rng(3))
    b = render_frame(BALL, ZERO_POSE, cfg, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(float) - clean).mean() > 1.0


def test_noise_sigma_is_in_grey_levels():
    cfg = CameraConfig(noise_sigma=3.0)
    diff = render_frame(BALL, None, cfg, np.random.default_rng(0)).astype(float) - render_frame(BALL, None, CFG)
    board = diff[:, 80:96][:4]  # rows 0..3 are the flat grey board
    assert board.std() == pytest.approx(3.0, rel=0.1)


def test_gain_jitter_scales_brightness_only():
    import cv2

    cfg = CameraConfig(gain_jitter=0.2)
    frames = np.stack([render_frame(BALL, None, cfg, np.random.default_rng(seed)) for seed in range(6)])
    arena = cv2.cvtColor(frames[:, 72:73, 108], cv2.COLOR_BGR2HSV)[:, 0]  # (6, 3) HSV of one arena pixel
    unclipped = arena[arena[:, 2] < 255]  # a gain pushing a channel past 255 shifts hue a little
    assert len(unclipped) >= 3 and len(set(unclipped[:, 2].tolist())) > 1  # V varies ...
    assert np.ptp(unclipped[:, 0].astype(int)) <= 1 and np.ptp(unclipped[:, 1].astype(int)) <= 2  # ... H, S hardly


def test_blur_softens_edges():
    sharp = render_frame(BALL, None, CFG)
    blurred = render_frame(BALL, None, CameraConfig(blur_sigma_px=1.5))
    assert np.abs(np.diff(blurred.astype(int), axis=1)).max() < np.abs(np.diff(sharp.astype(int), axis=1)).max()


def test_observation_shape_dtype_and_rgb_order():
    obs = observation(render_frame(BALL, None, CFG), CFG)
    assert obs.shape == (64, 64, 3) and obs.dtype == np.uint8
    # ball at pixel (126.7, 72) -> crop (102.7, 64) -> observation (51.35, 32)
    np.testing.assert_array_equal(obs[32, 51], (204, 255, 0))  # optic yellow in RGB


def test_observation_uses_the_centre_crop():
    frame = np.zeros((144, 176, 3), np.uint8)
    frame[8:136, 24:152] = 255
    assert (observation(frame, CFG) == 255).all()
    assert (observation(255 - frame, CFG) == 0).all()


def test_observation_averages_areas():
    frame = np.zeros((144, 176, 3), np.uint8)
    frame[8:136:2, 24:152] = 200  # every other crop row
    assert (observation(frame, CFG) == 100).all()


def test_observations_batch_matches_single_frames():
    frames = np.stack([render_frame(np.array([145.0 * np.cos(a), 145 * np.sin(a)]), ZERO_POSE, CFG) for a in (0, 2)])
    batch = observations(frames, CFG)
    assert batch.shape == (2, 64, 64, 3)
    for frame, obs in zip(frames, batch, strict=True):
        np.testing.assert_array_equal(obs, observation(frame, CFG))


def test_observation_refuses_a_wrong_frame_size():
    with pytest.raises(ValueError, match="frame_bgr"):
        observation(np.zeros((64, 64, 3), np.uint8), CFG)


@pytest.mark.parametrize(
    "overrides",
    [{"scale_px_per_mm": 0}, {"crop_rows": (8, 200)}, {"arena_inner_mm": 300.0}, {"ball_bgr": (0, 256, 0)},
     {"noise_sigma": -1.0}, {"draw_shift_bits": 12}],
)  # fmt: skip
def test_bad_settings_are_refused(overrides):
    with pytest.raises(SettingError) as info:
        CameraConfig(**overrides)
    assert info.value.setting == next(iter(overrides))


def test_synthetic_camera_reads_the_scene_at_each_call():
    poses = iter([(BALL, None), (-BALL, ZERO_POSE)])
    ticks = iter([10, 20])
    camera = SyntheticCamera(CFG, lambda: next(poses), clock=lambda: next(ticks))
    assert isinstance(camera, Camera)
    (t0, f0), (t1, f1) = camera.read(), camera.read()
    assert (t0, t1) == (10, 20)
    np.testing.assert_array_equal(f0, render_frame(BALL, None, CFG))
    np.testing.assert_array_equal(f1, render_frame(-BALL, ZERO_POSE, CFG))


def test_synthetic_camera_default_clock_is_monotonic_ns():
    import time

    before = time.monotonic_ns()
    t, frame = SyntheticCamera(CFG, lambda: (BALL, None), np.random.default_rng(0)).read()
    assert before <= t <= time.monotonic_ns() and frame.shape == (144, 176, 3)
