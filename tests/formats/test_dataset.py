"""The dataset file format (imgep.formats.dataset): round trip, image fingerprint, refused files."""

import json

import numpy as np
import pytest

from imgep.envs import Arm2Balls
from imgep.envs.arm2balls import uniform_dataset
from imgep.errors import ImgepError
from imgep.formats.dataset import DATASET_FORMAT, DatasetFormatError, fingerprint_images, load_dataset, save_dataset


def small_dataset(n: int = 50, seed: int = 1) -> dict[str, np.ndarray]:
    return uniform_dataset(Arm2Balls(), n, np.random.default_rng(seed))


def test_save_load_round_trip(tmp_path):
    data = small_dataset(300, 0)
    meta = save_dataset(tmp_path / "d.npz", data, {"kind": "uniform", "seed": 0, "env": "arm2balls"})
    assert meta["format"] == DATASET_FORMAT and meta["n"] == 300
    assert (meta["kind"], meta["seed"], meta["env"]) == ("uniform", 0, "arm2balls")
    assert meta == json.loads(json.dumps(meta))  # exactly as it reads back
    loaded, meta_back = load_dataset(tmp_path / "d.npz")
    assert meta_back == meta and meta["fingerprint"] == fingerprint_images(loaded["images"])
    assert set(loaded) == {"images", "ball", "distractor"}
    for name in loaded:
        np.testing.assert_array_equal(loaded[name], data[name])
        assert loaded[name].dtype == data[name].dtype
    with np.load(tmp_path / "d.npz", allow_pickle=False) as npz:  # no pickles: the meta is a JSON string
        assert json.loads(str(npz["meta"])) == meta


def test_fingerprint_changes_with_content_and_shape():
    a = np.zeros((2, 64, 64, 3), np.uint8)
    b = a.copy()
    b[1, 5, 5, 0] = 1
    assert fingerprint_images(a) != fingerprint_images(b)
    assert fingerprint_images(a) != fingerprint_images(a.reshape(4, 32, 64, 3))
    images = small_dataset(8)["images"]
    fp = fingerprint_images(images)
    assert fp == fingerprint_images(images.copy()) and len(fp) == 64
    assert fp == fingerprint_images(np.asfortranarray(images))  # the C-order bytes, whatever the memory layout
    assert fp != fingerprint_images(images.reshape(8, 64, 192, 1))
    changed = images.copy()
    changed[3, 10, 10, 0] ^= 1
    assert fp != fingerprint_images(changed)
    with pytest.raises(ValueError, match="expected a uint8 array, got float64"):
        fingerprint_images(images.astype(np.float64))


def test_bad_dataset_files(tmp_path):
    assert issubclass(DatasetFormatError, ImgepError)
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
    np.savez(tmp_path / "rows.npz", images=np.zeros((3, 64, 64, 3), np.uint8), ball=np.zeros((2, 2)))
    with pytest.raises(DatasetFormatError, match="rows.npz: ball has 2 rows, expected 3"):
        load_dataset(tmp_path / "rows.npz")
    np.save(tmp_path / "array.npy", np.zeros((3, 64, 64, 3), np.uint8))
    with pytest.raises(DatasetFormatError, match="array.npy: not an npz archive"):
        load_dataset(tmp_path / "array.npy")
    good = tmp_path / "good.npz"
    save_dataset(good, small_dataset(), {"seed": 1})
    (tmp_path / "cut.npz").write_bytes(good.read_bytes()[:4000])
    with pytest.raises(DatasetFormatError, match="cut.npz: unreadable or truncated"):
        load_dataset(tmp_path / "cut.npz")
