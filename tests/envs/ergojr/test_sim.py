"""The simulated ErgoJr arena as an environment: the contract, the episode, what the robot reports."""

import dataclasses
import json

import numpy as np
import pytest

from imgep.envs import ErgoJrSim, ErgoJrSimConfig, make_env
from imgep.envs.ergojr.kinematics import forward_kinematics
from imgep.errors import SettingError
from imgep.goalspaces import EngineeredGoalSpace


@pytest.fixture(scope="module")
def episodes():
    env = ErgoJrSim().seed(4)
    params = np.random.default_rng(4).uniform(-1.0, 1.0, (300, env.n_params))
    return env, env.rollout(params)


def test_the_robot_has_48_parameters_and_the_authors_engineered_space():
    env = ErgoJrSim()
    assert env.n_params == 48 and env.stateful and env.evaluated == "ball"
    space = EngineeredGoalSpace(env)
    assert space.dim == 5 and space.labels == ["ball_state_x", "ball_state_y", "eef_x", "eef_y", "eef_z"]
    assert space.context_dim() == 2  # the context ball's polar state only


def test_commands_are_clamped_and_measured_joints_follow_them(episodes):
    _, out = episodes
    assert out.commands.shape == (300, 40, 6) and out.commands.dtype == np.float32
    assert np.abs(out.commands[..., 0]).max() <= 150.0  # m1's DMP range of ±180° saturates at ±150°
    assert (np.abs(out.commands[..., 0]) == 150.0).any()
    error = np.abs(out.measured[:, -1] - out.commands[:, -1])
    assert np.median(error) < 5.0  # the motors end near their last goal, not exactly on it
    np.testing.assert_allclose(out.eef_m, forward_kinematics(out.joints)[:, -1])


def test_what_the_robot_saw_and_what_was_true(episodes):
    env, out = episodes
    seen = out.ball_detected
    assert seen.mean() > 0.9
    assert np.isnan(out.ball[~seen]).all() and np.isfinite(out.ball[seen]).all()
    # the tracked centre is the true centre seen through the camera (off only where the arm half hides the ball)
    true_px = env.config.camera.centre_px + np.array([1, -1]) * out.sim_ball * env.config.camera.scale_px_per_mm
    error = np.linalg.norm(out.ball_px[seen] - true_px[seen], axis=1)
    assert np.median(error) < 0.5 and np.percentile(error, 95) < 2.0
    assert np.isfinite(out.ball_state).all()  # the goal space's state: the last one seen where the ball was lost
    assert ((out.eef >= -0.1) & (out.eef <= 1.1)).all()  # the authors' min-max features


def test_the_ball_carries_over_from_one_episode_to_the_next(episodes):
    _, out = episodes
    after, before = out.sim_ball[:-1], out.sim_context_ball[1:]
    knocked = np.linalg.norm(after - before, axis=1) > 0.5  # the reset pose may push it
    assert knocked.mean() < 0.2
    np.testing.assert_array_equal(after[~knocked], before[~knocked])
    assert out.sim_moved.any()  # some random episodes do move it


def test_the_config_reads_back_from_json():
    config = ErgoJrSimConfig(settle_seconds=2.0)
    again = ErgoJrSimConfig(**json.loads(json.dumps(dataclasses.asdict(config))))
    assert again == config and hash(again.camera) == hash(config.camera)
    assert make_env("ergojr-sim", {"settle_angle": 0.1}).config.settle_angle == 0.1
    with pytest.raises(SettingError, match="settle_seconds"):
        ErgoJrSimConfig(settle_seconds=-1.0)


def test_bad_parameters_and_unseeded_use_are_refused():
    env = ErgoJrSim()
    with pytest.raises(RuntimeError, match="seed"):
        env.rollout(np.zeros((1, 48)))
    with pytest.raises(ValueError, match=r"\(N, 48\)"):
        env.seed(0).rollout(np.zeros((1, 56)))


def test_resuming_after_recorded_episodes_continues_the_same_world(episodes):
    env, out = episodes
    params = np.random.default_rng(4).uniform(-1.0, 1.0, (300, env.n_params))
    resumed = ErgoJrSim().seed(4, after=out.take(slice(0, 200))).rollout(params[200:])
    for name, column in resumed.arrays.items():
        np.testing.assert_array_equal(column, getattr(out, name)[200:], err_msg=name)
