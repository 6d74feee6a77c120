"""Run outputs: the run folder writer (``writer``), its schema (``schema``),
readers (``readers``), ``objects/*.ply`` (``ply``), ``log.txt`` (``run_log``)
and exports (``export``). The schema is ``docs/outputs.md``."""

from egograph.output.writer import (
    SCHEMA_VERSION,
    RunWriter,
    read_scene,
    read_summary,
    read_tracks,
)

__all__ = ["SCHEMA_VERSION", "RunWriter", "read_scene", "read_summary", "read_tracks"]
