"""Readers of Aria Machine Perception Services (MPS) outputs besides the trajectory.

- :func:`read_global_points`: ``global_points.csv(.gz)``, the semi-dense world
  point cloud (``uid, graph_uid, p{x,y,z}_world, inv_dist_std, dist_std``).
- :func:`read_wrist_and_palm_poses`: ``hand_tracking/wrist_and_palm_poses*.csv``,
  wrist and palm positions (and normals) of both hands in the *device* frame.
- :func:`read_online_calibration`: ``online_calibration.jsonl``, the per-time
  online camera calibration (one JSON object per line).

All CSVs are parsed with pandas and converted to numpy in one go (columns by
header name), never row by row. Trajectories live in
:mod:`egograph.io.trajectory`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egograph.errors import InputError
from egograph.io.trajectory import Trajectory, _columns, _read_csv

__all__ = [
    "read_global_points",
    "HandTrack",
    "WristPalmPoses",
    "read_wrist_and_palm_poses",
    "read_online_calibration",
]


# --------------------------------------------------------------------------- global points


def read_global_points(
    path: str | Path,
    max_dist_std: float | None = None,
    max_inv_dist_std: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read MPS semi-dense points: ``(uid (N,) int64, xyz (N, 3) float64 world
    metres, dist_std (N,) float64 metres)``.

    ``max_dist_std`` keeps points whose distance standard deviation is at most
    that (metres; MPS tutorials use ~0.01-0.05); ``max_inv_dist_std`` does the
    same on the inverse-distance std (1/m). Non-finite rows are dropped.
    """
    path = Path(path)
    df = _read_csv(path, "global points")
    if "uid" not in df.columns:
        raise InputError("missing column uid", path)
    xyz = _columns(df, ["px_world", "py_world", "pz_world"], path)
    dist_std = _columns(df, ["dist_std"], path)[:, 0]
    try:
        uid = df["uid"].to_numpy(dtype=np.int64)
    except (ValueError, TypeError) as e:
        raise InputError(f"bad uid values ({e})", path) from None
    keep = np.isfinite(xyz).all(axis=1) & np.isfinite(dist_std)
    if max_dist_std is not None:
        keep &= dist_std <= max_dist_std
    if max_inv_dist_std is not None:
        inv = _columns(df, ["inv_dist_std"], path)[:, 0]
        keep &= inv <= max_inv_dist_std
    return uid[keep], xyz[keep], dist_std[keep]


# --------------------------------------------------------------------------- hands


@dataclass(frozen=True)
class HandTrack:
    """One hand over time, device frame. ``confidence`` is MPS's tracking
    confidence (-1 when the hand was not tracked); positions/normals of
    untracked samples are NaN."""

    confidence: np.ndarray  # (N,)
    wrist: np.ndarray  # (N, 3) metres, device frame
    palm: np.ndarray  # (N, 3)
    wrist_normal: np.ndarray | None  # (N, 3) unit, or None when the file has no normals
    palm_normal: np.ndarray | None

    @property
    def valid(self) -> np.ndarray:
        return self.confidence > 0


@dataclass(frozen=True)
class WristPalmPoses:
    """Wrist and palm of both hands at ``timestamps_ns`` (device capture time)."""

    timestamps_ns: np.ndarray  # (N,) int64
    left: HandTrack
    right: HandTrack
    source: str = ""

    def __len__(self) -> int:
        return len(self.timestamps_ns)

    def hand(self, name: str) -> HandTrack:
        if name not in ("left", "right"):
            raise ValueError(f"hand must be 'left' or 'right', got {name!r}")
        return self.left if name == "left" else self.right

    def in_world(self, trajectory: Trajectory, name: str, point: str = "palm", max_extrapolation_ns: int = 1_000_000) -> np.ndarray:
        """(N, 3) world positions of one hand's ``point`` (``palm`` or ``wrist``):
        ``p_world = T_world_device(t) p_device``, with the device pose
        interpolated at each timestamp. NaN where the hand was not tracked or
        the trajectory does not cover the timestamp."""
        h = self.hand(name)
        if point not in ("palm", "wrist"):
            raise ValueError(f"point must be 'palm' or 'wrist', got {point!r}")
        p = getattr(h, point)
        out = np.full_like(p, np.nan)
        inside = trajectory.covers(self.timestamps_ns, max_extrapolation_ns)
        if inside.any():
            T = trajectory.at(self.timestamps_ns[inside], max_extrapolation_ns=max_extrapolation_ns)
            out[inside] = np.einsum("nij,nj->ni", T[:, :3, :3], p[inside]) + T[:, :3, 3]
        return out


def read_wrist_and_palm_poses(path: str | Path, min_confidence: float = 0.0) -> WristPalmPoses:
    """Read MPS ``wrist_and_palm_poses(_v2).csv``: per timestamp
    (``tracking_timestamp_us``), each hand's ``*_tracking_confidence``,
    ``t{x,y,z}_{hand}_{wrist,palm}_device`` and, when present, the
    ``n{x,y,z}_{hand}_{wrist,palm}_device`` normals. Samples with confidence
    ``<= min_confidence`` (MPS writes -1 and zeros for untracked hands) get NaN
    positions and normals.
    """
    path = Path(path)
    df = _read_csv(path, "wrist and palm poses")
    if "tracking_timestamp_us" not in df.columns:
        raise InputError("missing column tracking_timestamp_us", path)
    ts = df["tracking_timestamp_us"].to_numpy(dtype=np.int64) * 1000
    if len(ts) > 1 and (np.diff(ts) <= 0).any():
        i = int(np.argmax(np.diff(ts) <= 0)) + 1
        raise InputError(f"line {i + 2}: timestamp is not after the previous one", path, i)
    hands = {}
    for hand in ("left", "right"):
        conf = _columns(df, [f"{hand}_tracking_confidence"], path)[:, 0]
        ok = conf > min_confidence
        arrays = {}
        for part in ("wrist", "palm"):
            a = _columns(df, [f"t{c}_{hand}_{part}_device" for c in "xyz"], path)
            a[~ok] = np.nan
            arrays[part] = a
            ncols = [f"n{c}_{hand}_{part}_device" for c in "xyz"]
            if all(c in df.columns for c in ncols):
                nrm = _columns(df, ncols, path)
                nrm[~ok] = np.nan
                arrays[f"{part}_normal"] = nrm
            else:
                arrays[f"{part}_normal"] = None
        hands[hand] = HandTrack(confidence=conf, **arrays)
    return WristPalmPoses(ts, hands["left"], hands["right"], str(path))


# --------------------------------------------------------------------------- online calibration


def read_online_calibration(path: str | Path, label: str = "camera-rgb") -> list[tuple[int, object]]:
    """Read MPS ``online_calibration.jsonl`` with projectaria_tools
    (``mps.read_online_calibration``): a list of ``(tracking_timestamp_ns,
    projectaria_tools CameraCalibration)`` for the camera ``label``
    (``camera-rgb``, ``camera-slam-left``, ``camera-slam-right``).

    The calibration is of the full-resolution sensor (e.g. 2880x2880 for
    RGB); rescale with ``calibration.rescale_camera_calibration`` for a
    downsampled stream, and rectify with :mod:`egograph.io.adt`'s
    :func:`~egograph.io.adt.pinhole_calibration`.
    """
    from projectaria_tools.core import mps

    path = Path(path)
    if not path.is_file():
        raise InputError("file is missing", path)
    try:
        records = mps.read_online_calibration(str(path))
    except Exception as e:  # pybind raises RuntimeError on malformed JSON
        raise InputError(f"cannot parse online calibration ({e})", path) from None
    if not records:
        raise InputError("no calibration records (empty or malformed file)", path)
    out = []
    for i, rec in enumerate(records):
        calib = rec.get_camera_calib(label)
        if calib is None:
            labels = [c.get_label() for c in rec.camera_calibs]
            raise InputError(f"line {i + 1}: no camera {label!r} (has {labels})", path, i)
        td = rec.tracking_timestamp  # datetime.timedelta, microsecond resolution
        ts = ((td.days * 86400 + td.seconds) * 1_000_000 + td.microseconds) * 1000
        out.append((int(ts), calib))
    return out
