"""The front-end worker's fast paths (issue 16) give the same bits as the plain computations.

- LK's backward (forward-backward check) pass runs only on the points the forward pass kept;
- the mask filter's pixel counts come from the raw ids' bincount minus the hand and
  invalid-depth pixels;
- lifting reuses the depth-support test's median for a mask whose every point is kept.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from egograph.config import LiftingConfig, MaskFilterConfig
from egograph.frontend.lifting import lift_masks
from egograph.frontend.masks import filter_masks
from egograph.frontend.pointtrack import LKTracker
from egograph.geometry import make_pose


def _textured_pair(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 160x200 image, textured on its left half and flat on its right
    (where LK's min-eigenvalue test drops the points), and the same image
    shifted by (2.5, 1) px with a patch moved on its own."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur((rng.random((160, 200)) * 255).astype(np.float32), (0, 0), 2.0)
    tex[:, 100:] = 128.0
    a = np.clip(tex, 0, 255).astype(np.uint8)
    M = np.float32([[1, 0, 2.5], [0, 1, 1.0]])
    b = cv2.warpAffine(a, M, (200, 160), borderMode=cv2.BORDER_REFLECT)
    b[40:70, 20:50] = a[30:60, 30:60]  # an object moving against the rest
    return a, b


@pytest.mark.parametrize("zero_motion", ["failed", "compete", "off"])
@pytest.mark.parametrize("with_guess", [False, True])
def test_lk_backward_subset_same_bits(zero_motion, with_guess):
    a, b = _textured_pair()
    gy, gx = np.mgrid[4:156:6, 4:196:6]
    xy = np.column_stack([gx.ravel(), gy.ravel()]).astype(np.float32)
    xy[::17] = (-30.0, 5.0)  # some start outside the image
    guess = None
    if with_guess:  # a per-point guess, wrong for some points (the retry from zero motion then runs)
        guess = xy + np.float32([2.5, 1.0])
        guess[::5] += np.float32([9.0, -7.0])
        guess[3] = np.nan
    fast = LKTracker(11, 3, 1.0, 0.003, zero_motion=zero_motion)
    plain = LKTracker(11, 3, 1.0, 0.003, zero_motion=zero_motion)
    plain.fb_subset = False
    p_fast, ok_fast = fast.step(a, b, xy, guess)
    p_plain, ok_plain = plain.step(a, b, xy, guess)
    assert 0 < ok_plain.sum() < 0.8 * len(xy)  # both kept and dropped points: the subset is a strict one
    np.testing.assert_array_equal(ok_fast, ok_plain)
    assert p_fast.tobytes() == p_plain.tobytes()


def _mask_frame(large_ids: bool, seed: int = 1):
    rng = np.random.default_rng(seed)
    H, W = 90, 120
    mask = np.zeros((H, W), np.int64 if large_ids else np.int32)
    base = 10**9 if large_ids else 0
    for k, (y, x, h, w) in enumerate([(5, 5, 30, 40), (40, 50, 30, 30), (0, 90, 20, 30), (60, 10, 25, 25),
                                      (20, 60, 8, 8), (75, 80, 4, 4)]):
        mask[y:y + h, x:x + w] = base + 3 * k + 2
    depth = rng.uniform(0.5, 4.0, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.15] = 0.0
    depth[50:70, 55:75] = np.nan  # most of one mask without depth
    hand = np.zeros((H, W), np.uint8)
    hand[10:40, 20:60] = 255  # covers part of one mask ...
    hand[75:79, 80:84] = 1  # ... and all of another
    return mask, depth, hand


@pytest.mark.parametrize("large_ids", [False, True])
@pytest.mark.parametrize("use_hand", [False, True])
def test_mask_counts_fast_path_same_result(large_ids, use_hand):
    mask, depth, hand = _mask_frame(large_ids)
    cfg = MaskFilterConfig(min_area_px=20, min_valid_depth_fraction=0.5, drop_border_masks=True)
    h = hand if use_hand else None
    fast = filter_masks(mask, depth, cfg, h)
    plain = filter_masks(mask, depth, cfg, h, fast_counts=False)
    for name in fast.__dataclass_fields__:
        va, vb = getattr(fast, name), getattr(plain, name)
        if isinstance(va, dict):
            assert va == vb
        else:
            assert va.dtype == vb.dtype and np.array_equal(va, vb), name
    # and the counts are the true ones
    keep_px = (hand == 0) if use_hand else np.ones(mask.shape, bool)
    valid = np.isfinite(depth) & (depth > cfg.min_depth_m) & (depth < cfg.max_depth_m)
    for i, k in enumerate(fast.ids):
        assert fast.pixel_count[i] == int(np.sum((mask == k) & keep_px))
        assert fast.valid_depth_count[i] == int(np.sum((mask == k) & keep_px & valid))
    assert len(fast.rejected) >= 2  # area (the hand-covered mask) and depth/border rejections happen


def test_lifting_median_depth_is_the_kept_points_median():
    """``median_depth`` reuses the depth-support test's median only where every
    point is kept: it must equal the median camera depth of the points returned,
    for masks with and without dropped (flying) points."""
    H, W = 80, 100
    K = np.array([[90.0, 0, 50], [0, 90.0, 40], [0, 0, 1]])
    mask = np.zeros((H, W), np.int32)
    mask[10:40, 10:45] = 1
    mask[45:75, 50:90] = 2
    mask[5:30, 60:95] = 3
    rng = np.random.default_rng(3)
    depth = (1.5 + 0.01 * rng.standard_normal((H, W))).astype(np.float32)
    depth[45:75, 50:90] = np.linspace(2.0, 2.4, 40, dtype=np.float32)[None, :] + 0.004 * rng.random((30, 40))
    depth[50:52, 60:70] = 3.6  # flying pixels behind mask 2: depth support drops them
    depth[5:30, 60:95] = np.linspace(0.9, 1.4, 35, dtype=np.float32)[None, :]
    T = make_pose(np.eye(3), np.array([0.2, -0.1, 0.3]))
    cfg = LiftingConfig(depth_edge_threshold_m=0.0)
    masks = filter_masks(mask, depth, MaskFilterConfig(min_area_px=10))
    lifted = lift_masks(masks, depth, np.linalg.inv(K), T, cfg)
    assert len(lifted) == 3
    T_cw = np.linalg.inv(T)
    dropped = 0
    for lm in lifted:
        z = lm.points @ T_cw[2, :3] + T_cw[2, 3]
        assert lm.median_depth == float(np.median(z))
        dropped += lm.mask_id == 2 and float(np.max(z)) < 3.0
    assert dropped == 1  # mask 2 lost its flying pixels, so its median is not the first test's
