"""Config fields that carry their own help: ``setting(default, "what it is")`` is a dataclass field whose metadata
holds the text the command line shows for its flag (``--name``), so that an environment's or the explorer's
constants are described once, beside their defaults."""

from __future__ import annotations

import dataclasses


def setting(default: object, help: str) -> object:
    """A dataclass field with ``default`` (a scalar or a tuple) and ``help``, shown by the command line."""
    return dataclasses.field(default=default, metadata={"help": help})


def help_of(field: dataclasses.Field) -> str:
    """The help a config field carries ("" when none)."""
    return field.metadata.get("help", "")
