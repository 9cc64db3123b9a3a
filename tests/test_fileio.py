"""Generic file helpers: atomic writes (whole file or none, umask permissions), checksums, npz and documents."""

import hashlib
import json
import os
import stat

import numpy as np
import pytest

from imgep.errors import ImgepError
from imgep.fileio import atomic_write, file_sha256, jsonable, read_document, read_json, read_npz, write_json


class Refused(ImgepError):
    pass


@pytest.fixture
def umask():
    """Set the process umask for one test, restoring the previous one afterwards."""
    previous = os.umask(0o022)
    os.umask(previous)
    yield lambda mask: os.umask(mask)
    os.umask(previous)


def test_atomic_write_writes_the_whole_file_and_no_temporary(tmp_path):
    path = tmp_path / "out.bin"
    atomic_write(path, lambda f: f.write(b"first"))
    atomic_write(path, lambda f: f.write(b"second"))
    assert path.read_bytes() == b"second"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


def test_a_writer_that_raises_leaves_no_partial_file(tmp_path):
    path = tmp_path / "out.bin"

    def half_then_fail(f):
        f.write(b"half of it")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(path, half_then_fail)
    assert list(tmp_path.iterdir()) == []  # neither the target nor a temporary
    atomic_write(path, lambda f: f.write(b"old"))

    def interrupted(f):
        f.write(b"new, half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):  # an interrupt mid-write too
        atomic_write(path, interrupted)
    assert path.read_bytes() == b"old"  # the previous file is left whole
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


@pytest.mark.parametrize(("mask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_the_file_gets_the_permissions_the_umask_gives(tmp_path, umask, mask, mode):
    umask(mask)
    path = tmp_path / "out.json"
    atomic_write(path, lambda f: f.write(b"{}"))
    assert stat.S_IMODE(path.stat().st_mode) == mode
    plain = tmp_path / "plain.txt"
    with open(plain, "w") as f:
        f.write("x")
    assert stat.S_IMODE(plain.stat().st_mode) == mode  # exactly as open(path, "w") would
    write_json(tmp_path / "w.json", {"a": 1})
    assert stat.S_IMODE((tmp_path / "w.json").stat().st_mode) == mode


def test_write_json_is_indented_and_refuses_nan(tmp_path):
    path = tmp_path / "d.json"
    write_json(path, {"a": [1, 2], "b": "x"})
    assert path.read_text() == json.dumps({"a": [1, 2], "b": "x"}, indent=2) + "\n"
    with pytest.raises(ValueError):
        write_json(path, {"a": float("nan")})
    assert json.loads(path.read_text()) == {"a": [1, 2], "b": "x"}  # the refused write left the old file
    assert [p.name for p in tmp_path.iterdir()] == ["d.json"]


def test_jsonable_is_what_reads_back():
    assert jsonable({"t": (1, 2), 3: {"n": None}}) == {"t": [1, 2], "3": {"n": None}}


def test_file_sha256(tmp_path):
    path = tmp_path / "f"
    path.write_bytes(b"abc" * 1_000_000)  # more than one read block
    assert file_sha256(path) == hashlib.sha256(b"abc" * 1_000_000).hexdigest()


def test_read_npz_round_trip_and_refusals(tmp_path):
    path = tmp_path / "a.npz"
    np.savez(path, x=np.arange(1000.0), y=np.eye(3))
    arrays = read_npz(path, "thing", Refused)
    assert set(arrays) == {"x", "y"} and arrays["x"][-1] == 999.0
    with pytest.raises(Refused, match=f"{tmp_path / 'none.npz'}: no such thing file"):
        read_npz(tmp_path / "none.npz", "thing", Refused)
    truncated = tmp_path / "t.npz"
    truncated.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(Refused, match=f"{truncated}: unreadable or truncated thing"):
        read_npz(truncated, "thing", Refused)
    bare = tmp_path / "bare.npy"
    np.save(bare, np.arange(3))
    with pytest.raises(Refused, match=rf"{bare}: not an npz archive \(thing files are npz\)"):
        read_npz(bare, "thing", Refused)
    pickled = tmp_path / "p.npz"
    np.savez(pickled, o=np.array([{"a": 1}], dtype=object))
    with pytest.raises(Refused, match="unreadable or truncated thing"):  # no pickles are loaded
        read_npz(pickled, "thing", Refused)


def test_read_npz_errors_are_one_line(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(Refused) as err:
        read_npz(junk, "thing", Refused)
    assert "\n" not in str(err.value) and str(junk) in str(err.value)


def test_read_json_and_documents(tmp_path):
    path = tmp_path / "d.json"
    path.write_text('{"a": 1}')
    assert read_json(path, Refused, "doc") == {"a": 1}
    with pytest.raises(Refused, match=f"{tmp_path / 'none.json'}: no such doc"):
        read_json(tmp_path / "none.json", Refused, "doc")
    path.write_text("{")
    with pytest.raises(Refused, match=f"{path}: not a valid doc"):
        read_json(path, Refused, "doc")
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(Refused, match=f"{path}: not a valid doc"):
        read_json(path, Refused, "doc")
    import tomllib

    toml = tmp_path / "s.toml"
    toml.write_text("[a\n")
    with pytest.raises(Refused, match=f"{toml}: bad TOML"):
        read_document(toml, tomllib.loads, Refused, "missing", "bad TOML")
    with pytest.raises(Refused, match=f"{tmp_path}: bad TOML"):  # a folder cannot be read: named, not a crash
        read_document(tmp_path, tomllib.loads, Refused, "missing", "bad TOML")
