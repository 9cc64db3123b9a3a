"""The robot episode loop: the ask/tell explorer drives a robot environment episode by episode into a robot log.

Each episode: the robot resets and looks (the context), the explorer proposes parameters for that context, the
robot runs them and looks again (the outcome), the explorer is told, and the episode's record and images are
appended to the log and flushed before the next one starts. A stop request (Ctrl-C) ends the loop after the
current episode; ``resume`` reads the log, replays every recorded episode through the explorer's ``tell`` and
continues, appending, exactly as an uninterrupted run would have.

The robot's explorer settings (spec reference-experiments section 3.2) are ``ROBOT_EXPLORE``: per-episode schedule,
contextual nearest neighbour, 10 % random episodes, 20 % exploitation, σ = 0.4; 100 random episodes first, 2,000
for RGE-Online (``--bootstrap 1000`` gives the Discussion's "first thousand examples").
"""

from __future__ import annotations

import dataclasses
import signal
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from imgep.algorithms import build_goal_space, get_algorithm
from imgep.envs.base import Environment, Outcome
from imgep.errors import ImgepError
from imgep.explorer import Explorer
from imgep.fileio import jsonable
from imgep.provenance import environment
from imgep.robot import records
from imgep.robot.log import LogError, RunWriter

ROBOT_ALGORITHMS = ("rpe", "rge-efr", "rge-vae", "rge-online")
ROBOT_EXPLORE = {
    "schedule": "episode",
    "contextual": True,
    "noise": 0.4,  # the authors' sigma_explo_ratio 0.2 of the [-1, 1] range
    "interest_window": 200,
    "interest_init": 0.0,  # so the first goal-directed episode of a module exploits, as in the authors' code
    "random_episodes": 0.1,
    "exploit_probability": 0.2,
    "chunk": 1,  # one episode per proposal: each is logged, with its encoding, before the next starts
}
ROBOT_BOOTSTRAP = {"rge-online": 2000}  # random episodes first; 100 for the others (n_motor_babbling)
# Epochs of the robot's Online VAE on its 2,000 bootstrap images: 1,260 steps of 32 (the robot VAE pre-trained on
# the robot dataset redraws the ball after 1,500 steps on 4,000 images); 8 such runs fit `make robot-logs`' budget.
ROBOT_ONLINE_EPOCHS = 20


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


def robot_explore_config(algo: str, episodes: int, **settings):
    """The ExploreConfig of a robot run: ``ROBOT_EXPLORE`` and the robot bootstrap, overridden by ``settings``."""
    settings = {**ROBOT_EXPLORE, **settings}
    settings.setdefault("bootstrap", min(ROBOT_BOOTSTRAP.get(algo, 100), episodes))
    return get_algorithm(algo).explore_config(episodes, **settings)


def robot_train_config(**overrides):
    """The VAE recipe for the robot's goal spaces: the 'vae' preset on the robot network (darlacnn), one thread."""
    from imgep.vae import preset

    return preset("vae", **{"epochs": ROBOT_ONLINE_EPOCHS, "architecture": "darlacnn", "threads": 1, **overrides})


def manifest(env: Environment, algo: str, seed: int, explore, goal_space, model, model_path, extra: dict) -> dict:
    """The run's provenance, written once at its start."""
    config = env.config
    return jsonable({
        "robot": env.robot,
        "source": "simulator" if env.robot.startswith("simulated") else "hardware",
        "created_at": datetime.now(UTC).isoformat(),
        "algo": algo,
        "seed": seed,
        "episodes": explore.episodes,
        "explore": dataclasses.asdict(explore),
        "env_name": env.name,
        "env": dataclasses.asdict(config),
        "dmp": {"n_dmps": 6, "n_bfs": env.dmp.n_basis, "n_steps": env.dmp.n_steps, "weight_scale": env.dmp.weight_scale,
                "goal_scale": 1.0, "n_params": env.n_params, "paper_n_params": 49,
                "velocity_integrated": False},  # the authors' first-order quirk, spec section 2
        "camera": {"width": config.camera.width, "height": config.camera.height},
        "tracker": dataclasses.asdict(config.tracker),
        "calibration": env.calibration.to_dict(),
        "fields": [dataclasses.asdict(f) for f in (*env.outcome_fields, *env.context_fields)],
        "goal_space": goal_space.describe() if goal_space is not None else None,
        "model": None if model is None else {"path": str(model_path), **model.describe()},
        "vae_training": dataclasses.asdict(goal_space.train_config)
        if getattr(goal_space, "train_config", None) is not None else None,
        "provenance": environment(),
        **extra,
    })  # fmt: skip


def _check_resumable(recorded: dict, expected: dict, folder: Path) -> None:
    """The resumed log must have been started by the same command (algorithm, seed, budget, settings, model)."""
    for key in ("robot", "algo", "seed", "episodes", "explore", "env"):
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
    stop: StopFlag | None = None,
    progress: Callable[[int], None] | None = None,
    extra_manifest: dict | None = None,
) -> dict:
    """Run (or resume) one robot run of ``algo`` on ``env`` into the log folder ``out``; returns a summary."""
    out = Path(out)
    goal_space = build_goal_space(algo, env, model=model, train_config=train_config or robot_train_config())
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
    explorer.tell(outcome)
    row = explorer.history.size - 1
    record, images = records.to_record(row, explorer.history, row, fields, explorer.phases)
    record.update(t_start=t_start, t_end=datetime.now(UTC).isoformat(), t_start_ns=ns_start,
                  t_end_ns=time.monotonic_ns())  # fmt: skip
    writer.append(record, images)
    if "sim_reseeded" in outcome.arrays and outcome.sim_reseeded[0]:
        writer.event("reseeded", episode=row, reason="the ball left the track; put back on it at a random angle")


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
