"""Reliability of long runs: bad-input policy, checkpoint/resume (``docs/reliability.md``)."""

from egograph.reliability.checkpoint import (
    EstimatorJournal,
    RunProgress,
    has_checkpoint,
    load_checkpoint,
    remove_checkpoint,
    replay_journal,
    run_fingerprint,
    save_checkpoint,
)
from egograph.reliability.frames import pose_jumps, preflight, read_frame

__all__ = [
    "EstimatorJournal",
    "RunProgress",
    "has_checkpoint",
    "load_checkpoint",
    "remove_checkpoint",
    "replay_journal",
    "run_fingerprint",
    "save_checkpoint",
    "pose_jumps",
    "preflight",
    "read_frame",
]
