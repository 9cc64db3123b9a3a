import numpy as np
import pytest

from imgep.contract import check_env
from imgep.envs import Arm2Balls, Arm2BallsConfig
from imgep.envs.arm2balls import WALK_CHUNK, arm_points, hand_positions
from imgep.errors import SettingError

LINKS = np.array([0.3, 0.2, 0.2, 0.1, 0.1, 0.05, 0.05])
FIELDS = ("ball", "distractor", "hand", "grasp_step")


def constant_pose(pose, n_steps=50) -> np.ndarray:
    return np.broadcast_to(np.asarray(pose, float), (1, n_steps, 7)).copy()


def resting_walks(n: int, n_steps: int = 50) -> np.ndarray:
    """Distractor paths (n, T, 2) that stay at the start: what a walk without noise gives."""
    return np.tile([0.7, -0.45], (n, n_steps, 1))


@pytest.mark.parametrize(
    ("pose", "hand"),
    [
        ([0, 0, 0, 0, 0, 0, 0], (1.0, 0.0)),  # rest pose: straight along +x
        ([0.5, 0, 0, 0, 0, 0, 0], (0.0, 1.0)),  # every link at π/2
        ([1, 0, 0, 0, 0, 0, 0], (-1.0, 0.0)),
        ([0.5, -0.5, 0, 0, 0, 0, 0], (0.7, 0.3)),  # first link up, the rest back along +x
        ([0, 1, 0, 0, 0, 0, 0], (0.3 - 0.7, 0.0)),  # folded back at the first joint
        ([0, 0, 0, 0, 0, 0, 0.5], (0.95, 0.05)),  # only the last link turns up
    ],
)
def test_forward_kinematics_hand_computed(pose, hand):
    np.testing.assert_allclose(hand_positions(constant_pose(pose), LINKS)[0, -1], hand, atol=1e-12)
    points = arm_points(np.asarray(pose, float), LINKS)  # the joints drawn by render_human
    assert points.shape == (8, 2)
    np.testing.assert_array_equal(points[0], [0.0, 0.0])
    np.testing.assert_allclose(points[-1], hand, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.diff(points, axis=0), axis=1), LINKS, atol=1e-12)


def test_links_must_sum_to_reach_one():
    q = np.random.default_rng(0).uniform(-1, 1, (100, 50, 7))
    assert (np.linalg.norm(hand_positions(q, LINKS), axis=-1) <= 1 + 1e-12).all()


def test_rest_pose_leaves_the_ball_in_place():
    env = Arm2Balls()
    out = env.simulate(constant_pose(np.zeros(7)), resting_walks(1))
    np.testing.assert_array_equal(out.ball, [[0.6, 0.6]])
    assert out.grasp_step[0] == -1


def sweep_through_ball(env: Arm2Balls) -> np.ndarray:
    """Arm straight, turning its base from angle 0 to 0.5π and back: the hand passes (cos π/4, sin π/4)."""
    base = np.concatenate([np.linspace(0, 0.5, 25), np.linspace(0.5, 0.1, 25)])
    q = np.zeros((1, 50, 7))
    q[0, :, 0] = base
    q[0, :, 1] = -0.25 * (base > 0.2)  # bend the arm so the hand sweeps closer to the ball at (0.6, 0.6)
    return q


def test_grasp_makes_the_ball_follow_the_hand_to_the_end():
    env = Arm2Balls(object_size=0.3)
    q = sweep_through_ball(env)
    walks = resting_walks(1)
    out = env.simulate(q, walks, trajectories=True)
    np.testing.assert_array_equal(out.path_q, q)
    np.testing.assert_array_equal(out.path_distractor, walks)
    hand = out.path_hand[0]
    dist = np.linalg.norm(hand - [0.6, 0.6], axis=1)
    first = int(np.argmax(dist < 0.3))
    assert dist.min() < 0.3 and out.grasp_step[0] == first
    np.testing.assert_array_equal(out.path_ball[0, :first], np.tile([0.6, 0.6], (first, 1)))
    np.testing.assert_array_equal(out.path_ball[0, first:], hand[first:])  # sticks, never released
    np.testing.assert_array_equal(out.ball[0], hand[-1])
    assert np.linalg.norm(out.ball[0] - [0.6, 0.6]) > 0.3  # and it was carried away


def test_grasp_radius_is_strict_and_configurable():
    q = sweep_through_ball(Arm2Balls())
    hand = hand_positions(q, LINKS)[0]
    closest = np.linalg.norm(hand - [0.6, 0.6], axis=1).min()
    below = Arm2Balls(object_size=closest * 0.999).simulate(q, resting_walks(1))
    above = Arm2Balls(object_size=closest * 1.001).simulate(q, resting_walks(1))
    assert below.grasp_step[0] == -1 and above.grasp_step[0] >= 0


def distractor_paths(env: Arm2Balls, n: int, seed: int) -> np.ndarray:
    """The distractor walks (n, T, 2) of the first n episodes of ``env`` seeded with ``seed``."""
    params = np.zeros((n, env.n_params))
    return env.seed(seed).rollout(params, trajectories=True).path_distractor


def test_distractor_walk_is_clipped_and_seeded():
    env = Arm2Balls(distractor_noise=5.0)
    paths = distractor_paths(env, 200, 1)
    assert paths.shape == (200, 50, 2)
    assert np.abs(paths).max() == 0.95
    still = distractor_paths(Arm2Balls(distractor_noise=0.0), 3, 1)
    np.testing.assert_array_equal(still, np.tile([0.7, -0.45], (3, 50, 1)))
    np.testing.assert_array_equal(paths, distractor_paths(env, 200, 1))
    assert not np.array_equal(paths, distractor_paths(env, 200, 2))


def test_distractor_steps_have_the_configured_spread():
    paths = distractor_paths(Arm2Balls(controller="rbf"), 4000, 2)
    steps = np.diff(paths[:, :10], axis=1)  # early steps, before the walls are reached
    assert steps.std() == pytest.approx(0.1, rel=0.05)


def test_random_parameters_rarely_move_the_ball_with_rbf(rng):
    out = Arm2Balls(controller="rbf").seed(0).rollout(rng.uniform(-1, 1, (20000, 49)))
    assert 0.01 < np.mean(out.grasp_step >= 0) < 0.03  # spec: about 2 % with object_size 0.1


def test_rerun_equals_a_fresh_rollout(env, rng):
    """Re-running parameters reuses their arm and ball and takes the next walk: exactly what a rollout gives."""
    params = rng.uniform(-1, 1, (6, env.n_params))
    other = Arm2Balls(env.config).seed(0)
    first = env.rollout(params)
    assert other.rollout(params).distractor.tolist() == first.distractor.tolist()
    reused = env.rerun(params, first)
    again = other.rollout(params)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(reused, name), getattr(again, name))
    assert not np.array_equal(reused.distractor, first.distractor)  # a fresh walk, not the previous one


def test_batch_and_single_rollouts_agree(env, rng):
    """Episode i takes the i-th walk of the stream whatever the batches, across the stream's chunks too."""
    n = WALK_CHUNK + 100
    params = rng.uniform(-1, 1, (n, env.n_params))
    batch = env.rollout(params)
    other = Arm2Balls(env.config).seed(0)
    bounds = [0, 1, 38, 300, 301, WALK_CHUNK - 1, WALK_CHUNK + 1, n]
    pieces = [other.rollout(params[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    np.testing.assert_allclose(batch.ball, np.concatenate([p.ball for p in pieces]), atol=1e-14)
    np.testing.assert_allclose(batch.hand, np.concatenate([p.hand for p in pieces]), atol=1e-14)
    np.testing.assert_array_equal(batch.distractor, np.concatenate([p.distractor for p in pieces]))


def test_seeding_resumes_after_recorded_episodes(env, rng):
    params = rng.uniform(-1, 1, (50, env.n_params))
    whole = env.rollout(params)
    resumed = Arm2Balls(env.config).seed(0, after=whole.take(slice(0, 20))).rollout(params[20:])
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(resumed, name), getattr(whole, name)[20:])
    fresh = Arm2Balls(env.config).seed(0).rollout(params[20:])
    assert not np.array_equal(fresh.distractor, whole.distractor[20:])  # resuming is not restarting


def test_environment_contract(env):
    check_env(env)


def test_random_start_is_a_context():
    env = Arm2Balls(random_start=True)
    check_env(env)
    assert [f.name for f in env.context_fields] == ["ball_start"]
    env.seed(3)
    context = env.context()
    params = np.zeros((500, env.n_params))  # the rest pose never grasps a ball that starts away from it
    out = env.rollout(params)
    np.testing.assert_array_equal(context.ball_start[0], out.ball_start[0])
    assert out.ball_start.shape == (500, 2) and np.abs(out.ball_start).max() <= 0.9
    assert out.ball_start.std(axis=0).min() > 0.4  # uniform in [-0.9, 0.9]: σ ≈ 0.52
    still = out.grasp_step < 0
    assert still.mean() > 0.9
    np.testing.assert_array_equal(out.ball[still], out.ball_start[still])
    # the starts come from their own stream: the distractor walks are those of the fixed-start environment
    np.testing.assert_array_equal(out.distractor, Arm2Balls().seed(3).rollout(params).distractor)


def test_bad_configuration_and_inputs():
    with pytest.raises(SettingError, match=r"^object_size 0: must be > 0$"):
        Arm2BallsConfig(object_size=0)
    with pytest.raises(SettingError, match=r"^controller 'pid': choose one of dmp, rbf$"):
        Arm2BallsConfig(controller="pid")
    with pytest.raises(SettingError, match=r"^ball_render_radius -0.1: must be > 0$"):
        Arm2BallsConfig(ball_render_radius=-0.1)
    with pytest.raises(SettingError, match=r"^distractor_render_radius nan: must be > 0$"):
        Arm2BallsConfig(distractor_render_radius=float("nan"))
    assert issubclass(SettingError, ValueError)
    env = Arm2Balls()
    with pytest.raises(RuntimeError, match=r"call seed\(\) before"):
        env.rollout(np.zeros((1, 56)))
    assert env.seed(0) is env
    with pytest.raises(ValueError, match="distractor paths must have shape"):
        env.simulate(np.zeros((2, 50, 7)), np.zeros((2, 49, 2)))
    with pytest.raises(ValueError, match="joint commands"):
        env.simulate(np.zeros((1, 50, 6)), resting_walks(1))
    with pytest.raises(ValueError, match="q: expected"):
        arm_points(np.zeros(6), LINKS)


def test_observation_of_final_states(rng):
    env = Arm2Balls().seed(0)
    out = env.rollout(rng.uniform(-1, 1, (5, 56)))
    images = env.observe(out)
    assert images.shape == (5, 64, 64, 3) and images.dtype == np.uint8
    row, col = (32 + 32 * out.distractor[0, 1]).astype(int), (32 + 32 * out.distractor[0, 0]).astype(int)
    np.testing.assert_array_equal(images[0, row, col], [0, 0, 255])
