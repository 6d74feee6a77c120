"""Tolerant readers of a run folder (``docs/outputs.md``, schema version 1).

- :func:`read_tracks` streams ``tracks.jsonl``; a run killed mid-write leaves
  at most one truncated last line, which it skips with a warning.
- :func:`check_run_complete` refuses a folder that still holds ``INCOMPLETE``
  (``eval``, ``export`` and ``viz`` call it).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Iterator

import numpy as np

from egograph.errors import InputError
from egograph.output.folders import INCOMPLETE
from egograph.output.schema import METRICS, OBJECTS, SCENE, SCHEMA_VERSION, SUMMARY, TRACKS
from egograph.types import OrientedBox

log = logging.getLogger("egograph.output")


def _run_file(run: str | Path, name: str) -> Path:
    run = Path(run)
    return run if run.is_file() else run / name


def check_run_complete(run: str | Path) -> None:
    """An :class:`InputError` when ``run`` is an unfinished run folder (it
    holds ``INCOMPLETE``: still running, interrupted, or failed), so that
    ``eval``, ``export`` and ``viz`` never mix the files of two attempts."""
    run = Path(run)
    folder = run.parent if run.is_file() else run
    if (folder / INCOMPLETE).exists():
        raise InputError(
            "the run has not finished (it holds INCOMPLETE: still running, interrupted or failed); "
            "continue it with `egograph run ... --resume` or redo it with `--overwrite`",
            folder,
        )


def read_tracks(run: str | Path) -> Iterator[dict]:
    """The lines of ``RUN/tracks.jsonl`` (``run`` may also be the file itself),
    streamed. A truncated or corrupt *last* line (a killed run) is skipped
    with a warning; a corrupt line elsewhere is an :class:`InputError` that
    names the file and frame."""
    path = _run_file(run, TRACKS)
    if not path.is_file():
        raise InputError("file is missing (not a run folder?)", path)
    with open(path, "rb") as f:
        prev: bytes | None = None
        lineno = 0
        frame = -1  # the last frame read, to name the frame of a corrupt line
        for raw in f:
            if not raw.strip():
                lineno += 1
                continue
            if prev is not None:
                d = _parse_line(prev, path, lineno, frame + 1, last=False)
                frame = int(d["frame"])
                yield d
            lineno += 1
            prev = raw
        if prev is None:
            return
        if prev.endswith(b"\n"):
            yield _parse_line(prev, path, lineno, frame + 1, last=False)
            return
        try:
            d = _parse_line(prev, path, lineno, frame + 1, last=True)
        except _Partial:
            log.warning("%s: line %d is truncated (run interrupted?); ignored", path, lineno)
            return
        yield d


class _Partial(Exception):
    pass


def _parse_line(raw: bytes, path: Path, lineno: int, frame: int, last: bool) -> dict:
    try:
        d = json.loads(raw)
        if not isinstance(d, dict) or "frame" not in d or "objects" not in d:
            raise ValueError("not a tracks line (needs 'frame' and 'objects')")
        return d
    except (ValueError, UnicodeDecodeError) as e:
        if last:
            raise _Partial() from None
        raise InputError(f"line {lineno}: not a valid tracks line ({e})", path, frame) from None


def read_scene(run: str | Path) -> dict:
    """``RUN/scene.json`` (``run`` may also be the file), with its schema checked."""
    path = _run_file(run, SCENE)
    if not path.is_file():
        raise InputError("file is missing (did the run finish?)", path)
    try:
        scene = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise InputError(f"not valid JSON ({e})", path) from None
    if not isinstance(scene, dict) or "objects" not in scene:
        raise InputError("not a scene file (no 'objects')", path)
    v = scene.get("schema_version")
    if v != SCHEMA_VERSION:
        raise InputError(f"schema_version is {v!r}, this egograph reads {SCHEMA_VERSION}", path)
    for k, o in enumerate(scene["objects"]):
        for key in ("id", "center", "quat_wxyz", "extent"):
            if key not in o:
                raise InputError(f"object {k} has no {key!r}", path)
    return scene


def _read_optional_json(run: str | Path, name: str) -> dict | None:
    path = _run_file(run, name)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except ValueError as e:
        raise InputError(f"not valid JSON ({e})", path) from None


def read_summary(run: str | Path) -> dict | None:
    """``RUN/summary.json``, or ``None`` when the run has none."""
    return _read_optional_json(run, SUMMARY)


def read_metrics(run: str | Path) -> dict | None:
    """``RUN/metrics.json`` (written by ``egograph eval``), or ``None``."""
    return _read_optional_json(run, METRICS)


def read_object_points(run: str | Path, track_id: int) -> np.ndarray:
    """(N, 3) points of ``RUN/objects/<id>.ply`` (empty when not written)."""
    import open3d as o3d

    p = Path(run) / OBJECTS / f"{int(track_id)}.ply"
    if not p.is_file():
        return np.zeros((0, 3))
    pc = o3d.io.read_point_cloud(str(p))
    return np.asarray(pc.points, dtype=np.float64)


def scene_boxes(scene_or_line: dict) -> dict[int, OrientedBox]:
    """``{id: OrientedBox}`` of a scene or a tracks line (vectorised quaternion conversion)."""
    from egograph.geometry import quat_wxyz_to_matrix

    objs = scene_or_line.get("objects", [])
    if not objs:
        return {}
    C = np.array([o["center"] for o in objs], dtype=np.float64)
    Q = np.array([o["quat_wxyz"] for o in objs], dtype=np.float64)
    E = np.array([o["extent"] for o in objs], dtype=np.float64)
    R = quat_wxyz_to_matrix(Q / np.linalg.norm(Q, axis=1, keepdims=True)).reshape(-1, 3, 3)
    return {int(o["id"]): OrientedBox(center=C[k], rotation=R[k], extent=E[k]) for k, o in enumerate(objs)}
