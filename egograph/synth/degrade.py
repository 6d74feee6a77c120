"""Degradations of what the tracker reads; the ground truth stays clean.

Each function is pure given its ``numpy.random.Generator``:

- :func:`degrade_depth`: axial noise with sigma = k * z^2 (structured-light /
  ToF-like), quantisation, holes at depth discontinuities and a few random
  dropouts.
- :func:`degrade_masks`: erosion/dilation, dropped detections, split masks
  (fragments get fresh ids, recorded in ``gt/mask_id_map.json``) and merged
  neighbours.
- :class:`PoseDegrader`: per-frame jitter and odometry-like drift (a bias
  in scale and yaw plus a random walk, about ``drift_rate`` of the distance
  travelled).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial.transform import Rotation


def degrade_depth(depth: np.ndarray, rng: np.random.Generator, k: float = 0.0015, quant_m: float = 0.002,
                  edge_threshold: float = 0.06, edge_hole_prob: float = 0.6, dropout: float = 0.002) -> np.ndarray:
    """Noisy z-depth: ``z + N(0, (k z^2)^2)`` rounded to ``quant_m``, with holes
    (0) where the relative depth step to a neighbour exceeds ``edge_threshold``."""
    z = depth.astype(np.float32)
    valid = z > 0
    noisy = z + rng.standard_normal(z.shape, dtype=np.float32) * (k * z * z)
    if quant_m > 0:
        noisy = np.round(noisy / quant_m) * quant_m
    zp = np.pad(np.where(valid, z, 0), 1, mode="edge")
    step = np.maximum.reduce([np.abs(zp[1:-1, 2:] - z), np.abs(zp[1:-1, :-2] - z),
                              np.abs(zp[2:, 1:-1] - z), np.abs(zp[:-2, 1:-1] - z)])
    edge = step > edge_threshold * np.maximum(z, 1e-3)
    holes = (edge & (rng.random(z.shape) < edge_hole_prob)) | (rng.random(z.shape) < dropout)
    return np.where(valid & ~holes, noisy, 0.0).astype(np.float32)


@dataclass
class IdAllocator:
    """Fresh mask ids from ``start`` up, remembering which GT id each stands for."""

    start: int
    next_id: int = -1
    mapping: dict[int, int] = field(default_factory=dict)

    def __post_init__(self):
        if self.next_id < 0:
            self.next_id = self.start

    def new(self, gt_id: int) -> int:
        i = self.next_id
        self.next_id += 1
        self.mapping[i] = int(gt_id)
        return i


def _split_line(ys, xs, rng):
    """Boolean side of a random line through the centroid of pixels (ys, xs)."""
    a = rng.uniform(0, np.pi)
    return (xs - xs.mean()) * np.cos(a) + (ys - ys.mean()) * np.sin(a) > 0


def degrade_masks(mask: np.ndarray, rng: np.random.Generator, ids: IdAllocator, relabel=None,
                  p_drop: float = 0.05, p_morph: float = 0.3, p_split: float = 0.05, p_merge: float = 0.05,
                  max_morph_px: int = 2, min_area: int = 0, exclude: np.ndarray | None = None) -> np.ndarray:
    """A degraded copy of an instance mask.

    ``relabel(gt_id) -> id`` gives the output id of each object (identity for
    ``masks/``; unstable ids for ``masks_pred/``); split fragments always get
    a fresh id from ``ids``; merged neighbours take the id of the one with
    more pixels. ``exclude`` (bool, e.g. the hand) stays 0. Loops run over
    objects, never pixels.
    """
    out = np.zeros_like(mask)
    kernel = {r: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)) for r in range(1, max_morph_px + 1)}
    H, W = mask.shape
    order = []
    m = max_morph_px + 1
    pos = np.maximum(mask, 0)
    area = np.bincount(pos.ravel())
    for lab, sl in enumerate(ndimage.find_objects(pos), start=1):
        if sl is None:
            continue
        if int(area[lab]) < max(min_area, 1) or rng.random() < p_drop:
            continue
        y0, y1 = max(sl[0].start - m, 0), min(sl[0].stop + m, H)
        x0, x1 = max(sl[1].start - m, 0), min(sl[1].stop + m, W)
        under = mask[y0:y1, x0:x1]
        crop = (under == lab).view(np.uint8)
        if rng.random() < p_morph:
            r = int(rng.integers(1, max_morph_px + 1))
            crop = cv2.erode(crop, kernel[r]) if rng.random() < 0.6 else cv2.dilate(crop, kernel[r])
        n = cv2.countNonZero(crop)
        if n == 0:
            continue
        oid = int(lab) if relabel is None else relabel(int(lab))
        region = out[y0:y1, x0:x1]
        # dilation grows into background only, never over another object
        free = crop.view(bool) & (region == 0) & ((under == 0) | (under == lab))
        if exclude is not None:
            free &= ~exclude[y0:y1, x0:x1]
        region[free] = oid
        if n > 40 and rng.random() < p_split:
            cy, cx = np.nonzero(crop)
            side = np.zeros_like(free)
            side[cy, cx] = _split_line(cy, cx, rng)
            region[free & side] = ids.new(int(lab))
        order.append((oid, (y0, y1, x0, x1)))
    if p_merge > 0 and len(order) > 1:
        for oid, (y0, y1, x0, x1) in order:
            if rng.random() >= p_merge:
                continue
            win = out[max(y0 - 2, 0):y1 + 2, max(x0 - 2, 0):x1 + 2]
            grown = cv2.dilate((win == oid).astype(np.uint8), kernel[1]).astype(bool)
            neigh = np.unique(win[grown & (win != oid) & (win > 0)])
            if len(neigh) == 0:
                continue
            other = int(neigh[0])
            n_oid, n_other = int((out == oid).sum()), int((out == other).sum())
            keep, gone = (oid, other) if n_oid >= n_other else (other, oid)
            out[out == gone] = keep
    return out


@dataclass
class PoseDegrader:
    """Degrades clean camera poses frame by frame (streaming).

    Drift integrates the clean motion with a scale error drawn once
    (``drift_rate`` x U(0.5, 1), either sign), a random walk in yaw
    (``0.2 drift_rate`` rad per sqrt(metre)) and a random walk in position
    (``0.3 drift_rate`` per metre step): about ``drift_rate`` of the distance
    travelled. Jitter adds independent noise to each output pose only.
    """

    rng: np.random.Generator
    drift_rate: float = 0.0
    jitter_t: float = 0.0
    jitter_r: float = 0.0
    _prev_clean: np.ndarray | None = None
    _drifted: np.ndarray | None = None

    def __post_init__(self):
        self.scale_err = self.drift_rate * self.rng.choice([-1.0, 1.0]) * self.rng.uniform(0.5, 1.0)

    def __call__(self, T_clean: np.ndarray) -> np.ndarray:
        if self._prev_clean is None or self.drift_rate <= 0:
            self._drifted = T_clean.copy()
        else:
            rel = np.linalg.inv(self._prev_clean) @ T_clean
            # the motion in the world frame, perturbed: scale error, yaw drift, random walk
            step_w = T_clean[:3, 3] - self._prev_clean[:3, 3]
            L = float(np.linalg.norm(step_w))
            dyaw = self.rng.normal(0.0, 0.2 * self.drift_rate * np.sqrt(L) + 1e-9)
            Rz = Rotation.from_rotvec([0, 0, dyaw]).as_matrix()
            walk = self.rng.normal(0, 0.3 * self.drift_rate * L + 1e-9, 3)
            T = self._drifted.copy()
            R_prev_d = self._drifted[:3, :3]
            # drifted orientation: previous drifted orientation times the clean relative rotation, yawed
            R_new = Rz @ R_prev_d @ rel[:3, :3]
            # drifted translation: the clean world step rotated by the accumulated rotation error
            R_err = R_prev_d @ self._prev_clean[:3, :3].T
            T[:3, :3] = R_new
            T[:3, 3] = self._drifted[:3, 3] + (1 + self.scale_err) * (Rz @ R_err @ step_w) + walk
            u, _, vt = np.linalg.svd(T[:3, :3])
            T[:3, :3] = u @ vt
            self._drifted = T
        self._prev_clean = T_clean.copy()
        out = self._drifted.copy()
        if self.jitter_t > 0 or self.jitter_r > 0:
            out[:3, :3] = Rotation.from_rotvec(self.rng.normal(0, self.jitter_r, 3)).as_matrix() @ out[:3, :3]
            out[:3, 3] += self.rng.normal(0, self.jitter_t, 3)
        # re-orthonormalise (accumulated products)
        u, _, vt = np.linalg.svd(out[:3, :3])
        out[:3, :3] = u @ vt
        return out
