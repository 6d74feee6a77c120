"""Back-end and association cost vs number of objects and sequence length.

    python benchmarks/bench_scaling.py            # objects 50/200/800, lengths 1k/3k/10k frames
    python benchmarks/bench_scaling.py --quick    # objects 50/200/800 at 300 frames, lengths 300/1k/3k

No rendering: the back end is driven with the back-end engineer's synthetic
problem generator (``egograph.backend.synthetic.make_problem``: tracker
output with ~30 observations per frame and a few carried objects), the
tracker with synthetic :class:`~egograph.observations.Detection` s of objects
around a camera walking a loop (point clouds sampled in each object's box,
random unit embeddings). Prints per-frame cost (median / p95 ms) per sweep
point and the flatness ratio of the online cost over the sequence (median of
the last 10 % of frames / median of the 10 % before the middle: ~1 means flat). Writes
``benchmarks/results/scaling.json`` and ``benchmarks/results/scaling.png``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def flatness(ms: np.ndarray) -> float:
    """median(last 10 % of frames) / median(the 10 % before the middle): ~1
    when the per-frame cost does not grow with the sequence (the first half
    is skipped: the map is still being discovered there)."""
    n = len(ms)
    k = max(n // 10, 1)
    a = ms[max(n // 2 - k, 0) : max(n // 2, 1)]
    b = ms[-k:]
    return float(np.median(b) / max(np.median(a), 1e-9))


def stats(ms: np.ndarray) -> dict:
    return {
        "frames": int(len(ms)),
        "median_ms": round(float(np.median(ms)), 3),
        "p95_ms": round(float(np.percentile(ms, 95)), 3),
        "mean_ms": round(float(np.mean(ms)), 3),
        "flatness": round(flatness(ms), 3),
    }


# --------------------------------------------------------------------------- back end


def backend_run(n_frames: int, n_objects: int, mode: str = "online", seed: int = 0) -> dict:
    from egograph.backend import make_estimator
    from egograph.backend.synthetic import make_problem
    from egograph.config import load_config

    cfg = load_config(REPO / "configs" / "dense.toml", {"pipeline.mode": mode})
    n_moving = max(2, n_objects // 40)
    prob = make_problem(n_frames=n_frames, n_static=n_objects - n_moving, n_moving=n_moving, obs_per_frame=30,
                        seed=seed, room=max(4.0, 4.0 * np.sqrt(n_objects / 200)), move_frames=60)
    est = make_estimator(mode, cfg)
    ms = np.empty(n_frames)
    for i, r in enumerate(prob.results):
        t0 = time.perf_counter()
        est.update(r)
        est.camera_pose(r.frame_index)
        ms[i] = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    est.finalize()
    fin = (time.perf_counter() - t0) * 1e3
    return {"objects": n_objects, "mode": mode, **stats(ms), "finalize_ms": round(fin, 1), "rss_mb": round(rss_mb(), 1),
            "curve": ms.tolist()}


# --------------------------------------------------------------------------- tracker (association)


class DetectionWorld:
    """``n_objects`` boxes in a room; a camera on a loop sees the ``per_frame``
    nearest ones in front of it, each as a Detection with a point cloud
    sampled in its (jittered) box and a fixed unit embedding."""

    def __init__(self, n_objects: int, per_frame: int = 30, points: int = 150, seed: int = 0):
        from scipy.spatial.transform import Rotation

        rng = np.random.default_rng(seed)
        self.rng = rng
        room = max(4.0, 4.0 * np.sqrt(n_objects / 200))
        ang = rng.uniform(0, 2 * np.pi, n_objects)
        rad = rng.uniform(1.0, room, n_objects)
        self.centers = np.stack([rad * np.cos(ang), rad * np.sin(ang), rng.uniform(0.3, 1.8, n_objects)], axis=1)
        self.rots = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi, (n_objects, 1))).as_matrix()
        self.extents = rng.uniform(0.05, 0.4, (n_objects, 3))
        emb = rng.normal(size=(n_objects, 64))
        self.emb = emb / np.linalg.norm(emb, axis=1, keepdims=True)
        self.per_frame = per_frame
        self.points = points
        self.n = n_objects

    def frame(self, index: int):
        from egograph.types import CameraIntrinsics, Frame

        T = _loop_pose(index)
        K = CameraIntrinsics(200.0, 200.0, 64.0, 48.0, 128, 96)
        return Frame(index, int(index * 1e9 / 30), np.zeros((96, 128, 3), np.uint8), T, K)

    def detections(self, frame, ids: np.ndarray | None = None):
        from egograph.observations import Detection
        from egograph.types import OrientedBox

        if ids is None:
            T_cw = np.linalg.inv(frame.T_world_camera)
            pc = self.centers @ T_cw[:3, :3].T + T_cw[:3, 3]
            score = np.where(pc[:, 2] > 0.3, np.linalg.norm(pc, axis=1), np.inf)
            ids = np.argsort(score)[: self.per_frame]
            ids = ids[np.isfinite(score[ids])]
        dets = []
        for j in ids:
            u = self.rng.uniform(-0.5, 0.5, (self.points, 3)) * self.extents[j]
            c = self.centers[j] + self.rng.normal(0, 0.005, 3)
            P = u @ self.rots[j].T + c
            box = OrientedBox(c, self.rots[j].copy(), self.extents[j].copy())
            dets.append(Detection(mask_id=int(j) + 1, pixel_count=500, bbox_2d=(0, 0, 10, 10), points=P, box=box,
                                  embedding=self.emb[j].copy()))
        return dets


def _loop_pose(index: int) -> np.ndarray:
    """The camera of frame ``index``: a 20 s loop of radius 1 m at 1.5 m height,
    looking outward and slightly down (OpenCV axes, z up world)."""
    a = 2 * np.pi * (index / 30.0) / 20.0
    fwd = np.array([np.cos(a), np.sin(a), -0.2])
    fwd /= np.linalg.norm(fwd)
    x = np.cross([0.0, 0.0, -1.0], fwd)
    x /= np.linalg.norm(x)
    y = np.cross(fwd, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, fwd], axis=1)
    T[:3, 3] = [np.cos(a), np.sin(a), 1.5]
    return T


def tracker_run(n_frames: int, n_objects: int, seed: int = 0) -> dict:
    """Every object enters the map first (30 per frame), then ``n_frames``
    measured frames of the camera loop."""
    from egograph.config import load_config
    from egograph.tracking.tracker import Tracker

    cfg = load_config(REPO / "configs" / "dense.toml", {"pipeline.mode": "heuristic"})
    world = DetectionWorld(n_objects, seed=seed)
    tr = Tracker(cfg)
    order = np.arange(n_objects)
    for k, start in enumerate(range(0, n_objects, 30)):
        tr.step(world.frame(k), world.detections(world.frame(k), order[start : start + 30]))
    off = (n_objects + 29) // 30
    assoc = np.empty(n_frames)
    total = np.empty(n_frames)
    for i in range(n_frames):
        f = world.frame(off + i)
        dets = world.detections(f)
        t0 = time.perf_counter()
        r = tr.step(f, dets)
        total[i] = (time.perf_counter() - t0) * 1e3
        assoc[i] = r.timings_ms.get("association", np.nan)
    return {"objects": n_objects, "tracks": len(tr.tracks), "association": stats(assoc), "step": stats(total),
            "rss_mb": round(rss_mb(), 1), "curve": assoc.tolist()}


def length_ratio(runs: list[dict], key: str) -> dict | None:
    """The median per-frame cost of the longest run over that of the 1000-frame
    run (the shortest when there is none): issue 16's "1k vs 10k frames"."""
    if len(runs) < 2:
        return None
    def med(r):
        return r[key] if key == "median_ms" else r[key]["median_ms"]
    base = next((r for r in runs if len(r["curve"]) == 1000), min(runs, key=lambda r: len(r["curve"])))
    long_ = max(runs, key=lambda r: len(r["curve"]))
    return {"short": len(base["curve"]), "long": len(long_["curve"]), "ratio": round(med(long_) / max(med(base), 1e-9), 3)}


# --------------------------------------------------------------------------- main


def _plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    objs = [r["objects"] for r in res["backend_objects"]]
    ax[0].plot(objs, [r["median_ms"] for r in res["backend_objects"]], "o-", label="back end (online) median")
    ax[0].plot(objs, [r["p95_ms"] for r in res["backend_objects"]], "o--", label="back end (online) p95")
    ax[0].plot(objs, [r["association"]["median_ms"] for r in res["tracker_objects"]], "s-", label="association median")
    ax[0].plot(objs, [r["step"]["median_ms"] for r in res["tracker_objects"]], "s--", label="tracker step median")
    ax[0].set(xscale="log", yscale="log", xlabel="objects in the map", ylabel="ms per frame", title="cost vs objects")
    ax[0].set_xticks(objs, [str(o) for o in objs])
    ax[0].xaxis.set_minor_locator(matplotlib.ticker.NullLocator())  # only the swept counts on the axis
    ax[0].legend(fontsize=8)
    for key, a, title in (("backend_length", ax[1], "back end (online) per frame"),
                          ("tracker_length", ax[2], "association per frame")):
        for r in res[key]:
            y = np.asarray(r["curve"])
            w = max(len(y) // 25, 5)
            smooth = np.convolve(y, np.ones(w) / w, mode="valid")
            a.plot(np.arange(len(smooth)) + w // 2, smooth, label=f"{len(y)} frames")
        a.set(xlabel="frame", ylabel="ms (running mean)", title=title + f", {res[key][0]['objects']} objects")
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="shorter sequences (300/1k/3k frames)")
    p.add_argument("--objects", type=int, nargs="+", default=[50, 200, 800])
    p.add_argument("--lengths", type=int, nargs="+", default=None)
    p.add_argument("--length-objects", type=int, default=200, help="objects in the map for the length sweep")
    p.add_argument("--object-frames", type=int, default=None, help="frames per point of the object sweep")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    args = p.parse_args(argv)
    lengths = args.lengths or ([300, 1000, 3000] if args.quick else [1000, 3000, 10000])
    obj_frames = args.object_frames or (300 if args.quick else 1000)
    res: dict = {"machine": f"{platform.processor() or platform.machine()}, {platform.python_version()}",
                 "backend_objects": [], "backend_length": [], "tracker_objects": [], "tracker_length": []}

    print(f"back end (online, iSAM2) vs objects, {obj_frames} frames, 30 observations/frame")
    for n in args.objects:
        r = backend_run(obj_frames, n)
        res["backend_objects"].append(r)
        print(f"  {n:5d} objects: median {r['median_ms']:7.2f} ms  p95 {r['p95_ms']:7.2f} ms  "
              f"finalize {r['finalize_ms']:8.1f} ms  RSS {r['rss_mb']:.0f} MB")
    print(f"back end (online) vs sequence length, {args.length_objects} objects")
    for L in lengths:
        r = backend_run(L, args.length_objects)
        res["backend_length"].append(r)
        print(f"  {L:6d} frames: median {r['median_ms']:7.2f} ms  p95 {r['p95_ms']:7.2f} ms  "
              f"flatness (last 10% / middle) {r['flatness']:.2f}")
    print(f"tracker (association, Eq. 4) vs objects, {obj_frames} frames, 30 detections/frame")
    for n in args.objects:
        r = tracker_run(obj_frames, n)
        res["tracker_objects"].append(r)
        a, s = r["association"], r["step"]
        print(f"  {n:5d} objects ({r['tracks']} tracks): association median {a['median_ms']:7.2f} ms  "
              f"p95 {a['p95_ms']:7.2f} ms; whole step median {s['median_ms']:7.2f} ms")
    print(f"tracker vs sequence length, {args.length_objects} objects")
    for L in lengths:
        r = tracker_run(L, args.length_objects)
        res["tracker_length"].append(r)
        a = r["association"]
        print(f"  {L:6d} frames: association median {a['median_ms']:7.2f} ms  flatness {a['flatness']:.2f}")
    res["length_ratio"] = {"backend": length_ratio(res["backend_length"], "median_ms"),
                           "association": length_ratio(res["tracker_length"], "association"),
                           "tracker_step": length_ratio(res["tracker_length"], "step")}
    lr = res["length_ratio"]
    if lr["backend"] is not None:
        print(f"per-frame median, {lr['backend']['long']} vs {lr['backend']['short']} frames (target <= 1.2): "
              f"back end {lr['backend']['ratio']:.2f}, association {lr['association']['ratio']:.2f}, "
              f"tracker step {lr['tracker_step']['ratio']:.2f}")
    from egograph.output.atomic import atomic_path, atomic_write_text

    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "scaling.json", json.dumps(res) + "\n")
    with atomic_path(args.out / "scaling.png", suffix=".png") as tmp:
        _plot(res, tmp)
    print(f"wrote {args.out / 'scaling.json'} and {args.out / 'scaling.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
