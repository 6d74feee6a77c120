"""Exact 3D intersection-over-union of oriented boxes (the IoU term of Eq. 4).

The intersection of two boxes is a convex polyhedron. Its vertices are, by
convexity, exactly the points of these four kinds (every vertex is cut out by
three independent face planes of A and B):

* corners of A inside B and corners of B inside A,
* crossings of an edge of A with a face plane of B that lie inside both boxes,
* crossings of an edge of B with a face plane of A that lie inside both boxes.

We gather those candidate points for many box pairs at once (vectorised over
pairs in the frame of box A, where A is axis aligned), and the intersection
volume is the volume of their convex hull (``scipy.spatial.ConvexHull``). The
result is exact up to floating point, not sampled.

Cheap exact shortcuts run first, all vectorised:

* bounding spheres that do not overlap, and the separating-axis test (15 axes)
  give volume 0 (touching boxes are "separated": their intersection has no
  volume);
* boxes whose axes coincide up to a signed permutation (e.g. two axis-aligned
  boxes) get the product of the per-axis overlaps;
* a box whose eight corners lie inside the other contributes its own volume.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from egograph.types import OrientedBox

# Corner signs (8, 3) and the 12 edges as pairs of corner indices (corners that differ in one sign).
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
_EDGES = np.array(
    [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(_SIGNS[i] != _SIGNS[j]) == 1], dtype=np.intp
)
_ALIGN_TOL = 1e-12  # |R_A^T R_B| entries within this of 0/1 count as a signed permutation
_REL_EPS = 1e-9  # inside-tests tolerance, relative to the boxes' size


def box_arrays(boxes: Sequence[OrientedBox]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack boxes into ``centers`` (N, 3), ``rotations`` (N, 3, 3), ``extents`` (N, 3)."""
    if len(boxes) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3))
    c = np.stack([np.asarray(b.center, dtype=np.float64) for b in boxes])
    R = np.stack([np.asarray(b.rotation, dtype=np.float64) for b in boxes])
    e = np.stack([np.asarray(b.extent, dtype=np.float64) for b in boxes])
    return c, R, e


def iou_aabb(min_a: np.ndarray, max_a: np.ndarray, min_b: np.ndarray, max_b: np.ndarray) -> np.ndarray:
    """IoU of axis-aligned boxes given by their min/max corners, ``(..., 3)`` each, broadcast.

    ``|A n B| / (|A| + |B| - |A n B|)`` with ``|A n B| = prod_k max(0, min(max) - max(min))``;
    0 where the union has no volume.
    """
    min_a, max_a, min_b, max_b = (np.asarray(x, dtype=np.float64) for x in (min_a, max_a, min_b, max_b))
    inter = np.prod(np.clip(np.minimum(max_a, max_b) - np.maximum(min_a, min_b), 0.0, None), axis=-1)
    va = np.prod(np.clip(max_a - min_a, 0.0, None), axis=-1)
    vb = np.prod(np.clip(max_b - min_b, 0.0, None), axis=-1)
    union = va + vb - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def _hull_volume(points: np.ndarray, scale: float) -> float:
    """Volume of the convex hull of ``points`` (M, 3); 0 for flat or tiny sets."""
    if len(points) < 4:
        return 0.0
    centred = points - points.mean(axis=0)
    # thickness along the thinnest direction: flat sets (touching faces) have no volume
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[-1] <= _REL_EPS * scale * np.sqrt(len(points)):
        return 0.0
    try:
        return float(ConvexHull(centred).volume)
    except QhullError:
        # nearly flat slivers: joggled input gives a volume within ~1e-11 relative
        try:
            return float(ConvexHull(centred, qhull_options="QJ").volume)
        except QhullError:
            return 0.0


def _separated(t: np.ndarray, R: np.ndarray, hA: np.ndarray, hB: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Separating-axis test in A's frame (A's axes are the identity, B's axes the
    columns of ``R``, ``t`` = B's centre). True where some axis separates the
    boxes by more than ``eps`` of overlap (touching counts as separated)."""
    K = len(t)
    eye = np.broadcast_to(np.eye(3), (K, 3, 3))
    Bax = np.swapaxes(R, 1, 2)  # rows = B's axes
    cross = np.cross(eye[:, :, None, :], Bax[:, None, :, :]).reshape(K, 9, 3)
    L = np.concatenate([eye, Bax, cross], axis=1)  # (K, 15, 3)
    norm = np.linalg.norm(L, axis=2)
    rA = np.einsum("kaj,kj->ka", np.abs(L), hA)
    rB = np.einsum("kaj,kj->ka", np.abs(np.einsum("kaj,kjb->kab", L, R)), hB)
    dist = np.abs(np.einsum("kaj,kj->ka", L, t))
    usable = norm > 1e-6
    return np.any(usable & (dist >= rA + rB - eps[:, None] * norm), axis=1)


def _segment_plane_points(p0: np.ndarray, p1: np.ndarray, h: np.ndarray, eps: np.ndarray):
    """Crossings of segments ``p0 -> p1`` (K, 12, 3) with the six planes
    ``x_a = +-h_a`` (h: (K, 3)) that lie inside the box ``|x| <= h``.
    Returns points (K, 72, 3) and a validity mask (K, 72)."""
    d = p1 - p0  # (K, 12, 3)
    planes = np.stack([-h, h], axis=-1)  # (K, 3, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (planes[:, None, :, :] - p0[..., None]) / d[..., None]  # (K, 12, 3, 2)
    ok = (np.abs(d)[..., None] > 0) & (s >= 0.0) & (s <= 1.0)
    s = np.where(ok, s, 0.0)
    pts = p0[:, :, None, None, :] + s[..., None] * d[:, :, None, None, :]  # (K, 12, 3, 2, 3)
    inside = np.all(np.abs(pts) <= h[:, None, None, None, :] + eps[:, None, None, None, None], axis=-1)
    K = len(p0)
    return pts.reshape(K, 72, 3), (ok & inside).reshape(K, 72)


def intersection_volume_batch(
    ca: np.ndarray, Ra: np.ndarray, ea: np.ndarray, cb: np.ndarray, Rb: np.ndarray, eb: np.ndarray
) -> np.ndarray:
    """``|o_a n o_b|`` for K pairs of oriented boxes (centres (K, 3), rotations
    (K, 3, 3) with the box axes as columns, full extents (K, 3)); exact."""
    ca, Ra, ea, cb, Rb, eb = (np.asarray(x, dtype=np.float64) for x in (ca, Ra, ea, cb, Rb, eb))
    K = len(ca)
    out = np.zeros(K)
    if K == 0:
        return out
    hA, hB = np.abs(ea) / 2.0, np.abs(eb) / 2.0
    scale = np.maximum(hA.max(axis=1), hB.max(axis=1)) + 1e-300
    eps = _REL_EPS * scale
    # 1. bounding spheres
    dist = np.linalg.norm(cb - ca, axis=1)
    live = dist < np.linalg.norm(hA, axis=1) + np.linalg.norm(hB, axis=1)
    live &= (hA.min(axis=1) > 0) & (hB.min(axis=1) > 0)
    idx = np.flatnonzero(live)
    if len(idx) == 0:
        return out
    # B in A's frame
    RaT = np.swapaxes(Ra[idx], 1, 2)
    R = RaT @ Rb[idx]
    t = np.einsum("kij,kj->ki", RaT, cb[idx] - ca[idx])
    hA, hB, eps, scale = hA[idx], hB[idx], eps[idx], scale[idx]
    # 2. separating axes
    sep = _separated(t, R, hA, hB, eps)
    # 3. axes aligned up to a signed permutation: product of per-axis overlaps
    absR = np.abs(R)
    aligned = ~sep & np.all(np.abs(absR.max(axis=2) - 1.0) <= _ALIGN_TOL, axis=1)
    if np.any(aligned):
        hB_in_A = np.einsum("kij,kj->ki", np.round(absR[aligned]), hB[aligned])
        ta = t[aligned]
        over = np.minimum(hA[aligned], ta + hB_in_A) - np.maximum(-hA[aligned], ta - hB_in_A)
        out[idx[aligned]] = np.prod(np.clip(over, 0.0, None), axis=1)
    general = np.flatnonzero(~sep & ~aligned)
    if len(general) == 0:
        return out
    R, t, hA, hB, eps, scale = R[general], t[general], hA[general], hB[general], eps[general], scale[general]
    gidx = idx[general]
    # corners of each box, in A's frame
    cB = t[:, None, :] + np.einsum("kij,kcj->kci", R, _SIGNS[None] * hB[:, None, :])
    cA = _SIGNS[None] * hA[:, None, :]
    RT = np.swapaxes(R, 1, 2)
    cA_inB = np.einsum("kij,kcj->kci", RT, cA - t[:, None, :])
    B_in_A = np.all(np.abs(cB) <= hA[:, None, :] + eps[:, None, None], axis=2)  # (K, 8)
    A_in_B = np.all(np.abs(cA_inB) <= hB[:, None, :] + eps[:, None, None], axis=2)
    volA = np.prod(2 * hA, axis=1)
    volB = np.prod(2 * hB, axis=1)
    contained_B = np.all(B_in_A, axis=1)
    contained_A = np.all(A_in_B, axis=1) & ~contained_B
    # edges of B against A's planes (in A's frame); edges of A against B's planes (in B's frame)
    ptsB, okB = _segment_plane_points(cB[:, _EDGES[:, 0]], cB[:, _EDGES[:, 1]], hA, eps)
    ptsA_B, okA = _segment_plane_points(cA_inB[:, _EDGES[:, 0]], cA_inB[:, _EDGES[:, 1]], hB, eps)
    ptsA = t[:, None, :] + np.einsum("kij,kcj->kci", R, ptsA_B)
    # crossings must also be inside the other box
    okB &= np.all(np.abs(np.einsum("kij,kcj->kci", RT, ptsB - t[:, None, :])) <= hB[:, None, :] + eps[:, None, None], axis=2)
    okA &= np.all(np.abs(ptsA) <= hA[:, None, :] + eps[:, None, None], axis=2)
    pts = np.concatenate([cB, cA, ptsB, ptsA], axis=1)
    ok = np.concatenate([B_in_A, A_in_B, okB, okA], axis=1)
    for k in range(len(gidx)):
        if contained_B[k]:
            out[gidx[k]] = volB[k]
        elif contained_A[k]:
            out[gidx[k]] = volA[k]
        else:
            out[gidx[k]] = min(_hull_volume(pts[k][ok[k]], scale[k]), volA[k], volB[k])
    return out


def iou_3d_batch(
    ca: np.ndarray, Ra: np.ndarray, ea: np.ndarray, cb: np.ndarray, Rb: np.ndarray, eb: np.ndarray
) -> np.ndarray:
    """``IoU_3D = |o_a n o_b| / (|o_a| + |o_b| - |o_a n o_b|)`` for K pairs (Eq. 4's
    IoU(i, j)); arrays as in :func:`intersection_volume_batch`. 0 where the
    union has no volume (degenerate boxes)."""
    inter = intersection_volume_batch(ca, Ra, ea, cb, Rb, eb)
    va = np.prod(np.abs(np.asarray(ea, dtype=np.float64)), axis=-1)
    vb = np.prod(np.abs(np.asarray(eb, dtype=np.float64)), axis=-1)
    union = va + vb - inter
    iou = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    return np.clip(iou, 0.0, 1.0)


def intersection_volume(a: OrientedBox, b: OrientedBox) -> float:
    """Exact volume of the intersection of two oriented boxes."""
    ca, Ra, ea = box_arrays([a])
    cb, Rb, eb = box_arrays([b])
    return float(intersection_volume_batch(ca, Ra, ea, cb, Rb, eb)[0])


def iou_3d(a: OrientedBox, b: OrientedBox) -> float:
    """Exact 3D IoU of two oriented boxes (Eq. 4's IoU(i, j))."""
    ca, Ra, ea = box_arrays([a])
    cb, Rb, eb = box_arrays([b])
    return float(iou_3d_batch(ca, Ra, ea, cb, Rb, eb)[0])
