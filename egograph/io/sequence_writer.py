"""Writes the egograph sequence folder format (``docs/format.md``) frame by
frame: the converters of real data (ADT, Aria MPS) and the synthetic
generator all write through :class:`SequenceWriter`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np

from egograph.io.checks import FORMAT_NAME, FORMAT_VERSION, mask_ids
from egograph.io.frame_files import DEPTH_SCALE_MM, frame_name
from egograph.io.ground_truth import box_to_json
from egograph.io.poses_file import write_tum_line
from egograph.types import CameraIntrinsics, Frame, GroundTruthFrame, Instance, Interaction


def _imwrite(path: Path, img: np.ndarray, params: tuple[int, ...] = ()) -> None:
    if not cv2.imwrite(str(path), img, list(params)):
        raise OSError(f"could not write {path}")


class SequenceWriter:
    """Writes a sequence folder frame by frame (streaming: nothing accumulates
    but the previous GT boxes, for delta encoding). Call :meth:`close` (or use
    it as a context manager) to write ``meta.json`` last: a folder without
    ``meta.json`` is an unfinished write.

    ``depth_format``: ``"png_mm"`` (uint16 millimetres, default) or ``"npy"``
    (float32 metres). Masks are written as uint16 PNG when ids fit, else .npy.
    ``png_params``: extra ``cv2.imwrite`` flags for every PNG (encoder speed
    and file size only; PNG is lossless), e.g. ``(cv2.IMWRITE_PNG_FILTER,
    cv2.IMWRITE_PNG_FILTER_NONE, cv2.IMWRITE_PNG_COMPRESSION, 1)``.
    """

    def __init__(
        self,
        root: str | Path,
        intrinsics: CameraIntrinsics,
        name: str | None = None,
        fps: float = 30.0,
        source: str = "",
        depth_format: str = "png_mm",
        extra_meta: dict | None = None,
        png_params: tuple[int, ...] = (),
    ):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        meta = self.root / "meta.json"
        if meta.exists():
            meta.unlink()
        self.intrinsics = intrinsics
        self.name = name or self.root.name
        self.fps = fps
        self.source = source
        self.depth_format = depth_format
        self.extra_meta = dict(extra_meta or {})
        self.png_params = tuple(int(p) for p in png_params)  # extra cv2.imwrite flags (speed/size only)
        (self.root / "intrinsics.json").write_text(json.dumps(intrinsics.to_dict(), indent=2) + "\n")
        self._poses = open(self.root / "poses.txt", "w")
        self._poses.write("# timestamp tx ty tz qx qy qz qw  (T_world_camera, seconds, metres)\n")
        self._gt_poses = None
        self._boxes = None
        self._prev_boxes: dict[int, dict] = {}  # id -> the box's JSON as last written
        self._box_cache: dict[int, tuple[tuple[bytes, ...], dict]] = {}  # id -> (box numbers as float64, JSON)
        self.num_frames = 0

    def _dir(self, name: str) -> Path:
        d = self.root / name
        d.mkdir(parents=True, exist_ok=True)
        return d

    def write_frame(
        self,
        frame: Frame,
        gt: GroundTruthFrame | None = None,
        gt_pose: np.ndarray | None = None,
        pred_mask: np.ndarray | None = None,
    ) -> None:
        if frame.index != self.num_frames:
            raise ValueError(f"frames must be written in order: got {frame.index}, expected {self.num_frames}")
        stem = frame_name(frame.index)
        _imwrite(self._dir("rgb") / f"{stem}.png", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR), self.png_params)
        if frame.depth is not None:
            if self.depth_format == "png_mm":
                d = np.nan_to_num(frame.depth, nan=0.0, posinf=0.0, neginf=0.0)
                mm = np.clip(np.round(d * DEPTH_SCALE_MM), 0, 65535).astype(np.uint16)
                _imwrite(self._dir("depth") / f"{stem}.png", mm, self.png_params)
            else:
                np.save(self._dir("depth") / f"{stem}.npy", frame.depth.astype(np.float32))
        for folder, m in (("masks", frame.mask), ("masks_pred", pred_mask)):
            if m is None:
                continue
            if m.min(initial=0) >= 0 and m.max(initial=0) <= 65535:
                _imwrite(self._dir(folder) / f"{stem}.png", m.astype(np.uint16), self.png_params)
            else:
                np.save(self._dir(folder) / f"{stem}.npy", mask_ids(np.asarray(m), self.root / folder, frame.index))
        if frame.hand_mask is not None:
            _imwrite(self._dir("hands") / f"{stem}.png", frame.hand_mask.astype(np.uint8), self.png_params)
        if frame.points_world is not None:
            np.save(self._dir("points") / f"{stem}.npy", np.asarray(frame.points_world, np.float32))
        self._poses.write(write_tum_line(frame.timestamp_ns, frame.T_world_camera) + "\n")
        if gt_pose is not None:
            if self._gt_poses is None:
                if self.num_frames:
                    raise ValueError("gt_pose must be given for every frame or none")
                self._gt_poses = open(self._dir("gt") / "poses.txt", "w")
                self._gt_poses.write("# timestamp tx ty tz qx qy qz qw  (clean T_world_camera)\n")
            self._gt_poses.write(write_tum_line(frame.timestamp_ns, gt_pose) + "\n")
        if gt is not None:
            if self._boxes is None:
                self._boxes = open(self._dir("gt") / "boxes.jsonl", "w")
            # compare what is written (rounded JSON) with what was written, like for like;
            # a box with the same numbers as last frame reuses its JSON (the
            # rotation -> quaternion conversion dominates the cost of a frame)
            encoded = {}
            for i, b in sorted(gt.boxes.items()):
                key = tuple(np.asarray(a, np.float64).tobytes() for a in (b.center, b.rotation, b.extent))
                hit = self._box_cache.get(i)
                encoded[i] = hit[1] if hit is not None and hit[0] == key else box_to_json(i, b)
                self._box_cache[i] = (key, encoded[i])
            changed = [d for i, d in encoded.items() if self._prev_boxes.get(i) != d]
            removed = sorted(i for i in self._prev_boxes if i not in gt.boxes)
            line = {
                "frame": frame.index,
                "timestamp_ns": int(frame.timestamp_ns),
                "boxes": changed,
                "visible": {str(k): int(v) for k, v in sorted(gt.visible.items())},
            }
            if removed:
                line["removed"] = removed
            self._boxes.write(json.dumps(line, separators=(",", ":")) + "\n")
            self._prev_boxes = encoded
        self.num_frames += 1

    def write_instances(self, instances: list[Instance]) -> None:
        data = [
            {
                "id": int(i.id),
                "name": i.name,
                "category": i.category,
                "motion_type": i.motion_type,
                **({"source_id": i.source_id} if i.source_id is not None else {}),
            }
            for i in sorted(instances, key=lambda x: x.id)
        ]
        (self._dir("gt") / "instances.json").write_text(json.dumps(data, indent=1) + "\n")

    def write_interactions(self, interactions: list[Interaction]) -> None:
        data = [
            {"instance_id": int(i.instance_id), "start_frame": int(i.start_frame), "end_frame": int(i.end_frame), "hand": i.hand}
            for i in interactions
        ]
        (self._dir("gt") / "interactions.json").write_text(json.dumps(data, indent=1) + "\n")

    def close(self) -> None:
        for f in (self._poses, self._gt_poses, self._boxes):
            if f is not None:
                f.close()
        meta = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "name": self.name,
            "num_frames": self.num_frames,
            "fps": self.fps,
            "source": self.source,
            "depth_format": self.depth_format,
            **self.extra_meta,
        }
        tmp = self.root / "meta.json.tmp"
        tmp.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        os.replace(tmp, self.root / "meta.json")

    def __enter__(self) -> "SequenceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            for f in (self._poses, self._gt_poses, self._boxes):
                if f is not None:
                    f.close()
