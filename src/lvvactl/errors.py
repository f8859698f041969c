"""The project's small exception tree.

`LvvaError` is the base; a `ConfigError` is bad input the user can fix (a parameter file, a
scenario, a record, a command-line value) and carries one line naming the file, key and reason;
a `FaultError` is a latched fault of a running node.
"""

from __future__ import annotations


class LvvaError(Exception):
    """Base of every error lvvactl raises on purpose."""


class ConfigError(LvvaError):
    """Bad input: the message names where (file, key or row) and why, on one line."""

    def __init__(self, where: str, reason: str) -> None:
        self.where = where
        self.reason = reason
        super().__init__(f"{where}: {reason}")

    def __reduce__(self) -> tuple:  # so an error raised in a worker process comes back whole
        return (type(self), (self.where, self.reason))


class FaultError(LvvaError):
    """A node latched a fault it cannot recover from by itself."""
