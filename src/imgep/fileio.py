"""Generic file helpers shared by every on-disk format: atomic writes, checksums, npz and document reading.

Atomic: a temporary file in the same folder is written, flushed and fsynced, then renamed over the target, so a
reader sees either the old file or the whole new one, never a half. The temporary is created with mode 0o666
and the process umask applies to it, exactly as for ``open(path, "w")``.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from imgep.errors import ImgepError


def atomic_write(path: Path, write: Callable) -> None:
    """Call ``write(file)`` on a temporary binary file beside ``path``, then rename it into place."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.part")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json(path: Path, obj: dict) -> None:
    """``obj`` as indented JSON (no NaN), atomically."""
    atomic_write(path, lambda f: f.write((json.dumps(obj, indent=2, allow_nan=False) + "\n").encode()))


def jsonable(obj: object) -> object:
    """``obj`` exactly as it reads back from JSON: tuples become lists, keys strings."""
    return json.loads(json.dumps(obj))


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_npz(path: Path, what: str, error: type[ImgepError]) -> dict[str, np.ndarray]:
    """Every array of an npz file, no pickles; a missing or damaged file raises ``error`` naming it and ``what``."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: no such {what} file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            return {name: archive[name] for name in archive.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise error(f"{path}: unreadable or truncated {what} ({exc})") from None
    except (TypeError, AttributeError):  # np.load gave a bare array: an .npy file, not an npz archive
        raise error(f"{path}: not an npz archive ({what} files are npz)") from None


def read_document(path: Path, parse: Callable, error: type[ImgepError], missing: str, unreadable: str):
    """``parse`` of the text of ``path`` (JSON, TOML); a missing or unparsable file raises ``error`` naming it."""
    path = Path(path)
    try:
        return parse(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: {missing}") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:  # JSON and TOML decode errors are ValueErrors
        raise error(f"{path}: {unreadable} ({exc})") from None


def read_json(path: Path, error: type[ImgepError], what: str) -> object:
    """A JSON document; missing or invalid raises ``error`` naming the file and ``what`` it should be."""
    return read_document(path, json.loads, error, f"no such {what}", f"not a valid {what}")


def fingerprint_images(images: np.ndarray) -> str:
    """sha256 hex of a uint8 image batch: its shape as JSON (e.g. ``[N, 64, 64, 3]``), then its C-order bytes.
    A model records the same hash of the images it was trained on."""
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8:
        raise ValueError(f"images: expected a uint8 array, got {getattr(images, 'dtype', type(images).__name__)}")
    digest = hashlib.sha256(json.dumps(list(images.shape)).encode())
    digest.update(memoryview(np.ascontiguousarray(images)).cast("B"))
    return digest.hexdigest()
