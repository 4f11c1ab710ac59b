"""The configuration system's one error: a value that is not allowed, in one line naming the field.

Below every other module of :mod:`acrolearn.config` (the domains, the training config, the
presets, the overrides and the rig's settings all raise it), so that none of them imports
another to raise.  Every message reads ``FIELD: what is allowed, got VALUE``.
"""

from __future__ import annotations

from typing import NoReturn

__all__ = ["ConfigError", "fail", "require_name"]


class ConfigError(ValueError):
    """A configuration value is not allowed.  The message names the field."""


def fail(name: str, msg: str) -> NoReturn:
    """Raise :class:`ConfigError` ``"name: msg"``."""
    raise ConfigError(f"{name}: {msg}")


def require_name(path, field: str, what: str = "a file name", error: type[Exception] = ConfigError) -> None:
    """Raise ``error`` ``"field: must be WHAT, got an empty string"`` where ``path`` is ``""``
    (``Path("")`` is the working directory, which no file or folder option means); None passes."""
    if path is not None and str(path) == "":
        raise error(f"{field}: must be {what}, got an empty string")
