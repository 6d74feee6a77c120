"""``egograph run``: sequence in -> front end -> tracker -> GTSAM back end -> run folder.

One frame at a time (the front end buffers a few frames for the look-ahead
motion window). The modes:

- ``heuristic``: the paper's tracker alone (no graph), the EgoTrack3D baseline;
- ``online``: iSAM2 with trusted camera poses; the tracker adopts the graph's
  object estimates every frame;
- ``online-slam``: camera poses are variables in a fixed-lag window;
- ``offline``: the online pass, then a batch smoothing of the whole graph from
  which the per-frame outputs are re-derived.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egograph.config import Config
from egograph.errors import ConfigError, InputError
from egograph.io.mask_frames import MASK_ID_FRAMES
from egograph.io.sequence import open_sequence, read_mask_id_map

log = logging.getLogger("egograph.pipeline")

MODES = ("heuristic", "online", "online-slam", "offline")
TRACKERS = ("egotrack3d", "osnom")


@dataclass
class RunSummary:
    out: Path
    sequence: str
    mode: str
    tracker: str
    num_frames: int
    num_objects: int
    num_moving: int
    wall_s: float
    timings_ms: dict[str, float] = field(default_factory=dict)
    backend_stats: dict = field(default_factory=dict)
    skipped_frames: list[int] = field(default_factory=list)  # input frames skipped as unreadable (docs/reliability.md)

    @property
    def fps(self) -> float:
        return self.num_frames / self.wall_s if self.wall_s > 0 else 0.0

    def to_dict(self) -> dict:
        return {
            "sequence": self.sequence,
            "mode": self.mode,
            "tracker": self.tracker,
            "frames": self.num_frames,
            "num_objects": self.num_objects,
            "num_moving": self.num_moving,
            "wall_s": round(self.wall_s, 3),
            "fps": round(self.fps, 3),
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
            "backend": self.backend_stats,
            "skipped_frames": list(self.skipped_frames),
        }

    def describe(self) -> str:
        stages = ", ".join(f"{k} {v:.1f}" for k, v in self.timings_ms.items())
        return (
            f"{self.sequence}: {self.num_frames} frames, {self.num_objects} objects "
            f"({self.num_moving} moved), mode {self.mode}, {self.fps:.1f} frames/s\n"
            f"  ms/frame: {stages}\n  outputs: {self.out}"
        )


def make_tracker(cfg: Config):
    kind = cfg.pipeline.tracker
    if kind == "egotrack3d":
        from egograph.tracking.tracker import Tracker

        return Tracker(cfg)
    if kind == "osnom":
        from egograph.tracking.osnom import OsnomTracker

        return OsnomTracker(cfg)
    raise ConfigError(f"[pipeline] tracker must be one of {', '.join(TRACKERS)}, got {kind!r}")


def check_config(cfg: Config) -> None:
    if cfg.pipeline.mode not in MODES:
        raise ConfigError(f"[pipeline] mode must be one of {', '.join(MODES)}, got {cfg.pipeline.mode!r}")
    if cfg.pipeline.tracker not in TRACKERS:
        raise ConfigError(f"[pipeline] tracker must be one of {', '.join(TRACKERS)}, got {cfg.pipeline.tracker!r}")


def _progress(iterable, total: int, enabled: bool, desc: str):
    if not enabled:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="frame", dynamic_ncols=True, leave=False)


def run_sequence(
    seq_path: str | Path,
    cfg: Config,
    out: str | Path,
    max_frames: int | None = None,
    progress: bool = True,
    checkpoint_every: int | None = None,
    resume: bool = False,
    overwrite: bool = False,
) -> RunSummary:
    """Track ``seq_path`` with ``cfg`` and write the run folder ``out``
    (``docs/outputs.md``). Returns the run's summary.

    A non-empty ``out`` is refused unless ``overwrite`` (the old run is
    replaced whole when the new one finishes) or ``resume``
    (:func:`egograph.output.folders.run_folder`); a write error is an
    :class:`~egograph.output.atomic.OutputError` naming the file, and leaves
    what was at ``out`` before untouched.

    ``checkpoint_every``: save a resumable state every N input frames
    (``RUN/checkpoint``); ``resume``: continue from the last one
    (``docs/reliability.md``). Sequence-level input problems raise
    :class:`~egograph.errors.InputError` before any work; a frame that
    cannot be read or is rejected is skipped with a warning; a back-end
    fault at a frame is logged and the run goes on."""
    from egograph.reliability import checkpoint as ckpt
    from egograph.reliability.frames import preflight

    check_config(cfg)
    out = Path(out)
    worker = _start_worker(cfg, checkpoint_every, resume)  # its start-up overlaps opening the sequence
    try:
        seq = open_sequence(seq_path, mask_dir=cfg.pipeline.mask_dir)
        n = len(seq) if max_frames is None else min(max_frames, len(seq))
        mode = cfg.pipeline.mode
        preflight(seq, n, dense=cfg.pipeline.variant == "dense")

        from egograph.output.atomic import OutputError
        from egograph.output.folders import run_folder

        target = run_folder(out, overwrite=overwrite, resume=resume, protect=(seq.root,))
        try:
            if worker is not None:
                worker.start(seq, range(n))
            summary = _run(seq, cfg, target.work, n, mode, progress, checkpoint_every, resume, worker)
        except BaseException as e:
            if not target.in_place and not ckpt.has_checkpoint(target.work):
                target.discard()  # a failed --overwrite: the old run stays as it was
            if isinstance(e, OutputError) and not target.in_place:
                raise OutputError(target.final_path(e.path), e.error) from None  # named by its final path
            raise
    finally:
        if worker is not None:
            worker.close()
    target.commit()
    summary.out = out
    return summary


def _run(seq, cfg: Config, out: Path, n: int, mode: str, progress: bool, checkpoint_every: int | None,
         resume: bool, worker=None) -> RunSummary:
    """The run itself, writing into the folder ``out`` chosen by the folder rule;
    ``worker``: a :class:`~egograph.frontend.parallel.FrontEndProcess` already
    preparing frames ``0 .. n-1`` (:func:`_start_worker`), or None."""
    from egograph.config import dump_config
    from egograph.mapper import ObjectMapper
    from egograph.output.writer import RunWriter
    from egograph.reliability import checkpoint as ckpt
    from egograph.reliability.frames import read_frame

    # front end + tracker + estimator (the sparse variant, egograph/sparse, when configured)
    mapper = ObjectMapper(seq.intrinsics, cfg, source=seq.root, meta=seq.meta)
    frontend, estimator = mapper.frontend, mapper.estimator

    fingerprint = ckpt.run_fingerprint(seq.root, n, dump_config(cfg), mode)
    state = ckpt.RunProgress()
    loaded = None
    if resume:
        if ckpt.has_checkpoint(out):
            loaded = ckpt.load_checkpoint(out, fingerprint, frontend)
        else:
            log.warning("%s: no checkpoint to resume from; starting the run from the first frame", out)
    every = checkpoint_every or (loaded.checkpoint_every if loaded is not None else None)
    journal = None
    if loaded is not None:
        ckpt.restore_tracks_file(out / "tracks.jsonl", loaded.tracks_bytes, loaded.tracks_lines)
        mapper.frontend, mapper.tracker, state = loaded.frontend, loaded.tracker, loaded.progress
        frontend = mapper.frontend
    writer = RunWriter(out, cfg, seq.name, mode, cfg.pipeline.tracker, resume=loaded is not None)
    if loaded is not None:
        writer.frames_written = loaded.tracks_lines
    t_start = time.perf_counter()
    reader = None  # the frames, read (and prepared) ahead on a second core (_frame_source)
    try:
        if every and estimator is not None:
            jpath = ckpt.checkpoint_dir(out) / ckpt.JOURNAL_FILE
            if loaded is not None:
                journal = ckpt.EstimatorJournal(jpath, truncate_to=loaded.journal_bytes)
                journal.entries = loaded.journal_entries
            else:
                journal = ckpt.EstimatorJournal(jpath)
        if loaded is not None:
            if estimator is not None:
                replayed = ckpt.replay_journal(
                    ckpt.checkpoint_dir(out) / ckpt.JOURNAL_FILE, loaded.journal_bytes,
                    lambda r: _backend_update(estimator, r, None),
                )
                log.info("resume: back end rebuilt from %d journaled frames", replayed)
            log.info("resume: continuing at input frame %d of %d", state.next_input, n)

        def backend_update(result):
            if journal is not None:
                journal.record(result)
            return _backend_update(estimator, result, state)

        def handle(frame, detections, timings) -> None:
            try:
                result = mapper.step(frame, detections, timings, backend_update=backend_update)
            except InputError as e:  # frame-local: the tracker rejected this frame's detections
                log.warning("%s: frame skipped", _named(e, seq.root, frame.index))
                state.skipped.append((int(frame.index), str(e)))
                return
            state.cameras.append(np.asarray(result.T_world_camera))
            state.frames.append(int(frame.index))
            writer.write_frame(result)
            for k, v in result.timings_ms.items():
                state.sums[k] = state.sums.get(k, 0.0) + v

        reader, push = _frame_source(seq, mapper, range(state.next_input, n), worker)
        for i in _progress(range(state.next_input, n), n - state.next_input, progress, seq.name):
            frame, why = read_frame(reader, i)
            if frame is not None:
                try:
                    ready = [(f, d, dict(frontend.last_timings_ms or {})) for f, d in push(frame)]
                except InputError as e:  # frame-local: the front end rejected the frame (nothing buffered)
                    log.warning("%s: frame skipped", _named(e, seq.root, i))
                    ready, why = [], str(e)
                for f, d, timings in ready:
                    handle(f, d, timings)
            if why is not None:
                state.skipped.append((i, why))
            state.next_input = i + 1
            if every and state.next_input % every == 0 and state.next_input < n:
                ckpt.save_checkpoint(
                    out, fingerprint=fingerprint, checkpoint_every=every, progress=state, frontend=frontend,
                    tracker=mapper.tracker, tracks_path=writer.tracks_path, tracks_lines=writer.frames_written,
                    journal=journal,
                )
        for f, d in frontend.finish():
            handle(f, d, dict(frontend.last_timings_ms or {}))
        if not state.cameras:
            first = state.skipped[0][1] if state.skipped else "no frames"
            raise InputError(f"no frame could be processed ({len(state.skipped)} skipped; first: {first})", seq.root)

        cameras = state.cameras
        backend_stats: dict = {}
        if estimator is not None:
            t0 = time.perf_counter()
            try:
                final = estimator.finalize()
            except BACKEND_FAULTS as e:
                msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                log.error("back-end finalize failed, the map keeps the last online estimates: %s", msg)
                state.backend_faults.append((-1, msg))
                final = None
            if final is not None:
                mapper._relabel(state.frames[-1] if state.frames else 0)  # duplicates fused in hindsight (offline)
                mapper.tracker.apply_estimates(final.objects)
                if final.cameras is not None and all(i < len(final.cameras) for i in state.frames):
                    cameras = [np.asarray(final.cameras[i]) for i in state.frames]
                if getattr(final, "per_frame", None):
                    writer.rewrite_tracks(_rederive(out, final))
                elif getattr(estimator, "rewrites_cameras", False) and final.cameras is not None:
                    writer.rewrite_tracks(_recamera(out, final.cameras))
            backend_stats = dict(estimator.stats()) if hasattr(estimator, "stats") else {}
            backend_stats["finalize_ms"] = round((time.perf_counter() - t0) * 1e3, 3)
        if state.backend_faults:
            backend_stats["pipeline_backend_faults"] = len(state.backend_faults)
        summaries = mapper.summaries()
        camera_path = np.array([T[:3, 3] for T in cameras]) if cameras else np.zeros((0, 3))
        gt_map = read_mask_id_map(seq.root)
        per_frame_ids = (seq.root / "gt" / MASK_ID_FRAMES).is_file()  # a mask id names no one GT object
        writer.write_scene(summaries, num_frames=len(cameras), camera_path=camera_path, gt_map=gt_map,
                           gt_masks=False if per_frame_ids else None)
        wall = time.perf_counter() - t_start
        nf = max(len(cameras), 1)
        summary = RunSummary(
            out=out,
            sequence=seq.name,
            mode=mode,
            tracker=cfg.pipeline.tracker,
            num_frames=len(cameras),
            num_objects=len(summaries),
            num_moving=sum(1 for s in summaries if s.moving_intervals),
            wall_s=wall,
            timings_ms={k: v / nf for k, v in state.sums.items()},
            backend_stats=backend_stats,
            skipped_frames=[i for i, _ in state.skipped],
        )
        writer.write_summary(summary.to_dict())
        if journal is not None:
            journal.close()
            journal = None
        if every:
            ckpt.remove_checkpoint(out)
        writer.finish()  # fsync + check the streamed files, then remove INCOMPLETE
    finally:
        if reader is not None:
            reader.close()
        if journal is not None:
            journal.close()
        writer.close()
    return summary


def _start_worker(cfg: Config, checkpoint_every: int | None, resume: bool):
    """A :class:`~egograph.frontend.parallel.FrontEndProcess` (started: it
    imports the front end while this process opens the sequence; its
    ``start`` hands it the frames) when ``pipeline.frontend_process`` asks
    for one (:func:`egograph.frontend.parallel.use_process`), else None.
    Not with checkpoints (they save the front end's state in this process)
    nor for the sparse variant; :func:`_frame_source` may still turn it down."""
    from egograph.frontend.parallel import FrontEndProcess, use_process

    if not use_process(cfg.pipeline.frontend_process):
        return None
    why = ("the sparse variant" if cfg.pipeline.variant != "dense"
           else "checkpoints" if checkpoint_every or resume else None)
    if why is not None:
        log.info("front end in this process (pipeline.frontend_process: not with %s)", why)
        return None
    try:
        return FrontEndProcess(cfg)
    except OSError as e:  # no process or semaphore to be had (a sandbox): the same run in this process
        log.warning("front end in this process: cannot start its worker process (%s)", e)
        return None


def _frame_source(seq, mapper, indices: range, worker):
    """``(reader, push)``: ``read_frame(reader, i)`` reads frame ``i`` and
    ``push(frame)`` is the front end's ``push`` of it. With a ``worker``
    (:func:`_start_worker`) the worker process has read and prepared the
    frames ahead of the tracker (:class:`~egograph.frontend.parallel.FrontEndProcess`);
    else a reader thread reads them ahead (:func:`egograph.io.prefetch.prefetched`)
    and the front end runs here. Both give the same outputs. The worker is
    turned down where the front end's input depends on the back end (a
    camera predicted by loop closure, ``localise``)."""
    from egograph.frontend.frontend import FrontEnd

    if worker is not None:
        if type(mapper.frontend) is FrontEnd and getattr(mapper.estimator, "predict_pose", None) is None:
            return worker, lambda frame: worker.push(mapper.frontend, frame)
        worker.close()
        log.info("front end in this process (pipeline.frontend_process: not with cameras predicted by the back end)")
    from egograph.io.prefetch import prefetched

    return prefetched(seq, indices), lambda frame: mapper.frontend.push(mapper.localise(frame))


#: what a GTSAM/numpy fault inside an estimator update raises
BACKEND_FAULTS = (RuntimeError, ValueError, FloatingPointError, ArithmeticError, np.linalg.LinAlgError)


def _backend_update(estimator, result, state) -> dict:
    """``estimator.update(result)``; a fault the estimator did not recover from
    itself is logged with the frame and the frame keeps the tracker's boxes
    (``state`` records it; ``None`` while replaying a journal)."""
    try:
        return estimator.update(result) or {}
    except BACKEND_FAULTS as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        if state is not None:
            log.error("frame %d: back-end fault, the frame keeps the tracker's estimates: %s", result.frame_index, msg)
            state.backend_faults.append((int(result.frame_index), msg))
        return {}


def _named(e: InputError, root: Path, frame: int) -> str:
    """The error's message, with the sequence folder and frame when it names neither."""
    if e.path is None and e.frame is None:
        return f"{root}, frame {frame}: {e}"
    if e.path is None:
        return f"{root}: {e}"
    return str(e)


def _recamera(out: Path, cameras: np.ndarray):
    """The run's lines with each frame's camera replaced by the final
    (loop-closed) trajectory; the objects keep their per-frame estimates."""
    from egograph.output.writer import read_tracks

    for line in read_tracks(out):
        i = int(line["frame"])
        if i < len(cameras):
            line["T_world_camera"] = [float(v) for v in np.asarray(cameras[i]).reshape(-1)]
        yield line


def _rederive(out: Path, final):
    """Per-frame lines of the offline mode: the first pass's lines with every
    object's pose replaced by the smoothed estimate at that frame."""
    from egograph.geometry import matrix_to_quat_wxyz
    from egograph.output.writer import read_tracks

    gone = {int(k): int(v) for k, v in (final.stats or {}).get("fused_in_hindsight", {}).items()}
    fields: dict[int, dict] = {}  # id(estimate) -> its line fields: a static segment shares one estimate over its frames

    def as_fields(est) -> dict:
        f = fields.get(id(est))
        if f is None:
            T = np.asarray(est.T_world_object)
            cov = est.position_covariance
            f = fields[id(est)] = {
                "center": [float(v) for v in T[:3, 3]],
                "quat_wxyz": [float(v) for v in matrix_to_quat_wxyz(T[:3, :3])],
                "extent": [float(v) for v in est.extent],
                "cov_center": None if cov is None else [[float(v) for v in r] for r in cov],
            }
        return f

    for line in read_tracks(out):
        i = int(line["frame"])
        per = final.per_frame[i] if i < len(final.per_frame) else {}
        if final.cameras is not None and i < len(final.cameras):
            line["T_world_camera"] = [float(v) for v in np.asarray(final.cameras[i]).reshape(-1)]
        if gone:  # a duplicate found in hindsight is the kept object from the frame after its last sighting
            line["objects"] = [o for o in line["objects"] if i < gone.get(int(o["id"]), i + 1)]
        for obj in line["objects"]:
            est = per.get(int(obj["id"]))
            if est is None:
                continue
            f = as_fields(est)
            obj["center"], obj["quat_wxyz"], obj["extent"] = list(f["center"]), list(f["quat_wxyz"]), list(f["extent"])
            obj["cov_center"] = None if f["cov_center"] is None else [list(r) for r in f["cov_center"]]
        yield line
