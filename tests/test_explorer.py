import numpy as np
import pytest

from imgep.algorithms import build_goal_space, get_algorithm
from imgep.contract import Outcome
from imgep.envs import Arm2Balls
from imgep.errors import SettingError
from imgep.explorer import ExploreConfig, Explorer, ResumeError
from imgep.metrics import coverage


def make(algo, controller="rbf", seed=0, env=None, model=None, train_config=None, **settings):
    env = env or Arm2Balls(controller=controller)
    goal_space = build_goal_space(algo, env, model=model, train_config=train_config)
    config = get_algorithm(algo).explore_config(settings.pop("episodes", 10_000), **settings)
    return Explorer(env, goal_space, config, seed)


def run(algo, controller="rbf", seed=0, **kwargs):
    explorer = make(algo, controller, seed, **kwargs)
    return explorer, explorer.run().arrays()


def names(explorer, arrays):
    return np.array(explorer.phases)[arrays["phase"]]


def assert_same(a: dict, b: dict):
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


# ------------------------------------------------------------------------------------------------------------------
# the block schedule (simulation)
# ------------------------------------------------------------------------------------------------------------------
def test_schedule_bootstrap_then_blocks_of_four_explore_and_one_exploit():
    explorer, h = run("rge-efr", episodes=123, bootstrap=100)
    phases = names(explorer, h)
    assert len(phases) == 123 and (phases[:100] == "bootstrap").all()
    assert list(phases[100:]) == (["explore"] * 4 + ["exploit"]) * 4 + ["explore"] * 3  # last block truncated
    assert np.isnan(h["goal"][:100]).all() and (h["module"][:100] == -1).all()
    goals = h["goal"][100:]
    assert not np.isnan(goals).any()
    for block in range(4):  # one goal per block
        rows = goals[5 * block : 5 * block + 5]
        assert (rows == rows[0]).all()
    assert (goals >= -1).all() and (goals <= 1).all()


def test_exploit_replays_the_nearest_archived_parameters_without_noise():
    explorer, h = run("rge-efr", episodes=400, bootstrap=100)
    exploit = np.flatnonzero(names(explorer, h) == "exploit")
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
    again = Arm2Balls(controller="rbf").seed(0).rollout(h["params"])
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
    assert_same(a, b)
    assert not np.array_equal(a["params"], c["params"])
    assert not np.array_equal(a["distractor"], c["distractor"])


def test_bootstrap_is_the_rpe_run_of_the_same_seed():
    _, rpe = run("rpe", seed=7, episodes=300)
    _, rge = run("rge-efr", seed=7, episodes=300, bootstrap=150)
    for name in ("params", "ball", "distractor"):
        np.testing.assert_array_equal(rge[name][:150], rpe[name][:150])


def test_rpe_and_whole_budget_sizes():
    explorer, h = run("rpe", episodes=5000, chunk=1024, bootstrap=10)
    assert len(h["ball"]) == 5000 and (h["phase"] == 0).all() and explorer.config.bootstrap == 5000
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


def test_invalid_settings_name_the_setting():
    with pytest.raises(SettingError, match=r"bootstrap 11: must lie in \[0, episodes = 10\]"):
        ExploreConfig(episodes=10, bootstrap=11)
    with pytest.raises(SettingError, match="episodes 0"):
        ExploreConfig(episodes=0)
    with pytest.raises(SettingError, match="n_exploit"):
        ExploreConfig(n_explore=0, n_exploit=0)
    with pytest.raises(SettingError, match="contextual True: needs the episode schedule"):
        ExploreConfig(contextual=True)


# ------------------------------------------------------------------------------------------------------------------
# ask / tell, and resuming from a history
# ------------------------------------------------------------------------------------------------------------------
def step_by_step(explorer: Explorer, sizes) -> dict:
    """Drive ``explorer`` from outside: tell each proposal's outcomes in pieces of the given sizes, in turn."""
    env = explorer.env.seed(explorer.env_seed)
    turn = 0
    while not explorer.done:
        p = explorer.ask(env.context() if explorer.config.contextual else None)
        k = min(len(p), sizes[turn % len(sizes)])
        turn += 1
        if p.repeats is None:
            outcome = env.rollout(p.params[:k])
        else:
            outcome = env.rerun(p.params[:k], explorer.history.outcome(slice(p.repeats, p.repeats + 1)))
        explorer.tell(outcome)
    return explorer.history.arrays()


@pytest.mark.parametrize("algo", ["rpe", "rge-efr", "mge-efr"])
def test_ask_tell_from_outside_in_any_pieces_gives_the_run_history(algo):
    _, whole = run(algo, episodes=640, bootstrap=100, chunk=256)
    assert_same(step_by_step(make(algo, episodes=640, bootstrap=100, chunk=256), [1, 3, 1000]), whole)


def test_a_proposal_told_in_part_is_asked_again_for_the_rest():
    explorer = make("rge-efr", episodes=200, bootstrap=100, chunk=64)
    env = explorer.env.seed(explorer.env_seed)
    first = explorer.ask()
    assert len(first) == 64 and first.phase == "bootstrap"
    explorer.tell(env.rollout(first.params[:10]))
    again = explorer.ask()
    assert len(again) == 54
    np.testing.assert_array_equal(again.params, first.params[10:])
    with pytest.raises(ValueError, match="55 outcomes for a pending proposal of 54"):
        explorer.tell(env.rollout(np.zeros((55, env.n_params))))


RESUME_CASES = {
    "rpe": dict(episodes=700, chunk=256),
    "rge-efr": dict(episodes=700, bootstrap=100, chunk=64),
    "mge-efr": dict(episodes=700, bootstrap=100),
    "rge-efr-episode": dict(episodes=700, bootstrap=100, schedule="episode", interest_init=0.0),
    "mge-efr-contextual": dict(episodes=500, bootstrap=100, schedule="episode", contextual=True,
                               env=Arm2Balls(controller="rbf", random_start=True)),
}  # fmt: skip


@pytest.mark.parametrize("case", list(RESUME_CASES))
@pytest.mark.parametrize("cut", [0, 1, 99, 100, 101, 103, 104, 105, 337, 499])
def test_resuming_at_any_episode_gives_the_uninterrupted_history(case, cut):
    algo = case.split("-episode")[0].split("-contextual")[0]
    settings = dict(RESUME_CASES[case])
    _, whole = run(algo, **settings)
    resumed = make(algo, **settings)
    resumed.replay({k: v[:cut] for k, v in whole.items()})
    assert resumed.history.size == cut
    assert_same(resumed.run().arrays(), whole)


def test_resuming_a_learned_run_with_its_model(vae):
    settings = dict(episodes=520, bootstrap=100, model=vae)
    _, whole = run("rge-vae", **settings)
    for cut in (100, 102, 333):
        resumed = make("rge-vae", **settings)
        resumed.replay({k: v[:cut] for k, v in whole.items()})
        assert_same(resumed.run().arrays(), whole)


def test_resuming_an_online_run_retrains_its_model_identically():
    from imgep.vae import preset

    settings = dict(episodes=260, bootstrap=200, train_config=preset("vae", epochs=1, threads=1))
    _, whole = run("rge-online", **settings)
    resumed = make("rge-online", **settings)
    resumed.replay({k: v[:230] for k, v in whole.items()})
    assert_same(resumed.run().arrays(), whole)


def test_replay_refuses_episodes_another_seed_recorded():
    _, other = run("rge-efr", seed=1, episodes=300, bootstrap=100)
    explorer = make("rge-efr", seed=2, episodes=300, bootstrap=100)
    with pytest.raises(ResumeError, match="episode 0: the recorded bootstrap episode is not what seed 2"):
        explorer.replay(other)
    with pytest.raises(ResumeError, match="300 recorded episodes exceed the budget of 200"):
        make("rge-efr", episodes=200).replay(other)


# ------------------------------------------------------------------------------------------------------------------
# the robot's meta-policy: the per-episode schedule and the contextual nearest neighbour (spec section 3.2)
# ------------------------------------------------------------------------------------------------------------------
def test_episode_schedule_random_explore_and_exploit_fractions():
    explorer, h = run("rge-efr", episodes=4100, bootstrap=100, schedule="episode", random_episodes=0.1,
                      exploit_probability=0.2)  # fmt: skip
    phases = names(explorer, h)[100:]
    assert explorer.phases == ("bootstrap", "explore", "exploit", "random")
    assert abs(np.mean(phases == "random") - 0.1) < 0.02
    goal_directed = phases[phases != "random"]
    assert abs(np.mean(goal_directed == "exploit") - 0.2) < 0.03
    assert np.isnan(h["goal"][100:][phases == "random"]).all()
    assert not np.isnan(h["goal"][100:][phases != "random"]).any()


def test_episode_schedule_exploits_while_the_interest_is_zero_and_only_exploits_update_it():
    explorer = make("rge-efr", episodes=103, bootstrap=100, schedule="episode", random_episodes=0.0,
                    exploit_probability=0.0, interest_init=0.0, interest_window=1)  # fmt: skip
    h = explorer.run().arrays()
    phases = list(names(explorer, h)[100:])
    # interest 0 at first: the first goal-directed episode exploits; its progress sample is 0 (no earlier goal),
    # so the interest stays 0 and the next one exploits too; then a non-zero progress makes it explore
    assert phases[0] == "exploit"
    for i, phase in enumerate(phases):
        nearest = np.argmin(((h["encoding"][: 100 + i] - h["goal"][100 + i]) ** 2).sum(axis=1))
        if phase == "exploit":
            np.testing.assert_array_equal(h["params"][100 + i], h["params"][nearest])
        else:
            assert 0 < np.abs(h["params"][100 + i] - h["params"][nearest]).max() < 0.5
    updates = explorer.chooser._count[0]
    assert updates == phases.count("exploit")


def test_episode_schedule_with_every_episode_random_is_rpe_after_the_bootstrap():
    explorer, h = run("rge-efr", episodes=400, bootstrap=100, schedule="episode", random_episodes=1.0)
    assert (names(explorer, h)[100:] == "random").all() and (h["module"][100:] == -1).all()
    assert explorer.chooser._count[0] == 0


def contextual_outcome(ball_start, ball, distractor=(0.0, 0.0)):
    return Outcome(
        {
            "ball": np.array([ball], float),
            "distractor": np.array([distractor], float),
            "hand": np.zeros((1, 2)),
            "grasp_step": np.array([-1]),
            "ball_start": np.array([ball_start], float),
        }
    )


def test_contextual_nearest_neighbour_searches_context_then_outcome_by_hand():
    """Three archived episodes; the query is [current context, goal] over context + module dimensions."""
    env = Arm2Balls(random_start=True)
    explorer = make("mge-efr", env=env, episodes=4, bootstrap=3, schedule="episode", contextual=True,
                    random_episodes=0.0, exploit_probability=1.0, module_epsilon=1.0)  # fmt: skip
    archive = [((-0.8, -0.8), (0.5, 0.5)), ((0.8, 0.8), (-0.5, -0.5)), ((0.7, 0.8), (0.6, 0.4))]
    for start, ball in archive:
        explorer.ask(contextual_outcome(start, start).take(slice(0, 1)))
        explorer.tell(contextual_outcome(start, ball))
    params = explorer.history.params[:3]
    now = contextual_outcome((0.75, 0.75), (0.75, 0.75))
    p = explorer.ask(now)
    np.testing.assert_array_equal(p.context_code, [0.75, 0.75])
    assert p.phase == "exploit" and p.repeats is None  # another context: a new episode, not a rerun
    goal = p.goal
    if p.module == 1:  # the ball module: keys (context, ball)
        keys = [np.concatenate([s, b]) for s, b in archive]
    else:  # the distractor module: every distractor is (0, 0)
        keys = [np.concatenate([s, (0.0, 0.0)]) for s, _ in archive]
    query = np.concatenate([[0.75, 0.75], goal])
    expected = int(np.argmin([np.sum((k - query) ** 2) for k in keys]))
    assert expected in (1, 2)  # the context rules out episode 0, whatever the goal
    np.testing.assert_array_equal(p.params[0], params[expected])


def test_contextual_runs_record_the_context_and_its_encoding():
    env = Arm2Balls(controller="rbf", random_start=True)
    explorer, h = run("rge-efr", env=env, episodes=300, bootstrap=100, schedule="episode", contextual=True)
    np.testing.assert_array_equal(h["context_encoding"], h["ball_start"])
    assert (np.abs(h["ball_start"]) <= 0.9).all() and len(np.unique(h["ball_start"][:, 0])) == 300
    moved = np.linalg.norm(h["ball"] - h["ball_start"], axis=1) > 0
    assert moved.any()
