"""The run folder writer and readers: round trip, atomicity, truncated lines."""

from __future__ import annotations

import json
import logging
import tomllib

import numpy as np
import pytest

from egograph.config import Config
from egograph.errors import InputError
from egograph.geometry import make_pose, quat_wxyz_to_matrix
from egograph.observations import FrameResult, Merge, TrackState, TrackSummary
from egograph.output import writer as W
from egograph.output.writer import RunWriter, read_scene, read_tracks, scene_boxes
from egograph.types import OrientedBox


def rot_z(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def track(tid, center, deg=0.0, extent=(0.2, 0.1, 0.3), moving=False, visible=True, counts=None, cov=None):
    return TrackState(
        track_id=tid,
        box=OrientedBox(np.array(center, float), rot_z(deg), np.array(extent, float)),
        moving=moving,
        num_points=100,
        first_seen=0,
        last_seen=0,
        visible=visible,
        mask_id_counts=counts or {},
        covariance=cov,
    )


def frame_result(i, tracks, merges=()):
    T = make_pose(rot_z(10.0 * i), [0.1 * i, 0.0, 1.5])
    return FrameResult(i, 1_000_000_000 + i * 33_333_333, T, list(tracks), [], list(merges))


def summary(tid, center, counts, points=None, moving=()):
    return TrackSummary(
        track_id=tid,
        box=OrientedBox(np.array(center, float), rot_z(30.0), np.array([0.2, 0.1, 0.3])),
        num_points=0 if points is None else len(points),
        first_seen=0,
        last_seen=2,
        moving_intervals=list(moving),
        merges=[Merge(kept_id=tid, removed_id=99, frame_index=1, overlap=0.42)],
        mask_id_counts=counts,
        points=np.zeros((0, 3)) if points is None else points,
        covariance=np.diag([1e-4, 2e-4, 3e-4]),
    )


@pytest.fixture
def writer(tmp_path):
    w = RunWriter(tmp_path / "run", Config(), "seqA", "online", "egotrack3d")
    yield w
    w.close()


def test_round_trip_frames_and_scene(tmp_path, writer):
    cov = np.array([[1e-4, 1e-6, 0], [1e-6, 2e-4, 0], [0, 0, 3e-4]])
    f0 = frame_result(0, [track(2, [1, 2, 3], 30.0, counts={7: 50, 3: 50}), track(1, [0.5, 0, 0], cov=cov)])
    f1 = frame_result(1, [track(1, [0.6, 0, 0], moving=True), track(2, [1, 2, 3], visible=False)], [Merge(1, 5, 1, 0.5)])
    writer.write_frame(f0)
    writer.write_frame(f1)
    # streamed: lines are on disk before close
    assert len((tmp_path / "run" / "tracks.jsonl").read_text().splitlines()) == 2
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5]], float)
    writer.write_scene(
        [summary(2, [1, 2, 3], {7: 10, 3: 40}), summary(1, [0.5, 0, 0], {4: 5}, points=pts, moving=[(1, 1)])],
        num_frames=2,
        camera_path=np.array([[0, 0, 1.5], [0.1, 0, 1.5]]),
        gt_map={3: 30, 4: 40},
    )
    writer.write_summary({"frames": 2, "wall_s": 0.5})
    writer.close()

    lines = list(read_tracks(tmp_path / "run"))
    assert [l["frame"] for l in lines] == [0, 1]
    assert lines[0]["timestamp_ns"] == 1_000_000_000
    np.testing.assert_allclose(np.reshape(lines[1]["T_world_camera"], (4, 4)), f1.T_world_camera, atol=1e-9)
    o = lines[0]["objects"]
    assert [x["id"] for x in o] == [1, 2]  # sorted by id
    assert o[1]["mask_id"] == 3  # tie 50/50 -> the smaller id
    assert o[0]["mask_id"] is None
    np.testing.assert_allclose(o[0]["cov_center"], cov, atol=1e-12)
    assert o[1]["cov_center"] is None
    boxes = scene_boxes(lines[0])
    np.testing.assert_allclose(boxes[2].center, [1, 2, 3])
    np.testing.assert_allclose(boxes[2].rotation, rot_z(30.0), atol=1e-6)
    np.testing.assert_allclose(o[1]["quat_wxyz"], [np.cos(np.pi / 12), 0, 0, np.sin(np.pi / 12)], atol=1e-7)
    assert lines[1]["objects"][0]["moving"] is True and lines[1]["objects"][1]["visible"] is False
    assert lines[1]["merges"] == [{"kept_id": 1, "removed_id": 5, "overlap": 0.5}]
    assert "merges" not in lines[0]

    scene = read_scene(tmp_path / "run")
    assert scene["schema_version"] == 1 and scene["sequence"] == "seqA" and scene["num_frames"] == 2
    assert scene["mode"] == "online" and scene["tracker"] == "egotrack3d"
    a, b = scene["objects"]
    assert (a["id"], b["id"]) == (1, 2)
    assert b["mask_id"] == 3 and b["gt_id"] == 30  # through the map
    assert a["mask_id"] == 4 and a["gt_id"] == 40
    assert b["mask_id_counts"] == {"3": 40, "7": 10}
    assert a["moving_intervals"] == [[1, 1]]
    assert a["merges"] == [{"frame": 1, "removed_id": 99, "overlap": 0.42}]
    np.testing.assert_allclose(a["cov_center"], np.diag([1e-4, 2e-4, 3e-4]))
    np.testing.assert_allclose(quat_wxyz_to_matrix(np.array(b["quat_wxyz"])), rot_z(30.0), atol=1e-6)
    assert scene["camera_path"] == [[0, 0, 1.5], [0.1, 0, 1.5]]
    np.testing.assert_allclose(W.read_object_points(tmp_path / "run", 1), pts)
    assert not (tmp_path / "run" / "objects" / "2.ply").exists()  # no points, no file
    assert json.loads((tmp_path / "run" / "summary.json").read_text()) == {"frames": 2, "wall_s": 0.5}
    cfg = tomllib.loads((tmp_path / "run" / "config.toml").read_text())
    assert cfg["pipeline"]["mode"] == Config().pipeline.mode
    assert cfg["association"]["max_cost"] == Config().association.max_cost


def test_gt_id_identity_and_predicted_masks(tmp_path):
    cfg = Config()
    w = RunWriter(tmp_path / "r", cfg, "s", "online", "egotrack3d")
    w.write_scene([summary(1, [0, 0, 0], {12: 3})], 0, np.zeros((0, 3)), None)
    assert read_scene(tmp_path / "r")["objects"][0]["gt_id"] == 12  # no map: mask id = GT id
    w.write_scene([summary(1, [0, 0, 0], {12: 3})], 0, np.zeros((0, 3)), {5: 6})
    assert read_scene(tmp_path / "r")["objects"][0]["gt_id"] == 12  # not in the map: itself (eval's rule)
    cfg.pipeline.mask_dir = "masks_pred"
    w2 = RunWriter(tmp_path / "r2", cfg, "s", "online", "egotrack3d")
    w2.write_scene([summary(1, [0, 0, 0], {12: 3})], 0, np.zeros((0, 3)), None)
    assert read_scene(tmp_path / "r2")["objects"][0]["gt_id"] is None  # predicted masks: no GT identity
    w2.write_scene([summary(1, [0, 0, 0], {12: 3})], 0, np.zeros((0, 3)), {12: 4})
    assert read_scene(tmp_path / "r2")["objects"][0]["gt_id"] == 4  # degraded masks with a map
    w.close()
    w2.close()


def test_deterministic_compact_floats(tmp_path):
    lines = []
    for name in ("a", "b"):
        w = RunWriter(tmp_path / name, Config(), "s", "online", "egotrack3d")
        w.write_frame(frame_result(3, [track(1, [1 / 3, -0.0, 2 / 3], 17.0)]))
        w.close()
        lines.append((tmp_path / name / "tracks.jsonl").read_bytes())
    assert lines[0] == lines[1]
    d = json.loads(lines[0])
    assert d["objects"][0]["center"] == [0.333333, 0.0, 0.666667]  # 6 decimals, -0.0 -> 0.0
    assert b"-0.0," not in lines[0] and b" " not in lines[0].strip()


def test_atomic_write_keeps_old_file_on_crash(tmp_path, monkeypatch):
    w = RunWriter(tmp_path / "r", Config(), "s", "online", "egotrack3d")
    w.write_scene([summary(1, [0, 0, 0], {1: 1})], 1, np.zeros((1, 3)), None)
    before = (tmp_path / "r" / "scene.json").read_bytes()

    def boom(*a, **k):
        raise RuntimeError("killed during fsync")

    monkeypatch.setattr(W.os, "fsync", boom)
    with pytest.raises(RuntimeError):
        w.write_scene([summary(1, [5, 5, 5], {1: 1})], 2, np.zeros((2, 3)), None)
    with pytest.raises(RuntimeError):
        w.write_summary({"frames": 3})
    monkeypatch.undo()
    assert (tmp_path / "r" / "scene.json").read_bytes() == before
    assert not (tmp_path / "r" / "summary.json").exists()
    assert [p.name for p in (tmp_path / "r").iterdir() if p.name.endswith(".tmp")] == []
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert (tmp_path / "r" / "scene.json").stat().st_mode == plain.stat().st_mode  # not mkstemp's 0600
    # a stale partial temp file (a SIGKILL between write and rename) does not disturb readers
    (tmp_path / "r" / ".scene.json.abc.tmp").write_text('{"schema_version": 1, "obj')
    assert read_scene(tmp_path / "r")["num_frames"] == 1
    w.close()


def test_rewrite_tracks_atomic_and_from_generator(tmp_path):
    w = RunWriter(tmp_path / "r", Config(), "s", "offline", "egotrack3d")
    for i in range(3):
        w.write_frame(frame_result(i, [track(1, [i, 0, 0])]))

    def shifted():  # reads the current file while the new one is written
        for line in read_tracks(tmp_path / "r"):
            line["objects"][0]["center"] = [line["frame"] + 0.1234567891, 0, 0]
            yield line

    w.rewrite_tracks(shifted())
    w.write_frame(frame_result(3, [track(1, [3, 0, 0])]))  # appending still works
    w.close()
    got = [l["objects"][0]["center"][0] for l in read_tracks(tmp_path / "r")]
    assert got == [0.123457, 1.123457, 2.123457, 3.0]

    w = RunWriter(tmp_path / "r", Config(), "s", "offline", "egotrack3d", resume=True)

    def failing():
        yield from read_tracks(tmp_path / "r")
        raise RuntimeError("crash mid-rewrite")

    before = (tmp_path / "r" / "tracks.jsonl").read_bytes()
    with pytest.raises(RuntimeError):
        w.rewrite_tracks(failing())
    assert (tmp_path / "r" / "tracks.jsonl").read_bytes() == before
    w.close()


def test_truncated_last_line_is_tolerated_and_cut_on_resume(tmp_path, caplog):
    w = RunWriter(tmp_path / "r", Config(), "s", "online", "egotrack3d")
    for i in range(3):
        w.write_frame(frame_result(i, [track(1, [i, 0, 0])]))
    w.close()
    p = tmp_path / "r" / "tracks.jsonl"
    full = p.read_bytes()
    p.write_bytes(full[: len(full) - 25])  # killed in the middle of the last line
    with caplog.at_level(logging.WARNING, logger="egograph"):
        assert [l["frame"] for l in read_tracks(tmp_path / "r")] == [0, 1]
    assert "truncated" in caplog.text
    w = RunWriter(tmp_path / "r", Config(), "s", "online", "egotrack3d", resume=True)
    w.truncate_tracks(1)
    w.write_frame(frame_result(1, [track(1, [9, 0, 0])]))
    w.close()
    lines = list(read_tracks(p))
    assert [l["frame"] for l in lines] == [0, 1] and lines[1]["objects"][0]["center"][0] == 9.0


def test_corrupt_middle_line_names_file_and_frame(tmp_path):
    w = RunWriter(tmp_path / "r", Config(), "s", "online", "egotrack3d")
    for i in range(3):
        w.write_frame(frame_result(i, []))
    w.close()
    p = tmp_path / "r" / "tracks.jsonl"
    ls = p.read_text().splitlines()
    ls[1] = ls[1][:10]
    p.write_text("\n".join(ls) + "\n")
    with pytest.raises(InputError) as e:
        list(read_tracks(tmp_path / "r"))
    assert e.value.path == p and e.value.frame == 1 and "line 2" in str(e.value)


def test_missing_or_bad_scene(tmp_path):
    with pytest.raises(InputError, match="scene.json"):
        read_scene(tmp_path)
    (tmp_path / "scene.json").write_text('{"schema_version": 9, "objects": []}')
    with pytest.raises(InputError, match="schema_version"):
        read_scene(tmp_path)
    with pytest.raises(InputError, match="tracks.jsonl"):
        list(read_tracks(tmp_path))


def test_log_file_captures_info_and_is_detached(tmp_path):
    lg = logging.getLogger("egograph")
    level, propagate = lg.level, lg.propagate
    w = RunWriter(tmp_path / "r", Config(), "s", "online", "egotrack3d")
    logging.getLogger("egograph.tracker").info("hello from the tracker")
    w.close()
    logging.getLogger("egograph.tracker").info("after close")
    text = (tmp_path / "r" / "log.txt").read_text()
    assert "hello from the tracker" in text and "after close" not in text
    assert (lg.level, lg.propagate) == (level, propagate)
