"""Mask filtering (Sec. 3.1.3, before lifting): which input masks become detections.

A mask is kept when, after removing hand pixels (``ignore_hand_pixels``), it
has at least ``min_area_px`` pixels, at least ``min_valid_depth_fraction`` of
them carry a valid depth (finite, in ``(min_depth_m, max_depth_m)``), and --
with ``drop_border_masks`` -- it does not touch the image border. Masks that
touch the border are otherwise kept and flagged (``touches_border``): they are
likely cut off, so their box is only partial.

Everything is computed in one pass over the label image for all ids at once
(``np.bincount`` for counts, ``scipy.ndimage.find_objects`` for 2D boxes); no
per-id full-image pass.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from egograph.config import MaskFilterConfig
from egograph.errors import InputError

# Why a mask was dropped (values of ``MaskFilterResult.rejected``).
REJECT_AREA = "area"
REJECT_DEPTH = "depth"
REJECT_BORDER = "border"


@dataclass
class MaskFilterResult:
    """The masks of one frame that survive filtering, in ascending id order.

    ``labels`` is the compacted label image: 0 for background, hand pixels and
    dropped masks, ``k + 1`` for the k-th kept mask (``ids[k]``).
    ``valid_depth`` is the per-pixel depth-validity image used for the
    fraction test (finite and inside the configured range).
    """

    ids: np.ndarray  # (M,) int64 input mask ids that were kept
    pixel_count: np.ndarray  # (M,) pixels of each kept mask (hand pixels excluded)
    valid_depth_count: np.ndarray  # (M,) of those, pixels with valid depth
    bbox_2d: np.ndarray  # (M, 4) int64 x0, y0, x1, y1 (exclusive)
    touches_border: np.ndarray  # (M,) bool
    labels: np.ndarray  # (H, W) int32 compacted labels, 0 = not a kept mask
    valid_depth: np.ndarray  # (H, W) bool
    rejected: dict[int, str] = field(default_factory=dict)  # input id -> reason

    def __len__(self) -> int:
        return int(len(self.ids))


def valid_depth_image(depth: np.ndarray, min_depth_m: float, max_depth_m: float) -> np.ndarray:
    """Pixels whose depth is finite and strictly inside ``(min_depth_m, max_depth_m)``."""
    d = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(d) & (d > min_depth_m) & (d < max_depth_m)


def compact_labels(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relabel an id image to ``0..M`` (0 stays background).

    Returns ``(labels (H, W) int32, ids (M,) int64)`` with ``labels == k + 1``
    where ``mask == ids[k]``; ids ascending. Small non-negative ids use a
    lookup table (O(pixels)); large ids fall back to ``np.unique``.
    """
    labels, ids, _ = _compact_counted(mask)
    return labels, ids


def _compact_counted(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`compact_labels` plus, on its lookup-table path, the pixel count
    of every raw id ``0..max`` (``np.bincount`` of the image, which that path
    computes anyway); ``None`` on the ``np.unique`` path."""
    m = np.asarray(mask)
    if m.size == 0:
        return np.zeros(m.shape, np.int32), np.zeros(0, np.int64), None
    mx = int(m.max())
    mn = int(m.min())
    if mn >= 0 and mx < max(4 * m.size, 1 << 16):
        per_id = np.bincount(m.ravel(), minlength=mx + 1)
        present = per_id > 0
        present[0] = False
        ids = np.flatnonzero(present).astype(np.int64)
        lut = np.zeros(mx + 1, np.int32)
        lut[ids] = np.arange(1, len(ids) + 1, dtype=np.int32)
        return lut[m], ids, per_id
    if mn < 0:
        raise ValueError("compact_labels: ids must be non-negative")
    uniq, inv = np.unique(m, return_inverse=True)  # ascending: 0 (if present) first
    lab = inv.reshape(m.shape).astype(np.int32)
    if uniq[0] != 0:
        lab += 1
    ids = uniq[uniq != 0].astype(np.int64)
    return lab, ids, None


def bboxes_from_labels(labels: np.ndarray, num: int) -> np.ndarray:
    """``(num, 4)`` boxes ``x0, y0, x1, y1`` (exclusive) of labels ``1..num``
    (one ``ndimage.find_objects`` pass); absent labels get ``-1`` rows."""
    out = np.full((num, 4), -1, np.int64)
    if num == 0:
        return out
    for k, sl in enumerate(ndimage.find_objects(labels, max_label=num)):
        if sl is not None:
            out[k] = (sl[1].start, sl[0].start, sl[1].stop, sl[0].stop)
    return out


def touches_border(bbox_2d: np.ndarray, width: int, height: int, margin_px: int) -> np.ndarray:
    """A mask touches the border when one of its pixels lies in the outer
    ``max(margin_px, 1)`` rows or columns of the image."""
    b = np.asarray(bbox_2d).reshape(-1, 4)
    m = max(int(margin_px), 1)
    return (b[:, 0] < m) | (b[:, 1] < m) | (b[:, 2] > width - m) | (b[:, 3] > height - m)


def _check_inputs(mask, depth, hand_mask, frame: int | None, path) -> tuple[int, int]:
    if mask is None:
        raise InputError("frame has no instance mask (the dense front end needs masks)", path, frame)
    if depth is None:
        raise InputError("frame has no depth image (the dense front end needs depth)", path, frame)
    if mask.ndim != 2:
        raise InputError(f"mask must be a 2D id image, got shape {mask.shape}", path, frame)
    if not np.issubdtype(mask.dtype, np.integer):
        raise InputError(f"mask must hold integer ids, got dtype {mask.dtype}", path, frame)
    if depth.shape != mask.shape:
        raise InputError(f"depth shape {depth.shape} differs from mask shape {mask.shape}", path, frame)
    if hand_mask is not None and hand_mask.shape != mask.shape:
        raise InputError(f"hand mask shape {hand_mask.shape} differs from mask shape {mask.shape}", path, frame)
    if mask.size and int(mask.min()) < 0:
        raise InputError("mask has negative ids (0 is background, objects are > 0)", path, frame)
    return mask.shape[1], mask.shape[0]


def filter_masks(
    mask: np.ndarray,
    depth: np.ndarray,
    cfg: MaskFilterConfig,
    hand_mask: np.ndarray | None = None,
    frame: int | None = None,
    path=None,
    fast_counts: bool = True,
) -> MaskFilterResult:
    """Apply the mask-filter rules of :mod:`egograph.frontend.masks` to one
    frame's id image ``mask`` (H, W), metric z-depth ``depth`` (H, W) and
    optional ``hand_mask`` (H, W, nonzero = hand).

    Bad input raises :class:`~egograph.errors.InputError` naming ``path`` and
    ``frame``. ``fast_counts=False`` counts the pixels of each mask from the
    compacted labels (the plain way, for tests: the same integers).
    """
    mask = np.asarray(mask) if mask is not None else None
    depth = np.asarray(depth) if depth is not None else None
    hand_mask = None if hand_mask is None else np.asarray(hand_mask)
    W, H = _check_inputs(mask, depth, hand_mask, frame, path)

    labels, ids, per_id = _compact_counted(mask)
    hand = None
    if cfg.ignore_hand_pixels and hand_mask is not None:
        hand = hand_mask != 0
        labels = np.where(hand, 0, labels).astype(np.int32, copy=False)
    M = len(ids)
    vd = valid_depth_image(depth, cfg.min_depth_m, cfg.max_depth_m)
    if per_id is None or not fast_counts:
        count = np.bincount(labels.ravel(), minlength=M + 1)[1:]
        vcount = np.bincount(labels[vd], minlength=M + 1)[1:].astype(np.int64)
    else:  # the same integers from the raw ids' counts, minus the (few) hand and invalid-depth pixels
        count = per_id[ids]
        if hand is not None:
            count = count - np.bincount(mask[hand], minlength=len(per_id))[ids]
            drop = ~vd & ~hand
        else:
            drop = ~vd
        vcount = (count - np.bincount(mask[drop], minlength=len(per_id))[ids]).astype(np.int64)
    bbox = bboxes_from_labels(labels, M)
    border = touches_border(bbox, W, H, cfg.border_margin_px) & (count > 0)

    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(count > 0, vcount / np.maximum(count, 1), 0.0)
    ok_area = count >= max(int(cfg.min_area_px), 1)
    ok_depth = frac >= cfg.min_valid_depth_fraction
    ok_border = ~border if cfg.drop_border_masks else np.ones(M, bool)
    keep = ok_area & ok_depth & ok_border

    rejected: dict[int, str] = {}
    for k in np.flatnonzero(~keep):
        reason = REJECT_AREA if not ok_area[k] else REJECT_DEPTH if not ok_depth[k] else REJECT_BORDER
        rejected[int(ids[k])] = reason

    # compact once more so labels index the kept masks only
    if not keep.all():
        lut = np.zeros(M + 1, np.int32)
        lut[1:][keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
        labels = lut[labels]
    return MaskFilterResult(
        ids=ids[keep],
        pixel_count=count[keep].astype(np.int64),
        valid_depth_count=vcount[keep],
        bbox_2d=bbox[keep],
        touches_border=border[keep],
        labels=labels,
        valid_depth=vd,
        rejected=rejected,
    )
