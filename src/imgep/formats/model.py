"""The model format: a trained VAE as one self-describing ``.npz`` file, whatever its extension.

Entries: ``meta``, a JSON string (format name and version, the model's kind, architecture, training configuration
and metadata, the weights' sha256), and one float32 array ``w/<state-dict key>`` per weight. No pickles are written
or read. Loading rebuilds the recorded architecture, checks every weight's shape, dtype and finiteness against it and
the weights' checksum against the recorded one, and refuses a truncated, corrupt or foreign file with a
ModelFormatError.

``training["numerics"]`` (``imgep.numerics.numerics_platform``, with torch's fields and oneDNN's ISA) names the
kernels the weights were trained with; for imported weights, those that measured their KL and reconstruction
quality here (where they were trained is unknown). Files written before it was recorded have none, and load as
before: :func:`training_numerics` gives None for them.

``kind`` ("vae" or "betavae", the goal space the model is for) is recorded when the model is trained or imported.
Files written before it was recorded have none; they load with the kind imgep inferred then (``config_kind``).
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from pathlib import Path

import numpy as np
import torch

from imgep.errors import ImgepError
from imgep.fileio import atomic_write
from imgep.numerics import numerics_platform
from imgep.vae import (
    Architecture,
    TrainedVAE,
    VAEConfig,
    build_network,
    check_kind,
    config_kind,
    meta_network,
    weights_fingerprint,
)

FORMAT_NAME = "imgep-vae"
FORMAT_VERSION = 1
_WEIGHT_PREFIX = "w/"
_META_KEY = "meta"


class ModelFormatError(ImgepError):
    """A model file that is missing, unreadable, foreign or inconsistent with its recorded architecture."""


def _one_line(text: str) -> str:
    return " ".join(text.split())


def save_vae(path: str | os.PathLike, model: TrainedVAE) -> str:
    """Write ``model`` to one ``.npz`` file atomically; returns the model's fingerprint."""
    arrays = model.state_arrays()
    meta = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        **model.describe(),
        "weights_sha256": weights_fingerprint(arrays),
    }
    meta.pop("fingerprint")
    text = json.dumps(meta, allow_nan=False, sort_keys=True)
    entries = {_META_KEY: np.array(text), **{_WEIGHT_PREFIX + k: v for k, v in arrays.items()}}
    atomic_write(Path(path), lambda f: np.savez(f, **entries))
    return meta["weights_sha256"]


def load_vae(path: str | os.PathLike) -> TrainedVAE:
    """Read a file written by :func:`save_vae`; raises ModelFormatError naming the path and the problem."""
    path = Path(path)
    if not path.is_file():
        raise ModelFormatError(f"{path}: no such model file")
    try:
        meta, arrays = _read_entries(path)
    except ModelFormatError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise ModelFormatError(
            _one_line(f"{path}: unreadable or corrupt model file ({type(exc).__name__}: {exc})")
        ) from None
    try:
        return _model_from(meta, arrays)
    except ModelFormatError as exc:
        raise ModelFormatError(f"{path}: {exc}") from None


def training_numerics(model: TrainedVAE) -> dict | None:
    """The numerics platform the model was trained on (measured on, when imported); None when not recorded."""
    numerics = model.training.get("numerics")
    return numerics if isinstance(numerics, dict) else None


def _read_entries(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The parsed meta entry and the weight arrays (keys without the ``w/`` prefix) of an npz file."""
    loaded = np.load(path, allow_pickle=False)
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise ModelFormatError(f"{path}: not an imgep VAE file (a bare .npy array, not an npz archive)")
    with loaded as npz:
        names = set(npz.files)
        if _META_KEY not in names:
            raise ModelFormatError(f"{path}: not an imgep VAE file (no '{_META_KEY}' entry)")
        unexpected = sorted(n for n in names if n != _META_KEY and not n.startswith(_WEIGHT_PREFIX))
        if unexpected:
            raise ModelFormatError(f"{path}: unexpected entries {unexpected[:5]}")
        meta = _parse_meta(path, npz[_META_KEY])
        arrays = {n[len(_WEIGHT_PREFIX) :]: npz[n] for n in sorted(names) if n.startswith(_WEIGHT_PREFIX)}
    return meta, arrays


def _parse_meta(path: Path, entry: np.ndarray) -> dict:
    if entry.dtype.kind != "U" or entry.shape != ():
        raise ModelFormatError(f"{path}: 'meta' is not a JSON string (dtype {entry.dtype}, shape {entry.shape})")
    try:
        meta = json.loads(str(entry))
    except json.JSONDecodeError as exc:
        raise ModelFormatError(f"{path}: 'meta' is not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ModelFormatError(f"{path}: not an imgep VAE file (format {found!r}, expected {FORMAT_NAME!r})")
    if meta.get("version") != FORMAT_VERSION:
        raise ModelFormatError(
            f"{path}: unsupported {FORMAT_NAME} version {meta.get('version')!r}, expected {FORMAT_VERSION}"
        )
    return meta


def _model_from(meta: dict, arrays: dict[str, np.ndarray]) -> TrainedVAE:
    """Rebuild the recorded architecture and load weights that must match it exactly."""
    try:
        arch = Architecture.from_dict(meta.get("architecture"))
        config = VAEConfig.from_dict(meta.get("config"))
        kind = _recorded_kind(meta, config)
    except ValueError as exc:
        raise ModelFormatError(str(exc)) from None
    _check_weights(arch, meta_network(arch).state_dict(), arrays)
    if config.network() != arch:
        raise ModelFormatError(
            f"config (architecture {config.architecture!r}, latents {config.latents}) "
            f"does not match the recorded architecture {arch.to_dict()}"
        )
    found = weights_fingerprint(arrays)
    if found != meta.get("weights_sha256"):
        raise ModelFormatError(
            f"weights sha256 {found[:12]}... does not match the recorded {str(meta.get('weights_sha256'))[:12]}..."
        )
    net = build_network(arch)
    with torch.no_grad():
        for key, tensor in net.state_dict().items():
            tensor.copy_(torch.from_numpy(arrays[key]))
    training = meta.get("training")
    if not isinstance(training, dict):
        raise ModelFormatError("'training' metadata missing or not an object")
    return TrainedVAE(net, config, training, kind=kind)


def _recorded_kind(meta: dict, config: VAEConfig) -> str:
    """The kind the file records; ValueError for one that is not a model kind."""
    if "kind" not in meta:
        # a file written before the kind was recorded: the kind imgep inferred from its training config then
        return config_kind(config)
    return check_kind(meta["kind"])


def _check_weights(arch: Architecture, expected: dict[str, torch.Tensor], arrays: dict[str, np.ndarray]) -> None:
    what = f"architecture {arch.name!r} with {arch.latents} latents"
    missing, extra = sorted(set(expected) - set(arrays)), sorted(set(arrays) - set(expected))
    if missing or extra:
        raise ModelFormatError(f"weights do not match {what}: missing {missing[:5]}, unexpected {extra[:5]}")
    for key, tensor in expected.items():
        arr = arrays[key]
        if arr.shape != tuple(tensor.shape):
            raise ModelFormatError(
                f"weights do not match {what}: {key} has shape {arr.shape}, expected {tuple(tensor.shape)}"
            )
        if arr.dtype != np.float32:
            raise ModelFormatError(f"weight {key} has dtype {arr.dtype}, expected float32")
        if not np.isfinite(arr).all():
            raise ModelFormatError(f"weight {key} contains non-finite values")


# ----------------------------------------------------------------------------------------------------------
# importing published weights
# ----------------------------------------------------------------------------------------------------------
def import_state_dict(source: Path, images: np.ndarray, *, kind: str, latents: int = 10) -> TrainedVAE:
    """A model from a PyTorch state dict of the 'cnn' architecture (e.g. published weights), for our model file.

    The file is read with ``weights_only=True`` (legacy pre-1.6 files too), so no code in it runs. Its tensors are
    matched to our network's in order and must have exactly our shapes; a mismatch raises ModelFormatError naming
    both keys. ``kind`` ("vae" or "betavae"; ValueError otherwise) is the goal space it is for, recorded in the model;
    its training settings are unknown, so the config records the kind's preset and ``training["imported"]`` says so.
    The per-latent KL (which orders the modular goal space's latents) is measured on ``images`` (N, 64, 64, 3)
    uint8, as the authors measured theirs.
    """
    from imgep.diagnostics import reconstruction_quality
    from imgep.fileio import file_sha256, fingerprint_images
    from imgep.vae import preset

    check_kind(kind)
    source = Path(source)
    state = _read_state_dict(source)
    arch = Architecture(latents=latents)
    expected = meta_network(arch).state_dict()
    if len(state) != len(expected):
        raise ModelFormatError(f"{source}: {len(state)} tensors, the 'cnn' architecture with {latents} latents has "
                               f"{len(expected)}")  # fmt: skip
    arrays = {}
    for (theirs, tensor), (ours, target) in zip(state.items(), expected.items(), strict=True):
        if tuple(tensor.shape) != tuple(target.shape):
            raise ModelFormatError(f"{source}: tensor {theirs!r} has shape {tuple(tensor.shape)}, where the "
                                   f"architecture has {ours} {tuple(target.shape)}")  # fmt: skip
        arrays[ours] = np.ascontiguousarray(tensor.detach().to(torch.float32).numpy())
    _check_weights(arch, expected, arrays)
    net = build_network(arch)
    with torch.no_grad():
        for key, tensor in net.state_dict().items():
            tensor.copy_(torch.from_numpy(arrays[key]))
    config = preset(kind, latents=latents)
    model = TrainedVAE(net, config, {}, kind=kind)
    model.training = {
        "imported": True,
        "source": source.name,
        "source_sha256": file_sha256(source),
        "source_keys": list(state),
        "images_sha256": fingerprint_images(images),
        "kl_per_latent": [float(v) for v in model.kl_per_latent(images)],
        "reconstruction_quality": reconstruction_quality(model, images[:1000]),
        "numerics": numerics_platform(torch=True, onednn_probe=True),
    }
    return model


def _read_state_dict(source: Path) -> dict[str, torch.Tensor]:
    if not source.is_file():
        raise ModelFormatError(f"{source}: no such state dict file")
    try:
        state = torch.load(source, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 (torch raises many kinds for foreign or unsafe files)
        reason = re.sub(r"\x1b\[[0-9;]*m", "", _one_line(str(exc))).split(". ")[0][:160]
        raise ModelFormatError(f"{source}: not a state dict that loads with weights_only=True "
                               f"({type(exc).__name__}: {reason})") from None  # fmt: skip
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(k, str) for k in state):
        raise ModelFormatError(f"{source}: holds a {type(state).__name__}, not a state dict of tensors")
    tensors = {k: v for k, v in state.items() if torch.is_tensor(v) and v.is_floating_point()}
    if not tensors:
        raise ModelFormatError(f"{source}: no floating-point tensors in it")
    return tensors
