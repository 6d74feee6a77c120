"""Synthetic generation speed: frames/s, ms/frame by stage, CPU time, peak memory.

    python benchmarks/bench_synth.py [--preset apartment] [--frames 300,1000] [--size 512x512]
                                     [--renderer auto|raster|raycast] [--profile]

Prints measured figures only (no pass/fail). Each frame count runs in a
fresh process, so its peak RSS is its own (flat memory: the same peak at
300 and 1000 frames). Generation is a pipeline of three threads, so the
stage times overlap and add up to more than the wall time:

- ``render``: scene updates and rendering (rasteriser or open3d ray casting);
- ``degrade``: masks_pred, noise models, sparse points, GT bookkeeping;
- ``write``: PNG/npy encoding and the GT files (writer thread);
- ``write_wait``: time the degrade stage waited for the writer.

``CPU`` is user + system time of the whole process (all threads) per
frame: on a shared machine it is the figure to compare, wall time depends
on the load (the load average is printed). The thread CPU time of each
stage gives the best wall time on idle cores: max(process CPU / cores,
busiest stage). ``--profile`` adds a profile of
the building blocks, each timed alone (process CPU time) on every 10th frame.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _cpu_s() -> float:
    self_, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return self_.ru_utime + self_.ru_stime + kids.ru_utime + kids.ru_stime


def run_one(preset: str, frames: int, size: tuple[int, int], seed: int, renderer: str) -> dict:
    """Generate once in this process; the figures as a dict."""
    from egograph.synth import generate

    with tempfile.TemporaryDirectory() as tmp:
        cpu0, t0 = _cpu_s(), time.perf_counter()
        info = generate(preset, seed, Path(tmp) / "seq", frames=frames, size=size, progress=False, renderer=renderer)
        wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
        size_mb = sum(p.stat().st_size for p in (Path(tmp) / "seq").rglob("*") if p.is_file()) / 1e6
    n = info.num_frames
    return {"frames": n, "objects": info.num_objects, "interactions": info.num_interactions,
            "fps": n / wall, "wall_ms": 1000 * wall / n, "cpu_ms": 1000 * cpu / n, "stages_ms": info.timings_ms,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "kb_per_frame": 1000 * size_mb / n,
            "load": os.getloadavg()[0]}


def profile(preset: str, frames: int, size: tuple[int, int], seed: int, renderer: str, every: int = 10) -> dict[str, float]:
    """CPU ms of each building block on every ``every``-th frame, each timed alone."""
    import cv2
    import numpy as np

    from egograph.io.sequence import box_to_json
    from egograph.synth.degrade import IdAllocator, degrade_masks
    from egograph.synth.generate import FAST_PNG, _PredIds, _render_frames, _StageClock, build, make_intrinsics, sample_points
    from egograph.synth.presets import resolve_options
    from egograph.synth.render import Renderer

    opts = resolve_options(preset, frames, size, {"renderer": renderer})
    layout, script = build(opts, seed, preset)
    intr = make_intrinsics(opts)
    renderer = Renderer(intr, backend=opts.renderer)
    rng = np.random.default_rng(0)
    ids = IdAllocator(40000)
    relabel = _PredIds(ids, rng)
    acc: dict[str, float] = {}

    def timed(key, fn, *a, **k):
        c0 = time.process_time()
        out = fn(*a, **k)
        acc[key] = acc.get(key, 0.0) + time.process_time() - c0
        return out

    stream = _render_frames(layout, script, renderer, _StageClock())
    n = 0
    for f in range(len(script)):
        rf = timed("render (whole stage)", next, stream)
        if f % every:
            continue
        n += 1
        if renderer.backend == "raycast":
            rays = timed("  pinhole rays", renderer.rays, rf.T_clean)
            timed("  static scene (cast_rays)", renderer.static.scene.cast_rays, rays)
        else:
            from egograph.synth.raster import rasterize

            st, T = renderer.static, rf.T_clean
            zbuf = np.full((intr.height, intr.width), np.inf)
            tri = np.zeros((intr.height, intr.width), np.int32)
            P = timed("  camera-frame vertices", lambda: (st.mesh.vertices - T[:3, 3]) @ T[:3, :3])
            timed("  static scene (rasterize)", rasterize, P, st.mesh.triangles, intr.fx, intr.fy, intr.cx, intr.cy,
                  zbuf, tri, 0)
        o = rf.out
        hand = o.hand > 0
        pred = timed("masks_pred (degrade_masks)", degrade_masks, o.instance, rng, ids, relabel=relabel, p_drop=0.12,
                     p_morph=0.5, p_split=0.08, p_merge=0.08, max_morph_px=3, min_area=20, exclude=hand)
        timed("sparse points", sample_points, o.depth, hand, renderer.rays_cam, rf.T_clean, opts.points_per_frame, rng)
        timed("visible counts", np.bincount, o.instance.ravel())
        images = {"rgb": cv2.cvtColor(o.rgb, cv2.COLOR_RGB2BGR), "depth": np.round(o.depth * 1000).astype(np.uint16),
                  "masks": o.instance.astype(np.uint16), "masks_pred": pred.astype(np.uint16), "hands": o.hand}
        for name, img in images.items():
            timed(f"PNG {name}", cv2.imencode, ".png", img, list(FAST_PNG))
            timed(f"PNG {name} (OpenCV default)", cv2.imencode, ".png", img)
        timed("box JSON, all boxes (uncached)", lambda: [box_to_json(i, b) for i, b in rf.boxes.items()])
    out = {k: 1000 * v / n for k, v in acc.items()}
    out["render (whole stage)"] = 1000 * acc["render (whole stage)"] / len(script)
    static = [k for k in out if k.startswith("  ")]
    out["  the rest: moving meshes, look-ups"] = out["render (whole stage)"] - sum(out[k] for k in static)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="apartment")
    ap.add_argument("--frames", default="300,1000", help="comma-separated frame counts, one process each")
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--renderer", default="auto", help="auto | raster | raycast")
    ap.add_argument("--profile", action="store_true", help="also profile the building blocks (CPU ms/frame)")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)  # internal: run one count, print JSON
    a = ap.parse_args()
    size = tuple(int(v) for v in a.size.lower().split("x"))
    if a.one:
        print(json.dumps(run_one(a.preset, a.one, size, a.seed, a.renderer)))
        return
    from egograph.synth.render import resolve_renderer

    print(f"preset {a.preset} at {size[0]}x{size[1]}, seed {a.seed}, renderer {resolve_renderer(a.renderer)}, "
          f"{os.cpu_count()} CPUs")
    for n in (int(v) for v in a.frames.split(",")):
        cmd = [sys.executable, __file__, "--one", str(n), "--preset", a.preset, "--size", a.size, "--seed", str(a.seed),
               "--renderer", a.renderer]
        r = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
        st = r["stages_ms"]
        print(f"{r['frames']} frames ({r['objects']} objects, {r['interactions']} interactions), load {r['load']:.1f}: "
              f"{r['fps']:.1f} frames/s, {r['wall_ms']:.1f} ms/frame wall, {r['cpu_ms']:.1f} ms/frame CPU, "
              f"peak RSS {r['peak_rss_mb']:.0f} MB, {r['kb_per_frame']:.0f} kB/frame")
        print("  stages, wall ms/frame (overlapping threads): "
              + ", ".join(f"{k} {st[k]:.1f}" for k in ("render", "degrade", "write", "write_wait")))
        cpu = {k: st[f"{k}_cpu"] for k in ("render", "degrade", "write")}
        bound = max(r["cpu_ms"] / 2, *cpu.values())  # 2 idle cores: total CPU / 2, or the busiest thread
        print("  stages, thread CPU ms/frame: " + ", ".join(f"{k} {v:.1f}" for k, v in cpu.items())
              + f"  -> on 2 idle cores at best {bound:.1f} ms/frame ({1000 / bound:.0f} frames/s)")
    if a.profile:
        print("profile, CPU ms/frame of each block timed alone (every 10th frame of 300):")
        for k, v in profile(a.preset, 300, size, a.seed, a.renderer).items():
            print(f"  {k:38s} {v:6.2f}")


if __name__ == "__main__":
    main()
