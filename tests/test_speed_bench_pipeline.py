"""bench_pipeline --repeat: one mode's repeated runs reported as their medians."""

import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bp():
    spec = importlib.util.spec_from_file_location("bench_pipeline", REPO / "benchmarks" / "bench_pipeline.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(main, worker, wall, first, stage):
    return {"main_cpu_s": main, "worker_cpu_s": worker, "cpu_s": main + worker, "wall_s": wall,
            "first_frame_s": first, "peak_rss_mb": 100.0, "frames": 300, "num_objects": 7,
            "gate": {"frames": 1}, "timings_ms": {"association": stage, "update": 2 * stage}}


def test_median_run_takes_each_figures_median_and_keeps_every_run(bp):
    runs = [_run(15.0, 9.0, 30.0, 2.0, 10.0), _run(13.0, 11.0, 35.0, None, 30.0), _run(14.0, 10.0, 20.0, 1.5, 20.0)]
    m = bp.median_run(runs)
    assert (m["main_cpu_s"], m["worker_cpu_s"], m["cpu_s"], m["wall_s"]) == (14.0, 10.0, 24.0, 30.0)
    assert m["first_frame_s"] == 1.75  # the runs that stamped one
    assert m["timings_ms"] == {"association": 20.0, "update": 40.0}
    assert [r["main_cpu_s"] for r in m["repeats"]] == [15.0, 13.0, 14.0]
    assert m["frames"] == 300 and m["num_objects"] == 7
    assert runs[0]["main_cpu_s"] == 15.0 and "repeats" not in runs[0]  # the inputs are left as they were


def test_one_run_is_itself(bp):
    r = _run(12.0, 8.0, 25.0, 1.6, 5.0)
    m = bp.median_run([r])
    assert {k: m[k] for k in r} == r and len(m["repeats"]) == 1
