import numpy as np
import pytest

from imgep.datasets import DatasetFormatError, fingerprint_images, load_dataset, save_dataset, uniform_dataset
from imgep.envs import Arm2Balls
from imgep.envs.render import render_observations


def test_uniform_dataset_renders_its_positions(tmp_path):
    env = Arm2Balls()
    data = uniform_dataset(env, 300, np.random.default_rng(0))
    assert data["images"].shape == (300, 64, 64, 3) and data["images"].dtype == np.uint8
    for name in ("ball", "distractor"):
        assert data[name].shape == (300, 2) and data[name].min() >= -1 and data[name].max() <= 1
        assert abs(data[name].mean()) < 0.1
    np.testing.assert_array_equal(data["images"], render_observations(data["ball"], data["distractor"]))
    meta = save_dataset(tmp_path / "d.npz", data, seed=0, env=env)
    loaded, meta_back = load_dataset(tmp_path / "d.npz")
    assert meta_back == meta and meta["fingerprint"] == fingerprint_images(loaded["images"])
    np.testing.assert_array_equal(loaded["images"], data["images"])


def test_fingerprint_changes_with_content_and_shape():
    a = np.zeros((2, 64, 64, 3), np.uint8)
    b = a.copy()
    b[1, 5, 5, 0] = 1
    assert fingerprint_images(a) != fingerprint_images(b)
    assert fingerprint_images(a) != fingerprint_images(a.reshape(4, 32, 64, 3))


def test_bad_dataset_files(tmp_path):
    with pytest.raises(DatasetFormatError, match="no such dataset file"):
        load_dataset(tmp_path / "missing.npz")
    np.savez(tmp_path / "float.npz", images=np.zeros((3, 64, 64, 3), np.float32))
    with pytest.raises(DatasetFormatError, match=r"float.npz: images have shape \(3, 64, 64, 3\) and dtype float32"):
        load_dataset(tmp_path / "float.npz")
    np.savez(tmp_path / "small.npz", images=np.zeros((3, 32, 32, 3), np.uint8))
    with pytest.raises(DatasetFormatError, match=r"expected \(N, 64, 64, 3\) uint8"):
        load_dataset(tmp_path / "small.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(DatasetFormatError, match="not an imgep dataset"):
        load_dataset(tmp_path / "other.npz")
    good = tmp_path / "good.npz"
    save_dataset(good, uniform_dataset(Arm2Balls(), 50, np.random.default_rng(1)), seed=1, env=Arm2Balls())
    (tmp_path / "cut.npz").write_bytes(good.read_bytes()[:4000])
    with pytest.raises(DatasetFormatError, match="cut.npz: unreadable or truncated"):
        load_dataset(tmp_path / "cut.npz")
