"""One exploration run from a resolved configuration to a finished run folder (history.npz + run.json)."""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from imgep.algorithms import build_goal_space, get_algorithm
from imgep.envs.arm2balls import Arm2Balls, Arm2BallsConfig
from imgep.explorer import ExploreConfig, Explorer
from imgep.history import HISTORY_FILE, RECORD_FILE, save_history, write_json
from imgep.metrics import coverage_record
from imgep.provenance import environment

FORMAT_VERSION = 1
MODEL_FILE = "vae.npz"  # the goal-space model a run trained on its own bootstrap (rge-online)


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


def run_config(
    explore_config: ExploreConfig,
    env_config: Arm2BallsConfig,
    goal_sampler: str,
    goal_bound: float,
    train_config=None,
) -> dict:
    """The ``config`` entry of a run record, as it reads back from JSON."""
    config = {
        **asdict(explore_config),
        "env": asdict(env_config),
        "goal_sampler": goal_sampler,
        "goal_bound": goal_bound,
    }
    if train_config is not None:
        config["vae_training"] = asdict(train_config)
    return json.loads(json.dumps(config))


def run_exploration(
    *,
    algo: str,
    env_config: Arm2BallsConfig,
    explore_config: ExploreConfig,
    seed: int,
    out: Path,
    model=None,
    model_path: Path | None = None,
    goal_sampler: str = "normal",
    goal_bound: float = 2.5,
    train_config=None,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Run one exploration into ``out`` (already prepared) and return its record.

    ``model`` is the trained VAE a "vae" algorithm explores with (loaded from ``model_path`` when not given);
    ``train_config`` the VAE settings "rge-online" trains with on its bootstrap (default: the online preset).
    """
    algorithm = get_algorithm(algo)
    env = Arm2Balls(env_config)
    if algorithm.goal_space is None:
        explore_config = ExploreConfig(**{**asdict(explore_config), "bootstrap": explore_config.episodes})
    if model is None and model_path is not None:
        from imgep.vae import load_vae

        model = load_vae(model_path)
    goal_space = build_goal_space(
        algo, env, model=model, train_config=train_config, sampler=goal_sampler, bound=goal_bound
    )
    explorer = Explorer(env, goal_space, explore_config, seed)
    started = time.perf_counter()
    history = explorer.run(progress)
    loop_seconds = time.perf_counter() - started
    arrays = history.arrays()
    sha = save_history(Path(out) / HISTORY_FILE, arrays)
    model_record = None
    if goal_space is not None and getattr(goal_space, "model", None) is not None:
        model_record = {"path": str(model_path) if model_path else MODEL_FILE, **goal_space.model.describe()}
        if model_path is None:  # trained during the run: keep it beside the history for diagnostics
            from imgep.vae import save_vae

            save_vae(Path(out) / MODEL_FILE, goal_space.model)
    timings = {**explorer.timings, **getattr(goal_space, "timings", {})}
    record = {
        "format": FORMAT_VERSION,
        "status": "complete",
        "algo": algo,
        "env": env.name,
        "controller": env_config.controller,
        "n_params": env.n_params,
        "seed": seed,
        "config": run_config(
            explore_config, env_config, goal_sampler, goal_bound, getattr(goal_space, "train_config", None)
        ),
        "goal_space": goal_space.describe() if goal_space is not None else None,
        "model": model_record,
        "interest": explorer.chooser.interest.tolist() if explorer.chooser is not None else None,
        "provenance": environment(),
        "wall_seconds": time.perf_counter() - started,
        "loop_seconds": loop_seconds,
        "episodes_per_second": explore_config.episodes / loop_seconds,
        "timings": timings,
        "ball_moved_fraction": float((arrays["grasp_step"] >= 0).mean()),
        "coverage": coverage_record(arrays["ball"]),
        "history_sha256": sha,
    }
    record = json.loads(json.dumps(record))  # the record exactly as it reads back (tuples become lists)
    write_json(Path(out) / RECORD_FILE, record)
    return record
