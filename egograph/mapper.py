"""``ObjectMapper``: the whole method on frames you feed it one by one.

The front end (masks -> 3D detections, motion, appearance), the tracker
(Eq. 4-6) and the GTSAM back end, composed, with no files involved::

    mapper = ObjectMapper(intrinsics, mode="online")
    for frame in my_frames:                 # egograph.types.Frame
        for result in mapper.add(frame):    # FrameResult of each frame now complete
            ...
    mapper.finish()
    for obj in mapper.objects():            # TrackState: box, moving, points, ...
        print(obj.track_id, obj.box.center)

With the look-ahead motion window (offline, as in the paper) a frame's result
comes ``motion.window`` frames later; with the causal window (default) at once.

Bad frames (``docs/reliability.md``): :meth:`ObjectMapper.add` raises
:class:`~egograph.errors.FrameRejected` (an ``InputError``) for a frame the
front end rejects (an image whose size differs from the intrinsics, no depth
or mask, an invalid pose, negative mask ids); nothing of it is kept, so catch
it and go on with the next frame, as ``egograph run`` does. A frame whose
detections the tracker rejects when it completes is skipped (a warning, and
``(index, reason)`` in :attr:`ObjectMapper.skipped_frames`): with the
look-ahead window that happens in a later call, where raising would lose the
results of the other frames completed by it.
``egograph run`` (:func:`egograph.pipeline.run_sequence`) is this loop plus a
sequence reader, the run folder writer, checkpoints and fault handling.
"""

from __future__ import annotations

import logging
import time
from typing import Iterator

from egograph.config import Config
from egograph.errors import FrameRejected, InputError
from egograph.observations import Detection, FrameResult, TrackState, TrackSummary
from egograph.types import CameraIntrinsics, Frame

log = logging.getLogger("egograph.mapper")


class ObjectMapper:
    """Front end + tracker + estimator for one camera.

    ``mode``: ``heuristic`` (the paper's tracker alone), ``online``,
    ``online-slam`` or ``offline`` (see :mod:`egograph.backend`); ``None`` takes
    ``config.pipeline.mode``. The sparse variant is selected by
    ``config.pipeline.variant = "sparse"`` (it needs ``source``/``meta`` of the
    sequence for its hand and mask sources).
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        config: Config | None = None,
        mode: str | None = None,
        source=None,
        meta: dict | None = None,
    ):
        from egograph.pipeline import check_config, make_tracker

        cfg = config or Config()
        if mode is not None:
            cfg.pipeline.mode = mode
        check_config(cfg)
        self.config = cfg
        self.mode = cfg.pipeline.mode
        inputs = None  # the config with what the input poses are worth resolved (meta.json pose_source)
        if self.mode != "heuristic":
            from egograph.backend.keyframes import closure_enabled, with_input

            inputs = with_input(cfg, meta)
        if cfg.pipeline.variant == "sparse":
            from egograph.sparse.frontend import SparseFrontEnd
            from egograph.sparse.tracker import SparseTracker

            self.frontend = SparseFrontEnd(cfg, intrinsics, source=source, meta=meta or {})
            self.tracker = SparseTracker(cfg, meta=meta or {})
        else:
            from egograph.frontend.frontend import FrontEnd

            self.frontend = FrontEnd(cfg, intrinsics, source=source)
            self.tracker = make_tracker(cfg)
            if inputs is not None and cfg.pipeline.tracker == "egotrack3d" and closure_enabled(inputs):
                # drifting input: a track seen in one frame is nearly always a duplicate (docs/tracking.md)
                self.tracker.confirm_hits = int(cfg.tracker.confirm_hits)
        self.last_frame = -1
        self.final = None
        self.skipped_frames: list[tuple[int, str]] = []  # (frame index, reason) the tracker rejected
        self.estimator = None
        if inputs is not None:
            from egograph.backend import make_estimator

            self.estimator = make_estimator(self.mode, inputs)  # the input's pose source picks the camera noise

    def localise(self, frame: Frame) -> Frame:
        """``frame`` with the camera the front end should lift it with: the
        back end's prediction where it refines cameras with loop closure
        (``predict_pose``), else the input pose unchanged."""
        predict = getattr(self.estimator, "predict_pose", None)
        if predict is None:
            return frame
        from dataclasses import replace

        return replace(frame, T_world_camera=predict(int(frame.index), frame.T_world_camera))

    def step(self, frame: Frame, detections: list[Detection], timings: dict[str, float] | None = None,
             backend_update=None) -> FrameResult:
        """Track one frame's detections and, with a back end, estimate the map;
        the tracker then adopts the graph's estimates. ``backend_update`` (a
        callable ``result -> estimates``) replaces ``estimator.update`` (the
        pipeline passes one that journals and contains faults)."""
        result = self.tracker.step(frame, detections)
        label = getattr(self.frontend, "label_masks", None)
        if label is not None and hasattr(self.tracker, "last_assignment"):
            label(int(frame.index), self.tracker.last_assignment)  # motion: persistent labels for its window
        self.last_frame = int(frame.index)
        timings = dict(timings or {})
        timings.update(result.timings_ms)
        if self.estimator is not None:
            t0 = time.perf_counter()
            estimates = (backend_update or self.estimator.update)(result)
            self._relabel(int(frame.index))
            self.tracker.apply_estimates(estimates or {})
            result.T_world_camera = self.estimator.camera_pose(frame.index)
            result.tracks = self.tracker.states(frame.index)
            timings["backend"] = (time.perf_counter() - t0) * 1e3
        result.timings_ms = timings
        return result

    def _relabel(self, frame_index: int) -> None:
        """Tracks the back end re-identified (loop closures) keep the old id in the tracker."""
        take = getattr(self.estimator, "take_relabels", None)
        relabel = getattr(self.tracker, "relabel", None)
        if take is None:
            return
        for kept, removed, T in take():
            if relabel is not None:
                relabel(removed, kept, T, frame_index)

    def add(self, frame: Frame) -> list[FrameResult]:
        """Feed one frame; returns the results of the frames that are now
        complete (none, one, or more at the end of a look-ahead window).

        Raises :class:`~egograph.errors.FrameRejected` (naming the frame) when
        the front end rejects ``frame``: its size differs from the intrinsics,
        it has no depth or mask, its pose is invalid, its mask has negative
        ids. The mapper is then unchanged (nothing is buffered), so the caller
        can skip the frame and feed the next one. A completed frame whose
        detections the tracker rejects is skipped and listed in
        :attr:`skipped_frames` (see the module docstring)."""
        frame = self.localise(frame)
        try:
            ready = [(f, d, dict(self.frontend.last_timings_ms or {})) for f, d in self.frontend.push(frame)]
        except FrameRejected:
            raise
        except InputError as e:
            raise FrameRejected(e.reason, e.path, int(frame.index) if e.frame is None else e.frame) from None
        return self._complete(ready)

    def _complete(self, ready) -> list[FrameResult]:
        out = []
        for f, d, timings in ready:
            try:
                out.append(self.step(f, d, timings))
            except InputError as e:  # the tracker rejected the detections, before any state change
                where = str(e) if e.frame is not None else f"frame {int(f.index)}: {e}"
                log.warning("%s: frame skipped", where)
                self.skipped_frames.append((int(f.index), where))
        return out

    def finish(self) -> list[FrameResult]:
        """The frames still buffered by the motion window, then the back end's
        final estimate (batch smoothing in ``offline``) adopted by the map."""
        out = self._complete([(f, d, dict(self.frontend.last_timings_ms or {})) for f, d in self.frontend.finish()])
        if self.estimator is not None:
            self.final = self.estimator.finalize()
            self._relabel(self.last_frame)
            self.tracker.apply_estimates(self.final.objects)
        return out

    def run(self, frames) -> Iterator[FrameResult]:
        for frame in frames:
            yield from self.add(frame)
        yield from self.finish()

    def objects(self, frame_index: int | None = None) -> list[TrackState]:
        """Every object in the map now (out-of-view ones included)."""
        return self.tracker.states(self.last_frame if frame_index is None else frame_index)

    def summaries(self) -> list[TrackSummary]:
        return self.tracker.summaries()
