"""Where the bench's jobs (:mod:`egograph.bench.jobs`) run: in this process,
in a local :class:`~concurrent.futures.ProcessPoolExecutor` (processes, not
threads: GTSAM holds the GIL) or as Ray tasks. Each first prepares every
sequence the cache lacks, once, then runs every job; a sequence that cannot
be prepared fails its runs, and a dead worker fails its run, without
stopping the others.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

from egograph.bench.jobs import RunJob, RunRecord, _failed, cached_sequence, execute_run, prepare_sequence
from egograph.bench.suite import SequenceSpec
from egograph.errors import ConfigError


@contextlib.contextmanager
def _thread_limits(workers: int) -> Iterator[None]:
    """Give each worker process its share of the cores (OpenMP/BLAS threads),
    unless the user already chose; restores the environment afterwards."""
    share = str(max(1, (os.cpu_count() or 1) // max(workers, 1)))
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {n: os.environ.get(n) for n in names}
    for n in names:
        os.environ.setdefault(n, share)
    try:
        yield
    finally:
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


def _progress(total: int, enabled: bool, desc: str, unit: str = "run"):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, dynamic_ncols=True)


def _tick(bar, job: RunJob) -> None:
    """One run done: advance the progress bar (when there is one) and name the run."""
    if bar is not None:
        bar.update(1)
        bar.set_postfix_str(f"{job.sequence.name}/{job.method.name}")


def _prep_error(e: Exception) -> str:
    """The error of every run of a sequence whose preparation raised ``e``."""
    return f"preparing the sequence failed: {type(e).__name__}: {e}"


def _to_prepare(jobs: list[RunJob]) -> list[RunJob]:
    """One job per sequence that still has to be generated/converted."""
    seen: set[str] = set()
    out = []
    for j in jobs:
        key = _prep_key(j.sequence)
        if key in seen or cached_sequence(j.sequence, j.cache_dir) is not None:
            continue
        seen.add(key)
        out.append(j)
    return out


def _prep_key(spec: SequenceSpec) -> str:
    """What one preparation makes: the name, and the pose variant when it is not the input."""
    return spec.name if spec.poses == "input" else f"{spec.name} (poses = {spec.poses})"


def _run_local(jobs: list[RunJob], workers: int, progress: bool, mp_context: str | None) -> list[RunRecord]:
    prep = _to_prepare(jobs)
    prep_errors: dict[str, str] = {}
    records: dict[int, RunRecord] = {}
    if workers == 1:  # in this process: simplest to debug and profile
        for j in prep:
            try:
                prepare_sequence(j.sequence, j.cache_dir)
            except Exception as e:
                prep_errors[_prep_key(j.sequence)] = _prep_error(e)
        bar = _progress(len(jobs), progress, "bench")
        for i, j in enumerate(jobs):
            k = _prep_key(j.sequence)
            records[i] = _failed(j, prep_errors[k]) if k in prep_errors else execute_run(j)
            _tick(bar, j)
        if bar is not None:
            bar.close()
        return [records[i] for i in range(len(jobs))]

    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context(mp_context) if mp_context else None
    with _thread_limits(workers), ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        if prep:
            futs = {pool.submit(prepare_sequence, j.sequence, j.cache_dir): j for j in prep}
            bar = _progress(len(futs), progress, "sequences", unit="seq")
            for f in as_completed(futs):
                j = futs[f]
                try:
                    f.result()
                except Exception as e:
                    prep_errors[_prep_key(j.sequence)] = _prep_error(e)
                if bar is not None:
                    bar.update(1)
            if bar is not None:
                bar.close()
        run_futs = {}
        for i, j in enumerate(jobs):
            if _prep_key(j.sequence) in prep_errors:
                records[i] = _failed(j, prep_errors[_prep_key(j.sequence)])
            else:
                run_futs[pool.submit(execute_run, j)] = i
        bar = _progress(len(jobs), progress, "bench")
        if bar is not None:
            bar.update(len(records))
        for f in as_completed(run_futs):
            i = run_futs[f]
            try:
                records[i] = f.result()
            except Exception as e:  # the worker itself died (e.g. killed for memory)
                records[i] = _failed(jobs[i], f"worker failed: {type(e).__name__}: {e}")
            _tick(bar, jobs[i])
        if bar is not None:
            bar.close()
    return [records[i] for i in range(len(jobs))]


#: seconds to reach a Ray cluster's address (TCP connect), then to join it (``ray.init``)
RAY_CONNECT_TIMEOUT_S = 5.0
RAY_INIT_TIMEOUT_S = 60.0


def _probe_ray_address(address: str) -> None:
    """Refuse a ``host:port`` (or ``ray://host:port``) where nothing listens,
    within :data:`RAY_CONNECT_TIMEOUT_S` (``ray.init`` itself retries for
    minutes). ``auto`` and other forms are left to ``ray.init``."""
    import socket

    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return
    host = host.strip("[]") or "127.0.0.1"
    try:
        with socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        why = f"no answer within {RAY_CONNECT_TIMEOUT_S:g} s" if isinstance(e, socket.timeout) else (e.strerror or type(e).__name__)
        raise ConfigError(
            f"--ray {address}: no Ray cluster reachable there ({why}); "
            "start one with `ray start --head`, pass its address, or use --ray local"
        ) from None


def _ray_init(ray, kwargs: dict[str, Any], address: str) -> None:
    """``ray.init(**kwargs)`` with a deadline of :data:`RAY_INIT_TIMEOUT_S`
    (in a daemon thread: a join that never answers must not hang the bench)."""
    import threading

    failure: list[BaseException] = []

    def init() -> None:
        try:
            ray.init(**kwargs)
        except BaseException as e:  # reported by the caller's thread
            failure.append(e)

    t = threading.Thread(target=init, name="ray-init", daemon=True)
    t.start()
    t.join(RAY_INIT_TIMEOUT_S)
    if t.is_alive():
        raise ConfigError(
            f"--ray {address}: could not join the Ray cluster within {RAY_INIT_TIMEOUT_S:g} s "
            "(is it a Ray head node of the same Ray version?)"
        )
    if failure:
        e = failure[0]
        msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise ConfigError(f"--ray {address}: cannot join the Ray cluster ({type(e).__name__}: {msg})") from None


def _run_ray(jobs: list[RunJob], address: str, workers: int, progress: bool) -> list[RunRecord]:
    """Ray tasks, one CPU each. ``address == "local"`` starts a local instance
    with ``workers`` CPUs. On a multi-node cluster the results and cache
    folders must be on a shared filesystem (each task prepares its sequence
    itself when the cache lacks it, so a node without the file still works)."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--ray needs the ray package: pip install 'ray>=2.61'") from None
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address == "local":
            kwargs["num_cpus"] = workers
            ray.init(**kwargs)
        else:
            _probe_ray_address(address)
            kwargs["address"] = address
            _ray_init(ray, kwargs, address)
        started = True
    try:
        prep_task = ray.remote(num_cpus=1)(prepare_sequence)
        run_task = ray.remote(num_cpus=1)(execute_run)
        prep = _to_prepare(jobs)
        prep_refs = {_prep_key(j.sequence): prep_task.remote(j.sequence, j.cache_dir) for j in prep}
        prep_errors: dict[str, str] = {}
        for name, ref in prep_refs.items():
            try:
                ray.get(ref)
            except Exception as e:
                prep_errors[name] = _prep_error(e)
        records: dict[int, RunRecord] = {}
        refs = {}
        for i, j in enumerate(jobs):
            if _prep_key(j.sequence) in prep_errors:
                records[i] = _failed(j, prep_errors[_prep_key(j.sequence)])
            else:
                refs[run_task.remote(j)] = i
        bar = _progress(len(jobs), progress, "bench (ray)")
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                i = refs[ref]
                try:
                    records[i] = ray.get(ref)
                except Exception as e:
                    records[i] = _failed(jobs[i], f"ray task failed: {type(e).__name__}: {e}")
                if bar is not None:
                    bar.update(1)
        if bar is not None:
            bar.close()
        return [records[i] for i in range(len(jobs))]
    finally:
        if started:
            ray.shutdown()
