"""Back-end speed and memory on the benchmark problem.

3000 frames at 30 fps, 200 static objects, ~30 observations per frame,
10 hand-moved objects (~2 moving at once). For each mode: median and p95
milliseconds per ``Estimator.update``, the estimator's memory (peak RSS
during the run minus the RSS before it, sampled every 50 frames), and for
``offline`` the ``finalize`` seconds. ``online-slam`` runs on a drifted
input trajectory and reports evo's APE (translation RMSE) before/after.

    python benchmarks/bench_backend.py                # all modes, each in its own process
    python benchmarks/bench_backend.py --frames 600   # smaller
    python benchmarks/bench_backend.py --mode online --json

On a real run's tracker output (``--sequence``): one ``egograph run`` in
``online`` mode records the ``FrameResult`` s its back end receives (front end
and tracker included, cached as a data-only blob), then each mode replays them in its
own process: median/p95 wall and CPU ms per ``update``, ``finalize``
seconds, and the camera ATE against ``gt/poses.txt`` where there is one.

    python benchmarks/bench_backend.py --sequence /tmp/apartment --frames 300
    python benchmarks/bench_backend.py --sequence SEQ --cache results.blob --set backend.trajectory_preset=tum

Targets (issue 5): online <= 5 ms median / 20 ms p95 / 300 MB;
online-slam <= 15 ms median / 30 ms p95, memory flat; offline <= 5 s per
3000 frames.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def ape(T_est: np.ndarray, T_ref: np.ndarray) -> float:
    from evo.core import metrics
    from evo.core.trajectory import PosePath3D

    m = metrics.APE(metrics.PoseRelation.translation_part)
    m.process_data((PosePath3D(poses_se3=list(T_ref)), PosePath3D(poses_se3=list(T_est))))
    return float(m.get_statistic(metrics.StatisticsType.rmse))


def run_mode(mode: str, frames: int, seed: int, pose_source: str = "auto", overrides: dict | None = None) -> dict:
    from egograph.backend import make_estimator
    from egograph.backend.synthetic import make_problem
    from egograph.config import load_config

    slam = mode == "online-slam"
    t0 = time.perf_counter()
    pb = make_problem(n_frames=frames, n_static=200, n_moving=10, obs_per_frame=30, fps=30.0, seed=seed,
                      move_frames=max(frames // 5, 10), period_s=20.0, outlier_rate=0.02,
                      drift_yaw_per_s=0.003 if slam else 0.0, drift_trans_per_s=0.01 if slam else 0.0, room=6.0)
    gen_s = time.perf_counter() - t0
    cfg = load_config(None, overrides)  # the packaged defaults (= Config()), --set SECTION.KEY=VALUE checked
    cfg.loops.pose_source = pose_source
    if slam and pose_source != "open_loop":  # open_loop: the keyframe graph with its VIO noise and loop closure
        cfg.backend.trajectory_preset = "vo"
    est = make_estimator(mode, cfg)
    base = rss_mb()
    peak = base
    times, cpu = [], []
    n_obs = 0
    for r in pb.results:
        n_obs += len(r.observations)
        t, c = time.perf_counter(), time.process_time()
        est.update(r)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        if r.frame_index % 50 == 0:
            peak = max(peak, rss_mb())
    mid_rss = rss_mb()
    t, c = time.perf_counter(), time.process_time()
    fin = est.finalize()
    fin_s = time.perf_counter() - t
    fin_cpu_s = time.process_time() - c
    if fin.per_frame is not None:  # what the pipeline does with it: read every frame
        t2 = time.perf_counter()
        n_est = sum(len(fin.per_frame[i]) for i in range(len(fin.per_frame)))
        per_frame_s = time.perf_counter() - t2
    else:
        n_est, per_frame_s = 0, 0.0
    peak = max(peak, rss_mb())
    ms = np.array(times) * 1e3
    out = {
        "mode": mode,
        "frames": frames,
        "observations_per_frame": n_obs / frames,
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "max_ms": float(ms.max()),
        "cpu_median_ms": float(np.median(cpu) * 1e3),  # process CPU time: less sensitive to a loaded machine
        "cpu_p95_ms": float(np.percentile(cpu, 95) * 1e3),
        "first_half_median_ms": float(np.median(ms[: frames // 2])),
        "second_half_median_ms": float(np.median(ms[frames // 2 :])),
        "estimator_peak_mb": peak - base,
        "rss_growth_during_pass_mb": mid_rss - base,
        "finalize_s": fin_s,
        "finalize_cpu_s": fin_cpu_s,
        "problem_generation_s": gen_s,
        "stats": {k: v for k, v in est.stats().items() if not isinstance(v, dict)},
    }
    lc = est.stats().get("loop_closures")
    if lc:  # re-identification's share of the back end's time
        out["reid_ms_per_frame"] = lc["reid_ms_total"] / frames
        out["reid_share_of_backend"] = lc["reid_ms_total"] / max(float(ms.sum()), 1e-9)
    if fin.per_frame is not None:
        out["per_frame_read_s"] = per_frame_s
        out["per_frame_estimates"] = n_est
    errs = [np.linalg.norm(e.T_world_object[:3, 3] - pb.T_world_object_true[j][-1][:3, 3]) for j, e in fin.objects.items()]
    out["object_centre_error_median_m"] = float(np.median(errs))
    if slam:
        out["ape_input_m"] = ape(np.array([r.T_world_camera for r in pb.results]), pb.T_world_camera_true)
        out["ape_refined_m"] = ape(fin.cameras, pb.T_world_camera_true)
    return out


def record_results(seq: str, frames: int | None, cache: Path) -> int:
    """Run the pipeline (``online``) on ``seq`` once and save the
    ``FrameResult`` s handed to the back end (before its update) as a
    data-only blob (``egograph.reliability.state``: JSON + npz, never a pickle)."""
    import copy
    import tempfile

    from egograph.output.atomic import atomic_write_bytes
    from egograph.reliability.checkpoint import data_codec

    import egograph.backend as backend
    from egograph.config import load_config
    from egograph.pipeline import run_sequence

    real = backend.make_estimator
    recorded = []

    class Recording:
        def __init__(self, est):
            self.est = est

        def update(self, result):
            recorded.append(copy.deepcopy(result))
            return self.est.update(result)

        def __getattr__(self, name):
            return getattr(self.est, name)

    backend.make_estimator = lambda mode, cfg: Recording(real(mode, cfg))
    try:
        cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "dense.toml")
        cfg.pipeline.mode = "online"
        with tempfile.TemporaryDirectory() as out:
            run_sequence(seq, cfg, out, max_frames=frames, progress=False)
    finally:
        backend.make_estimator = real
    cache.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(cache, data_codec().encode(recorded))
    return len(recorded)


def _overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        k, v = item.split("=", 1)
        low = v.lower()
        if low in ("true", "false"):
            out[k] = low == "true"
            continue
        try:
            out[k] = int(v)
        except ValueError:
            try:
                out[k] = float(v)
            except ValueError:
                out[k] = v
    return out


def replay_mode(mode: str, cache: Path, seq: str, overrides: dict) -> dict:
    """Replay recorded ``FrameResult`` s through ``mode``'s estimator."""
    from egograph.backend import make_estimator
    from egograph.reliability.checkpoint import data_codec
    from egograph.config import load_config
    from egograph.io.sequence import open_sequence

    results = data_codec().decode(Path(cache).read_bytes())
    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "dense.toml", overrides)
    est = make_estimator(mode, cfg)
    times, cpu = [], []
    for r in results:
        t, c = time.perf_counter(), time.process_time()
        est.update(r)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    t, c = time.perf_counter(), time.process_time()
    fin = est.finalize()
    fin_s, fin_cpu = time.perf_counter() - t, time.process_time() - c
    ms = np.array(times) * 1e3
    out = {
        "mode": mode, "frames": len(results), "overrides": overrides,
        "observations_per_frame": float(np.mean([len(r.observations) for r in results])),
        "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(ms.max()),
        "cpu_median_ms": float(np.median(cpu) * 1e3), "cpu_p95_ms": float(np.percentile(cpu, 95) * 1e3),
        "finalize_s": fin_s, "finalize_cpu_s": fin_cpu,
    }
    gt = open_sequence(seq).ground_truth()
    if gt is not None and gt.poses is not None:
        idx = [r.frame_index for r in results]
        ref = np.asarray(gt.poses)[idx]
        out["ape_input_m"] = ape(np.array([r.T_world_camera for r in results]), ref)
        out["ape_refined_m"] = ape(np.asarray(fin.cameras)[idx], ref)
    return out


def main_sequence(args) -> int:
    cache = Path(args.cache) if args.cache else Path(__file__).resolve().parent / "results" / "cache" / (
        f"backend-{Path(args.sequence).name}-f{args.frames or 'all'}.blob")
    if not cache.exists():
        t0 = time.perf_counter()
        n = record_results(args.sequence, args.frames, cache)
        print(f"recorded {n} frames of {args.sequence} in {time.perf_counter() - t0:.0f} s -> {cache}")
    rows = []
    modes = [args.mode] if args.mode else ["online", "online-slam", "offline"]
    for mode in modes:
        cmd = [sys.executable, __file__, "--replay", str(cache), "--sequence", args.sequence, "--mode", mode]
        for item in args.set or []:
            cmd += ["--set", item]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            print(p.stderr, file=sys.stderr)
            return p.returncode
        rows.append(json.loads(p.stdout.strip().splitlines()[-1]))
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'mode':<12} {'frames':>6} {'obs/frame':>9} {'median ms':>9} {'p95 ms':>7} {'cpu med/p95 ms':>15} "
          f"{'finalize s':>10}  camera APE (input -> refined)")
    for r in rows:
        a = f"{r['ape_input_m']:.4f} -> {r['ape_refined_m']:.4f} m" if "ape_input_m" in r else "-"
        print(f"{r['mode']:<12} {r['frames']:6d} {r['observations_per_frame']:9.1f} {r['median_ms']:9.2f} "
              f"{r['p95_ms']:7.2f} {r['cpu_median_ms']:7.2f}/{r['cpu_p95_ms']:<7.2f} {r['finalize_s']:10.2f}  {a}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=["online", "online-slam", "offline"], default=None)
    ap.add_argument("--frames", type=int, default=None, help="frames (default 3000; --sequence: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON line (used for the per-mode subprocesses)")
    ap.add_argument("--sequence", help="a sequence folder: time the back end on a real run's tracker output")
    ap.add_argument("--cache", help="--sequence: data-only file of the recorded FrameResults (made when missing)")
    ap.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="config override (--mode and --sequence)")
    ap.add_argument("--pose-source", default="auto", help="[loops] pose_source (open_loop: keyframe graph + loop closure)")
    ap.add_argument("--replay", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.replay:
        print(json.dumps(replay_mode(args.mode, Path(args.replay), args.sequence, _overrides(args.set or []))))
        return 0
    if args.sequence:
        return main_sequence(args)
    args.frames = args.frames or 3000
    if args.mode:
        overrides = _overrides(args.set or [])
        res = run_mode(args.mode, args.frames, args.seed, args.pose_source, overrides)
        res["overrides"] = overrides
        print(json.dumps(res) if args.json else json.dumps(res, indent=2))
        return 0
    rows = []
    for mode in ("online", "online-slam", "offline"):
        p = subprocess.run([sys.executable, __file__, "--mode", mode, "--frames", str(args.frames), "--seed",
                            str(args.seed), "--json"], capture_output=True, text=True)
        if p.returncode != 0:
            print(p.stderr, file=sys.stderr)
            return p.returncode
        rows.append(json.loads(p.stdout.strip().splitlines()[-1]))
    print(f"{'mode':<12} {'median ms':>9} {'p95 ms':>7} {'max ms':>7} {'cpu med/p95':>12} {'1st/2nd half med':>17} "
          f"{'mem MB':>7} {'finalize s':>10}")
    for r in rows:
        print(f"{r['mode']:<12} {r['median_ms']:9.2f} {r['p95_ms']:7.2f} {r['max_ms']:7.1f} "
              f"{r['cpu_median_ms']:6.2f}/{r['cpu_p95_ms']:<5.2f} "
              f"{r['first_half_median_ms']:8.2f}/{r['second_half_median_ms']:<8.2f} {r['estimator_peak_mb']:7.1f} "
              f"{r['finalize_s']:10.2f}")
    for r in rows:
        extra = f", APE {r['ape_input_m']:.3f} -> {r['ape_refined_m']:.3f} m" if "ape_input_m" in r else ""
        print(f"{r['mode']}: finalize CPU {r['finalize_cpu_s']:.2f} s, {r['observations_per_frame']:.1f} obs/frame, "
              f"object centre error median "
              f"{r['object_centre_error_median_m'] * 100:.2f} cm{extra}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
