"""A sequence's ground truth (``gt/``): instances, interactions, the
delta-encoded boxes of ``gt/boxes.jsonl``, the clean poses, and the map from
input mask ids to GT ids (``gt/mask_id_map.json``); see ``docs/format.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egograph.errors import InputError
from egograph.geometry import matrix_to_quat_wxyz, pose_from_tq
from egograph.io.poses_file import read_poses_file
from egograph.types import GroundTruthFrame, Instance, Interaction, OrientedBox


# --------------------------------------------------------------------------- boxes


def box_to_json(instance_id: int, box: OrientedBox) -> dict:
    return {
        "id": int(instance_id),
        "center": [round(float(v), 9) for v in box.center],
        "quat_wxyz": [round(float(v), 9) for v in matrix_to_quat_wxyz(box.rotation)],
        "extent": [round(float(v), 9) for v in box.extent],
    }


def box_from_json(d: dict) -> tuple[int, OrientedBox]:
    q = np.array(d["quat_wxyz"], float)
    if q.shape != (4,) or not np.linalg.norm(q) > 1e-6:
        raise ValueError(f"box {d.get('id')!r}: quat_wxyz must be 4 numbers, not all zero, got {d['quat_wxyz']!r}")
    T = pose_from_tq(np.array(d["center"], float), q)
    return int(d["id"]), OrientedBox.from_pose(T, np.array(d["extent"], float))


# --------------------------------------------------------------------------- mask id -> GT id


def read_mask_id_map(path: str | Path) -> dict[int, int] | None:
    """``gt/mask_id_map.json`` (``{"<mask id>": gt_id}``) — ``path`` is the
    file or the sequence folder — or ``None`` when the sequence has none."""
    path = Path(path)
    if path.is_dir():
        path = path / "gt" / "mask_id_map.json"
    if not path.is_file():
        return None
    try:
        return {int(k): int(v) for k, v in json.loads(path.read_text()).items()}
    except (ValueError, TypeError, AttributeError) as e:
        raise InputError(f'bad mask id map, expected {{"<mask id>": gt_id}} ({e})', path) from None


def gt_id_of_mask(mask_id: int | None, mask_id_map: dict[int, int] | None) -> int | None:
    """The GT instance an input mask id stands for: its entry in
    ``gt/mask_id_map.json`` when it has one (split fragments, unstable
    predicted ids), else the id itself (the map lists only ids that differ)."""
    if mask_id is None:
        return None
    if mask_id_map is not None and int(mask_id) in mask_id_map:
        return int(mask_id_map[int(mask_id)])
    return int(mask_id)


# --------------------------------------------------------------------------- ground truth


@dataclass
class GroundTruth:
    """All ground truth of a sequence. Boxes are stored delta-encoded on disk
    (a line lists only boxes that changed) and expanded here per frame."""

    instances: dict[int, Instance]
    interactions: list[Interaction]
    frames: list[GroundTruthFrame]
    poses: np.ndarray | None  # clean T_world_camera (N,4,4), when the input poses are degraded

    def frame(self, index: int) -> GroundTruthFrame:
        return self.frames[index]

    def __len__(self) -> int:
        return len(self.frames)

    def is_held(self, instance_id: int, frame: int) -> bool:
        return any(
            it.instance_id == instance_id and it.start_frame <= frame <= it.end_frame
            for it in self.interactions
        )

    def visible_up_to(self, index: int) -> set[int]:
        seen: set[int] = set()
        for f in self.frames[: index + 1]:
            seen.update(k for k, v in f.visible.items() if v > 0)
        return seen


def read_ground_truth(root: Path) -> GroundTruth | None:
    gt = Path(root) / "gt"
    if not gt.is_dir():
        return None
    instances: dict[int, Instance] = {}
    p = gt / "instances.json"
    if p.is_file():
        try:
            for d in json.loads(p.read_text()):
                inst = Instance(
                    id=int(d["id"]),
                    name=str(d.get("name", "")),
                    category=str(d.get("category", "")),
                    motion_type=d.get("motion_type", "static"),
                    source_id=d.get("source_id"),
                )
                instances[inst.id] = inst
        except (ValueError, KeyError, TypeError) as e:
            raise InputError(f"bad instances file ({e})", p) from None
    interactions: list[Interaction] = []
    p = gt / "interactions.json"
    if p.is_file():
        try:
            interactions = [Interaction(**d) for d in json.loads(p.read_text())]
        except (ValueError, TypeError) as e:
            raise InputError(f"bad interactions file ({e})", p) from None
    frames: list[GroundTruthFrame] = []
    p = gt / "boxes.jsonl"
    if p.is_file():
        current: dict[int, OrientedBox] = {}
        with open(p) as f:
            for lineno, line in enumerate(f, start=1):
                if not line.strip():
                    continue
                try:
                    d = json.loads(line)
                    for bd in d.get("boxes", []):
                        iid, box = box_from_json(bd)
                        current[iid] = box
                    for iid in d.get("removed", []):
                        current.pop(int(iid), None)
                    visible = {int(k): int(v) for k, v in d.get("visible", {}).items()}
                    frames.append(
                        GroundTruthFrame(
                            index=int(d["frame"]),
                            timestamp_ns=int(d["timestamp_ns"]),
                            boxes=dict(current),
                            visible=visible,
                        )
                    )
                except (ValueError, KeyError, TypeError) as e:
                    raise InputError(f"line {lineno}: bad ground-truth box line ({e})", p, len(frames)) from None
    poses = None
    if (gt / "poses.txt").is_file():
        _, poses = read_poses_file(gt / "poses.txt")
    return GroundTruth(instances=instances, interactions=interactions, frames=frames, poses=poses)
