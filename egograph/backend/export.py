"""Export an estimator's factor graph for inspection."""

from __future__ import annotations

from pathlib import Path

import gtsam

from egograph.backend.base import OBJECT_KEYS, graph_summary
from factors.keys import KeyScheme
from factors.records import FactorRecord, to_factor


def key_formatter(keys: KeyScheme = OBJECT_KEYS):
    """Key names for Graphviz: ``x12`` (camera), ``l7.0`` (track 7, static
    segment 0), ``o7@120`` (track 7 moving at frame 120)."""

    def fmt(k: int) -> str:
        kind, a, b = keys.decode(k)
        if kind == "camera":
            return f"{keys.camera_symbol}{a}"
        if kind == "landmark":
            return f"{keys.object_symbol}{a}.{b}"
        if kind == "moving":
            return f"{keys.motion_symbol or keys.object_symbol}{a}@{b}"
        return gtsam.DefaultKeyFormatter(k)

    return fmt


def records_graph(records: list[FactorRecord], kernel=None) -> gtsam.NonlinearFactorGraph:
    g = gtsam.NonlinearFactorGraph()
    for r in records:
        g.add(to_factor(r, kernel))
    return g


def estimator_records(est) -> list[FactorRecord]:
    """The factor records an estimator holds (offline: the batch graph once
    finalised, else the online pass)."""
    if getattr(est, "batch_records", None):
        return list(est.batch_records)
    live = getattr(est, "live", est)
    if hasattr(live, "records"):
        return list(live.records)
    return [r for _, recs in live.window for r in recs]


def export_graph(est, out_dir: str | Path, name: str = "graph") -> dict:
    """Write ``name.dot`` (Graphviz, at the current estimates),
    ``name.txt`` (GTSAM serialisation) and return the factor/key summary
    (counts per factor kind and key symbol)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    recs = estimator_records(est)
    layer = est.layer
    graph = records_graph(recs, layer.kernel)
    values = gtsam.Values()
    cams = getattr(getattr(est, "live", est), "cams", None)
    for k in {k for r in recs for k in r.keys}:
        kind, a, _ = OBJECT_KEYS.decode(k)
        if kind == "camera" and cams is not None:
            values.insert(k, gtsam.Pose3(cams[a]))
        elif k in layer.poses:
            values.insert(k, gtsam.Pose3(layer.poses[k]))
    graph.saveGraph(str(out / f"{name}.dot"), values, key_formatter())
    (out / f"{name}.txt").write_text(graph.serialize())
    return graph_summary(recs)
