"""Synthetic generation speed: frames/s, ms/frame by stage, peak memory.

    python benchmarks/bench_synth.py [--preset apartment] [--frames 300] [--size 512x512]

Prints measured figures only (no pass/fail). ``render`` covers scene
updates and ray casting, ``degrade`` the noise models, masks_pred, points
and GT bookkeeping, ``write_wait`` the time the generator waited for the
PNG-writer thread (encoding overlaps rendering).
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
import tracemalloc
from pathlib import Path

from egograph.synth import generate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="apartment")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tracemalloc", action="store_true", help="also trace Python allocations (slower)")
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        if a.tracemalloc:
            tracemalloc.start()
        t0 = time.perf_counter()
        cpu0 = time.process_time()
        info = generate(a.preset, a.seed, Path(tmp) / "seq", frames=a.frames, size=(w, h), progress=False)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        size_mb = sum(p.stat().st_size for p in (Path(tmp) / "seq").rglob("*") if p.is_file()) / 1e6
        peak_py = tracemalloc.get_traced_memory()[1] / 1e6 if a.tracemalloc else float("nan")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"preset {a.preset}  {info.num_frames} frames at {w}x{h}, {info.num_objects} objects, "
          f"{info.num_interactions} interactions")
    print(f"generation: {info.num_frames / wall:.1f} frames/s  ({1000 * wall / info.num_frames:.1f} ms/frame wall, "
          f"{1000 * cpu / info.num_frames:.1f} ms/frame CPU)")
    print("per frame: " + ", ".join(f"{k} {v:.1f} ms" for k, v in info.timings_ms.items()))
    print(f"peak RSS {rss:.0f} MB" + (f", peak traced Python allocations {peak_py:.0f} MB" if a.tracemalloc else ""))
    print(f"output {size_mb:.1f} MB ({size_mb / info.num_frames * 1000:.0f} kB/frame)")


if __name__ == "__main__":
    main()
