"""Speed benchmarks (``make bench``): prints episodes/s and ratios to the authors' code on this machine.

Reference rates, measured for the authors' code on a 2-core machine like this one (issue #2): RPE about
650 episodes/s and engineered-goal exploration about 620 (Python loop per time step, explauto nearest neighbour).
Targets: RPE >= 100x, RGE/MGE-EFR >= 30x, rendering >= 20,000 observations/s. Nothing here asserts a time.
"""

from __future__ import annotations

import sys
import time
import tracemalloc

import numpy as np

from imgep.algorithms import build_goal_space
from imgep.envs import Arm2Balls
from imgep.envs.render import bench_render
from imgep.explorer import ExploreConfig, Explorer

AUTHORS = {"rpe": 650.0, "rge-efr": 620.0, "mge-efr": 620.0}
TARGET_RATIO = {"rpe": 100.0, "rge-efr": 30.0, "mge-efr": 30.0}
RENDER_TARGET = 20_000.0


def episodes_per_second(algo: str, controller: str, episodes: int = 10_000, repeats: int = 3) -> float:
    """Best-of-``repeats`` rate of a whole run (bootstrap included; RPE includes the final-state computation)."""
    best = 0.0
    for seed in range(repeats):
        env = Arm2Balls(controller=controller)
        goal_space = build_goal_space(algo, env)
        bootstrap = episodes if goal_space is None else 100
        explorer = Explorer(env, goal_space, ExploreConfig(episodes=episodes, bootstrap=bootstrap), seed)
        started = time.perf_counter()
        explorer.run()
        best = max(best, episodes / (time.perf_counter() - started))
    return best


def memory_per_episode(algo: str, episodes: int) -> float:
    """Peak traced bytes per episode of a whole run: flat in the budget when nothing grows per episode."""
    env = Arm2Balls()
    goal_space = build_goal_space(algo, env)
    config = ExploreConfig(episodes=episodes, bootstrap=episodes if goal_space is None else 100)
    tracemalloc.start()
    Explorer(env, goal_space, config, 0).run()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / episodes


def learned_goal_space_rates(model_path: str | None) -> None:
    """RGE-VAE (model loaded) and the whole RGE-Online run, with the per-stage split of their wall time."""
    from imgep.datasets import uniform_dataset
    from imgep.vae import bench_training, load_vae, preset, train_vae

    rate = bench_training(2048)
    print(f"{'VAE training, 2048 images, 1 epoch':34s} {rate:10,.0f}/s {rate / 1000:9.1f}x {1:7.0f}x  "
          f"{'ok' if rate >= 1000 else 'BELOW TARGET'}  (authors: ~1,000 images/s)")  # fmt: skip
    if model_path:
        model, origin = load_vae(model_path), model_path
    else:  # speed does not depend on how well the model is trained
        data = uniform_dataset(Arm2Balls(), 2048, np.random.default_rng(0))
        model, origin = train_vae(data["images"], preset("vae", epochs=1), seed=0), "a 1-epoch model"
    for algo, kwargs in (("rge-vae", {"model": model}), ("rge-online", {})):
        env = Arm2Balls()
        goal_space = build_goal_space(algo, env, **kwargs)
        bootstrap = 400 if algo == "rge-vae" else 2000
        explorer = Explorer(env, goal_space, ExploreConfig(episodes=10_000, bootstrap=bootstrap), 0)
        started = time.perf_counter()
        explorer.run()
        wall = time.perf_counter() - started
        rate = 10_000 / wall
        if algo == "rge-vae":
            verdict = "ok" if rate >= 5000 else "BELOW TARGET"
            print(f"{'rge-vae, 10,000 episodes':34s} {rate:10,.0f}/s {rate / 160:9.0f}x {30:7.0f}x  {verdict}")
        else:
            verdict = "ok" if wall < 120 else "BELOW TARGET"
            print(f"{'rge-online, 10,000 episodes':34s} {wall:10.1f} s {'':>10s} {'< 120 s':>8s}  {verdict}")
        split = {
            "rollout": explorer.timings["rollout"],
            "render": goal_space.timings["render"],
            "encode (VAE)": goal_space.timings["encode"],
            "nearest neighbour": explorer.timings["nearest"],
            "training": goal_space.timings["train"],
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
    learned_goal_space_rates(sys.argv[1] if len(sys.argv) > 1 else None)
    print(f"(numpy {np.__version__}; EFR rates are best of 3 on this machine; authors' learned-goal rate ~160/s)")


if __name__ == "__main__":
    main()
