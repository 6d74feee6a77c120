"""Precision / recall of per-(object, frame) moving flags against ground truth.

Ground truth: object ``i`` is moving at frame ``t`` when its GT box centre gets
at least ``threshold_m`` (0.10 m) away from its position at ``t`` within the
next ``window`` (10) frames, i.e. ``max_{k=1..window} ||c_{t+k} - c_t|| >=
threshold_m`` (windows are cut at the end of the sequence). Only pairs where
the object is visible at ``t`` (GT visible pixel count ``>= min_visible_px``)
are evaluated; a visible object with no prediction counts as "not moving".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from egograph.types import GroundTruthFrame


@dataclass(frozen=True)
class MotionPR:
    precision: float
    recall: float
    tp: int
    fp: int
    fn: int
    num_pairs: int  # evaluated (object, frame) pairs
    num_gt_moving: int

    def describe(self) -> str:
        return (f"motion recall {100 * self.recall:.2f}% precision {100 * self.precision:.2f}% "
                f"(tp {self.tp}, fp {self.fp}, fn {self.fn}, {self.num_gt_moving} moving of {self.num_pairs})")


def gt_moving_flags(
    gt_frames: Sequence[GroundTruthFrame], window: int = 10, threshold_m: float = 0.10, min_visible_px: int = 1
) -> dict[tuple[int, int], bool]:
    """``{(frame index, instance id): moving}`` for every visible object (see module doc)."""
    ids = sorted({i for f in gt_frames for i in f.boxes})
    T = len(gt_frames)
    C = np.full((T, len(ids), 3), np.nan)
    col = {i: k for k, i in enumerate(ids)}
    for t, f in enumerate(gt_frames):
        for i, b in f.boxes.items():
            C[t, col[i]] = b.center
    out: dict[tuple[int, int], bool] = {}
    for t, f in enumerate(gt_frames):
        fut = C[t + 1 : t + 1 + window]
        if len(fut):
            with np.errstate(invalid="ignore"):
                disp = np.nanmax(np.where(np.isfinite(fut[..., 0]), np.linalg.norm(fut - C[t], axis=2), -1.0), axis=0)
        else:
            disp = np.zeros(len(ids))
        for i, npx in f.visible.items():
            if npx >= min_visible_px and i in col:
                out[(f.index, i)] = bool(disp[col[i]] >= threshold_m)
    return out


def motion_pr(
    predicted: Mapping[tuple[int, int], bool],
    gt_frames: Sequence[GroundTruthFrame],
    window: int = 10,
    threshold_m: float = 0.10,
    min_visible_px: int = 1,
) -> MotionPR:
    """Compare ``predicted`` ``{(frame index, instance id): moving}`` with
    :func:`gt_moving_flags` over the visible (object, frame) pairs."""
    gt = gt_moving_flags(gt_frames, window, threshold_m, min_visible_px)
    tp = fp = fn = 0
    for key, g in gt.items():
        p = bool(predicted.get(key, False))
        tp += p and g
        fp += p and not g
        fn += g and not p
    n_mov = tp + fn
    return MotionPR(
        precision=tp / (tp + fp) if tp + fp else 1.0,
        recall=tp / n_mov if n_mov else 1.0,
        tp=int(tp), fp=int(fp), fn=int(fn), num_pairs=len(gt), num_gt_moving=int(n_mov),
    )
