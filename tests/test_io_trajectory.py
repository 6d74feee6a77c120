"""Trajectory readers/writers (Aria MPS, TUM, KITTI) and interpolation."""

from __future__ import annotations

import numpy as np
import pytest
from io_fixtures import ADT, MPS

from egograph.errors import InputError
from egograph.geometry import make_pose
from egograph.io.trajectory import (
    Trajectory,
    read_kitti,
    read_mps_trajectory,
    read_open_loop_trajectory,
    read_tum,
    write_kitti,
    write_tum,
)
from scipy.spatial.transform import Rotation

RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
CLOSED = MPS / "trajectory" / "closed_loop_trajectory.csv"


@pytest.fixture(scope="module")
def mps_traj() -> Trajectory:
    return read_mps_trajectory(CLOSED)


def test_mps_closed_loop_reads_every_pose(mps_traj):
    assert len(mps_traj) == 11517
    assert mps_traj.T_world_device.shape == (11517, 4, 4)
    # first data line: tracking_timestamp_us 149202610, t = (0.000292, -0.006405, 0.000467),
    # q (x, y, z, w) = (0.500638545, 0.496952726, -0.477400195, 0.523916109)
    assert mps_traj.timestamps_ns[0] == 149_202_610_000
    np.testing.assert_allclose(mps_traj.T_world_device[0, :3, 3], [0.000292, -0.006405, 0.000467])
    R0 = Rotation.from_quat([0.500638545, 0.496952726, -0.477400195, 0.523916109]).as_matrix()
    np.testing.assert_allclose(mps_traj.T_world_device[0, :3, :3], R0, atol=1e-8)
    assert 11.3e9 < mps_traj.duration_ns < 11.5e9  # ~11.4 s (data README)


def test_adt_trajectory_has_the_same_layout():
    traj = read_mps_trajectory(ADT / "aria_trajectory.csv")
    assert len(traj) == 6 and traj.timestamps_ns[0] == 87_551_170_910_000


def test_interpolation_at_samples_and_midpoints(mps_traj):
    i = 100
    np.testing.assert_allclose(mps_traj.at(mps_traj.timestamps_ns[i]), mps_traj.T_world_device[i], atol=1e-12)
    t0, t1 = mps_traj.timestamps_ns[i], mps_traj.timestamps_ns[i + 1]
    T0, T1 = mps_traj.T_world_device[i], mps_traj.T_world_device[i + 1]
    Tm = mps_traj.at((t0 + t1) // 2 if (t0 + t1) % 2 == 0 else (t0 + t1) / 2)
    np.testing.assert_allclose(Tm[:3, 3], (T0[:3, 3] + T1[:3, 3]) / 2, atol=1e-9)
    # SLERP midpoint: half the relative rotation angle from each end
    ang = lambda A, B: Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).magnitude()  # noqa: E731
    assert ang(T0, Tm) == pytest.approx(ang(T0, T1) / 2, rel=1e-6, abs=1e-12)
    assert ang(Tm, T1) == pytest.approx(ang(T0, T1) / 2, rel=1e-6, abs=1e-12)
    batch = mps_traj.at(mps_traj.timestamps_ns[[3, 7]])
    np.testing.assert_allclose(batch, mps_traj.T_world_device[[3, 7]], atol=1e-12)


def test_interpolation_hand_computed():
    T0 = make_pose(np.eye(3), np.zeros(3))
    T1 = make_pose(RZ90, np.array([2.0, 0.0, 0.0]))
    traj = Trajectory(np.array([0, 1_000_000_000]), np.stack([T0, T1]), "hand")
    Tq = traj.at(250_000_000)
    c, s = np.cos(np.pi / 8), np.sin(np.pi / 8)  # a quarter of 90 deg about z
    np.testing.assert_allclose(Tq[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(Tq[:3, 3], [0.5, 0.0, 0.0], atol=1e-12)


def test_no_extrapolation_beyond_tolerance(mps_traj):
    end = int(mps_traj.timestamps_ns[-1])
    np.testing.assert_allclose(mps_traj.at(end + 500_000), mps_traj.T_world_device[-1])  # held within 1 ms
    with pytest.raises(InputError, match="cannot extrapolate"):
        mps_traj.at(end + 2_000_000)
    with pytest.raises(InputError, match="closed_loop_trajectory.csv"):
        mps_traj.at(int(mps_traj.timestamps_ns[0]) - 10_000_000_000)
    assert mps_traj.covers(np.array([end, end + 2_000_000])).tolist() == [True, False]


def test_gap_check():
    T = np.tile(np.eye(4), (3, 1, 1))
    traj = Trajectory(np.array([0, 10, 1000]), T)
    traj.at(5, max_gap_ns=100)
    traj.at(1000, max_gap_ns=100)  # exactly on a sample is fine
    with pytest.raises(InputError, match="gap"):
        traj.at(500, max_gap_ns=100)


def test_tum_round_trip_and_hand_written_line(tmp_path, mps_traj):
    p = tmp_path / "t.txt"
    p.write_text("# comment\n1.5 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n2.000000001 1 2 4 0 0 0 1\n")
    traj = read_tum(p)
    assert traj.timestamps_ns.tolist() == [1_500_000_000, 2_000_000_001]
    np.testing.assert_allclose(traj.T_world_device[0], make_pose(RZ90, np.array([1.0, 2.0, 3.0])), atol=1e-12)
    sub = Trajectory(mps_traj.timestamps_ns[:500], mps_traj.T_world_device[:500])
    write_tum(tmp_path / "rt.txt", sub)
    back = read_tum(tmp_path / "rt.txt")
    np.testing.assert_array_equal(back.timestamps_ns, sub.timestamps_ns)
    np.testing.assert_allclose(back.T_world_device, sub.T_world_device, atol=5e-9)


def test_kitti_round_trip_and_fps(tmp_path, mps_traj):
    p = tmp_path / "k.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n0 -1 0 1 1 0 0 2 0 0 1 3\n")
    traj = read_kitti(p, fps=10.0, t0_ns=5)
    assert traj.timestamps_ns.tolist() == [5, 100_000_005]
    np.testing.assert_allclose(traj.T_world_device[1], make_pose(RZ90, np.array([1.0, 2.0, 3.0])))
    sub = Trajectory(mps_traj.timestamps_ns[:200], mps_traj.T_world_device[:200])
    write_kitti(tmp_path / "rt.txt", sub, tmp_path / "times.txt")
    back = read_kitti(tmp_path / "rt.txt", tmp_path / "times.txt")
    np.testing.assert_array_equal(back.timestamps_ns, sub.timestamps_ns)
    np.testing.assert_allclose(back.T_world_device, sub.T_world_device, atol=1e-11)
    with pytest.raises(InputError, match="give timestamps"):
        read_kitti(p)
    with pytest.raises(InputError, match="3 timestamps given for 2 poses"):
        read_kitti(p, timestamps=np.array([0, 1, 2]))


@pytest.mark.parametrize(
    "text, frame, pattern",
    [
        ("0.1 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1\n", 1, r"line 2: timestamp 0\.1 is not after"),
        ("0.1 0 0 0 0 0 0 1\n0.2 nan 0 0 0 0 0 1\n", 1, "line 2: pose has non-finite values"),
        ("0.1 0 0 0 0 0 0 0.5\n", 0, "line 1: quaternion norm 0.500000 is not 1"),
        ("0.1 0 0 0 0 0 1\n", 0, "line 1: expected 8 values"),
    ],
)
def test_tum_bad_input_names_file_line_and_frame(tmp_path, text, frame, pattern):
    p = tmp_path / "bad.txt"
    p.write_text(text)
    with pytest.raises(InputError, match=pattern) as ei:
        read_tum(p)
    assert ei.value.path == p and ei.value.frame == frame
    assert str(ei.value).startswith(f"{p}, frame {frame}: ")


def test_kitti_non_orthonormal_rotation(tmp_path):
    p = tmp_path / "k.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n2 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(InputError, match=r"frame 1: line 2: rotation is not orthonormal"):
        read_kitti(p, fps=30)


def test_mps_bad_input(tmp_path):
    lines = CLOSED.read_text().splitlines()[:4]
    cols = lines[0].split(",")
    row = lines[3].split(",")
    row[cols.index("tx_world_device")] = "nan"
    (tmp_path / "nan.csv").write_text("\n".join(lines[:3] + [",".join(row)]) + "\n")
    with pytest.raises(InputError, match=r"nan\.csv, frame 2: line 4: pose has non-finite values"):
        read_mps_trajectory(tmp_path / "nan.csv")
    swapped = [lines[0], lines[2], lines[1]]
    (tmp_path / "order.csv").write_text("\n".join(swapped) + "\n")
    with pytest.raises(InputError, match=r"frame 1: line 3: timestamp .* is not after"):
        read_mps_trajectory(tmp_path / "order.csv")
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="not an MPS trajectory"):
        read_open_loop_trajectory(tmp_path / "other.csv")
    with pytest.raises(InputError, match="file is missing"):
        read_mps_trajectory(tmp_path / "none.csv")


def test_open_loop_columns(tmp_path):
    header = "tracking_timestamp_us,utc_timestamp_ns,session_uid,tx_odometry_device,ty_odometry_device,tz_odometry_device,qx_odometry_device,qy_odometry_device,qz_odometry_device,qw_odometry_device"
    (tmp_path / "open_loop_trajectory.csv").write_text(header + "\n10,0,s,1,2,3,0,0,0,1\n20,0,s,1,2,4,0,0,0,1\n")
    traj = read_open_loop_trajectory(tmp_path / "open_loop_trajectory.csv")
    assert traj.timestamps_ns.tolist() == [10_000, 20_000]
    np.testing.assert_allclose(traj.at(15_000)[:3, 3], [1.0, 2.0, 3.5])


def test_transformed_composes_on_the_right():
    T_wd = make_pose(RZ90, np.array([1.0, 0.0, 0.0]))
    T_dc = make_pose(np.eye(3), np.array([0.0, 1.0, 0.0]))
    traj = Trajectory(np.array([0]), T_wd[None]).transformed(T_dc)
    # camera origin: device point (0, 1, 0) -> Rz90 (0, 1, 0) = (-1, 0, 0) -> + (1, 0, 0) = (0, 0, 0)
    np.testing.assert_allclose(traj.T_world_device[0, :3, 3], [0.0, 0.0, 0.0], atol=1e-15)
