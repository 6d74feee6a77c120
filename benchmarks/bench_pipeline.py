"""How far ``egograph run`` is from the cost of reading its input (issue 16).

    python benchmarks/bench_pipeline.py                     # demo 512x512 + 320x240, 300 frames, 4 modes
    python benchmarks/bench_pipeline.py --frames 60 --size 320x240 --modes heuristic online
    python benchmarks/bench_pipeline.py --profile online --profile-frames 120   # + a pyinstrument profile

For each sequence (synthetic ``apartment``, seed 0, generated once and cached
under ``benchmarks/results/cache`` like ``egograph bench`` does), in ONE run
of this script:

- the **I/O floor**: a fresh process reads every frame the pipeline reads
  (``read_frame``: RGB, depth and mask PNGs, decoded, plus the pose) -- once
  to warm the page cache, then timed;
- each **mode** (heuristic, online, online-slam, offline): ``egograph run``
  in a fresh process (``python -m egograph.cli run ... --quiet``), start-up
  and the final writes included, timed from outside; the child reports its
  CPU time (user + system, all threads, its front-end worker process
  included, and the main process's alone), its peak RSS (``VmHWM``; the
  worker's apart) and the time from
  its start to the first frame written to ``tracks.jsonl`` ("first frame");
  the per-stage ms come from ``RUN/summary.json``;
- the ratio of each mode's wall (and CPU) time to the I/O floor's, and the
  absolute frames/s (frames / end-to-end wall time);
- ``egograph --help``: wall time of the process;
- the association gates' hit rates (from the counters of
  :class:`~egograph.tracking.association.AssociationResult`): the share of
  centre-gated candidate pairs whose exact IoU (and how many of those
  overlap) and exact Chamfer distance were computed, and the matches among
  the latter.

``--baseline TREE`` runs every mode on an older checkout too, alternating
with this tree's runs (same machine, same minutes), for before/after figures;
``--sequential`` runs every mode also with the front end in the main
process (``egograph run --sequential``: no worker process, the reader thread
only). ``--repeat N`` runs each of them N times, alternating, and reports
the median of each timing (every run's CPU times are kept in the JSON).

On a machine shared with other jobs wall time is noisy; the CPU columns are
the steadier figure (with one busy core they are the wall time an idle
machine would show, minus whatever overlaps on the second core).

``--profile MODE``: also profile ``MODE`` on the first sequence with
pyinstrument (in-process, every stage in one process, ``--profile-frames``
frames) and print the calls
that take at least ``--profile-min`` of the run. Writes everything to
``benchmarks/results/pipeline.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

MODES = ("heuristic", "online", "online-slam", "offline")

# Run inside a child: `egograph run` with a hook that stamps the first frame written,
# then report this process's CPU time and peak RSS on stdout (one JSON line).
_CHILD_RUN = r"""
import json, os, resource, sys, time
t_start = float(os.environ["EGOGRAPH_BENCH_T0"])
first = []
import egograph.output.writer as _w
_orig = _w.RunWriter.write_frame
def _stamp(self, *a, **k):
    if not first:
        first.append(time.time() - t_start)
    return _orig(self, *a, **k)
_w.RunWriter.write_frame = _stamp
gate = {"frames": 0, "candidates": 0, "iou_exact": 0, "iou_overlap": 0, "chamfer_box_dropped": 0, "chamfer_exact": 0,
        "matches": 0}
import egograph.tracking.tracker as _tr
_assoc = _tr.associate
def _counted(*a, **k):
    r = _assoc(*a, **k)
    for key, attr in (("candidates", "num_candidates"), ("iou_exact", "num_iou"), ("iou_overlap", "num_iou_overlap"),
                      ("chamfer_box_dropped", "num_chamfer_bounded"), ("chamfer_exact", "num_costed")):
        gate[key] += int(getattr(r, attr, 0))
    gate["frames"] += 1
    gate["matches"] += len(r.matches)
    return r
_tr.associate = _counted
if os.environ.get("EGOGRAPH_BENCH_PREFETCH"):
    import egograph.io.prefetch as _pf
    _pf.DEPTH = int(os.environ["EGOGRAPH_BENCH_PREFETCH"])
from egograph.cli import main
rc = main(sys.argv[1:])
ru = resource.getrusage(resource.RUSAGE_SELF)
kids = resource.getrusage(resource.RUSAGE_CHILDREN)  # the front-end worker process, once joined
peak = ru.ru_maxrss / 1024  # KiB on Linux; after fork+exec it can be the parent's, so prefer VmHWM:
try:
    peak = [int(l.split()[1]) / 1024 for l in open("/proc/self/status") if l.startswith("VmHWM:")][0]
except (OSError, IndexError, ValueError):
    pass
main_cpu = ru.ru_utime + ru.ru_stime
worker_cpu = kids.ru_utime + kids.ru_stime
print("BENCH " + json.dumps({"rc": rc, "cpu_s": main_cpu + worker_cpu, "main_cpu_s": main_cpu,
                             "worker_cpu_s": worker_cpu, "worker_peak_rss_mb": kids.ru_maxrss / 1024 if worker_cpu else 0.0,
                             "peak_rss_mb": peak,
                             "first_frame_s": first[0] if first else None, "gate": gate,
                             "heavy": sorted(m for m in ("open3d", "scipy.spatial") if m in sys.modules)}))
"""

_CHILD_IO = r"""
import json, resource, sys, time
from egograph.io.sequence import open_sequence
from egograph.reliability.frames import read_frame
seq = open_sequence(sys.argv[1], mask_dir=sys.argv[3])
n = min(int(sys.argv[2]), len(seq))
for i in range(n):  # warm the page cache: the pipeline's runs read the same files warm
    read_frame(seq, i)
c0, t0 = time.process_time(), time.perf_counter()
for i in range(n):
    read_frame(seq, i)
print("BENCH " + json.dumps({"frames": n, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}))
"""


def _child(code: str, args: list[str], env: dict | None = None, tree: Path = REPO) -> tuple[dict, float]:
    """Run ``code`` in a fresh interpreter on the code of ``tree``; its BENCH line and the wall time seen from here."""
    e = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""), **(env or {}))
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=e, cwd=tree)
    wall = time.perf_counter() - t0
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("BENCH ")]
    if p.returncode != 0 or not line:
        raise RuntimeError(f"benchmark child failed (rc {p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")
    return json.loads(line[-1][6:]), wall


def io_floor(seq: Path, frames: int, mask_dir: str) -> dict:
    r, _ = _child(_CHILD_IO, [str(seq), str(frames), mask_dir])
    return r


def run_mode(seq: Path, mode: str, frames: int, out: Path, config: Path, tree: Path = REPO,
             prefetch: int | None = None, sequential: bool = False) -> dict:
    config = config.resolve()
    if tree.resolve() != REPO and config.is_relative_to(REPO):  # an older tree reads its own config (its keys)
        config = tree.resolve() / config.relative_to(REPO)
    args = ["run", str(seq), "--out", str(out), "--mode", mode, "--frames", str(frames), "--quiet",
            "--overwrite", "--config", str(config)] + (["--sequential"] if sequential else [])
    env = {"EGOGRAPH_BENCH_T0": repr(time.time())}
    if prefetch is not None:
        env["EGOGRAPH_BENCH_PREFETCH"] = str(prefetch)
    r, wall = _child(_CHILD_RUN, args, env, tree)
    if r.get("rc"):
        raise RuntimeError(f"egograph run exited with {r['rc']} ({tree}: {' '.join(args)})")
    s = json.loads((out / "summary.json").read_text())
    r.update(wall_s=wall, frames=s["frames"], timings_ms=s["timings_ms"], run_wall_s=s["wall_s"],
             num_objects=s["num_objects"])
    return r


_MEDIAN_KEYS = ("wall_s", "cpu_s", "main_cpu_s", "worker_cpu_s", "first_frame_s", "peak_rss_mb", "worker_peak_rss_mb",
                "run_wall_s")


def median_run(runs: list[dict]) -> dict:
    """One mode's repeated runs as one: the median of each timing (and of each
    stage's ms), the rest from the first run; ``repeats`` keeps every run's CPU
    and wall times."""
    import statistics

    out = dict(runs[0])
    for k in _MEDIAN_KEYS:
        vals = [r[k] for r in runs if r.get(k) is not None]
        if vals:
            out[k] = statistics.median(vals)
    out["timings_ms"] = {s: statistics.median(r["timings_ms"][s] for r in runs if s in r["timings_ms"])
                         for s in runs[0]["timings_ms"]}
    out["repeats"] = [{k: r.get(k) for k in ("main_cpu_s", "worker_cpu_s", "cpu_s", "wall_s")} for r in runs]
    return out


def help_time() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "egograph.cli", "--help"], capture_output=True, check=True, cwd=REPO,
                   env=dict(os.environ, PYTHONPATH=str(REPO)))
    return time.perf_counter() - t0


def profile(seq: Path, mode: str, frames: int, config: Path, min_share: float) -> str:
    """pyinstrument's call tree of one in-process run (calls under ``min_share`` of the run hidden)."""
    from pyinstrument import Profiler

    from egograph.config import load_config
    from egograph.pipeline import run_sequence

    cfg = load_config(config, {"pipeline.mode": mode, "pipeline.frontend_process": "off"})  # every stage in this process
    with tempfile.TemporaryDirectory(prefix="egograph-prof-") as tmp:
        prof = Profiler(interval=0.002)
        prof.start()
        run_sequence(seq, cfg, Path(tmp) / "run", max_frames=frames, progress=False)
        prof.stop()
    from pyinstrument.renderers import ConsoleRenderer

    text = prof.output(ConsoleRenderer(unicode=False, color=False, show_all=False, time="percent_of_total",
                                       processor_options={"filter_threshold": min_share}))
    return text


def _table(rows: list[tuple[str, list[str]]], head: list[str]) -> str:
    w0 = max(len(r[0]) for r in rows + [("", head)])
    ws = [max(len(h), *(len(r[1][k]) for r in rows)) for k, h in enumerate(head)]
    lines = [" " * w0 + "  " + "  ".join(h.rjust(w) for h, w in zip(head, ws))]
    lines += [r[0].ljust(w0) + "  " + "  ".join(c.rjust(w) for c, w in zip(r[1], ws)) for r in rows]
    return "\n".join(lines)


def report(name: str, floor: dict, runs: dict[str, dict]) -> str:
    n = floor["frames"]
    modes = list(runs)
    f = lambda v, p=2: "-" if v is None else f"{v:.{p}f}"  # noqa: E731
    rows = [
        ("end-to-end wall s", [f(runs[m]["wall_s"]) for m in modes]),
        ("  x I/O floor (wall)", [f(runs[m]["wall_s"] / floor["wall_s"], 1) for m in modes]),
        ("process CPU s (all processes)", [f(runs[m]["cpu_s"]) for m in modes]),
        ("  x I/O floor (CPU)", [f(runs[m]["cpu_s"] / floor["cpu_s"], 1) for m in modes]),
        ("  main process CPU s", [f(runs[m].get("main_cpu_s", runs[m]["cpu_s"])) for m in modes]),
        ("  x I/O floor (main CPU)", [f(runs[m].get("main_cpu_s", runs[m]["cpu_s"]) / floor["cpu_s"], 1) for m in modes]),
        ("  front-end worker CPU s", [f(runs[m].get("worker_cpu_s", 0.0)) for m in modes]),
        ("  busier process x I/O floor (CPU)", [f(_busier(runs[m]) / floor["cpu_s"], 1) for m in modes]),
        ("  main CPU s of each run", [" ".join(f"{r['main_cpu_s']:.1f}" for r in runs[m].get("repeats", [runs[m]]))
                                      for m in modes]),
        ("frames/s end to end", [f(runs[m]["frames"] / runs[m]["wall_s"], 1) for m in modes]),
        ("frames/s by CPU time", [f(runs[m]["frames"] / runs[m]["cpu_s"], 1) for m in modes]),
        ("first frame s", [f(runs[m]["first_frame_s"]) for m in modes]),
        ("peak RSS MB (main process)", [f(runs[m]["peak_rss_mb"], 0) for m in modes]),
        ("  front-end worker peak RSS MB", [f(runs[m].get("worker_peak_rss_mb", 0.0), 0) for m in modes]),
        ("objects", [str(runs[m]["num_objects"]) for m in modes]),
        ("exact IoU / candidates %", [_pct(runs[m]["gate"], "iou_exact", "candidates") for m in modes]),
        ("  of which overlap %", [_pct(runs[m]["gate"], "iou_overlap", "iou_exact") for m in modes]),
        ("exact Chamfer / candidates %", [_pct(runs[m]["gate"], "chamfer_exact", "candidates") for m in modes]),
        ("matches / exact Chamfer %", [_pct(runs[m]["gate"], "matches", "chamfer_exact") for m in modes]),
    ]
    stages: list[str] = []
    for m in modes:
        stages += [k for k in runs[m]["timings_ms"] if k not in stages]
    rows.append(("ms per frame (summary.json)", ["" for _ in modes]))
    rows += [(f"  {s}", [f(runs[m]["timings_ms"].get(s)) for m in modes]) for s in stages]
    head = (f"{name}: I/O floor {n} frames {floor['wall_s']:.2f} s wall ({1e3 * floor['wall_s'] / n:.1f} ms/frame), "
            f"{floor['cpu_s']:.2f} s CPU ({1e3 * floor['cpu_s'] / n:.1f} ms/frame)")
    return head + "\n" + _table(rows, modes)


def _busier(run: dict) -> float:
    """The CPU seconds of the busier process of a run (main or front-end worker)."""
    return max(run.get("main_cpu_s", run["cpu_s"]), run.get("worker_cpu_s", 0.0))


def _pct(gate: dict, num: str, den: str) -> str:
    """``gate[num] / gate[den]`` in percent ("-" where the run's code has no such counter)."""
    return f"{100.0 * gate[num] / gate[den]:.1f}" if gate.get(den) and gate.get(num) else "-"


def _size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="apartment")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--size", type=_size, nargs="+", default=[(512, 512), (320, 240)], metavar="WxH")
    p.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    p.add_argument("--config", type=Path, default=REPO / "configs" / "dense.toml")
    p.add_argument("--cache", type=Path, default=REPO / "benchmarks" / "results" / "cache")
    p.add_argument("--profile", choices=MODES, default=None, help="also profile this mode with pyinstrument")
    p.add_argument("--profile-frames", type=int, default=120)
    p.add_argument("--profile-min", type=float, default=0.01, help="hide calls under this share of the run")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "pipeline.json")
    p.add_argument("--baseline", type=Path, default=None, metavar="TREE",
                   help="also run each mode on the code of TREE (e.g. a `git worktree` of an older commit), "
                        "alternating with this tree's runs, and print its table too (columns MODE@base)")
    p.add_argument("--sequential", action="store_true",
                   help="also run each mode with the front end in the main process (egograph run --sequential; "
                        "columns MODE@seq)")
    p.add_argument("--repeat", type=int, default=1, metavar="N",
                   help="run each mode (and its baseline) N times, alternating, and report the medians")
    p.add_argument("--keep-runs", type=Path, default=None, metavar="DIR",
                   help="keep the run folders under DIR (default: a temporary folder, removed)")
    args = p.parse_args(argv)

    from egograph.bench.machine import machine_info
    from egograph.bench.runner import prepare_sequence
    from egograph.bench.suite import SequenceSpec
    from egograph.config import load_config

    mask_dir = load_config(args.config).pipeline.mask_dir
    out: dict = {"machine": machine_info(), "config": str(args.config), "help_s": help_time(), "sequences": {}}
    print(f"egograph --help: {out['help_s']:.3f} s wall", flush=True)
    texts = []
    with tempfile.TemporaryDirectory(prefix="egograph-bench-") as tmp:
        if args.keep_runs is not None:
            tmp = str(args.keep_runs)
        for size in args.size:
            spec = SequenceSpec(name=args.preset, preset=args.preset, seed=args.seed, frames=args.frames,
                                size=tuple(size))
            seq = prepare_sequence(spec, args.cache)
            name = spec.cache_key()
            floor = io_floor(seq, args.frames, mask_dir)
            reps: dict[str, list[dict]] = {}
            for m in args.modes:
                for _ in range(args.repeat):  # base, seq, this tree, base, seq, ...: the same minutes for each
                    if args.baseline is not None:
                        reps.setdefault(f"{m}@base", []).append(run_mode(
                            seq, m, args.frames, Path(tmp) / f"{name}-{m}-base", args.config, args.baseline.resolve()))
                    if args.sequential:
                        reps.setdefault(f"{m}@seq", []).append(run_mode(
                            seq, m, args.frames, Path(tmp) / f"{name}-{m}-seq", args.config, sequential=True))
                    reps.setdefault(m, []).append(run_mode(seq, m, args.frames, Path(tmp) / f"{name}-{m}", args.config))
            runs = {k: median_run(v) for k, v in reps.items()}
            out["sequences"][name] = {"io_floor": floor, "runs": runs}
            texts.append(report(name, floor, runs))
            print("\n" + texts[-1], flush=True)
        if args.profile:
            spec = SequenceSpec(name=args.preset, preset=args.preset, seed=args.seed, frames=args.frames,
                                size=tuple(args.size[0]))
            seq = prepare_sequence(spec, args.cache)
            text = profile(seq, args.profile, min(args.profile_frames, args.frames), args.config, args.profile_min)
            out["profile"] = {"mode": args.profile, "sequence": spec.cache_key(), "text": text}
            print(f"\npyinstrument, {args.profile} on {spec.cache_key()} "
                  f"({min(args.profile_frames, args.frames)} frames, share of wall time):\n{text}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
