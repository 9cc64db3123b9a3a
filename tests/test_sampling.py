import numpy as np
import pytest

from imgep.sampling import ModuleChooser, UniformBox


def test_uniform_box_goals(rng):
    goals = np.array([UniformBox(4).sample(rng) for _ in range(5000)])
    assert goals.shape == (5000, 4) and goals.min() >= -1 and goals.max() <= 1
    assert np.abs(goals.mean(axis=0)).max() < 0.05


def test_single_module_draws_nothing():
    chooser = ModuleChooser(1, capacity=10, dims=[4])
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    assert chooser.choose(rng) == 0
    assert rng.bit_generator.state == state


def test_choice_proportional_to_interest_with_epsilon():
    chooser = ModuleChooser(2, capacity=10, dims=[2, 2], epsilon=0.1)
    chooser.progress[:] = [0.0, 0.3]
    rng = np.random.default_rng(0)
    picks = np.array([chooser.choose(rng) for _ in range(20000)])
    assert np.mean(picks == 0) == pytest.approx(0.05, abs=0.01)  # only through the ε-uniform choice
    chooser.progress[:] = [-0.1, 0.3]  # interest is |progress|
    picks = np.array([chooser.choose(rng) for _ in range(20000)])
    assert np.mean(picks == 0) == pytest.approx(0.05 + 0.9 * 0.25, abs=0.015)


def test_learning_progress_update_by_hand():
    chooser = ModuleChooser(2, capacity=10, dims=[2, 2], window=10, initial_interest=0.0)
    chooser.update(1, np.array([0.0, 0.0]), np.array([1.0, 0.0]))  # first goal: archived only
    assert chooser.progress[1] == 0.0
    chooser.update(1, np.array([0.1, 0.0]), np.array([0.1, 0.5]))
    # nearest earlier goal is (0, 0), which reached (1, 0): c_old = -0.9055, c_new = -0.5
    c_old = -np.hypot(0.9, 0.0)
    assert chooser.progress[1] == pytest.approx((-0.5 - c_old) / 10)
    assert chooser.progress[0] == 0.0
    chooser.update(1, np.array([5.0, 5.0]), np.array([-5.0, -5.0]))  # competence saturates at -2
    assert chooser.interest[1] == pytest.approx(abs(chooser.progress[1]))
