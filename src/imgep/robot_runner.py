"""The robot episode loop: the ask/tell explorer drives a robot environment episode by episode into a robot log.

Each episode: the robot resets and looks (the context), the explorer proposes parameters for that context, the
robot runs them and looks again (the outcome), the explorer is told, and the episode's record and images are
appended to the log and flushed before the next one starts. A stop request (Ctrl-C) ends the loop after the
current episode; ``resume`` reads the log, replays every recorded episode through the explorer's ``tell`` and
continues, appending, exactly as an uninterrupted run would have.

The robot's explorer settings are algorithm facts, kept with the others in ``imgep.algorithms`` (``ROBOT_EXPLORE``,
``robot_explore_config``, ``robot_train_config``); the manifest's robot facts come from ``env.describe()``.
"""

from __future__ import annotations

import dataclasses
import signal
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from imgep.algorithms import build_goal_space, robot_train_config
from imgep.contract import Environment, Outcome
from imgep.errors import ImgepError
from imgep.explorer import Explorer
from imgep.fileio import jsonable
from imgep.formats import robotrecords as records
from imgep.formats.robotlog import LogError, RunWriter
from imgep.formats.run import load_kept_models
from imgep.provenance import environment


class StopFlag:
    """Set by SIGINT/SIGTERM while entered, or by a ``stop_file`` appearing (an e-stop from another terminal): the
    loop stops after the current episode (a second Ctrl-C interrupts at once)."""

    def __init__(self, stop_file: Path | None = None) -> None:
        self._requested, self.stop_file = False, stop_file
        self._previous: dict = {}

    @property
    def requested(self) -> bool:
        return self._requested or (self.stop_file is not None and self.stop_file.exists())

    @requested.setter
    def requested(self, value: bool) -> None:
        self._requested = value

    def __enter__(self) -> StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum, frame) -> None:
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True


def manifest(env: Environment, algo: str, seed: int, explore, goal_space, model, model_path, extra: dict) -> dict:
    """The run's provenance, written once at its start; what the robot is comes from ``env.describe()``. The goal
    sampler's settings and a continual goal space's appear only in the logs of the runs that use them."""
    facts = env.describe()
    beyond = {}
    if getattr(goal_space, "sampler_kind", "normal") == "rare":
        beyond["rare_sampling"] = dataclasses.asdict(goal_space.rare)
    if getattr(goal_space, "continual", None) is not None:
        beyond["continual"] = dataclasses.asdict(goal_space.continual)
    return jsonable({
        "robot": facts.pop("robot", env.name),
        "source": facts.pop("source", None),
        "created_at": datetime.now(UTC).isoformat(),
        "algo": algo,
        "seed": seed,
        "episodes": explore.episodes,
        "explore": dataclasses.asdict(explore),
        "env_name": env.name,
        "env": dataclasses.asdict(env.config),
        **facts,
        "fields": [dataclasses.asdict(f) for f in (*env.outcome_fields, *env.context_fields)],
        "goal_space": goal_space.describe() if goal_space is not None else None,
        "model": None if model is None else {"path": str(model_path), **model.describe()},
        "vae_training": dataclasses.asdict(goal_space.train_config)
        if getattr(goal_space, "train_config", None) is not None else None,
        "provenance": environment(),
        **beyond,
        **extra,
    })  # fmt: skip


def _check_resumable(recorded: dict, expected: dict, folder: Path) -> None:
    """The resumed log must have been started by the same command (algorithm, seed, budget, settings, model)."""
    for key in ("robot", "algo", "seed", "episodes", "explore", "env", "rare_sampling", "continual"):
        if recorded.get(key) != expected.get(key):
            raise LogError(f"{folder / 'manifest.json'}: the log was recorded with {key} = {recorded.get(key)!r}, "
                           f"this command has {expected.get(key)!r}; resume it with the command that started "
                           "it")  # fmt: skip
    fingerprint = lambda m: (m or {}).get("fingerprint")  # noqa: E731
    if fingerprint(recorded.get("model")) != fingerprint(expected.get("model")):
        raise LogError(f"{folder / 'manifest.json'}: the log was recorded with another model")


def capture(
    env: Environment,
    *,
    algo: str,
    explore,
    seed: int,
    out: Path,
    resume: bool = False,
    model=None,
    model_path: Path | None = None,
    train_config=None,
    goal_sampler: str | None = None,
    rare=None,
    continual=None,
    stop: StopFlag | None = None,
    progress: Callable[[int], None] | None = None,
    extra_manifest: dict | None = None,
) -> dict:
    """Run (or resume) one robot run of ``algo`` on ``env`` into the log folder ``out``; returns a summary.

    ``goal_sampler`` and ``rare`` pick the goals, ``continual`` is RGE-Continual's schedule of retrainings: each
    retraining's model is kept in ``out/goal-spaces`` and logged as an event, and a resume uses those models
    instead of training them again."""
    out = Path(out)
    stored = load_kept_models(out) if resume else None
    goal_space = build_goal_space(algo, env, model=model, train_config=train_config or robot_train_config(),
                                  sampler=goal_sampler, rare=rare, continual=continual, stored=stored)  # fmt: skip
    explorer = Explorer(env, goal_space, explore, seed)
    env.seed(explorer.env_seed)
    expected = manifest(env, algo, seed, explore, goal_space, model, model_path, extra_manifest or {})
    fields = (*env.outcome_fields, *env.context_fields)
    if resume:
        writer, log = RunWriter.resume(out)
        _check_resumable(log.manifest, expected, out)
        _replay(explorer, env, log, fields)
    else:
        writer = RunWriter.create(out, expected)
    started, done_before = time.perf_counter(), explorer.history.size
    with writer:
        if progress:
            progress(explorer.history.size)
        while not explorer.done:
            if stop is not None and stop.requested:
                writer.event("stopped", episode=explorer.history.size, reason="stop requested")
                break
            try:
                _one_episode(explorer, env, writer, fields)
            except ImgepError as exc:  # a fault (a motor, the bus, the camera): recorded; the caller stops the arm
                writer.event("fault", episode=explorer.history.size, message=str(exc))
                raise
            if progress:
                progress(explorer.history.size)
        if explorer.done:
            writer.event("finished", episodes=explorer.history.size)
    seconds = time.perf_counter() - started
    ran = explorer.history.size - done_before
    return {"episodes": explorer.history.size, "ran": ran, "seconds": seconds, "complete": explorer.done,
            "episodes_per_second": ran / seconds if seconds > 0 else float("nan"), "summary": env.summary(
                explorer.history.outcome(slice(0, explorer.history.size), copy=False))}  # fmt: skip


def _one_episode(explorer: Explorer, env: Environment, writer: RunWriter, fields) -> None:
    t_start, ns_start = datetime.now(UTC).isoformat(), time.monotonic_ns()
    context = env.context()
    space = explorer.goal_space
    learning = space is not None and not space.fitted
    proposal = explorer.ask(context if explorer.config.contextual else None)
    if learning and space.fitted:  # the Online goal space was just trained on the bootstrap
        writer.event("goal_space_trained", episode=explorer.history.size, model=space.model.describe(),
                     train_seconds=space.timings["train"])  # fmt: skip
    outcome = env.rollout(proposal.params[:1])
    retrained = len(getattr(space, "retrainings", ()))
    explorer.tell(outcome)
    if retrained < len(getattr(space, "retrainings", ())):  # the goal space was retrained after this episode
        _keep_snapshot(writer, space)
    row = explorer.history.size - 1
    record, images = records.to_record(row, explorer.history, row, fields, explorer.phases)
    record.update(t_start=t_start, t_end=datetime.now(UTC).isoformat(), t_start_ns=ns_start,
                  t_end_ns=time.monotonic_ns())  # fmt: skip
    writer.append(record, images)
    if "sim_reseeded" in outcome.arrays and outcome.sim_reseeded[0]:
        writer.event("reseeded", episode=row, reason="the ball left the track; put back on it at a random angle")


def _keep_snapshot(writer: RunWriter, space) -> None:
    """Save the model of the retraining just made beside the log, then log the retraining."""
    from imgep.formats.model import save_vae
    from imgep.formats.run import MODELS_FOLDER, snapshot_name

    record = space.retrainings[-1]
    folder = writer.folder / MODELS_FOLDER
    folder.mkdir(exist_ok=True)
    if not record["reused"]:
        save_vae(folder / snapshot_name(record["episode"]), space.models[record["episode"]])
    writer.event("goal_space_retrained", **record)


def _replay(explorer: Explorer, env: Environment, log, fields) -> None:
    """Pass the log's episodes through the explorer and restore the robot after them."""
    n = len(log.records)
    if n > explorer.config.episodes:
        raise LogError(f"{log.folder}: {n} episodes recorded, more than the budget of {explorer.config.episodes}")
    if not n:
        return
    goal_dim = explorer.goal_space.dim if explorer.goal_space is not None else 0
    data = records.arrays(log.records, log.images, fields, explorer.phases, goal_dim, explorer.context_dim)
    try:
        explorer.replay(data)
    except ImgepError as exc:
        raise LogError(f"{log.folder / 'episodes.jsonl'}: {exc}") from None
    outcome = Outcome({f.name: data[f.name] for f in fields})
    env.seed(explorer.env_seed, after=outcome)
