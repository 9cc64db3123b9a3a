import numpy as np
import pytest

from imgep.metapolicy import NearestNeighbourPolicy, squared_distances


def empty_policy(capacity, n_params, dim, noise):
    """A policy over its own archive arrays, as the explorer's reads the history's."""
    return NearestNeighbourPolicy(np.empty((capacity, n_params)), np.full((dim, capacity), np.nan), noise=noise)


def add(policy, params, codes):
    """Archive (k, P) parameters and their (k, D) keys after the policy's rows."""
    rows = slice(policy.size, policy.size + len(params))
    policy.params[rows], policy.keys[:, rows] = params, codes.T
    policy.grow(rows.stop)


def filled_policy(rng, n=500, dim=4, n_params=6):
    policy = empty_policy(n + 10, n_params, dim, noise=0.1)
    codes = rng.uniform(-1, 1, (n, dim))
    add(policy, rng.uniform(-1, 1, (n, n_params)), codes)
    return policy, codes


def test_nearest_equals_brute_force(rng):
    policy, codes = filled_policy(rng)
    for dims in [(0, 1, 2, 3), (2, 3), (0, 2)]:
        for _ in range(50):
            goal = rng.uniform(-1, 1, len(dims))
            d2 = ((codes[:, list(dims)] - goal) ** 2).sum(axis=1)
            index, dist = policy.nearest(goal, dims)
            assert index == np.argmin(d2)
            assert dist == pytest.approx(d2[index], rel=1e-12)


def test_incremental_search_equals_full_search(rng):
    policy, _ = filled_policy(rng)
    goal = rng.uniform(-1, 1, 4)
    best = policy.nearest(goal, (0, 1, 2, 3))
    start = policy.size
    add(policy, rng.uniform(-1, 1, (4, 6)), np.vstack([goal + 1e-3, rng.uniform(-1, 1, (3, 4))]))
    assert policy.nearest(goal, (0, 1, 2, 3), start, best) == policy.nearest(goal, (0, 1, 2, 3))
    assert policy.nearest(goal, (0, 1, 2, 3))[0] == start


def test_ties_go_to_the_earliest_episode():
    policy = empty_policy(10, 1, 2, 0.0)
    add(policy, np.arange(4.0)[:, None], np.array([[0.5, 0.5], [0.2, 0.2], [0.2, 0.2], [0.9, 0.9]]))
    assert policy.nearest(np.array([0.2, 0.2]), (0, 1))[0] == 1
    best = policy.nearest(np.array([0.2, 0.2]), (0, 1))
    add(policy, np.array([[9.0]]), np.array([[0.2, 0.2]]))  # an equally near newcomer does not win
    assert policy.nearest(np.array([0.2, 0.2]), (0, 1), 4, best)[0] == 1


def test_varied_tracks_identical_outcomes():
    policy = empty_policy(10, 1, 4, 0.0)
    add(policy, np.zeros((3, 1)), np.tile([0.1, 0.2, 0.6, 0.6], (3, 1)))
    assert not policy.varied((2, 3)) and not policy.varied((0, 1))
    add(policy, np.zeros((1, 1)), np.array([[0.1, 0.2, 0.5, 0.6]]))
    assert policy.varied((2, 3)) and not policy.varied((0, 1))


def test_perturbation_noise_and_bounds(rng):
    policy = empty_policy(2, 3, 1, 0.05)
    add(policy, np.array([[0.0, 0.99, -1.0]]), np.zeros((1, 1)))
    samples = policy.perturb(0, 20000, rng)
    assert samples.shape == (20000, 3)
    assert abs(samples[:, 0].std() - 0.05) < 0.002 and abs(samples[:, 0].mean()) < 0.002
    assert samples.max() <= 1.0 and samples.min() >= -1.0
    assert np.mean(samples[:, 1] == 1.0) > 0.3  # clipped at the bound, not reflected


def test_the_nearest_neighbour_is_the_exact_distances_argmin_ties_included():
    """The answer is the argmin of ``squared_distances`` (the earliest row on ties), on archives full of exact and
    near ties, searched whole or from a later row."""
    rng = np.random.default_rng(7)
    for dim in (3, 4, 10):
        codes = rng.normal(size=(600, dim))
        codes[300:400] = codes[:100]  # exact duplicates: the earlier row must win
        codes[400:500] = codes[:100] + rng.choice([-1, 1], size=(100, dim)) * np.spacing(np.abs(codes[:100]))
        policy = empty_policy(600, 1, dim, 0.0)
        add(policy, np.zeros((600, 1)), codes)
        dims = tuple(range(dim))
        for goal in [*codes[::37], *(codes[::41] + 1e-9), *rng.normal(size=(20, dim))]:
            exact = squared_distances(codes.T, goal)
            assert policy.nearest(goal, dims) == (int(np.argmin(exact)), float(exact.min()))
            start = 250
            found = policy.nearest(goal, dims, start)
            assert found == (start + int(np.argmin(exact[start:])), float(exact[start:].min()))


def test_the_policy_reads_the_archive_in_place_and_only_its_filled_rows():
    params, keys = np.zeros((6, 2)), np.full((2, 6), np.nan)
    policy = NearestNeighbourPolicy(params, keys, noise=0.0)
    params[:3], keys[:, :3] = [[1, 1], [2, 2], [3, 3]], [[0.0, 0.5, 0.9], [0.0, 0.5, 0.9]]
    assert policy.size == 0
    policy.grow(2)  # row 2 is written but not yet archived
    assert policy.nearest(np.array([1.0, 1.0]), (0, 1)) == (1, 0.5)
    policy.grow(3)
    assert policy.nearest(np.array([1.0, 1.0]), (0, 1))[0] == 2
    np.testing.assert_array_equal(policy.repeat(2), [[3, 3]])
    assert not np.shares_memory(policy.repeat(2), params)
    with pytest.raises(ValueError, match="6 rows of parameters for 5 keys"):
        NearestNeighbourPolicy(params, keys[:, :5], noise=0.0)


def test_uniform_parameters_are_the_generators_uniform_draws_in_the_bounds():
    policy = empty_policy(4, 3, 1, noise=0.0)
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    np.testing.assert_array_equal(policy.uniform(7, a), b.uniform(-1.0, 1.0, (7, 3)))
