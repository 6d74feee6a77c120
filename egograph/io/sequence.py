"""The egograph sequence folder format: the streaming reader.

The layout is documented in ``docs/format.md``. Every reader of real data
(ADT, Aria MPS) and the synthetic generator write this format
(:class:`~egograph.io.sequence_writer.SequenceWriter`); every tool reads it.
Frames are loaded lazily, one at a time.

The format's parts live in their own modules, re-exported here so that
``from egograph.io.sequence import X`` keeps working:

- :mod:`egograph.io.poses_file`: ``poses.txt`` (TUM lines) and timestamps;
- :mod:`egograph.io.frame_files`: the per-frame files (rgb, depth, masks, hands, points);
- :mod:`egograph.io.ground_truth`: ``gt/`` (boxes, instances, interactions, mask id map);
- :mod:`egograph.io.sequence_writer`: the writer.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np

from egograph.errors import InputError, printable
from egograph.geometry import is_valid_pose
from egograph.io.checks import (  # FORMAT_NAME, FORMAT_VERSION are re-exported
    FORMAT_NAME,
    FORMAT_VERSION,
    depth_scale_problem,
    intrinsics_problems,
    meta_problems,
)
from egograph.io.frame_files import (  # re-exported (__all__)
    DEPTH_SCALE_MM,
    find_frame_file,
    frame_name,
    read_depth_file,
    read_hand_file,
    read_mask_file,
    read_points_file,
    read_rgb_file,
)
from egograph.io.ground_truth import (  # re-exported (__all__)
    GroundTruth,
    box_from_json,
    box_to_json,
    gt_id_of_mask,
    read_ground_truth,
    read_mask_id_map,
)
from egograph.io.paths import inside
from egograph.io.poses_file import (  # re-exported (__all__)
    format_timestamp_ns,
    parse_timestamp_ns,
    read_poses_file,
    scan_poses_file,
    write_tum_line,
)
from egograph.io.sequence_writer import SequenceWriter  # re-exported (__all__)
from egograph.types import CameraIntrinsics, Frame


def read_json_file(path: Path):
    """The parsed JSON of ``path``; an :class:`InputError` naming it when it is
    not valid JSON (or not UTF-8)."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise InputError(f"not valid JSON ({e})", path) from None
    except OSError as e:
        raise InputError(f"cannot read ({e.strerror or e})", path) from None


class Sequence:
    """A sequence folder opened for reading. Metadata, intrinsics and poses are
    read (and checked) at open; images are read lazily per frame.

    ``mask_dir`` selects which masks the tracker reads (``masks`` by default;
    the synthetic generator also writes ``masks_pred`` for the sparse setting).
    """

    def __init__(self, root: str | Path, mask_dir: str = "masks"):
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError("sequence folder does not exist", self.root)
        meta_p = self.root / "meta.json"
        if not meta_p.is_file():
            raise InputError("file is missing (not an egograph sequence folder?)", meta_p)
        # the checks of egograph.io.checks, shared with `egograph validate`
        self.meta = read_json_file(meta_p)
        for err in meta_problems(self.meta, meta_p):
            raise err
        intr_p = self.root / "intrinsics.json"
        if not intr_p.is_file():
            raise InputError("file is missing", intr_p)
        intr = read_json_file(intr_p)
        for err in intrinsics_problems(intr, intr_p):
            raise err
        try:
            self.intrinsics = CameraIntrinsics.from_dict(intr)
        except (ValueError, KeyError, TypeError) as e:
            raise InputError(f"bad intrinsics ({e})", intr_p) from None
        self.timestamps_ns, self.poses = read_poses_file(self.root / "poses.txt")
        self._check_depth_unit()
        n_meta = self.meta.get("num_frames")
        if n_meta is not None and n_meta != len(self.poses):
            raise InputError(
                f"meta.json says {n_meta} frames but poses.txt has {len(self.poses)}",
                self.root / "poses.txt",
            )
        self.mask_dir = mask_dir
        inside(self.root, mask_dir, "pipeline.mask_dir")  # never read outside the sequence (issue 14)
        self._gt: GroundTruth | None | bool = False

    def _check_depth_unit(self) -> None:
        """A sequence whose depth is in the wrong unit is meaningless: when
        every readable depth file of frames 0, n/2 and n-1 is in the wrong
        unit, raise that error now, before any work (one frame in the wrong
        unit among good ones is only that frame's problem: :meth:`frame`
        raises for it)."""
        folder = self.root / "depth"
        if not folder.is_dir() or len(self) == 0:
            return
        errors = []
        for i in sorted({0, len(self) // 2, len(self) - 1}):
            try:
                p = find_frame_file(folder, i, (".png", ".npy"))
                depth = read_depth_file(p, i, check_scale=False)
            except InputError:  # missing or unreadable: that frame's problem, found when it is read
                continue
            errors.append(depth_scale_problem(depth, p, i))
        if errors and all(e is not None for e in errors):
            raise errors[0]

    @property
    def name(self) -> str:
        """The sequence's name (``meta.json`` ``name``, else the folder's), with
        control characters escaped (:func:`~egograph.errors.printable`): it is
        printed, logged and written into the run's files. The raw value stays
        in ``meta["name"]``."""
        return printable(self.meta.get("name", self.root.name))

    @property
    def fps(self) -> float:  # checked at open: a positive finite number
        return float(self.meta.get("fps", 30.0))

    def __len__(self) -> int:
        return len(self.poses)

    def has(self, folder: str) -> bool:
        return (self.root / folder).is_dir()

    def ground_truth(self) -> GroundTruth | None:
        if self._gt is False:
            self._gt = read_ground_truth(self.root)
        return self._gt  # type: ignore[return-value]

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of every image, from intrinsics.json."""
        return (self.intrinsics.width, self.intrinsics.height)

    def read_rgb(self, index: int) -> np.ndarray:
        p = find_frame_file(self.root / "rgb", index, (".png", ".jpg"))
        return read_rgb_file(p, index, self.size)

    def read_depth(self, index: int) -> np.ndarray | None:
        folder = self.root / "depth"
        if not folder.is_dir():
            return None
        return read_depth_file(find_frame_file(folder, index, (".png", ".npy")), index, self.size)

    def read_mask(self, index: int, folder_name: str | None = None) -> np.ndarray | None:
        folder = self.root / (folder_name or self.mask_dir)
        if folder_name:
            inside(self.root, folder_name, "mask folder")
        if not folder.is_dir():
            return None
        return read_mask_file(find_frame_file(folder, index, (".png", ".npy")), index, self.size)

    def read_hand_mask(self, index: int) -> np.ndarray | None:
        folder = self.root / "hands"
        if not folder.is_dir():
            return None
        return read_hand_file(find_frame_file(folder, index, (".png",)), index, self.size)

    def read_points(self, index: int) -> np.ndarray | None:
        folder = self.root / "points"
        if not folder.is_dir():
            return None
        return read_points_file(find_frame_file(folder, index, (".npy",)), index)

    def frame(self, index: int) -> Frame:
        if not 0 <= index < len(self):
            raise IndexError(index)
        T = self.poses[index]
        reason = is_valid_pose(T)
        if reason:
            raise InputError(reason, self.root / "poses.txt", index)
        return Frame(
            index=index,
            timestamp_ns=int(self.timestamps_ns[index]),
            rgb=self.read_rgb(index),
            T_world_camera=T,
            intrinsics=self.intrinsics,
            depth=self.read_depth(index),
            mask=self.read_mask(index),
            hand_mask=self.read_hand_mask(index),
            points_world=self.read_points(index),
        )

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self.frame(i)

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        stop = len(self) if stop is None else min(stop, len(self))
        for i in range(start, stop):
            yield self.frame(i)


def open_sequence(root: str | Path, mask_dir: str = "masks") -> Sequence:
    return Sequence(root, mask_dir=mask_dir)


__all__ = [
    "DEPTH_SCALE_MM",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "GroundTruth",
    "Sequence",
    "SequenceWriter",
    "box_from_json",
    "box_to_json",
    "find_frame_file",
    "format_timestamp_ns",
    "frame_name",
    "gt_id_of_mask",
    "open_sequence",
    "parse_timestamp_ns",
    "read_depth_file",
    "read_ground_truth",
    "read_hand_file",
    "read_json_file",
    "read_mask_file",
    "read_mask_id_map",
    "read_points_file",
    "read_poses_file",
    "read_rgb_file",
    "scan_poses_file",
    "write_tum_line",
]
