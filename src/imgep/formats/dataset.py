"""The dataset format: images for goal-space learning with the true positions beside them, one ``.npz``.

Entries: ``images`` (N, 64, 64, 3) uint8, any per-image position arrays (e.g. ``ball``, ``distractor``, (N, 2)
float64) and ``meta``, a JSON string (format, kind, seed, environment and its constants, the images'
fingerprint). No pickles.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from imgep.errors import ImgepError
from imgep.fileio import atomic_write, fingerprint_images, jsonable, read_npz

DATASET_FORMAT = "imgep-dataset/1"


class DatasetFormatError(ImgepError):
    """A dataset file that is missing, truncated, foreign or of the wrong shape or dtype."""


def save_dataset(path: Path, data: dict[str, np.ndarray], meta: dict) -> dict:
    """Write ``data`` (``images`` and per-image arrays) atomically with ``meta``; returns the full metadata."""
    meta = jsonable({"format": DATASET_FORMAT, **meta, "n": len(data["images"]),
                     "fingerprint": fingerprint_images(data["images"])})  # fmt: skip
    atomic_write(Path(path), lambda f: np.savez(f, meta=np.array(json.dumps(meta)), **data))
    return meta


def load_dataset(path: Path, image_size: int = 64) -> tuple[dict[str, np.ndarray], dict]:
    """Read and check a dataset file; raises DatasetFormatError naming the file and the problem."""
    path = Path(path)
    arrays = read_npz(path, "dataset", DatasetFormatError)
    if "images" not in arrays:
        raise DatasetFormatError(f"{path}: not an imgep dataset (no 'images' array)")
    images = arrays["images"]
    expected = (image_size, image_size, 3)
    if images.ndim != 4 or images.shape[1:] != expected or images.dtype != np.uint8:
        raise DatasetFormatError(
            f"{path}: images have shape {images.shape} and dtype {images.dtype}, expected (N, {image_size}, "
            f"{image_size}, 3) uint8"
        )
    for name, array in arrays.items():
        if name not in ("images", "meta") and len(array) != len(images):
            raise DatasetFormatError(f"{path}: {name} has {len(array)} rows, expected {len(images)}")
    meta = json.loads(str(arrays.pop("meta"))) if "meta" in arrays else {}
    return arrays, meta
