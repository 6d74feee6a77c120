"""Checkpoint / resume of ``egograph run`` (``--checkpoint-every N``, ``--resume``).

A checkpoint is the folder ``RUN/checkpoint/`` with two files:

- ``state.pkl``: a pickle of the Python state of the run between two input
  frames (the front end with its buffered frames, the tracker, the camera
  path, per-stage time sums, the skipped frames) plus the output writer's
  position (byte size and line count of ``tracks.jsonl``) and the journal's
  byte offset. Written atomically (temp file, fsync, ``os.replace``), so a
  kill at any moment leaves the previous checkpoint or the new one.
- ``backend.journal``: the GTSAM back end is *not* pickled (gtsam 4.3 pickles
  ``Values`` and ``NonlinearFactorGraph`` but not ``ISAM2`` nor
  ``IncrementalFixedLagSmoother``). Instead every :class:`FrameResult` the
  estimator was given is appended to this journal (a stream of pickles; of
  the track states only the visible ones, which is all an estimator reads;
  see :func:`journal_entry`). On resume a fresh estimator replays the journal up to the
  checkpoint's offset. Estimators are deterministic functions of the
  sequence of ``update`` calls, so the replayed solver (iSAM2's Bayes tree,
  the fixed-lag window, the fault bookkeeping) is the one the killed run had,
  bit for bit; replay costs the back end's share of the run so far.

Resources that are not state (the appearance embedder's ONNX session, the
point tracker) are pickled by reference (``persistent_id``) and re-bound to
freshly built ones on load.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import io
import logging
import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from egograph.errors import InputError
from egograph.observations import FrameResult
from egograph.output.writer import atomic_write_bytes

log = logging.getLogger("egograph.reliability")

CHECKPOINT_DIR = "checkpoint"
STATE_FILE = "state.pkl"
JOURNAL_FILE = "backend.journal"
CHECKPOINT_VERSION = 1


@dataclass
class RunProgress:
    """What the run loop carries from one input frame to the next (besides
    the front end, tracker and estimator)."""

    next_input: int = 0  # first input frame not yet read
    cameras: list[np.ndarray] = field(default_factory=list)  # T_world_camera of every written frame
    frames: list[int] = field(default_factory=list)  # the frame index of every written line
    sums: dict[str, float] = field(default_factory=dict)  # per-stage ms, summed
    skipped: list[tuple[int, str]] = field(default_factory=list)  # (frame, reason)
    backend_faults: list[tuple[int, str]] = field(default_factory=list)  # (frame, reason)


@dataclass
class Checkpoint:
    """The content of ``state.pkl``."""

    version: int
    fingerprint: str  # what the run was started with (sequence, frames, config)
    checkpoint_every: int
    progress: RunProgress
    frontend: Any
    tracker: Any
    tracks_bytes: int  # size of tracks.jsonl at the checkpoint
    tracks_lines: int
    journal_bytes: int  # offset in backend.journal
    journal_entries: int


def run_fingerprint(seq_root: Path, num_frames: int, config_toml: str, mode: str) -> str:
    """A digest of what determines a run's outputs: the sequence folder, the
    number of frames processed, the mode and the full config."""
    h = hashlib.sha256()
    for part in (str(Path(seq_root).resolve()), str(int(num_frames)), mode, config_toml):
        h.update(part.encode("utf-8"))
        h.update(b"\0")
    return h.hexdigest()


def checkpoint_dir(out: str | Path) -> Path:
    return Path(out) / CHECKPOINT_DIR


def has_checkpoint(out: str | Path) -> bool:
    return (checkpoint_dir(out) / STATE_FILE).is_file()


# --------------------------------------------------------------------------- pickling


class _Resources:
    """Objects pickled by reference: ``name -> object``."""

    def __init__(self, named: dict[str, Any]):
        self.named = {k: v for k, v in named.items() if v is not None}
        self.by_id = {id(v): k for k, v in self.named.items()}


def _resources_of(frontend) -> dict[str, Any]:
    motion = getattr(frontend, "motion", None)
    return {
        "embedder": getattr(frontend, "embedder", None),
        "point_tracker": getattr(motion, "tracker", None) if motion is not None else None,
    }


def _dumps(obj: Any, resources: _Resources) -> bytes:
    buf = io.BytesIO()

    class _Pickler(pickle.Pickler):
        def persistent_id(self, o):  # noqa: D401 - pickle hook
            name = resources.by_id.get(id(o))
            return None if name is None else ("resource", name)

    _Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    return buf.getvalue()


def _loads(data: bytes, resources: _Resources, path: Path) -> Any:
    class _Unpickler(pickle.Unpickler):
        def persistent_load(self, pid):  # noqa: D401 - pickle hook
            kind, name = pid
            if kind != "resource" or name not in resources.named:
                raise InputError(f"checkpoint refers to a resource {name!r} this run does not have", path)
            return resources.named[name]

    return _Unpickler(io.BytesIO(data)).load()


# --------------------------------------------------------------------------- journal


def journal_entry(result: FrameResult) -> FrameResult:
    """What the journal keeps of a result: everything an estimator reads --
    frame, timestamp, camera pose, observations, merges and the states of the
    tracks visible in the frame (the layer takes their boxes as shapes) -- as
    a deep copy taken before the caller mutates the result. Invisible tracks
    (the rest of the map) and timings are left out."""
    return copy.deepcopy(dataclasses.replace(
        result, tracks=[s for s in result.tracks if s.visible], timings_ms={}
    ))


class EstimatorJournal:
    """Append-only journal of the back end's inputs (``backend.journal``)."""

    def __init__(self, path: str | Path, truncate_to: int | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if truncate_to is None:
            self._f = open(self.path, "wb")
        else:
            size = self.path.stat().st_size if self.path.is_file() else -1
            if size < truncate_to:
                raise InputError(
                    f"backend journal has {max(size, 0)} bytes, the checkpoint needs {truncate_to} "
                    "(checkpoint folder damaged; rerun without --resume)",
                    self.path,
                )
            os.truncate(self.path, truncate_to)
            self._f = open(self.path, "ab")
        self.entries = 0

    def record(self, result: FrameResult) -> None:
        pickle.dump(journal_entry(result), self._f, protocol=pickle.HIGHEST_PROTOCOL)
        self.entries += 1

    def sync(self) -> int:
        """Flush to disk; the byte offset a checkpoint stores."""
        self._f.flush()
        os.fsync(self._f.fileno())
        return self._f.tell()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def replay_journal(path: str | Path, upto_bytes: int, update: Callable[[FrameResult], None]) -> int:
    """Feed every journaled result before byte ``upto_bytes`` to ``update``
    (in order); returns the number replayed."""
    path = Path(path)
    n = 0
    with open(path, "rb") as f:
        while f.tell() < upto_bytes:
            try:
                entry = pickle.load(f)
            except (pickle.UnpicklingError, EOFError, ValueError) as e:
                raise InputError(f"backend journal is corrupt at byte {f.tell()} ({e}); rerun without --resume", path) from None
            update(entry)
            n += 1
    return n


# --------------------------------------------------------------------------- save / load


def save_checkpoint(
    out: str | Path,
    *,
    fingerprint: str,
    checkpoint_every: int,
    progress: RunProgress,
    frontend,
    tracker,
    tracks_path: Path,
    tracks_lines: int,
    journal: EstimatorJournal | None,
) -> Path:
    """Write ``RUN/checkpoint/state.pkl`` atomically. Call between two input
    frames, after the writer flushed its last line."""
    tracks_bytes = tracks_path.stat().st_size if tracks_path.is_file() else 0
    with open(tracks_path, "rb+") as f:  # the lines the checkpoint counts are on disk
        os.fsync(f.fileno())
    jb = journal.sync() if journal is not None else 0
    ck = Checkpoint(
        version=CHECKPOINT_VERSION,
        fingerprint=fingerprint,
        checkpoint_every=int(checkpoint_every),
        progress=progress,
        frontend=frontend,
        tracker=tracker,
        tracks_bytes=int(tracks_bytes),
        tracks_lines=int(tracks_lines),
        journal_bytes=int(jb),
        journal_entries=int(journal.entries if journal is not None else 0),
    )
    path = checkpoint_dir(out) / STATE_FILE
    atomic_write_bytes(path, _dumps(ck, _Resources(_resources_of(frontend))))
    log.info("checkpoint at input frame %d (%d lines in tracks.jsonl)", progress.next_input, tracks_lines)
    return path


def load_checkpoint(out: str | Path, fingerprint: str, fresh_frontend) -> Checkpoint:
    """Read ``RUN/checkpoint/state.pkl``; its front end is re-bound to
    ``fresh_frontend``'s embedder and point tracker. Raises
    :class:`InputError` when it is unreadable or was written for another
    sequence, frame count, mode or config."""
    path = checkpoint_dir(out) / STATE_FILE
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(f"cannot read checkpoint ({e})", path) from None
    try:
        ck = _loads(data, _Resources(_resources_of(fresh_frontend)), path)
    except InputError:
        raise
    except Exception as e:  # a damaged or foreign pickle: any unpickling error
        raise InputError(f"checkpoint is unreadable ({type(e).__name__}: {e}); rerun without --resume", path) from None
    if not isinstance(ck, Checkpoint) or ck.version != CHECKPOINT_VERSION:
        raise InputError("not an egograph checkpoint of this version; rerun without --resume", path)
    if ck.fingerprint != fingerprint:
        raise InputError(
            "checkpoint was written for another sequence, frame count, mode or config; "
            "resume with the same arguments or rerun without --resume",
            path,
        )
    return ck


def restore_tracks_file(tracks_path: Path, size: int, lines: int) -> None:
    """Cut ``tracks.jsonl`` back to the checkpoint's position."""
    have = tracks_path.stat().st_size if tracks_path.is_file() else -1
    if have < size:
        raise InputError(
            f"tracks.jsonl has {max(have, 0)} bytes but the checkpoint was taken at {size}; "
            "rerun without --resume",
            tracks_path,
        )
    os.truncate(tracks_path, size)
    with open(tracks_path, "rb") as f:
        n = sum(1 for _ in f)
    if n != lines:
        raise InputError(f"tracks.jsonl has {n} lines at the checkpoint, expected {lines}", tracks_path)


def remove_checkpoint(out: str | Path) -> None:
    """Delete ``RUN/checkpoint`` (a run that finished needs none)."""
    d = checkpoint_dir(out)
    for name in (STATE_FILE, JOURNAL_FILE):
        (d / name).unlink(missing_ok=True)
    for p in d.glob(".*.tmp"):
        p.unlink(missing_ok=True)
    try:
        d.rmdir()
    except OSError:
        pass


__all__ = [
    "RunProgress",
    "Checkpoint",
    "EstimatorJournal",
    "run_fingerprint",
    "has_checkpoint",
    "save_checkpoint",
    "load_checkpoint",
    "replay_journal",
    "restore_tracks_file",
    "remove_checkpoint",
    "journal_entry",
]
