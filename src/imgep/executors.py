"""Running a campaign: which runs are already finished, executing the rest locally or on Dask, the manifest.

A run counts as finished when its record says ``complete``, its history matches the record's checksum and
length, and the record's algorithm, seed, config and model fingerprint are the ones the spec asks for now.  A run
that fails any of these is reported and re-run from its seed (resumed from its checkpoint, when an interrupted run
of the same task left one), so a corrupt run never reaches the statistics, and a run made with an older model or
other settings is not mistaken for the current one.  Every run fixes its torch thread count (the spec's
``threads``), which keeps its floats identical whichever executor computed it.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

from imgep.campaign import CampaignSpec, RunTask, plan, resolve
from imgep.errors import ImgepError
from imgep.formats.manifest import MANIFEST_FILE, load_manifest, write_last_run, write_manifest
from imgep.formats.run import RECORD_FILE, RunFormatError, load_run

DASK_CONNECT_TIMEOUT = "10s"
CHECKPOINTS = 10  # a campaign's run keeps its episodes so far every tenth of its budget: a killed run resumes there


@dataclass(frozen=True)
class RunState:
    task: RunTask
    state: str  # "finished", "missing" or "invalid"
    reason: str = ""


def model_fingerprints(spec: CampaignSpec, root: Path) -> dict[str, str]:
    """Fingerprint of each model file the campaign uses; loading checks it (ModelFormatError naming a bad file)."""
    from imgep.formats.model import ModelFormatError, load_vae

    out = {}
    for relative in sorted(set(spec.models.values())):
        path = resolve(root, relative)
        try:
            out[path] = load_vae(path).fingerprint
        except ModelFormatError as exc:
            raise ModelFormatError(f"{spec.path}: [models] {exc}") from None
    return out


def expected_config(task: RunTask) -> dict:
    """The ``config`` entry the run record of ``task`` must carry."""
    from imgep.envs import environment_class
    from imgep.explorer import ExploreConfig
    from imgep.runner import run_config

    env = environment_class(task.env_name).Config(**task.env)
    rare, continual = _beyond(task)
    return run_config(ExploreConfig(**task.explore), env, task.goal_sampler, task.goal_bound, _train_config(task),
                      rare=rare, continual=continual)  # fmt: skip


def run_state(task: RunTask) -> RunState:
    """Whether ``task``'s folder holds the finished run it asks for, and if not, why."""
    folder = Path(task.out)
    if not (folder / RECORD_FILE).exists():
        return RunState(task, "missing")
    try:
        record, _ = load_run(folder)
    except RunFormatError as exc:
        return RunState(task, "invalid", str(exc))
    wanted = {"algo": task.algo, "env": task.env_name, "seed": task.seed, "config": expected_config(task)}
    for key, value in wanted.items():
        if record.get(key) != value:
            return RunState(task, "invalid", f"{folder}: {key} differs from the campaign spec")
    if task.model_fingerprint and (record.get("model") or {}).get("fingerprint") != task.model_fingerprint:
        return RunState(task, "invalid", f"{folder}: explored with another model than {task.model_path}")
    return RunState(task, "finished")


def execute(task_dict: dict) -> dict:
    """Run one task (a RunTask as a dict) into its folder, replacing whatever is there (or resuming the checkpoint
    an interrupted run of this very task left there); returns a summary.

    A top-level function of plain data, so that process pools and Dask workers can call it.
    """
    import torch

    from imgep.explorer import ExploreConfig
    from imgep.formats.run import CHECKPOINT_RECORD, prepare_output
    from imgep.runner import run_exploration

    task = RunTask(**task_dict)
    torch.set_num_threads(task.threads)
    out = Path(task.out)
    rare, continual = _beyond(task)
    for stale in out.glob(".*.part"):  # temporaries of a run killed mid-write
        stale.unlink()
    settings = dict(algo=task.algo, env=task.env_name, env_config=task.env,
                    explore_config=ExploreConfig(**task.explore), seed=task.seed, out=out,
                    model_path=Path(task.model_path) if task.model_path else None, goal_sampler=task.goal_sampler,
                    goal_bound=task.goal_bound, train_config=_train_config(task), rare=rare,
                    continual=continual, checkpoint_every=max(1, task.explore["episodes"] // CHECKPOINTS))  # fmt: skip
    if (out / CHECKPOINT_RECORD).exists():
        try:
            return _summary(task, run_exploration(**settings, resume=True))
        except ImgepError:  # a checkpoint of other settings, or a damaged one: the run starts again from its seed
            pass
    prepare_output(out, overwrite=True)
    return _summary(task, run_exploration(**settings))


def _beyond(task: RunTask):
    """The task's RareConfig and ContinualConfig (None where they do not apply)."""
    from imgep.continual import ContinualConfig
    from imgep.sampling import RareConfig

    rare = RareConfig(**task.rare) if task.rare is not None else None
    return rare, ContinualConfig(**task.continual) if task.continual is not None else None


def _train_config(task: RunTask):
    if task.online_epochs is None:
        return None
    from imgep.algorithms import online_train_config

    return online_train_config(epochs=task.online_epochs, threads=task.threads)


def _summary(task: RunTask, record: dict) -> dict:
    return {
        "label": task.label,
        "algo": task.algo,
        "variant": task.variant,
        "seed": task.seed,
        "path": task.out,
        "history_sha256": record["history_sha256"],
        "final_coverage": record["coverage"]["ratio"][-1],
        "model_fingerprint": (record.get("model") or {}).get("fingerprint"),
        "wall_seconds": record["wall_seconds"],
        "resumed_at": record.get("resumed_at", []),
    }


# ----------------------------------------------------------------------------------------------------------
# executors: each maps `execute` over task dicts and yields (task dict, summary or exception) as runs finish
# ----------------------------------------------------------------------------------------------------------
def run_inline(tasks: list[dict]) -> Iterator[tuple[dict, dict | BaseException]]:
    for task in tasks:
        try:
            yield task, execute(task)
        except Exception as exc:  # noqa: BLE001 (reported per run; the campaign goes on)
            yield task, exc


def run_processes(tasks: list[dict], workers: int) -> Iterator[tuple[dict, dict | BaseException]]:
    # spawn, not fork: forking a process that already runs torch's thread pools can deadlock the children
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        pending = {pool.submit(execute, task): task for task in tasks}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                task = pending.pop(future)
                exc = future.exception()
                yield task, exc if exc is not None else future.result()


def run_dask(tasks: list[dict], address: str) -> Iterator[tuple[dict, dict | BaseException]]:
    from distributed import Client, as_completed

    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as exc:
        raise ImgepError(f"Dask scheduler {address}: cannot reach it ({exc})") from None
    with client:
        futures = {client.submit(execute, task, pure=False, key=f"imgep-{_key(task)}"): task for task in tasks}
        for future in as_completed(futures):
            task = futures[future]
            exc = future.exception()
            yield task, exc if exc is not None else future.result()


def _key(task: dict) -> str:
    return f"{task['campaign']}-{task['variant']}-{task['algo']}-{task['seed']}-{time.time_ns()}"


# ----------------------------------------------------------------------------------------------------------
# the campaign
# ----------------------------------------------------------------------------------------------------------
def run_campaign(
    spec: CampaignSpec,
    root: Path,
    *,
    workers: int = 1,
    dask: str | None = None,
    fingerprints: dict[str, str] | None = None,
    model_free_only: bool = False,
    log: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True),
) -> dict | None:
    """Run the campaign's missing and invalid runs, then write root/campaign.json listing every run.

    ``fingerprints`` are the models' (from :func:`model_fingerprints`, computed here when not given).
    ``model_free_only`` runs only the runs that explore with no pre-trained model, so that a build can run them
    while its models train; it writes no manifest and returns None.
    Returns the manifest.  Raises RuntimeError naming the failed runs if any failed (no manifest is written then;
    the runs that finished stay, and the next call skips them).
    """
    started = time.perf_counter()
    if model_free_only:
        tasks = [t for t in plan(spec, root, {}) if t.model_path is None]
    else:
        tasks = plan(spec, root, fingerprints if fingerprints is not None else model_fingerprints(spec, root))
    states = [run_state(task) for task in tasks]
    todo = [s.task.to_dict() for s in states if s.state != "finished"]
    for s in states:
        if s.state == "invalid":
            log(f"re-running {s.task.label}: {s.reason}")
    log(f"campaign {spec.name}: {len(tasks)} runs, {len(tasks) - len(todo)} already finished, {len(todo)} to run")
    if dask:
        results = run_dask(todo, dask)
    elif workers > 1 and len(todo) > 1:
        results = run_processes(todo, workers)
    else:
        results = run_inline(todo)
    failures = _collect(results, len(todo), started, log)
    if failures:
        raise RuntimeError(f"campaign {spec.name}: {len(failures)} run(s) failed: " + "; ".join(failures))
    if model_free_only:
        log(f"campaign {spec.name}: the {len(tasks)} model-free runs done in {time.perf_counter() - started:.1f} s")
        return None
    manifest = _manifest(spec, root, tasks)
    written = write_manifest(root, manifest)  # an unchanged manifest keeps its date: make rebuilds nothing after it
    seconds = time.perf_counter() - started
    if todo:
        write_last_run(root, {"executed": len(todo), "runs": len(tasks), "workers": workers, "dask": dask,
                              "wall_seconds": seconds})  # fmt: skip
    path = Path(root) / MANIFEST_FILE
    log(f"campaign {spec.name}: done in {seconds:.1f} s -> {path}{'' if written else ' (unchanged)'}")
    return {**load_manifest(path), "executed": len(todo), "wall_seconds": seconds}


def _collect(results, total: int, started: float, log) -> list[str]:
    failures = []
    for done, (task, result) in enumerate(results, 1):
        label = RunTask(**task).label
        elapsed = time.perf_counter() - started
        if isinstance(result, BaseException):
            failures.append(f"{label}: {type(result).__name__}: {result}")
            log(f"[{done}/{total}] FAILED {label}: {result} ({elapsed:.0f} s)")
        else:
            resumed = f", resumed at episode {result['resumed_at'][-1]}" if result["resumed_at"] else ""
            log(f"[{done}/{total}] {label}: coverage {result['final_coverage']:.4f} "
                f"in {result['wall_seconds']:.1f} s{resumed} ({elapsed:.0f} s elapsed)")  # fmt: skip
    return failures


def _manifest(spec: CampaignSpec, root: Path, tasks: list[RunTask]) -> dict:
    """What the campaign holds now; the same runs give the same manifest (no timings: see LAST_RUN_FILE).

    Each run's entry names the key of the numerics platform its record names; ``numerics`` says whether they
    are all one (``imgep.numerics.platforms_of``) and lists each platform with the runs it computed.
    """
    from imgep.numerics import platforms_of
    from imgep.provenance import environment

    runs, numerics = [], []
    for task in tasks:
        record, _ = load_run(Path(task.out))  # checked again: the manifest lists only runs that verify now
        # how the run was computed (its time, where it was resumed) stays out: the same runs give the same manifest
        summary = {k: v for k, v in _summary(task, record).items() if k not in ("wall_seconds", "resumed_at")}
        path = str(Path(task.out).relative_to(root))
        platform = (record.get("provenance") or {}).get("numerics")
        runs.append({**summary, "path": path, "numerics_key": platform["key"] if platform else None})
        numerics.append((path, platform))
    return {
        "name": spec.name,
        "spec": str(spec.path),
        "env": spec.env,
        "description": spec.description,
        "episodes": spec.episodes,
        "seeds": list(spec.seeds),
        "algorithm_seeds": {algo: list(seeds) for algo, seeds in spec.algorithm_seeds.items()},
        "variants": list(dict.fromkeys(t.variant for t in tasks)),
        "algorithms": list(spec.algorithms),
        "models": {kind: path for kind, path in spec.models.items()},
        "tasks": [asdict(t) for t in tasks],
        "runs": runs,
        "provenance": {k: v for k, v in environment().items() if k in ("versions", "git", "platform")},
        "numerics": platforms_of(numerics),  # whether every run computed its floats on one numerics platform
    }
