"""Wall time of `make figures` (``make bench``): the quick profile rebuilt from nothing, and the paper profile's
critical path and stages as its last build recorded them.

The quick profile is rebuilt into a temporary folder by ``make figures`` itself (two steps at a time, as a user
runs it), and its critical path printed. The paper profile takes about 20 minutes, so it is not rebuilt here: its
critical path and split are read from what its last build recorded (each step's wall time, each model's training
time, the campaign's wall time when it last ran anything, each run's own timings). Targets: quick under 5 minutes,
paper under 30 minutes on 2 cores. Nothing here asserts a time.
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


def make(targets: list[str], tmp: Path, profile: str) -> float:
    """Seconds ``make TARGETS`` took, with data, figures and report under ``tmp``."""
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    args = ["make", "--no-print-directory", *targets, f"PROFILE={profile}", f"DATA={tmp}/data",
            f"FIGURES={tmp}/figures", f"REPORT={tmp}/REPRODUCTION.md"]  # fmt: skip
    started = time.perf_counter()
    done = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"make {' '.join(targets)} failed:\n{done.stderr[-2000:]}")
    return time.perf_counter() - started


def quick_profile() -> None:
    """``make figures PROFILE=quick`` from an empty data folder, as a user runs it (2 steps at a time)."""
    from imgep.buildtimes import format_path, read_steps

    with tempfile.TemporaryDirectory() as tmp:
        seconds = make(["figures"], Path(tmp), "quick")
        verdict = "ok" if seconds < 300 else "ABOVE TARGET"
        print(f"PROFILE=quick, from an empty data folder: {seconds:.1f} s   (target < 300 s: {verdict})")
        print(format_path(read_steps(Path(tmp) / "data" / "quick" / "build-times.jsonl")))
        recorded_split(Path(tmp) / "data" / "quick")


def recorded_split(data: Path) -> None:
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
    from imgep.buildtimes import format_path, read_steps

    quick_profile()
    paper = ROOT / "data" / "paper"
    log = paper / "build-times.jsonl"
    if not log.exists():
        print("PROFILE=paper: not built here yet (make figures); no recorded times")
        return
    print("PROFILE=paper, as its last build recorded it (target: under 30 minutes on 2 cores):")
    print(format_path(read_steps(log)))
    recorded_split(paper)


if __name__ == "__main__":
    main()
