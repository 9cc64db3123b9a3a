"""Image datasets for goal-space learning, each made by its environment (``Environment.observation_dataset``) and
written with its provenance by ``imgep.formats.dataset``: Arm-2-Balls renders the paper's uniform database, the
simulated ErgoJr arena collects the images of random episodes (the authors' ``image_generator.py``)."""

from __future__ import annotations

from dataclasses import asdict

from imgep.contract import Environment
from imgep.errors import SettingError
from imgep.formats.dataset import save_dataset


def write_dataset(path, env: Environment, n: int, seed: int) -> dict:
    """Make ``env``'s observation dataset of ``n`` images from ``seed`` and save it; returns its metadata."""
    made = env.observation_dataset(n, seed)
    if made is None:
        raise SettingError("env", env.name, "this environment makes no observation dataset")
    kind, data = made
    return save_dataset(path, data, {"kind": kind, "seed": seed, "env": env.name, "env_config": asdict(env.config)})
