"""The archived robot logs read back exactly as recorded (``archived_logs.json``): every manifest and episode
record, every stored image, and the coverage curves of ``make figures`` in both grid frames. A refactor of the
log reader, the robot results or the numerics must leave all of it identical; regenerate the table only when the
archive itself is rebuilt (``python tests/formats/test_robotarchive.py --update``)."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from imgep.formats.robotlog import read_run
from imgep.robot_results import collect

ROOT = Path(__file__).resolve().parents[2] / "robot_logs"
TABLE = Path(__file__).with_name("archived_logs.json")


def _json_digest(value: object) -> str:
    text = json.dumps(value, sort_keys=True, default=lambda a: np.asarray(a).tolist())
    return hashlib.sha256(text.encode()).hexdigest()


def read_back() -> dict[str, str]:
    """{run folder: digest of its manifest, records and images, ..., "results": digest of the coverage curves}."""
    digests = {}
    for folder in sorted(p for p in ROOT.iterdir() if (p / "manifest.json").is_file()):
        log = read_run(folder)
        h = hashlib.sha256(_json_digest([log.manifest, log.records, log.torn]).encode())
        for episode, record in enumerate(log.records):
            for name, image in sorted(log.images(episode).items()) if record.get("images") else ():
                h.update(name.encode())
                h.update(np.ascontiguousarray(image).tobytes())
        digests[folder.name] = h.hexdigest()
    results = collect(ROOT)
    results.pop("folder")  # where the clone lies, not what it holds
    digests["results"] = _json_digest(results)
    return digests


def test_every_archived_robot_log_reads_back_as_recorded():
    recorded = json.loads(TABLE.read_text())["digests"]
    found = read_back()
    assert sorted(found) == sorted(recorded), "the archive's runs changed"
    changed = [name for name in recorded if found[name] != recorded[name]]
    assert not changed, f"read back differently: {changed}"


if __name__ == "__main__":
    if sys.argv[1:] != ["--update"]:
        sys.exit("usage: python tests/formats/test_robotarchive.py --update")
    note = "sha256 of each archived robot log as read back, and of its coverage results; see the test"
    TABLE.write_text(json.dumps({"note": note, "digests": read_back()}, indent=2, sort_keys=True) + "\n")
    print(f"-> {TABLE}")
