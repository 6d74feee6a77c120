"""The smoke suite end to end with the real generator, pipeline, evaluation
and plots: in this process, and as tasks on a local Ray instance."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from egograph.bench import load_suite, run_suite
from egograph.bench.table import PCL_RADII

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / "configs" / "bench" / "smoke.toml"


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench")
    result = run_suite(SMOKE, out=root / "serial", workers=1, progress=False)
    return root, result


def test_smoke_suite_end_to_end(smoke):
    root, result = smoke
    suite = load_suite(SMOKE)
    out = root / "serial"
    assert [(r.sequence, r.method) for r in result.records] == [(s.name, m.name) for s, m in suite.jobs()]
    assert not result.failures, [r.error for r in result.failures]
    data = json.loads((out / "results.json").read_text())
    assert data["schema_version"] == 1
    assert data["command"].startswith(f"egograph bench --suite {SMOKE}")
    assert data["executor"] == "in-process" and data["machine"]["cpus_usable"] >= 1
    seq = suite.sequences[0]
    cached = root / "cache" / seq.cache_key()
    assert data["sequence_paths"] == {seq.name: str(cached)}
    assert json.loads((cached / "meta.json").read_text())["num_frames"] == seq.frames
    for run in data["runs"]:
        m = run["metrics"]
        assert run["status"] == "ok"
        assert set(PCL_RADII) | {"avg"} <= set(m["pcl"])
        assert all(0.0 <= m["pcl"][r] <= 100.0 for r in PCL_RADII)
        assert run["summary"]["frames"] == seq.frames and run["summary"]["fps"] > 0
        run_dir = Path(run["run_dir"])
        assert run_dir == out / "runs" / seq.name / run["method"]
        assert json.loads((run_dir / "metrics.json").read_text()) == m
        # the row of the table is the run's own metrics (one sequence: mean == the run)
        row = result.mean(run["method"])["row"]
        assert row["pcl_0.3"] == pytest.approx(m["pcl"]["0.3"]) and row["ap"] == pytest.approx(m["ap"])
    modes = {r["method"]: json.loads((Path(r["run_dir"]) / "summary.json").read_text())["mode"] for r in data["runs"]}
    assert modes == {"egotrack3d": "heuristic", "egograph-online": "online"}
    md = (out / "table.md").read_text()
    assert result.table() in md
    assert md.count("| EgoTrack3D (merge) |") == 2  # mean table and the per-sequence table
    for name in ("pcl_time.png", "pcl_threshold.png", f"per_sequence/{seq.name}_pcl_time.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name


def test_smoke_suite_on_a_local_ray_instance(smoke):
    root, serial = smoke
    result = run_suite(SMOKE, out=root / "ray", workers=2, ray_address="local", progress=False)
    assert result.executor == "ray (local, 2 CPUs)"
    assert not result.failures, [r.error for r in result.failures]
    # same sequence from the cache, same deterministic pipeline: same scores as in-process
    for r in result.records:
        s = serial.record(r.sequence, r.method)
        assert r.metrics["pcl"] == s.metrics["pcl"] and r.metrics["ap"] == s.metrics["ap"]
        assert Path(r.run_dir) == root / "ray" / "runs" / r.sequence / r.method
    assert (root / "ray" / "table.md").is_file() and (root / "ray" / "results.json").is_file()
