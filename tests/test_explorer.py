import numpy as np
import pytest

from imgep.algorithms import build_goal_space
from imgep.envs import Arm2Balls
from imgep.explorer import EpisodeSource, ExploreConfig, Explorer
from imgep.history import PHASES
from imgep.metrics import coverage


def run(algo, controller="rbf", seed=0, **config):
    env = Arm2Balls(controller=controller)
    goal_space = build_goal_space(algo, env)
    if goal_space is None:
        config["bootstrap"] = config.get("episodes", ExploreConfig.episodes)
    explorer = Explorer(env, goal_space, ExploreConfig(**config), seed)
    return explorer, explorer.run().arrays()


def test_schedule_bootstrap_then_blocks_of_four_explore_and_one_exploit():
    _, h = run("rge-efr", episodes=123, bootstrap=100)
    names = np.array(PHASES)[h["phase"]]
    assert len(names) == 123 and (names[:100] == "bootstrap").all()
    assert list(names[100:]) == (["explore"] * 4 + ["exploit"]) * 4 + ["explore"] * 3  # last block truncated
    assert np.isnan(h["goal"][:100]).all() and (h["module"][:100] == -1).all()
    goals = h["goal"][100:]
    assert not np.isnan(goals).any()
    for block in range(4):  # one goal per block
        rows = goals[5 * block : 5 * block + 5]
        assert (rows == rows[0]).all()
    assert (goals >= -1).all() and (goals <= 1).all()


def test_exploit_replays_the_nearest_archived_parameters_without_noise():
    _, h = run("rge-efr", episodes=400, bootstrap=100)
    exploit = np.flatnonzero(h["phase"] == PHASES.index("exploit"))
    for i in exploit[:20]:
        archive = h["encoding"][:i]
        nearest = np.argmin(((archive - h["goal"][i]) ** 2).sum(axis=1))
        np.testing.assert_array_equal(h["params"][i], h["params"][nearest])
        np.testing.assert_array_equal(h["ball"][i], h["ball"][nearest])  # the arm repeats; the distractor moves


def test_explore_perturbs_the_nearest_neighbour_before_the_block():
    _, h = run("rge-efr", episodes=300, bootstrap=100, noise=0.05)
    first = 100
    nearest = np.argmin(((h["encoding"][:first] - h["goal"][first]) ** 2).sum(axis=1))
    deltas = h["params"][first : first + 4] - h["params"][nearest]
    assert 0.03 < np.abs(deltas).mean() < 0.06  # E|N(0, 0.05²)| = 0.04, a little less where clipped


def test_recorded_outcomes_match_a_fresh_rollout_of_the_recorded_parameters():
    explorer, h = run("mge-efr", episodes=600, bootstrap=100)
    env = explorer.env
    again = env.rollout(h["params"], np.random.default_rng(0))
    np.testing.assert_allclose(again.ball, h["ball"], atol=1e-12)
    np.testing.assert_allclose(h["encoding"], np.hstack([h["distractor"], h["ball"]]))


def test_modular_goals_fill_only_the_chosen_modules_dimensions():
    _, h = run("mge-efr", episodes=1100, bootstrap=100)
    rows = h["module"] >= 0
    modules = h["module"][rows]
    goals = h["goal"][rows]
    assert set(np.unique(modules)) == {0, 1}
    assert np.isnan(goals[modules == 0][:, 2:]).all() and not np.isnan(goals[modules == 0][:, :2]).any()
    assert np.isnan(goals[modules == 1][:, :2]).all() and not np.isnan(goals[modules == 1][:, 2:]).any()


def test_learning_progress_prefers_the_controllable_ball():
    explorer, h = run("mge-efr", episodes=5000, bootstrap=100)
    ball_share = np.mean(h["module"][h["module"] >= 0] == 1)
    assert explorer.chooser.interest[1] > explorer.chooser.interest[0]
    assert ball_share > 0.6


@pytest.mark.parametrize("algo", ["rpe", "rge-efr", "mge-efr"])
def test_same_seed_bit_identical_different_seed_differs(algo):
    _, a = run(algo, seed=3, episodes=700)
    _, b = run(algo, seed=3, episodes=700)
    _, c = run(algo, seed=4, episodes=700)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["params"], c["params"])
    assert not np.array_equal(a["distractor"], c["distractor"])


def test_bootstrap_is_the_rpe_run_of_the_same_seed():
    _, rpe = run("rpe", seed=7, episodes=300)
    _, rge = run("rge-efr", seed=7, episodes=300, bootstrap=150)
    for name in ("params", "ball", "distractor"):
        np.testing.assert_array_equal(rge[name][:150], rpe[name][:150])


def test_distractor_stream_does_not_depend_on_batching():
    env = Arm2Balls()
    params = np.zeros((2500, env.n_params))
    one = EpisodeSource(env, np.random.default_rng(5)).rollout(params)
    source = EpisodeSource(env, np.random.default_rng(5))
    pieces = [source.rollout(params[a:b]) for a, b in [(0, 1), (1, 5), (5, 1500), (1500, 2500)]]
    np.testing.assert_array_equal(one.distractor, np.concatenate([p.distractor for p in pieces]))


def test_rpe_and_whole_budget_sizes():
    _, h = run("rpe", episodes=5000, chunk=1024)
    assert len(h["ball"]) == 5000 and (h["phase"] == 0).all()
    _, h = run("rge-efr", episodes=100, bootstrap=100)
    assert (h["phase"] == 0).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rge_efr_explores_far_better_than_rpe_with_the_authors_controller(seed):
    _, rpe = run("rpe", "rbf", seed, episodes=2000)
    _, rge = run("rge-efr", "rbf", seed, episodes=2000, bootstrap=100)
    assert coverage(rge["ball"]) > 2.5 * coverage(rpe["ball"])


def test_goal_exploration_beats_rpe_with_the_paper_controller():
    rpe = [coverage(run("rpe", "dmp", s, episodes=3000)[1]["ball"]) for s in range(3)]
    rge = [coverage(run("rge-efr", "dmp", s, episodes=3000, bootstrap=100)[1]["ball"]) for s in range(3)]
    mge = [coverage(run("mge-efr", "dmp", s, episodes=3000, bootstrap=100)[1]["ball"]) for s in range(3)]
    assert np.mean(rge) > np.mean(rpe)
    assert min(mge) > max(rpe) + 0.1


def test_invalid_budgets():
    with pytest.raises(ValueError, match="bootstrap"):
        ExploreConfig(episodes=10, bootstrap=11)
    with pytest.raises(ValueError, match="episodes"):
        ExploreConfig(episodes=0)
    with pytest.raises(ValueError, match="n_exploit"):
        ExploreConfig(n_explore=0, n_exploit=0)
