"""Environments, by name: a registry of import paths, each loaded when first used, so that importing the package
loads no simulator (pymunk, OpenCV) until an environment is asked for.

A new environment is one module holding a :class:`~imgep.contract.Environment` subclass and one line in
``REGISTRY`` (or, from a user's script, ``register("name", "package.module:Class")``); ``check_env`` tests it.
"""

from __future__ import annotations

import importlib
from dataclasses import fields

from imgep.contract import Environment
from imgep.errors import ImgepError

REGISTRY: dict[str, str | type[Environment]] = {
    "arm2balls": "imgep.envs.arm2balls:Arm2Balls",
    "ergojr-sim": "imgep.envs.ergojr.sim:ErgoJrSim",
}
# names this package exports lazily (``from imgep.envs import Arm2Balls``), each an attribute of a module
_EXPORTS = {
    "Arm2Balls": "imgep.envs.arm2balls",
    "Arm2BallsConfig": "imgep.envs.arm2balls",
    "ErgoJrSim": "imgep.envs.ergojr.sim",
    "ErgoJrSimConfig": "imgep.envs.ergojr.sim",
}


def names() -> tuple[str, ...]:
    """The registered environments' names, sorted; imports none of them."""
    return tuple(sorted(REGISTRY))


def register(name: str, target: str | type[Environment]) -> None:
    """Register environment ``name``: a class, or its import path ``"package.module:Class"`` (loaded on use)."""
    if not isinstance(target, str | type):
        raise ImgepError(f"register {name!r}: give an Environment class or 'module:Class', not {target!r}")
    REGISTRY[name] = target


def environment_class(name: str) -> type[Environment]:
    """The registered environment ``name``, imported now; an unknown name is an ImgepError listing the known ones."""
    try:
        target = REGISTRY[name]
    except KeyError:
        raise ImgepError(f"unknown environment {name!r}; known: {', '.join(names())}") from None
    if isinstance(target, str):
        module, _, attribute = target.partition(":")
        try:
            target = getattr(importlib.import_module(module), attribute)
        except (ImportError, AttributeError) as exc:
            raise ImgepError(f"environment {name!r}: cannot load {REGISTRY[name]!r} ({exc})") from None
    if not (isinstance(target, type) and issubclass(target, Environment)):
        raise ImgepError(f"environment {name!r}: {REGISTRY[name]!r} is not an Environment subclass")
    return target


def make_env(name: str, config: dict | None = None) -> Environment:
    """An instance of environment ``name`` with the constants of ``config`` (a dict of its Config's fields)."""
    cls = environment_class(name)
    return cls(cls.Config(**(config or {})))


def settings(name: str) -> set[str]:
    """The names of environment ``name``'s constants (its Config's fields)."""
    return {f.name for f in fields(environment_class(name).Config)}


def __getattr__(attribute: str):
    if attribute in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[attribute]), attribute)
    raise AttributeError(f"module 'imgep.envs' has no attribute {attribute!r}")


__all__ = ["REGISTRY", "environment_class", "make_env", "names", "register", "settings", *_EXPORTS]
