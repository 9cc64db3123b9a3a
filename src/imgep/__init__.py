"""imgep: intrinsically motivated goal exploration with engineered and learned goal spaces.

The names a script needs, loaded on first use (``import imgep`` loads no simulator and no torch)::

    import imgep

    env = imgep.make_env("arm2balls", {"controller": "rbf"})
    space = imgep.build_goal_space("rge-efr", env)
    history = imgep.Explorer(env, space, imgep.ExploreConfig(episodes=2000), seed=0).run()

- registries: ``environments()``, ``make_env``, ``register_env``, ``ALGORITHMS``, ``get_algorithm``,
  ``build_goal_space``; the contracts' checks ``check_env`` and ``check_goal_space``, and ``Environment``;
- the loop: ``Explorer`` and ``ExploreConfig``; configs ``Arm2BallsConfig``, ``ErgoJrSimConfig``, ``VAEConfig``;
- runs and models on disk: ``run_exploration``, ``load_run``, ``train_vae``, ``load_vae``, ``save_vae``;
- the robot: ``capture`` (the episode loop into a robot log) and ``read_robot_log``.
"""

import importlib

from imgep.numerics import pin_from_environment

__version__ = "0.1.0"

pin_from_environment()  # before anything imports torch: torch, oneDNN and MKL read their kernel settings once

_PUBLIC = {
    "environments": ("imgep.envs", "names"),
    "make_env": ("imgep.envs", "make_env"),
    "register_env": ("imgep.envs", "register"),
    "Environment": ("imgep.contract", "Environment"),
    "check_env": ("imgep.contract", "check_env"),
    "ALGORITHMS": ("imgep.algorithms", "ALGORITHMS"),
    "get_algorithm": ("imgep.algorithms", "get_algorithm"),
    "build_goal_space": ("imgep.algorithms", "build_goal_space"),
    "check_goal_space": ("imgep.goalspaces", "check_goal_space"),
    "Explorer": ("imgep.explorer", "Explorer"),
    "ExploreConfig": ("imgep.explorer", "ExploreConfig"),
    "Arm2BallsConfig": ("imgep.envs.arm2balls", "Arm2BallsConfig"),
    "ErgoJrSimConfig": ("imgep.envs.ergojr.sim", "ErgoJrSimConfig"),
    "VAEConfig": ("imgep.vae", "VAEConfig"),
    "train_vae": ("imgep.vae", "train_vae"),
    "run_exploration": ("imgep.runner", "run_exploration"),
    "load_run": ("imgep.formats.run", "load_run"),
    "load_vae": ("imgep.formats.model", "load_vae"),
    "save_vae": ("imgep.formats.model", "save_vae"),
    "capture": ("imgep.robot_runner", "capture"),
    "read_robot_log": ("imgep.formats.robotlog", "read_run"),
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'imgep' has no attribute {name!r}")
    module, attribute = _PUBLIC[name]
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_PUBLIC])
