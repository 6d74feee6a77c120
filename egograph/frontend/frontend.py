"""The EgoTrack3D-Dense front end, per frame: filter -> lift -> box -> motion -> embed.

``FrontEnd(cfg, intrinsics).process(frames)`` yields ``(frame, detections)``
in frame order. With ``motion.mode = "lookahead"`` a frame's motion scores
need the next ``Dt`` frames, so the front end holds frames back and
yields each one as soon as it is scored (the rest at the end of the input).

After each yield, :attr:`FrontEnd.last_timings_ms` holds the per-stage times
of the yielded frame in milliseconds: ``mask_filter``, ``lifting`` (depth
edges, Eq. 3, voxels, BOX_PCA), ``motion`` (the tracker step and Eq. 1-2 run
when that frame was pushed; in lookahead mode it scores an older frame) and
``appearance``, plus ``total``; :attr:`FrontEnd.last_cpu_ms` has the same
keys in CPU time of the process (all threads), the figure a busy machine
distorts least.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from egograph.config import Config
from egograph.errors import InputError
from egograph.frontend.appearance import Embedder, make_embedder
from egograph.frontend.lifting import LiftedMask, depth_edges, lift_masks
from egograph.frontend.masks import MaskFilterResult, filter_masks
from egograph.frontend.motion import NO_MOTION, MotionDetector, MotionScore
from egograph.frontend.pointtrack import PointTracker
from egograph.geometry import is_valid_pose
from egograph.observations import Detection
from egograph.types import CameraIntrinsics, Frame

STAGES = ("mask_filter", "lifting", "motion", "appearance")


def check_frame(frame: Frame, intrinsics: CameraIntrinsics, source: str | Path | None = None) -> None:
    """Raise :class:`InputError` (naming ``source`` and the frame) unless the
    frame has RGB, depth and mask of the intrinsics' size and a valid pose."""
    W, H = intrinsics.width, intrinsics.height
    rgb = np.asarray(frame.rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[:2] != (H, W):
        raise InputError(f"rgb has shape {rgb.shape}, expected ({H}, {W}, 3) from the intrinsics", source, frame.index)
    for name in ("depth", "mask"):
        a = getattr(frame, name)
        if a is None:
            raise InputError(f"frame has no {name} (the dense front end needs depth and masks)", source, frame.index)
        if np.shape(a) != (H, W):
            raise InputError(f"{name} has shape {np.shape(a)}, expected ({H}, {W})", source, frame.index)
    if frame.hand_mask is not None and np.shape(frame.hand_mask) != (H, W):
        raise InputError(f"hand mask has shape {np.shape(frame.hand_mask)}, expected ({H}, {W})", source, frame.index)
    why = is_valid_pose(frame.T_world_camera)
    if why is not None:
        raise InputError(f"camera pose: {why}", source, frame.index)


@dataclass
class Prepared:
    """One frame after :meth:`FrontEnd.prepare`: its detections (no motion
    scores yet), the stage times, and the motion detector's record of it."""

    frame: Frame
    detections: list[Detection]
    timings_ms: dict[str, float]
    cpu_ms: dict[str, float]
    motion_rec: Any = None  # egograph.frontend.motion._Rec, None without motion detection
    after_frame: int | None = None  # the frame whose record motion_rec was prepared after


def _mask_crops(masks: MaskFilterResult, rows: list[int]) -> list[np.ndarray]:
    out = []
    for k in rows:
        x0, y0, x1, y1 = masks.bbox_2d[k]
        out.append(masks.labels[y0:y1, x0:x1] == k + 1)
    return out


class FrontEnd:
    """Per-frame detections for the tracker (:class:`~egograph.observations.Detection`).

    ``embedder`` and ``tracker`` default to the ones the config names;
    ``source`` (e.g. the sequence folder) is named in input errors.
    """

    def __init__(
        self,
        cfg: Config,
        intrinsics: CameraIntrinsics,
        embedder: Embedder | None = None,
        tracker: PointTracker | None = None,
        source: str | Path | None = None,
    ):
        self.cfg = cfg
        self.intrinsics = intrinsics
        self.K_inv = intrinsics.K_inv
        self.source = source
        self.embedder = embedder if embedder is not None else make_embedder(cfg.appearance)
        self.motion = MotionDetector(cfg.motion, intrinsics, tracker) if cfg.motion.enabled else None
        self.last_timings_ms: dict[str, float] = {}
        self.last_cpu_ms: dict[str, float] = {}
        self._detect_cpu_ms: dict[str, float] = {}

    def detect(self, frame: Frame) -> tuple[list[Detection], dict[str, float], np.ndarray | None]:
        """Filter, lift, box and embed one frame (no motion scores yet).
        Returns ``(detections, timings_ms, depth_edges)``."""
        check_frame(frame, self.intrinsics, self.source)
        cfg = self.cfg
        t0, c0 = time.perf_counter(), time.process_time()
        masks = filter_masks(frame.mask, frame.depth, cfg.mask_filter, frame.hand_mask, frame.index, self.source)
        t1, c1 = time.perf_counter(), time.process_time()
        edges = None
        if cfg.lifting.depth_edge_threshold_m > 0:
            lc = cfg.lifting  # the noise-aware threshold equals the fixed one below 3.4 m (motion's range) at the defaults
            edges = depth_edges(frame.depth, lc.depth_edge_threshold_m, masks.valid_depth, lc.depth_noise_k, lc.depth_edge_sigmas)
        lifted: list[LiftedMask] = lift_masks(
            masks, frame.depth, self.K_inv, frame.T_world_camera, cfg.lifting, edges=edges
        )
        t2, c2 = time.perf_counter(), time.process_time()
        rows = [lm.index for lm in lifted]
        emb = None
        if rows:
            boxes = masks.bbox_2d[rows]
            emb = self.embedder.embed(frame.rgb, boxes, _mask_crops(masks, rows))
        t3, c3 = time.perf_counter(), time.process_time()
        dets = []
        for j, lm in enumerate(lifted):
            k = lm.index
            dets.append(
                Detection(
                    mask_id=lm.mask_id,
                    pixel_count=int(masks.pixel_count[k]),
                    bbox_2d=tuple(int(v) for v in masks.bbox_2d[k]),
                    points=lm.points,
                    box=lm.box,
                    embedding=None if emb is None else emb[j],
                    touches_border=bool(masks.touches_border[k]),
                )
            )
        timings = {
            "mask_filter": (t1 - t0) * 1e3,
            "lifting": (t2 - t1) * 1e3,
            "appearance": (t3 - t2) * 1e3,
        }
        cpu = {"mask_filter": (c1 - c0) * 1e3, "lifting": (c2 - c1) * 1e3, "appearance": (c3 - c2) * 1e3}
        self._detect_cpu_ms = cpu  # read by push (detect's return value is unchanged)
        share = cfg.motion.depth_edge_threshold_m == cfg.lifting.depth_edge_threshold_m
        return dets, timings, edges if share else None

    def label_masks(self, frame_index: int, track_of_mask: dict[int, int]) -> None:
        """Tell the motion detector which track each mask of a frame became
        (:meth:`~egograph.frontend.motion.MotionDetector.relabel`)."""
        if self.motion is not None:
            self.motion.relabel(frame_index, track_of_mask)

    @staticmethod
    def _apply_motion(dets: list[Detection], scores: dict[int, MotionScore]) -> None:
        for det in dets:
            s = scores.get(det.mask_id, NO_MOTION)
            det.motion_score = s.m
            det.direction_score = s.d_norm
            det.moving = s.moving

    def reset(self) -> None:
        """Forget every buffered frame (the start of a new sequence)."""
        # (frame, detections, wall ms, CPU ms) per buffered frame
        self._pending: deque[tuple[Frame, list[Detection], dict[str, float], dict[str, float]]] = deque()
        if self.motion is not None:
            self.motion.reset()

    def _emit(self, entry) -> tuple[Frame, list[Detection]]:
        frame, dets, timings, cpu = entry
        timings["total"] = sum(timings.get(s, 0.0) for s in STAGES)
        cpu["total"] = sum(cpu.get(s, 0.0) for s in STAGES)
        self.last_cpu_ms = cpu
        self.last_timings_ms = timings
        return frame, dets

    def push(self, frame: Frame) -> Iterator[tuple[Frame, list[Detection]]]:
        """Add the next input frame; yield the ``(frame, detections)`` that are
        ready (the frame itself, or with a look-ahead window an older one).
        Between calls every buffered frame lives on the instance, so a front
        end can be checkpointed (pickled) between two pushes."""
        last = self.motion._recs[-1] if self.motion is not None and self.motion._recs else None
        yield from self.push_prepared(self.prepare(frame, last))

    def prepare(self, frame: Frame, last_rec=None) -> Prepared:
        """The per-frame work that does not depend on the tracker: filter,
        lift, box, embed, and the motion detector's record of the frame
        (:meth:`MotionDetector.prepare`, its points tracked from ``last_rec``,
        the record prepared for the previous frame). Raises
        :class:`InputError` for a frame to reject; nothing changes then.
        ``egograph run`` calls it in a worker process ahead of the tracker
        (:mod:`egograph.frontend.parallel`); :meth:`push_prepared` does the rest."""
        dets, timings, edges = self.detect(frame)
        cpu = dict(self._detect_cpu_ms)
        if self.motion is None:
            return Prepared(frame, dets, {**timings, "motion": 0.0}, {**cpu, "motion": 0.0})
        t0, c0 = time.perf_counter(), time.process_time()
        rec = self.motion.prepare(frame, edges, last_rec)
        timings["motion"] = (time.perf_counter() - t0) * 1e3
        cpu["motion"] = (time.process_time() - c0) * 1e3
        return Prepared(frame, dets, timings, cpu, rec, None if last_rec is None else int(last_rec.frame.index))

    def push_prepared(self, prep: Prepared) -> Iterator[tuple[Frame, list[Detection]]]:
        """:meth:`push` from the result of :meth:`prepare`: the motion scores
        (they read the tracker's labels of earlier frames, :meth:`label_masks`)
        and the frames now ready."""
        if not hasattr(self, "_pending"):
            self.reset()
        frame, dets, timings, cpu = prep.frame, prep.detections, prep.timings_ms, prep.cpu_ms
        if self.motion is None:
            yield self._emit((frame, dets, timings, cpu))
            return
        t0, c0 = time.perf_counter(), time.process_time()
        ready = self.motion.push_prepared(prep.motion_rec, prep.after_frame)
        timings["motion"] += (time.perf_counter() - t0) * 1e3
        cpu["motion"] += (time.process_time() - c0) * 1e3
        self._pending.append((frame, dets, timings, cpu))
        for scored_frame, scores in ready:
            yield from self._release(self._pending, scored_frame, scores, self._emit)

    def finish(self) -> Iterator[tuple[Frame, list[Detection]]]:
        """The end of the input: yield every frame still buffered."""
        if not hasattr(self, "_pending"):
            self.reset()
        if self.motion is not None:
            for scored_frame, scores in self.motion.flush():
                yield from self._release(self._pending, scored_frame, scores, self._emit)
        while self._pending:  # cannot happen unless a detector drops a frame; never lose output
            yield self._emit(self._pending.popleft())

    def process(self, frames: Iterable[Frame]) -> Iterator[tuple[Frame, list[Detection]]]:
        """Yield ``(frame, detections)`` for every input frame, in order."""
        self.reset()
        for frame in frames:
            yield from self.push(frame)
        yield from self.finish()

    def _release(self, pending, scored_frame: Frame, scores, emit):
        while pending and pending[0][0].index <= scored_frame.index:
            entry = pending.popleft()
            if entry[0].index == scored_frame.index:
                self._apply_motion(entry[1], scores)
            yield emit(entry)
