"""Front-end speed: ms/frame per stage and end-to-end frames/s.

    python benchmarks/bench_frontend.py [--frames 200] [--size 512] [--seq PATH] [--profile] [--set KEY=VALUE]
    python benchmarks/bench_frontend.py --motion-pr [--preset tabletop] [--frames 600] [--size 320] [--regenerate]

Generates the synthetic ``apartment`` preset (seed 0) at SIZE x SIZE once
(cached under ``--cache``), then runs :class:`egograph.frontend.frontend.FrontEnd`
over it with each embedder (``histhog``, then the learned ``mobilenetv2``)
and prints the mean per-stage times (``FrontEnd.last_timings_ms``) and the
wall-clock frames/s (frames decoded before the timed loop), and the same
per stage in CPU time of the process (``FrontEnd.last_cpu_ms``; on a busy
shared machine wall-clock time mostly measures the other processes).
Targets on the 2-core reference machine: >= 15 frames/s without the learned
embedder, >= 8 with it. ``--profile`` prints a pyinstrument profile of each run.

``--embed-quality histhog:64,mobilenetv2:112,mobilenetv2:64`` prints how well
each embedder (and crop size) re-identifies objects across frames.

``--motion-pr`` instead prints motion-detection recall / precision against GT
(:func:`egograph.frontend.motion_eval.motion_pr`) for both motion windows,
with wall and CPU ms per frame and why each missed moving (object, frame)
pair was missed. The synthetic sequence is cached by preset, size and frame
count: pass ``--regenerate`` after a change to the generator.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def _overrides(pairs: list[str]) -> dict:
    """``--set key=value`` pairs (value parsed as TOML: numbers, booleans, "strings")."""
    import tomllib

    out = {}
    for kv in pairs:
        k, _, v = kv.partition("=")
        try:
            out[k.strip()] = tomllib.loads(f"v = {v.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[k.strip()] = v.strip()
    return out


def run(seq_path: Path, embedder: str, tracker: str, mode: str, frames: int, profile: bool,
        extra: dict | None = None) -> dict:
    from egograph.config import load_config
    from egograph.frontend.frontend import STAGES, FrontEnd
    from egograph.io.sequence import open_sequence

    seq = open_sequence(seq_path)
    cfg = load_config(None, {"appearance.embedder": embedder, "motion.tracker": tracker, "motion.mode": mode,
                             **(extra or {})})
    fe = FrontEnd(cfg, seq.intrinsics)
    n = min(frames, len(seq))
    loaded = [seq.frame(i) for i in range(n)]  # decode outside the timed loop
    fe.embedder.embed(loaded[0].rgb, np.array([[0, 0, 32, 32]]))  # warm-up
    prof = None
    if profile:
        from pyinstrument import Profiler

        prof = Profiler()
        prof.start()
    per, per_cpu, dets = [], [], 0
    t0, c0 = time.perf_counter(), time.process_time()
    for _, d in fe.process(iter(loaded)):
        per.append(dict(fe.last_timings_ms))
        per_cpu.append(dict(fe.last_cpu_ms))
        dets += len(d)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if prof is not None:
        prof.stop()
        print(prof.output_text(unicode=False, color=False, show_all=False))
    out = {s: float(np.mean([p[s] for p in per])) for s in STAGES}
    out.update({"cpu_" + s: float(np.mean([p[s] for p in per_cpu])) for s in STAGES})
    out["fps"] = n / wall
    out["cpu_ms"] = 1e3 * cpu / n  # CPU time of this process per frame (all threads): robust to a busy machine
    out["detections_per_frame"] = dets / n
    return out


def motion_figures(seq_path: Path, tracker: str, extra: dict | None = None) -> None:
    from egograph.config import load_config
    from egograph.frontend.frontend import FrontEnd
    from egograph.frontend.motion_eval import gt_moving_flags, motion_pr
    from egograph.io.sequence import open_sequence

    seq = open_sequence(seq_path)
    gt = seq.ground_truth()
    flags = gt_moving_flags(gt.frames)
    for mode in ("lookahead", "causal"):
        cfg = load_config(None, {"appearance.embedder": "histhog", "motion.tracker": tracker, "motion.mode": mode,
                                 **(extra or {})})
        fe = FrontEnd(cfg, seq.intrinsics)
        pred, score, near = {}, {}, {}
        wall = cpu = 0.0
        it = fe.process(seq.frames())
        while True:
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                frame, dets = next(it)  # decoding included
            except StopIteration:
                break
            wall, cpu = wall + time.perf_counter() - t0, cpu + time.process_time() - c0
            for d in dets:
                key = (frame.index, d.mask_id)
                pred[key] = d.moving
                score[key] = d.motion_score
                if flags.get(key):
                    z = frame.depth[frame.mask == d.mask_id]
                    near[key] = bool(np.any((z > 0) & (z < cfg.motion.max_point_depth_m)))
        n = len(seq)
        print(f"{mode:<9} {motion_pr(pred, gt.frames).describe()}  "
              f"[{1e3 * wall / n:.1f} ms/frame wall, {1e3 * cpu / n:.1f} ms/frame CPU, decoding included]")
        why = dict.fromkeys(["no detection (mask filtered)", "no pixel within 1 m", "no tracked point",
                             "m or |d| below tau"], 0)
        for key, g in flags.items():
            if g and not pred.get(key, False):
                if key not in score:
                    why["no detection (mask filtered)"] += 1
                elif not near[key]:
                    why["no pixel within 1 m"] += 1
                elif score[key] == 0.0:
                    why["no tracked point"] += 1
                else:
                    why["m or |d| below tau"] += 1
        print(f"{'':<9} misses: " + ", ".join(f"{k} {v}" for k, v in why.items()))


def embed_quality(seq_path: Path, embedders: list[tuple[str, int]], step: int = 4, min_gap: int = 8) -> None:
    """Re-identification quality of each ``(embedder, crop size)``: the GT
    masks of every ``step``-th frame are embedded; for each embedding, is its
    most similar embedding from frames at least ``min_gap`` apart the same
    object (top-1), and the AUC of same-object vs other-object cosine
    similarities over those pairs; plus the CPU ms per frame of embedding."""
    from egograph.config import AppearanceConfig, load_config
    from egograph.frontend.appearance import make_embedder
    from egograph.frontend.masks import filter_masks
    from egograph.io.sequence import open_sequence

    seq = open_sequence(seq_path)
    cfg = load_config(None, {})
    frames = [seq.frame(i) for i in range(0, len(seq), step)]
    masks = [filter_masks(f.mask, f.depth, cfg.mask_filter, f.hand_mask, f.index, None) for f in frames]
    for name, size in embedders:
        emb = make_embedder(AppearanceConfig(embedder=name, crop_size=size))
        emb.embed(frames[0].rgb, np.array([[0, 0, 32, 32]]))  # warm-up
        Q, ids, ts = [], [], []
        c0 = time.process_time()
        for f, m in zip(frames, masks):
            if len(m):
                Q.append(emb.embed(f.rgb, m.bbox_2d, [m.labels[y0:y1, x0:x1] == k + 1 for k, (x0, y0, x1, y1)
                                                      in enumerate(m.bbox_2d)]))
                ids.append(m.ids)
                ts.append(np.full(len(m.ids), f.index))
        cpu = 1e3 * (time.process_time() - c0) / len(frames)
        Q, ids, ts = np.concatenate(Q), np.concatenate(ids), np.concatenate(ts)
        S = Q @ Q.T
        other = np.abs(ts[:, None] - ts[None, :]) >= min_gap
        same = ids[:, None] == ids[None, :]
        has = (same & other).any(axis=1)
        top1 = ids[np.argmax(np.where(other, S, -np.inf), axis=1)] == ids
        pos, neg = S[same & other], S[~same & other]
        r = np.argsort(np.argsort(np.concatenate([pos, neg]))) + 1.0
        auc = (r[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg))
        print(f"{name:<12} crop {size:>4}: re-id top-1 {100 * top1[has].mean():5.1f}%  same/other AUC {auc:.3f}  "
              f"{cpu:6.1f} CPU ms/frame ({len(Q) / len(frames):.1f} crops/frame)")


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
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override, e.g. --set appearance.crop_size=64 (repeatable)")
    ap.add_argument("--regenerate", action="store_true", help="regenerate the cached synthetic sequence")
    ap.add_argument("--embed-quality", default="", metavar="NAME:SIZE,...",
                    help="print re-identification quality instead, e.g. histhog:64,mobilenetv2:112,mobilenetv2:64")
    args = ap.parse_args()
    extra = _overrides(args.set)

    seq = args.seq
    if seq is None:
        seq = args.cache / f"{args.preset}_{args.size}_{args.frames}"
        if args.regenerate or not (seq / "poses.txt").is_file():
            import shutil

            from egograph.synth import generate

            shutil.rmtree(seq, ignore_errors=True)
            t = time.perf_counter()
            generate(args.preset, 0, seq, frames=args.frames, size=(args.size, args.size), progress=False)
            print(f"generated {seq} in {time.perf_counter() - t:.1f} s")
    if args.embed_quality:
        print(f"sequence {seq}: GT masks of every 4th frame, matches across frames >= 8 apart")
        embed_quality(seq, [(e.split(":")[0], int(e.split(":")[1]) if ":" in e else 64)
                            for e in args.embed_quality.split(",")])
        return
    if args.motion_pr:
        print(f"sequence {seq}, tracker {args.tracker}, overrides {extra or 'none'}")
        motion_figures(seq, args.tracker, extra)
        return
    print(f"sequence {seq}, {args.frames} frames, tracker {args.tracker}, mode {args.mode}, "
          f"overrides {extra or 'none'}")
    import os

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (wall-clock figures assume an idle machine; "
          "CPU ms are this process's CPU time, all threads)")
    print(f"{'embedder':<12} {'':<4} {'mask_filter':>11} {'lifting':>8} {'motion':>8} {'appearance':>10} "
          f"{'fps':>6} {'ms/frame':>9} {'dets/frame':>10}")
    for emb in args.embedders.split(","):
        r = run(seq, emb, args.tracker, args.mode, args.frames, args.profile, extra)
        print(f"{emb:<12} {'wall':<4} {r['mask_filter']:>9.1f}ms {r['lifting']:>6.1f}ms {r['motion']:>6.1f}ms "
              f"{r['appearance']:>8.1f}ms {r['fps']:>6.1f} {1e3 / r['fps']:>9.1f} {r['detections_per_frame']:>10.1f}")
        print(f"{'':<12} {'cpu':<4} {r['cpu_mask_filter']:>9.1f}ms {r['cpu_lifting']:>6.1f}ms "
              f"{r['cpu_motion']:>6.1f}ms "
              f"{r['cpu_appearance']:>8.1f}ms {1e3 / r['cpu_ms']:>6.1f} {r['cpu_ms']:>9.1f}   (fps = 1000 / CPU ms)")


if __name__ == "__main__":
    main()
