"""Robot benchmarks (``make bench``): simulated episodes per second and where an episode's time goes.

Target (the robot issue): at least 200 simulated RPE episodes per second in one process, camera and tracker
included, far below the real robot's 8.6 s an episode. Printed: the rate of the environment alone, of the whole
capture loop (explorer, log writing with its fsyncs, PNG images), and the cost of each piece of an episode.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from imgep.algorithms import robot_explore_config
from imgep.envs import make_env
from imgep.envs.ergojr.camera import render_frame
from imgep.envs.ergojr.kinematics import dmp_to_degrees, forward_kinematics
from imgep.envs.ergojr.motors import execute, reset_path
from imgep.envs.ergojr.physics import initial_state
from imgep.robot_runner import capture

TARGET = 200.0  # simulated RPE episodes per second
REAL_ROBOT_SECONDS = 8.6  # the authors' episode on hardware


def env_rate(episodes: int = 2000, seed: int = 0) -> tuple[float, dict]:
    """Episodes per second of ergojr-sim on random parameters, and its summary (ball moved, contacts)."""
    env = make_env("ergojr-sim").seed(seed)
    params = np.random.default_rng(seed).uniform(-1.0, 1.0, (episodes, env.n_params))
    started = time.perf_counter()
    outcome = env.rollout(params)
    return episodes / (time.perf_counter() - started), env.summary(outcome)


def capture_rate(algo: str, episodes: int, seed: int = 0) -> float:
    """Episodes per second of ``imgep capture`` (the explorer, the arena and the log) for ``algo``."""
    with tempfile.TemporaryDirectory() as tmp:
        env = make_env("ergojr-sim")
        result = capture(env, algo=algo, explore=robot_explore_config(algo, episodes, bootstrap=100), seed=seed,
                         out=Path(tmp) / "run")  # fmt: skip
    return result["episodes_per_second"]


def pieces(episodes: int = 1000, seed: int = 0) -> dict[str, float]:
    """Mean milliseconds an episode spends in each piece (the same calls the environment makes)."""
    env = make_env("ergojr-sim").seed(seed)
    cfg, rng = env.config, np.random.default_rng(seed)
    params = rng.uniform(-1.0, 1.0, (episodes, env.n_params))
    ball = initial_state(cfg.arena, rng)
    times = dict.fromkeys(("DMP", "motors", "arena (physics, skipped when it cannot touch the ball)", "render",
                           "tracker and crop"), 0.0)  # fmt: skip
    for p in params:
        t0 = time.perf_counter()
        commands = dmp_to_degrees(env.dmp.trajectories(p[None])[0])
        t1 = time.perf_counter()
        trace = execute(commands, np.zeros(6), cfg.motors, rng)
        path = np.vstack([reset_path(trace.final_deg, cfg.motors), trace.path_deg])
        t2 = time.perf_counter()
        ball = env.arena.run(ball, path, rng=rng).state
        t3 = time.perf_counter()
        frame = render_frame(ball[:2], forward_kinematics(trace.final_deg) * 1000.0, cfg.camera)
        t4 = time.perf_counter()
        env.perception.see(frame)
        t5 = time.perf_counter()
        for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
            times[key] += dt
    return {k: 1000.0 * v / episodes for k, v in times.items()}


def main() -> None:
    rate, summary = env_rate()
    verdict = "meets" if rate >= TARGET else "BELOW"
    print(f"{'ergojr-sim RPE episodes (env)':40s} {rate:8,.0f}/s  target {TARGET:,.0f}/s  {verdict}  "
          f"({rate * REAL_ROBOT_SECONDS:,.0f}x the real robot's {REAL_ROBOT_SECONDS} s an episode)")  # fmt: skip
    robot = summary["robot"]
    print(f"{'':40s} ball moved in {robot['ball_moved']:.1%} of episodes, arm contact {robot['arm_contact']:.1%}, "
          f"ball found in {robot['ball_detected']:.1%} of outcome frames")  # fmt: skip
    for algo in ("rpe", "rge-efr"):
        print(f"{'imgep capture ' + algo + ' (explorer + log)':40s} {capture_rate(algo, 1000):8,.0f}/s")
    print("per episode (ms): " + ", ".join(f"{k} {v:.3f}" for k, v in pieces().items()))


if __name__ == "__main__":
    main()
