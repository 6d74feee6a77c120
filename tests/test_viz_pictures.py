"""Pictures: BEV classification, projection of boxes, overlay, PCL plots, rerun."""

from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest
from test_output_fixtures import make_run, make_sequence

from egograph.cli import main
from egograph.errors import InputError
from egograph.geometry import make_pose
from egograph.types import OrientedBox
from egograph.viz import classify_run, render_run
from egograph.viz.bev import bev_plane, classify_predictions, estimate_up
from egograph.viz.overlay import mask_boundaries, project_box_edges, select_frames
from egograph.viz.plots import as_percent, metrics_curves, plot_pcl_by_threshold, plot_pcl_curves
from egograph.viz.rerun_rec import recording_entities, write_recording


def test_classification_correct_displaced_duplicate_unmatched():
    ids = np.array([1, 2, 3, 4, 5])
    track_gt = np.array([10, 20, 10, 30, -1])
    centers = np.array([[0.05, 0, 2], [1.5, 0, 3], [0, 0, 2.1], [0, 0, 9], [0, 0, 0]])
    gt_ids = np.array([20, 10])  # any order
    gt_c = np.array([[1.0, 0, 3], [0, 0, 2]])
    labels = classify_predictions(ids, track_gt, centers, gt_ids, gt_c)
    # 1: 0.05 m from GT 10, first of its two tracks; 2: 0.5 m > 0.3; 3: second track of GT 10;
    # 4: GT 30 is not among the GT that count; 5: no GT counterpart
    assert labels.tolist() == ["correct", "displaced", "duplicate", "unmatched", "unmatched"]
    # the track compared is the one visible in the last frame, then the smallest id
    labels = classify_predictions(ids, track_gt, centers, gt_ids, gt_c, track_visible=[False, True, True, True, True])
    assert labels[[0, 2]].tolist() == ["duplicate", "correct"]  # track 3 is 0.1 m away
    assert classify_predictions(ids, track_gt, centers, gt_ids, gt_c, radius=0.6)[1] == "correct"
    # a GT object without a box (NaN centre) is no counterpart
    assert classify_predictions([1], [10], [[0, 0, 2]], [10], [[np.nan] * 3]).tolist() == ["unmatched"]


def test_classify_run_on_fixture(tmp_path):
    from egograph.io.sequence import open_sequence
    from egograph.output.writer import read_scene

    run, seq = make_run(tmp_path / "run"), open_sequence(make_sequence(tmp_path / "seq"))
    labels, gt_boxes, links = classify_run(read_scene(run), seq, final_frame=3)
    assert labels.tolist() == ["correct", "displaced", "duplicate", "correct"]
    assert sorted(gt_boxes) == [10, 20, 30]
    np.testing.assert_allclose(gt_boxes[30].center, [-0.2, 0.2, 1.5])
    (a, b), = links
    np.testing.assert_allclose(a, [1.5, 0, 3]) and np.testing.assert_allclose(b, [1.0, 0, 3])
    assert classify_run(read_scene(run), None)[0] is None  # no GT: no classification


def test_up_axis_and_top_view_plane():
    Rs = np.stack([np.eye(3)] * 3)  # OpenCV camera upright in a y-down world
    np.testing.assert_array_equal(estimate_up(Rs), [0, -1, 0])
    p = bev_plane(np.array([0.0, -1.0, 0.0]))
    assert p.labels == ("x [m]", "z [m]")
    np.testing.assert_array_equal(np.cross(p.basis[:, 0], p.basis[:, 1]), [0, -1, 0])  # seen from above
    p = bev_plane(np.array([0.0, 1.0, 0.0]))  # ADT: y up
    assert p.labels == ("z [m]", "x [m]")
    p = bev_plane(np.array([0.0, 0.0, 1.0]))
    assert p.labels == ("x [m]", "y [m]")
    np.testing.assert_allclose(p.project([[1.0, 2.0, 3.0]]), [[1.0, 2.0]])
    # a camera looking along world +x with its y axis along world -z: up = +z
    R = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0.0]])
    np.testing.assert_array_equal(estimate_up(R[None]), [0, 0, 1])


def test_projection_of_a_known_box_by_hand():
    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    box = OrientedBox(np.array([0.0, 0.0, 4.0]), np.eye(3), np.array([2.0, 2.0, 2.0]))
    T = make_pose(np.eye(3), [0.0, 0.0, -1.0])  # camera 1 m behind the origin: the box centre is 5 m ahead
    segs, owner = project_box_edges(box.corners()[None], T, K)
    assert segs.shape == (12, 2, 2) and owner.tolist() == [0] * 12
    # edge 0: corner (-1,-1,-1) -> camera (-1,-1,4) -> (100*-1/4+50, ...) = (25, 25);
    #         corner (-1,-1,+1) -> camera (-1,-1,6) -> (50-100/6, 50-100/6)
    np.testing.assert_allclose(segs[0], [[25, 25], [50 - 100 / 6, 50 - 100 / 6]])
    # edge 4 joins corners 0 (-1,-1,-1) and 2 (-1,+1,-1): (25, 25) -> (25, 75)
    np.testing.assert_allclose(segs[4], [[25, 25], [25, 75]])


def test_projection_clips_edges_behind_the_camera():
    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    box = OrientedBox(np.array([0.0, 0.0, 0.5]), np.eye(3), np.array([2.0, 2.0, 2.0]))  # z in [-0.5, 1.5]
    segs, _ = project_box_edges(box.corners()[None], np.eye(4), K, near=0.05)
    assert len(segs) == 8  # the 4 edges of the face at z = -0.5 are dropped
    # edge 0 from (-1,-1,-0.5) to (-1,-1,1.5) is cut at z = 0.05: (-1,-1,0.05) -> (50-2000, 50-2000)
    np.testing.assert_allclose(segs[0], [[-1950, -1950], [50 - 100 / 1.5, 50 - 100 / 1.5]])
    # a box wholly behind the camera draws nothing
    behind = OrientedBox(np.array([0.0, 0.0, -3.0]), np.eye(3), np.ones(3))
    assert len(project_box_edges(behind.corners()[None], np.eye(4), K)[0]) == 0


def test_mask_boundaries_and_frame_selection():
    m = np.zeros((5, 5), np.int32)
    m[1:4, 1:4] = 7
    edge = mask_boundaries(m)
    expected = np.zeros((5, 5), bool)
    expected[1:4, 1:4] = True
    expected[2, 2] = False  # interior pixel; background is never a contour
    np.testing.assert_array_equal(edge, expected)
    assert select_frames(list(range(100)), 5) == [0, 25, 50, 74, 99]
    assert select_frames([3, 4], 40) == [3, 4]


def test_pcl_plots_and_metrics_parsing(tmp_path):
    metrics = {"pcl": {"0.1": 20.0, "0.3": 50.0, "avg": 35.0},
               "pcl_curve": {"frames": [0, 5, 9], "0.3": [100.0, None, 50.0], "avg": [1, 2, 3]}}
    frames, by_r = metrics_curves(metrics)
    assert frames.tolist() == [0, 5, 9] and list(by_r) == [0.3]
    np.testing.assert_array_equal(by_r[0.3], [100.0, np.nan, 50.0])
    np.testing.assert_allclose(as_percent(np.array([0.2, 0.5])), [20.0, 50.0])
    np.testing.assert_allclose(as_percent(np.array([20.0, 50.0])), [20.0, 50.0])
    p = plot_pcl_curves({"egotrack3d": ([0, 1, 2], [0.9, 0.8, 0.7]), "osnom": ([0, 1, 2], [0.5, 0.4, 0.3])}, tmp_path / "c.png")
    q = plot_pcl_by_threshold({"egotrack3d": {0.1: 40, "0.3": 60, "avg": 50}, "osnom": {0.1: 20, 0.3: 30}}, tmp_path / "t.png")
    for f in (p, q):
        img = iio.imread(f)
        assert img.ndim == 3 and img.shape[0] > 100 and img.std() > 0
    assert not list(tmp_path.glob(".*"))  # no temp files left


def test_render_run_with_sequence_and_cli(tmp_path, capsys):
    run, seq = make_run(tmp_path / "run"), make_sequence(tmp_path / "seq")
    (run / "metrics.json").write_text(json.dumps({"sequence": "tiny", "pcl": {"0.3": 50.0},
                                                  "pcl_curve": {"frames": [0, 3], "0.3": [100.0, 50.0]}}))
    written = render_run(run, seq)
    assert [p.name for p in written] == ["bev.png", "pcl_time.png", "pcl_threshold.png", "overlay.gif"]
    gif = iio.imread(run / "viz" / "overlay.gif")
    assert gif.shape[:3] == (4, 48, 64)
    # without a sequence: the BEV alone, predictions in one colour
    assert [p.name for p in render_run(run, None, out=tmp_path / "v2")] == ["bev.png", "pcl_time.png", "pcl_threshold.png"]
    assert main(["viz", str(run), "--seq", str(seq), "--no-overlay", "--out", str(tmp_path / "v3")]) == 0
    assert sorted(p.name for p in (tmp_path / "v3").iterdir()) == ["bev.png", "pcl_threshold.png", "pcl_time.png"]
    with pytest.raises(InputError, match="does not exist"):
        render_run(tmp_path / "missing")


def test_rerun_recording_reads_back(tmp_path):
    from egograph.io.sequence import open_sequence

    run, seq = make_run(tmp_path / "run"), open_sequence(make_sequence(tmp_path / "seq"))
    path = write_recording(run, tmp_path / "rec.rrd", seq)
    ents = recording_entities(path)
    assert ents["/world/boxes"] == 4  # one Boxes3D row per frame
    assert ents["/world/camera"] == 5  # 4 poses + the static pinhole
    assert ents["/world/camera/image"] == 4
    assert {"/world/camera_path", "/world/objects/1", "/world/objects/4", "/world/trajectories/4"} <= set(ents)
    assert not any(e.startswith("/world/trajectories/") and e != "/world/trajectories/4" for e in ents)
    ents = recording_entities(write_recording(run, tmp_path / "nose.rrd"))  # no sequence: no pinhole, no images
    assert ents["/world/camera"] == 4 and "/world/camera/image" not in ents
