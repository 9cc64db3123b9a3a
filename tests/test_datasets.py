from dataclasses import asdict

import numpy as np

from imgep.datasets import write_dataset
from imgep.envs import Arm2Balls
from imgep.envs.arm2balls import uniform_dataset
from imgep.envs.render import render_observations
from imgep.formats.dataset import DATASET_FORMAT, fingerprint_images, load_dataset


def test_uniform_dataset_renders_its_positions():
    env = Arm2Balls()
    data = uniform_dataset(env, 300, np.random.default_rng(0))
    assert set(data) == {"images", "ball", "distractor"}
    assert data["images"].shape == (300, 64, 64, 3) and data["images"].dtype == np.uint8
    for name in ("ball", "distractor"):
        assert data[name].shape == (300, 2) and data[name].min() >= -1 and data[name].max() <= 1
        assert abs(data[name].mean()) < 0.1
    np.testing.assert_array_equal(data["images"], render_observations(data["ball"], data["distractor"]))
    # one draw of (n, 4): columns 0-1 are the distractor, 2-3 the ball (the engineered goal space's order)
    draw = np.random.default_rng(0).uniform(-1, 1, (300, 4))
    np.testing.assert_array_equal(data["distractor"], draw[:, :2])
    np.testing.assert_array_equal(data["ball"], draw[:, 2:])


def test_uniform_dataset_uses_the_environments_render_radii():
    env = Arm2Balls(ball_render_radius=0.3, distractor_render_radius=0.05)
    data = uniform_dataset(env, 20, np.random.default_rng(4))
    expected = render_observations(data["ball"], data["distractor"], ball_radius=0.3, distractor_radius=0.05)
    np.testing.assert_array_equal(data["images"], expected)
    assert not np.array_equal(data["images"], render_observations(data["ball"], data["distractor"]))


def test_write_dataset(tmp_path):
    env = Arm2Balls(controller="rbf")
    meta = write_dataset(tmp_path / "d.npz", env, 120, seed=5)
    loaded, meta_back = load_dataset(tmp_path / "d.npz")
    assert meta_back == meta
    expected_meta = {"format": DATASET_FORMAT, "kind": "uniform", "seed": 5, "n": 120, "env": "arm2balls"}
    assert {k: meta[k] for k in expected_meta} == expected_meta
    assert meta["env_config"] == {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(env.config).items()}
    expected = uniform_dataset(env, 120, np.random.default_rng(5))
    for name in ("images", "ball", "distractor"):
        np.testing.assert_array_equal(loaded[name], expected[name])
    assert meta["fingerprint"] == fingerprint_images(expected["images"])
