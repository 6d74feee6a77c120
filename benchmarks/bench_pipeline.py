"""Per-stage cost of ``egograph run`` on the synthetic ``apartment`` at 512x512.

    python benchmarks/bench_pipeline.py                      # 300 frames, modes heuristic + online
    python benchmarks/bench_pipeline.py --frames 100 --modes heuristic online online-slam offline

Generates the sequence once (cached like ``egograph bench`` does, under
``benchmarks/results/cache``), runs each mode in a fresh process (so the peak
RSS is that run's alone), and prints, per mode, the mean ms per frame of each
stage from ``RUN/summary.json`` ``timings_ms`` (mask filtering, lifting,
motion, appearance, association, update, merging, back end), the end-to-end
frames/s and the peak memory. Writes ``benchmarks/results/pipeline.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _run_one(seq: str, mode: str, out: str, overrides: dict) -> dict:
    """In a fresh process: one run, its summary and this process's peak RSS."""
    import resource

    from egograph.config import load_config
    from egograph.pipeline import run_sequence

    cfg = load_config(REPO / "configs" / "dense.toml", {"pipeline.mode": mode, **overrides})
    s = run_sequence(seq, cfg, out, progress=False)
    d = s.to_dict()
    d["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB
    return d


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="apartment")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--size", type=int, nargs=2, default=[512, 512], metavar=("W", "H"))
    p.add_argument("--modes", nargs="+", default=["heuristic", "online"])
    p.add_argument("--cache", type=Path, default=REPO / "benchmarks" / "results" / "cache")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "pipeline.json")
    args = p.parse_args(argv)

    from egograph.bench.runner import prepare_sequence
    from egograph.bench.suite import SequenceSpec

    spec = SequenceSpec(name=args.preset, preset=args.preset, seed=args.seed, frames=args.frames, size=tuple(args.size))
    print(f"sequence {spec.cache_key()} (generated once, cached in {args.cache})", flush=True)
    seq = prepare_sequence(spec, args.cache)

    results = {}
    with tempfile.TemporaryDirectory(prefix="egograph-bench-") as tmp:
        for mode in args.modes:
            with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
                results[mode] = pool.submit(_run_one, str(seq), mode, str(Path(tmp) / mode), {}).result()
            r = results[mode]
            print(f"{mode:12s} {r['frames']} frames  {r['fps']:.2f} frames/s  peak RSS {r['peak_rss_mb']:.0f} MB", flush=True)

    stages = []
    for r in results.values():
        stages += [k for k in r["timings_ms"] if k not in stages]
    width = max(len(s) for s in stages + ["end-to-end ms/frame"])
    print()
    print(f"{'ms per frame':{width}s} " + " ".join(f"{m:>12s}" for m in results))
    for s in stages:
        print(f"{s:{width}s} " + " ".join(f"{r['timings_ms'].get(s, float('nan')):12.2f}" for r in results.values()))
    print(f"{'end-to-end ms/frame':{width}s} " + " ".join(f"{1e3 / r['fps'] if r['fps'] else float('nan'):12.2f}" for r in results.values()))
    print(f"{'frames/s':{width}s} " + " ".join(f"{r['fps']:12.2f}" for r in results.values()))
    print(f"{'peak RSS MB':{width}s} " + " ".join(f"{r['peak_rss_mb']:12.0f}" for r in results.values()))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"sequence": spec.cache_key(), "runs": results}, indent=1) + "\n")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
