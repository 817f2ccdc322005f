"""Errors a user can cause.

Every error a user can cause (bad config, bad subject id, missing rig, bus down,
corrupt log, bad command-line value) is a :class:`UserError`.  The CLI prints
its message as one line on stderr and exits with status 2; it never shows a
traceback for these.
"""

from __future__ import annotations

EXIT_USER_ERROR = 2


class UserError(Exception):
    """An error the user can fix; the message is one line and says how."""


class ConfigError(UserError):
    """A configuration file is missing, unreadable or holds an invalid value."""

    def __init__(self, path: str, key: str, value: object, allowed: str) -> None:
        self.path = str(path)
        self.key = key
        self.value = value
        self.allowed = allowed
        shown = repr(value)
        if len(shown) > 60:
            shown = shown[:57] + "..."
        super().__init__(f"config error in {self.path}: key '{key}' = {shown}: {allowed}")


class RigError(UserError):
    """The rig or its bus cannot be used (missing DBC, bus down, unknown interface)."""


class LogError(UserError):
    """A session or trial log is missing or corrupt."""
