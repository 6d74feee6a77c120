"""Tiny builders of run folders and GT sequences, for tests of anything that
reads them (eval, viz, export). Not used at run time."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from egograph.eval.data import GTArrays, RunTracks
from egograph.io.sequence import SequenceWriter
from egograph.types import CameraIntrinsics, Frame, GroundTruthFrame, Instance, OrientedBox


def track(
    id: int,
    center: Sequence[float],
    *,
    mask_id: int | None = None,
    moving: bool = False,
    visible: bool = True,
    extent: Sequence[float] = (0.2, 0.2, 0.2),
    quat_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    confidence: float | None = None,
) -> dict[str, Any]:
    """One object entry of a ``tracks.jsonl`` line (run folder schema v1)."""
    d: dict[str, Any] = {
        "id": int(id),
        "center": [float(v) for v in center],
        "quat_wxyz": [float(v) for v in quat_wxyz],
        "extent": [float(v) for v in extent],
        "moving": bool(moving),
        "visible": bool(visible),
        "mask_id": None if mask_id is None else int(mask_id),
        "cov_center": None,
    }
    if confidence is not None:
        d["confidence"] = float(confidence)
    return d


def write_run(
    run_dir: str | Path,
    frames: Mapping[int, Sequence[dict]] | Sequence[Sequence[dict]],
    *,
    poses: Mapping[int, np.ndarray] | np.ndarray | None = None,
    fps: float = 30.0,
    sequence: str = "test",
    mode: str = "online",
) -> Path:
    """Write ``tracks.jsonl`` and ``scene.json`` for ``frames`` (frame index
    -> the objects in the map after it; a list means frames 0, 1, ...).
    ``poses`` (frame -> T_world_camera) default to the identity."""
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    items = sorted(frames.items()) if isinstance(frames, Mapping) else list(enumerate(frames))
    first_seen: dict[int, int] = {}
    with open(run / "tracks.jsonl", "w") as f:
        for t, objs in items:
            T = np.eye(4) if poses is None else np.asarray(poses[t], dtype=np.float64)
            for o in objs:
                first_seen.setdefault(o["id"], t)
            line = {
                "frame": int(t),
                "timestamp_ns": int(round(t * 1e9 / fps)),
                "T_world_camera": [float(v) for v in T.reshape(-1)],
                "objects": list(objs),
            }
            f.write(json.dumps(line) + "\n")
    last_t, last = items[-1]
    scene = {
        "schema_version": 1,
        "sequence": sequence,
        "mode": mode,
        "tracker": "egotrack3d",
        "num_frames": len(items),
        "objects": [
            {
                **{k: o[k] for k in ("id", "center", "quat_wxyz", "extent", "cov_center", "mask_id")},
                "num_points": 0,
                "first_seen": first_seen[o["id"]],
                "last_seen": last_t,
                "moving_intervals": [],
                "merges": [],
                "mask_id_counts": {} if o["mask_id"] is None else {str(o["mask_id"]): 1},
                "gt_id": o["mask_id"],
            }
            for o in last
        ],
        "camera_path": [[0.0, 0.0, 0.0] for _ in items],
    }
    (run / "scene.json").write_text(json.dumps(scene, indent=1) + "\n")
    return run


def write_gt_sequence(
    root: str | Path,
    ids: Sequence[int],
    centers: np.ndarray,
    visible_px: np.ndarray,
    *,
    extents: np.ndarray | None = None,
    poses: np.ndarray | None = None,
    gt_poses: np.ndarray | None = None,
    mask_id_map: Mapping[int, int] | None = None,
    fps: float = 30.0,
    size: int = 16,
) -> Path:
    """A sequence folder with ground truth only (blank 16x16 images):
    ``centers`` (N, G, 3) world box centres (NaN: no box that frame),
    ``visible_px`` (N, G) visible pixel counts, axis-aligned boxes of
    ``extents`` (G, 3) (default 0.2 m cubes); ``poses`` (N, 4, 4) the input
    camera poses (default: identity), ``gt_poses`` the clean ones."""
    centers = np.asarray(centers, dtype=np.float64)
    vis = np.asarray(visible_px, dtype=np.int64)
    N, G = vis.shape
    ext = np.full((G, 3), 0.2) if extents is None else np.asarray(extents, dtype=np.float64)
    intr = CameraIntrinsics(fx=10.0, fy=10.0, cx=size / 2 - 0.5, cy=size / 2 - 0.5, width=size, height=size)
    rgb = np.zeros((size, size, 3), dtype=np.uint8)
    with SequenceWriter(root, intr, name=Path(root).name, fps=fps, source="test") as w:
        for t in range(N):
            boxes = {
                int(ids[g]): OrientedBox(center=centers[t, g].copy(), rotation=np.eye(3), extent=ext[g].copy())
                for g in range(G)
                if np.all(np.isfinite(centers[t, g]))
            }
            gtf = GroundTruthFrame(
                index=t,
                timestamp_ns=int(round(t * 1e9 / fps)),
                boxes=boxes,
                visible={int(ids[g]): int(vis[t, g]) for g in range(G) if vis[t, g] > 0},
            )
            T = np.eye(4) if poses is None else poses[t]
            fr = Frame(index=t, timestamp_ns=gtf.timestamp_ns, rgb=rgb, T_world_camera=T, intrinsics=intr)
            w.write_frame(fr, gt=gtf, gt_pose=None if gt_poses is None else gt_poses[t])
        w.write_instances([Instance(id=int(i), name=f"obj{i}", category="thing") for i in ids])
    if mask_id_map is not None:
        (Path(root) / "gt" / "mask_id_map.json").write_text(json.dumps({str(k): int(v) for k, v in mask_id_map.items()}))
    return Path(root)


def run_tracks(
    frames: Sequence[Sequence[tuple]],
    frame_index: Sequence[int] | None = None,
    moving: Sequence[bool] | None = None,
) -> RunTracks:
    """A :class:`RunTracks` in memory: ``frames[p]`` lists
    ``(track id, centre, mask id, visible)`` per object (mask id ``-1``: none).
    ``moving`` gives the flag of every row (all False by default)."""
    rows = [o for f in frames for o in f]
    counts = [len(f) for f in frames]
    F, M = len(frames), len(rows)
    fr = np.arange(F) if frame_index is None else np.asarray(frame_index)
    return RunTracks(
        frames=fr.astype(np.int64),
        timestamps_ns=fr.astype(np.int64) * 33_333_333,
        T_world_camera=np.tile(np.eye(4), (F, 1, 1)),
        row_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        ids=np.array([o[0] for o in rows], dtype=np.int64),
        centers=np.array([o[1] for o in rows], dtype=np.float64).reshape(-1, 3),
        quat_wxyz=np.tile([1.0, 0.0, 0.0, 0.0], (M, 1)),
        extents=np.full((M, 3), 0.2),
        moving=np.zeros(M, bool) if moving is None else np.asarray(moving, dtype=bool),
        visible=np.array([o[3] for o in rows], dtype=bool),
        mask_ids=np.array([o[2] for o in rows], dtype=np.int64),
        confidence=np.ones(M),
    )


def gt_tables(centers: np.ndarray, visible: np.ndarray, ids: Sequence[int] | None = None) -> GTArrays:
    """A :class:`GTArrays` in memory: ``centers`` (N, G, 3), ``visible``
    (N, G) truthy = visible (100 px), 0.2 m axis-aligned boxes; ids 0..G-1
    by default, so that a mask id equals its GT column."""
    vis = np.asarray(visible)
    N, G = vis.shape
    return GTArrays(
        ids=np.arange(G, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64),
        centers=np.asarray(centers, dtype=np.float64),
        quat_wxyz=np.tile([1.0, 0.0, 0.0, 0.0], (N, G, 1)),
        extents=np.full((N, G, 3), 0.2),
        visible_px=(vis != 0).astype(np.int64) * 100,
    )
