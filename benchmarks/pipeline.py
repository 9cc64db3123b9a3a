"""Wall time of `make figures` (``make bench``): the quick profile rebuilt from nothing, step by step, and the paper
profile's stages as its last build recorded them.

The quick profile runs into a temporary folder, one make step at a time (dataset, the two trainings side by side,
the campaign, aggregation, the notebooks, the report), so each step's wall time is measured on its own. The paper
profile takes about half an hour, so it is not rebuilt here: its split is read from what its last build recorded
(each model's training time, the campaign's wall time when it last ran anything, each run's own timings).
Targets (issue 4): quick under 5 minutes, paper well under 30 minutes on 2 cores. Nothing here asserts a time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("rollout", "render", "encode", "nearest", "train")


def make(targets: list[str], tmp: Path, profile: str, jobs: int = 1) -> float:
    """Seconds ``make -jJOBS TARGETS`` took, with data, figures and report under ``tmp``."""
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    args = ["make", "--no-print-directory", f"-j{jobs}", *targets, f"PROFILE={profile}", f"DATA={tmp}/data",
            f"FIGURES={tmp}/figures", f"REPORT={tmp}/REPRODUCTION.md"]  # fmt: skip
    started = time.perf_counter()
    done = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"make {' '.join(targets)} failed:\n{done.stderr[-2000:]}")
    return time.perf_counter() - started


def quick_profile() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = f"{tmp}/data/quick"
        steps = [
            ("dataset", [f"{d}/datasets/uniform.npz"], 1),
            ("VAE and beta-VAE training, side by side", [f"{d}/models/vae.npz", f"{d}/models/betavae.npz"], 2),
            ("campaign (2 workers)", [f"{d}/sim/campaign.json"], 1),
            ("aggregation", [f"{d}/sim/results.json"], 1),
            ("notebooks (figures, statistics), report", ["build-figures"], 2),
        ]
        total = 0.0
        print("PROFILE=quick, from an empty data folder:")
        for label, targets, jobs in steps:
            seconds = make(targets, Path(tmp), "quick", jobs)
            total += seconds
            print(f"  {label:42s} {seconds:7.1f} s")
        verdict = "ok" if total < 300 else "ABOVE TARGET"
        print(f"  {'total':42s} {total:7.1f} s   (target < 300 s: {verdict})")
        recorded_split(Path(d), "quick")


def recorded_split(data: Path, profile: str) -> None:
    """Training times, campaign wall time and the summed per-stage run timings recorded under ``data``."""
    for name in ("vae", "betavae"):
        model = data / "models" / f"{name}.npz"
        if model.exists():
            from imgep.formats.model import load_vae

            training = load_vae(model).training
            rate = training["n_images"] * training["epochs"] / training["wall_seconds"]
            print(f"  {name} training: {training['wall_seconds']:.1f} s ({training['epochs']} epochs of "
                  f"{training['n_images']} images, {rate:,.0f} images/s, {training['threads']} thread)")  # fmt: skip
    from imgep.formats.manifest import LAST_RUN_FILE

    for last in sorted(data.glob(f"*/{LAST_RUN_FILE}")):
        info = json.loads(last.read_text())
        print(f"  campaign {last.parent.name}: {info['executed']} runs in {info['wall_seconds']:.1f} s "
              f"({info['workers']} workers)")  # fmt: skip
        per_algo: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
        for record_path in sorted(last.parent.glob("runs/*/*/*/run.json")):
            record = json.loads(record_path.read_text())
            split = per_algo[record["algo"]]
            split["runs"] += 1
            split["wall"] += record["wall_seconds"]
            for stage in STAGES:
                split[stage] += record["timings"].get(stage, 0.0)
        for algo, split in per_algo.items():
            stages = ", ".join(f"{s} {split[s]:.1f}" for s in STAGES if split[s] > 0.05)
            print(f"    {algo:12s} {int(split['runs']):3d} runs, {split['wall']:7.1f} s of run time ({stages})")


def main() -> None:
    quick_profile()
    paper = ROOT / "data" / "paper"
    print("PROFILE=paper, as its last build recorded it:" if paper.exists() else
          "PROFILE=paper: not built here yet (make figures); no recorded times")  # fmt: skip
    if paper.exists():
        recorded_split(paper, "paper")


if __name__ == "__main__":
    main()
