"""What every command of the command line shares: one-line usage errors, argument types, flags generated from
config fields (their help is the fields' own metadata), progress bars and the checks of output and model files."""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np

from imgep.configs import help_of
from imgep.errors import ImgepError, SettingError

EXIT_USAGE = 2


class UsageError(ImgepError):
    """Bad input caught by the command line itself: reported as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse, but errors are one line (no usage dump) and leave through UsageError."""

    def error(self, message: str) -> None:
        raise UsageError(f"{self.prog}: {message}")


def bool_arg(text: str) -> bool:
    if text.lower() in ("yes", "true", "1"):
        return True
    if text.lower() in ("no", "false", "0"):
        return False
    raise argparse.ArgumentTypeError(f"expected yes or no, got {text!r}")


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def number_arg(text: str) -> float:
    value = _float(text)
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    value = int_arg(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def non_negative_int(text: str) -> int:
    value = int_arg(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def int_arg(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def non_negative_float(text: str) -> float:
    value = _float(text)
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def positive_float(text: str) -> float:
    value = non_negative_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def add_setting_flags(group, configs: list[type], *, skip: set[str]) -> None:
    """One flag per scalar field of the ``configs`` dataclasses (``--n-explore`` for ``n_explore``), default None:
    the value is checked by the config itself, and only the flags given are passed on. A field's help is its own
    (``imgep.configs.setting``); the default is added unless the help states it."""
    seen = set()
    for config in configs:
        for f in fields(config):
            if f.name in skip or f.name in seen or not isinstance(f.default, (bool, int, float, str)):
                continue
            seen.add(f.name)
            default = {True: "yes", False: "no"}.get(f.default, f.default) if isinstance(f.default, bool) else f.default
            flag, shown = "--" + f.name.replace("_", "-"), f"default: {default}"
            text = help_of(f) if "default" in help_of(f) else f"{help_of(f)} ({shown})".lstrip()
            if isinstance(f.default, bool):
                group.add_argument(flag, dest=f.name, type=bool_arg, metavar="{yes,no}", help=text)
            else:
                kind = {int: int_arg, float: number_arg, str: str}[type(f.default)]
                metavar = {int: "N", float: "X", str: "NAME"}[type(f.default)]
                group.add_argument(flag, dest=f.name, type=kind, metavar=metavar, help=text)


def setting_flag(error: SettingError) -> UsageError:
    """A library SettingError as the command line says it: the setting becomes its flag."""
    value = repr(error.value) if isinstance(error.value, str) else error.value
    return UsageError(f"--{error.setting.replace('_', '-')} {value}: {error.reason}")


def given(args: argparse.Namespace, config: type, skip: set[str] = frozenset()) -> dict:
    """The flags given (not None) among ``config``'s fields."""
    return {f.name: getattr(args, f.name) for f in fields(config)
            if f.name not in skip and getattr(args, f.name, None) is not None}  # fmt: skip


class progress_bar:
    """A tqdm bar on a terminal (stderr), nothing otherwise; yields a callback taking the episodes done."""

    unit = "ep"

    def __init__(self, total: int, enabled: bool = True) -> None:
        self.total, self.enabled = total, enabled and sys.stderr.isatty()
        self.bar = None

    def __enter__(self):
        if not self.enabled:
            return None
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, unit=self.unit, file=sys.stderr, leave=False)
        return lambda done: self.bar.update(done - self.bar.n)

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()


def model_arg(algo: str, path: Path | None):
    """The trained model ``--vae`` names for ``--algo algo`` (None for a model-free algorithm), checked against what
    the algorithm declares it needs (``imgep.algorithms.check_model_flag``); a misfit is one UsageError line."""
    from imgep.algorithms import ModelFlagError, check_model_flag

    try:
        check_model_flag(algo, path)
    except ModelFlagError as exc:
        raise UsageError(str(exc)) from None
    return load_model_arg(path)


def load_model_arg(path: Path | None):
    """The trained model named by --vae, or None; a bad file becomes a UsageError naming it."""
    if path is None:
        return None
    from imgep.formats.model import ModelFormatError, load_vae

    try:
        return load_vae(path)
    except ModelFormatError as exc:
        raise UsageError(f"--vae {exc}") from None


def refuse_existing(path: Path, overwrite: bool, flag: str = "--out") -> None:
    """Check a single output file can be written: not there (or --overwrite), and its folder creatable."""
    if path.exists() and (path.is_dir() or not overwrite):
        raise UsageError(f"{flag} {path}: already exists (pass --overwrite to replace it)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None
    if not os.access(path.parent, os.W_OK):
        raise UsageError(f"{flag} {path}: cannot write there (folder not writable)")


def add_beyond_flags(parser) -> None:
    """The flags of the conditions beyond the paper: the rarity-biased sampler's and RGE-Continual's settings."""
    from imgep.continual import ContinualConfig
    from imgep.sampling import RareConfig

    add_setting_flags(parser.add_argument_group("rarity-biased goals (--goal-sampler rare)"), [RareConfig], skip=set())
    add_setting_flags(parser.add_argument_group("goal space retrained during exploration (rge-continual)"),
                      [ContinualConfig], skip=set())  # fmt: skip


def beyond_configs(args: argparse.Namespace, algo: str) -> tuple[str, object, object]:
    """(goal sampler, RareConfig or None, ContinualConfig or None) from the flags; a UsageError names a flag that
    does not apply to ``algo`` or a bad value."""
    from imgep.algorithms import get_algorithm, goal_sampler_of
    from imgep.continual import ContinualConfig
    from imgep.sampling import RareConfig

    is_continual = get_algorithm(algo).goal_space == "continual"
    try:
        sampler = goal_sampler_of(algo, args.goal_sampler)
        rare_flags, continual_flags = given(args, RareConfig), given(args, ContinualConfig)
        if rare_flags and sampler != "rare":
            raise UsageError(f"--{next(iter(rare_flags)).replace('_', '-')}: applies to --goal-sampler rare only")
        if continual_flags and not is_continual:
            raise UsageError(f"--{next(iter(continual_flags)).replace('_', '-')}: applies to rge-continual only")
        rare = RareConfig(**rare_flags) if sampler == "rare" else None
        continual = ContinualConfig(**continual_flags) if is_continual else None
    except SettingError as exc:
        raise setting_flag(exc) from None
    return sampler, rare, continual
