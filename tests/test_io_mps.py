"""Aria MPS readers: semi-dense points, wrist/palm poses, online calibration."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
from io_fixtures import MPS

from egograph.errors import InputError
from egograph.geometry import make_pose
from egograph.io.mps import read_global_points, read_online_calibration, read_wrist_and_palm_poses
from egograph.io.trajectory import Trajectory

POINTS = MPS / "trajectory" / "global_points.csv.gz"
HANDS = MPS / "hand_tracking" / "wrist_and_palm_poses_v2.csv"


def test_global_points_count_shape_and_first_row():
    uid, xyz, std = read_global_points(POINTS)
    assert uid.shape == (99472,) and xyz.shape == (99472, 3) and std.shape == (99472,)
    assert uid.dtype == np.int64 and xyz.dtype == np.float64
    # first data row: 25,<graph>,-2.009920,-1.545991,-1.272240,0.007649,0.061433
    assert uid[0] == 25
    np.testing.assert_allclose(xyz[0], [-2.009920, -1.545991, -1.272240])
    assert std[0] == pytest.approx(0.061433)


def test_global_points_std_filters():
    _, _, std = read_global_points(POINTS)
    uid, xyz, kept = read_global_points(POINTS, max_dist_std=0.01)
    assert len(uid) == int(np.sum(std <= 0.01)) and 0 < len(uid) < len(std)
    assert kept.max() <= 0.01
    uid2, _, _ = read_global_points(POINTS, max_inv_dist_std=0.005)
    assert 0 < len(uid2) < len(std)


def test_global_points_bad_rows(tmp_path):
    p = tmp_path / "global_points.csv.gz"
    with gzip.open(p, "wt") as f:
        f.write("uid,graph_uid,px_world,py_world,pz_world,inv_dist_std,dist_std\n")
        f.write("1,g,0,0,1,0.01,0.02\n2,g,nan,0,1,0.01,0.02\n3,g,0,0,2,0.01,0.5\n")
    uid, xyz, _ = read_global_points(p)
    assert uid.tolist() == [1, 3]  # the NaN row is dropped
    (tmp_path / "cols.csv").write_text("uid,x\n1,2\n")
    with pytest.raises(InputError, match=r"cols\.csv: missing column\(s\) px_world"):
        read_global_points(tmp_path / "cols.csv")


def test_wrist_and_palm_poses():
    h = read_wrist_and_palm_poses(HANDS)
    assert len(h) == 122
    assert h.timestamps_ns[0] == 148_502_526_000
    # the sample tracks only the right hand, in a few samples (confidence -1 / 0 otherwise)
    assert h.left.valid.sum() == 0 and 0 < h.right.valid.sum() < 122
    assert np.isnan(h.left.palm).all()
    ok = h.right.valid
    assert np.isfinite(h.right.palm[ok]).all() and np.isnan(h.right.palm[~ok]).all()
    np.testing.assert_allclose(np.linalg.norm(h.right.palm_normal[ok], axis=1), 1.0, atol=1e-3)


def test_hands_in_world_hand_computed(tmp_path):
    header = (
        "tracking_timestamp_us,left_tracking_confidence,tx_left_wrist_device,ty_left_wrist_device,tz_left_wrist_device,"
        "tx_left_palm_device,ty_left_palm_device,tz_left_palm_device,right_tracking_confidence,tx_right_wrist_device,"
        "ty_right_wrist_device,tz_right_wrist_device,tx_right_palm_device,ty_right_palm_device,tz_right_palm_device"
    )
    rows = ["0,-1,0,0,0,0,0,0,0.9,0,0,0.3,0.1,0,0.3", "1000,-1,0,0,0,0,0,0,0.9,0,0,0.3,0.1,0,0.3",
            "9000000,-1,0,0,0,0,0,0,0.9,0,0,0.3,0.1,0,0.3"]
    p = tmp_path / "wrist_and_palm_poses.csv"
    p.write_text(header + "\n" + "\n".join(rows) + "\n")
    h = read_wrist_and_palm_poses(p)
    assert h.right.wrist_normal is None
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    traj = Trajectory(np.array([0, 2_000_000]), np.stack([make_pose(Rz, np.array([1.0, 0, 0]))] * 2))
    w = h.in_world(traj, "right", "palm")
    # palm (0.1, 0, 0.3) -> Rz (0, 0.1, 0.3) -> + (1, 0, 0)
    np.testing.assert_allclose(w[:2], [[1.0, 0.1, 0.3], [1.0, 0.1, 0.3]])
    assert np.isnan(w[2]).all()  # 9 s is outside the trajectory
    assert np.isnan(h.in_world(traj, "left")).all()


def test_online_calibration_rgb():
    calibs = read_online_calibration(MPS / "trajectory" / "online_calibration.jsonl")
    assert len(calibs) == 122
    t0, c0 = calibs[0]
    assert t0 == 148_502_610_000  # tracking_timestamp_us of the first line
    assert c0.get_model_name().name == "FISHEYE624" and list(c0.get_image_size()) == [2880, 2880]
    with pytest.raises(InputError, match="no camera 'camera-et'"):
        read_online_calibration(MPS / "trajectory" / "online_calibration.jsonl", label="camera-et")

