"""The run format: a run folder holding ``history.npz`` (per-episode arrays) and ``run.json`` (the record).

Both are written atomically and ``run.json`` last: a folder without it, or whose record does not say
``"status": "complete"``, is not a finished run. The history's columns are ``params``, the environment's outcome
fields and, where the context varies, its context fields (all listed in the record's ``outcome_fields``) and
``context_encoding``, ``encoding``, ``goal``, ``phase`` (an index into ``phase_names``) and ``module``.

An unfinished run keeps a checkpoint in its folder: ``checkpoint-NNNNNN.npz`` (its first NNNNNN episodes, as a
history), ``checkpoint.json`` (the run it belongs to, written after the history it names) and the models it trained
so far; the finished run drops it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from imgep.errors import ImgepError
from imgep.fileio import atomic_write, file_sha256, jsonable, read_json, read_npz, write_json

FORMAT_VERSION = 2
HISTORY_FILE, RECORD_FILE = "history.npz", "run.json"
MODEL_FILE = "vae.npz"  # the goal-space model a run trained on its own bootstrap (rge-online)
MODELS_FOLDER = "goal-spaces"  # a continual run's model after its bootstrap and each retraining: episode-NNNNNN.npz
CHECKPOINT_RECORD = "checkpoint.json"  # an unfinished run: what it is, and which checkpoint-NNNNNN.npz holds it
CHECKPOINT_EVERY = 1000  # episodes between an unfinished run's checkpoints, by default


def snapshot_name(episode: int) -> str:
    """The file name of the model a continual run trained at ``episode``."""
    return f"episode-{episode:06d}.npz"


# every history holds these; name -> (dtype kind, trailing shape: an int, or a dimension named by the run)
BASE_FIELDS = {
    "params": ("f", ("P",)),
    "encoding": ("f", ("G",)),
    "goal": ("f", ("G",)),
    "phase": ("u", ()),
    "module": ("i", ()),
}


class RunFormatError(ImgepError):
    """A run folder, history or record that is missing, truncated or inconsistent."""


class OutputFolderError(ImgepError):
    """A folder that cannot hold a new run as asked."""


def prepare_output(out: Path, overwrite: bool) -> None:
    """Check ``out`` can hold a new run before anything runs; with ``overwrite``, retire the old run first."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise OutputFolderError(f"{out}: folder is not empty (overwrite to replace the run in it)")
        if not any((out / name).exists() for name in (RECORD_FILE, HISTORY_FILE, CHECKPOINT_RECORD)):
            raise OutputFolderError(f"{out}: not a run folder, refusing to overwrite it")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputFolderError(f"{out}: cannot write there ({exc.strerror or exc})") from None
    if overwrite:
        (out / RECORD_FILE).unlink(missing_ok=True)  # the old run stops looking complete before anything else
        for stale in out.iterdir():
            if stale.is_dir():
                shutil.rmtree(stale)
            else:
                stale.unlink()


def prepare_resume(out: Path, overwrite: bool) -> None:
    """Check ``out`` holds an unfinished run to resume (``overwrite`` would contradict it)."""
    out = Path(out)
    if overwrite:
        raise OutputFolderError(f"{out}: resume continues the run in it, overwrite would replace it: give one")
    if (out / RECORD_FILE).exists():
        raise OutputFolderError(f"{out}: holds a finished run, nothing to resume")
    if not (out / CHECKPOINT_RECORD).exists():
        raise OutputFolderError(f"{out}: no {CHECKPOINT_RECORD} to resume from (the run kept none, or is elsewhere)")


def save_history(path: Path, arrays: dict[str, np.ndarray], phases: tuple[str, ...]) -> str:
    """Write the arrays (plus the phase names) as an uncompressed npz; returns the file's sha256."""
    atomic_write(path, lambda f: np.savez(f, phase_names=np.array(phases), **arrays))
    return file_sha256(path)


def write_record(folder: Path, record: dict) -> dict:
    """Write ``run.json`` (last, atomically) and return the record exactly as it reads back."""
    record = jsonable({"format": FORMAT_VERSION, **record})
    write_json(Path(folder) / RECORD_FILE, record)
    return record


def load_history(path: Path, outcome_fields: list | None = None) -> dict[str, np.ndarray]:
    """Read and validate a history file (and, given the record's ``outcome_fields``, those columns too)."""
    arrays = read_npz(path, "history", RunFormatError)
    validate_history(arrays, Path(path), outcome_fields or [])
    return arrays


def validate_history(arrays: dict[str, np.ndarray], path: Path, outcome_fields: list) -> None:
    expected = {**BASE_FIELDS, **{f["name"]: (np.dtype(f["dtype"]).kind, tuple(f["shape"])) for f in outcome_fields}}
    missing = [name for name in (*expected, "phase_names") if name not in arrays]
    if missing:
        raise RunFormatError(f"{path}: missing arrays {', '.join(missing)}")
    n = len(arrays["params"])
    dims = {"P": arrays["params"].shape[-1] if arrays["params"].ndim == 2 else -1, "G": arrays["goal"].shape[-1]}
    for name, (kind, trailing) in expected.items():
        a = arrays[name]
        shape = (n, *(dims.get(s, s) for s in trailing))
        if a.shape != shape or a.dtype.kind != kind:
            raise RunFormatError(f"{path}: array {name!r} has shape {a.shape} {a.dtype}, expected {shape} kind {kind}")
    if n and arrays["phase"].max() >= len(arrays["phase_names"]):
        raise RunFormatError(f"{path}: array 'phase' holds codes outside 0..{len(arrays['phase_names']) - 1}")


def load_record(path: Path) -> dict:
    """Read a run.json; raises RunFormatError if missing, not valid JSON, or of another format version."""
    record = read_json(path, RunFormatError, "run record")
    if not isinstance(record, dict) or record.get("format") != FORMAT_VERSION:
        found = record.get("format") if isinstance(record, dict) else None
        raise RunFormatError(f"{path}: run record format {found!r}, expected {FORMAT_VERSION} (re-run it)")
    return record


def load_run(folder: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A finished run's record and history, checked against each other (status, checksum, length, fields)."""
    folder = Path(folder)
    record = load_record(folder / RECORD_FILE)
    if record.get("status") != "complete":
        raise RunFormatError(f"{folder / RECORD_FILE}: run is not complete (status {record.get('status')!r})")
    history_path = folder / HISTORY_FILE
    arrays = load_history(history_path, record.get("outcome_fields"))
    if file_sha256(history_path) != record.get("history_sha256"):
        raise RunFormatError(f"{history_path}: checksum does not match the run record")
    if len(arrays["params"]) != record.get("config", {}).get("episodes"):
        raise RunFormatError(f"{history_path}: {len(arrays['params'])} episodes, record says otherwise")
    return record, arrays


# ----------------------------------------------------------------------------------------------------------
# the checkpoint of an unfinished run
# ----------------------------------------------------------------------------------------------------------
def checkpoint_name(episodes: int) -> str:
    return f"checkpoint-{episodes:06d}.npz"


def save_checkpoint(folder: Path, arrays: dict[str, np.ndarray], phases: tuple[str, ...], identity: dict) -> None:
    """Keep the first episodes of an unfinished run: their history, then the record naming it and the run
    (``identity``: algorithm, environment, seed, config, model), then drop the older history. A run killed at any
    point leaves a record and the history it names."""
    folder, n = Path(folder), len(arrays["params"])
    sha = save_history(folder / checkpoint_name(n), arrays, phases)
    write_json(folder / CHECKPOINT_RECORD, jsonable({"format": FORMAT_VERSION, "status": "partial", **identity,
                                                     "episodes_done": n, "history_sha256": sha}))  # fmt: skip
    for old in folder.glob("checkpoint-*.npz"):
        if old.name != checkpoint_name(n):
            old.unlink()


def load_checkpoint(folder: Path, outcome_fields: list) -> tuple[dict, dict[str, np.ndarray]]:
    """An unfinished run's checkpoint record and its history, checked against each other."""
    path = Path(folder) / CHECKPOINT_RECORD
    record = read_json(path, RunFormatError, "checkpoint record")
    if not isinstance(record, dict) or record.get("format") != FORMAT_VERSION or "episodes_done" not in record:
        raise RunFormatError(f"{path}: not a checkpoint record of format {FORMAT_VERSION}")
    history = Path(folder) / checkpoint_name(int(record["episodes_done"]))
    arrays = load_history(history, outcome_fields)
    if file_sha256(history) != record.get("history_sha256") or len(arrays["params"]) != record["episodes_done"]:
        raise RunFormatError(f"{history}: does not match {path}")
    return record, arrays


def drop_checkpoint(folder: Path) -> None:
    """Remove a finished run's checkpoint (its record first)."""
    (Path(folder) / CHECKPOINT_RECORD).unlink(missing_ok=True)
    for old in Path(folder).glob("checkpoint-*.npz"):
        old.unlink()


def load_kept_models(folder: Path) -> dict[int, object]:
    """The models a run kept beside its history or log, by the episode they were trained at: a continual run's
    ``goal-spaces/episode-NNNNNN.npz``, an Online run's ``vae.npz`` (trained on its bootstrap, the images it
    records)."""
    from imgep.formats.model import load_vae

    folder = Path(folder)
    kept = {int(p.stem.split("-")[1]): load_vae(p) for p in sorted((folder / MODELS_FOLDER).glob("episode-*.npz"))}
    model = load_vae(folder / MODEL_FILE) if (folder / MODEL_FILE).exists() else None
    if model is not None and model.training.get("n_images") is not None:  # imported weights record no training
        kept.setdefault(int(model.training["n_images"]), model)
    return kept
