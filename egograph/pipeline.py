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
from egograph.errors import ConfigError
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
) -> RunSummary:
    """Track ``seq_path`` with ``cfg`` and write the run folder ``out``
    (``docs/outputs.md``). Returns the run's summary."""
    check_config(cfg)
    out = Path(out)
    seq = open_sequence(seq_path, mask_dir=cfg.pipeline.mask_dir)
    n = len(seq) if max_frames is None else min(max_frames, len(seq))
    mode = cfg.pipeline.mode

    from egograph.frontend.frontend import FrontEnd
    from egograph.output.writer import RunWriter

    frontend = FrontEnd(cfg, seq.intrinsics)
    tracker = make_tracker(cfg)
    estimator = None
    if mode != "heuristic":
        from egograph.backend import make_estimator

        estimator = make_estimator(mode, cfg)

    writer = RunWriter(out, cfg, seq.name, mode, cfg.pipeline.tracker)
    sums: dict[str, float] = {}
    t_start = time.perf_counter()
    cameras: list[np.ndarray] = []
    try:
        frames = seq.frames(0, n)
        for frame, detections in _progress(frontend.process(frames), n, progress, seq.name):
            timings = dict(getattr(frontend, "last_timings_ms", {}) or {})
            result = tracker.step(frame, detections)
            timings.update(result.timings_ms)
            if estimator is not None:
                t0 = time.perf_counter()
                estimates = estimator.update(result)
                tracker.apply_estimates(estimates)
                result.T_world_camera = estimator.camera_pose(frame.index)
                result.tracks = tracker.states(frame.index)
                timings["backend"] = (time.perf_counter() - t0) * 1e3
            result.timings_ms = timings
            cameras.append(np.asarray(result.T_world_camera))
            writer.write_frame(result)
            for k, v in timings.items():
                sums[k] = sums.get(k, 0.0) + v

        backend_stats: dict = {}
        if estimator is not None:
            t0 = time.perf_counter()
            final = estimator.finalize()
            tracker.apply_estimates(final.objects)
            if final.cameras is not None and len(final.cameras) == len(cameras):
                cameras = list(final.cameras)
            if getattr(final, "per_frame", None):
                writer.rewrite_tracks(_rederive(out, final))
            backend_stats = dict(estimator.stats()) if hasattr(estimator, "stats") else {}
            backend_stats["finalize_ms"] = round((time.perf_counter() - t0) * 1e3, 3)
        summaries = tracker.summaries()
        camera_path = np.array([T[:3, 3] for T in cameras]) if cameras else np.zeros((0, 3))
        gt_map = read_mask_id_map(seq.root)
        writer.write_scene(summaries, num_frames=len(cameras), camera_path=camera_path, gt_map=gt_map)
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
            timings_ms={k: v / nf for k, v in sums.items()},
            backend_stats=backend_stats,
        )
        writer.write_summary(summary.to_dict())
    finally:
        writer.close()
    return summary


def _rederive(out: Path, final):
    """Per-frame lines of the offline mode: the first pass's lines with every
    object's pose replaced by the smoothed estimate at that frame."""
    from egograph.geometry import matrix_to_quat_wxyz
    from egograph.output.writer import read_tracks

    for line in read_tracks(out):
        i = int(line["frame"])
        per = final.per_frame[i] if i < len(final.per_frame) else {}
        if final.cameras is not None and i < len(final.cameras):
            line["T_world_camera"] = [float(v) for v in np.asarray(final.cameras[i]).reshape(-1)]
        for obj in line["objects"]:
            est = per.get(int(obj["id"]))
            if est is None:
                continue
            T = np.asarray(est.T_world_object)
            obj["center"] = [float(v) for v in T[:3, 3]]
            obj["quat_wxyz"] = [float(v) for v in matrix_to_quat_wxyz(T[:3, :3])]
            obj["extent"] = [float(v) for v in est.extent]
            cov = est.position_covariance
            obj["cov_center"] = None if cov is None else [[float(v) for v in r] for r in cov]
        yield line
