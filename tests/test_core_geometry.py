"""SE(3) helpers: inversion, quaternions, validation, interpolation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from egograph.geometry import (
    interpolate_poses,
    invert_pose,
    is_valid_pose,
    make_pose,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    transform_points,
)


def test_invert_pose_is_the_matrix_inverse():
    T = make_pose(Rotation.from_euler("xyz", [0.3, -0.2, 1.1]).as_matrix(), [1.0, -2.0, 0.5])
    np.testing.assert_allclose(invert_pose(T), np.linalg.inv(T), atol=1e-12)
    stack = np.stack([T, np.eye(4)])
    np.testing.assert_allclose(invert_pose(stack)[0], np.linalg.inv(T), atol=1e-12)


def test_quaternion_order_is_wxyz():
    # 90 degrees about z
    q = matrix_to_quat_wxyz(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]))
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(quat_wxyz_to_matrix(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_is_valid_pose_names_the_problem():
    assert is_valid_pose(np.eye(4)) is None
    T = np.eye(4)
    T[0, 0] = 1.1
    assert "orthonormal" in is_valid_pose(T)
    T = np.eye(4)
    T[1, 3] = np.nan
    assert "non-finite" in is_valid_pose(T)
    assert "shape" in is_valid_pose(np.eye(3))


def test_interpolation_hits_samples_and_midpoints():
    t = np.array([0.0, 1.0])
    T0 = np.eye(4)
    T1 = make_pose(Rotation.from_euler("z", 90, degrees=True).as_matrix(), [2.0, 0, 0])
    out = interpolate_poses(np.array([0.0, 0.5, 1.0]), t, np.stack([T0, T1]))
    np.testing.assert_allclose(out[0], T0, atol=1e-12)
    np.testing.assert_allclose(out[2], T1, atol=1e-12)
    np.testing.assert_allclose(out[1][:3, 3], [1.0, 0, 0], atol=1e-12)
    angle = Rotation.from_matrix(out[1][:3, :3]).magnitude()
    assert angle == pytest.approx(np.pi / 4)


def test_transform_points():
    T = make_pose(np.eye(3), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(transform_points(T, np.zeros((2, 3))), [[1, 2, 3], [1, 2, 3]])
