"""One exploration run from a resolved configuration to a finished run folder (``imgep.formats.run``)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

from imgep.algorithms import build_goal_space
from imgep.envs import make_env
from imgep.explorer import ExploreConfig, Explorer
from imgep.fileio import jsonable
from imgep.formats.run import HISTORY_FILE, MODEL_FILE, save_history, write_record
from imgep.metrics import coverage_record
from imgep.provenance import environment


def run_config(
    explore_config: ExploreConfig, env_config, goal_sampler: str, goal_bound: float, train_config=None
) -> dict:
    """The ``config`` entry of a run record, as it reads back from JSON."""
    config = {
        **dataclasses.asdict(explore_config),
        "env": dataclasses.asdict(env_config),
        "goal_sampler": goal_sampler,
        "goal_bound": goal_bound,
    }
    if train_config is not None:
        config["vae_training"] = dataclasses.asdict(train_config)
    return jsonable(config)


def run_exploration(
    *,
    algo: str,
    env: str,
    env_config: dict,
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
    """Run one exploration of environment ``env`` (its constants ``env_config``) into the folder ``out`` (made if
    missing; the command line and campaigns prepare it first) and return its record.

    ``model`` is the trained VAE a "vae" algorithm explores with (loaded from ``model_path`` when not given);
    ``train_config`` the VAE settings "rge-online" trains with on its bootstrap (default: the online preset).
    """
    Path(out).mkdir(parents=True, exist_ok=True)
    environment_ = make_env(env, env_config)
    if model is None and model_path is not None:
        from imgep.formats.model import load_vae

        model = load_vae(model_path)
    goal_space = build_goal_space(
        algo, environment_, model=model, train_config=train_config, sampler=goal_sampler, bound=goal_bound
    )
    explorer = Explorer(environment_, goal_space, explore_config, seed)
    started = time.perf_counter()
    history = explorer.run(progress)
    loop_seconds = time.perf_counter() - started
    arrays = history.arrays()
    sha = save_history(Path(out) / HISTORY_FILE, arrays, explorer.phases)
    model_record = None
    if goal_space is not None and getattr(goal_space, "model", None) is not None:
        model_record = {"path": str(model_path) if model_path else MODEL_FILE, **goal_space.model.describe()}
        if model_path is None:  # trained during the run: keep it beside the history for diagnostics
            from imgep.formats.model import save_vae

            save_vae(Path(out) / MODEL_FILE, goal_space.model)
    evaluated = arrays[environment_.evaluated]
    return write_record(Path(out), {
        "status": "complete",
        "algo": algo,
        "env": environment_.name,
        "controller": getattr(environment_.config, "controller", None),
        "n_params": environment_.n_params,
        "seed": seed,
        "config": run_config(explore_config, environment_.config, goal_sampler, goal_bound,
                             getattr(goal_space, "train_config", None)),
        "outcome_fields": [dataclasses.asdict(f) for f in (*environment_.outcome_fields, *environment_.context_fields)],
        "evaluated": environment_.evaluated,
        "goal_space": goal_space.describe() if goal_space is not None else None,
        "model": model_record,
        "interest": explorer.chooser.interest.tolist() if explorer.chooser is not None else None,
        "provenance": environment(),
        "wall_seconds": time.perf_counter() - started,
        "loop_seconds": loop_seconds,
        "episodes_per_second": explore_config.episodes / loop_seconds,
        "timings": {**explorer.timings, **getattr(goal_space, "timings", {})},
        **environment_.summary(history.outcome(slice(0, history.size))),
        "coverage": coverage_record(evaluated, *environment_.evaluated_bounds),
        "history_sha256": sha,
    })  # fmt: skip
