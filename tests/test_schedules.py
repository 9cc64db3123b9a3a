"""The goal-directed schedules by hand, on a small archive: what each proposes, and what it takes in.

Whole runs of both schedules (their phases, resuming them at any episode) are in tests/test_explorer.py.
"""

from dataclasses import dataclass

import numpy as np
import pytest

from imgep.metapolicy import NearestNeighbourPolicy
from imgep.sampling import ModuleChooser, UniformBox
from imgep.schedules import SCHEDULES, BlockSchedule, EpisodeSchedule

P, CAPACITY = 3, 64


@dataclass
class Module:
    dims: tuple[int, ...]
    sampler: UniformBox


class Run:
    """A schedule over an archive of ``codes`` (n, D) reached by parameters i * 0.01, and a way to tell it."""

    def __init__(self, schedule_class, codes, *, modules=((0, 1),), seed=0, **settings):
        dim = codes.shape[1]
        self.params, self.keys = np.zeros((CAPACITY, P)), np.full((dim, CAPACITY), np.nan)
        self.policy = NearestNeighbourPolicy(self.params, self.keys, noise=0.05)
        self.modules = [Module(d, UniformBox(len(d))) for d in modules]
        self.chooser = ModuleChooser(len(modules), capacity=CAPACITY, dims=[len(d) for d in modules])
        self.timings = {"nearest": 0.0}
        self.schedule = schedule_class(**settings, modules=self.modules, chooser=self.chooser, policy=self.policy,
                                       rng=np.random.default_rng(seed), timings=self.timings)  # fmt: skip
        self.archive(np.arange(len(codes))[:, None] * np.full(P, 0.01), codes)

    def archive(self, params, codes):
        rows = slice(self.policy.size, self.policy.size + len(params))
        self.params[rows], self.keys[:, rows] = params, codes.T
        self.policy.grow(rows.stop)

    def step(self, reach, left=100, context_code=None):
        """Ask for a proposal, archive what ``reach(params)`` (k, D) says its episodes reached, and tell it."""
        p = self.schedule.propose(left, context_code)
        codes = reach(p.params)
        self.archive(p.params, codes)
        self.schedule.reached(codes)
        return p, codes


def nearest_row(codes, query):
    return int(np.argmin(((codes - query) ** 2).sum(axis=1)))


GRID = np.array([[x, y] for x in np.linspace(-1, 1, 5) for y in np.linspace(-1, 1, 5)])


def test_the_schedules_and_their_phases():
    assert SCHEDULES == {"block": BlockSchedule, "episode": EpisodeSchedule}
    assert BlockSchedule.phases == ("bootstrap", "explore", "exploit")
    assert EpisodeSchedule.phases == ("bootstrap", "explore", "exploit", "random")


# ------------------------------------------------------------------------------------------------------------------
# the block schedule
# ------------------------------------------------------------------------------------------------------------------
def test_a_block_explores_around_the_goals_nearest_neighbour_then_repeats_the_nearest_on_the_updated_archive():
    run = Run(BlockSchedule, GRID, n_explore=4, n_exploit=1)
    explore, _ = run.step(lambda params: np.tile([0.9, 0.9], (len(params), 1)))
    assert explore.phase == "explore" and len(explore) == 4 and explore.repeats is None
    best = nearest_row(GRID, explore.goal)
    assert 0 < np.abs(explore.params - run.params[best]).max() < 0.3  # perturbations of its parameters
    assert run.chooser._count[0] == 0  # nothing judged before the block's last episode
    exploit, reached = run.step(lambda params: np.array([[0.25, 0.5]]))
    np.testing.assert_array_equal(exploit.goal, explore.goal)
    archive = run.keys[:, :29].T
    assert exploit.phase == "exploit" and exploit.repeats == nearest_row(archive, explore.goal)
    np.testing.assert_array_equal(exploit.params, run.params[exploit.repeats][None])
    assert run.chooser._count[0] == 1  # the block is judged on its exploit episode
    np.testing.assert_array_equal(run.chooser._reached[0][0], reached[0])
    assert run.schedule.propose(100, None).phase == "explore"  # a new block
    assert run.timings["nearest"] > 0


def test_several_exploit_episodes_each_search_the_archive_they_follow():
    run = Run(BlockSchedule, GRID, n_explore=1, n_exploit=3)
    first, _ = run.step(lambda params: np.array([[5.0, 5.0]]))
    goal = first.goal
    phases, reached = [], []
    for i in range(3):  # the first exploit reaches the goal itself: the next ones repeat it
        p, codes = run.step(lambda params, i=i: goal[None] if i == 0 else np.array([[9.0, 9.0]]))
        phases.append(p.phase)
        reached.append(p.repeats)
    assert phases == ["exploit"] * 3
    assert reached[1] == reached[2] == 26  # row 26: the first exploit episode, at distance 0
    np.testing.assert_array_equal(run.chooser._reached[0][0], [9.0, 9.0])  # judged on the last one


def test_a_block_without_exploit_episodes_is_judged_on_its_best_attempt():
    run = Run(BlockSchedule, GRID, n_explore=2, n_exploit=0)
    p, _ = run.step(lambda params: np.array([[3.0, 3.0], [4.0, 4.0]]))
    best = nearest_row(run.keys[:, :27].T, p.goal)
    assert run.chooser._count[0] == 1
    np.testing.assert_array_equal(run.chooser._reached[0][0], GRID[best])


def test_the_last_block_is_cut_to_the_budget_left():
    run = Run(BlockSchedule, GRID, n_explore=4, n_exploit=1)
    p, _ = run.step(lambda params: np.zeros((len(params), 2)), left=3)
    assert p.phase == "explore" and len(p) == 3
    assert run.chooser._count[0] == 1  # the truncated block, without an exploit episode, is judged all the same


def test_identical_outcomes_give_uniform_parameters_with_the_goal_kept():
    run = Run(BlockSchedule, np.zeros((5, 2)), n_explore=0, n_exploit=1)
    p = run.schedule.propose(100, None)
    assert p.phase == "exploit" and p.repeats is None and p.goal is not None
    assert np.abs(p.params).max() > 0.1 and (np.abs(p.params) <= 1).all()


# ------------------------------------------------------------------------------------------------------------------
# the episode schedule
# ------------------------------------------------------------------------------------------------------------------
def test_a_random_episode_is_uniform_and_updates_no_interest():
    run = Run(EpisodeSchedule, GRID, random_episodes=1.0, exploit_probability=0.0)
    p, _ = run.step(lambda params: np.zeros((1, 2)), context_code=None)
    assert p.phase == "random" and len(p) == 1 and p.goal is None and p.module == -1
    assert run.chooser._count[0] == 0


@pytest.mark.parametrize("exploit_probability", [0.0, 1.0])
def test_explore_perturbs_and_exploit_repeats_the_nearest_neighbour(exploit_probability):
    run = Run(EpisodeSchedule, GRID, random_episodes=0.0, exploit_probability=exploit_probability)
    run.chooser.progress[:] = 0.1  # a non-zero interest: the draw decides
    p, reached = run.step(lambda params: np.array([[0.3, 0.3]]))
    best = nearest_row(GRID, p.goal)
    if exploit_probability:
        assert p.phase == "exploit" and p.repeats == best
        np.testing.assert_array_equal(p.params, run.params[best][None])
        assert run.chooser._count[0] == 1  # only exploit episodes update the interest
    else:
        assert p.phase == "explore" and p.repeats is None
        assert 0 < np.abs(p.params - run.params[best]).max() < 0.3
        assert run.chooser._count[0] == 0


def test_a_zero_interest_makes_the_episode_exploit():
    run = Run(EpisodeSchedule, GRID, random_episodes=0.0, exploit_probability=0.0)
    run.chooser.progress[:] = 0.0
    assert run.schedule.propose(100, None).phase == "exploit"


def test_contextual_episodes_search_context_then_module_dimensions_and_never_rerun():
    # keys (context c, distractor d, ball b); the ball module is dims (1,) of the goal space: key dims (0, 2)
    codes = np.array([[-0.9, 0.0, 0.5], [0.8, 0.0, -0.5], [0.7, 0.0, 0.6]])
    run = Run(EpisodeSchedule, codes, modules=((1,),), random_episodes=0.0, exploit_probability=1.0,
              context_dim=1)  # fmt: skip
    p = run.schedule.propose(100, np.array([0.75]))
    query = np.concatenate([[0.75], p.goal])
    expected = nearest_row(codes[:, [0, 2]], query)
    assert p.phase == "exploit" and p.repeats is None  # another context: a new episode
    np.testing.assert_array_equal(p.params, run.params[expected][None])
    np.testing.assert_array_equal(p.context_code, [0.75])
