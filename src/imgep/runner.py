"""One exploration run from a resolved configuration to a finished run folder (``imgep.formats.run``)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

from imgep.algorithms import build_goal_space, goal_sampler_of
from imgep.continual import ContinualConfig, verify
from imgep.envs import make_env
from imgep.explorer import ExploreConfig, Explorer
from imgep.fileio import jsonable
from imgep.formats.run import HISTORY_FILE, MODEL_FILE, MODELS_FOLDER, save_history, snapshot_name, write_record
from imgep.metrics import coverage_record
from imgep.provenance import environment
from imgep.sampling import RareConfig


def run_config(
    explore_config: ExploreConfig,
    env_config,
    goal_sampler: str,
    goal_bound: float,
    train_config=None,
    *,
    rare: RareConfig | None = None,
    continual: ContinualConfig | None = None,
) -> dict:
    """The ``config`` entry of a run record, as it reads back from JSON; the rarity-biased sampler's settings and
    the continual goal space's enter it only for the runs that use them (the others' records are unchanged)."""
    config = {
        **dataclasses.asdict(explore_config),
        "env": dataclasses.asdict(env_config),
        "goal_sampler": goal_sampler,
        "goal_bound": goal_bound,
    }
    if train_config is not None:
        config["vae_training"] = dataclasses.asdict(train_config)
    if goal_sampler == "rare":
        config["rare_sampling"] = dataclasses.asdict(rare or RareConfig())
    if continual is not None:
        config["continual"] = dataclasses.asdict(continual)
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
    goal_sampler: str | None = None,
    goal_bound: float = 2.5,
    train_config=None,
    rare: RareConfig | None = None,
    continual: ContinualConfig | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Run one exploration of environment ``env`` (its constants ``env_config``) into the folder ``out`` (made if
    missing; the command line and campaigns prepare it first) and return its record.

    ``model`` is the trained VAE a "vae" algorithm explores with (loaded from ``model_path`` when not given);
    ``train_config`` the VAE settings "rge-online" and "rge-continual" train with on their bootstrap (default: the
    online preset); ``goal_sampler`` (default: the algorithm's, else the prior) and ``rare`` pick the goals;
    ``continual`` is RGE-Continual's schedule of retrainings (default ``ContinualConfig()``), whose models are kept
    in ``out/goal-spaces`` and checked on held-out renders (``imgep.continual.verify``) into the record.
    """
    Path(out).mkdir(parents=True, exist_ok=True)
    environment_ = make_env(env, env_config)
    if model is None and model_path is not None:
        from imgep.formats.model import load_vae

        model = load_vae(model_path)
    goal_sampler = goal_sampler_of(algo, goal_sampler)
    goal_space = build_goal_space(algo, environment_, model=model, train_config=train_config, sampler=goal_sampler,
                                  bound=goal_bound, rare=rare, continual=continual)  # fmt: skip
    continual = getattr(goal_space, "continual", None)
    explorer = Explorer(environment_, goal_space, explore_config, seed)
    started = time.perf_counter()
    history = explorer.run(progress)
    loop_seconds = time.perf_counter() - started
    arrays = history.arrays()
    sha = save_history(Path(out) / HISTORY_FILE, arrays, explorer.phases)
    model_record = None
    if goal_space is not None and getattr(goal_space, "model", None) is not None:
        model_record = {"path": str(model_path) if model_path else _save_models(Path(out), goal_space),
                        **goal_space.model.describe()}  # fmt: skip
    evaluated = arrays[environment_.evaluated]
    return write_record(Path(out), {
        "status": "complete",
        "algo": algo,
        "env": environment_.name,
        "controller": getattr(environment_.config, "controller", None),
        "n_params": environment_.n_params,
        "seed": seed,
        "config": run_config(explore_config, environment_.config, goal_sampler, goal_bound,
                             getattr(goal_space, "train_config", None), rare=rare, continual=continual),
        "outcome_fields": [dataclasses.asdict(f) for f in (*environment_.outcome_fields, *environment_.context_fields)],
        "evaluated": environment_.evaluated,
        "goal_space": goal_space.describe() if goal_space is not None else None,
        "model": model_record,
        **({"goal_space_checks": verify(environment_, goal_space.models)} if continual is not None else {}),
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


def _save_models(out: Path, goal_space) -> str:
    """Keep the models a run trained beside its history (for diagnostics, and a continual run's resume); returns
    the final one's path in the folder: ``vae.npz``, or a continual run's last ``goal-spaces/episode-NNNNNN.npz``."""
    from imgep.formats.model import save_vae

    models = getattr(goal_space, "models", None)
    if not models:
        save_vae(out / MODEL_FILE, goal_space.model)
        return MODEL_FILE
    (out / MODELS_FOLDER).mkdir(exist_ok=True)
    for episode, model in models.items():
        save_vae(out / MODELS_FOLDER / snapshot_name(episode), model)
    return f"{MODELS_FOLDER}/{snapshot_name(max(models))}"
