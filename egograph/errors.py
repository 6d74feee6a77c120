"""Errors that egograph reports to users.

Every error about input data names the file and, where it applies, the frame,
so that ``egograph`` can print one clear line instead of a traceback.
"""

from __future__ import annotations

from pathlib import Path


class EgographError(Exception):
    """Base class of the errors the command line turns into a one-line message."""


class InputError(EgographError):
    """Bad input data: the message names the file and the frame."""

    def __init__(self, message: str, path: str | Path | None = None, frame: int | None = None):
        self.path = None if path is None else Path(path)
        self.frame = frame
        self.reason = message
        where = []
        if path is not None:
            where.append(str(path))
        if frame is not None:
            where.append(f"frame {frame}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class ConfigError(EgographError):
    """A configuration file or option is invalid."""
