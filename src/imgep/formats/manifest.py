"""The campaign manifest: ``ROOT/campaign.json`` lists every run of a finished campaign with its checksum.

It is rewritten only when what it lists changes, so that a build that restores identical data leaves it (and
everything made from it) untouched. ``campaign-last-run.json`` beside it records the latest call that ran any
run: how many it executed, on what, and its wall time.
"""

from __future__ import annotations

from pathlib import Path

from imgep.errors import ImgepError
from imgep.fileio import jsonable, read_json, write_json

MANIFEST_FILE = "campaign.json"
LAST_RUN_FILE = "campaign-last-run.json"
MANIFEST_FORMAT = 2


class ManifestError(ImgepError):
    """A manifest that is missing, unreadable or not a campaign manifest."""


def write_manifest(root: Path, manifest: dict) -> bool:
    """Write ``manifest`` (format added) unless the file already says exactly that; returns whether it wrote."""
    manifest = jsonable({"format": MANIFEST_FORMAT, **manifest})
    path = Path(root) / MANIFEST_FILE
    try:
        unchanged = path.exists() and load_manifest(path) == manifest
    except ManifestError:
        unchanged = False
    if not unchanged:
        write_json(path, manifest)
    return not unchanged


def load_manifest(path: Path) -> dict:
    """Read and check a manifest; a missing, unreadable or foreign file raises ManifestError naming it."""
    path = Path(path)
    manifest = read_json(path, ManifestError, "campaign manifest (run the campaign first)")
    if not isinstance(manifest, dict) or "runs" not in manifest or "name" not in manifest:
        raise ManifestError(f"{path}: not a campaign manifest (no 'runs')")
    if manifest.get("format") != MANIFEST_FORMAT:
        raise ManifestError(f"{path}: manifest format {manifest.get('format')!r}, expected {MANIFEST_FORMAT}")
    return manifest


def write_last_run(root: Path, record: dict) -> None:
    write_json(Path(root) / LAST_RUN_FILE, record)
