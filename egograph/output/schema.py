"""The run folder's schema (``docs/outputs.md``, version 1): its file names
and the JSON of a ``tracks.jsonl`` line and of a ``scene.json`` object.

Floats are rounded to a fixed number of decimals per quantity (see
``DECIMALS``) and written with Python's shortest round-trip repr, so equal
inputs give byte-identical files and lines stay compact.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from egograph.geometry import matrix_to_quat_wxyz
from egograph.io.ground_truth import gt_id_of_mask
from egograph.observations import FrameResult, TrackState, TrackSummary
from egograph.output.atomic import dumps

SCHEMA_VERSION = 1

#: Decimals kept per quantity: 1 um for positions and sizes, ~1e-7 rad for
#: rotations, 1e-12 m^2 for covariances (sub-micrometre standard deviations).
DECIMALS = {"position": 6, "quat": 7, "pose": 9, "cov": 12, "score": 6}

TRACKS = "tracks.jsonl"
SCENE = "scene.json"
SUMMARY = "summary.json"
METRICS = "metrics.json"
CONFIG = "config.toml"
LOG = "log.txt"
OBJECTS = "objects"


# --------------------------------------------------------------------------- formatting


def _r(a: Any, decimals: int) -> Any:
    """``a`` rounded to ``decimals`` as nested Python lists (vectorised); -0.0
    becomes 0.0 and non-finite values become ``None`` (JSON has no NaN)."""
    arr = np.round(np.asarray(a, dtype=np.float64), decimals) + 0.0
    if np.all(np.isfinite(arr)):
        return arr.tolist()
    obj = arr.astype(object)
    obj[~np.isfinite(arr)] = None
    return obj.tolist()


def dominant_mask_id(counts: dict[int, int] | None) -> int | None:
    """The input mask id with the most absorbed pixels (ties: the smaller id)."""
    if not counts:
        return None
    return int(min(counts.items(), key=lambda kv: (-kv[1], int(kv[0])))[0])


def _quats(rotations: list[np.ndarray]) -> np.ndarray:
    if not rotations:
        return np.zeros((0, 4))
    return matrix_to_quat_wxyz(np.stack([np.asarray(R, dtype=np.float64) for R in rotations]))


def tracks_to_json(tracks: list[TrackState]) -> list[dict]:
    """The ``objects`` of one ``tracks.jsonl`` line, sorted by id."""
    tracks = sorted(tracks, key=lambda t: t.track_id)
    if not tracks:
        return []
    centers = _r([t.box.center for t in tracks], DECIMALS["position"])
    extents = _r([t.box.extent for t in tracks], DECIMALS["position"])
    quats = _r(_quats([t.box.rotation for t in tracks]), DECIMALS["quat"])
    has_cov = [k for k, t in enumerate(tracks) if t.covariance is not None]
    covs: list = [None] * len(tracks)
    if has_cov:
        batch = _r(np.stack([np.asarray(tracks[k].covariance, dtype=np.float64).reshape(3, 3) for k in has_cov]), DECIMALS["cov"])
        for k, c in zip(has_cov, batch):
            covs[k] = c
    has_conf = [k for k, t in enumerate(tracks) if t.confidence is not None]
    confs: dict[int, float] = dict(zip(has_conf, _r([float(tracks[k].confidence) for k in has_conf], DECIMALS["score"])))
    out = []
    for k, t in enumerate(tracks):
        o = {
            "id": int(t.track_id),
            "center": centers[k],
            "quat_wxyz": quats[k],
            "extent": extents[k],
            "moving": bool(t.moving),
            "visible": bool(t.visible),
            "mask_id": dominant_mask_id(t.mask_id_counts),
            "cov_center": covs[k],
        }
        if k in confs:
            o["confidence"] = confs[k]
        out.append(o)
    return out


def frame_result_to_json(result: FrameResult) -> dict:
    """One ``tracks.jsonl`` line (schema v1). ``merges`` is written only when
    the frame merged tracks (an optional key)."""
    d = {
        "frame": int(result.frame_index),
        "timestamp_ns": int(result.timestamp_ns),
        "T_world_camera": _r(np.asarray(result.T_world_camera).reshape(16), DECIMALS["pose"]),
        "objects": tracks_to_json(result.tracks),
    }
    if result.merges:
        d["merges"] = [
            {"kept_id": int(m.kept_id), "removed_id": int(m.removed_id), "overlap": _r(m.overlap, DECIMALS["score"])}
            for m in result.merges
        ]
    return d


def normalise_line(line: dict) -> dict:
    """A line given as a dict (offline re-derivation): re-round its floats so
    rewritten files follow the same formatting as streamed ones. Each field is
    rounded for all of the line's objects at once (one ``np.round`` per field,
    not per object: a re-derived 300-frame run has ~10^5 objects-lines)."""
    d = dict(line)
    d["T_world_camera"] = _r(np.asarray(d["T_world_camera"], dtype=np.float64).reshape(16), DECIMALS["pose"])
    objs = [dict(o) for o in d.get("objects", [])]
    fields = [("center", DECIMALS["position"]), ("extent", DECIMALS["position"]), ("quat_wxyz", DECIMALS["quat"])]
    for key, dec in fields:
        _round_field(objs, key, dec)
    _round_field([o for o in objs if o.get("cov_center") is not None], "cov_center", DECIMALS["cov"])
    d["objects"] = objs
    return d


def _round_field(objs: list[dict], key: str, decimals: int) -> None:
    """``o[key] = _r(o[key], decimals)`` for every object, in one call when the
    values stack into one array (else one by one, as before)."""
    if not objs:
        return
    try:
        rounded = _r([o[key] for o in objs], decimals)
    except ValueError:  # ragged: shapes differ between objects
        rounded = [_r(o[key], decimals) for o in objs]
    for o, v in zip(objs, rounded):
        o[key] = v


def summary_to_json(s: TrackSummary, gt_map: dict[int, int] | None, gt_masks: bool = True) -> dict:
    """One object of ``scene.json``."""
    mask_id = dominant_mask_id(s.mask_id_counts)
    return {
        "id": int(s.track_id),
        "center": _r(s.box.center, DECIMALS["position"]),
        "quat_wxyz": _r(_quats([s.box.rotation])[0], DECIMALS["quat"]),
        "extent": _r(s.box.extent, DECIMALS["position"]),
        "cov_center": None if s.covariance is None else _r(s.covariance, DECIMALS["cov"]),
        "confidence": None if s.confidence is None else _r(float(s.confidence), DECIMALS["score"]),
        "num_points": int(s.num_points),
        "first_seen": int(s.first_seen),
        "last_seen": int(s.last_seen),
        "moving_intervals": [[int(a), int(b)] for a, b in s.moving_intervals],
        "merges": [
            {"frame": int(m.frame_index), "removed_id": int(m.removed_id), "overlap": _r(m.overlap, DECIMALS["score"])}
            for m in s.merges
        ],
        "mask_id_counts": {str(int(k)): int(v) for k, v in sorted(s.mask_id_counts.items())},
        "mask_id": mask_id,
        "gt_id": gt_id_of_mask(mask_id, gt_map) if gt_masks else None,
    }


def scene_text(scene: dict) -> str:
    """scene.json with one object (and one camera position) per line: readable
    and diff-able without the size of a fully indented file."""
    head = {k: v for k, v in scene.items() if k not in ("objects", "camera_path")}
    parts = [dumps(head)[:-1]]
    objs = ",\n  ".join(dumps(o) for o in scene["objects"])
    cams = ",\n  ".join(dumps(c) for c in scene["camera_path"])
    parts.append(f',\n "objects": [\n  {objs}\n ]' if objs else ',\n "objects": []')
    parts.append(f',\n "camera_path": [\n  {cams}\n ]' if cams else ',\n "camera_path": []')
    return "".join(parts) + "}\n"
