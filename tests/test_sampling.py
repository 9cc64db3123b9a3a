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


# ------------------------------------------------------------------------------------------------------------------
# rarity-biased goals (beyond the paper)
# ------------------------------------------------------------------------------------------------------------------
def crowded_archive(rng, n_crowd=900, n_rare=100):
    """A known archive in [-1, 1]^2: 900 outcomes crowded near (-0.8, -0.8), 100 spread uniformly; (2, n)."""
    crowd = rng.normal(-0.8, 0.05, (n_crowd, 2))
    spread = rng.uniform(-1.0, 1.0, (n_rare, 2))
    return np.concatenate([crowd, spread]).T.copy()


def share_far_from_crowd(goals):
    return float((np.linalg.norm(goals - (-0.8), axis=1) > 0.3).mean())


def draw(sampler, n=2000, seed=1):
    rng = np.random.default_rng(seed)
    return np.array([sampler.sample(rng) for _ in range(n)])


def test_rare_goals_favour_the_sparse_region_over_the_density_and_the_prior(rng):
    from imgep.sampling import KernelDensity, RareConfig, RareGoals

    archive = crowded_archive(rng)
    reached = share_far_from_crowd(archive.T)  # 10 % of the archive, minus the spread points inside the crowd
    rare = RareGoals(2, -1.0, 1.0, RareConfig())
    rare.fit(archive)
    flat = RareGoals(2, -1.0, 1.0, RareConfig(rare_exponent=0.0))  # the same kernels, unskewed
    flat.fit(archive)
    shares = {"rare": share_far_from_crowd(draw(rare)), "density": share_far_from_crowd(draw(flat)),
              "kde": share_far_from_crowd(draw(KernelDensity(archive.T, 1.0))),
              "uniform": share_far_from_crowd(draw(UniformBox(2)))}  # fmt: skip
    assert shares["density"] < 0.2 and abs(shares["density"] - reached) < 0.05
    assert shares["rare"] > 0.75  # the crowd's 900 points weigh about as much as one spread point each
    assert shares["rare"] > shares["uniform"] > shares["kde"]
    goals = draw(rare)
    assert goals.min() >= -1.0 and goals.max() <= 1.0


def test_rare_weights_are_the_inverse_archive_density_by_hand(rng):
    from imgep.sampling import RareConfig, RareGoals

    archive = crowded_archive(rng, 60, 20)
    rare = RareGoals(2, -1.0, 1.0, RareConfig())
    rare.fit(archive)
    x, h = archive.T, rare.width
    density = np.array([np.exp(-0.5 * (((p - x) / h) ** 2).sum(axis=1)).sum() for p in x])
    np.testing.assert_allclose(rare.weights(), (1 / density) / (1 / density).sum(), rtol=1e-12)
    scott = 80 ** (-1 / 6) * x.std(axis=0, ddof=1)
    np.testing.assert_allclose(h, scott, rtol=1e-8)


def test_rare_goals_refit_as_the_archive_grows_and_follow_one_stream(rng):
    from imgep.sampling import RareConfig, RareGoals

    archive = crowded_archive(rng)
    rare = RareGoals(2, -1.0, 1.0, RareConfig(rare_refit=100, rare_points=500))
    assert rare.stale(10)
    rare.fit(archive[:, :600])
    assert len(rare.points) == 500 and rare.fitted_on == 600
    assert not rare.stale(699) and rare.stale(700)
    again = RareGoals(2, -1.0, 1.0, RareConfig(rare_refit=100, rare_points=500))
    again.fit(archive[:, :600])
    np.testing.assert_array_equal(draw(rare, 50), draw(again, 50))


def test_rare_settings_are_checked():
    from imgep.sampling import RareConfig

    for bad in (dict(rare_exponent=0.5), dict(rare_bandwidth=0.0), dict(rare_refit=0), dict(rare_points=1)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RareConfig(**bad)


def test_kernel_density_is_the_plain_sum():
    from imgep.sampling import kernel_density

    rng = np.random.default_rng(3)
    points, queries, width = rng.normal(size=(40, 3)), rng.normal(size=(7, 3)), np.array([0.5, 1.0, 2.0])
    expected = [np.exp(-0.5 * (((q - points) / width) ** 2).sum(axis=1)).sum() for q in queries]
    np.testing.assert_allclose(kernel_density(queries, points, width), expected, rtol=1e-13)
