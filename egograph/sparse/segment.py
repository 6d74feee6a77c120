"""2D masks and box prompts for the sparse variant (Sec. 3.2).

The paper runs CropFormer; egograph reads masks supplied with the sequence
(``pipeline.mask_dir``, e.g. ``masks_pred`` written by the synthetic
generator) behind the :class:`Segmenter` interface, so a learned segmenter
can be dropped in. :func:`mask_prompts` turns an instance-id image into 2D box
prompts (one ``scipy.ndimage.find_objects`` pass, no per-mask image scans).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from scipy import ndimage

from egograph.errors import InputError
from egograph.types import Frame


@runtime_checkable
class Segmenter(Protocol):
    """``segment(frame) -> labels``: (H, W) int instance ids, 0 = background."""

    def segment(self, frame: Frame) -> np.ndarray: ...


class SequenceMaskSegmenter:
    """The masks the sequence supplies (``frame.mask``, read from ``pipeline.mask_dir``)."""

    def __init__(self, mask_dir: str = "masks_pred", source: str | Path | None = None):
        self.mask_dir = mask_dir
        self.source = source

    def segment(self, frame: Frame) -> np.ndarray:
        if frame.mask is None:
            where = Path(self.source) / self.mask_dir if self.source is not None else self.mask_dir
            raise InputError(
                f"frame has no masks (the sparse front end reads pipeline.mask_dir = {self.mask_dir!r})", where, frame.index
            )
        return np.asarray(frame.mask)


@dataclass
class Prompts:
    """The masks of one frame as box prompts: ``ids`` (M,), ``boxes`` (M, 4) int
    ``x0, y0, x1, y1`` (exclusive), ``pixel_counts`` (M,)."""

    ids: np.ndarray
    boxes: np.ndarray
    pixel_counts: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, keep: np.ndarray) -> "Prompts":
        return Prompts(self.ids[keep], self.boxes[keep], self.pixel_counts[keep])

    def crops(self, labels: np.ndarray) -> list[np.ndarray]:
        """Boolean mask crop of each prompt's 2D box."""
        return [labels[y0:y1, x0:x1] == i for i, (x0, y0, x1, y1) in zip(self.ids, self.boxes)]


def mask_prompts(labels: np.ndarray, min_area_px: int = 1) -> Prompts:
    """Every non-zero id of ``labels`` with at least ``min_area_px`` pixels, with
    its tight 2D box, sorted by id."""
    lab = np.asarray(labels)
    ids, inv = np.unique(lab, return_inverse=True)
    inv = inv.reshape(lab.shape)
    counts = np.bincount(inv.ravel(), minlength=len(ids))
    if len(ids) and ids[0] == 0:
        ids, counts = ids[1:], counts[1:]
        dense = inv  # background is 0 already
    else:
        dense = inv + 1
    slices = ndimage.find_objects(dense, max_label=len(ids))
    boxes = np.array([[s[1].start, s[0].start, s[1].stop, s[0].stop] for s in slices], dtype=np.int64).reshape(-1, 4)
    keep = counts >= max(int(min_area_px), 1)
    return Prompts(ids[keep].astype(np.int64), boxes[keep], counts[keep].astype(np.int64))


def near_border(boxes: np.ndarray, width: int, height: int, margin_px: int) -> np.ndarray:
    """Prompts whose 2D box comes within ``margin_px`` of the image border."""
    b = np.asarray(boxes).reshape(-1, 4)
    return (b[:, 0] < margin_px) | (b[:, 1] < margin_px) | (b[:, 2] > width - margin_px) | (b[:, 3] > height - margin_px)
