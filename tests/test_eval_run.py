"""``evaluate_run`` end to end on run and sequence folders built in tmp_path.

Scene (12 frames at 30 fps, 0.2 m cubes): GT 1 (A) at (0, 0, 2), GT 2 (B)
at (1, 0, 2) visible from frame 4 on, GT 3 (C) at x = 2 until frame 5, then
+0.06 m per frame (x = 2.36 at frame 11). C "moves" (>= 0.10 m within the
next 10 frames) at frames 0..9: from t <= 9 frame 11 is at least 0.12 m
away; at t = 10 only 0.06 m is left.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from egograph.cli import main
from egograph.errors import InputError
from egograph.eval import EvalSettings, evaluate_run, mean_over_sequences
from egograph.eval.testing import track, write_gt_sequence, write_run

N = 12


def scene() -> tuple[np.ndarray, np.ndarray]:
    c = np.zeros((N, 3, 3))
    c[:, 0] = [0, 0, 2]
    c[:, 1] = [1, 0, 2]
    c[:, 2] = [2, 0, 2]
    c[6:, 2, 0] = 2 + 0.06 * np.arange(1, N - 5)
    vis = np.full((N, 3), 500)
    vis[:4, 1] = 0
    return c, vis


def poses(dy: float = 0.0) -> np.ndarray:
    T = np.tile(np.eye(4), (N, 1, 1))
    T[:, 0, 3] = 0.1 * np.arange(N)
    T[:, 2, 3] = 0.05 * (np.arange(N) % 2)
    T[:, 1, 3] = dy
    return T


def perfect_frames(c: np.ndarray, vis: np.ndarray) -> list[list[dict]]:
    frames = []
    for t in range(N):
        seen = vis[: t + 1].max(axis=0) > 0
        frames.append(
            [track(g + 1, c[t, g], mask_id=g + 1, moving=(g == 2 and t <= 9)) for g in range(3) if seen[g]]
        )
    return frames


def test_perfect_run_scores_100_and_writes_metrics(tmp_path):
    c, vis = scene()
    seq = write_gt_sequence(tmp_path / "seq", [1, 2, 3], c, vis, poses=poses())
    run = write_run(tmp_path / "run", perfect_frames(c, vis), poses=poses())
    rep = evaluate_run(seq, run)
    m = json.loads((run / "metrics.json").read_text())
    assert m == rep.to_dict()
    assert m["schema_version"] == 1
    assert m["pcl"] == {"0.1": 100.0, "0.2": 100.0, "0.3": 100.0, "0.6": 100.0, "0.9": 100.0, "1.2": 100.0, "avg": 100.0}
    assert m["pcl_curve"]["frames"] == [0, 10, 11]
    assert m["pcl_curve"]["0.3"] == [100.0, 100.0, 100.0]
    assert m["ap"] == 100.0 and m["f1"] == 100.0
    assert set(m["ap_per_iou"]) == {"0.05", "0.1", "0.15", "0.2", "0.25", "0.3", "0.35", "0.4", "0.45", "0.5"}
    # motion: C is tracked and visible at every frame, flagged moving exactly at 0..9
    assert m["motion"] == {"precision": 100.0, "recall": 100.0, "tp": 10, "fp": 0, "fn": 0}
    assert m["trajectory"] is None  # the run kept the input poses
    assert m["counts"]["num_tracks"] == 3 and m["counts"]["duplicates"] == 0 and m["counts"]["num_gt_seen"] == 3
    # pairwise: every processed frame shows the same objects; all right
    pw = m["pairwise_pcl"]
    assert pw["offsets_frames"] == [0, 30, 60, 150, 300]
    assert pw["0.3"][0] == 100.0
    assert "PCL_0.3" in rep.table() and "100.00" in rep.table()
    before = (run / "metrics.json").read_text()
    rep5 = evaluate_run(seq, run, settings=EvalSettings(curve_every=5, radii=(0.3,)), write=False)
    assert rep5.to_dict()["pcl_curve"]["frames"] == [0, 5, 10, 11]
    assert list(rep5.to_dict()["pcl"]) == ["0.3", "avg"]
    assert (run / "metrics.json").read_text() == before


def test_errors_through_a_mask_id_map_and_refined_poses(tmp_path):
    """The masks of A were split into ids 11 and 12 (gt/mask_id_map.json maps
    both to 1; 2 -> 2, 3 -> 3). Final map: track 1 (mask 11) on A, track 2
    (mask 12) 0.05 m off A -> a duplicate of A; track 3 (mask 2) on B; no
    track for C; track 4 (mask 99, not in the map) far away.
    PCL_R = correct 1 (B) / (3 GT + 4 tracks - 2 paired) = 20 at every R.
    AP/F1 (all scores 1, visited in id order): IoU(track 1, A) = 1; track 2
    vs A: overlap 0.15 x 0.2 x 0.2 = 0.006 m^3, union 0.010 -> 0.6 but A is
    taken -> FP; track 3 -> B TP; track 4 FP. TP [1, 0, 1, 0] of 3 GT at
    every threshold <= 0.5: recall 1/3, 1/3, 2/3, 2/3, envelope 1, 2/3, 2/3,
    1/2 -> AP = (34 * 1 + 33 * 2/3 + 34 * 0) / 101 = 56/101 = 55.45 %;
    F1 = 2 (1/2)(2/3) / (1/2 + 2/3) = 57.14 %.
    Poses: input = clean + 0.1 m in y, the run recovered the clean ones:
    ATE 0, input ATE 0.1 m."""
    c, vis = scene()
    seq = write_gt_sequence(
        tmp_path / "seq", [1, 2, 3], c, vis, poses=poses(0.1), gt_poses=poses(), mask_id_map={11: 1, 12: 1, 2: 2, 3: 3}
    )
    objs = [
        track(1, c[-1, 0], mask_id=11),
        track(2, c[-1, 0] + [0.05, 0, 0], mask_id=12),
        track(3, c[-1, 1], mask_id=2),
        track(4, [9, 9, 9], mask_id=99),
    ]
    run = write_run(tmp_path / "run", {t: objs for t in range(N)}, poses=poses())
    m = evaluate_run(seq, run).to_dict()
    assert all(v == 20.0 for v in m["pcl"].values())
    assert m["ap"] == pytest.approx(100 * 56 / 101, abs=1e-4)
    assert m["f1"] == pytest.approx(100 * 4 / 7, abs=1e-4)
    assert m["counts"]["duplicates"] == 1 and m["counts"]["missed"] == 1 and m["counts"]["unmatched_tracks"] == 1
    assert m["trajectory"]["ate_rmse"] == pytest.approx(0.0, abs=1e-6)
    assert m["trajectory"]["input_ate_rmse"] == pytest.approx(0.1, abs=1e-6)
    assert m["trajectory"]["reference"] == "gt/poses.txt"
    # motion: C has no track -> no pairs for it; A and B never move and are never flagged
    assert (m["motion"]["tp"], m["motion"]["fp"], m["motion"]["fn"]) == (0, 0, 0)


def test_cli_eval_prints_the_table(tmp_path, capsys):
    c, vis = scene()
    seq = write_gt_sequence(tmp_path / "seq", [1, 2, 3], c, vis)
    run = write_run(tmp_path / "run", perfect_frames(c, vis))
    assert main(["eval", str(seq), str(run)]) == 0
    out = capsys.readouterr().out
    assert "PCL_0.1" in out and "AP@" in out
    assert (run / "metrics.json").is_file() and not (run / "metrics.json.tmp").exists()


def test_bad_inputs_name_file_and_frame(tmp_path):
    c, vis = scene()
    seq = write_gt_sequence(tmp_path / "seq", [1, 2, 3], c, vis)
    with pytest.raises(InputError, match="tracks.jsonl"):
        evaluate_run(seq, (tmp_path / "empty").mkdir() or tmp_path / "empty")
    run = write_run(tmp_path / "run", {0: [track(1, c[0, 0], mask_id=1)], 40: [track(1, c[0, 0], mask_id=1)]})
    with pytest.raises(InputError, match="frame 40") as e:
        evaluate_run(seq, run)
    assert e.value.frame == 40 and e.value.path.name == "tracks.jsonl"
    bad = tmp_path / "bad"
    write_run(bad, [[track(1, c[0, 0], mask_id=1)], [track(1, c[0, 0], mask_id=1)]])
    lines = (bad / "tracks.jsonl").read_text().splitlines()
    d = json.loads(lines[1])
    d["objects"][0]["center"] = [0.0, "x", 1.0]
    (bad / "tracks.jsonl").write_text(lines[0] + "\n" + json.dumps(d) + "\n")
    with pytest.raises(InputError) as e:
        evaluate_run(seq, bad)
    assert e.value.frame == 1
    dup = write_run(tmp_path / "dup", [[track(1, c[0, 0], mask_id=1), track(1, c[0, 1], mask_id=2)]])
    with pytest.raises(InputError, match="appears twice") as e:
        evaluate_run(seq, dup)
    assert e.value.frame == 0
    short = write_run(tmp_path / "short", [[], [track(1, [0.0, 1.0], mask_id=1)]])
    with pytest.raises(InputError, match="3 numbers") as e:
        evaluate_run(seq, short)
    assert e.value.frame == 1
    nogt = tmp_path / "nogt"
    write_gt_sequence(nogt, [1], c[:, :1], vis[:, :1])
    import shutil

    shutil.rmtree(nogt / "gt")
    with pytest.raises(InputError, match="ground truth"):
        evaluate_run(nogt, run)


def test_mean_over_sequences():
    """Two sequences: PCL_0.3 60 and 80 -> 70; a null AP is skipped; motion
    counts are pooled (tp 3 + 1, fp 1 + 3 -> precision 50); curves of
    different lengths are averaged on normalised time."""
    def metrics(p, ap, tp, fp, frames, curve):
        return {
            "sequence": "s",
            "pcl": {"0.3": p, "avg": p},
            "pcl_curve": {"frames": frames, "0.3": curve, "avg": curve},
            "pairwise_pcl": {"offsets_frames": [0], "offsets_s": [0.0], "num_queries": 1, "pairs": [3], "0.3": [p]},
            "ap": ap,
            "f1": 50.0,
            "ap_per_iou": {"0.05": ap},
            "f1_per_iou": {"0.05": 50.0},
            "motion": {"precision": None, "recall": None, "tp": tp, "fp": fp, "fn": 0},
            "trajectory": None,
            "counts": {"num_tracks": 2},
        }

    m = mean_over_sequences([metrics(60.0, None, 3, 1, [0, 10], [100.0, 60.0]), metrics(80.0, 40.0, 1, 3, [0, 5, 20], [100.0, 90.0, 80.0])])
    assert m["pcl"]["0.3"] == 70.0 and m["ap"] == 40.0
    assert m["motion"]["precision"] == 50.0 and m["motion"]["recall"] == 100.0
    assert m["counts"]["num_tracks"] == 4 and m["num_sequences"] == 2
    assert m["pcl_curve"]["0.3"][0] == 100.0 and m["pcl_curve"]["0.3"][-1] == 70.0
    assert m["pairwise_pcl"]["pairs"] == [6] and m["trajectory"] is None
