"""Helpers of the checkpoint and resume tests (``tests/test_reliability_*.py``).

Import them into a test module with ``from run_helpers import ...``.
"""

from __future__ import annotations

from typing import Callable

import pytest


def crash_after_line(monkeypatch, line: int, run: Callable[[], object]) -> None:
    """Call ``run()`` with the run writer raising ``KeyboardInterrupt`` right
    after it wrote tracks line ``line`` (a run interrupted there, its
    checkpoints left behind); fails unless the run was interrupted."""
    from egograph.output import writer

    orig = writer.RunWriter.write_frame

    def crash(self, result):
        orig(self, result)
        if self.frames_written == line:
            raise KeyboardInterrupt("simulated crash")

    monkeypatch.setattr(writer.RunWriter, "write_frame", crash)
    with pytest.raises(KeyboardInterrupt):
        run()
    monkeypatch.setattr(writer.RunWriter, "write_frame", orig)
