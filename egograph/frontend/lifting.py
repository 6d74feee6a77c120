"""3D detection via lifting (Sec. 3.1.3, Eq. 3): masks -> world point clouds -> BOX_PCA.

Every kept mask of a frame is lifted at once: the valid pixels of all masks
are gathered in one pass, back-projected with Eq. 3, voxel-downsampled per
object with one vectorised voxel hash (object id and voxel index packed into
one integer key), then boxed with :func:`~egograph.frontend.boxes.box_pca`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from egograph.config import LiftingConfig
from egograph.frontend.boxes import box_pca
from egograph.frontend.masks import MaskFilterResult
from egograph.types import OrientedBox


@dataclass
class LiftedMask:
    """The lifted point cloud ``P_j`` and box ``o_j = BOX_PCA(P_j)`` of one kept mask."""

    index: int  # row in the MaskFilterResult
    mask_id: int
    points: np.ndarray  # (N, 3) world points, voxel-downsampled, capped
    box: OrientedBox
    num_pixels_lifted: int  # pixels back-projected (valid depth, not on a depth edge)
    median_depth: float  # metres, camera-frame depth of the kept points


def backproject(
    u: np.ndarray,
    v: np.ndarray,
    depth: np.ndarray,
    K_inv: np.ndarray,
    T_world_camera: np.ndarray,
) -> np.ndarray:
    """Eq. 3: ``[X Y Z 1]^T = T_cw [d K^{-1} u ; 1]`` for pixels ``u = [u, v, 1]^T``.

    ``u``, ``v`` (N,) pixel coordinates (pixel centres at integers), ``depth``
    (N,) metric z-depth ``d``, ``K_inv`` the 3x3 inverse intrinsics and
    ``T_world_camera`` (= ``T_cw``, camera-to-world) 4x4. Returns (N, 3) world
    points.
    """
    u = np.asarray(u, dtype=np.float64).ravel()
    v = np.asarray(v, dtype=np.float64).ravel()
    d = np.asarray(depth, dtype=np.float64).ravel()
    Ki = np.asarray(K_inv, dtype=np.float64)
    T = np.asarray(T_world_camera, dtype=np.float64)
    # d * K^{-1} [u v 1]^T, written out so no (N, 3) homogeneous array is built
    Xc = np.empty((len(u), 3))
    Xc[:, 0] = (Ki[0, 0] * u + Ki[0, 1] * v + Ki[0, 2]) * d
    Xc[:, 1] = (Ki[1, 0] * u + Ki[1, 1] * v + Ki[1, 2]) * d
    Xc[:, 2] = (Ki[2, 0] * u + Ki[2, 1] * v + Ki[2, 2]) * d
    return Xc @ T[:3, :3].T + T[:3, 3]


def depth_edges(
    depth: np.ndarray,
    threshold_m: float,
    valid: np.ndarray | None = None,
    noise_k: float = 0.0,
    sigmas: float = 0.0,
) -> np.ndarray:
    """Pixels at a depth discontinuity: some valid 8-neighbour differs by more
    than ``max(threshold_m, sigmas * sqrt(2) * noise_k * z^2)`` (``z`` the
    pixel's depth: the step between two independent samples of a surface
    whose depth noise is ``sigma(z) = noise_k z^2`` has a standard deviation
    of ``sqrt(2) sigma(z)``, so a noisy far surface is not all "edge").
    Invalid neighbours (``valid`` False) are ignored, so holes in the depth
    do not make edges. Two 3x3 morphology passes."""
    d = np.asarray(depth, dtype=np.float32)
    if valid is None:
        valid = np.isfinite(d) & (d > 0)
    kernel = np.ones((3, 3), np.uint8)
    lo = np.where(valid, d, np.float32(0.0))
    hi = np.where(valid, d, np.float32(np.finfo(np.float32).max))
    dmax = cv2.dilate(lo, kernel, borderType=cv2.BORDER_REPLICATE)
    dmin = cv2.erode(hi, kernel, borderType=cv2.BORDER_REPLICATE)
    thr: np.ndarray | float = threshold_m
    if noise_k > 0 and sigmas > 0:
        thr = np.maximum(np.float32(threshold_m), np.float32(sigmas * np.sqrt(2.0) * noise_k) * lo * lo)
    with np.errstate(invalid="ignore", over="ignore"):
        edge = ((dmax - lo) > thr) | ((lo - dmin) > thr)
    return edge & valid


def depth_sigma(z: np.ndarray, noise_k: float) -> np.ndarray:
    """The depth noise model ``sigma(z) = noise_k z^2`` (structured light, ToF, stereo)."""
    z = np.asarray(z, dtype=np.float64)
    return noise_k * z * z


def depth_support(
    z: np.ndarray, noise_k: float, mads: float, floor_m: float, lateral: np.ndarray | None = None
) -> np.ndarray:
    """(N,) bool: the points of one mask that the depth supports. A point is
    dropped when its camera depth ``z`` is off the mask's median depth by more
    than ``max(mads * 1.4826 MAD(z), floor_m + 3 sigma(z_med), w)``, ``w`` the
    cloud's lateral size (the larger 5-95 % range of the camera x and y of
    ``lateral`` (N, 2), when given): flying pixels and the background rim a
    grown mask picks up lie behind (or in front of) the object, farther than
    the object is wide and outside the spread of its own surface, while a box
    seen face-on (MAD ~ 0) keeps its receding top. A robust (RANSAC-like, in
    one dimension) support test; ``mads <= 0`` keeps every point."""
    return _depth_support(z, noise_k, mads, floor_m, lateral)[0]


def _depth_support(
    z: np.ndarray, noise_k: float, mads: float, floor_m: float, lateral: np.ndarray | None = None
) -> tuple[np.ndarray, float | None]:
    """:func:`depth_support` and the median of ``z`` it computed (``None``
    where it computed none), which :func:`lift_masks` reuses for a mask
    whose every point is kept (the same array, so the same median)."""
    z = np.asarray(z, dtype=np.float64)
    if mads <= 0 or len(z) < 8:
        return np.ones(len(z), dtype=bool), None
    med = float(np.median(z))
    dev = np.abs(z - med)
    scale = 1.4826 * float(np.median(dev))
    tol = max(mads * scale, floor_m + 3.0 * float(depth_sigma(med, noise_k)))
    if lateral is not None and len(lateral) == len(z):
        lo, hi = np.percentile(np.asarray(lateral, dtype=np.float64), [5.0, 95.0], axis=0)
        tol = max(tol, float(np.max(hi - lo)))
    return dev <= tol, med


def _voxel_keys(points: np.ndarray, groups: np.ndarray, voxel_size: float) -> tuple[np.ndarray, int]:
    """One int64 key per point, ordered by (group, vx, vy, vz); voxels are
    anchored at the world origin so a cloud's voxels do not depend on others."""
    vox = np.floor(points / voxel_size).astype(np.int64)
    vr = vox - vox.min(axis=0)
    dims = vr.max(axis=0) + 1
    per_group = int(dims[0]) * int(dims[1]) * int(dims[2])
    if (int(groups.max()) + 1) * per_group >= 2**62:
        raise OverflowError
    key = ((groups.astype(np.int64) * dims[0] + vr[:, 0]) * dims[1] + vr[:, 1]) * dims[2] + vr[:, 2]
    return key, per_group


def voxel_downsample_grouped(
    points: np.ndarray, groups: np.ndarray, voxel_size: float
) -> tuple[np.ndarray, np.ndarray]:
    """Voxel-downsample several clouds at once: every occupied (group, voxel)
    cell becomes the centroid of its points. Returns ``(points (V, 3), groups
    (V,))`` sorted by group, then voxel index."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    g = np.asarray(groups).ravel()
    if len(P) == 0:
        return P.copy(), g.copy()
    if voxel_size <= 0:
        order = np.argsort(g, kind="stable")
        return P[order], g[order]
    try:
        key, per_group = _voxel_keys(P, g, voxel_size)
        uniq, inv = np.unique(key, return_inverse=True)
        g_out = (uniq // per_group).astype(g.dtype)
    except OverflowError:  # huge extents: lexicographic rows instead of packed keys
        vox = np.floor(P / voxel_size).astype(np.int64)
        rows = np.column_stack([g.astype(np.int64), vox])
        uniq, inv = np.unique(rows, axis=0, return_inverse=True)
        g_out = uniq[:, 0].astype(g.dtype)
    inv = inv.ravel()
    n = np.bincount(inv, minlength=len(uniq)).astype(np.float64)
    out = np.empty((len(uniq), 3))
    for c in range(3):
        out[:, c] = np.bincount(inv, weights=P[:, c], minlength=len(uniq)) / n
    return out, g_out


def voxel_downsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Voxel-downsample one cloud (centroid per occupied voxel)."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return voxel_downsample_grouped(P, np.zeros(len(P), np.int64), voxel_size)[0]


def even_subsample(n: int, cap: int) -> np.ndarray:
    """``min(n, cap)`` indices spread evenly over ``0..n-1`` (deterministic)."""
    if cap <= 0 or n <= cap:
        return np.arange(n)
    return np.round(np.linspace(0, n - 1, cap)).astype(np.int64)


def pixel_strides(num_pixels: np.ndarray, cap: int, oversample: int = 4) -> np.ndarray:
    """Per mask, the pixel sub-grid step ``k`` (every k-th row and column)
    that still leaves about ``oversample * cap`` pixels: 1 for masks with up
    to ``oversample * cap`` pixels. Depends on the pixel count only, never on
    the id."""
    n = np.asarray(num_pixels, dtype=np.float64)
    if cap <= 0:
        return np.ones(len(n), np.int64)
    return np.maximum(np.floor(np.sqrt(n / (oversample * cap))), 1).astype(np.int64)


def lift_masks(
    masks: MaskFilterResult,
    depth: np.ndarray,
    K_inv: np.ndarray,
    T_world_camera: np.ndarray,
    cfg: LiftingConfig,
    edges: np.ndarray | None = None,
) -> list[LiftedMask]:
    """Lift every kept mask of one frame: Eq. 3 on its valid pixels (depth
    valid, not on a depth edge; masks with more than 4x the point cap use a
    regular pixel sub-grid, :func:`pixel_strides`), voxel downsampling per
    object, a cap of ``cfg.max_points_per_detection`` points (evenly spread),
    then BOX_PCA.

    Masks left without a point are omitted. ``edges`` may pass a precomputed
    :func:`depth_edges` image.
    """
    M = len(masks)
    if M == 0:
        return []
    depth = np.asarray(depth)
    if edges is None and cfg.depth_edge_threshold_m > 0:
        edges = depth_edges(depth, cfg.depth_edge_threshold_m, masks.valid_depth, cfg.depth_noise_k, cfg.depth_edge_sigmas)
    sel = (masks.labels > 0) & masks.valid_depth
    if edges is not None:
        sel &= ~edges
    idx = np.flatnonzero(sel)
    if len(idx) == 0:
        return []
    W = depth.shape[1]
    grp = masks.labels.ravel()[idx]
    n_lifted = np.bincount(grp, minlength=M + 1)
    u, v = idx % W, idx // W
    stride = pixel_strides(n_lifted, cfg.max_points_per_detection)
    if stride.max() > 1:  # huge masks (walls, floors): a regular pixel sub-grid, the cap drops the rest anyway
        k = stride[grp]
        keep = (u % k == 0) & (v % k == 0)
        idx, grp, u, v = idx[keep], grp[keep], u[keep], v[keep]
    d = depth.ravel()[idx].astype(np.float64)
    P = backproject(u, v, d, K_inv, T_world_camera)

    Pd, gd = voxel_downsample_grouped(P, grp, cfg.voxel_size_m)
    starts = np.searchsorted(gd, np.arange(1, M + 2))
    T_cw = np.linalg.inv(np.asarray(T_world_camera, dtype=np.float64))

    out: list[LiftedMask] = []
    for k in range(M):
        a, b = starts[k], starts[k + 1]
        if b <= a:
            continue
        pts = Pd[a:b]
        pts = pts[even_subsample(len(pts), cfg.max_points_per_detection)]
        z = pts @ T_cw[2, :3] + T_cw[2, 3]  # camera-frame depth of the kept points
        xy = pts @ T_cw[:2, :3].T + T_cw[:2, 3] if cfg.depth_support_mads > 0 and len(pts) >= 8 else None
        keep, med = _depth_support(z, cfg.depth_noise_k, cfg.depth_support_mads, cfg.depth_support_floor_m, xy)
        if not keep.all():
            pts, z, med = pts[keep], z[keep], None
        w = 1.0 / np.maximum(depth_sigma(z, cfg.depth_noise_k), 1e-3) ** 2 if cfg.depth_noise_k > 0 else None
        box = box_pca(pts, cfg.outlier_quantile, cfg.min_extent_m, weights=w)
        out.append(
            LiftedMask(
                index=k,
                mask_id=int(masks.ids[k]),
                points=pts,
                box=box,
                num_pixels_lifted=int(n_lifted[k + 1]),
                median_depth=float(np.median(z)) if med is None else med,
            )
        )
    return out
