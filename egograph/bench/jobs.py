"""The bench's two kinds of job (:mod:`egograph.bench.runner`), both plain
functions of picklable dataclasses, so they run the same in-process, in a
process pool or as Ray tasks (:mod:`egograph.bench.executors`):

1. :func:`prepare_sequence`: generate a synthetic preset (or convert an ADT
   folder) into the cache, once per (preset, seed, frames, size); the write
   goes to a temporary folder that is renamed into place when complete, so a
   killed or concurrent preparation never leaves a half-written sequence in
   the cache;
2. :func:`execute_run`: ``run_sequence`` with the method's config, then
   ``evaluate_run``; returns a :class:`RunRecord` with the run's metrics and
   summary. A failing run is recorded (message in the record, traceback in
   ``RUN/error.txt``) and the suite goes on. The camera-only baseline
   (:func:`input_trajectory_metrics`) evaluates the input poses, no run.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import time
import traceback
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from egograph.bench.suite import MethodSpec, SequenceSpec

log = logging.getLogger("egograph.bench")

_CACHE_MARKER = "bench_key.json"


# --------------------------------------------------------------------------- indirections
# The parts of egograph the harness drives, looked up at call time (tests swap them).


def _synth_generate(preset: str, seed: int, out: Path, frames: int | None, size: tuple[int, int] | None,
                    poses: str = "input"):
    from egograph.synth import generate

    # poses = "gt": the same sequence (same images, same random streams) with the clean poses in poses.txt
    clean = {"vio_drift": False, "pose_drift": False, "pose_jitter": False} if poses == "gt" else {}
    return generate(preset, seed, out, frames=frames, size=size, progress=False, **clean)


def _convert_adt(src: Path, out: Path):
    from egograph.io.adt import convert_adt

    return convert_adt(src, out, progress=False)


def _run_sequence(seq: Path, cfg, out: Path, max_frames: int | None):
    from egograph.pipeline import run_sequence

    return run_sequence(seq, cfg, out, max_frames=max_frames, progress=False)


def _evaluate_run(seq: Path, run: Path):
    from egograph.eval import evaluate_run

    return evaluate_run(seq, run)


def _held_id_survival(seq: Path, run: Path) -> dict | None:
    """Held-object id survival of a run (None, with a warning, when the sequence cannot give it)."""
    from egograph.errors import InputError
    from egograph.sparse.survival import held_id_survival

    try:
        return held_id_survival(seq, run).to_dict()
    except InputError as e:
        log.warning("no held-id survival for %s: %s", run, e)
        return None


# --------------------------------------------------------------------------- jobs


def _cache_identity(spec: SequenceSpec) -> dict[str, Any]:
    import egograph

    d: dict[str, Any] = {"key": spec.cache_key(), "egograph": egograph.__version__}
    if spec.preset is not None:
        d.update(preset=spec.preset, seed=spec.seed, frames=spec.frames, size=None if spec.size is None else list(spec.size))
        if spec.poses != "input":
            d["poses"] = spec.poses
    else:
        d["adt"] = str(Path(spec.adt).resolve())  # type: ignore[arg-type]
    return d


def cached_sequence(spec: SequenceSpec, cache_dir: Path) -> Path | None:
    """The prepared folder of ``spec`` in ``cache_dir`` if it is complete and
    was made from the same parameters, else None (``path`` sequences: the path)."""
    if spec.path is not None:
        return Path(spec.path)
    final = Path(cache_dir) / str(spec.cache_key())
    marker = final / _CACHE_MARKER
    if not (marker.is_file() and (final / "meta.json").is_file()):
        return None
    try:
        if json.loads(marker.read_text()) == _cache_identity(spec):
            return final
    except (OSError, json.JSONDecodeError):
        pass
    return None


def prepare_sequence(spec: SequenceSpec, cache_dir: Path) -> Path:
    """The sequence folder of ``spec``: generated (synthetic preset) or
    converted (ADT) into ``cache_dir/<key>`` unless it is already there."""
    hit = cached_sequence(spec, cache_dir)
    if hit is not None:
        return hit
    cache_dir = Path(cache_dir)
    key = str(spec.cache_key())
    final = cache_dir / key
    staging = cache_dir / f".tmp-{key}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp = staging / key  # same folder name as the final one: the sequence is named after it
    staging.mkdir(parents=True)
    try:
        if spec.preset is not None:
            _synth_generate(spec.preset, spec.seed, tmp, spec.frames, spec.size,
                            **({"poses": spec.poses} if spec.poses != "input" else {}))
        else:
            _convert_adt(Path(spec.adt), tmp)  # type: ignore[arg-type]
        if not (tmp / "meta.json").is_file():
            raise RuntimeError(f"preparing {spec.name} wrote no {tmp / 'meta.json'}")
        _atomic_write(tmp / _CACHE_MARKER, json.dumps(_cache_identity(spec), indent=1) + "\n")
        if cached_sequence(spec, cache_dir) is None:  # nobody else finished it meanwhile
            if final.exists():
                shutil.rmtree(final)  # stale: other parameters or an older egograph
            os.replace(tmp, final)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return final


@dataclass(frozen=True)
class RunJob:
    """One method on one sequence."""

    sequence: SequenceSpec
    method: MethodSpec
    cache_dir: Path
    run_dir: Path
    survival: bool = False  # also count held-object id survival (the suite's survival = true)


@dataclass
class RunRecord:
    sequence: str
    method: str
    status: str  # "ok" | "failed"
    run_dir: str
    wall_s: float
    metrics: dict | None = None
    summary: dict | None = None
    error: str | None = None
    survival: dict | None = None  # SurvivalCounts.to_dict() when the suite counts it

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def fps(self) -> float | None:
        if not self.summary:
            return None
        v = self.summary.get("fps")
        return None if v is None else float(v)


def execute_run(job: RunJob) -> RunRecord:
    """Run ``job.method`` on ``job.sequence`` into a fresh ``job.run_dir`` and
    evaluate it; never raises for a failing run (the record says why)."""
    t0 = time.perf_counter()
    run_dir = Path(job.run_dir)
    try:
        seq = prepare_sequence(job.sequence, job.cache_dir)
        if job.method.baseline == "input-trajectory":
            metrics = input_trajectory_metrics(seq)
            run_dir.mkdir(parents=True, exist_ok=True)
            _atomic_write(run_dir / "metrics.json", json.dumps(_jsonable(metrics), indent=1) + "\n")
            return RunRecord(job.sequence.name, job.method.name, "ok", str(run_dir), time.perf_counter() - t0,
                             metrics=metrics)
        cfg = job.method.build_config()
        if run_dir.exists():
            shutil.rmtree(run_dir)
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        summary = _run_sequence(seq, cfg, run_dir, job.sequence.max_frames)
        _evaluate_run(seq, run_dir)
        metrics = json.loads((run_dir / "metrics.json").read_text())
        if hasattr(summary, "to_dict"):
            summary_d = summary.to_dict()
        else:
            summary_d = json.loads((run_dir / "summary.json").read_text())
        survival = _held_id_survival(seq, run_dir) if job.survival else None
        return RunRecord(job.sequence.name, job.method.name, "ok", str(run_dir), time.perf_counter() - t0,
                         metrics=metrics, summary=summary_d, survival=survival)
    except Exception as e:  # recorded, the suite goes on
        msg = f"{type(e).__name__}: {e}"
        with contextlib.suppress(OSError):
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "error.txt").write_text(traceback.format_exc())
        return RunRecord(job.sequence.name, job.method.name, "failed", str(run_dir), time.perf_counter() - t0, error=msg)


def input_trajectory_metrics(seq: Path) -> dict:
    """The camera-only baseline: ATE / RPE (evo) of the sequence's ``poses.txt``
    against ``gt/poses.txt``, in the metrics.json ``trajectory`` schema (no run)."""
    from egograph.errors import InputError
    from egograph.eval.report import EvalSettings
    from egograph.eval.trajectory import trajectory_errors
    from egograph.io.sequence import open_sequence

    sequence = open_sequence(seq)
    gt = sequence.ground_truth()
    if gt is None or gt.poses is None:
        raise InputError("the camera-only baseline needs gt/poses.txt (the clean poses)", Path(seq) / "gt")
    T_in = sequence.poses
    ts = trajectory_errors(sequence.timestamps_ns, T_in, gt.poses, T_in, EvalSettings().trajectory_align)
    return {"sequence": sequence.name, "trajectory": {
        "ate_rmse": ts.ate_rmse, "rpe_rmse": ts.rpe_rmse, "input_ate_rmse": ts.input_ate_rmse,
        "input_rpe_rmse": ts.input_rpe_rmse, "aligned": ts.aligned, "reference": "gt/poses.txt"}}


def _failed(job: RunJob, error: str) -> RunRecord:
    return RunRecord(job.sequence.name, job.method.name, "failed", str(job.run_dir), 0.0, error=error)


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, float) and o != o:  # NaN -> null (strict JSON)
        return None
    if hasattr(o, "item") and callable(o.item):  # numpy scalars
        return _jsonable(o.item())
    return o


def _atomic_write(path: Path, text: str) -> Path:
    from egograph.output.atomic import atomic_write_text  # checked: temp file, fsync, rename

    return atomic_write_text(path, text)
