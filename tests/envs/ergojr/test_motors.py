"""The imprecise XL-320 motor model: clamping, deadband, speed cap, convergence, timing and determinism."""

import dataclasses

import numpy as np
import pytest

from imgep.envs.ergojr.motors import REGISTER_DEG, MotorConfig, execute, reset_path
from imgep.errors import SettingError

EXACT = MotorConfig(noise_deg=0.0)  # no positioning error: the path is the commanded gotos


def hold(goal: list[float], periods: int) -> np.ndarray:
    return np.tile(np.asarray(goal, dtype=np.float64), (periods, 1))


def test_shapes_and_timing(rng):
    trace = execute(hold([10, 0, 0, 0, 0, 0], 40), np.zeros(6), MotorConfig(), rng)
    assert trace.goals_deg.shape == trace.measured_deg.shape == (40, 6)
    assert trace.path_deg.shape == (40 * 36 + 1, 6)
    np.testing.assert_array_equal(trace.path_deg[0], np.zeros(6))
    np.testing.assert_array_equal(trace.final_deg, trace.path_deg[-1])
    assert MotorConfig().dt == pytest.approx(1 / 240)


def test_m1_saturates_at_the_hardware_limits(rng):
    commands = hold([180, 0, 0, 0, 0, 0], 30)
    commands[15:, 0] = -180
    trace = execute(commands, np.zeros(6), MotorConfig(), rng)
    assert set(trace.goals_deg[:, 0]) == {150.0, -150.0}
    assert np.abs(trace.path_deg[:, 0]).max() <= 150.0
    m2 = execute(hold([0, 200, 0, 0, 0, 0], 3), np.zeros(6), EXACT, rng).goals_deg[:, 1]
    np.testing.assert_array_equal(m2, 125.0)


def test_dmp_path_stays_within_limits(rng):
    commands = rng.uniform(-200, 200, (40, 6))
    path = execute(commands, np.zeros(6), MotorConfig(noise_deg=2.0), rng).path_deg
    low, high = np.asarray(MotorConfig().limits).T
    assert (path >= low).all() and (path <= high).all()


def test_deadband_keeps_the_motor_still(rng):
    small = 0.9 * REGISTER_DEG
    trace = execute(hold([small, -small, 0, 0, 0, 2 * REGISTER_DEG], 5), np.zeros(6), EXACT, rng)
    np.testing.assert_array_equal(trace.path_deg[:, :5], 0.0)
    assert trace.final_deg[5] > REGISTER_DEG  # just outside the deadband it moves


def test_goto_speed_follows_pypot_and_is_capped(rng):
    config = dataclasses.replace(EXACT, max_speed=400.0)
    trace = execute(hold([20, 0, 0, 0, 0, 100], 1), np.zeros(6), config, rng)
    speed = np.diff(trace.path_deg, axis=0) / config.dt  # °/s at every substep
    np.testing.assert_allclose(speed[:, 0], 20 / 0.2)  # |Δ| / reach_duration
    np.testing.assert_allclose(speed[:, 5], 400.0)  # 100 / 0.2 = 500 °/s is capped
    np.testing.assert_allclose(trace.final_deg[[0, 5]], [20 * 0.15 / 0.2, 400 * 0.15])


def test_a_long_hold_converges_to_the_goal(rng):
    goal = [40, -30, 20, -10, 15, 60]
    trace = execute(hold(goal, 40), np.zeros(6), EXACT, rng)
    np.testing.assert_allclose(trace.final_deg, goal, atol=REGISTER_DEG)
    noisy = execute(hold(goal, 40), np.zeros(6), MotorConfig(noise_deg=0.5), rng)
    np.testing.assert_allclose(noisy.measured_deg[-10:].mean(axis=0), goal, atol=0.5)


def test_reach_shorter_than_the_period_stops_at_the_goal(rng):
    config = dataclasses.replace(EXACT, reach_duration=0.1)
    trace = execute(hold([10, 0, 0, 0, 0, 0], 1), np.zeros(6), config, rng)
    np.testing.assert_allclose(trace.path_deg[:25, 0], np.minimum(np.arange(25) * config.dt * 100, 10))
    np.testing.assert_array_equal(trace.path_deg[25:, 0], 10.0)  # arrived after 0.1 s = 24 substeps


def test_path_is_continuous_and_consistent_with_measured(rng):
    commands = rng.uniform(-100, 100, (40, 6))
    trace = execute(commands, rng.uniform(-20, 20, 6), EXACT, rng)
    np.testing.assert_array_equal(trace.measured_deg, trace.path_deg[36::36])
    steps = np.abs(np.diff(trace.path_deg, axis=0))
    assert steps.max() <= EXACT.max_speed * EXACT.dt * (1 + 1e-9)  # no jumps at the period boundaries


def test_read_noise_touches_only_the_measurements(rng):
    commands = rng.uniform(-50, 50, (10, 6))
    config = dataclasses.replace(EXACT, read_noise_deg=1.0)
    trace = execute(commands, np.zeros(6), config, rng)
    exact = execute(commands, np.zeros(6), EXACT, rng)
    np.testing.assert_array_equal(trace.path_deg, exact.path_deg)
    assert 0.5 < np.std(trace.measured_deg - exact.measured_deg) < 1.5


def test_sag_droops_m2_and_m3(rng):
    trace = execute(hold([0, -20, 10, 0, 0, 0], 40), np.zeros(6), dataclasses.replace(EXACT, sag_deg=2.0), rng)
    np.testing.assert_allclose(trace.final_deg, [0, -18, 12, 0, 0, 0], atol=REGISTER_DEG)


def test_seeded_runs_are_identical():
    commands = np.random.default_rng(1).uniform(-100, 100, (40, 6))
    a, b = (execute(commands, np.zeros(6), MotorConfig(), np.random.default_rng(7)) for _ in range(2))
    np.testing.assert_array_equal(a.path_deg, b.path_deg)
    np.testing.assert_array_equal(a.measured_deg, b.measured_deg)
    c = execute(commands, np.zeros(6), MotorConfig(), np.random.default_rng(8))
    assert not np.array_equal(a.path_deg, c.path_deg)


def test_reset_path_reaches_zero_in_one_second():
    start = np.array([120, -30, 25, 60, -40, 70.0])
    path = reset_path(start, MotorConfig())
    assert path.shape == (241, 6)
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_array_equal(path[-1], 0.0)
    np.testing.assert_allclose(np.diff(path, axis=0), np.broadcast_to(-start / 240, (240, 6)), atol=1e-9)


def test_bad_settings_are_rejected():
    with pytest.raises(SettingError, match="reach_duration"):
        MotorConfig(reach_duration=0)
    with pytest.raises(SettingError, match="limits"):
        MotorConfig(limits=((0, 1),) * 5)
    with pytest.raises(ValueError, match="commands"):
        execute(np.zeros((4, 5)), np.zeros(6), MotorConfig(), np.random.default_rng(0))
