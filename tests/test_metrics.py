import numpy as np
import pytest

from imgep.metrics import cell_indices, checkpoints, coverage, coverage_curve, coverage_record


def histogram_coverage(points, grid):
    counts, _ = np.histogramdd(points, bins=grid, range=[[-1, 1], [-1, 1]])
    return np.count_nonzero(counts) / grid**2


@pytest.mark.parametrize("grid", [10, 20, 30, 50])
def test_coverage_equals_numpy_histogram(grid, rng):
    points = rng.uniform(-1.05, 1.05, (3000, 2))
    edges = np.linspace(-1, 1, grid + 1)
    points[:200] = rng.choice(edges, (200, 2))  # points exactly on bin edges, including ±1
    assert coverage(points, grid) == histogram_coverage(points, grid)


def test_hand_built_points():
    assert coverage(np.array([[0.0, 0.0]])) == 1 / 900
    assert coverage(np.array([[0.01, 0.01], [0.02, 0.02]])) == 1 / 900  # same cell
    assert coverage(np.array([[1.0, 1.0], [-1.0, -1.0]])) == 2 / 900  # both corners, the right edge closed
    assert coverage(np.array([[1.5, 0.0], [0.0, -1.01]])) == 0  # outside the box
    every_cell = (np.stack(np.meshgrid(np.arange(30), np.arange(30)), -1).reshape(-1, 2) + 0.5) / 15 - 1
    assert coverage(every_cell) == 1.0
    assert coverage(every_cell, grid=10) == 1.0


def test_cells_index_x_then_y():
    idx = cell_indices(np.array([[-0.99, -0.99], [-0.99, 0.99], [0.99, -0.99]]), grid=30)
    np.testing.assert_array_equal(idx, [0, 29, 29 * 30])


def test_curve_matches_recomputation_at_each_checkpoint(rng):
    points = np.clip(rng.normal(0, 0.4, (1234, 2)), -1, 1)
    marks = checkpoints(1234, 100)
    np.testing.assert_array_equal(marks[[0, 1, -2, -1]], [100, 200, 1200, 1234])
    curve = coverage_curve(points, marks)
    expected = [coverage(points[:n]) for n in marks]
    np.testing.assert_array_equal(curve, expected)
    assert np.all(np.diff(curve) >= 0)


def test_record_is_plain_json():
    record = coverage_record(np.zeros((250, 2)))
    assert record == {"grid": 30, "episodes": [100, 200, 250], "ratio": [1 / 900] * 3}


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        coverage(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="positive"):
        checkpoints(10, 0)
