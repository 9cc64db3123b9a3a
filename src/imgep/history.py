"""The run format: per-episode arrays in ``history.npz`` and the run record ``run.json`` beside them.

Every file is written atomically (a temporary file in the same folder, flushed, then renamed), and ``run.json``
is written last: a folder without it, or whose record does not say ``"status": "complete"``, is not a finished run.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from imgep.envs.arm2balls import Outcome

PHASES = ("bootstrap", "explore", "exploit")
HISTORY_FILE, RECORD_FILE = "history.npz", "run.json"
# name -> (dtype kind, trailing shape: an int, or a name resolved from the run's dimensions)
FIELDS = {
    "params": ("f", ("P",)),
    "ball": ("f", (2,)),
    "distractor": ("f", (2,)),
    "hand": ("f", (2,)),
    "grasp_step": ("i", ()),
    "encoding": ("f", ("G",)),
    "goal": ("f", ("G",)),
    "phase": ("u", ()),
    "module": ("i", ()),
}


_UMASK = os.umask(0o022)
os.umask(_UMASK)


class RunFormatError(ValueError):
    """A history or record file that is missing, truncated or inconsistent."""


class History:
    """Preallocated per-episode arrays for a run of ``capacity`` episodes; memory does not grow as it runs."""

    def __init__(self, capacity: int, n_params: int, goal_dim: int) -> None:
        self.params = np.empty((capacity, n_params))
        self.ball = np.empty((capacity, 2))
        self.distractor = np.empty((capacity, 2))
        self.hand = np.empty((capacity, 2))
        self.grasp_step = np.empty(capacity, dtype=np.int16)
        self.encoding = np.full((capacity, goal_dim), np.nan)
        self.goal = np.full((capacity, goal_dim), np.nan)
        self.phase = np.empty(capacity, dtype=np.uint8)
        self.module = np.full(capacity, -1, dtype=np.int16)
        self.size = 0

    def record(
        self,
        params: np.ndarray,
        outcome: Outcome,
        encoding: np.ndarray | None,
        *,
        phase: str,
        goal: np.ndarray | None = None,
        dims: tuple[int, ...] = (),
        module: int = -1,
    ) -> slice:
        """Append a batch of k episodes; ``goal`` (d,) lands in columns ``dims``. Returns the rows written."""
        rows = slice(self.size, self.size + len(params))
        self.params[rows] = params
        self.ball[rows], self.distractor[rows], self.hand[rows] = (
            outcome.ball,
            outcome.distractor,
            outcome.hand,
        )
        self.grasp_step[rows] = outcome.grasp_step
        if encoding is not None:
            self.encoding[rows] = encoding
        if goal is not None:
            self.goal[rows, list(dims)] = goal
        self.phase[rows] = PHASES.index(phase)
        self.module[rows] = module
        self.size = rows.stop
        return rows

    def outcome(self, rows: slice | np.ndarray) -> Outcome:
        """The final states recorded in ``rows`` as an Outcome (copies)."""
        return Outcome(
            ball=self.ball[rows].copy(),
            distractor=self.distractor[rows].copy(),
            hand=self.hand[rows].copy(),
            grasp_step=self.grasp_step[rows].copy(),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded episodes, one array per field, all of length ``size``."""
        return {name: getattr(self, name)[: self.size] for name in FIELDS}


def atomic_write(path: Path, write) -> None:
    """Call ``write(file)`` on a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp creates 0600; give the file the permissions open() would
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, obj: dict) -> None:
    atomic_write(path, lambda f: f.write((json.dumps(obj, indent=2, allow_nan=False) + "\n").encode()))


def save_history(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Write the arrays (plus the phase names) as an uncompressed npz; returns the file's sha256."""
    atomic_write(path, lambda f: np.savez(f, phase_names=np.array(PHASES), **arrays))
    return file_sha256(path)


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_npz(path: Path, what: str, error: type[ValueError]) -> dict[str, np.ndarray]:
    """Every array of an npz file, no pickles; a missing or damaged file raises ``error`` naming it and ``what``."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: no such {what} file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            return {name: archive[name] for name in archive.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise error(f"{path}: unreadable or truncated {what} ({exc})") from None


def read_document(path: Path, parse, error: type[ValueError], missing: str, unreadable: str):
    """``parse`` of the text of ``path`` (JSON, TOML); a missing or unparsable file raises ``error`` naming it."""
    path = Path(path)
    try:
        return parse(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: {missing}") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:  # JSON and TOML decode errors are ValueErrors
        raise error(f"{path}: {unreadable} ({exc})") from None


def load_history(path: Path) -> dict[str, np.ndarray]:
    """Read and validate a history file; raises RunFormatError naming the file and what is wrong."""
    arrays = read_npz(path, "history", RunFormatError)
    validate_history(arrays, Path(path))
    return arrays


def validate_history(arrays: dict[str, np.ndarray], path: Path) -> None:
    missing = [name for name in FIELDS if name not in arrays]
    if missing:
        raise RunFormatError(f"{path}: missing arrays {', '.join(missing)}")
    n = len(arrays["params"])
    dims = {
        "P": arrays["params"].shape[-1] if arrays["params"].ndim == 2 else -1,
        "G": arrays["goal"].shape[-1],
    }
    for name, (kind, trailing) in FIELDS.items():
        a = arrays[name]
        shape = (n, *(dims.get(s, s) for s in trailing))
        if a.shape != shape or a.dtype.kind != kind:
            raise RunFormatError(f"{path}: array {name!r} has shape {a.shape} {a.dtype}, expected {shape} kind {kind}")
    if n and arrays["phase"].max() >= len(PHASES):
        raise RunFormatError(f"{path}: array 'phase' holds codes outside 0..{len(PHASES) - 1}")


def load_record(path: Path) -> dict:
    """Read a run.json; raises RunFormatError if missing or not valid JSON."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise RunFormatError(f"{path}: no such run record") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RunFormatError(f"{path}: not a valid run record ({exc})") from None


def load_run(folder: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A finished run's record and history, checked against each other (status, checksum, length)."""
    folder = Path(folder)
    record = load_record(folder / RECORD_FILE)
    if record.get("status") != "complete":
        raise RunFormatError(f"{folder / RECORD_FILE}: run is not complete (status {record.get('status')!r})")
    history_path = folder / HISTORY_FILE
    arrays = load_history(history_path)
    if file_sha256(history_path) != record.get("history_sha256"):
        raise RunFormatError(f"{history_path}: checksum does not match the run record")
    if len(arrays["ball"]) != record.get("config", {}).get("episodes"):
        raise RunFormatError(f"{history_path}: {len(arrays['ball'])} episodes, record says otherwise")
    return record, arrays
