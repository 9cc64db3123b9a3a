"""The one base of every error this package raises for bad input, and the setting-level error of configurations.

Library messages name the file, the setting or the value that is wrong; the command line adds its flag (a
``SettingError`` carries the setting's name so that it can) and maps every ``ImgepError`` to exit status 2.
"""

from __future__ import annotations


class ImgepError(ValueError):
    """Input this package cannot use: a bad setting, a missing or corrupt file, an unknown name."""


class SettingError(ImgepError):
    """One setting of a configuration has a value it cannot take; ``setting`` is its name, ``value`` the value."""

    def __init__(self, setting: str, value: object, message: str) -> None:
        super().__init__(f"{setting} {value!r}: {message}")
        self.setting, self.value, self.reason = setting, value, message


def check_settings(checks: dict[str, tuple[bool, str]], values: object) -> None:
    """Raise a SettingError for the first ``name: (ok, requirement)`` of ``checks`` that fails on ``values``."""
    for name, (ok, requirement) in checks.items():
        if not ok:
            raise SettingError(name, getattr(values, name), requirement)
