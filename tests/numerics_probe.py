"""Fingerprints of the engineered numerics, printed as JSON: run by ``tests/test_portable_numerics.py`` in fresh
processes under the machine's own CPU features and under emulated older ones, whose fingerprints must agree.

Each entry is the sha256 of arrays the package computed: the portable functions on fixed inputs, Arm-2-Balls
rollouts under both controllers (every trajectory), engineered explorations (the nearest-neighbour search, the
learning-progress modules and the rarity-biased goal sampler included) and simulated ErgoJr episodes (kinematics,
motors, physics with contacts, camera, tracker).
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from imgep import portable
from imgep.algorithms import build_goal_space, get_algorithm
from imgep.envs import Arm2Balls, make_env
from imgep.envs.ergojr.physics import Arena, ArenaConfig, reseed
from imgep.explorer import Explorer


def digest(arrays: dict[str, np.ndarray]) -> str:
    """sha256 over the named arrays in name order (dtype, shape and bytes)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def portable_functions() -> str:
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-30.0, 30.0, 20_000), rng.uniform(-30.0, 30.0, 20_000)
    sin, cos = portable.sincos(x)
    return digest({"sin": sin, "cos": cos, "atan2": portable.atan2(y, x), "exp": portable.exp(x / 2.0)})


def arm2balls(controller: str, episodes: int = 300) -> str:
    env = Arm2Balls(controller=controller).seed(0)
    params = np.random.default_rng(1).uniform(-1.0, 1.0, (episodes, env.n_params))
    return digest(env.rollout(params, trajectories=True).arrays)


def exploration(algo: str, controller: str, episodes: int = 600) -> str:
    env = Arm2Balls(controller=controller)
    explorer = Explorer(env, build_goal_space(algo, env), get_algorithm(algo).explore_config(episodes), 0)
    history = explorer.run()
    return digest({"params": history.params, "encoding": history.encoding, "goal": history.goal, **history.outcomes})


def ergojr(episodes: int = 120) -> str:
    """Random episodes of the environment: motors, kinematics, camera frames, tracker (rarely any contact)."""
    env = make_env("ergojr-sim").seed(0)
    params = np.random.default_rng(2).uniform(-1.0, 1.0, (episodes, env.n_params))
    return digest(env.rollout(params).arrays)


def arena_contacts() -> str:
    """The head, pointing down, swept by m1 through the ball from several places on the track: pushes, rolls,
    bounces off the rim and the groove limits."""
    config = ArenaConfig()
    finger = np.array([0.0, 36.0, -17.0, 0.0, 6.0, 57.0])  # the head points down at r ≈ 150 mm, tip 35 mm high
    arrays = {}
    # the head is over the track at angle −90° − m1
    for k, (start, sweep, seconds) in enumerate([(-90.0, (-40.0, 40.0), 0.2), (30.0, (-160.0, -100.0), 0.4),
                                                 (120.0, (100.0, 150.0), 0.1)]):  # fmt: skip
        rows = round(seconds / config.dt) + 1
        path = np.tile(finger, (rows, 1))
        path[:, 0] = np.linspace(*sweep, rows)
        sin, cos = portable.sincos(np.radians(np.array(start)))  # not np.cos: its bits depend on the CPU
        ball = reseed(np.array([float(cos), float(sin), 0.0, 0.0, 0.0]), config, None)
        result = Arena(config).run(ball, path, settle_seconds=2.0, record_track=True)
        assert result.contact, "the probe's sweeps must touch the ball"
        arrays |= {f"{k}/state": result.state, f"{k}/track": result.track, f"{k}/steps": np.array(result.steps)}
    return digest(arrays)


def main() -> None:
    prints = {"portable": portable_functions()}
    for controller in ("dmp", "rbf"):
        prints[f"arm2balls/{controller}"] = arm2balls(controller)
        for algo in ("rge-efr", "mge-efr", "rge-efr-rare"):
            prints[f"{algo}/{controller}"] = exploration(algo, controller)
    prints["ergojr-sim"] = ergojr()
    prints["arena-contacts"] = arena_contacts()
    print(json.dumps(prints, sort_keys=True))


if __name__ == "__main__":
    main()
