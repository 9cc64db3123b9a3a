"""One exploration run from a resolved configuration to a finished run folder (``imgep.formats.run``)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

from imgep.algorithms import build_goal_space, goal_sampler_of
from imgep.continual import ContinualConfig, verify
from imgep.envs import make_env
from imgep.explorer import ExploreConfig, Explorer, ResumeError
from imgep.fileio import jsonable
from imgep.formats import run as run_format
from imgep.formats.run import CHECKPOINT_EVERY, HISTORY_FILE, MODEL_FILE, MODELS_FOLDER, save_history, snapshot_name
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
    resume: bool = False,
    checkpoint_every: int = CHECKPOINT_EVERY,
) -> dict:
    """Run one exploration of environment ``env`` (its constants ``env_config``) into the folder ``out`` (made if
    missing; the command line and campaigns prepare it first) and return its record.

    ``model`` is the trained VAE a "vae" algorithm explores with (loaded from ``model_path`` when not given);
    ``train_config`` the VAE settings "rge-online" and "rge-continual" train with on their bootstrap (default: the
    online preset); ``goal_sampler`` (default: the algorithm's, else the prior) and ``rare`` pick the goals;
    ``continual`` is RGE-Continual's schedule of retrainings (default ``ContinualConfig()``), whose models are kept
    in ``out/goal-spaces`` and checked on held-out renders (``imgep.continual.verify``) into the record.

    Every ``checkpoint_every`` episodes (0: never) the run keeps its episodes so far and the models it trained in
    ``out``; ``resume`` continues from there, with the models kept, to the history an uninterrupted run writes.
    A checkpoint of another run (algorithm, environment, seed, config, model) raises ResumeError naming what differs.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    environment_ = make_env(env, env_config)
    if model is None and model_path is not None:
        from imgep.formats.model import load_vae

        model = load_vae(model_path)
    goal_sampler = goal_sampler_of(algo, goal_sampler)
    fields = [dataclasses.asdict(f) for f in (*environment_.outcome_fields, *environment_.context_fields)]
    checkpoint = run_format.load_checkpoint(out, fields) if resume else None
    goal_space = build_goal_space(algo, environment_, model=model, train_config=train_config, sampler=goal_sampler,
                                  bound=goal_bound, rare=rare, continual=continual,
                                  stored=run_format.load_kept_models(out) if resume else None)  # fmt: skip
    continual = getattr(goal_space, "continual", None)
    identity = {"algo": algo, "env": environment_.name, "seed": seed,
                "config": run_config(explore_config, environment_.config, goal_sampler, goal_bound,
                                     getattr(goal_space, "train_config", None), rare=rare, continual=continual),
                "model_fingerprint": model.fingerprint if model is not None else None}  # fmt: skip
    explorer = Explorer(environment_, goal_space, explore_config, seed)
    resumed_at = _resume(explorer, checkpoint, identity, out) if checkpoint is not None else []
    keeper = _Checkpoints(out, explorer, {**identity, "resumed_at": resumed_at}, checkpoint_every)
    started, done_before = time.perf_counter(), explorer.history.size
    history = explorer.run(progress, keeper if checkpoint_every else None)
    loop_seconds = time.perf_counter() - started
    arrays = history.arrays()
    sha = save_history(out / HISTORY_FILE, arrays, explorer.phases)
    model_record = None
    if goal_space is not None and getattr(goal_space, "model", None) is not None:
        model_record = {"path": str(model_path) if model_path else keeper.keep_models(),
                        **goal_space.model.describe()}  # fmt: skip
    evaluated = arrays[environment_.evaluated]
    record = run_format.write_record(out, {
        "status": "complete",
        "algo": algo,
        "env": environment_.name,
        "controller": getattr(environment_.config, "controller", None),
        "n_params": environment_.n_params,
        "seed": seed,
        "config": identity["config"],
        "outcome_fields": fields,
        "evaluated": environment_.evaluated,
        "goal_space": goal_space.describe() if goal_space is not None else None,
        "model": model_record,
        **({"goal_space_checks": verify(environment_, goal_space.models)} if continual is not None else {}),
        "interest": explorer.chooser.interest.tolist() if explorer.chooser is not None else None,
        **({"resumed_at": resumed_at} if resumed_at else {}),
        "provenance": environment(),
        "wall_seconds": time.perf_counter() - started,
        "loop_seconds": loop_seconds,
        "episodes_per_second": (explore_config.episodes - done_before) / loop_seconds,
        "timings": {**explorer.timings, **getattr(goal_space, "timings", {})},
        **environment_.summary(history.outcome(slice(0, history.size))),
        "coverage": coverage_record(evaluated, *environment_.evaluated_bounds),
        "history_sha256": sha,
    })  # fmt: skip
    run_format.drop_checkpoint(out)
    return record


def _resume(explorer: Explorer, checkpoint: tuple[dict, dict], identity: dict, out: Path) -> list[int]:
    """Replay a checkpoint of this very run through ``explorer``; returns the episodes it was resumed at so far."""
    record, arrays = checkpoint
    for key, value in identity.items():
        if record.get(key) != value:
            what = key
            if isinstance(value, dict) and isinstance(record.get(key), dict):
                what = ", ".join(f"{key}.{k}" for k in sorted({*value, *record[key]})
                                 if value.get(k) != record[key].get(k))  # fmt: skip
            raise ResumeError(f"{out / run_format.CHECKPOINT_RECORD}: the run was started with another {what} than "
                              "this command's; resume it with the command that started it")  # fmt: skip
    explorer.replay(arrays)
    return [*record.get("resumed_at", []), explorer.history.size]


class _Checkpoints:
    """Keeps a run's episodes so far every ``every`` episodes, and the models it trained, in its folder ``out``."""

    def __init__(self, out: Path, explorer: Explorer, identity: dict, every: int) -> None:
        self.out, self.explorer, self.identity, self.every = out, explorer, identity, every
        self.last, self.kept = explorer.history.size, set()

    def __call__(self, done: int) -> None:
        if done - self.last < self.every:
            return
        if getattr(self.explorer.goal_space, "train_config", None) is not None:  # trained during the run
            self.keep_models()
        run_format.save_checkpoint(self.out, self.explorer.history.arrays(), self.explorer.phases, self.identity)
        self.last = done

    def keep_models(self) -> str | None:
        """Save the models trained so far (not yet saved) beside the history; returns the current one's path in the
        folder: ``vae.npz``, or a continual run's last ``goal-spaces/episode-NNNNNN.npz`` (None before any)."""
        from imgep.formats.model import save_vae

        space = self.explorer.goal_space
        if getattr(space, "model", None) is None:
            return None
        models = getattr(space, "models", None)
        if models is None:
            files = {MODEL_FILE: space.model}
        else:
            (self.out / MODELS_FOLDER).mkdir(exist_ok=True)
            files = {f"{MODELS_FOLDER}/{snapshot_name(episode)}": model for episode, model in sorted(models.items())}
        for name in files:
            if name not in self.kept:
                save_vae(self.out / name, files[name])
                self.kept.add(name)
        return list(files)[-1]
