"""The pymunk arena: the trough, rolling and stopping, arm pushes, the skip path, exact resumes and re-seeding."""

import dataclasses
import math

import numpy as np
import pytest

from imgep.envs.ergojr.physics import (
    Arena,
    ArenaConfig,
    arm_geometry,
    arm_points_mm,
    contact_gap,
    initial_state,
    off_track,
)
from imgep.errors import SettingError

CONFIG = ArenaConfig()
EVERY_STEP = dataclasses.replace(CONFIG, steps_per_period=1)  # the track then has the ball at every path row
FINGER = np.array([0.0, 36.0, -17.0, 0.0, 6.0, 57.0])  # the head points down at r ≈ 150 mm, its tip 35 mm high
HIGH = np.zeros(6)  # the zero pose: nothing below 141 mm
SLOP_MM = 2.0
BALL = (CONFIG.ball_radius, CONFIG.contact_height - CONFIG.ball_radius)  # radius, centre height


def at_angle(degrees: float, speed: tuple[float, float] = (0.0, 0.0), spin: float = 0.0) -> np.ndarray:
    a = math.radians(degrees)
    return np.array([CONFIG.track_radius * math.cos(a), CONFIG.track_radius * math.sin(a), *speed, spin])


def still(pose: np.ndarray, rows: int) -> np.ndarray:
    return np.tile(pose, (rows, 1))


def sweep(m1_from: float, m1_to: float, seconds: float) -> np.ndarray:
    """The finger pose turned by m1 at constant speed, one row per physics step."""
    rows = round(seconds / CONFIG.dt) + 1
    path = still(FINGER, rows)
    path[:, 0] = np.linspace(m1_from, m1_to, rows)
    return path


def radii(track: np.ndarray) -> np.ndarray:
    return np.hypot(track[:, 0], track[:, 1])


def overlaps(track: np.ndarray, path: np.ndarray, config: ArenaConfig) -> np.ndarray:
    """Deepest 3D overlap (mm, positive when overlapping) of the ball with any link at every path row."""
    geometry = arm_geometry(arm_points_mm(path), config)
    parts = geometry.low_part().reshape(len(path), 4, 6)
    depth = np.zeros(len(path))
    for row in range(len(path)):
        for link in np.flatnonzero(geometry.active[row]):
            gap, _ = contact_gap(tuple(track[row]), parts[row, link].tolist(), config.link_radii[link], *BALL)
            depth[row] = max(depth[row], -gap)
    return depth


def kinetic_energy(state: np.ndarray) -> float:
    moment = 0.5 * CONFIG.ball_mass * CONFIG.ball_radius**2  # pymunk's disc
    return 0.5 * CONFIG.ball_mass * (state[2] ** 2 + state[3] ** 2) + 0.5 * moment * state[4] ** 2


def test_initial_state_is_at_rest_on_the_centre_line():
    states = [initial_state(CONFIG, np.random.default_rng(seed)) for seed in range(5)]
    for state in states:
        assert math.hypot(state[0], state[1]) == pytest.approx(CONFIG.track_radius)
        np.testing.assert_array_equal(state[2:], 0.0)
    assert len({round(math.atan2(s[1], s[0]), 6) for s in states}) == 5


def test_a_kick_rolls_about_a_quarter_turn_and_stops_exactly():
    start = at_angle(0.0, speed=(0.0, 600.0))  # 0.6 m/s along the track
    result = Arena(CONFIG).run(start, still(HIGH, 1), settle_seconds=5.0, record_track=True)
    travelled = math.degrees(math.atan2(result.state[1], result.state[0]))
    assert 90.0 <= travelled <= 100.0
    assert 1.8 <= result.rolled_s <= 3.0
    np.testing.assert_array_equal(result.state[2:], 0.0)
    assert result.moved and not result.contact and not result.reseeded
    assert result.steps == round(result.rolled_s / CONFIG.dt)
    # a resting ball on the trough's bottom stays put however long we wait
    again = Arena(CONFIG).run(result.state, still(HIGH, 1), settle_seconds=2.0)
    assert again.steps == 0
    np.testing.assert_array_equal(again.state, result.state)


def test_kicks_keep_the_ball_in_its_groove(rng):
    arena = Arena(CONFIG)
    for _ in range(6):
        speed = rng.uniform(200.0, 1000.0)
        direction = rng.uniform(-np.pi, np.pi)
        start = at_angle(rng.uniform(-180, 180), (speed * np.cos(direction), speed * np.sin(direction)), 20.0)
        result = arena.run(start, still(HIGH, 1), settle_seconds=4.0, record_track=True)
        r = radii(result.track)
        assert r.min() >= CONFIG.track_radius - CONFIG.track_play - SLOP_MM
        assert r.max() <= CONFIG.track_radius + CONFIG.track_play + SLOP_MM
        assert r.min() - CONFIG.ball_radius > CONFIG.base_radius
        assert r.max() + CONFIG.ball_radius < CONFIG.rim_radius
        assert not result.reseeded


def test_kinetic_energy_never_grows():
    arena = Arena(CONFIG)
    state = at_angle(30.0, speed=(-500.0, 350.0), spin=15.0)  # radial and tangential, spinning
    energies = [kinetic_energy(state)]
    for _ in range(60):  # resume every 0.05 s: the velocities are part of the state
        state = arena.run(state, still(HIGH, 1), settle_seconds=0.05).state
        energies.append(kinetic_energy(state))
    assert energies[-1] < 0.01 * energies[0]
    assert (np.diff(energies) <= 1e-9 * energies[0]).all()


def test_an_m1_sweep_pushes_the_ball_without_passing_through_it():
    path = sweep(-40.0, 40.0, 0.2)  # 400 °/s: the head crosses the track at ≈1 m/s, clockwise seen from above
    result = Arena(EVERY_STEP).run(at_angle(-90.0), path, settle_seconds=4.0, record_track=True)
    assert result.contact and result.moved
    angles = np.degrees(np.unwrap(np.arctan2(result.track[:, 1], result.track[:, 0])))
    finger_end = -90.0 - 40.0
    assert angles[-1] < finger_end - 20.0  # knocked ahead of the finger, not left behind it
    assert np.diff(angles).max() <= 1e-6  # always pushed the same way round
    assert overlaps(result.track, path, EVERY_STEP).max() <= 3.0  # one step of the head's travel is 4 mm
    r = radii(result.track)
    assert r.max() <= CONFIG.track_radius + CONFIG.track_play + SLOP_MM


def test_a_link_passing_the_balls_shoulder_does_not_touch_it():
    # the head held horizontal 72 mm up, its tip at r ≈ 105 mm: in the plane it overlaps a ball at r = 145 mm, but
    # it passes 10 mm off the sphere
    path = sweep(-40.0, 40.0, 0.2)
    path[:] = [0.0, -66.3, 75.4, 0.0, 47.5, -58.7]
    path[:, 0] = np.linspace(-40.0, 40.0, len(path))
    start = at_angle(-90.0)
    plane = arm_geometry(arm_points_mm(path), CONFIG).distances(start[:2])[:, 3]
    assert plane.min() < CONFIG.ball_radius + CONFIG.link_radii[3] - 5.0
    result = Arena(CONFIG).run(start, path)
    assert result.steps > 0 and not result.contact and not result.moved
    np.testing.assert_array_equal(result.state, start)


def test_paths_that_cannot_reach_the_ball_are_skipped():
    arena = Arena(CONFIG)
    start = at_angle(-90.0)
    high = arena.run(start, still(HIGH, 1441))
    assert high.steps == 0 and not high.contact and not high.moved and high.rolled_s == 0.0
    np.testing.assert_array_equal(high.state, start)
    elsewhere = arena.run(at_angle(90.0), sweep(-40.0, 40.0, 0.2))  # low, but on the other side
    assert elsewhere.steps == 0
    np.testing.assert_array_equal(elsewhere.state, at_angle(90.0))


def ball_angle_at_gap(pose: np.ndarray, gap: float) -> float:
    """The track angle (degrees) clockwise of the head's where the ball is ``gap`` mm off its surface."""
    geometry = arm_geometry(arm_points_mm(pose[None]), CONFIG)
    part = geometry.low_part()[0, 3].ravel().tolist()
    tip = math.degrees(math.atan2(part[4], part[3]))
    near, far = 0.0, 60.0
    for _ in range(60):  # bisect the gap, which grows with the angle
        middle = 0.5 * (near + far)
        if contact_gap(tuple(at_angle(tip - middle)[:2]), part, CONFIG.link_radii[3], *BALL)[0] < gap:
            near = middle
        else:
            far = middle
    return tip - near


def test_a_hovering_link_leaves_a_resting_ball_exactly_in_place():
    start = at_angle(ball_angle_at_gap(FINGER, 2.0))  # within the reach test's margin, but not touching
    result = Arena(CONFIG).run(start, still(FINGER, 200))
    assert result.steps > 0 and not result.contact
    np.testing.assert_array_equal(result.state, start)
    nudged = Arena(CONFIG).run(at_angle(ball_angle_at_gap(FINGER, -1.0)), still(FINGER, 200))
    assert nudged.contact and nudged.moved


def test_skipped_rows_change_nothing():
    push = sweep(-40.0, 40.0, 0.2)
    approach = np.vstack([still(HIGH, 300), np.linspace(HIGH, push[0], 200), push])
    start = at_angle(-90.0)
    alone = Arena(CONFIG).run(start, np.vstack([np.linspace(HIGH, push[0], 200), push]), settle_seconds=4.0)
    longer = Arena(CONFIG).run(start, approach, settle_seconds=4.0)
    assert longer.contact
    np.testing.assert_array_equal(longer.state, alone.state)
    assert longer.steps == alone.steps


def test_jumps_over_still_rows_change_nothing():
    # push the ball, swing away low and wait while it stops, then sweep the whole track to hit it again: once it
    # rests the rows until the head comes back within reach are skipped, and the head must be re-posed there
    path = np.vstack([sweep(-40.0, 0.0, 0.1), sweep(0.0, -150.0, 0.5), still(sweep(-150.0, -150.0, 0.0)[0], 720),
                      sweep(-150.0, 150.0, 1.2)])  # fmt: skip
    start = at_angle(-90.0)
    whole = Arena(CONFIG).run(start, path, settle_seconds=3.0)
    assert whole.contact and whole.steps < len(path)
    split = 800  # the ball has stopped by then: the same episode in two runs
    first = Arena(CONFIG).run(start, path[: split + 1])
    np.testing.assert_array_equal(first.state[2:], 0.0)
    second = Arena(CONFIG).run(first.state, path[split:], settle_seconds=3.0)
    assert second.contact
    np.testing.assert_allclose(whole.state, second.state, atol=1e-6)
    checked_every_step = Arena(EVERY_STEP).run(start, path, settle_seconds=3.0)
    np.testing.assert_allclose(whole.state, checked_every_step.state, atol=1e-6)


def test_episodes_resume_exactly():
    start = at_angle(-95.0, speed=(30.0, -80.0), spin=2.0)
    path = sweep(-40.0, 40.0, 0.3)
    fresh = Arena(CONFIG).run(start, path, settle_seconds=0.5, record_track=True)
    used = Arena(CONFIG)
    used.run(at_angle(-90.0), sweep(-60.0, 60.0, 0.3), settle_seconds=1.0)
    used.run(at_angle(10.0, speed=(0.0, 400.0)), still(HIGH, 10), settle_seconds=0.3)
    again = used.run(start, path, settle_seconds=0.5, record_track=True)
    assert fresh.contact and fresh.steps > 0
    np.testing.assert_array_equal(again.state, fresh.state)
    np.testing.assert_array_equal(again.track, fresh.track)
    assert (again.steps, again.contact, again.moved, again.rolled_s) == (
        fresh.steps,
        fresh.contact,
        fresh.moved,
        fresh.rolled_s,
    )


def test_a_ball_off_the_track_is_reseeded():
    far = np.array([300.0, 0.0, 0.0, 0.0, 0.0])
    assert off_track(far, CONFIG) and off_track(np.full(5, np.nan), CONFIG)
    assert not off_track(at_angle(12.0, speed=(100.0, 0.0)), CONFIG)
    kept = Arena(CONFIG).run(far, still(HIGH, 5))
    assert kept.reseeded and kept.steps == 0
    np.testing.assert_allclose(kept.state, at_angle(0.0), atol=1e-9)  # no rng: back at its own angle
    drawn = [Arena(CONFIG).run(far, still(HIGH, 5), rng=np.random.default_rng(3)).state for _ in range(2)]
    np.testing.assert_array_equal(drawn[0], drawn[1])
    assert math.hypot(drawn[0][0], drawn[0][1]) == pytest.approx(CONFIG.track_radius)
    jammed = at_angle(45.0) * np.array([1.2, 1.2, 0, 0, 0])  # 29 mm outside the track, 9 beyond its groove
    assert Arena(CONFIG).run(jammed, still(HIGH, 5)).reseeded


def test_contact_gap_follows_the_sphere():
    radius, ball = 12.0, 33.5
    level = [-50.0, 60.0, ball, 50.0, 60.0, ball]  # a horizontal link level with the ball's centre, 60 mm away
    gap, normal = contact_gap((0.0, 0.0), level, radius, ball, ball)
    assert gap == pytest.approx(60.0 - ball - radius) and normal == pytest.approx((0.0, 1.0))
    above = [-50.0, 0.0, 2 * ball + radius + 0.1, 50.0, 0.0, 2 * ball + radius + 0.1]  # just above the ball
    assert contact_gap((0.0, 0.0), above, radius, ball, ball)[0] > 0.0
    touching_top = [-50.0, 0.0, 2 * ball + radius - 1.0, 50.0, 0.0, 2 * ball + radius - 1.0]
    assert contact_gap((0.0, 5.0), touching_top, radius, ball, ball)[0] < 0.0  # sideways room shrinks to a few mm
    raised_floor = contact_gap((0.0, 0.0), above, radius, ball, ball + 10.0)[0]  # the ball 10 mm higher
    assert raised_floor < 0.0


def test_bad_settings_and_inputs_are_rejected():
    with pytest.raises(SettingError, match="track_play"):
        ArenaConfig(track_play=-1.0)
    with pytest.raises(SettingError, match="link_radii"):
        ArenaConfig(link_radii=(12.0, 12.0))
    with pytest.raises(SettingError, match="overlap_correction"):
        ArenaConfig(overlap_correction=1.0)
    with pytest.raises(ValueError, match="state"):
        Arena(CONFIG).run(np.zeros(4), still(HIGH, 2))
    with pytest.raises(ValueError, match="settle"):
        Arena(CONFIG).run(at_angle(0.0), still(HIGH, 2), settle_seconds=-1.0)
