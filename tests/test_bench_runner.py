"""run_suite's logic with the heavy parts replaced by small fakes: jobs, caching,
failures, the mean over sequences, results.json / table.md / plots.

The fakes give every (sequence, mode) known metrics, so the expected means are
worked out by hand below. The real end-to-end run is in test_bench_smoke.py.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from egograph.bench import jobs, results
from egograph.bench import run_suite

REPO = Path(__file__).resolve().parents[1]
DENSE = REPO / "configs" / "dense.toml"

SUITE = f"""
[suite]
name = "fake"
config = "{DENSE}"

[[sequences]]
name = "A"
preset = "tiny"
seed = 0
frames = 11

[[sequences]]
name = "B"
preset = "tiny"
seed = 1
frames = 21

[[sequences]]
name = "C"
preset = "apartment"
frames = 5
in_mean = false
methods = ["heur"]

[methods.heur]
label = "Heuristic"
overrides = {{ pipeline.mode = "heuristic" }}

[methods.graph]
label = "Graph"
overrides = {{ pipeline.mode = "online" }}
"""

# (sequence, mode) -> (PCL at every R, AP, F1, motion tp/fp/fn, fps, PCL_0.3 curve values at frames 0 and last)
TRUTH = {
    ("A", "heuristic"): (40.0, 30.0, 50.0, (3, 1, 0), 10.0, (100.0, 50.0)),
    ("B", "heuristic"): (60.0, 50.0, 70.0, (1, 1, 2), 30.0, (100.0, 100.0)),
    ("C", "heuristic"): (0.0, 0.0, 0.0, (0, 0, 0), 1.0, (0.0, 0.0)),
    ("A", "online"): (80.0, 60.0, 90.0, (2, 0, 2), 5.0, (100.0, 80.0)),
    ("B", "online"): (70.0, 40.0, 80.0, (4, 0, 0), 7.0, (100.0, 60.0)),
}


def fake_metrics(seq: str, mode: str, last_frame: int) -> dict:
    pcl, ap, f1, (tp, fp, fn), _, (c0, c1) = TRUTH[(seq, mode)]
    radii = ("0.1", "0.2", "0.3", "0.6", "0.9", "1.2")
    return {
        "schema_version": 1,
        "sequence": seq,
        "pcl": {**{r: pcl for r in radii}, "avg": pcl},
        "pcl_curve": {"frames": [0, last_frame], **{r: [c0, c1] for r in radii}, "avg": [c0, c1]},
        "ap": ap,
        "f1": f1,
        "ap_per_iou": {"0.25": ap},
        "f1_per_iou": {"0.25": f1},
        "motion": {"precision": None, "recall": None, "tp": tp, "fp": fp, "fn": fn},
        "trajectory": None,
        "counts": {"tracks": 1},
    }


@pytest.fixture
def fakes(tmp_path, monkeypatch):
    log = tmp_path / "generated.log"  # a file, so calls from worker processes count too
    plots: dict[str, object] = {}

    def generate(preset, seed, out, frames, size):
        out.mkdir(parents=True)
        (out / "meta.json").write_text(json.dumps({"name": out.name, "num_frames": frames}))
        with open(log, "a") as f:
            f.write(f"{preset} {seed} {frames}\n")

    def run_sequence(seq, cfg, out, max_frames):
        meta = json.loads((Path(seq) / "meta.json").read_text())
        name = {(0, 11): "A", (1, 21): "B", (0, 5): "C"}[(int(Path(seq).name.split("-s")[1].split("-")[0]), meta["num_frames"])]
        mode = cfg.pipeline.mode
        if (name, mode) == ("B", "online") and FAIL["on"]:
            raise RuntimeError("solver exploded")
        out.mkdir(parents=True)
        (out / "which.json").write_text(json.dumps([name, mode, meta["num_frames"]]))
        fps = TRUTH[(name, mode)][4]
        return SimpleNamespace(to_dict=lambda: {"frames": meta["num_frames"], "fps": fps, "mode": mode})

    def evaluate_run(seq, run):
        name, mode, n = json.loads((Path(run) / "which.json").read_text())
        (Path(run) / "metrics.json").write_text(json.dumps(fake_metrics(name, mode, n - 1)))

    def plot_curves(curves, path, **kw):
        plots[Path(path).name] = curves
        Path(path).write_bytes(b"png")

    def plot_thresholds(values, path, **kw):
        plots[Path(path).name] = values
        Path(path).write_bytes(b"png")

    FAIL = {"on": False}
    monkeypatch.setattr(jobs, "_synth_generate", generate)
    monkeypatch.setattr(jobs, "_run_sequence", run_sequence)
    monkeypatch.setattr(jobs, "_evaluate_run", evaluate_run)
    monkeypatch.setattr(results, "_plotters", lambda: (plot_curves, plot_thresholds))
    suite = tmp_path / "fake.toml"
    suite.write_text(SUITE)
    return SimpleNamespace(suite=suite, log=log, plots=plots, fail=FAIL)


def test_run_suite_means_results_and_table(tmp_path, fakes):
    out = tmp_path / "res"
    result = run_suite(fakes.suite, out=out, workers=1, progress=False, command="egograph bench --suite fake.toml")
    # 2 methods on A and B, one on C
    assert [(r.sequence, r.method) for r in result.records] == [
        ("A", "heur"), ("A", "graph"), ("B", "heur"), ("B", "graph"), ("C", "heur")]
    assert all(r.ok for r in result.records)
    assert result.mean_sequences() == ["A", "B"]  # C is in_mean = false

    heur = result.mean("heur")["row"]
    # PCL (40 + 60) / 2 = 50, AP (30 + 50) / 2 = 40, F1 (50 + 70) / 2 = 60;
    # motion pooled: tp 3 + 1 = 4, fp 1 + 1 = 2, fn 0 + 2 = 2 -> P = R = 4/6 = 66.67 %; fps (10 + 30) / 2 = 20
    assert heur["pcl_0.3"] == pytest.approx(50.0) and heur["pcl_avg"] == pytest.approx(50.0)
    assert heur["ap"] == pytest.approx(40.0) and heur["f1"] == pytest.approx(60.0)
    assert heur["motion_p"] == pytest.approx(200 / 3) and heur["motion_r"] == pytest.approx(200 / 3)
    assert heur["fps"] == pytest.approx(20.0)
    graph = result.mean("graph")["row"]
    # PCL (80 + 70) / 2 = 75; motion tp 6, fp 0, fn 2 -> P 100, R 75; fps 6
    assert graph["pcl_1.2"] == pytest.approx(75.0)
    assert (graph["motion_p"], graph["motion_r"], graph["fps"]) == pytest.approx((100.0, 75.0, 6.0))

    data = json.loads((out / "results.json").read_text())
    assert data["schema_version"] == 1 and data["command"] == "egograph bench --suite fake.toml"
    assert data["mean_over"] == ["A", "B"] and data["failures"] == []
    assert {"cpu", "cpus_usable", "python", "packages"} <= set(data["machine"])
    assert [m["name"] for m in data["suite"]["methods"]] == ["heur", "graph"]
    assert data["mean"]["heur"]["metrics"]["motion"] == {"precision": pytest.approx(200 / 3), "recall": pytest.approx(200 / 3),
                                                          "tp": 4, "fp": 2, "fn": 2}
    by_run = {(r["sequence"], r["method"]): r for r in data["runs"]}
    assert by_run[("C", "heur")]["metrics"]["pcl"]["0.3"] == 0.0
    assert by_run[("A", "graph")]["summary"]["fps"] == 5.0
    assert Path(by_run[("A", "graph")]["run_dir"]) == out / "runs" / "A" / "graph"

    md = (out / "table.md").read_text()
    assert "| Heuristic | 50.00 | 50.00 | 50.00 | 50.00 | 50.00 | 50.00 | 50.00 | – | 40.00 | – | 60.00 | 66.67 | 66.67 | 20.0 |" in md
    assert "| Graph | **75.00** | **75.00** | **75.00** | **75.00** | **75.00** | **75.00** | **75.00** | – | **50.00** | – | **85.00** | **100.00** | **75.00** | 6.0 |" in md
    assert "### C (preset apartment, seed 0, frames 5, size default; not in the mean)" in md
    assert result.table() in md

    # plots: mean PCL_0.3 over normalised time; A falls 100 -> 50 and B stays 100,
    # so halfway through the heuristic mean is (75 + 100) / 2 = 87.5 %
    xs, ys = fakes.plots["pcl_time.png"]["Heuristic"]
    assert xs[0] == 0.0 and xs[-1] == pytest.approx(100.0) and len(xs) == 101
    assert ys[50] == pytest.approx(87.5) and ys[-1] == pytest.approx(75.0)
    assert fakes.plots["pcl_threshold.png"]["Graph"] == {0.1: 75.0, 0.2: 75.0, 0.3: 75.0, 0.6: 75.0, 0.9: 75.0, 1.2: 75.0}
    per_c = fakes.plots["C_pcl_time.png"]
    assert list(per_c) == ["Heuristic"] and per_c["Heuristic"] == ([0.0, 4.0], [0.0, 0.0])
    for name in ("pcl_time.png", "pcl_threshold.png", "per_sequence/A_pcl_time.png"):
        assert (out / name).is_file()


def test_generation_is_cached_per_parameters(tmp_path, fakes):
    run_suite(fakes.suite, out=tmp_path / "r1", workers=1, progress=False)
    assert sorted(fakes.log.read_text().splitlines()) == ["apartment 0 5", "tiny 0 11", "tiny 1 21"]
    # a second suite run in a sibling results folder shares <out>/../cache: nothing regenerated
    run_suite(fakes.suite, out=tmp_path / "r2", workers=1, progress=False)
    assert len(fakes.log.read_text().splitlines()) == 3
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == [
        "apartment-s0-f5-default", "tiny-s0-f11-default", "tiny-s1-f21-default"]
    # a cache entry made with other parameters (or half-written: no marker) is regenerated
    marker = tmp_path / "cache" / "tiny-s0-f11-default" / "bench_key.json"
    marker.write_text(json.dumps({"key": "tiny-s0-f11-default", "seed": 99}))
    run_suite(fakes.suite, out=tmp_path / "r3", workers=1, progress=False)
    assert fakes.log.read_text().splitlines()[3:] == ["tiny 0 11"]
    assert not any(p.name.startswith(".tmp") for p in (tmp_path / "cache").iterdir())


def test_a_failing_run_is_recorded_and_the_suite_goes_on(tmp_path, fakes):
    fakes.fail["on"] = True
    out = tmp_path / "res"
    result = run_suite(fakes.suite, out=out, workers=1, progress=False)
    bad = result.record("B", "graph")
    assert not bad.ok and bad.error == "RuntimeError: solver exploded"
    assert "solver exploded" in (out / "runs" / "B" / "graph" / "error.txt").read_text()
    assert [(r.sequence, r.method) for r in result.failures] == [("B", "graph")]
    # the graph mean is now over A only
    g = result.mean("graph")
    assert g["sequences"] == ["A"] and g["row"]["pcl_0.3"] == pytest.approx(80.0)
    md = (out / "table.md").read_text()
    assert "## Failed runs" in md and "- `B` / `graph`: RuntimeError: solver exploded" in md
    assert "| Graph (failed) |" in md
    assert "1 run(s) failed: B/graph" in result.table()


def test_process_pool_gives_the_same_results(tmp_path, fakes):
    serial = run_suite(fakes.suite, out=tmp_path / "serial", workers=1, progress=False)
    # fork: the worker processes inherit the fakes patched into this process
    pooled = run_suite(fakes.suite, out=tmp_path / "pool", workers=2, progress=False, mp_context="fork")
    assert pooled.executor == "process pool, 2 workers"
    assert [(r.sequence, r.method, r.ok) for r in pooled.records] == [(r.sequence, r.method, r.ok) for r in serial.records]
    for m in ("heur", "graph"):
        assert pooled.mean(m)["row"] == serial.mean(m)["row"]
    assert len(fakes.log.read_text().splitlines()) == 3  # generated once each (serial run); pool found the cache
