"""The campaign manifest (imgep.formats.manifest): rewritten only when it changes, refused when it is not one."""

import json
import os

import pytest

from imgep.errors import ImgepError
from imgep.formats.manifest import (
    LAST_RUN_FILE,
    MANIFEST_FILE,
    MANIFEST_FORMAT,
    ManifestError,
    load_manifest,
    write_last_run,
    write_manifest,
)

MANIFEST = {"name": "c", "env": "arm2balls", "seeds": (0, 1), "runs": [{"algo": "rpe", "path": "runs/dmp/rpe/seed00"}]}


def test_write_then_load_adds_the_format(tmp_path):
    assert write_manifest(tmp_path, MANIFEST) is True
    loaded = load_manifest(tmp_path / MANIFEST_FILE)
    assert loaded == {"format": MANIFEST_FORMAT, **MANIFEST, "seeds": [0, 1]} and MANIFEST_FORMAT == 2
    assert [p.name for p in tmp_path.iterdir()] == [MANIFEST_FILE]


def test_an_unchanged_manifest_is_not_rewritten(tmp_path):
    path = tmp_path / MANIFEST_FILE
    write_manifest(tmp_path, MANIFEST)
    os.utime(path, ns=(1_000_000_000, 1_000_000_000))  # an old date, which an identical write must keep
    assert write_manifest(tmp_path, {**MANIFEST, "seeds": [0, 1]}) is False  # equal as it reads back
    assert path.stat().st_mtime_ns == 1_000_000_000
    assert write_manifest(tmp_path, {**MANIFEST, "name": "d"}) is True
    assert path.stat().st_mtime_ns != 1_000_000_000 and load_manifest(path)["name"] == "d"


@pytest.mark.parametrize("content", ["{", '{"format": 1, "name": "c", "runs": []}', "[]"])
def test_a_bad_file_in_the_way_is_replaced(tmp_path, content):
    (tmp_path / MANIFEST_FILE).write_text(content)
    assert write_manifest(tmp_path, MANIFEST) is True
    assert load_manifest(tmp_path / MANIFEST_FILE)["runs"] == MANIFEST["runs"]


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such campaign manifest (run the campaign first)"),
        ("{", "not a valid campaign manifest"),
        ("[]", "not a campaign manifest (no 'runs')"),
        ('{"name": "c"}', "not a campaign manifest (no 'runs')"),
        ('{"runs": []}', "not a campaign manifest (no 'runs')"),
        ('{"name": "c", "runs": []}', "manifest format None, expected 2"),
        ('{"format": 1, "name": "c", "runs": []}', "manifest format 1, expected 2"),
    ],
)
def test_load_refuses_missing_invalid_foreign_and_wrong_format_files(tmp_path, content, message):
    path = tmp_path / MANIFEST_FILE
    if content is not None:
        path.write_text(content)
    with pytest.raises(ManifestError) as err:
        load_manifest(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text
    assert isinstance(err.value, ImgepError)


def test_last_run_record(tmp_path):
    write_last_run(tmp_path, {"executed": 3, "wall_seconds": 1.5})
    assert json.loads((tmp_path / LAST_RUN_FILE).read_text()) == {"executed": 3, "wall_seconds": 1.5}
