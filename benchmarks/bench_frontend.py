"""Front-end speed: ms/frame per stage and end-to-end frames/s.

    python benchmarks/bench_frontend.py [--frames 200] [--size 512] [--seq PATH] [--profile]
    python benchmarks/bench_frontend.py --motion-pr [--preset tabletop] [--frames 600] [--size 320]

Generates the synthetic ``apartment`` preset (seed 0) at SIZE x SIZE once
(cached under ``--cache``), then runs :class:`egograph.frontend.frontend.FrontEnd`
over it with each embedder (``histhog``, then the learned ``mobilenetv2``)
and prints the mean per-stage times (``FrontEnd.last_timings_ms``) and the
wall-clock frames/s (frames decoded before the timed loop). Targets on the
2-core reference machine: >= 15 frames/s without the learned embedder, >= 8
with it.

``--motion-pr`` instead prints motion-detection recall / precision against GT
(:func:`egograph.frontend.motion_eval.motion_pr`) for both motion windows.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def run(seq_path: Path, embedder: str, tracker: str, mode: str, frames: int, profile: bool) -> dict:
    from egograph.config import load_config
    from egograph.frontend.frontend import STAGES, FrontEnd
    from egograph.io.sequence import open_sequence

    seq = open_sequence(seq_path)
    cfg = load_config(None, {"appearance.embedder": embedder, "motion.tracker": tracker, "motion.mode": mode})
    fe = FrontEnd(cfg, seq.intrinsics)
    n = min(frames, len(seq))
    loaded = [seq.frame(i) for i in range(n)]  # decode outside the timed loop
    fe.embedder.embed(loaded[0].rgb, np.array([[0, 0, 32, 32]]))  # warm-up
    prof = None
    if profile:
        from pyinstrument import Profiler

        prof = Profiler()
        prof.start()
    per, dets = [], 0
    t0, c0 = time.perf_counter(), time.process_time()
    for _, d in fe.process(iter(loaded)):
        per.append(dict(fe.last_timings_ms))
        dets += len(d)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if prof is not None:
        prof.stop()
        print(prof.output_text(unicode=False, color=False, show_all=False))
    out = {s: float(np.mean([p[s] for p in per])) for s in STAGES}
    out["fps"] = n / wall
    out["cpu_ms"] = 1e3 * cpu / n  # CPU time of this process per frame (all threads): robust to a busy machine
    out["detections_per_frame"] = dets / n
    return out


def motion_figures(seq_path: Path, tracker: str) -> None:
    from egograph.config import load_config
    from egograph.frontend.frontend import FrontEnd
    from egograph.frontend.motion_eval import motion_pr
    from egograph.io.sequence import open_sequence

    seq = open_sequence(seq_path)
    gt = seq.ground_truth()
    for mode in ("lookahead", "causal"):
        cfg = load_config(None, {"appearance.embedder": "histhog", "motion.tracker": tracker, "motion.mode": mode})
        fe = FrontEnd(cfg, seq.intrinsics)
        pred = {}
        for frame, dets in fe.process(seq.frames()):
            for d in dets:
                pred[(frame.index, d.mask_id)] = d.moving
        print(f"{mode:<9} {motion_pr(pred, gt.frames).describe()}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--seq", type=Path, default=None, help="an existing sequence folder (skips generation)")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/egograph_bench"))
    ap.add_argument("--tracker", default="lk", choices=["lk", "dis", "lk+dis"])
    ap.add_argument("--mode", default="causal", choices=["causal", "lookahead"])
    ap.add_argument("--embedders", default="histhog,mobilenetv2")
    ap.add_argument("--profile", action="store_true", help="print a pyinstrument profile of each run")
    ap.add_argument("--preset", default="apartment")
    ap.add_argument("--motion-pr", action="store_true", help="print motion recall/precision instead of timings")
    args = ap.parse_args()

    seq = args.seq
    if seq is None:
        seq = args.cache / f"{args.preset}_{args.size}_{args.frames}"
        if not (seq / "poses.txt").is_file():
            from egograph.synth import generate

            t = time.perf_counter()
            generate(args.preset, 0, seq, frames=args.frames, size=(args.size, args.size), progress=False)
            print(f"generated {seq} in {time.perf_counter() - t:.1f} s")
    if args.motion_pr:
        motion_figures(seq, args.tracker)
        return
    print(f"sequence {seq}, {args.frames} frames, tracker {args.tracker}, mode {args.mode}")
    import os

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (wall-clock figures assume an idle machine)")
    print(f"{'embedder':<12} {'mask_filter':>11} {'lifting':>8} {'motion':>8} {'appearance':>10} {'fps':>6} "
          f"{'cpu ms/frame':>12} {'dets/frame':>10}")
    for emb in args.embedders.split(","):
        r = run(seq, emb, args.tracker, args.mode, args.frames, args.profile)
        print(f"{emb:<12} {r['mask_filter']:>9.1f}ms {r['lifting']:>6.1f}ms {r['motion']:>6.1f}ms "
              f"{r['appearance']:>8.1f}ms {r['fps']:>6.1f} {r['cpu_ms']:>12.1f} {r['detections_per_frame']:>10.1f}")


if __name__ == "__main__":
    main()
