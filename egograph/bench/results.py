"""The results of a bench suite (:class:`SuiteResult`): the mean over
sequences, the tables, and the files of the results folder
(``results.json``, ``table.md``, the plots; :mod:`egograph.bench.runner`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from egograph.bench.jobs import RunRecord, _atomic_write, _jsonable
from egograph.bench.machine import describe_machine
from egograph.bench.suite import Suite
from egograph.bench.table import PCL_RADII, format_table, metrics_row, sum_survival

log = logging.getLogger("egograph.bench")

RESULTS_SCHEMA_VERSION = 1
CURVE_RADIUS = "0.3"  # the paper's Fig. 3
CURVE_POINTS = 101  # the mean curve is resampled on normalised time 0..1


# --------------------------------------------------------------------------- indirections
# The parts of egograph the results use, looked up at call time (tests swap them).


def _mean_over_sequences(metrics: list[dict]) -> dict:
    from egograph.eval import mean_over_sequences

    return mean_over_sequences(metrics, curve_points=CURVE_POINTS)


def _plotters() -> tuple[Callable, Callable] | None:
    try:
        from egograph.viz import plot_pcl_by_threshold, plot_pcl_curves
    except ImportError:
        return None
    return plot_pcl_curves, plot_pcl_by_threshold


def _curve(metrics: dict, radius: str = CURVE_RADIUS) -> tuple[list[float], list[float]] | None:
    c = metrics.get("pcl_curve") or {}
    if "frames" not in c or radius not in c:
        return None
    vals = [float("nan") if v is None else float(v) for v in c[radius]]
    return [float(f) for f in c["frames"]], vals


@dataclass
class SuiteResult:
    suite: Suite
    out: Path
    records: list[RunRecord]
    command: str
    machine: dict[str, Any]
    executor: str
    wall_s: float
    created: str
    sequence_paths: dict[str, str] = field(default_factory=dict)
    written: list[Path] = field(default_factory=list)

    # -- aggregation ---------------------------------------------------------

    def record(self, sequence: str, method: str) -> RunRecord | None:
        for r in self.records:
            if r.sequence == sequence and r.method == method:
                return r
        return None

    @property
    def failures(self) -> list[RunRecord]:
        return [r for r in self.records if not r.ok]

    def mean_sequences(self) -> list[str]:
        """The sequences of the mean row: those with ``in_mean`` (all if none has it)."""
        names = [s.name for s in self.suite.sequences if s.in_mean]
        return names or [s.name for s in self.suite.sequences]

    def mean(self, method: str) -> dict[str, Any]:
        """Mean over :meth:`mean_sequences` of one method's successful runs:
        ``metrics`` (``egograph.eval.mean_over_sequences``), ``row`` (the
        table's columns), ``fps``, ``sequences``."""
        recs = [r for n in self.mean_sequences() if (r := self.record(n, method)) is not None and r.ok]
        metrics = [r.metrics for r in recs if r.metrics is not None]
        if metrics and all("pcl" not in m for m in metrics):  # the camera-only baseline: trajectories only
            trs = [m["trajectory"] for m in metrics if m.get("trajectory")]
            mean_metrics = {"trajectory": {k: sum(t[k] for t in trs) / len(trs) for k in ("ate_rmse", "rpe_rmse")}
                            if trs else None}
        else:
            mean_metrics = _mean_over_sequences(metrics) if metrics else None
        loops = [m["loop_closures"] for m in metrics if isinstance(m.get("loop_closures"), dict)]
        if mean_metrics is not None and loops:  # summed over the sequences, like the counts
            mean_metrics["loop_closures"] = {k: sum(int(d.get(k, 0)) for d in loops) for k in ("accepted", "rejected", "wrong")}
        fps_vals = [f for r in recs if (f := r.fps) is not None]
        fps = sum(fps_vals) / len(fps_vals) if fps_vals else None
        survival = sum_survival([r.survival for r in recs]) if self.suite.survival else None
        row = metrics_row(mean_metrics, fps, survival)
        out = {"metrics": mean_metrics, "row": row, "fps": fps, "sequences": [r.sequence for r in recs]}
        if self.suite.survival:
            out["survival"] = survival  # summed over the sequences, not averaged
        return out

    def table(self) -> str:
        """The mean-over-sequences table (Markdown), with a line on failures."""
        rows = [(m.label, self.mean(m.name)["row"]) for m in self.suite.methods]
        text = format_table(rows)
        if self.failures:
            text += f"\n\n{len(self.failures)} run(s) failed: " + ", ".join(f"{r.sequence}/{r.method}" for r in self.failures)
        return text

    def sequence_table(self, sequence: str) -> str:
        rows = []
        for m in self.suite.methods:
            r = self.record(sequence, m.name)
            if r is None:
                continue
            rows.append((m.label if r.ok else f"{m.label} (failed)", metrics_row(r.metrics, r.fps, r.survival)))
        return format_table(rows)

    def curves(self) -> dict[str, tuple[list[float], list[float]]]:
        """Per method label: PCL_0.3 over sequence progress in percent (0 =
        first frame, 100 = last), the mean curve of ``mean_over_sequences``."""
        out = {}
        for m in self.suite.methods:
            mean = self.mean(m.name)["metrics"]
            c = _curve(mean) if mean else None
            if c is not None:
                out[m.label] = ([100.0 * x for x in c[0]], c[1])
        return out

    def by_threshold(self) -> dict[str, dict[float, float]]:
        out = {}
        for m in self.suite.methods:
            row = self.mean(m.name)["row"]
            vals = {float(r): row[f"pcl_{r}"] for r in PCL_RADII if row[f"pcl_{r}"] is not None}
            if vals:
                out[m.label] = vals
        return out

    # -- writing -------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        means = {m.name: self.mean(m.name) for m in self.suite.methods}
        return {
            "schema_version": RESULTS_SCHEMA_VERSION,
            "created": self.created,
            "command": self.command,
            "executor": self.executor,
            "wall_s": round(self.wall_s, 3),
            "machine": self.machine,
            "suite": self.suite.to_dict(),
            "sequence_paths": self.sequence_paths,
            "mean_over": self.mean_sequences(),
            "mean": means,
            "runs": [asdict(r) for r in self.records],
            "failures": [{"sequence": r.sequence, "method": r.method, "error": r.error} for r in self.failures],
        }

    def markdown(self) -> str:
        s = self.suite
        lines = [
            f"# Benchmark `{s.name}`",
            "",
            f"- command: `{self.command}`",
            f"- machine: {describe_machine(self.machine)}",
            f"- date: {self.created}; wall time {self.wall_s / 60:.1f} min; executor {self.executor}",
            f"- suite: `{s.path}` (sha256 {s.sha256[:12]})",
            "",
            f"## Mean over {len(self.mean_sequences())} sequence(s): {', '.join(self.mean_sequences())}",
            "",
            self.table(),
            "",
            "Scores in percent. PCL<sub>R</sub> at the final frame (paper Sec. 4.2, R in metres) and their average; "
            "AP and F1 averaged over 3D IoU 0.05:0.05:0.50 on the final scene; motion precision/recall over "
            "(object, frame) pairs; fps = frames / wall time of `egograph run` (evaluation excluded). "
            + ("Held ids survived = interactions whose held object has the same track id before the grasp and "
               "after the release / interactions with a track of it on both sides, summed over the sequences "
               "(`egograph.sparse.survival`). " if s.survival else "")
            + ("Dup = duplicate tracks at the final frame (summed over the sequences in the mean row); ATE / RPE = "
               "RMSE (cm, evo) of the camera positions against gt/poses.txt, only where a mode changes the input poses "
               "(the camera-only row is the input trajectory itself); Loops = object-level loop closures accepted / "
               "rejected / wrong (wrong = linking two different GT objects). " if "| Dup |" in self.table() else "")
            + "Best value per column in bold.",
            "",
            "## Per sequence",
        ]
        for seq in s.sequences:
            src = (f"preset {seq.preset}, seed {seq.seed}, frames {seq.frames or 'default'}, "
                   f"size {'x'.join(map(str, seq.size)) if seq.size else 'default'}") if seq.preset else (
                f"ADT {seq.adt}" if seq.adt else f"folder {seq.path}")
            lines += ["", f"### {seq.name} ({src}{'' if seq.in_mean else '; not in the mean'})", "", self.sequence_table(seq.name)]
        if s.skipped:
            lines += ["", "## Skipped sequences", ""] + [f"- `{n}`: {r}" for n, r in s.skipped]
        if self.failures:
            lines += ["", "## Failed runs", ""]
            lines += [f"- `{r.sequence}` / `{r.method}`: {r.error}" for r in self.failures]
        return "\n".join(lines) + "\n"

    def write(self) -> list[Path]:
        """results.json, table.md and the plots under :attr:`out`."""
        self.out.mkdir(parents=True, exist_ok=True)
        written = [_atomic_write(self.out / "results.json", json.dumps(_jsonable(self.to_dict()), indent=1) + "\n"),
                   _atomic_write(self.out / "table.md", self.markdown())]
        plot = _plotters()
        if plot is None:
            log.warning("egograph.viz is not available: no plots written")
        else:
            plot_curves, plot_thresholds = plot
            curves = self.curves()
            if curves:
                p = self.out / "pcl_time.png"
                plot_curves(curves, p, xlabel="sequence progress (%)",
                            title=f"PCL_0.3 over time, mean over {len(self.mean_sequences())} sequence(s)")
                written.append(p)
            th = self.by_threshold()
            if th:
                p = self.out / "pcl_threshold.png"
                plot_thresholds(th, p, title=f"PCL by radius, mean over {len(self.mean_sequences())} sequence(s)")
                written.append(p)
            for seq in self.suite.sequences:
                per = {}
                for m in self.suite.methods:
                    r = self.record(seq.name, m.name)
                    if r is not None and r.ok and r.metrics and (c := _curve(r.metrics)) is not None:
                        per[m.label] = c
                if per:
                    p = self.out / "per_sequence" / f"{seq.name}_pcl_time.png"
                    p.parent.mkdir(exist_ok=True)
                    plot_curves(per, p, title=f"PCL_0.3 over time: {seq.name}")
                    written.append(p)
        self.written = written
        return written
