"""One exploration run from a resolved configuration to a finished run folder (history.npz + run.json)."""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from imgep.algorithms import ALGORITHMS, build_goal_space
from imgep.envs.arm2balls import Arm2Balls, Arm2BallsConfig
from imgep.explorer import ExploreConfig, Explorer
from imgep.history import HISTORY_FILE, RECORD_FILE, save_history, write_json
from imgep.metrics import coverage_record
from imgep.provenance import environment

FORMAT_VERSION = 1


class OutputFolderError(ValueError):
    """The output folder cannot be used as asked."""


def prepare_output(out: Path, overwrite: bool) -> None:
    """Check ``out`` can hold a new run before anything runs; with ``overwrite``, retire the old record first."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise OutputFolderError(f"--out {out}: folder is not empty (pass --overwrite to replace the run in it)")
        if not (out / RECORD_FILE).exists() and not (out / HISTORY_FILE).exists():
            raise OutputFolderError(f"--out {out}: not a run folder, refusing to overwrite it")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputFolderError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    if overwrite:
        (out / RECORD_FILE).unlink(missing_ok=True)  # the old run stops looking complete before anything else
        for stale in out.iterdir():
            if stale.is_dir():
                shutil.rmtree(stale)
            else:
                stale.unlink()


def run_exploration(
    *,
    algo: str,
    env_config: Arm2BallsConfig,
    explore_config: ExploreConfig,
    seed: int,
    out: Path,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Run one exploration into ``out`` (already prepared) and return its record."""
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}")
    env = Arm2Balls(env_config)
    if algo == "rpe":
        explore_config = ExploreConfig(**{**asdict(explore_config), "bootstrap": explore_config.episodes})
    goal_space = build_goal_space(algo, env)
    explorer = Explorer(env, goal_space, explore_config, seed)
    started = time.perf_counter()
    history = explorer.run(progress)
    loop_seconds = time.perf_counter() - started
    arrays = history.arrays()
    sha = save_history(Path(out) / HISTORY_FILE, arrays)
    record = {
        "format": FORMAT_VERSION,
        "status": "complete",
        "algo": algo,
        "env": env.name,
        "controller": env_config.controller,
        "n_params": env.n_params,
        "seed": seed,
        "config": {**asdict(explore_config), "env": asdict(env_config)},
        "goal_space": goal_space.describe() if goal_space is not None else None,
        "interest": explorer.chooser.interest.tolist(),
        "provenance": environment(),
        "wall_seconds": time.perf_counter() - started,
        "loop_seconds": loop_seconds,
        "episodes_per_second": explore_config.episodes / loop_seconds,
        "ball_moved_fraction": float((arrays["grasp_step"] >= 0).mean()),
        "coverage": coverage_record(arrays["ball"]),
        "history_sha256": sha,
    }
    record = json.loads(json.dumps(record))  # the record exactly as it reads back (tuples become lists)
    write_json(Path(out) / RECORD_FILE, record)
    return record
