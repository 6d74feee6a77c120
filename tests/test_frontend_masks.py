"""Mask filtering rules: area, border, depth validity, hand pixels, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from egograph.config import MaskFilterConfig
from egograph.errors import InputError
from egograph.frontend.masks import REJECT_AREA, REJECT_BORDER, REJECT_DEPTH, compact_labels, filter_masks


def _scene(big_ids: bool = False):
    H, W = 40, 60
    mask = np.zeros((H, W), np.int64 if big_ids else np.int32)
    depth = np.full((H, W), 1.5, np.float32)
    hand = np.zeros((H, W), np.uint8)
    off = 2**40 if big_ids else 0
    mask[5:20, 10:20] = 5 + off  # 150 px, interior
    mask[25:30, 10:20] = 7 + off  # 50 px: too small
    mask[0:12, 40:50] = 9 + off  # 120 px on the top border
    mask[22:34, 30:45] = 11 + off  # 180 px, 145 without depth (35 / 180 valid < 0.3)
    depth[22:34, 30:42] = 0.0
    depth[22, 43] = np.nan
    hand[5:8, 10:20] = 1  # 30 px of id 5 under the hand
    return mask, depth, hand


def test_filter_rules_and_counts():
    mask, depth, hand = _scene()
    r = filter_masks(mask, depth, MaskFilterConfig(min_area_px=100), hand)
    assert list(r.ids) == [5, 9]
    assert list(r.pixel_count) == [120, 120]  # id 5 lost its 30 hand pixels
    assert list(r.bbox_2d[0]) == [10, 8, 20, 20]  # x0, y0, x1, y1 of the non-hand pixels
    assert list(r.bbox_2d[1]) == [40, 0, 50, 12]
    assert list(r.touches_border) == [False, True]
    assert r.rejected == {7: REJECT_AREA, 11: REJECT_DEPTH}
    # compacted labels: 1 for id 5 (non-hand pixels only), 2 for id 9, 0 elsewhere
    assert (r.labels == 1).sum() == 120 and (r.labels[5:8, 10:20] == 0).all()
    assert (r.labels == 2).sum() == 120 and r.labels.max() == 2


def test_drop_border_masks_and_hand_option():
    mask, depth, hand = _scene()
    r = filter_masks(mask, depth, MaskFilterConfig(min_area_px=100, drop_border_masks=True), hand)
    assert list(r.ids) == [5] and r.rejected[9] == REJECT_BORDER
    r2 = filter_masks(mask, depth, MaskFilterConfig(min_area_px=100, ignore_hand_pixels=False), hand)
    assert list(r2.pixel_count) == [150, 120]


def test_border_margin_and_depth_range():
    mask = np.zeros((20, 20), np.int32)
    mask[3:10, 3:10] = 1  # 3 px from the border
    depth = np.full((20, 20), 1.0, np.float32)
    assert not filter_masks(mask, depth, MaskFilterConfig(min_area_px=1, border_margin_px=3)).touches_border[0]
    assert filter_masks(mask, depth, MaskFilterConfig(min_area_px=1, border_margin_px=4)).touches_border[0]
    # depth outside (min, max) counts as invalid
    far = np.full((20, 20), 20.0, np.float32)
    r = filter_masks(mask, far, MaskFilterConfig(min_area_px=1, max_depth_m=10.0))
    assert len(r) == 0 and r.rejected == {1: REJECT_DEPTH}
    # exactly at the valid fraction threshold is kept
    half = depth.copy()
    half[3:10, 3:10][:, :3] = 0.0  # 21 of 49 invalid -> 28/49 = 0.571 valid
    assert len(filter_masks(mask, half, MaskFilterConfig(min_area_px=1, min_valid_depth_fraction=28 / 49))) == 1
    assert len(filter_masks(mask, half, MaskFilterConfig(min_area_px=1, min_valid_depth_fraction=0.6))) == 0


def test_large_ids_use_the_same_rules():
    mask, depth, hand = _scene(big_ids=True)
    r = filter_masks(mask, depth, MaskFilterConfig(min_area_px=100), hand)
    assert list(r.ids) == [5 + 2**40, 9 + 2**40]
    assert list(r.pixel_count) == [120, 120]


def test_compact_labels_without_background():
    lab, ids = compact_labels(np.array([[3, 3], [8, 3]]))
    assert list(ids) == [3, 8] and lab.tolist() == [[1, 1], [2, 1]]


@pytest.mark.parametrize(
    "mask, depth, hand, msg",
    [
        (np.zeros((4, 4), np.float32), np.ones((4, 4)), None, "integer ids"),
        (np.zeros((4, 4), np.int32), np.ones((4, 5)), None, "depth shape"),
        (np.zeros((4, 4), np.int32), np.ones((4, 4)), np.zeros((3, 4)), "hand mask shape"),
        (-np.ones((4, 4), np.int32), np.ones((4, 4)), None, "negative ids"),
        (None, np.ones((4, 4)), None, "no instance mask"),
        (np.zeros((4, 4), np.int32), None, None, "no depth"),
    ],
)
def test_bad_input_names_file_and_frame(mask, depth, hand, msg):
    with pytest.raises(InputError, match=msg) as e:
        filter_masks(mask, depth, MaskFilterConfig(), hand, frame=12, path="seq/masks/000012.png")
    assert "seq/masks/000012.png" in str(e.value) and "frame 12" in str(e.value)
