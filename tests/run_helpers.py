"""Helpers of the tests that run the pipeline (checkpoint, resume, the reader thread, the front-end worker).

Import them into a test module with ``from run_helpers import ...``.
"""

from __future__ import annotations

import json
from pathlib import Path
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


def run_outputs(run: Path, skip: tuple[str, ...] = ("log.txt",)) -> dict[str, bytes]:
    """Every file of a run folder, byte for byte, but the files named in
    ``skip`` and the wall-clock figures of ``summary.json``."""
    out = {}
    for f in sorted(Path(run).rglob("*")):
        if not f.is_file() or f.name in skip:
            continue
        data = f.read_bytes()
        if f.name == "summary.json":
            s = json.loads(data)
            for k in ("wall_s", "fps", "timings_ms"):
                s.pop(k)
            s.get("backend", {}).pop("finalize_ms", None)
            data = json.dumps(s, sort_keys=True).encode()
        out[str(f.relative_to(run))] = data
    return out
