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


def run_mode(mode: str, frames: int, seed: int) -> dict:
    from egograph.backend import make_estimator
    from egograph.backend.synthetic import make_problem
    from egograph.config import Config

    slam = mode == "online-slam"
    t0 = time.perf_counter()
    pb = make_problem(n_frames=frames, n_static=200, n_moving=10, obs_per_frame=30, fps=30.0, seed=seed,
                      move_frames=max(frames // 5, 10), period_s=20.0, outlier_rate=0.02,
                      drift_yaw_per_s=0.003 if slam else 0.0, drift_trans_per_s=0.01 if slam else 0.0, room=6.0)
    gen_s = time.perf_counter() - t0
    cfg = Config()
    if slam:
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
    if fin.per_frame is not None:
        out["per_frame_read_s"] = per_frame_s
        out["per_frame_estimates"] = n_est
    errs = [np.linalg.norm(e.T_world_object[:3, 3] - pb.T_world_object_true[j][-1][:3, 3]) for j, e in fin.objects.items()]
    out["object_centre_error_median_m"] = float(np.median(errs))
    if slam:
        out["ape_input_m"] = ape(np.array([r.T_world_camera for r in pb.results]), pb.T_world_camera_true)
        out["ape_refined_m"] = ape(fin.cameras, pb.T_world_camera_true)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=["online", "online-slam", "offline"], default=None)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON line (used for the per-mode subprocesses)")
    args = ap.parse_args()
    if args.mode:
        res = run_mode(args.mode, args.frames, args.seed)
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
