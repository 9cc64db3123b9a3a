"""Speed benchmarks (``make bench``): prints episodes/s and ratios to the authors' code on this machine.

Reference rates, measured for the authors' code on a 2-core machine like this one (issue #2): RPE about
650 episodes/s and engineered-goal exploration about 620 (Python loop per time step, explauto nearest neighbour).
Targets: RPE >= 100x, RGE/MGE-EFR >= 30x, rendering >= 20,000 observations/s. Nothing here asserts a time.
"""

from __future__ import annotations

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
    print(f"(numpy {np.__version__}; rates are best of 3 on this machine)")


if __name__ == "__main__":
    main()
