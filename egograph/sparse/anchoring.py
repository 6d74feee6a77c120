"""The dynamic mask associator (Sec. 3.2): short-term 2D anchors for manipulated objects.

When a mask turns dynamic (it touches the interacting hand), a 2D track of it
starts and is propagated frame to frame for ``K`` frames after its last
dynamic detection. In each new frame, the detection whose mask overlaps the
propagated mask by at least ``anchor_overlap`` (``|M_det n M_prop| / |M_det|``)
carries the anchor's id: the tracker hard-associates it to the anchor's
track before the geometric assignment, and the anchor is re-anchored on that
detection's mask.

Propagators (``propagate(prev_rgb, next_rgb, mask) -> mask``):

- :class:`LKMaskPropagator` (default): Shi-Tomasi corners inside the mask,
  pyramidal Lucas-Kanade with a forward-backward check, and a robust
  similarity warp (``cv2.estimateAffinePartial2D`` with RANSAC) applied to the
  mask;
- :class:`Sam2MaskPropagator`: the paper's SAM2, from a local checkpoint
  (the ``sam2`` package must be installed; egograph never downloads it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from egograph.errors import ConfigError
from egograph.geometry import invert_pose
from egograph.sparse.config import SparseConfig
from egograph.sparse.hands import overlap_fractions
from egograph.types import OrientedBox


def as_gray(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(a if a.dtype == np.uint8 else np.clip(a, 0, 255).astype(np.uint8))


class MaskPropagator(Protocol):
    def propagate(self, prev_rgb: np.ndarray, next_rgb: np.ndarray, mask: np.ndarray) -> np.ndarray: ...


class LKMaskPropagator:
    """Propagate a mask with LK point tracks and a RANSAC similarity warp."""

    def __init__(self, max_corners: int = 60, win_size: int = 15, max_level: int = 3,
                 ransac_threshold_px: float = 2.0, fb_threshold_px: float = 1.0):
        self.max_corners = int(max_corners)
        self.lk = dict(winSize=(int(win_size), int(win_size)), maxLevel=int(max_level),
                       criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
        self.ransac = float(ransac_threshold_px)
        self.fb = float(fb_threshold_px)
        self.last_transform: np.ndarray | None = None  # 2x3 of the last propagation

    def seed_points(self, gray: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Corners inside the mask (a coarse grid inside it when it has too few)."""
        m = mask.astype(np.uint8)
        pts = cv2.goodFeaturesToTrack(gray, self.max_corners, 0.01, 3, mask=m)
        pts = np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2)
        if len(pts) < 6:
            ys, xs = np.nonzero(mask)
            if len(xs):
                step = max(1, len(xs) // self.max_corners)
                pts = np.concatenate([pts, np.stack([xs[::step], ys[::step]], 1).astype(np.float32)])
        return pts.astype(np.float32)

    def transform(self, prev_gray: np.ndarray, next_gray: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        """The 2x3 similarity ``x_next = A x_prev + t`` of the mask's points, or None."""
        p0 = self.seed_points(prev_gray, mask)
        if len(p0) < 3:
            return None
        p1, st, _ = cv2.calcOpticalFlowPyrLK(prev_gray, next_gray, p0.reshape(-1, 1, 2), None, **self.lk)
        pb, st_b, _ = cv2.calcOpticalFlowPyrLK(next_gray, prev_gray, p1, None, **self.lk)
        p1, pb = p1.reshape(-1, 2), pb.reshape(-1, 2)
        ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm(pb - p0, axis=1) <= self.fb)
        if ok.sum() < 3:
            return None
        A, inl = cv2.estimateAffinePartial2D(p0[ok], p1[ok], method=cv2.RANSAC, ransacReprojThreshold=self.ransac)
        return A

    def propagate(self, prev_rgb: np.ndarray, next_rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        g0, g1 = as_gray(prev_rgb), as_gray(next_rgb)
        A = self.transform(g0, g1, mask)
        self.last_transform = A
        if A is None:
            return np.asarray(mask, dtype=bool).copy()  # no evidence of motion: keep it in place
        h, w = mask.shape
        out = cv2.warpAffine(mask.astype(np.uint8), A, (w, h), flags=cv2.INTER_NEAREST, borderValue=0)
        return out > 0


class Sam2MaskPropagator:
    """SAM2 from a local checkpoint: the next frame is prompted with the box and
    a few interior points of the LK-propagated mask, and SAM2's mask replaces it.
    Needs the ``sam2`` package (and torch); both are optional."""

    def __init__(self, checkpoint: str, model_cfg: str = "configs/sam2.1/sam2.1_hiera_t.yaml", fallback: LKMaskPropagator | None = None):
        p = Path(checkpoint).expanduser() if checkpoint else None
        if p is None or not p.is_file():
            raise ConfigError(
                f"[sparse] propagator = \"sam2\" needs sam2_checkpoint = a local SAM2 checkpoint; {checkpoint!r} does not exist"
            )
        try:
            from sam2.build_sam import build_sam2  # type: ignore[import-not-found]
            from sam2.sam2_image_predictor import SAM2ImagePredictor  # type: ignore[import-not-found]
        except ImportError:
            raise ConfigError("[sparse] propagator = \"sam2\" needs the sam2 package (pip install sam2, with torch)") from None
        self.predictor = SAM2ImagePredictor(build_sam2(model_cfg, str(p), device="cpu"))
        self.lk = fallback or LKMaskPropagator()

    def propagate(self, prev_rgb: np.ndarray, next_rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        guess = self.lk.propagate(prev_rgb, next_rgb, mask)
        ys, xs = np.nonzero(guess)
        if len(xs) == 0:
            return guess
        self.predictor.set_image(np.asarray(next_rgb))
        box = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], np.float32)
        pick = np.linspace(0, len(xs) - 1, min(5, len(xs))).astype(int)
        pts = np.stack([xs[pick], ys[pick]], 1).astype(np.float32)
        masks, _, _ = self.predictor.predict(point_coords=pts, point_labels=np.ones(len(pts)), box=box, multimask_output=False)
        return np.asarray(masks[0]) > 0


def make_propagator(cfg: SparseConfig) -> MaskPropagator:
    lk = LKMaskPropagator(cfg.lk_max_corners, cfg.lk_win_size, ransac_threshold_px=cfg.ransac_threshold_px)
    if cfg.propagator == "sam2":
        return Sam2MaskPropagator(cfg.sam2_checkpoint, fallback=lk)
    return lk


def mask_centroids(labels: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """(M, 2) pixel centroids ``(u, v)`` of the masks ``ids`` of ``labels`` (NaN for
    an empty one), from three ``bincount`` s over the image."""
    lab = np.asarray(labels)
    ids = np.asarray(ids, dtype=np.int64)
    if len(ids) == 0:
        return np.zeros((0, 2))
    n = int(max(lab.max(initial=0), ids.max(initial=0))) + 1
    flat = lab.ravel()
    vv, uu = np.divmod(np.arange(flat.size), lab.shape[1])
    cnt = np.bincount(flat, minlength=n)[ids].astype(np.float64)
    su = np.bincount(flat, weights=uu, minlength=n)[ids]
    sv = np.bincount(flat, weights=vv, minlength=n)[ids]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt[:, None] > 0, np.stack([su, sv], 1) / cnt[:, None], np.nan)


@dataclass
class AnchorBox:
    """The latest 3D box of an anchored identity and the 2D evidence it goes with:
    the camera pose and the anchored mask's centroid in that frame."""

    box: OrientedBox
    T_world_camera: np.ndarray
    centroid: np.ndarray  # (2,) u, v
    frame: int


def carry_box(prev: AnchorBox, centroid: np.ndarray, T_world_camera: np.ndarray, K: np.ndarray,
              depth: float | None = None) -> OrientedBox:
    """The previous box of an anchored identity moved with its propagated 2D mask
    (Sec. 3.2's dynamic mask associator, applied to a held object that the lifter
    cannot see in this frame): with ``o = pi(c_prev; T_prev) - m_prev`` the offset of the
    box centre's projection from the anchored mask's centroid then, the new centre is
    the ray through ``m_now + o`` in the current camera at depth ``depth`` (the hand's,
    where hand poses exist) or the previous centre's depth ``z_prev`` in its camera,

    ``c_now = T_now (z [u, v, 1] K^-T)``,  ``[u, v] = m_now + o``;

    rotation and extent are kept."""
    K = np.asarray(K, dtype=np.float64)
    c = np.asarray(prev.box.center, dtype=np.float64)
    Tp = invert_pose(np.asarray(prev.T_world_camera, dtype=np.float64))
    pc = Tp[:3, :3] @ c + Tp[:3, 3]
    z_prev = float(pc[2])
    if z_prev <= 1e-6:
        return prev.box
    uv_prev = np.array([K[0, 0] * pc[0] / z_prev + K[0, 2], K[1, 1] * pc[1] / z_prev + K[1, 2]])
    uv = np.asarray(centroid, dtype=np.float64) + (uv_prev - np.asarray(prev.centroid, dtype=np.float64))
    z = z_prev if depth is None or not np.isfinite(depth) or depth <= 1e-6 else float(depth)
    ray = np.array([(uv[0] - K[0, 2]) / K[0, 0], (uv[1] - K[1, 2]) / K[1, 1], 1.0])
    T = np.asarray(T_world_camera, dtype=np.float64)
    return OrientedBox(center=T[:3, :3] @ (z * ray) + T[:3, 3], rotation=np.asarray(prev.box.rotation).copy(),
                       extent=np.asarray(prev.box.extent).copy())


@dataclass
class Anchor:
    anchor_id: int
    mask: np.ndarray  # (H, W) bool, in the latest frame
    frames_left: int
    started: int
    last_dynamic: int


def greedy_pairs(score: np.ndarray, threshold: float) -> list[tuple[int, int]]:
    """One-to-one (row, col) pairs of ``score`` >= ``threshold``, best first."""
    if score.size == 0:
        return []
    r, c = np.nonzero(score >= threshold)
    order = np.lexsort((c, r, -score[r, c]))
    used_r: set[int] = set()
    used_c: set[int] = set()
    out = []
    for k in order:
        a, b = int(r[k]), int(c[k])
        if a not in used_r and b not in used_c:
            out.append((a, b))
            used_r.add(a)
            used_c.add(b)
    return out


class DynamicMaskAssociator:
    """Keeps the active anchors and tags each frame's detections with one.

    ``step(frame_index, rgb, labels, ids, dynamic) -> anchor ids`` (M,) int,
    ``-1`` where a detection carries none. ``ids`` are the detections' mask ids
    in ``labels``; ``dynamic`` their interaction-guided flags.
    """

    def __init__(self, K: int, overlap: float, propagator: MaskPropagator, reacquire_overlap: float | None = None):
        self.K = int(K)
        self.overlap = float(overlap)
        self.reacquire = self.overlap if reacquire_overlap is None else float(reacquire_overlap)
        self.propagator = propagator
        self.anchors: dict[int, Anchor] = {}
        self._next = 1
        self._prev_rgb: np.ndarray | None = None

    def reset(self) -> None:
        self.anchors.clear()
        self._prev_rgb = None

    def step(self, frame_index: int, rgb: np.ndarray, labels: np.ndarray, ids: np.ndarray, dynamic: np.ndarray) -> np.ndarray:
        ids = np.asarray(ids, dtype=np.int64)
        dynamic = np.asarray(dynamic, dtype=bool)
        out = np.full(len(ids), -1, dtype=np.int64)
        if self._prev_rgb is not None:
            for a in list(self.anchors.values()):
                a.mask = self.propagator.propagate(self._prev_rgb, rgb, a.mask)
                if not a.mask.any():
                    del self.anchors[a.anchor_id]
        order = sorted(self.anchors)
        refreshed: set[int] = set()
        if order and len(ids):
            F = np.stack([overlap_fractions(labels, ids, self.anchors[k].mask) for k in order])
            pairs = greedy_pairs(F, self.overlap)
            if self.reacquire < self.overlap:
                # a dynamic mask that would start a new anchor first re-acquires an anchor that found
                # no detection this frame, at the looser overlap (a held object's mask changes fast)
                pr, pc = {r for r, _ in pairs}, {c for _, c in pairs}
                free_r = np.array([r for r in range(len(order)) if r not in pr], dtype=np.intp)
                free_c = np.array([c for c in np.flatnonzero(dynamic) if c not in pc], dtype=np.intp)
                if len(free_r) and len(free_c):
                    pairs += [(int(free_r[r]), int(free_c[c])) for r, c in greedy_pairs(F[np.ix_(free_r, free_c)], self.reacquire)]
            for r, c in pairs:
                a = self.anchors[order[r]]
                out[c] = a.anchor_id
                a.mask = labels == ids[c]  # re-anchor on the detection
                if dynamic[c]:
                    a.frames_left = self.K
                    a.last_dynamic = int(frame_index)
                    refreshed.add(a.anchor_id)
        for c in np.flatnonzero(dynamic & (out < 0)):
            if self.K <= 0:
                break
            a = Anchor(self._next, labels == ids[c], self.K, int(frame_index), int(frame_index))
            self._next += 1
            self.anchors[a.anchor_id] = a
            out[c] = a.anchor_id
            refreshed.add(a.anchor_id)
        for k in list(self.anchors):
            if k not in refreshed:
                self.anchors[k].frames_left -= 1
                if self.anchors[k].frames_left <= 0:
                    del self.anchors[k]
        self._prev_rgb = np.asarray(rgb)
        return out
