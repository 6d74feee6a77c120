"""``log.txt`` of a run folder: the ``egograph`` logger's INFO records while
the run is open, with a failed write remembered so the run can fail naming
the file (``docs/outputs.md``).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from egograph.output.atomic import OutputError


class _Forward(logging.Handler):
    """Passes records on to the root logger's handlers (the console)."""

    def emit(self, record: logging.LogRecord) -> None:
        logging.getLogger().handle(record)


class _CheckedFileHandler(logging.FileHandler):
    """A FileHandler that remembers a failed write (logging itself only
    prints it to stderr and goes on) so the run can fail naming ``log.txt``."""

    error: OSError | None = None

    def emit(self, record: logging.LogRecord) -> None:
        if self.error is None:  # after a failed write the file is not written on
            super().emit(record)

    def handleError(self, record: logging.LogRecord) -> None:
        import sys

        e = sys.exc_info()[1]
        if isinstance(e, OSError):
            self.error = self.error or e
        else:
            super().handleError(record)


class RunLog:
    """``log.txt``: INFO and above of the ``egograph`` logger while the run is
    open, without making the console chattier than it was (records below the
    previous level are not forwarded to the root handlers)."""

    def __init__(self, path: Path, append: bool):
        self.path = path
        self.logger = logging.getLogger("egograph")
        self.prev_level = self.logger.level
        self.prev_propagate = self.logger.propagate
        effective = self.logger.getEffectiveLevel()
        try:
            self.file = _CheckedFileHandler(path, mode="a" if append else "w", encoding="utf-8")
        except OSError as e:
            raise OutputError(path, e) from None
        self.file.setLevel(logging.INFO)
        self.file.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        self.forward: logging.Handler | None = None
        self.logger.addHandler(self.file)
        if effective > logging.INFO:
            self.logger.setLevel(logging.INFO)
            if self.prev_propagate:
                self.forward = _Forward(level=effective)
                self.logger.addHandler(self.forward)
                self.logger.propagate = False

    def check(self) -> None:
        """Flush and fsync ``log.txt``; :class:`OutputError` if any write failed."""
        if self.file.error is None and self.file.stream is not None:
            try:
                self.file.stream.flush()
                os.fsync(self.file.stream.fileno())
            except OSError as e:
                self.file.error = e
        if self.file.error is not None:
            raise OutputError(self.path, self.file.error)

    def close(self) -> None:
        self.logger.removeHandler(self.file)
        try:
            self.file.close()
        except OSError:
            pass  # a failed write was recorded by check(); closing must not hide the run's own error
        if self.forward is not None:
            self.logger.removeHandler(self.forward)
        self.logger.setLevel(self.prev_level)
        self.logger.propagate = self.prev_propagate
