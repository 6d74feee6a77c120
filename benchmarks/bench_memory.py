"""Peak memory of long runs: does RSS grow with sequence length beyond the map?

Drives the real tracker (Eq. 4-6), the GTSAM back end (``online`` /
``online-slam``) and the run writer (``tracks.jsonl`` on disk) with synthetic
detections for 20,000 frames -- no rendering and no front end (rendering 20k
frames is too slow; the front end keeps a bounded window of ``Delta t``
frames whatever the length). The world: ``--objects`` static boxes on a ring
around a camera that walks a circle and turns (so every object leaves and
comes back into view, ~6 visible per frame), plus ``--movers`` objects that
are picked up for 60 frames every 500 frames (moving chains in the graph).
Each detection is 150 noisy points sampled in the object's box, its BOX_PCA
box and a fixed appearance vector with noise.

Reports VmRSS (current) and VmHWM (peak) from /proc/self/status at 2k, 10k
and 20k frames, ms/frame, and the sizes of what legitimately grows (factors,
keys). Run::

    python benchmarks/bench_memory.py                 # both modes, 20k frames
    python benchmarks/bench_memory.py --frames 3000 --modes online
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from egograph.config import load_config  # noqa: E402
from egograph.frontend.boxes import box_pca  # noqa: E402
from egograph.observations import Detection  # noqa: E402
from egograph.types import CameraIntrinsics, Frame  # noqa: E402

INTR = CameraIntrinsics(fx=200.0, fy=200.0, cx=159.5, cy=159.5, width=320, height=320)
RGB = np.zeros((2, 2, 3), np.uint8)  # the tracker never reads pixels


def proc_status_mib() -> tuple[float, float]:
    """(VmRSS, VmHWM) of this process in MiB."""
    vals = {}
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(("VmRSS:", "VmHWM:")):
                k, v = line.split(":")
                vals[k] = int(v.split()[0]) / 1024.0
    return vals["VmRSS"], vals["VmHWM"]


class World:
    """Static objects on a ring, a few hand-moved ones, a camera walking a circle."""

    def __init__(self, n_objects: int, n_movers: int, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.rng = np.random.default_rng(seed + 1)
        ang = np.sort(rng.uniform(0, 2 * np.pi, n_objects))
        rad = rng.uniform(2.0, 3.0, n_objects)
        self.centers = np.stack([rad * np.cos(ang), rad * np.sin(ang), rng.uniform(0.4, 1.6, n_objects)], axis=1)
        self.extents = rng.uniform(0.04, 0.2, (n_objects, 3))
        yaw = rng.uniform(-np.pi, np.pi, n_objects)
        c, s = np.cos(yaw), np.sin(yaw)
        self.R = np.zeros((n_objects, 3, 3))
        self.R[:, 0, 0], self.R[:, 0, 1], self.R[:, 1, 0], self.R[:, 1, 1], self.R[:, 2, 2] = c, -s, s, c, 1
        q = rng.normal(size=(n_objects, 64))
        self.embeddings = q / np.linalg.norm(q, axis=1, keepdims=True)
        self.movers = list(range(n_movers))  # the first objects get picked up

    def camera(self, t: int) -> np.ndarray:
        """T_world_camera (OpenCV axes: z forward, y down)."""
        phi = 2 * np.pi * t / 900.0
        pos = np.array([0.8 * np.cos(phi), 0.8 * np.sin(phi), 1.5])
        head = phi * 1.7 + 0.4 * np.sin(2 * np.pi * t / 230.0)
        z = np.array([np.cos(head), np.sin(head), -0.15])
        z /= np.linalg.norm(z)
        y = np.array([0.0, 0.0, -1.0])
        y = y - (y @ z) * z
        y /= np.linalg.norm(y)
        T = np.eye(4)
        T[:3, :3] = np.stack([np.cross(y, z), y, z], axis=1)
        T[:3, 3] = pos
        return T

    def step_movers(self, t: int, T_wc: np.ndarray) -> set[int]:
        """Objects held at frame t: 60 frames every 500, carried 0.5 m in front
        of the camera, then put down where they are."""
        held = set()
        for k, j in enumerate(self.movers):
            start = 250 + 500 * (t // 500) + 70 * k
            if start <= t < start + 60:
                held.add(j)
                self.centers[j] = T_wc[:3, 3] + 0.5 * T_wc[:3, 2] + 0.15 * T_wc[:3, 1]
        return held

    def detections(self, t: int, T_wc: np.ndarray) -> list[Detection]:
        held = self.step_movers(t, T_wc)
        d = self.centers - T_wc[:3, 3]
        dist = np.linalg.norm(d, axis=1)
        cos = (d @ T_wc[:3, 2]) / np.maximum(dist, 1e-9)
        vis = np.flatnonzero((cos > np.cos(np.radians(35))) & (dist < 3.5))
        dets = []
        for j in vis:
            # points on the box's surface (a random face coordinate pinned to +-1/2)
            u = self.rng.uniform(-0.5, 0.5, (150, 3))
            face = self.rng.integers(0, 3, 150)
            u[np.arange(150), face] = np.sign(u[np.arange(150), face]) * 0.5
            u *= self.extents[j]
            P = u @ self.R[j].T + self.centers[j] + self.rng.normal(0, 0.003, (150, 3))
            q = self.embeddings[j] + self.rng.normal(0, 0.05, 64)
            x0 = int(j * 7 % 280)
            dets.append(Detection(
                mask_id=int(j) + 1, pixel_count=int(4000 * np.prod(self.extents[j]) ** (2 / 3) / dist[j] ** 2) + 100,
                bbox_2d=(x0, 10, x0 + 30, 40), points=P, box=box_pca(P), embedding=q / np.linalg.norm(q),
                moving=j in held,
            ))
        return dets


def run(mode: str, frames: int, marks: list[int], n_objects: int, n_movers: int, pose_source: str = "auto") -> dict:
    from egograph.observations import FrameResult  # noqa: F401  (import cost outside the loop)
    from egograph.output.writer import RunWriter
    from egograph.tracking.tracker import Tracker

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "dense.toml",
                      {"pipeline.mode": mode, "loops.pose_source": pose_source})
    world = World(n_objects, n_movers)
    tracker = Tracker(cfg)
    estimator = None
    if mode != "heuristic":
        from egograph.backend import make_estimator

        estimator = make_estimator(mode, cfg)
    rows = []
    gc.collect()
    rss0, _ = proc_status_mib()
    with tempfile.TemporaryDirectory() as tmp:
        writer = RunWriter(Path(tmp) / "run", cfg, "bench-memory", mode, "egotrack3d")
        t0 = time.perf_counter()
        t_mark = t0
        last = 0
        for t in range(frames):
            T = world.camera(t)
            frame = Frame(index=t, timestamp_ns=t * 33_333_333, rgb=RGB, T_world_camera=T, intrinsics=INTR)
            result = tracker.step(frame, world.detections(t, T))
            if estimator is not None:
                tracker.apply_estimates(estimator.update(result))
                result.T_world_camera = estimator.camera_pose(t)
                result.tracks = tracker.states(t)
            writer.write_frame(result)
            if t + 1 in marks:
                rss, hwm = proc_status_mib()
                now = time.perf_counter()
                row = {
                    "frames": t + 1,
                    "rss_mib": round(rss, 1),
                    "peak_rss_mib": round(hwm, 1),
                    "tracks": len(tracker.tracks),
                    "ms_per_frame": round((now - t_mark) * 1e3 / (t + 1 - last), 2),
                }
                if estimator is not None:
                    st = estimator.stats()
                    row["factors"] = st.get("num_factors", st.get("window_factors"))
                    row["keys"] = st.get("num_keys", st.get("window_keys"))
                    row["layer_keys"] = len(estimator.layer.poses)
                    if "keyframes" in st:  # the keyframe graph (pose_source = open_loop)
                        row["keyframes"] = st["keyframes"]
                        row["keyframes_culled"] = st.get("keyframes_culled", 0)
                        row["obs_frame_entries"] = sum(len(f) for f, _ in estimator.layer.obs_frames.values())
                rows.append(row)
                print(f"  {mode:12s} {json.dumps(row)}", flush=True)
                t_mark, last = now, t + 1
        writer.close()
    return {"mode": mode, "rss_at_start_mib": round(rss0, 1), "rows": rows,
            "wall_s": round(time.perf_counter() - t0, 1)}


def growth(result: dict, target_kib: float) -> None:
    """Peak RSS at the last mark over the first (a ratio measured in one run)
    and the growth per frame between them, against the target: what may grow
    is the map (new tracks' points) and the camera path (3 x 128 B per frame
    in online-slam: input, estimate, correction; 128 B in online)."""
    rows = result["rows"]
    if len(rows) < 2:
        return
    a, b = rows[0], rows[-1]
    kib = (b["peak_rss_mib"] - a["peak_rss_mib"]) * 1024 / (b["frames"] - a["frames"])
    result["peak_ratio"] = round(b["peak_rss_mib"] / a["peak_rss_mib"], 3)
    result["kib_per_frame"] = round(kib, 2)
    result["target_kib_per_frame"] = target_kib
    verdict = "met" if kib <= target_kib else "NOT met"
    print(f"  {result['mode']:12s} peak {b['frames']} / {a['frames']} frames = {result['peak_ratio']:.3f}; "
          f"{kib:.2f} KiB/frame (target <= {target_kib} KiB/frame: {verdict})", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--modes", nargs="+", default=["online", "online-slam"])
    ap.add_argument("--objects", type=int, default=40)
    ap.add_argument("--movers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--pose-source", default="auto",
                    help="[loops] pose_source: open_loop runs online-slam's keyframe graph with loop closure")
    ap.add_argument("--marks", type=int, nargs="*", default=[2000, 10000, 20000], help="frames to report at")
    ap.add_argument("--target-kib-per-frame", type=float, default=1.0,
                    help="peak RSS growth per frame allowed between the first and last mark (the map + camera path)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    marks = sorted({m for m in (*args.marks, args.frames) if m <= args.frames})
    print(f"bench_memory: {args.frames} frames, {args.objects} objects ({args.movers} hand-moved), "
          f"tracker + back end + writer, synthetic detections")
    results = []
    for mode in args.modes:
        # a fresh process per mode would isolate the peaks; in one process the
        # later mode's peak includes the earlier one's high-water mark
        results.append(run(mode, args.frames, marks, args.objects, args.movers, args.pose_source))
        growth(results[-1], args.target_kib_per_frame)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
