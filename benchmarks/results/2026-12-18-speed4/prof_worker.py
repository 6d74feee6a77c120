"""Profile the front-end worker's part of `egograph run` (read + FrontEnd.prepare) in one process.

    cd REPO && PYTHONPATH=$PWD python benchmarks/results/2026-12-18-speed4/prof_worker.py 512 512 300 [noprof]

Synthetic apartment, seed 0, 300 frames at W x H (generated into benchmarks/results/cache like
bench_pipeline.py does), `online` config; prints pyinstrument's tree (wall time: on a loaded machine
a call where the process waits for a core gets the wait) unless `noprof`, then the CPU time of the
loop and each stage's (FrontEnd's own process_time counters)."""
import sys, time
from pathlib import Path
REPO = Path.cwd()
from egograph.bench.runner import prepare_sequence
from egograph.bench.suite import SequenceSpec
from egograph.config import load_config
from egograph.io.sequence import open_sequence
from egograph.frontend.appearance import make_embedder
from egograph.frontend.frontend import FrontEnd

w, h, n = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
cfg = load_config(REPO / "configs/dense.toml", {"pipeline.mode": "online"})
spec = SequenceSpec(name="apartment", preset="apartment", seed=0, frames=300, size=(w, h))
seqp = prepare_sequence(spec, REPO / "benchmarks" / "results" / "cache")
seq = open_sequence(seqp, mask_dir=cfg.pipeline.mask_dir)
emb = make_embedder(cfg.appearance)
fe = FrontEnd(cfg, seq.intrinsics, embedder=emb, source=seq.root)
prof = None
if len(sys.argv) < 5:
    from pyinstrument import Profiler
    prof = Profiler(interval=0.001); prof.start()
c0, t0 = time.process_time(), time.perf_counter()
last = None
acc = {}
for i in range(n):
    fr = seq.frame(i)
    p = fe.prepare(fr, last)
    for k, v in p.cpu_ms.items():
        acc[k] = acc.get(k, 0) + v
    if p.motion_rec is not None:
        last = p.motion_rec
c1, t1 = time.process_time(), time.perf_counter()
if prof:
    prof.stop()
    from pyinstrument.renderers import ConsoleRenderer
    print(prof.output(ConsoleRenderer(unicode=False, color=False, show_all=False, time="percent_of_total",
          processor_options={"filter_threshold": 0.008})))
print(f"{w}x{h} {n} frames: CPU {c1-c0:.2f} s wall {t1-t0:.2f} s", {k: round(v/1e3, 2) for k, v in acc.items()})
