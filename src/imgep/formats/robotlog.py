"""The robot log: one folder per run, written alike by the simulated arena and the real ErgoJr, read by the figures.

Layout (schema version 1)::

    manifest.json    provenance, written once atomically and never edited ("schema", "schema_version" added)
    episodes.jsonl   one JSON object per completed episode, appended, flushed and fsynced
    frames.bin       the episodes' images as PNG records, each fsynced before its episode's line is written
    events.jsonl     faults, resumes, truncations, re-seeds, stops: {"t": utc, "kind": ..., ...}, same discipline

A frame record is a little-endian header (``FRAME_MAGIC``, episode u32, name length u16, PNG length u32, crc32
u32), the name in UTF-8, then the PNG bytes (channels stored BGR as PNG expects, so the arrays read back RGB). An
episode's line refers to its images as ``"images": {name: [offset of the PNG bytes, length, crc32]}``.

The newline that ends a line commits its episode: a crash loses at most the episode in progress. A reader drops a
torn last line (no newline, not JSON, or images missing from frames.bin) with a warning; ``RunWriter.resume``
also truncates it. Frame bytes that no line refers to are orphans of such an episode and are ignored. A bad line
before the last is corruption, not a crash, and an error. ``archive_run`` writes the compact read-only form that
ships in git: ``episodes.jsonl.gz`` instead of ``episodes.jsonl``, and the images of a few episodes only.

Unlike APEX (one pickle of float16 values per episode, 5000 files a trial), everything here is plain JSON with
exact floats and PNG, in three append-only files; a lock on episodes.jsonl keeps a second writer out (POSIX).
"""

from __future__ import annotations

import gzip
import json
import os
import struct
import warnings
import zlib
from collections.abc import Callable, Collection, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import BinaryIO

import cv2
import numpy as np

from imgep.errors import ImgepError
from imgep.fileio import atomic_write, read_json, write_json

try:
    import fcntl
except ImportError:  # not POSIX: keeping to one writer per folder is then the caller's care
    fcntl = None

SCHEMA, SCHEMA_VERSION = "imgep-robot-log", 1
KNOWN_VERSIONS = (1,)
MANIFEST, EPISODES, ARCHIVED_EPISODES = "manifest.json", "episodes.jsonl", "episodes.jsonl.gz"
FRAMES, EVENTS = "frames.bin", "events.jsonl"
FRAME_MAGIC = b"IGF1"
_HEADER = struct.Struct("<4sIHII")
_PNG_FLAGS = [cv2.IMWRITE_PNG_COMPRESSION, 9, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
_REQUIRED_KEYS, _RESERVED_KEYS = ("robot", "algo"), ("schema", "schema_version", "archive")
_MISSING = object()


class LogError(ImgepError):
    """A robot log folder, file or record that is missing or corrupt, or input the writer refuses."""


class TornTailWarning(UserWarning):
    """The last line of a log was cut short by a crash; that episode (or event) is dropped."""


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _plain(obj: object) -> object:
    """numpy scalars and arrays as the Python numbers and lists they hold (json's ``default``)."""
    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON-able")


def _json_line(obj: dict, where: str) -> bytes:
    """``obj`` as one compact JSON line (repr floats, so they round-trip exactly; no NaN)."""
    try:
        text = json.dumps(obj, allow_nan=False, separators=(",", ":"), default=_plain)
    except (TypeError, ValueError) as exc:
        raise LogError(f"{where}: not JSON-able ({exc}); use None for a missing value") from None
    return (text + "\n").encode()


# --- lines and frames -------------------------------------------------------------------------------------------


@dataclass
class _Lines:
    """The objects of a jsonl file's complete lines, where each ends (bytes), and why a dropped tail was torn."""

    objects: list[dict]
    ends: list[int]
    torn: str | None

    @property
    def end(self) -> int:
        return self.ends[-1] if self.ends else 0


def _scan(data: bytes, path: Path) -> _Lines:
    """Parse jsonl ``data``: a torn last line (no newline, or not a JSON object) is set aside, an earlier bad line
    raises."""
    lines = data.split(b"\n")
    tail = lines.pop()  # what follows the last newline: empty unless the last write was cut short
    objects, ends = [], []
    for number, line in enumerate(lines, 1):
        try:
            obj = json.loads(line)
            problem = None if isinstance(obj, dict) else "not a JSON object"
        except ValueError as exc:
            problem = f"not JSON ({exc})"
        if problem:
            if number == len(lines) and not tail:
                return _Lines(objects, ends, f"line {number} is {problem}")
            raise LogError(f"{path}: line {number} is {problem}; only a last line can be torn, so the file is corrupt")
        objects.append(obj)
        ends.append((ends[-1] if ends else 0) + len(line) + 1)
    return _Lines(objects, ends, f"line {len(lines) + 1} has no newline ({len(tail)} bytes)" if tail else None)


def _read_jsonl(path: Path, archived: bool) -> _Lines:
    """The lines of a live jsonl file, or of a gzipped archive (where nothing may be torn)."""
    try:
        data = path.read_bytes()
        if archived:
            data = gzip.decompress(data)
    except FileNotFoundError:
        raise LogError(f"{path}: missing; every robot log has one") from None
    except (OSError, EOFError, zlib.error) as exc:
        raise LogError(f"{path}: unreadable or damaged ({exc})") from None
    lines = _scan(data, path)
    if archived and lines.torn:
        raise LogError(f"{path}: damaged archive ({lines.torn})")
    return lines


def _is_ref(ref: object) -> bool:
    return isinstance(ref, list) and len(ref) == 3 and all(type(v) is int and v >= 0 for v in ref)


def _check_record(record: dict, index: int, path: Path) -> None:
    """Episodes are numbered 0, 1, 2, … in file order; image references are [offset, length, crc32]."""
    episode = record.get("episode")
    if type(episode) is not int or episode != index:
        raise LogError(f"{path}: line {index + 1} holds episode {episode!r}, expected {index} (0, 1, 2, … in order)")
    refs = record.get("images", {})
    if not isinstance(refs, dict) or not all(_is_ref(ref) for ref in refs.values()):
        raise LogError(f"{path}: episode {index}: image references are not {{name: [offset, length, crc32]}}")


def _encode(name: object, image: object, where: str) -> bytes:
    """A lossless PNG of an H×W×3 uint8 RGB image."""
    if not isinstance(name, str) or not 0 < len(name.encode()) < 256:
        raise LogError(f"{where}: image name {name!r} must be a string of 1 to 255 bytes")
    if not (isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3):
        got = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
        raise LogError(f"{where}: image {name!r} must be an H×W×3 uint8 RGB array, got {got}")
    # run-length encoding: as small as zlib's best on these flat images (~2 KB), and 20 times faster
    ok, png = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]), _PNG_FLAGS)
    if not ok or image.size == 0:
        raise LogError(f"{where}: image {name!r} {image.shape} cannot be encoded as PNG")
    return png.tobytes()


def _frame(episode: int, name: str, png: bytes) -> tuple[bytes, int]:
    """The header and name that precede ``png`` in frames.bin, and its crc32."""
    key, crc = name.encode(), zlib.crc32(png)
    return _HEADER.pack(FRAME_MAGIC, episode, len(key), len(png), crc) + key, crc


def _load_png(f: BinaryIO, size: int, path: Path, episode: int, name: str, ref: list[int]) -> bytes:
    """The PNG bytes ``ref`` points to in the open frames file, after checking their frame header and crc32."""
    offset, length, crc = ref
    key = name.encode()
    start = offset - _HEADER.size - len(key)
    where = f"{path}: episode {episode} image {name!r}"
    if start < 0 or offset + length > size:
        raise LogError(f"{where}: bytes {offset}..{offset + length} lie beyond the end of the file ({size} bytes)")
    f.seek(start)
    blob = f.read(offset + length - start)
    png = blob[offset - start :]
    if blob[: offset - start] != _HEADER.pack(FRAME_MAGIC, episode, len(key), length, crc) + key:
        raise LogError(f"{where}: the frame record at byte {start} does not match the episode's reference")
    if zlib.crc32(png) != crc:
        raise LogError(f"{where}: crc32 mismatch, the image bytes are damaged")
    return png


def _decode(png: bytes, where: str) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 3 or image.shape[2] != 3:
        raise LogError(f"{where}: not a 3-channel PNG")
    return np.ascontiguousarray(image[..., ::-1])


# --- reading ----------------------------------------------------------------------------------------------------


def _read_manifest(path: Path) -> dict:
    manifest = read_json(path, LogError, "robot log manifest")
    if not isinstance(manifest, dict):
        raise LogError(f"{path}: not a JSON object")
    if manifest.get("schema") != SCHEMA:
        raise LogError(f"{path}: schema {manifest.get('schema')!r}, expected {SCHEMA!r}")
    if manifest.get("schema_version") not in KNOWN_VERSIONS:
        known = ", ".join(map(str, KNOWN_VERSIONS))
        raise LogError(f"{path}: schema_version {manifest.get('schema_version')!r}; this reader knows {known}")
    return manifest


@dataclass
class RunLog:
    """A robot log as read: the manifest, every committed episode's record, and what a crash cut off (``torn``)."""

    folder: Path
    manifest: dict
    records: list[dict]
    torn: str | None = None
    archived: bool = False

    @property
    def episodes_path(self) -> Path:
        return self.folder / (ARCHIVED_EPISODES if self.archived else EPISODES)

    def images(self, episode: int) -> dict[str, np.ndarray]:
        """The decoded images of ``episode`` (none for an archived episode kept without them), crc-checked."""
        if type(episode) is not int or not 0 <= episode < len(self.records):
            raise LogError(f"{self.episodes_path}: no episode {episode!r} (the log holds {len(self.records)})")
        refs = self.records[episode].get("images", {})
        path = self.folder / FRAMES
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            pngs = {name: _load_png(f, size, path, episode, name, ref) for name, ref in refs.items()}
        return {name: _decode(png, f"{path}: episode {episode} image {name!r}") for name, png in pngs.items()}

    def events(self) -> list[dict]:
        """The events, oldest first; a torn last line is dropped with a warning."""
        return _events(self.folder / EVENTS)

    def column(self, path: str) -> np.ndarray:
        """The value at dotted ``path`` (e.g. ``"outcome.ball.px"``) of every record, stacked; a missing or None
        value is NaN in a numeric column (None in any other)."""
        values = [_lookup(record, path.split(".")) for record in self.records]
        if values and all(v is _MISSING for v in values):
            raise LogError(f"{self.episodes_path}: no record has {path!r}")
        present = [v is not _MISSING and v is not None for v in values]
        if all(present):
            return _stack(values, self.episodes_path, path)
        if not any(present):
            return np.full(len(values), np.nan)
        known = _stack([v for v, ok in zip(values, present, strict=True) if ok], self.episodes_path, path)
        if known.dtype.kind not in "biuf":
            return np.array([v if ok else None for v, ok in zip(values, present, strict=True)], dtype=object)
        out = np.full((len(values), *known.shape[1:]), np.nan)
        out[np.array(present)] = known
        return out


def _lookup(record: dict, keys: list[str]) -> object:
    value = record
    for key in keys:
        if value is None:
            return None  # e.g. "outcome.ball.px" of an episode whose ball was not seen: a missing value
        if not isinstance(value, dict) or key not in value:
            return _MISSING
        value = value[key]
    return value


def _stack(values: list, file: Path, path: str) -> np.ndarray:
    try:
        return np.array(values)
    except ValueError:
        raise LogError(f"{file}: the values of {path!r} differ in shape across episodes") from None


def _last_images_problem(record: dict, frames: Path, f: BinaryIO, size: int) -> str | None:
    """Why the images of a log's last record are not all in frames.bin (a crash before they were), or None."""
    try:
        for name, ref in record.get("images", {}).items():
            _load_png(f, size, frames, record["episode"], name, ref)
    except LogError as exc:
        return str(exc)
    return None


def _read(folder: Path, check_images: bool) -> tuple[RunLog, _Lines]:
    """The log in ``folder`` and its episode lines (the writer's resume needs where they end)."""
    if not folder.is_dir():
        raise LogError(f"{folder}: no such robot log folder")
    manifest = _read_manifest(folder / MANIFEST)
    archived = (folder / ARCHIVED_EPISODES).exists()
    if archived and (folder / EPISODES).exists():
        raise LogError(f"{folder}: holds both {EPISODES} and {ARCHIVED_EPISODES}; one run log has one of them")
    path, frames = folder / (ARCHIVED_EPISODES if archived else EPISODES), folder / FRAMES
    lines = _read_jsonl(path, archived)
    for index, record in enumerate(lines.objects):
        _check_record(record, index, path)
    if not frames.is_file():
        raise LogError(f"{frames}: missing; every robot log has one")
    torn = lines.torn
    with open(frames, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if lines.objects and not torn and not archived:
            torn = _last_images_problem(lines.objects[-1], frames, f, size)
            if torn:
                lines.objects.pop()
                lines.ends.pop()
                lines.torn = torn
        if check_images:
            for record in lines.objects:
                for name, ref in record.get("images", {}).items():
                    _load_png(f, size, frames, record["episode"], name, ref)
    log = RunLog(folder, manifest, lines.objects, None, archived)
    if torn:
        n = len(lines.objects)
        log.torn = f"{path}: dropped the torn last episode {n} ({torn}); the {n} episodes before it are kept"
        warnings.warn(log.torn, TornTailWarning, stacklevel=3)
    return log, lines


def read_run(folder: Path | str, *, check_images: bool = False) -> RunLog:
    """Read a robot log (live or archived); ``check_images`` verifies every image's crc32 as well."""
    return _read(Path(folder), check_images)[0]


def read_events(folder: Path | str) -> list[dict]:
    """The events of the robot log in ``folder``, oldest first, without parsing its episodes (``read_run`` takes
    about a second per 5,000 of them); a torn last event is dropped with a warning."""
    folder = Path(folder)
    if not folder.is_dir():
        raise LogError(f"{folder}: no such robot log folder")
    _read_manifest(folder / MANIFEST)
    return _events(folder / EVENTS)


def _events(path: Path) -> list[dict]:
    lines = _read_jsonl(path, archived=False)
    if lines.torn:
        warnings.warn(f"{path}: dropped a torn last event ({lines.torn})", TornTailWarning, stacklevel=3)
    return lines.objects


# --- writing ----------------------------------------------------------------------------------------------------


def _check_fresh(folder: Path) -> None:
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise LogError(f"{folder}: exists and is not an empty folder; a new robot log needs a fresh one")


def _check_manifest(manifest: object, path: Path) -> dict:
    """The caller's manifest as JSON will read it back, with the schema keys in front."""
    if not isinstance(manifest, dict):
        raise LogError(f"{path}: the manifest must be a dict, got {type(manifest).__name__}")
    missing = [key for key in _REQUIRED_KEYS if key not in manifest]
    reserved = [key for key in _RESERVED_KEYS if key in manifest]
    if missing or reserved:
        problem = f"lacks {missing}" if missing else f"sets {reserved}, which the log writer adds"
        raise LogError(f"{path}: the manifest {problem} (it needs {list(_REQUIRED_KEYS)})")
    return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, **json.loads(_json_line(manifest, str(path)))}


def _open(folder: Path, create: bool) -> dict[str, BinaryIO]:
    """The three append-only files, opened for appending and locked against a second writer."""
    flags = os.O_WRONLY | os.O_APPEND | (os.O_CREAT | os.O_EXCL if create else 0)
    files: dict[str, BinaryIO] = {}
    try:
        for name in (EPISODES, FRAMES, EVENTS):
            try:
                files[name] = os.fdopen(os.open(folder / name, flags, 0o666), "ab")
            except FileNotFoundError:
                raise LogError(f"{folder / name}: missing; every robot log has one") from None
        if fcntl is not None:
            try:
                fcntl.flock(files[EPISODES].fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise LogError(f"{folder / EPISODES}: another RunWriter is writing this log") from None
    except BaseException:
        for f in files.values():
            f.close()
        raise
    return files


def _fsync_dir(folder: Path) -> None:
    """Make the folder's new entries durable (POSIX; a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class RunWriter:
    """Appends episodes and events to a robot log; make one with ``create`` or ``resume``. A context manager."""

    def __init__(self, folder: Path, episodes: int, files: dict[str, BinaryIO]) -> None:
        self.folder, self._episodes, self._files = folder, episodes, files
        self._closed, self._failed = False, None

    @classmethod
    def create(cls, folder: Path | str, manifest: dict) -> RunWriter:
        """Start a log in ``folder`` (absent or empty); ``manifest`` needs "robot" and "algo" keys."""
        folder = Path(folder)
        document = _check_manifest(manifest, folder / MANIFEST)
        _check_fresh(folder)
        folder.mkdir(parents=True, exist_ok=True)
        files = _open(folder, create=True)
        try:
            write_json(folder / MANIFEST, document)  # last: a folder without a manifest is not a log
            _fsync_dir(folder)
        except BaseException:
            for f in files.values():
                f.close()
            raise
        return cls(folder, 0, files)

    @classmethod
    def resume(cls, folder: Path | str) -> tuple[RunWriter, RunLog]:
        """Reopen a live log after a crash or stop: drop its torn tail and orphan frame bytes from the files,
        log that ("truncated") and the resume ("resumed"), and append from the next episode."""
        folder = Path(folder)
        if (folder / ARCHIVED_EPISODES).exists():
            raise LogError(f"{folder}: archived logs are read-only ({ARCHIVED_EPISODES}); resume the original run")
        if not folder.is_dir():
            raise LogError(f"{folder}: no such robot log folder")
        _read_manifest(folder / MANIFEST)  # a clear error before any file is opened
        files = _open(folder, create=False)
        try:
            log, lines = _read(folder, False)
            dropped = _truncate(folder, files, log, lines)
        except BaseException:
            for f in files.values():
                f.close()
            raise
        writer = cls(folder, len(log.records), files)
        if dropped:
            reason = log.torn or "frame bytes of an episode whose line was never written"
            writer.event("truncated", episode=len(log.records), dropped_bytes=dropped, reason=reason)
        writer.event("resumed", episode=len(log.records))
        return writer, log

    @property
    def episodes(self) -> int:
        """How many episodes the log holds: the next one appended is numbered this."""
        return self._episodes

    def append(self, record: dict, images: dict[str, np.ndarray] | None = None) -> None:
        """Commit one episode: its images to frames.bin, then its record (``record["episode"]`` must be
        ``episodes``) with their references to episodes.jsonl; each fsynced."""
        n = self._episodes
        where = f"{self.folder / EPISODES}: episode {n}"
        self._check_usable(where)
        if not isinstance(record, dict) or type(record.get("episode")) is not int or record["episode"] != n:
            got = record.get("episode") if isinstance(record, dict) else type(record).__name__
            raise LogError(f"{where}: the record's 'episode' must be {n} (the next episode), got {got!r}")
        if "images" in record:
            raise LogError(f"{where}: 'images' is the writer's key; pass the images as the images argument")
        _json_line(record, where)  # refuse a bad record before any of its bytes are written
        pngs = {name: _encode(name, image, where) for name, image in (images or {}).items()}
        with self._guard():
            refs = self._write_frames(n, pngs)
            self._write(EPISODES, _json_line({**record, "images": refs} if refs else record, where))
        self._episodes += 1

    def event(self, kind: str, **fields: object) -> None:
        """Log an event ``{"t": utc now, "kind": kind, **fields}`` (fsynced)."""
        where = f"{self.folder / EVENTS}: event {kind!r}"
        self._check_usable(where)
        if not isinstance(kind, str) or not kind:
            raise LogError(f"{where}: an event's kind must be a non-empty string")
        if "t" in fields:
            raise LogError(f"{where}: 't' is the writer's key (the event's time)")
        line = _json_line({"t": _now(), "kind": kind, **fields}, where)
        with self._guard():
            self._write(EVENTS, line)

    def close(self) -> None:
        """Close the files (and release the log for another writer); idempotent."""
        self._closed = True
        for f in self._files.values():
            f.close()

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_usable(self, where: str) -> None:
        if self._closed:
            raise LogError(f"{where}: the writer is closed")
        if self._failed is not None:
            raise LogError(f"{where}: an earlier write failed ({self._failed}); resume the log to go on")

    @contextmanager
    def _guard(self) -> Iterator[None]:
        """Mark the writer failed when a write raises: a half-written line must not have another glued to it."""
        try:
            yield
        except BaseException as exc:
            self._failed = exc
            raise

    def _write(self, name: str, data: bytes) -> None:
        f = self._files[name]
        f.write(data)
        f.flush()
        os.fsync(f.fileno())

    def _write_frames(self, episode: int, pngs: dict[str, bytes]) -> dict[str, list[int]]:
        """Append the episode's frame records in one write; their references."""
        if not pngs:
            return {}
        offset = os.fstat(self._files[FRAMES].fileno()).st_size  # the true end, orphans of a failed write included
        blob, refs = bytearray(), {}
        for name, png in pngs.items():
            header, crc = _frame(episode, name, png)
            blob += header
            refs[name] = [offset + len(blob), len(png), crc]
            blob += png
        self._write(FRAMES, bytes(blob))
        return refs


def _truncate(folder: Path, files: dict[str, BinaryIO], log: RunLog, lines: _Lines) -> dict[str, int]:
    """Cut each file back to what the records commit; the bytes dropped per file."""
    frames_end = max((ref[0] + ref[1] for r in log.records for ref in r.get("images", {}).values()), default=0)
    events_end = _read_jsonl(folder / EVENTS, archived=False).end
    dropped = {}
    for name, keep in ((EPISODES, lines.end), (FRAMES, frames_end), (EVENTS, events_end)):
        fd = files[name].fileno()
        size = os.fstat(fd).st_size
        if size < keep:
            raise LogError(f"{folder / name}: {size} bytes, shorter than the {keep} its episodes refer to")
        if size > keep:
            os.ftruncate(fd, keep)
            os.fsync(fd)
            dropped[name] = size - keep
    return dropped


# --- archiving --------------------------------------------------------------------------------------------------


def _gzip(data: bytes) -> Callable[[BinaryIO], None]:
    def write(f: BinaryIO) -> None:
        with gzip.GzipFile(filename="", mode="wb", fileobj=f, compresslevel=9, mtime=0) as gz:  # reproducible
            gz.write(data)

    return write


def _chosen(log: RunLog, image_episodes: Collection[int]) -> list[int]:
    chosen = sorted(set(image_episodes))
    for episode in chosen:
        if type(episode) is not int or not 0 <= episode < len(log.records):
            raise LogError(f"{log.episodes_path}: no episode {episode!r} to keep images of ({len(log.records)} held)")
        if not log.records[episode].get("images"):
            raise LogError(f"{log.episodes_path}: episode {episode} has no images to keep")
    return chosen


def archive_run(
    src: Path | str,
    dst: Path | str,
    *,
    keep: Callable[[dict], dict],
    image_episodes: Collection[int] = (),
    fields: str = "reduced",
    note: str = "",
) -> dict:
    """Write the compact read-only form of the live log ``src`` into ``dst`` (absent or empty).

    Each record less its image references goes through ``keep`` (a new top-level dict whose nested values are the
    source's, read for this call only: keep may drop keys at any depth) and, gzipped,
    into episodes.jsonl.gz; only the images of ``image_episodes`` are kept. ``fields`` says what ``keep`` dropped
    and ``note`` why; both go into the manifest's "archive" block. Returns the sizes written.
    """
    src, dst = Path(src), Path(dst)
    log = read_run(src)
    if log.archived:
        raise LogError(f"{src}: already archived; archive the original run")
    chosen = _chosen(log, image_episodes)
    _check_fresh(dst)
    frames = bytearray()
    with open(src / FRAMES, "rb") as f:
        load = partial(_load_png, f, os.fstat(f.fileno()).st_size, src / FRAMES)
        lines = [_archived_line(record, keep, set(chosen), load, frames, dst) for record in log.records]
    events = b"".join(_json_line(e, str(dst / EVENTS)) for e in log.events())
    block = {"created": _now(), "source": src.name, "fields": fields, "note": note, "episodes": len(log.records)}
    block |= {"image_episodes": chosen, "source_torn": log.torn}
    dst.mkdir(parents=True, exist_ok=True)
    atomic_write(dst / ARCHIVED_EPISODES, _gzip(b"".join(lines)))
    atomic_write(dst / FRAMES, lambda out: out.write(frames))
    atomic_write(dst / EVENTS, lambda out: out.write(events))
    write_json(dst / MANIFEST, {**log.manifest, "archive": block})  # last: the archive is complete once it exists
    sizes = {name: (dst / name).stat().st_size for name in (MANIFEST, ARCHIVED_EPISODES, FRAMES, EVENTS)}
    images = sum(len(log.records[e]["images"]) for e in chosen)
    summary = {"folder": str(dst), "episodes": len(log.records), "images": images, "bytes": sum(sizes.values())}
    return summary | {"files": sizes}


def _archived_line(
    record: dict, keep: Callable, chosen: set[int], load: Callable, frames: bytearray, dst: Path
) -> bytes:
    """One record's archived line; its images (when kept) are copied, crc-checked, onto ``frames``."""
    episode = record["episode"]
    where = f"{dst / ARCHIVED_EPISODES}: episode {episode}"
    kept = keep({key: value for key, value in record.items() if key != "images"})
    if not isinstance(kept, dict) or kept.get("episode", episode) != episode or "images" in kept:
        raise LogError(f"{where}: keep must return a dict that keeps the record's 'episode' and adds no 'images'")
    out = {"episode": episode, **kept}
    if episode in chosen:
        out["images"] = {}
        for name, ref in record["images"].items():
            png = load(episode, name, ref)
            header, crc = _frame(episode, name, png)
            frames += header
            out["images"][name] = [len(frames), len(png), crc]
            frames += png
    return _json_line(out, where)
