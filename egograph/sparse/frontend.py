"""The EgoTrack3D-Sparse front end, per frame (Sec. 3.2):

masks -> box prompts -> border/hand filter -> box lifting (sparse points) ->
interaction-guided dynamics -> appearance -> dynamic mask anchors.

``SparseFrontEnd(cfg, intrinsics).process(frames)`` yields ``(frame,
detections)`` like the dense :class:`~egograph.frontend.frontend.FrontEnd`;
the detections are :class:`SparseDetection` s (a :class:`Detection` with the
anchor id and the hand-overlap figures). ``moving`` is the interaction-guided
dynamic flag; ``confidence`` the lifter's.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from egograph.config import Config
from egograph.errors import InputError
from egograph.frontend.appearance import Embedder, make_embedder
from egograph.geometry import is_valid_pose
from egograph.observations import Detection
from egograph.sparse.anchoring import AnchorBox, DynamicMaskAssociator, carry_box, make_propagator, mask_centroids
from egograph.sparse.config import SparseConfig, resolve_up, sparse_config
from egograph.sparse.hands import MpsHandRegions, hand_rules
from egograph.sparse.lifting import BoxLifter, LiftedBox, make_lifter, project_points
from egograph.sparse.segment import Segmenter, SequenceMaskSegmenter, mask_prompts, near_border
from egograph.types import CameraIntrinsics, Frame

STAGES = ("segment", "lifting", "dynamics", "appearance", "anchoring")


@dataclass
class SparseDetection(Detection):
    anchor_id: int = -1  # the dynamic-mask anchor this detection is hard-associated to (-1: none)
    hand_fraction: float = 0.0  # |M n H| / |M|
    interaction_fraction: float = 0.0  # |M n I| / |M|
    carried: bool = False  # not lifted: the anchored identity's previous box moved with its propagated mask


class SparseFrontEnd:
    """Detections for the sparse tracker. ``segmenter``, ``lifter`` and
    ``embedder`` default to the ones the config names; ``meta`` (the sequence's
    meta.json) resolves ``up_axis = "auto"``; ``source`` is named in errors."""

    def __init__(
        self,
        cfg: Config,
        intrinsics: CameraIntrinsics,
        segmenter: Segmenter | None = None,
        lifter: BoxLifter | None = None,
        embedder: Embedder | None = None,
        source: str | Path | None = None,
        meta: dict | None = None,
    ):
        self.cfg = cfg
        self.sc: SparseConfig = sparse_config(cfg)
        self.intrinsics = intrinsics
        self.source = Path(source) if source is not None else None
        self.up = resolve_up(self.sc.up_axis, meta)
        self.segmenter = segmenter or SequenceMaskSegmenter(cfg.pipeline.mask_dir, self.source)
        self.lifter = lifter or make_lifter(self.sc, self.up)
        self.embedder = embedder if embedder is not None else make_embedder(cfg.appearance)
        self.hands_mps = (
            MpsHandRegions(self.sc.mps_hands, self.sc.mps_trajectory, self.sc.palm_radius_m)
            if self.sc.hand_source == "mps" and self.sc.dynamics else None
        )
        self.associator = (
            DynamicMaskAssociator(self.sc.anchor_frames, self.sc.anchor_overlap, make_propagator(self.sc),
                                  self.sc.anchor_reacquire_overlap)
            if self.sc.anchoring else None
        )
        self._points: deque[np.ndarray] = deque(maxlen=self.sc.point_window_frames)
        self._anchor_boxes: dict[int, AnchorBox] = {}  # anchor id -> its latest 3D box
        self.last_timings_ms: dict[str, float] = {}

    # ------------------------------------------------------------------ checks
    def _where(self, folder: str) -> Path | None:
        return self.source / folder if self.source is not None else None

    def check_frame(self, frame: Frame) -> None:
        W, H = self.intrinsics.width, self.intrinsics.height
        rgb = np.asarray(frame.rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[:2] != (H, W):
            raise InputError(f"rgb has shape {rgb.shape}, expected ({H}, {W}, 3) from the intrinsics", self._where("rgb"), frame.index)
        if frame.points_world is None:
            raise InputError("frame has no sparse points (the sparse variant needs points/NNNNNN.npy)", self._where("points"), frame.index)
        P = np.asarray(frame.points_world)
        if P.ndim != 2 or P.shape[1] != 3:
            raise InputError(f"sparse points must be (N, 3), got {P.shape}", self._where("points"), frame.index)
        if not np.all(np.isfinite(P)):
            raise InputError("sparse points contain non-finite values", self._where("points"), frame.index)
        if frame.mask is not None and np.shape(frame.mask) != (H, W):
            raise InputError(f"mask has shape {np.shape(frame.mask)}, expected ({H}, {W})", self._where(self.cfg.pipeline.mask_dir), frame.index)
        if frame.hand_mask is not None and np.shape(frame.hand_mask) != (H, W):
            raise InputError(f"hand mask has shape {np.shape(frame.hand_mask)}, expected ({H}, {W})", self._where("hands"), frame.index)
        why = is_valid_pose(frame.T_world_camera)
        if why is not None:
            raise InputError(f"camera pose: {why}", self._where("poses.txt"), frame.index)

    def hand_mask(self, frame: Frame) -> np.ndarray | None:
        if self.hands_mps is not None:
            return self.hands_mps.hand_mask(frame.timestamp_ns, frame.T_world_camera, self.intrinsics)
        return frame.hand_mask

    # ------------------------------------------------------------------ per frame
    def detect(self, frame: Frame) -> tuple[list[SparseDetection], dict[str, float]]:
        self.check_frame(frame)
        sc = self.sc
        W, H = self.intrinsics.width, self.intrinsics.height
        t0 = time.perf_counter()
        labels = self.segmenter.segment(frame)
        prompts = mask_prompts(labels, sc.min_area_px)
        t_hands = time.perf_counter()
        hands = self.hand_mask(frame)
        rules = hand_rules(labels, prompts.ids, prompts.pixel_counts, hands, sc.interaction_radius_px,
                           sc.hand_exclude_overlap, sc.dynamic_overlap, sc.dynamic_max_area_fraction, sc.dynamics)
        keep = ~near_border(prompts.boxes, W, H, sc.border_margin_px) & ~rules.excluded
        kept = prompts.subset(keep)
        dyn, fh, fi = rules.dynamic[keep], rules.hand_fraction[keep], rules.interaction_fraction[keep]
        t1 = time.perf_counter()
        crops = kept.crops(labels)
        self._points.append(np.asarray(frame.points_world, dtype=np.float64))
        P = np.concatenate(list(self._points)) if len(self._points) > 1 else self._points[-1]
        lifted: list = [None] * len(kept)
        # static prompts see the pooled points; dynamic ones only this frame's (older ones are where the object was)
        for sel, pts in ((~dyn, P), (dyn if sc.dynamic_current_points else np.zeros(len(dyn), bool), self._points[-1]),
                         (dyn if not sc.dynamic_current_points else np.zeros(len(dyn), bool), P)):
            rows = np.flatnonzero(sel)
            if len(rows):
                out = self.lifter.lift(frame.rgb, self.intrinsics, frame.T_world_camera, pts, kept.boxes[rows],
                                       [crops[k] for k in rows])
                for k, lb in zip(rows, out):
                    lifted[k] = lb
        t2 = time.perf_counter()
        # the dynamic mask associator (Sec. 3.2) on the lifted prompts, or on every kept one (anchor_all_prompts)
        anchors = np.full(len(kept), -1, dtype=np.int64)
        if self.associator is not None:
            if sc.anchor_all_prompts:
                anchors = self.associator.step(frame.index, frame.rgb, labels, kept.ids, dyn)
            else:
                rows = np.array([k for k, lb in enumerate(lifted) if lb is not None and lb.confidence >= sc.min_confidence], dtype=np.intp)
                anchors[rows] = self.associator.step(frame.index, frame.rgb, labels, kept.ids[rows], dyn[rows])
        carried = self._anchor_observations(frame, labels, kept, anchors, lifted, crops, P)
        ok = [k for k, lb in enumerate(lifted) if lb is not None and (lb.confidence >= sc.min_confidence or k in carried)]
        t3 = time.perf_counter()
        emb = self.embedder.embed(frame.rgb, kept.boxes[ok], [crops[k] for k in ok]) if ok else None
        t4 = time.perf_counter()
        dets = []
        for j, k in enumerate(ok):
            lb = lifted[k]
            pts = lb.points if len(lb.points) else lb.box.corners()
            dets.append(SparseDetection(
                mask_id=int(kept.ids[k]),
                pixel_count=int(kept.pixel_counts[k]),
                bbox_2d=tuple(int(v) for v in kept.boxes[k]),
                points=np.asarray(pts, dtype=np.float64),
                box=lb.box,
                embedding=None if emb is None else emb[j],
                moving=bool(dyn[k]),
                confidence=float(lb.confidence),
                anchor_id=int(anchors[k]),
                hand_fraction=float(fh[k]),
                interaction_fraction=float(fi[k]),
                carried=k in carried,
            ))
        t_lift, t_anchor = (t2 - t1), (t3 - t2)
        timings = {"segment": (t_hands - t0) * 1e3, "lifting": t_lift * 1e3, "dynamics": (t1 - t_hands) * 1e3,
                   "appearance": (t4 - t3) * 1e3, "anchoring": t_anchor * 1e3}
        return dets, timings

    def hand_depth(self, frame: Frame, box_2d: np.ndarray) -> float | None:
        """The camera depth of the tracked palm (MPS hand poses) that projects nearest the
        centre of ``box_2d`` and inside it grown by the palm disc's radius; None without one."""
        if self.hands_mps is None:
            return None
        palms = self.hands_mps.palms_at(frame.timestamp_ns)
        palms = palms[np.all(np.isfinite(palms), axis=1)]
        if len(palms) == 0:
            return None
        uv, z = project_points(palms, frame.T_world_camera, self.intrinsics.K)
        r = self.intrinsics.fx * self.sc.palm_radius_m / np.maximum(z, 1e-6)
        x0, y0, x1, y1 = np.asarray(box_2d, dtype=np.float64)
        inside = (z > 0.05) & (uv[:, 0] >= x0 - r) & (uv[:, 0] <= x1 + r) & (uv[:, 1] >= y0 - r) & (uv[:, 1] <= y1 + r)
        if not inside.any():
            return None
        d = np.linalg.norm(uv - [(x0 + x1) / 2, (y0 + y1) / 2], axis=1)
        return float(z[np.flatnonzero(inside)[np.argmin(d[inside])]])

    def _anchor_observations(self, frame: Frame, labels: np.ndarray, kept, anchors: np.ndarray, lifted: list,
                             crops: list, P: np.ndarray) -> set[int]:
        """Give every anchored prompt a 3D box (Sec. 3.2: the associator's identity
        carries a held object the sparse points cannot lift), in place in ``lifted``;
        returns the prompts whose box is carried. With ``anchor_carry_boxes`` (off by
        default) an anchored prompt the lifter misses
        (or lifts below ``min_confidence``) gets the anchor's latest box moved with its
        mask (:func:`~egograph.sparse.anchoring.carry_box`; at the hand's depth when MPS
        hand poses exist), confidence ``anchor_carry_confidence``; an anchor younger than
        ``anchor_seed_frames`` with no box yet lifts it from the pooled points first (the
        object has not moved yet). Every anchored box is remembered for the next frame."""
        sc = self.sc
        carried: set[int] = set()
        if self.associator is None:
            return carried
        live = self.associator.anchors
        for a in [a for a in self._anchor_boxes if a not in live]:
            del self._anchor_boxes[a]
        rows = np.flatnonzero(anchors >= 0)
        if len(rows) == 0:
            return carried
        weak = [k for k in rows if lifted[k] is None or lifted[k].confidence < sc.min_confidence]
        seed = [k for k in weak if int(anchors[k]) not in self._anchor_boxes and int(anchors[k]) in live
                and frame.index - live[int(anchors[k])].started < sc.anchor_seed_frames]
        if seed:
            out = self.lifter.lift(frame.rgb, self.intrinsics, frame.T_world_camera, P, kept.boxes[seed],
                                   [crops[k] for k in seed])
            for k, lb in zip(seed, out):
                if lb is not None and lb.confidence >= sc.min_confidence:
                    lifted[k] = lb
        cents = mask_centroids(labels, kept.ids[rows])
        K = self.intrinsics.K
        for k, m in zip(rows, cents):
            a = int(anchors[k])
            lb = lifted[k]
            if lb is None or lb.confidence < sc.min_confidence:
                prev = self._anchor_boxes.get(a)
                if prev is None or not sc.anchor_carry_boxes:
                    continue
                box = carry_box(prev, m, frame.T_world_camera, K, self.hand_depth(frame, kept.boxes[k]))
                lifted[k] = LiftedBox(box, float(sc.anchor_carry_confidence), np.zeros((0, 3)))
                carried.add(int(k))
            self._anchor_boxes[a] = AnchorBox(lifted[k].box, np.asarray(frame.T_world_camera, dtype=np.float64).copy(),
                                              np.asarray(m, dtype=np.float64), int(frame.index))
        return carried

    def reset(self) -> None:
        """Forget the pooled points and the anchors (the start of a new sequence)."""
        self._points.clear()
        self._anchor_boxes.clear()
        if self.associator is not None:
            self.associator.reset()

    def push(self, frame: Frame) -> Iterator[tuple[Frame, list[SparseDetection]]]:
        """Add the next input frame and yield its ``(frame, detections)`` (no look-ahead:
        every frame is ready at once). State lives on the instance between calls."""
        dets, timings = self.detect(frame)
        timings["total"] = sum(timings.get(s, 0.0) for s in STAGES)
        self.last_timings_ms = timings
        yield frame, dets

    def finish(self) -> Iterator[tuple[Frame, list[SparseDetection]]]:
        """The end of the input (nothing is buffered)."""
        return iter(())

    def process(self, frames: Iterable[Frame]) -> Iterator[tuple[Frame, list[SparseDetection]]]:
        """Yield ``(frame, detections)`` for every input frame, in order."""
        self.reset()
        for frame in frames:
            yield from self.push(frame)
