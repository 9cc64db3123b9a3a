import numpy as np
import pytest

from imgep.envs import Arm2Balls, Arm2BallsConfig
from imgep.envs.arm2balls import hand_positions, repeat_outcome
from imgep.envs.checker import check_env

LINKS = np.array([0.3, 0.2, 0.2, 0.1, 0.1, 0.05, 0.05])


def constant_pose(pose, n_steps=50) -> np.ndarray:
    return np.broadcast_to(np.asarray(pose, float), (1, n_steps, 7)).copy()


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


def test_links_must_sum_to_reach_one():
    q = np.random.default_rng(0).uniform(-1, 1, (100, 50, 7))
    assert (np.linalg.norm(hand_positions(q, LINKS), axis=-1) <= 1 + 1e-12).all()


def test_rest_pose_leaves_the_ball_in_place():
    env = Arm2Balls()
    out = env.simulate(constant_pose(np.zeros(7)), np.random.default_rng(0))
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
    out = env.simulate(q, np.random.default_rng(0), trajectories=True)
    hand = out.trajectories["hand"][0]
    dist = np.linalg.norm(hand - [0.6, 0.6], axis=1)
    first = int(np.argmax(dist < 0.3))
    assert dist.min() < 0.3 and out.grasp_step[0] == first
    np.testing.assert_array_equal(out.trajectories["ball"][0, :first], np.tile([0.6, 0.6], (first, 1)))
    np.testing.assert_array_equal(out.trajectories["ball"][0, first:], hand[first:])  # sticks, never released
    np.testing.assert_array_equal(out.ball[0], hand[-1])
    assert np.linalg.norm(out.ball[0] - [0.6, 0.6]) > 0.3  # and it was carried away


def test_grasp_radius_is_strict_and_configurable():
    q = sweep_through_ball(Arm2Balls())
    hand = hand_positions(q, LINKS)[0]
    closest = np.linalg.norm(hand - [0.6, 0.6], axis=1).min()
    below = Arm2Balls(object_size=closest * 0.999).simulate(q, np.random.default_rng(0))
    above = Arm2Balls(object_size=closest * 1.001).simulate(q, np.random.default_rng(0))
    assert below.grasp_step[0] == -1 and above.grasp_step[0] >= 0


def test_distractor_walk_is_clipped_and_seeded():
    env = Arm2Balls(distractor_noise=5.0)
    paths = env.distractor_paths(200, np.random.default_rng(1))
    assert paths.shape == (200, 50, 2)
    assert np.abs(paths).max() == 0.95
    still = Arm2Balls(distractor_noise=0.0).distractor_paths(3, np.random.default_rng(1))
    np.testing.assert_array_equal(still, np.tile([0.7, -0.45], (3, 50, 1)))
    np.testing.assert_array_equal(paths, env.distractor_paths(200, np.random.default_rng(1)))


def test_distractor_steps_have_the_configured_spread():
    paths = Arm2Balls().distractor_paths(4000, np.random.default_rng(2))
    steps = np.diff(paths[:, :10], axis=1)  # early steps, before the walls are reached
    assert steps.std() == pytest.approx(0.1, rel=0.05)


def test_random_parameters_rarely_move_the_ball_with_rbf(rng):
    out = Arm2Balls(controller="rbf").rollout(rng.uniform(-1, 1, (20000, 49)), rng)
    assert 0.01 < np.mean(out.grasp_step >= 0) < 0.03  # spec: about 2 % with object_size 0.1


def test_repeat_outcome_equals_a_fresh_rollout(env, rng):
    params = rng.uniform(-1, 1, (6, env.n_params))
    walks = env.distractor_paths(6, rng)
    first = env.rollout(params, distractor=env.distractor_paths(6, rng))
    again = env.rollout(params, distractor=walks)
    reused = repeat_outcome(first, walks)
    for name in ("ball", "distractor", "hand", "grasp_step"):
        np.testing.assert_array_equal(getattr(reused, name), getattr(again, name))


def test_batch_and_single_rollouts_agree(env, rng):
    params = rng.uniform(-1, 1, (300, env.n_params))
    walks = env.distractor_paths(300, rng)
    batch = env.rollout(params, distractor=walks)
    single = [env.rollout(params[i : i + 1], distractor=walks[i : i + 1]) for i in range(0, 300, 37)]
    np.testing.assert_allclose(batch.ball[::37], np.concatenate([s.ball for s in single]), atol=1e-14)


def test_environment_contract(env):
    check_env(env)


def test_bad_configuration_and_inputs():
    with pytest.raises(ValueError, match="object_size"):
        Arm2BallsConfig(object_size=0)
    env = Arm2Balls()
    with pytest.raises(ValueError, match="rng or precomputed"):
        env.rollout(np.zeros((1, 56)))
    with pytest.raises(ValueError, match="distractor paths must have shape"):
        env.rollout(np.zeros((2, 56)), distractor=np.zeros((2, 49, 2)))
    with pytest.raises(ValueError, match="joint commands"):
        env.simulate(np.zeros((1, 50, 6)), np.random.default_rng(0))


def test_observation_of_final_states(rng):
    env = Arm2Balls()
    out = env.rollout(rng.uniform(-1, 1, (5, 56)), rng)
    images = env.observe(out)
    assert images.shape == (5, 64, 64, 3) and images.dtype == np.uint8
    row, col = (32 + 32 * out.distractor[0, 1]).astype(int), (32 + 32 * out.distractor[0, 0]).astype(int)
    np.testing.assert_array_equal(images[0, row, col], [0, 0, 255])
