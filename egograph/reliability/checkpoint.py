"""Checkpoint / resume of ``egograph run`` (``--checkpoint-every N``, ``--resume``).

A checkpoint is the folder ``RUN/checkpoint/`` with two files, both data
only (:mod:`egograph.reliability.state`: a JSON tree plus an ``.npz`` read
with ``allow_pickle=False``; nothing in them can choose code to run):

- ``state.ckpt``: the Python state of the run between two input frames (the
  front end with its buffered frames, the tracker with its tracks, the camera
  path, per-stage time sums, the skipped frames) plus the output writer's
  position (byte size and line count of ``tracks.jsonl``) and the journal's
  byte offset. Its first line is a JSON header (format name, version, size
  and sha256 of the payload that follows), checked before the payload is
  decoded; the decoded state is then checked too (types, shapes). Written
  atomically (temp file, fsync, ``os.replace``), so a kill at any moment
  leaves the previous checkpoint or the new one.
- ``backend.journal``: the GTSAM back end is not serialised (gtsam has no
  data form of ``ISAM2`` nor ``IncrementalFixedLagSmoother``). Instead every
  :class:`FrameResult` the estimator was given is appended to this journal
  (records of a magic, a length, a sha256 and a blob; of the track states
  only the visible ones, which is all an estimator reads; see
  :func:`journal_entry`). On resume a fresh estimator replays the journal up
  to the checkpoint's offset. Estimators are deterministic functions of the
  sequence of ``update`` calls, so the replayed solver (iSAM2's Bayes tree,
  the fixed-lag window, the fault bookkeeping) is the one the killed run had,
  bit for bit; replay costs the back end's share of the run so far.

Resources that are not state (the appearance embedder's ONNX session, the
point tracker, the readers of the sequence's files, the config) are stored by
name and re-bound to freshly built ones on load. A ``state.pkl`` of an older egograph
is refused (never unpickled): rerun without ``--resume``.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import logging
import os
import struct
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np

from egograph.errors import InputError
from egograph.observations import FrameResult
from egograph.output.writer import atomic_write_bytes
from egograph.reliability.state import Codec, Malformed

log = logging.getLogger("egograph.reliability")

CHECKPOINT_DIR = "checkpoint"
STATE_FILE = "state.ckpt"
LEGACY_STATE_FILE = "state.pkl"  # egograph <= checkpoint version 1 (pickle): refused
JOURNAL_FILE = "backend.journal"
CHECKPOINT_FORMAT = "egograph-checkpoint"
CHECKPOINT_VERSION = 2
JOURNAL_MAGIC = b"EGJ2"
_RECORD = struct.Struct("<4sQ32s")  # magic, payload length, sha256 of the payload
_MAX_HEADER = 4096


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
    """The content of ``state.ckpt``."""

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
    """A checkpoint to resume from (or an old pickled one, which
    :func:`load_checkpoint` refuses with a message)."""
    d = checkpoint_dir(out)
    return (d / STATE_FILE).is_file() or (d / LEGACY_STATE_FILE).is_file()


# --------------------------------------------------------------------------- the data-only codec


def data_codec(extra: tuple[type, ...] = ()) -> Codec:
    """:func:`codec`'s classes plus ``extra`` (plain-data classes of a caller,
    e.g. a benchmark's cache record): files written with it are read back as
    data only, never unpickled."""
    base = codec()
    return Codec([*base.by_name.values(), *extra], caches={c: tuple(v) for c, v in base.caches.items()})


@lru_cache(maxsize=1)
def codec() -> Codec:
    """The classes a checkpoint may hold: the state of the front ends,
    trackers and the back end's inputs -- plain data, each listed here."""
    from egograph import config as c
    from egograph import observations as o
    from egograph import types as ty
    from egograph.frontend.frontend import FrontEnd
    from egograph.frontend.motion import MotionDetector, MotionScore, _Rec
    from egograph.sparse import anchoring, frontend as sf, lifting as sl, segment, tracker as st
    from egograph.sparse.config import SparseConfig
    from egograph.tracking.chamfer import SampledCloud
    from egograph.tracking.frameset import FrameSet
    from egograph.tracking.osnom import OsnomTrack, OsnomTracker
    from egograph.tracking.track import Track
    from egograph.tracking.tracker import Tracker

    configs = [getattr(c, f.type, None) if isinstance(f.type, str) else f.type for f in dataclasses.fields(c.Config)]
    configs = [k for k in configs if isinstance(k, type) and dataclasses.is_dataclass(k)]
    classes = [
        RunProgress, Checkpoint,
        c.Config, *configs, SparseConfig,
        ty.CameraIntrinsics, ty.Frame, ty.OrientedBox,
        o.Detection, o.Observation, o.TrackState, o.FrameResult, o.Merge, o.ObjectEstimate,
        FrontEnd, MotionDetector, MotionScore, _Rec,
        Tracker, Track, FrameSet, SampledCloud, OsnomTracker, OsnomTrack,
        sf.SparseFrontEnd, sf.SparseDetection, st.SparseTracker, st.SparseTrack,
        sl.GeometricBoxLifter, sl.LiftedBox, segment.SequenceMaskSegmenter, segment.Prompts,
        anchoring.DynamicMaskAssociator, anchoring.LKMaskPropagator, anchoring.AnchorBox, anchoring.Anchor,
    ]
    return Codec(classes, caches={SampledCloud: ("_tree",)})


def _resources_of(frontend) -> dict[str, Any]:
    """The front end's parts that are not state, built fresh on resume: the
    embedder, the point tracker, what reads the sequence's files, and the
    config with its sections (the fingerprint proves the fresh one equal to
    the one the checkpoint was written with, so a checkpoint cannot change
    a threshold or a path)."""
    from egograph.sparse.anchoring import LKMaskPropagator

    motion = getattr(frontend, "motion", None)
    propagator = getattr(getattr(frontend, "associator", None), "propagator", None)
    named = {
        "embedder": getattr(frontend, "embedder", None),
        "point_tracker": getattr(motion, "tracker", None) if motion is not None else None,
        "segmenter": getattr(frontend, "segmenter", None),
        "lifter": getattr(frontend, "lifter", None),
        "hands_mps": getattr(frontend, "hands_mps", None),
        "propagator": None if type(propagator) is LKMaskPropagator else propagator,
        "sparse_config": getattr(frontend, "sc", None),
    }
    cfg = getattr(frontend, "cfg", None)
    if dataclasses.is_dataclass(cfg):
        named["config"] = cfg
        for f in dataclasses.fields(cfg):
            section = getattr(cfg, f.name)
            if dataclasses.is_dataclass(section):
                named[f"config.{f.name}"] = section
    return named


def _sha(data: bytes) -> bytes:
    return hashlib.sha256(data).digest()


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
    """Append-only journal of the back end's inputs (``backend.journal``):
    one record per result, ``magic | length | sha256 | blob``."""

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
        blob = codec().encode(journal_entry(result))
        self._f.write(_RECORD.pack(JOURNAL_MAGIC, len(blob), _sha(blob)) + blob)
        self.entries += 1

    def sync(self) -> int:
        """Flush to disk; the byte offset a checkpoint stores."""
        self._f.flush()
        os.fsync(self._f.fileno())
        return self._f.tell()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def _records(path: Path, upto_bytes: int):
    """``(offset, blob)`` of every journal record before ``upto_bytes``, each
    framed and checksummed as written (else :class:`InputError`)."""
    with open(path, "rb") as f:
        while (at := f.tell()) < upto_bytes:
            head = f.read(_RECORD.size)
            if len(head) < _RECORD.size:
                raise _corrupt(path, at, "truncated record")
            magic, size, digest = _RECORD.unpack(head)
            if magic != JOURNAL_MAGIC:
                raise _corrupt(path, at, "not an egograph journal record: the checkpoint format changed or the file is damaged")
            if size > upto_bytes - at - _RECORD.size:
                raise _corrupt(path, at, f"record of {size} bytes runs past the checkpoint's offset")
            blob = f.read(size)
            if len(blob) != size or _sha(blob) != digest:
                raise _corrupt(path, at, "checksum mismatch")
            yield at, blob


def _corrupt(path: Path, at: int, why: str) -> InputError:
    return InputError(f"backend journal is corrupt at byte {at} ({why}); rerun without --resume", path)


def check_journal(path: str | Path, upto_bytes: int) -> int:
    """The number of intact records before ``upto_bytes`` (checksums only;
    raises :class:`InputError` at the first damaged one)."""
    return sum(1 for _ in _records(Path(path), upto_bytes))


def replay_journal(path: str | Path, upto_bytes: int, update: Callable[[FrameResult], None]) -> int:
    """Feed every journaled result before byte ``upto_bytes`` to ``update``
    (in order); returns the number replayed. Each record's checksum and type
    are checked before it is used."""
    path = Path(path)
    n = 0
    for at, blob in _records(path, upto_bytes):
        try:
            entry = codec().decode(blob)
        except Malformed as e:
            raise _corrupt(path, at, str(e)) from None
        if not isinstance(entry, FrameResult):
            raise _corrupt(path, at, f"a record holds a {type(entry).__name__}, not a FrameResult")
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
    """Write ``RUN/checkpoint/state.ckpt`` atomically. Call between two input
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
    atomic_write_bytes(path, encode_state(ck, _resources_of(frontend)))
    log.info("checkpoint at input frame %d (%d lines in tracks.jsonl)", progress.next_input, tracks_lines)
    return path


def encode_state(ck: Checkpoint, resources: dict[str, Any]) -> bytes:
    """The bytes of ``state.ckpt``: a JSON header line, then the payload."""
    payload = codec().encode(ck, resources)
    header = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "payload_bytes": len(payload),
        "sha256": hashlib.sha256(payload).hexdigest(),
    }
    return json.dumps(header, sort_keys=True).encode("ascii") + b"\n" + payload


def decode_state(data: bytes, path: Path, resources: dict[str, Any]) -> Checkpoint:
    """Check the header, the checksum, then decode and check the state."""
    def refuse(why: str):
        return InputError(f"checkpoint is unreadable ({why}); rerun without --resume", path)

    if data.startswith(b"\x80"):  # a pickle (protocol >= 2)
        raise _format_changed(path)
    nl = data.find(b"\n", 0, _MAX_HEADER)
    try:
        header = json.loads(data[:nl].decode("ascii")) if nl > 0 else None
    except (UnicodeDecodeError, ValueError):
        header = None
    if not isinstance(header, dict) or header.get("format") != CHECKPOINT_FORMAT:
        raise refuse("no egograph checkpoint header")
    if header.get("version") != CHECKPOINT_VERSION:
        raise InputError(
            f"checkpoint format version {header.get('version')!r}, this egograph reads version "
            f"{CHECKPOINT_VERSION}; rerun without --resume", path,
        )
    payload = data[nl + 1:]
    if header.get("payload_bytes") != len(payload):
        raise refuse(f"payload has {len(payload)} bytes, the header says {header.get('payload_bytes')!r}")
    if header.get("sha256") != hashlib.sha256(payload).hexdigest():
        raise refuse("checksum mismatch: the file was damaged or edited")
    try:
        ck = codec().decode(payload, resources)
    except Malformed as e:
        raise refuse(str(e)) from None
    why = check_state(ck)
    if why is not None:
        raise refuse(why)
    return ck


def check_state(ck: Any) -> str | None:
    """What is wrong with a decoded checkpoint (``None``: nothing found):
    the types of its parts and the shapes of the run's progress."""
    from egograph.frontend.frontend import FrontEnd
    from egograph.sparse.frontend import SparseFrontEnd
    from egograph.sparse.tracker import SparseTracker
    from egograph.tracking.osnom import OsnomTracker
    from egograph.tracking.tracker import Tracker

    if not isinstance(ck, Checkpoint):
        return f"holds a {type(ck).__name__}, not a Checkpoint"
    counts = ("version", "checkpoint_every", "tracks_bytes", "tracks_lines", "journal_bytes", "journal_entries")
    for name in counts:
        v = getattr(ck, name)
        if type(v) is not int or v < 0:
            return f"{name} = {v!r} is not a count"
    if ck.version != CHECKPOINT_VERSION or ck.checkpoint_every < 1 or type(ck.fingerprint) is not str:
        return "bad version, checkpoint_every or fingerprint"
    if not isinstance(ck.frontend, (FrontEnd, SparseFrontEnd)):
        return f"frontend is a {type(ck.frontend).__name__}"
    if not isinstance(ck.tracker, (Tracker, OsnomTracker, SparseTracker)):
        return f"tracker is a {type(ck.tracker).__name__}"
    p = ck.progress
    if not isinstance(p, RunProgress) or type(p.next_input) is not int or p.next_input < 0:
        return "progress is not a RunProgress"
    if not (isinstance(p.cameras, list) and isinstance(p.frames, list) and len(p.cameras) == len(p.frames)):
        return "progress.cameras and progress.frames differ in length"
    if len(p.frames) != ck.tracks_lines:
        return f"{len(p.frames)} frames written, but {ck.tracks_lines} lines in tracks.jsonl"
    for T in p.cameras:
        if not (isinstance(T, np.ndarray) and T.shape == (4, 4) and T.dtype.kind == "f" and np.isfinite(T).all()):
            return f"a camera pose of shape {np.shape(T)} (expected a finite 4x4 matrix)"
    if not all(type(i) is int for i in p.frames) or not isinstance(p.sums, dict):
        return "progress.frames or progress.sums has the wrong type"
    for name in ("skipped", "backend_faults"):
        items = getattr(p, name)
        if not isinstance(items, list) or not all(
            isinstance(t, tuple) and len(t) == 2 and type(t[0]) is int and type(t[1]) is str for t in items
        ):
            return f"progress.{name} is not a list of (frame, reason)"
    return None


def _format_changed(path: Path) -> InputError:
    return InputError(
        "the checkpoint format changed: this is a pickled checkpoint of an older egograph, which is "
        "never loaded (a pickle can run code); rerun without --resume", path,
    )


def load_checkpoint(out: str | Path, fingerprint: str, fresh_frontend) -> Checkpoint:
    """Read ``RUN/checkpoint/state.ckpt``; its front end is re-bound to
    ``fresh_frontend``'s embedder, point tracker and file readers. Raises
    :class:`InputError` when it is unreadable, fails its checks, is an old
    pickled ``state.pkl``, or was written for another sequence, frame count,
    mode or config."""
    d = checkpoint_dir(out)
    path = d / STATE_FILE
    if not path.is_file() and (d / LEGACY_STATE_FILE).is_file():
        raise _format_changed(d / LEGACY_STATE_FILE)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(f"cannot read checkpoint ({e})", path) from None
    ck = decode_state(data, path, _resources_of(fresh_frontend))
    if ck.fingerprint != fingerprint:
        raise InputError(
            "checkpoint was written for another sequence, frame count, mode or config; "
            "resume with the same arguments or rerun without --resume",
            path,
        )
    journal = d / JOURNAL_FILE
    if ck.journal_bytes:  # checked before anything is truncated
        size = journal.stat().st_size if journal.is_file() else 0
        if size < ck.journal_bytes:
            raise InputError(
                f"backend journal has {size} bytes, the checkpoint needs {ck.journal_bytes} "
                "(checkpoint folder damaged; rerun without --resume)", journal,
            )
        n = check_journal(journal, ck.journal_bytes)
        if n != ck.journal_entries:
            raise InputError(f"backend journal has {n} records, the checkpoint counts {ck.journal_entries}; "
                             "rerun without --resume", journal)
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
    for name in (STATE_FILE, LEGACY_STATE_FILE, JOURNAL_FILE):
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
    "encode_state",
    "decode_state",
    "check_state",
    "replay_journal",
    "check_journal",
    "restore_tracks_file",
    "remove_checkpoint",
    "journal_entry",
]
