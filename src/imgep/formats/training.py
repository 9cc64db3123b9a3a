"""The state of an unfinished VAE training, kept to go on from: one ``.npz`` file per training seed.

``imgep train-vae --out MODEL`` keeps its training's state in the folder ``MODEL.training/`` beside the model file
(``seed-<S>.npz``, one per candidate seed) every ``--checkpoint-every`` epochs and at the candidates' selection;
``--resume`` goes on from there, and the folder is removed once the model file is written.  A resumed training
gives the model an uninterrupted one gives, bit for bit, on the same numerics platform.

Entries: ``meta``, a JSON string (format name and version; the training's identity: configuration, seed, threads,
the training and held-out images' sha256, the initial model, the numerics key; its step, history, wall seconds and
the epochs it was resumed at), and the arrays of ``Training.state``: ``net/<key>``, ``adam/<index>/<name>`` and
``generator``.  No pickles.  A state goes only into a training of the same identity, but for the number of epochs
(a training may be resumed to go on longer): another one is refused, naming what differs, and the file is left as
it is.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from imgep.errors import ImgepError
from imgep.fileio import atomic_write, read_npz

FORMAT_NAME = "imgep-vae-training"
FORMAT_VERSION = 1
_RECORD_KEYS = ("identity", "step", "history", "wall_seconds", "resumed_at")


class TrainingCheckpointError(ImgepError):
    """A kept training state that is unreadable, foreign, or of another training than the one resumed."""


def checkpoint_folder(model_path: Path) -> Path:
    """Where the training of the model file ``model_path`` keeps its state: ``<model file>.training/``."""
    model_path = Path(model_path)
    return model_path.with_name(model_path.name + ".training")


class TrainingCheckpoints:
    """Keeps the state of the trainings of one model in ``folder``: every ``every`` epochs and when forced (0:
    never); with ``resume``, puts a training's kept state back into it (``imgep.vae.Checkpoints``)."""

    def __init__(self, folder: Path, every: int, *, resume: bool) -> None:
        if not isinstance(every, int) or every < 0:
            raise ValueError(f"every: expected an integer >= 0, got {every!r}")
        self.folder, self.every, self.resume = Path(folder), every, resume

    def path(self, seed: int) -> Path:
        return self.folder / f"seed-{seed}.npz"

    def save(self, training, *, force: bool = False) -> None:
        if self.every == 0 or (not force and training.epoch % self.every):
            return
        arrays, record = training.state()
        meta = json.dumps({"format": FORMAT_NAME, "version": FORMAT_VERSION, **record})
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write(self.path(training.seed), lambda f: np.savez(f, meta=np.array(meta), **arrays))

    def restore(self, training) -> bool:
        path = self.path(training.seed)
        if not self.resume or not path.exists():
            return False
        arrays = read_npz(path, "training checkpoint", TrainingCheckpointError)
        record = _record(arrays.pop("meta", None), path)
        _check_identity(record["identity"], training.identity, path)
        epochs = training.config.epochs
        if len(record["history"]) > epochs:
            raise TrainingCheckpointError(
                f"{path}: trained {len(record['history'])} epochs already, more than the {epochs} asked (--epochs)"
            )
        try:
            training.restore(arrays, record)
        except (ValueError, TypeError, KeyError, RuntimeError) as exc:
            raise TrainingCheckpointError(f"{path}: damaged training checkpoint ({exc})") from None
        return True

    def drop(self) -> None:
        """Remove the kept states (the folder too, if nothing else is in it)."""
        for path in self.folder.glob("seed-*.npz"):
            path.unlink()
        try:
            self.folder.rmdir()
        except OSError:  # absent, or holding files that are not ours
            pass


def _record(meta: np.ndarray | None, path: Path) -> dict:
    """The JSON record of a checkpoint file, checked for its format and keys."""
    try:
        record = json.loads(str(meta[()]))
    except (TypeError, ValueError, IndexError):
        record = None
    if (
        not isinstance(record, dict)
        or record.get("format") != FORMAT_NAME
        or record.get("version") != FORMAT_VERSION
        or any(key not in record for key in _RECORD_KEYS)
    ):
        raise TrainingCheckpointError(f"{path}: not a training checkpoint ({FORMAT_NAME} version {FORMAT_VERSION})")
    return record


def _check_identity(kept: dict, now: dict, path: Path) -> None:
    """Refuse a state kept by another training, naming the first field that differs (``config.lr``, ``seed``...)."""
    flat_kept, flat_now = _flatten(kept), _flatten(now)
    flat_kept.pop("config.epochs", None)
    flat_now.pop("config.epochs", None)
    for field in sorted(set(flat_kept) | set(flat_now)):
        if flat_kept.get(field) != flat_now.get(field):
            raise TrainingCheckpointError(
                f"{path}: kept by another training ({field} {flat_kept.get(field)!r} there, "
                f"{flat_now.get(field)!r} now); to start again, delete {path.parent} or leave out --resume and "
                "pass --overwrite"
            )


def _flatten(identity: dict) -> dict:
    flat = {k: v for k, v in identity.items() if k != "config"}
    flat.update({f"config.{k}": v for k, v in identity.get("config", {}).items()})
    return json.loads(json.dumps(flat))  # as read back from JSON: tuples are lists
