"""``egograph bench``: every method on every sequence, evaluated, in one table.

The jobs (preparing a sequence, one method on one sequence) are
:mod:`egograph.bench.jobs`; where they run (in-process, a process pool, Ray)
:mod:`egograph.bench.executors`; the mean, the tables and the plots
:mod:`egograph.bench.results`. Their public names are re-exported here.

The results folder (default ``bench-results/<date>`` in the working directory)::

    results.json        every run's metrics and summary, the mean over sequences,
                        the machine, the command, the suite
    table.md            the paper's Table 1 layout: mean over sequences, then per sequence
    pcl_time.png        PCL_0.3 over (normalised) time per method, mean over sequences
    pcl_threshold.png   PCL by radius R per method, mean over sequences
    per_sequence/<seq>_pcl_time.png
    runs/<seq>/<method>/   the run folders (tracks.jsonl, scene.json, metrics.json, ...)
"""

from __future__ import annotations

import datetime as _dt
import logging
import time
from pathlib import Path

from egograph.bench.executors import _run_local, _run_ray
from egograph.bench.jobs import (  # re-exported (__all__)
    RunJob,
    RunRecord,
    cached_sequence,
    execute_run,
    input_trajectory_metrics,
    prepare_sequence,
)
from egograph.bench.machine import machine_info
from egograph.bench.results import CURVE_POINTS, CURVE_RADIUS, RESULTS_SCHEMA_VERSION, SuiteResult
from egograph.bench.suite import Suite, load_suite
from egograph.errors import ConfigError

log = logging.getLogger("egograph.bench")


def default_results_dir(root: Path = Path("bench-results")) -> Path:
    return root / _dt.date.today().isoformat()


def _command(suite: Path, out: Path, workers: int, ray_address: str | None) -> str:
    cmd = f"egograph bench --suite {suite} --out {out} --workers {workers}"
    return cmd + (f" --ray {ray_address}" if ray_address else "")


def run_suite(
    suite: str | Path | Suite | None,
    out: str | Path | None = None,
    workers: int = 2,
    ray_address: str | None = None,
    progress: bool = True,
    *,
    cache: str | Path | None = None,
    command: str | None = None,
    mp_context: str | None = "spawn",
) -> SuiteResult:
    """Run every method of ``suite`` on every sequence, evaluate, and write
    ``results.json``, ``table.md`` and the plots into ``out`` (default
    ``bench-results/<date>`` in the working directory). ``suite``: a file, a packaged
    suite's name or ``None`` (the packaged default suite, :func:`~egograph.bench.suite.suite_path`).

    ``workers``: local processes (1: in this process); ``ray_address``: run
    as Ray tasks instead (``"local"`` starts a local instance). ``cache``:
    where generated sequences are kept (default: the suite's ``cache``, else
    ``<out>/../cache``). ``mp_context``: the multiprocessing start method of
    the pool (``spawn`` by default: safe with GTSAM/open3d threads).
    """
    s = suite if isinstance(suite, Suite) else load_suite(suite)
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    out_dir = Path(out) if out is not None else default_results_dir()
    out_dir = out_dir.absolute()
    cache_dir = Path(cache) if cache is not None else (s.cache or out_dir.parent / "cache")
    cache_dir = cache_dir.absolute()
    out_dir.mkdir(parents=True, exist_ok=True)
    cache_dir.mkdir(parents=True, exist_ok=True)
    jobs = [RunJob(seq, m, cache_dir, out_dir / "runs" / seq.name / m.name, survival=s.survival) for seq, m in s.jobs()]
    log.info("bench %s: %d sequence(s) x %d method(s) = %d run(s) -> %s", s.name, len(s.sequences), len(s.methods), len(jobs), out_dir)
    t0 = time.perf_counter()
    if ray_address:
        records = _run_ray(jobs, ray_address, workers, progress)
        executor = f"ray ({ray_address}, {workers} CPUs)" if ray_address == "local" else f"ray ({ray_address})"
    else:
        records = _run_local(jobs, workers, progress, mp_context)
        executor = "in-process" if workers == 1 else f"process pool, {workers} workers"
    wall = time.perf_counter() - t0
    paths = {}
    for seq in s.sequences:
        p = cached_sequence(seq, cache_dir)
        paths[seq.name] = str(p) if p is not None else ""
    for r in records:
        if not r.ok:
            log.error("%s / %s failed: %s", r.sequence, r.method, r.error)
    result = SuiteResult(
        suite=s,
        out=out_dir,
        records=records,
        command=command or _command(s.path, out_dir, workers, ray_address),
        machine=machine_info(),
        executor=executor,
        wall_s=wall,
        created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        sequence_paths=paths,
    )
    result.write()
    return result


__all__ = [
    "CURVE_POINTS",
    "CURVE_RADIUS",
    "RESULTS_SCHEMA_VERSION",
    "RunJob",
    "RunRecord",
    "SuiteResult",
    "cached_sequence",
    "default_results_dir",
    "execute_run",
    "input_trajectory_metrics",
    "prepare_sequence",
    "run_suite",
]
