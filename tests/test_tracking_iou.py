"""Exact oriented-box IoU against hand-computed volumes."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from egograph.tracking.iou import (
    box_arrays,
    intersection_volume,
    intersection_volume_batch,
    iou_3d,
    iou_3d_batch,
    iou_aabb,
)
from egograph.types import OrientedBox

I3 = np.eye(3)


def box(center, extent, R=I3):
    return OrientedBox(np.asarray(center, float), np.asarray(R, float), np.asarray(extent, float))


def Rz(deg):
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def moved(b: OrientedBox, R: np.ndarray, t: np.ndarray) -> OrientedBox:
    """The same box after the rigid motion x -> R x + t."""
    return OrientedBox(R @ b.center + t, R @ b.rotation, b.extent)


# a generic rigid motion, so that boxes built axis-aligned go through the general (hull) path
R_GEN = Rotation.from_euler("xyz", [17.0, -33.0, 71.0], degrees=True).as_matrix()
T_GEN = np.array([0.3, -1.2, 2.5])


def test_identical_boxes_have_iou_one():
    a = box([1, 2, 3], [0.4, 0.5, 0.6], Rz(30))
    assert iou_3d(a, a) == pytest.approx(1.0, abs=1e-12)
    g = moved(a, R_GEN, T_GEN)
    assert iou_3d(g, g) == pytest.approx(1.0, abs=1e-9)


def test_disjoint_and_touching_boxes_have_iou_zero():
    a = box([0, 0, 0], [1, 1, 1])
    assert iou_3d(a, box([3, 0, 0], [1, 1, 1])) == 0.0  # far apart
    assert iou_3d(a, box([1.0, 0, 0], [1, 1, 1])) == 0.0  # sharing a face
    assert iou_3d(a, box([1.0, 1.0, 1.0], [1, 1, 1])) == 0.0  # sharing a corner
    # touching a face, rotated: still no volume
    assert iou_3d(moved(a, R_GEN, T_GEN), moved(box([1.0, 0.2, 0.1], [1, 1, 1]), R_GEN, T_GEN)) == pytest.approx(0.0, abs=1e-9)
    # bounding spheres overlap (1.3 < 2 * 0.866) but the turned cube's corner stops at
    # x = 1.3 - sqrt(2)/2 = 0.593 > 0.5: separated
    assert iou_3d(a, box([1.3, 0.0, 0.0], [1, 1, 1], Rz(45))) == 0.0


def test_corner_of_a_turned_cube_poking_into_a_cube():
    # the turned cube's corner reaches x = 1.1 - sqrt(2)/2; the part inside x <= 0.5 is a
    # right isosceles triangle of height h = 0.5 - (1.1 - sqrt(2)/2), area h^2, times height 1
    a = box([0, 0, 0], [1, 1, 1])
    b = box([1.1, 0.0, 0.0], [1, 1, 1], Rz(45))
    h = 0.5 - (1.1 - np.sqrt(2.0) / 2.0)
    assert intersection_volume(a, b) == pytest.approx(h * h, abs=1e-12)
    assert iou_3d(a, b) == pytest.approx(h * h / (2.0 - h * h), abs=1e-12)


def test_half_shifted_aabb_is_one_third():
    # unit cubes shifted by half a side: |A n B| = 0.5, union = 1.5
    a, b = box([0, 0, 0], [1, 1, 1]), box([0.5, 0, 0], [1, 1, 1])
    assert iou_3d(a, b) == pytest.approx(1.0 / 3.0, abs=1e-12)
    # the same pair after a generic rigid motion (general polyhedron path)
    assert iou_3d(moved(a, R_GEN, T_GEN), moved(b, R_GEN, T_GEN)) == pytest.approx(1.0 / 3.0, abs=1e-9)


def test_permuted_axes_use_the_aligned_overlap():
    # 1 x 2 x 1 box and the same box turned 90 deg about z: overlap 1 x 1 x 1, union 2 + 2 - 1
    a = box([0, 0, 0], [1, 2, 1])
    b = box([0, 0, 0], [1, 2, 1], Rz(90))
    assert iou_3d(a, b) == pytest.approx(1.0 / 3.0, abs=1e-12)
    assert iou_3d(moved(a, R_GEN, T_GEN), moved(b, R_GEN, T_GEN)) == pytest.approx(1.0 / 3.0, abs=1e-9)


def test_cube_and_cube_turned_45_degrees_is_an_octagonal_prism():
    # Unit square n the same square turned 45 deg: the turned square's sides lie on
    # x + y = sqrt(2)/2, cutting four corner triangles with legs 1 - sqrt(2)/2 off the square:
    # octagon area = 1 - 4 * (1 - sqrt(2)/2)^2 / 2 = 2 (sqrt(2) - 1); height 1.
    vol = 2.0 * (np.sqrt(2.0) - 1.0)
    a = box([0, 0, 0], [1, 1, 1])
    b = box([0, 0, 0], [1, 1, 1], Rz(45))
    assert intersection_volume(a, b) == pytest.approx(vol, abs=1e-12)
    # IoU = vol / (2 - vol) = 1 / sqrt(2)
    assert iou_3d(a, b) == pytest.approx(1.0 / np.sqrt(2.0), abs=1e-12)
    # a 2 x 2 x 1 slab turned 45 deg inside a 2 x 2 x 2 cube: octagon scaled by 2 (area x 4), height 1
    big = box([0, 0, 0], [2, 2, 2])
    slab = box([0, 0, 0.25], [2, 2, 1], Rz(45))
    v2 = 4.0 * 2.0 * (np.sqrt(2.0) - 1.0) * 1.0
    assert intersection_volume(big, slab) == pytest.approx(v2, abs=1e-12)
    assert iou_3d(big, slab) == pytest.approx(v2 / (8.0 + 4.0 - v2), abs=1e-12)


def test_contained_box_gives_volume_ratio():
    outer = box([0, 0, 0], [1, 1, 1])
    inner = box([0.05, -0.1, 0.02], [0.2, 0.3, 0.4], Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix())
    assert intersection_volume(outer, inner) == pytest.approx(0.024, abs=1e-15)
    assert iou_3d(outer, inner) == pytest.approx(0.024, abs=1e-12)
    assert iou_3d(inner, outer) == pytest.approx(0.024, abs=1e-12)


def test_partial_overlap_of_a_turned_box_matches_hand_volume():
    # unit cube and a cube turned 45 deg about z, shifted up by 0.5: the prism of the
    # octagon over half the height
    a = box([0, 0, 0], [1, 1, 1])
    b = box([0, 0, 0.5], [1, 1, 1], Rz(45))
    vol = 2.0 * (np.sqrt(2.0) - 1.0) * 0.5
    assert intersection_volume(a, b) == pytest.approx(vol, abs=1e-12)
    assert intersection_volume(moved(a, R_GEN, T_GEN), moved(b, R_GEN, T_GEN)) == pytest.approx(vol, abs=1e-9)


def test_batch_matches_single_pairs_and_is_symmetric():
    rng = np.random.default_rng(4)
    boxes_a = [box(rng.uniform(-0.3, 0.3, 3), rng.uniform(0.2, 1.0, 3), Rotation.random(random_state=k).as_matrix()) for k in range(40)]
    boxes_b = [box(rng.uniform(-0.3, 0.3, 3), rng.uniform(0.2, 1.0, 3), Rotation.random(random_state=100 + k).as_matrix()) for k in range(40)]
    ca, Ra, ea = box_arrays(boxes_a)
    cb, Rb, eb = box_arrays(boxes_b)
    ab = iou_3d_batch(ca, Ra, ea, cb, Rb, eb)
    ba = iou_3d_batch(cb, Rb, eb, ca, Ra, ea)
    single = np.array([iou_3d(a, b) for a, b in zip(boxes_a, boxes_b)])
    np.testing.assert_allclose(ab, ba, atol=1e-12)
    np.testing.assert_allclose(ab, single, atol=1e-12)
    assert np.all((ab >= 0) & (ab <= 1)) and np.any(ab > 0)
    # a box's intersection with itself is its volume
    np.testing.assert_allclose(intersection_volume_batch(ca, Ra, ea, ca, Ra, ea), np.prod(ea, axis=1), rtol=1e-9)


def test_degenerate_boxes_give_zero():
    a = box([0, 0, 0], [1, 1, 1])
    flat = box([0, 0, 0], [1, 1, 0])
    assert iou_3d(a, flat) == 0.0
    assert iou_3d(flat, flat) == 0.0
    assert len(iou_3d_batch(*box_arrays([]), *box_arrays([]))) == 0


def test_aabb_iou():
    lo_a, hi_a = np.array([0.0, 0, 0]), np.array([2.0, 1, 1])
    lo_b, hi_b = np.array([1.0, 0, 0]), np.array([3.0, 1, 1])
    assert iou_aabb(lo_a, hi_a, lo_b, hi_b) == pytest.approx(1.0 / 3.0)  # 1 / (2 + 2 - 1)
    assert iou_aabb(lo_a, hi_a, lo_a + 5, hi_a + 5) == 0.0
    many = iou_aabb(np.zeros((3, 3)), np.ones((3, 3)), np.zeros((3, 3)), np.array([[1, 1, 1], [0.5, 1, 1], [0, 1, 1.0]]))
    np.testing.assert_allclose(many, [1.0, 0.5, 0.0])
