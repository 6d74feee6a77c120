"""Run outputs: the run folder writer and readers (``writer``) and exports
(``export``). The schema is ``docs/outputs.md``."""

from egograph.output.writer import (
    SCHEMA_VERSION,
    RunWriter,
    read_scene,
    read_summary,
    read_tracks,
)

__all__ = ["SCHEMA_VERSION", "RunWriter", "read_scene", "read_summary", "read_tracks"]
