"""Alternate base / new runs of `egograph run` (bench_pipeline.run_mode), N repetitions, and print medians."""
import json, statistics, sys, time, subprocess
from pathlib import Path
sys.path.insert(0, "/work/wt-speed3/benchmarks")
import bench_pipeline as bp
REPO = Path("/work/wt-speed3")
reps = int(sys.argv[1]); modes = sys.argv[2].split(","); sizes = sys.argv[3].split(",")
out = {}
for size in sizes:
    seq = Path(f"/tmp/speed3/cache/apartment-s0-f300-{size}")
    floor = bp.io_floor(seq, 300, "masks")
    out[size] = {"io_floor": floor, "runs": {}}
    for mode in modes:
        for r in range(reps):
            for tag, tree in (("base", Path("/tmp/speed3/base")), ("new", REPO)):
                up = open("/proc/loadavg").read().split()[0]
                res = bp.run_mode(seq, mode, 300, Path(f"/tmp/speed3/rep/{size}-{mode}-{tag}"), REPO / "configs/dense.toml", tree)
                res["load1"] = float(up)
                out[size]["runs"].setdefault(f"{mode}@{tag}", []).append(res)
                print(size, mode, tag, r, "main %.2f worker %.2f wall %.2f load %s" % (res["main_cpu_s"], res["worker_cpu_s"], res["wall_s"], up), flush=True)
json.dump(out, open(sys.argv[4], "w"), indent=1)
for size in sizes:
    f = out[size]["io_floor"]
    print(f"\n{size}: I/O floor {f['wall_s']:.2f} s wall, {f['cpu_s']:.2f} s CPU")
    for k, rs in out[size]["runs"].items():
        med = lambda key: statistics.median(r[key] for r in rs)
        print(f"  {k:18s} main CPU {med('main_cpu_s'):6.2f} (x{med('main_cpu_s')/f['cpu_s']:.1f})  worker {med('worker_cpu_s'):6.2f}  all {med('cpu_s'):6.2f}  wall {med('wall_s'):6.2f}  first {med('first_frame_s'):.2f}  runs {[round(r['main_cpu_s'],2) for r in rs]}")
