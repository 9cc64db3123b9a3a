"""Aggregation: a finished campaign's runs, checked again, gathered into one JSON file of coverage curves.

Everything downstream (figures, statistics, the report) reads this file, and each entry names the runs and the
history checksums it came from.  A run whose data no longer matches the manifest stops the aggregation with an
error naming it: a figure is never drawn from partial or altered data.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from imgep.errors import ImgepError
from imgep.fileio import file_sha256, read_document, write_json
from imgep.formats.manifest import load_manifest
from imgep.formats.run import RunFormatError, load_run
from imgep.numerics import platforms_of

RESULTS_FORMAT = 1


class ResultsError(ImgepError):
    """A results file that cannot be used, or runs that no longer match their manifest; names the file."""


def aggregate(manifest_path: Path) -> dict:
    """Coverage curves per variant (Arm-2-Balls: its controller) and algorithm, from every run the manifest lists,
    each one verified.

    ``campaign_numerics`` says whether the runs share one numerics platform (``imgep.numerics.platforms_of``).
    """
    manifest_path = Path(manifest_path)
    manifest = load_manifest(manifest_path)
    root = manifest_path.parent
    groups: dict[str, dict[str, dict]] = {}
    episodes = grid = None
    numerics = []
    for run in manifest["runs"]:
        folder = root / run["path"]
        try:
            record, _ = load_run(folder)
        except RunFormatError as exc:
            raise ResultsError(f"{manifest_path}: run {run['path']} is unusable ({exc}); re-run the campaign") from None
        if record["history_sha256"] != run["history_sha256"]:
            raise ResultsError(f"{manifest_path}: run {run['path']} changed since the campaign listed it; re-run it")
        numerics.append((run["path"], (record.get("provenance") or {}).get("numerics")))
        cov = record["coverage"]
        if episodes is None:
            episodes, grid = cov["episodes"], cov["grid"]
        elif cov["episodes"] != episodes or cov["grid"] != grid:
            raise ResultsError(f"{manifest_path}: run {run['path']} has other checkpoints or grid than the others")
        entry = groups.setdefault(run["variant"], {}).setdefault(record["algo"], _new_entry(record))
        entry["seeds"].append(record["seed"])
        entry["runs"].append(run["path"])
        entry["history_sha256"].append(record["history_sha256"])
        entry["coverage"].append(cov["ratio"])
        entry["final"].append(cov["ratio"][-1])
        if record["config"].get("vae_training"):  # Online: how well each run's own VAE redraws each object
            entry.setdefault("online_models", []).append(_model_quality(record))
    return {
        "format": RESULTS_FORMAT,
        "campaign": manifest["name"],
        "manifest": str(manifest_path),
        "manifest_sha256": file_sha256(manifest_path),
        "root": str(root),
        "grid": grid,
        "episodes": episodes,
        "variants": [v for v in manifest["variants"] if v in groups],
        "algorithms": [a for a in manifest["algorithms"] if any(a in g for g in groups.values())],
        "groups": groups,
        "campaign_provenance": manifest.get("provenance", {}),
        # a manifest from before the package recorded it: the same, from the records
        "campaign_numerics": manifest.get("numerics") or platforms_of(numerics),
    }


def _new_entry(record: dict) -> dict:
    """An algorithm's entry, with the settings its first run records (the same for every seed of a campaign)."""
    config = record["config"]
    settings = {
        "n_params": record["n_params"],
        "bootstrap": config["bootstrap"],
        "noise": config["noise"],
        "goal_space": record["goal_space"],
        "model_fingerprint": (record.get("model") or {}).get("fingerprint"),
        "vae_training": config.get("vae_training"),
    }
    return {"settings": settings, "seeds": [], "runs": [], "history_sha256": [], "coverage": [], "final": []}


def _model_quality(record: dict) -> dict:
    """Fingerprint and reconstruction quality (on its training images) of the VAE a run trained for itself."""
    model = record["goal_space"]["model"]
    quality = model["training"]["reconstruction_quality"]
    return {
        "fingerprint": model["fingerprint"],
        "images": quality["images"],
        **{f"{obj}_reconstructed": quality[obj]["reconstructed"] / max(quality[obj]["visible"], 1)
           for obj in ("ball", "distractor")},
    }  # fmt: skip


def write_results(path: Path, results: dict) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_json(Path(path), results)


def load_results(path: Path) -> dict:
    path = Path(path)
    results = read_document(path, json.loads, ResultsError,
                            "no results file (run `make figures` or `imgep aggregate` first)",
                            "not a readable results file")  # fmt: skip
    if not isinstance(results, dict) or results.get("format") != RESULTS_FORMAT or "groups" not in results:
        raise ResultsError(f"{path}: not an imgep results file (format {RESULTS_FORMAT})")
    return results


def curves(results: dict, variant: str) -> dict[str, dict]:
    """{algo: {"episodes": (K,), "coverage": (n_runs, K)}} for one variant, in the campaign's order."""
    group = results["groups"][variant]
    episodes = np.asarray(results["episodes"])
    return {a: {"episodes": episodes, "coverage": np.asarray(group[a]["coverage"])} for a in results["algorithms"]
            if a in group}  # fmt: skip


def final_coverage(results: dict, variant: str) -> dict[str, np.ndarray]:
    """{algo: (n_runs,) final coverage} for one variant."""
    group = results["groups"][variant]
    return {a: np.asarray(group[a]["final"]) for a in results["algorithms"] if a in group}


def run_sources(results: dict, variant: str, algos: list[str] | None = None) -> list[dict]:
    """Provenance for a figure or table: each run's path (under the campaign root) and history checksum."""
    group = results["groups"][variant]
    return [
        {"algo": a, "path": p, "history_sha256": s}
        for a in (algos or [a for a in results["algorithms"] if a in group])
        for p, s in zip(group[a]["runs"], group[a]["history_sha256"], strict=True)
    ]


def run_arrays(results: dict, variant: str, algo: str, seed: int) -> tuple[dict[str, np.ndarray], dict]:
    """The history arrays of one run of the results, checked against its recorded checksum, and its source."""
    group = results["groups"][variant][algo]
    if seed not in group["seeds"]:
        raise ResultsError(f"{results['manifest']}: no {variant}/{algo} run with seed {seed}")
    i = group["seeds"].index(seed)
    folder = Path(results["root"]) / group["runs"][i]
    try:
        record, arrays = load_run(folder)
    except RunFormatError as exc:
        raise ResultsError(f"{folder}: {exc}") from None
    if record["history_sha256"] != group["history_sha256"][i]:
        raise ResultsError(f"{folder}: changed since {results['manifest']} listed it; re-run the campaign")
    return arrays, {"algo": algo, "path": group["runs"][i], "history_sha256": group["history_sha256"][i]}
