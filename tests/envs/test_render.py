"""Tests for imgep.envs.render."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imgep.envs import Arm2BallsConfig
from imgep.envs.arm2balls import arm_points
from imgep.envs.human_view import render_human
from imgep.envs.render import render_observations

YELLOW = (255, 255, 0)
BLUE = (0, 0, 255)
R_BALL_PX = 0.17 * 32
R_DIST_PX = 0.15 * 32


def _reference(ball: np.ndarray, distractor: np.ndarray, size: int = 64) -> np.ndarray:
    """Brute-force full-image renderer (slow, obviously correct) following the same formula."""
    half = size / 2.0
    centres = (np.arange(size) + 0.5)[None, :]
    out = np.zeros((len(ball), size, size, 3), dtype=np.uint8)
    for n in range(len(ball)):
        img = np.zeros((size, size, 3), dtype=np.uint8)
        for pos, r_world, colour in ((ball[n], 0.17, YELLOW), (distractor[n], 0.15, BLUE)):
            r = r_world * half
            col_c, row_c = half + half * pos[0], half + half * pos[1]
            dist = np.sqrt((centres.T - row_c) ** 2 + (centres - col_c) ** 2)  # (rows, cols)
            a = np.clip(r - dist + 0.5, 0.0, 1.0)[..., None]
            img = (img * (1.0 - a) + np.asarray(colour, dtype=np.float64) * a + 0.5).astype(np.uint8)
        out[n] = img
    return out


def _one(ball_xy, dist_xy) -> np.ndarray:
    return render_observations(np.array([ball_xy], float), np.array([dist_xy], float))[0]


FAR = (-0.9, 0.9)  # a corner position far from the other disk in most tests


def test_dtype_shape_and_black_background() -> None:
    rng = np.random.default_rng(0)
    ball = rng.uniform(-1, 1, (5, 2))
    dist = rng.uniform(-1, 1, (5, 2))
    obs = render_observations(ball, dist)
    assert obs.shape == (5, 64, 64, 3)
    assert obs.dtype == np.uint8
    assert obs.flags["C_CONTIGUOUS"]
    img = _one((0.5, -0.5), (0.5, 0.5))
    # Top-left quadrant is far from both disks.
    assert not img[:28, :28].any()
    assert render_observations(np.zeros((3, 2)), np.zeros((3, 2)), size=32).shape == (3, 32, 32, 3)
    assert render_observations(np.zeros((0, 2)), np.zeros((0, 2))).shape == (0, 64, 64, 3)


def test_ball_position_and_y_down() -> None:
    img = _one((0.5, -0.25), FAR)
    row, col = 24, 48  # row = 32 + 32 * (-0.25), col = 32 + 32 * 0.5
    assert np.array_equal(img[row - 2 : row + 2, col - 2 : col + 2], np.full((4, 4, 3), YELLOW, np.uint8))
    # 7 px away (beyond radius 5.44 px + 0.5 anti-aliasing band) is black, in every direction.
    for dr, dc in ((7, 0), (-7, 0), (0, 7), (0, -7)):
        assert not img[row + dr, col + dc].any()
    # y points down: larger world y -> larger row.
    low = _one((0.0, 0.5), FAR)
    high = _one((0.0, -0.5), FAR)
    rows_low = np.nonzero(low[..., 0] == 255)[0]
    rows_high = np.nonzero(high[..., 0] == 255)[0]
    assert rows_low.mean() == pytest.approx(48, abs=0.6)
    assert rows_high.mean() == pytest.approx(16, abs=0.6)
    # x points right: larger world x -> larger column.
    right = _one((0.5, 0.0), FAR)
    assert np.nonzero(right[..., 0] == 255)[1].mean() == pytest.approx(48, abs=0.6)


def test_distractor_occludes_ball() -> None:
    img = _one((0.1, 0.1), (0.12, 0.1))
    row, col = 35, 35  # distractor centre: row 35.2, col 35.84
    assert tuple(img[row, col]) == BLUE
    # Some yellow from the ball still peeks out on the left side.
    assert np.any(np.all(img == np.array(YELLOW, np.uint8), axis=-1))
    # The same scene with the roles swapped spatially still has the blue disk on top.
    img2 = _one((0.12, 0.1), (0.1, 0.1))
    assert tuple(img2[35, 35]) == BLUE


@pytest.mark.parametrize("which", ["ball", "distractor"])
def test_lit_pixel_count_matches_disk_area(which: str) -> None:
    rng = np.random.default_rng(1)
    centres = rng.uniform(-0.5, 0.5, (20, 2))
    far = np.tile(FAR, (20, 1))
    if which == "ball":
        obs = render_observations(centres, far)
        lit = np.all(obs == np.array(YELLOW, np.uint8), axis=-1)
        radius = R_BALL_PX
    else:
        obs = render_observations(far, centres)
        lit = np.all(obs == np.array(BLUE, np.uint8), axis=-1)
        radius = R_DIST_PX
    channel = 0 if which == "ball" else 2
    # With a = clip(r - d + 0.5, 0, 1): fully lit (a == 1) <=> d <= r - 0.5; at least half lit <=> d <= r.
    full = lit.reshape(20, -1).sum(axis=1)
    half = (obs[..., channel] >= 128).reshape(20, -1).sum(axis=1)
    assert np.all(np.abs(full - math.pi * (radius - 0.5) ** 2) <= 0.1 * math.pi * (radius - 0.5) ** 2)
    area = math.pi * radius**2
    assert np.all(np.abs(half - area) <= 0.1 * area)
    # Total intensity (coverage) matches the disk area even more closely.
    coverage = obs[..., channel].reshape(20, -1).sum(axis=1) / 255.0
    assert np.all(np.abs(coverage - area) <= 0.03 * area)


def test_border_clipping_no_wraparound() -> None:
    img = _one((1.0, 0.0), FAR)  # centre at col 64: half the disk is outside
    lit = img[..., 0] > 0
    assert lit[:, 58:].any()
    assert not lit[:, :50].any()  # nothing wrapped to the left edge
    assert not lit[:8].any() and not lit[-8:].any()
    half_area = math.pi * R_BALL_PX**2 / 2
    assert abs(img[..., 0].sum() / 255.0 - half_area) < 0.05 * half_area  # exactly half the disk visible
    # Vertical and corner versions, and the other edges.
    for pos in ((0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 1.0), (-1.0, -1.0), (1.02, -0.99)):
        img = _one(pos, (0.0, 0.0))
        ref = _reference(np.array([pos]), np.array([[0.0, 0.0]]))[0]
        assert np.array_equal(img, ref), pos
    # Disks entirely outside leave the image black; huge finite positions are fine.
    assert not _one((3.0, 0.0), (0.0, -1e6)).any()


def test_matches_bruteforce_reference() -> None:
    rng = np.random.default_rng(2)
    ball = rng.uniform(-1.1, 1.1, (40, 2))
    dist = ball + rng.normal(0.0, 0.2, (40, 2))  # many overlaps
    obs = render_observations(ball, dist)
    ref = _reference(ball, dist)
    diff = np.abs(obs.astype(int) - ref.astype(int))
    assert diff.max() <= 1
    assert np.mean(diff > 0) < 1e-4


def test_batch_equals_items_and_chunking() -> None:
    rng = np.random.default_rng(3)
    n = 4096 + 37  # crosses the internal chunk boundary
    ball = rng.uniform(-1.05, 1.05, (n, 2))
    dist = rng.uniform(-1.05, 1.05, (n, 2))
    batch = render_observations(ball, dist)
    for i in (0, 1, 4095, 4096, 4097, n - 1):
        assert np.array_equal(batch[i], render_observations(ball[i : i + 1], dist[i : i + 1])[0])
    tail = render_observations(ball[4000:], dist[4000:])
    assert np.array_equal(batch[4000:], tail)


@pytest.mark.parametrize(
    ("ball", "dist", "kwargs", "match"),
    [
        (np.zeros((3, 3)), np.zeros((3, 2)), {}, "ball"),
        (np.zeros(2), np.zeros((1, 2)), {}, "ball"),
        (np.zeros((3, 2)), np.zeros((2, 2)), {}, "distractor"),
        (np.zeros((3, 2)), np.zeros((3,)), {}, "distractor"),
        (np.array([[0.0, np.nan]]), np.zeros((1, 2)), {}, "ball"),
        (np.zeros((1, 2)), np.array([[np.inf, 0.0]]), {}, "distractor"),
        (np.array([["a", "b"]]), np.zeros((1, 2)), {}, "ball"),
        (np.zeros((1, 2)), np.zeros((1, 2)), {"size": 0}, "size"),
        (np.zeros((1, 2)), np.zeros((1, 2)), {"ball_radius": -0.1}, "ball_radius"),
        (np.zeros((1, 2)), np.zeros((1, 2)), {"distractor_colour": (0, 0, 300)}, "distractor_colour"),
    ],
)
def test_bad_inputs_raise(ball, dist, kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        render_observations(ball, dist, **kwargs)


def _green_mask(img: np.ndarray) -> np.ndarray:
    r, g, b = (img[..., c].astype(int) for c in range(3))
    return (g > 100) & (g > r + 50) & (g > b + 50)


def test_render_human() -> None:
    q = np.array([0.1, -0.2, 0.3, 0.0, 0.5, -0.5, 0.2])
    img = render_human(q, np.array([0.5, 0.5]), np.array([-0.5, 0.3]), goal=np.array([0.2, -0.4]))
    assert img.shape == (320, 320, 3) and img.dtype == np.uint8
    assert _green_mask(img).sum() > 50
    # The arm's joints (the environment's link lengths by default) are drawn where the kinematics put them.
    joints = arm_points(q, Arm2BallsConfig.link_lengths)
    green = _green_mask(img)
    for x, y in joints:
        row, col = int(160 + 160 * y), int(160 + 160 * x)
        assert green[row - 1 : row + 2, col - 1 : col + 2].all(), (x, y)
    short = render_human(q, np.array([0.5, 0.5]), np.array([-0.5, 0.3]), link_lengths=(0.05,) * 7)
    row, col = int(160 + 160 * joints[-1, 1]), int(160 + 160 * joints[-1, 0])
    assert not _green_mask(short)[row - 1 : row + 2, col - 1 : col + 2].any()
    # Black background in a corner, yellow ball at its place (+y down: lower-right quadrant).
    assert not img[:5, :5].any()
    assert tuple(img[240, 240]) == YELLOW
    assert tuple(img[208, 80]) == BLUE  # distractor at x=-0.5 -> col 80, y=0.3 -> row 208
    no_arm = render_human(None, np.array([0.5, 0.5]), np.array([-0.5, 0.3]), size=200)
    assert no_arm.shape == (200, 200, 3)
    assert _green_mask(no_arm).sum() == 0
    with pytest.raises(ValueError, match="q"):
        render_human(np.zeros(3), np.zeros(2), np.zeros(2))
