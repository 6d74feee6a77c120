"""Eq. 3 back-projection, voxel downsampling, BOX_PCA, depth edges, noise model."""

from __future__ import annotations

import numpy as np
import pytest

from egograph.config import LiftingConfig, MaskFilterConfig
from egograph.frontend.boxes import box_pca, canonicalize_box, gravity_aligned_canonical
from egograph.frontend.lifting import (
    backproject,
    depth_edges,
    even_subsample,
    pixel_strides,
    lift_masks,
    voxel_downsample,
    voxel_downsample_grouped,
)
from egograph.frontend.masks import filter_masks
from egograph.frontend.noise import observation_noise
from egograph.geometry import make_pose, rotation_error
from egograph.types import CameraIntrinsics, OrientedBox
from scipy.spatial.transform import Rotation

RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def test_backproject_known_pixels():
    K = np.array([[100.0, 0, 50], [0, 200.0, 40], [0, 0, 1]])
    T = make_pose(RZ90, np.array([1.0, 0.0, 0.0]))
    # pixel (150, 240) at depth 2: camera point (2, 2, 2); world = Rz90 (2, 2, 2) + (1, 0, 0)
    P = backproject(np.array([150, 50]), np.array([240, 40]), np.array([2.0, 3.0]), np.linalg.inv(K), T)
    np.testing.assert_allclose(P[0], [-1.0, 2.0, 2.0], atol=1e-12)
    # the principal point lies on the optical axis: camera (0, 0, 3) -> world (1, 0, 3)
    np.testing.assert_allclose(P[1], [1.0, 0.0, 3.0], atol=1e-12)


def test_voxel_downsample_counts_and_centroids():
    P = np.array(
        [
            [0.001, 0.002, 0.003],
            [0.009, 0.001, 0.001],
            [0.005, 0.005, 0.005],
            [0.003, 0.007, 0.009],  # 4 in voxel (0, 0, 0)
            [0.011, 0.0, 0.0],
            [0.019, 0.0, 0.0],  # 2 in voxel (1, 0, 0)
            [0.0, 0.0, -0.001],  # 1 in voxel (0, 0, -1): floor, not truncation
        ]
    )
    out = voxel_downsample(P, 0.01)
    assert len(out) == 3
    got = {tuple(np.floor(p / 0.01).astype(int)): p for p in out}
    np.testing.assert_allclose(got[(0, 0, 0)], P[:4].mean(axis=0))
    np.testing.assert_allclose(got[(1, 0, 0)], [0.015, 0.0, 0.0])
    np.testing.assert_allclose(got[(0, 0, -1)], [0.0, 0.0, -0.001])
    # the same points in two groups stay apart, output sorted by group
    pts, g = voxel_downsample_grouped(np.vstack([P, P]), np.repeat([7, 3], len(P)), 0.01)
    assert list(g) == [3, 3, 3, 7, 7, 7]
    np.testing.assert_allclose(pts[:3], pts[3:])
    # a big voxel swallows everything
    assert len(voxel_downsample(P, 1.0)) == 2  # z = -0.001 is in voxel -1


def test_even_subsample():
    assert list(even_subsample(5, 10)) == [0, 1, 2, 3, 4]
    assert list(even_subsample(9, 3)) == [0, 4, 8]


def _box_grid(extent, R, c, n=(9, 5, 3)):
    axes = [np.linspace(-e / 2, e / 2, k) for e, k in zip(extent, n)]
    L = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return L @ R.T + c


def test_box_pca_recovers_rotated_box():
    R = Rotation.from_euler("zyx", [30, 20, -10], degrees=True).as_matrix()
    c = np.array([1.0, -2.0, 0.5])
    ext = np.array([0.4, 0.2, 0.1])
    box = box_pca(_box_grid(ext, R, c), outlier_quantile=0.0)
    np.testing.assert_allclose(box.center, c, atol=1e-9)
    np.testing.assert_allclose(box.extent, ext, atol=1e-9)
    # axes equal R's columns up to sign, largest variance first, right-handed
    np.testing.assert_allclose(np.abs(np.sum(box.rotation * R, axis=0)), 1.0, atol=1e-9)
    assert rotation_error(box.rotation) < 1e-9


@pytest.mark.parametrize(
    "points, expect_extent",
    [
        (np.array([[1.0, 2.0, 3.0]]), [0.005, 0.005, 0.005]),
        (np.array([[0.0, 0, 0], [0.1, 0.1, 0.0], [0.2, 0.2, 0.0], [0.3, 0.3, 0.0]]), [0.3 * np.sqrt(2), 0.005, 0.005]),
        (_box_grid([0.3, 0.2, 0.0], np.eye(3), np.zeros(3)), [0.3, 0.2, 0.005]),
        (np.zeros((30, 3)), [0.005, 0.005, 0.005]),
    ],
    ids=["one-point", "collinear", "coplanar", "all-equal"],
)
def test_box_pca_degenerate_clouds_give_valid_boxes(points, expect_extent):
    box = box_pca(points, outlier_quantile=0.0, min_extent=0.005)
    assert np.all(np.isfinite(box.center)) and np.all(np.isfinite(box.rotation))
    assert rotation_error(box.rotation) < 1e-9
    np.testing.assert_allclose(np.sort(box.extent)[::-1], expect_extent, atol=1e-9)
    np.testing.assert_allclose(box.center, points.min(0) / 2 + points.max(0) / 2, atol=1e-9)


def test_box_pca_quantile_trims_outliers():
    rng = np.random.default_rng(0)
    P = rng.uniform(-0.1, 0.1, (2000, 3)) * [1.0, 0.5, 0.25]
    P = np.vstack([P, [[5.0, 5.0, 5.0]]])  # one far outlier
    box = box_pca(P, outlier_quantile=0.02)
    assert box.extent.max() < 0.25 and np.linalg.norm(box.center) < 0.02


def test_canonicalize_box_picks_closest_axes():
    R_ref = Rotation.from_euler("z", 10, degrees=True).as_matrix()
    Q = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])  # cyclic axis permutation, det +1
    box = OrientedBox(np.zeros(3), R_ref @ Q, np.array([1.0, 2.0, 3.0]))
    out = canonicalize_box(box, R_ref)
    np.testing.assert_allclose(out.rotation, R_ref, atol=1e-12)
    # box axes R Q = (R_y, R_z, R_x) with extents (1, 2, 3): along (R_x, R_y, R_z) that is (3, 1, 2)
    np.testing.assert_allclose(out.extent, [3.0, 1.0, 2.0])
    np.testing.assert_allclose(np.sort(box.corners(), axis=0), np.sort(out.corners(), axis=0), atol=1e-12)


def test_gravity_aligned_canonical_puts_up_axis_last():
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # box y axis points to world -z... column 2 = +y
    box = OrientedBox(np.zeros(3), R, np.array([0.1, 0.2, 0.3]))
    out = gravity_aligned_canonical(box)
    np.testing.assert_allclose(out.rotation[:, 2], [0, 0, 1], atol=1e-12)
    assert np.isclose(out.extent[2], 0.2)


def test_depth_edges_ignore_holes():
    d = np.full((5, 6), 1.0, np.float32)
    d[:, 3:] = 2.0  # a 1 m step between columns 2 and 3
    d[0, 0] = 0.0  # a hole
    valid = d > 0
    e = depth_edges(d, 0.05, valid)
    assert e[:, 2].all() and e[:, 3].all()
    assert not e[:, [0, 1, 4, 5]].any()  # the hole does not make (0, 0)'s neighbours edges


def test_lift_masks_plane_gives_exact_box():
    intr = CameraIntrinsics(fx=100.0, fy=100.0, cx=19.5, cy=14.5, width=40, height=30)
    depth = np.full((30, 40), 2.0, np.float32)
    mask = np.zeros((30, 40), np.int32)
    mask[10:20, 10:30] = 4  # 20 x 10 pixels at 2 m: 0.4 x 0.2 m minus a pixel
    masks = filter_masks(mask, depth, MaskFilterConfig(min_area_px=10))
    T = make_pose(np.eye(3), np.array([0.0, 0.0, 1.0]))
    cfg = LiftingConfig(voxel_size_m=0.0, outlier_quantile=0.0)
    (lm,) = lift_masks(masks, depth, intr.K_inv, T, cfg)
    assert lm.mask_id == 4 and len(lm.points) == 200 and lm.num_pixels_lifted == 200
    # pixel centres u = 10..29 -> x = (u - 19.5) * 2 / 100: from -0.19 to 0.19
    np.testing.assert_allclose(np.sort(lm.box.extent)[::-1], [0.38, 0.18, 0.005], atol=1e-9)
    np.testing.assert_allclose(lm.box.center, [0.0, 0.0, 3.0], atol=1e-9)
    assert lm.median_depth == 2.0
    # voxels of 0.04 m over a 0.02 m pixel pitch: x = -0.19..0.19 falls in 10 voxels
    # (pairs from -0.2), y = -0.09..0.09 in 6 (floor(y / 0.04) = -3..2)
    cfg2 = LiftingConfig(voxel_size_m=0.04, outlier_quantile=0.0)
    (lm2,) = lift_masks(masks, depth, intr.K_inv, T, cfg2)
    assert len(lm2.points) == 10 * 6
    cfg3 = LiftingConfig(voxel_size_m=0.0, max_points_per_detection=50)
    (lm3,) = lift_masks(masks, depth, intr.K_inv, T, cfg3)
    assert len(lm3.points) == 50
    # 200 pixels > 4 x cap 10: a stride-2 sub-grid (even u, v: 10 x 5 = 50 pixels), then the cap of 10
    cfg4 = LiftingConfig(voxel_size_m=0.0, max_points_per_detection=10, outlier_quantile=0.0)
    (lm4,) = lift_masks(masks, depth, intr.K_inv, T, cfg4)
    assert len(lm4.points) == 10 and lm4.num_pixels_lifted == 200


def test_pixel_strides():
    assert list(pixel_strides(np.array([0, 100, 8000, 8001, 32000, 200000]), 2000)) == [1, 1, 1, 1, 2, 5]


def test_lift_masks_rejects_depth_edge_pixels():
    intr = CameraIntrinsics(fx=100.0, fy=100.0, cx=19.5, cy=14.5, width=40, height=30)
    depth = np.full((30, 40), 3.0, np.float32)
    mask = np.zeros((30, 40), np.int32)
    mask[10:20, 10:20] = 1
    depth[10:20, 10:20] = 1.0  # object 2 m in front of the wall
    masks = filter_masks(mask, depth, MaskFilterConfig(min_area_px=10))
    (lm,) = lift_masks(masks, depth, intr.K_inv, np.eye(4), LiftingConfig(voxel_size_m=0.0))
    assert lm.num_pixels_lifted == 8 * 8  # the outer ring of the object lies on the depth edge


def test_observation_noise_behaviour():
    s_near, r_near = observation_noise(1000, np.array([0.1, 0.08, 0.05]), 0.5)
    s_far, _ = observation_noise(1000, np.array([0.1, 0.08, 0.05]), 4.0)
    s_few, _ = observation_noise(10, np.array([0.1, 0.08, 0.05]), 4.0)
    assert s_near < s_far < s_few
    # hand-computed: depth term 0.01 * 16 / sqrt(10) = 0.0506, partial term 0.1 * 0.1 = 0.01
    assert np.isclose(s_few, np.hypot(0.16 / np.sqrt(10), 0.01))
    assert np.isclose(s_near, np.hypot(0.01 * 0.25 / np.sqrt(1000), 0.01))
    assert np.isclose(observation_noise(1, np.zeros(3), 1.0)[0], 0.01)  # floor 0.005 < depth term 0.01
    # a square footprint makes the yaw ambiguous: larger sigma_r
    _, r_sq = observation_noise(1000, np.array([0.1, 0.1, 0.05]), 0.5)
    assert r_sq > r_near + 0.4
    assert observation_noise(10**9, np.array([100.0, 1, 1]), 1.0)[0] == 0.5  # ceiling


@pytest.mark.parametrize("n", [20, 21, 333, 2000])
def test_trimmed_range_equals_numpy_quantiles(n):
    from egograph.frontend.boxes import _trimmed_range

    x = np.random.default_rng(n).normal(size=(n, 3))
    lo, hi = _trimmed_range(x, 0.02)
    np.testing.assert_allclose(lo, np.quantile(x, 0.02, axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(hi, np.quantile(x, 0.98, axis=0), rtol=0, atol=1e-12)
