"""Speed benchmarks (``make bench``): prints episodes/s and ratios to the authors' code on this machine.

Reference rates, measured for the authors' code on a 2-core machine like this one (issue #2): RPE about
650 episodes/s and engineered-goal exploration about 620 (Python loop per time step, explauto nearest neighbour).
Targets: RPE >= 100x, RGE/MGE-EFR >= 30x, rendering >= 20,000 observations/s. Nothing here asserts a time.
"""

from __future__ import annotations

import math
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

from imgep.algorithms import build_goal_space, get_algorithm
from imgep.envs import Arm2Balls
from imgep.envs.arm2balls import uniform_dataset
from imgep.envs.render import render_observations
from imgep.explorer import Explorer

AUTHORS = {"rpe": 650.0, "rge-efr": 620.0, "mge-efr": 620.0}
TARGET_RATIO = {"rpe": 100.0, "rge-efr": 30.0, "mge-efr": 30.0}
RENDER_TARGET = 20_000.0


# ----------------------------------------------------------------------------------------------------------
# helpers: the measurements themselves (the library holds no benchmark code)
# ----------------------------------------------------------------------------------------------------------
def uniform_renders(n_images: int, seed: int = 0) -> np.ndarray:
    """Observations of ball and distractor uniform in [-1, 1]^4 (the "VAE" condition's data), (N, 64, 64, 3)."""
    return uniform_dataset(Arm2Balls(), n_images, np.random.default_rng(seed))["images"]


def bench_render(n: int = 10_000, *, seed: int = 0) -> float:
    """Observations per second of ``render_observations`` (best of 3) on ``n`` uniform random states."""
    positions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 4))
    ball, distractor = positions[:, 2:], positions[:, :2]
    best = math.inf
    for _ in range(3):
        started = time.perf_counter()
        render_observations(ball, distractor)
        best = min(best, time.perf_counter() - started)
    return n / best


def bench_training(n_images: int = 2048, *, seed: int = 0) -> list[dict]:
    """Training throughput of the VAE recipe: one epoch per setting (threads, batch size, precision), in images/s
    and images/s per core. bfloat16 trains on a quarter of the images: without bf16 instructions (AVX2) it is
    about 7 times slower than float32."""
    from imgep.vae import preset, train_vae

    images = uniform_renders(n_images, seed)
    rows = []
    for threads in (1, 2):
        for batch in (32, 64):
            for precision in ("float32", "bfloat16"):
                seconds: list[float] = []
                few = images if precision == "float32" else images[: n_images // 4]
                config = preset("vae", epochs=1, threads=threads, batch_size=batch, precision=precision)
                train_vae(few, config, seed=seed, progress=lambda stats, s=seconds: s.append(stats["seconds"]))
                rate = len(few) / seconds[0]
                rows.append({"threads": threads, "batch": batch, "precision": precision, "rate": rate,
                             "per_core": rate / threads})  # fmt: skip
    return rows


def print_training_rates(model_paths: list[str]) -> None:
    """The training rates, and the wall time each built model's training took (its file records it)."""
    from imgep.formats.model import load_vae
    from imgep.vae import PRESETS

    for row in bench_training():
        recipe = " (the recipe)" if (row["batch"], row["precision"]) == (PRESETS["vae"].batch_size, "float32") else ""
        label = f"VAE training, {row['threads']} thread(s), batch {row['batch']}, {row['precision']}"
        print(f"{label:52s} {row['rate']:7,.0f} images/s, {row['per_core']:5,.0f} per core{recipe}")
    for path in model_paths:
        training = load_vae(path).training
        minutes, threads = training["wall_seconds"] / 60, training["threads"]
        print(f"{'built model ' + path:52s} {minutes:7.1f} min of training, {threads} thread(s), "
              f"{training['steps']:,} steps of the chosen model")  # fmt: skip


def explorer(algo: str, episodes: int, seed: int, env: Arm2Balls | None = None, **goal_space_kwargs) -> Explorer:
    """A fresh explorer of ``algo`` with its own ExploreConfig (the algorithm's bootstrap rule); ``run`` seeds the
    environment itself."""
    env = env if env is not None else Arm2Balls()
    goal_space = build_goal_space(algo, env, **goal_space_kwargs)
    return Explorer(env, goal_space, get_algorithm(algo).explore_config(episodes), seed)


# ----------------------------------------------------------------------------------------------------------
# the benchmarks
# ----------------------------------------------------------------------------------------------------------
def episodes_per_second(algo: str, controller: str, episodes: int = 10_000, repeats: int = 3) -> float:
    """Best-of-``repeats`` rate of a whole run (bootstrap included; RPE includes the final-state computation)."""
    best = 0.0
    for seed in range(repeats):
        run = explorer(algo, episodes, seed, Arm2Balls(controller=controller))
        started = time.perf_counter()
        run.run()
        best = max(best, episodes / (time.perf_counter() - started))
    return best


def memory_per_episode(algo: str, episodes: int) -> float:
    """Peak traced bytes per episode of a whole run: flat in the budget when nothing grows per episode."""
    env = Arm2Balls()
    goal_space = build_goal_space(algo, env)
    config = get_algorithm(algo).explore_config(episodes)
    tracemalloc.start()  # the explorer's preallocated history and archive count
    Explorer(env, goal_space, config, 0).run()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / episodes


def learned_goal_space_rates(model_path: str | None) -> None:
    """RGE-VAE (model loaded) and the whole RGE-Online run, with the per-stage split of their wall time."""
    from imgep.formats.model import load_vae
    from imgep.vae import preset, train_vae

    if model_path:
        model, origin = load_vae(model_path), model_path
    else:  # speed does not depend on how well the model is trained
        model, origin = train_vae(uniform_renders(2048), preset("vae", epochs=1), seed=0), "a 1-epoch model"
    for algo, kwargs in (("rge-vae", {"model": model}), ("rge-online", {})):
        run = explorer(algo, 10_000, 0, **kwargs)  # bootstraps: 400 (VAE) and 2000 (Online), the algorithms'
        started = time.perf_counter()
        run.run()
        wall = time.perf_counter() - started
        rate = 10_000 / wall
        if algo == "rge-vae":
            verdict = "ok" if rate >= 5000 else "BELOW TARGET"
            print(f"{'rge-vae, 10,000 episodes':34s} {rate:10,.0f}/s {rate / 160:9.0f}x {30:7.0f}x  {verdict}")
        else:
            verdict = "ok" if wall < 120 else "BELOW TARGET"
            print(f"{'rge-online, 10,000 episodes':34s} {wall:10.1f} s {'':>10s} {'< 120 s':>8s}  {verdict}")
        split = {
            "rollout": run.timings["rollout"],
            "render": run.goal_space.timings["render"],
            "encode (VAE)": run.goal_space.timings["encode"],
            "nearest neighbour": run.timings["nearest"],
            "training": run.goal_space.timings["train"],
        }
        split["other"] = wall - sum(split.values())
        print("    split: " + ", ".join(f"{k} {v:.2f} s" for k, v in split.items()) + f" (model: {origin})")


def main() -> None:
    print(f"{'benchmark':34s} {'rate':>12s} {'x authors':>10s} {'target':>8s}  verdict")
    for controller in ("dmp", "rbf"):
        for algo in ("rpe", "rge-efr", "mge-efr"):
            rate = episodes_per_second(algo, controller)
            ratio = rate / AUTHORS[algo]
            verdict = "ok" if ratio >= TARGET_RATIO[algo] else "BELOW TARGET"
            label = f"{algo} ({controller}), 10,000 episodes"
            print(f"{label:34s} {rate:10,.0f}/s {ratio:9.0f}x {TARGET_RATIO[algo]:7.0f}x  {verdict}")
    rate = bench_render(10_000)
    verdict = "ok" if rate >= RENDER_TARGET else "BELOW TARGET"
    print(f"{'render 64x64, batch of 10,000':34s} {rate:10,.0f}/s {'':>10s} {RENDER_TARGET:7,.0f}/s {verdict}")
    for algo in ("rpe", "rge-efr"):
        small, large = memory_per_episode(algo, 5_000), memory_per_episode(algo, 40_000)
        print(f"{'peak memory/episode ' + algo:34s} {small:8,.0f} B at 5k, {large:,.0f} B at 40k episodes")
    models = sys.argv[1:]  # the build's model files, where there are any (make bench passes them)
    print_training_rates(models)
    learned_goal_space_rates(next((m for m in models if Path(m).name == "vae.npz"), None))
    print(f"(numpy {np.__version__}; EFR rates are best of 3 on this machine; authors' learned-goal rate ~160/s)")


if __name__ == "__main__":
    main()
