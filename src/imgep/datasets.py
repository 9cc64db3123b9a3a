"""Image datasets for goal-space learning: rendered observations with the true positions beside them.

The paper's "VAE" database: ball and distractor positions uniform in [-1, 1]^4, rendered as the agent sees them.
On disk: one npz holding ``images`` (N, 64, 64, 3) uint8, ``ball`` and ``distractor`` (N, 2) float64 and a JSON
``meta`` string (seed, environment constants, the images' fingerprint). No pickles.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from imgep.envs.arm2balls import Arm2Balls, Outcome
from imgep.history import atomic_write, read_npz

DATASET_FORMAT = "imgep-dataset/1"


class DatasetFormatError(ValueError):
    """A dataset file that is missing, truncated, foreign or of the wrong shape or dtype."""


def fingerprint_images(images: np.ndarray) -> str:
    """sha256 hex of a uint8 image batch: its shape as JSON (e.g. ``[N, 64, 64, 3]``), then its C-order bytes.
    A model records the same hash of the images it was trained on."""
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8:
        raise ValueError(f"images: expected a uint8 array, got {getattr(images, 'dtype', type(images).__name__)}")
    digest = hashlib.sha256(json.dumps(list(images.shape)).encode())
    digest.update(memoryview(np.ascontiguousarray(images)).cast("B"))
    return digest.hexdigest()


def uniform_dataset(env: Arm2Balls, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """n observations with ball and distractor uniform in [-1, 1]^4: images (n, 64, 64, 3) uint8 and positions."""
    positions = rng.uniform(-1.0, 1.0, (n, 4))
    ball, distractor = positions[:, 2:].copy(), positions[:, :2].copy()
    outcome = Outcome(ball=ball, distractor=distractor, hand=np.full((n, 2), np.nan), grasp_step=np.full(n, -1))
    return {"images": env.observe(outcome), "ball": ball, "distractor": distractor}


def save_dataset(path: Path, data: dict[str, np.ndarray], *, seed: int, env: Arm2Balls) -> dict:
    """Write the dataset atomically; returns its metadata."""
    meta = {
        "format": DATASET_FORMAT,
        "kind": "uniform",
        "n": len(data["images"]),
        "seed": seed,
        "env": env.name,
        "env_config": asdict(env.config),
        "fingerprint": fingerprint_images(data["images"]),
    }
    meta = json.loads(json.dumps(meta))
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
    for name in ("ball", "distractor"):
        if name in arrays and arrays[name].shape != (len(images), 2):
            raise DatasetFormatError(f"{path}: {name} has shape {arrays[name].shape}, expected ({len(images)}, 2)")
    meta = json.loads(str(arrays.pop("meta"))) if "meta" in arrays else {}
    return arrays, meta
