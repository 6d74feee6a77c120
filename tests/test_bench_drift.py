"""The drift suite's pieces: poses = "gt", the camera-only baseline and the drift columns."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from egograph.bench import format_table, load_suite, metrics_row, parse_suite
from egograph.bench.runner import RunJob, execute_run, prepare_sequence
from egograph.errors import ConfigError
from egograph.io.sequence import read_poses_file

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "configs" / "dense.toml")


def _suite(tmp_path, text: str):
    return parse_suite(__import__("tomllib").loads(text), tmp_path / "s.toml")


def test_drift_suite_loads_with_a_gt_pose_variant_per_sequence():
    s = load_suite(ROOT / "configs" / "bench" / "drift.toml")
    jobs = s.jobs()
    clean = [q for q, m in jobs if m.name == "heuristic-clean"]
    drift = [q for q, m in jobs if m.name == "heuristic-drift"]
    assert len(clean) == len(drift) >= 4
    for c, d in zip(clean, drift):
        assert c.name == d.name and c.poses == "gt" and d.poses == "input"
        assert c.cache_key() == d.cache_key() + "-gtposes"
    assert sum(q.preset == "apartment-vio" and q.in_mean for q in drift) == 3
    assert all(q.frames >= 1200 for q in drift)  # a realistic pace: ~0.1 m between frames while walking
    assert s.method("camera-only").baseline == "input-trajectory"


def test_poses_option_is_checked(tmp_path):
    base = f'[suite]\nconfig = "{CONFIG}"\n[methods.h]\noverrides = {{ pipeline.mode = "heuristic" }}\n'
    with pytest.raises(ConfigError, match="poses must be one of"):
        _suite(tmp_path, base + '[[sequences]]\npreset = "tiny"\nposes = "clean"\n')
    with pytest.raises(ConfigError, match="poses must be one of"):
        _suite(tmp_path, base.replace("[methods.h]", '[methods.h]\nposes = "truth"') + '[[sequences]]\npreset = "tiny"\n')
    with pytest.raises(ConfigError, match="synthetic presets only"):
        _suite(tmp_path, base + f'[[sequences]]\npath = "{tmp_path}"\nposes = "gt"\n')
    with pytest.raises(ConfigError, match="synthetic presets only"):
        _suite(tmp_path, base.replace("[methods.h]", '[methods.h]\nposes = "gt"') + f'[[sequences]]\npath = "{tmp_path}"\n')
    with pytest.raises(ConfigError, match="baseline must be one of"):
        _suite(tmp_path, base.replace("[methods.h]", '[methods.h]\nbaseline = "imu"') + '[[sequences]]\npreset = "tiny"\n')
    ok = _suite(tmp_path, base + '[[sequences]]\npreset = "tiny"\nposes = "gt"\n')
    assert ok.jobs()[0][0].poses == "gt"


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("drift")
    s = parse_suite(__import__("tomllib").loads(
        f'[suite]\nconfig = "{CONFIG}"\n[methods.cam]\nbaseline = "input-trajectory"\n'
        '[[sequences]]\npreset = "kitchen-vio"\nseed = 1\nframes = 30\nsize = [48, 36]\n'), tmp / "s.toml")
    spec = s.sequences[0]
    return s, spec, prepare_sequence(spec, tmp / "cache"), prepare_sequence(replace(spec, poses="gt"), tmp / "cache"), tmp


def test_gt_pose_variant_has_the_clean_poses_and_the_same_frames(prepared):
    _, _, seq, seq_gt, _ = prepared
    assert seq != seq_gt and seq_gt.name.endswith("-gtposes")
    _, clean = read_poses_file(seq / "gt" / "poses.txt")
    _, read_gt = read_poses_file(seq_gt / "poses.txt")
    _, read = read_poses_file(seq / "poses.txt")
    assert np.allclose(read_gt, clean, atol=1e-6) and not np.allclose(read, clean, atol=1e-3)
    assert (seq / "masks" / "000029.png").read_bytes() == (seq_gt / "masks" / "000029.png").read_bytes()
    assert json.loads((seq / "meta.json").read_text())["pose_source"] == "open_loop"
    assert "pose_source" not in json.loads((seq_gt / "meta.json").read_text())  # missing = ground_truth


def test_camera_only_baseline_reports_the_input_trajectory_errors(prepared):
    s, spec, seq, _, tmp = prepared
    from evo.core import metrics
    from evo.core.trajectory import PoseTrajectory3D

    rec = execute_run(RunJob(spec, s.method("cam"), tmp / "cache", tmp / "runs" / "cam"))
    assert rec.ok, rec.error
    tr = rec.metrics["trajectory"]
    assert json.loads((tmp / "runs" / "cam" / "metrics.json").read_text())["trajectory"]["ate_rmse"] == tr["ate_rmse"]
    stamps, read = read_poses_file(seq / "poses.txt")
    _, clean = read_poses_file(seq / "gt" / "poses.txt")
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((PoseTrajectory3D(poses_se3=list(clean), timestamps=stamps * 1e-9),
                      PoseTrajectory3D(poses_se3=list(read), timestamps=stamps * 1e-9)))
    assert tr["ate_rmse"] == pytest.approx(ape.get_statistic(metrics.StatisticsType.rmse), rel=1e-6)
    assert tr["ate_rmse"] > 0.01
    row = metrics_row(rec.metrics)
    assert row["ate_cm"] == pytest.approx(100 * tr["ate_rmse"]) and row["pcl_avg"] is None


def test_drift_columns_read_counts_trajectory_and_loop_closures():
    m = {"pcl": {"avg": 50.0}, "counts": {"duplicates": 7}, "trajectory": {"ate_rmse": 0.25, "rpe_rmse": 0.004},
         "loop_closures": {"accepted": 12, "rejected": 3, "wrong": 0}}
    r = metrics_row(m)
    assert (r["duplicates"], r["ate_cm"], r["rpe_cm"], r["loops"]) == (7.0, 25.0, 0.4, (12, 3, 0))
    heur = metrics_row({"pcl": {"avg": 40.0}, "counts": {"duplicates": 30}, "trajectory": None})
    assert "loops" not in heur and "ate_cm" not in heur
    lines = format_table([("graph", r), ("heuristic", heur)]).splitlines()
    assert lines[0].endswith("| Dup | ATE (cm) | RPE (cm) | Loops acc/rej/wrong | fps |")
    assert lines[2].endswith("| **7.00** | 25.00 | 0.40 | 12/3/0 | – |")
    assert lines[3].endswith("| 30.00 | – | – | – | – |")
