"""Association + merging time per frame vs the number of objects in the map.

A synthetic map of N box-shaped objects (shells of ~1 cm points) spread over a
floor whose area grows with N (constant density, as a larger home has more
objects), a camera that sees the ~30 objects nearest to it each frame (partial
views: one face missing, 2 mm noise). The tracker is primed with every object,
then timed over ``--frames`` frames. With the spatial index, the time should be
nearly flat in N. Stage times are CPU time of this process (``time.process_time``),
since the machine may be shared; ``step wall`` is wall-clock time.

    python benchmarks/bench_association.py [--objects 50 200 800] [--frames 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from egograph.config import Config
from egograph.frontend.boxes import box_pca
from egograph.observations import Detection
from egograph.tracking.tracker import Tracker
from egograph.types import CameraIntrinsics, Frame

K = CameraIntrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)
DENSITY = 1.5  # objects per m^2 of floor


def shell_points(extent: np.ndarray, step: float = 0.01) -> np.ndarray:
    """Points on the surface of an axis-aligned box centred at 0."""
    h = extent / 2
    g = [np.arange(-h[a], h[a] + 1e-9, step) for a in range(3)]
    faces = []
    for a in range(3):
        b, c = [k for k in range(3) if k != a]
        B, C = np.meshgrid(g[b], g[c], indexing="ij")
        for s in (-1.0, 1.0):
            P = np.zeros((B.size, 3))
            P[:, a], P[:, b], P[:, c] = s * h[a], B.ravel(), C.ravel()
            faces.append((a, s, P))
    return faces


def make_map(n: int, rng: np.random.Generator):
    side = np.sqrt(n / DENSITY)
    objs = []
    for k in range(n):
        extent = rng.uniform(0.06, 0.3, 3)
        c = np.array([*rng.uniform(0, side, 2), rng.uniform(0.0, 1.5)])
        yaw = rng.uniform(0, np.pi)
        R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        emb = rng.normal(size=64)
        objs.append((c, R, shell_points(extent), emb / np.linalg.norm(emb)))
    return objs, side


def detection(obj, k: int, rng: np.random.Generator) -> Detection:
    c, R, faces, emb = obj
    drop = rng.integers(len(faces))
    P = np.concatenate([f[2] for i, f in enumerate(faces) if i != drop]) @ R.T + c
    P = P + rng.normal(scale=0.002, size=P.shape)
    q = emb + rng.normal(scale=0.05, size=emb.shape)
    return Detection(mask_id=k + 1, pixel_count=len(P), bbox_2d=(0, 0, 1, 1), points=P, box=box_pca(P),
                     embedding=q / np.linalg.norm(q))


def frame(i: int, cam: np.ndarray) -> Frame:
    T = np.eye(4)
    T[:3, 3] = cam
    return Frame(i, i * 33_000_000, np.zeros((1, 1, 3), np.uint8), T, K)


def run(n: int, frames: int, per_frame: int, seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    objs, side = make_map(n, rng)
    centres = np.array([o[0] for o in objs])
    tr = Tracker(Config())
    tr.clock = time.process_time
    # prime: every object once, per_frame at a time
    order = np.argsort(centres[:, 0] + 1e-3 * centres[:, 1])
    fi = 0
    for s in range(0, n, per_frame):
        tr.step(frame(fi, np.zeros(3)), [detection(objs[k], k, rng) for k in order[s : s + per_frame]])
        fi += 1
    n_tracks = len(tr.tracks)
    sums = {"association": 0.0, "update": 0.0, "merging": 0.0}
    wall = 0.0
    for _ in range(frames):
        cam = np.array([*rng.uniform(0, side, 2), 1.5])
        near = np.argsort(np.linalg.norm(centres[:, :2] - cam[:2], axis=1))[:per_frame]
        dets = [detection(objs[k], k, rng) for k in near]
        t0 = time.perf_counter()
        r = tr.step(frame(fi, cam), dets)
        wall += time.perf_counter() - t0
        fi += 1
        for key in sums:
            sums[key] += r.timings_ms[key]
    out = {k: v / frames for k, v in sums.items()}
    out["step"] = wall / frames * 1e3
    out["tracks"] = n_tracks
    out["tracks_end"] = len(tr.tracks)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", type=int, nargs="+", default=[50, 200, 800])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--per-frame", type=int, default=30, help="detections per frame")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print("CPU ms per frame,", args.per_frame, "detections per frame")
    print(f"{'objects':>8} {'tracks':>7} {'assoc':>8} {'merge':>8} {'assoc+merge':>12} {'update':>8} {'step wall':>10}")
    rows = []
    for n in args.objects:
        r = run(n, args.frames, args.per_frame, args.seed)
        rows.append((n, r))
        am = r["association"] + r["merging"]
        print(f"{n:>8} {r['tracks']:>7} {r['association']:>8.2f} {r['merging']:>8.2f} {am:>12.2f} "
              f"{r['update']:>8.2f} {r['step']:>10.2f}")
    base = rows[0][1]["association"] + rows[0][1]["merging"]
    for n, r in rows[1:]:
        print(f"ratio assoc+merge {n} / {rows[0][0]} objects: {(r['association'] + r['merging']) / base:.2f}")


if __name__ == "__main__":
    main()
