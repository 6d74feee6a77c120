"""Sparse-geometry box lifting (Sec. 3.2): one gravity-aligned 3D box per 2D prompt.

The paper lifts each 2D box prompt with BoxerNet from the RGB image, the
calibration, the pose and sparse world points. egograph's default,
:class:`GeometricBoxLifter`, needs no model:

1. project the sparse world points into the image (pinhole ``K``, ``T_camera_world``)
   and keep those inside the prompt's 2D box and mask (:func:`select_prompt_points`);
2. reject outliers on the camera depth ``z`` (:func:`depth_inliers`): the
   depth-histogram mode picks the object's surface among background points that
   leak through the mask edge, then a MAD band around its median keeps it
   (``cluster``, the default: extended to the depths connected to the band, so
   a surface seen at a slant is kept whole);
3. fit a gravity-aligned box (:func:`fit_gravity_box`): yaw from the
   rectangle whose sides the points' footprint on the ground plane lies on
   (:func:`footprint_yaw`), height from their vertical span; grow it until it
   projects onto the whole prompt (:func:`prompt_extent_floor`) and, when the
   points are a camera-facing sheet, complete its hidden depth
   (:func:`amodal_depth_completion`);
4. score it (:func:`lift_confidence`) from the number of inliers, the inlier
   ratio and how much of the prompt the points cover.

:class:`OnnxBoxLifter` runs a BoxerNet-compatible exported model instead
(tensors documented on the class and in ``docs/sparse.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Sequence, runtime_checkable

import cv2
import numpy as np

from egograph.errors import ConfigError, InputError
from egograph.geometry import invert_pose
from egograph.sparse.config import SparseConfig
from egograph.types import CameraIntrinsics, OrientedBox

MAD_TO_SIGMA = 1.4826  # sigma of a normal distribution = 1.4826 * MAD


@dataclass
class LiftedBox:
    """One prompt lifted to 3D: the world box, its confidence in [0, 1], and the
    inlier world points it was fitted to (empty for model lifters)."""

    box: OrientedBox
    confidence: float
    points: np.ndarray  # (n, 3) world
    num_selected: int = 0  # points inside the prompt before outlier rejection


@runtime_checkable
class BoxLifter(Protocol):
    """``lift(rgb, intrinsics, T_world_camera, points_world, boxes_2d, masks)``:
    ``boxes_2d`` (M, 4) int ``x0, y0, x1, y1`` (exclusive), ``masks`` M boolean
    crops of those boxes (or None); returns M :class:`LiftedBox` or ``None``
    (no box for that prompt)."""

    def lift(
        self,
        rgb: np.ndarray,
        intrinsics: CameraIntrinsics,
        T_world_camera: np.ndarray,
        points_world: np.ndarray,
        boxes_2d: np.ndarray,
        masks: Sequence[np.ndarray] | None = None,
    ) -> list[LiftedBox | None]: ...


# --------------------------------------------------------------------------- pure steps


def project_points(points_world: np.ndarray, T_world_camera: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection ``z [u, v, 1]^T = K T_camera_world [X, Y, Z, 1]^T`` (the
    inverse of Eq. 3). Returns ``(uv (N, 2), z (N,))``; points behind the camera
    get ``z <= 0`` and meaningless ``uv``."""
    P = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    T = invert_pose(np.asarray(T_world_camera, dtype=np.float64))
    Pc = P @ T[:3, :3].T + T[:3, 3]
    z = Pc[:, 2]
    zs = np.where(np.abs(z) > 1e-12, z, 1e-12)
    uv = np.stack([K[0, 0] * Pc[:, 0] / zs + K[0, 2], K[1, 1] * Pc[:, 1] / zs + K[1, 2]], axis=1)
    return uv, z


def select_prompt_points(
    uv: np.ndarray,
    z: np.ndarray,
    box_2d: Sequence[int],
    mask_crop: np.ndarray | None = None,
    min_depth: float = 0.05,
) -> np.ndarray:
    """Indices of the projected points that fall in the prompt: in front of the
    camera (``z >= min_depth``), inside the 2D box ``x0 <= u < x1, y0 <= v < y1``
    (pixel centres at integers, so a point belongs to pixel ``round(u), round(v)``)
    and, with ``mask_crop`` (the box's boolean crop), on a mask pixel."""
    x0, y0, x1, y1 = (int(v) for v in box_2d)
    px = np.floor(uv + 0.5).astype(np.int64) if len(uv) else np.zeros((0, 2), np.int64)
    inside = (z >= min_depth) & (px[:, 0] >= x0) & (px[:, 0] < x1) & (px[:, 1] >= y0) & (px[:, 1] < y1)
    idx = np.flatnonzero(inside)
    if mask_crop is not None and len(idx):
        m = np.asarray(mask_crop, dtype=bool)
        if m.shape != (y1 - y0, x1 - x0):
            raise ValueError(f"mask crop has shape {m.shape}, expected {(y1 - y0, x1 - x0)} from the 2D box")
        idx = idx[m[px[idx, 1] - y0, px[idx, 0] - x0]]
    return idx


def depth_inliers(
    z: np.ndarray, method: str = "mode", k: float = 3.0, bin_m: float = 0.05, min_sigma: float = 0.01, gap_m: float = 0.1
) -> np.ndarray:
    """Robust outlier rejection on depths ``z`` (n,): a boolean inlier mask.

    ``mad``: keep ``|z - median(z)| <= k * max(1.4826 MAD, min_sigma)``.
    ``mode``: first the depth histogram (bins of ``bin_m``) picks its most
    populated bin (the nearest one on ties: the object occludes what is behind
    it); the MAD band is then taken around the median of the points within one
    bin of it. Points leaking from the background behind a mask edge form
    their own histogram mode and are dropped, even when they are many.
    ``cluster``: the ``mode`` band, extended to every depth connected to it
    through gaps of at most ``gap_m`` between consecutive sorted depths (1D
    single linkage). A large surface seen at a slant (a cabinet front seen from
    above spans tens of cm of depth) is kept whole, where the band alone, whose
    width the mode core bounds at ``2 k`` bin-widths or so, cuts it; a
    background cluster separated by a gap is still dropped. The inliers are a
    superset of ``mode``'s.
    """
    z = np.asarray(z, dtype=np.float64)
    if len(z) == 0:
        return np.zeros(0, dtype=bool)
    if method in ("mode", "cluster") and len(z) >= 3:
        lo = float(z.min())
        nb = int(np.floor((float(z.max()) - lo) / bin_m)) + 1
        counts = np.bincount(np.minimum(((z - lo) / bin_m).astype(np.int64), nb - 1), minlength=nb)
        b = int(np.argmax(counts))  # first maximum = nearest
        centre = lo + (b + 0.5) * bin_m
        core = z[np.abs(z - centre) <= 1.5 * bin_m]
    elif method in ("mode", "mad", "cluster"):
        core = z
    else:
        raise ValueError(f"unknown outlier method {method!r}")
    med = float(np.median(core))
    sigma = max(MAD_TO_SIGMA * float(np.median(np.abs(core - med))), float(min_sigma))
    band = np.abs(z - med) <= k * sigma
    if method != "cluster" or not band.any():
        return band
    order = np.argsort(z, kind="stable")
    zs = z[order]
    label = np.concatenate([[0], np.cumsum(np.diff(zs) > gap_m)])  # connected runs of sorted depths
    lb = label[band[order]]
    keep = np.empty(len(z), dtype=bool)
    keep[order] = (label >= lb.min()) & (label <= lb.max())
    return keep


def up_basis(up: np.ndarray) -> np.ndarray:
    """A right-handed rotation whose third column is the unit ``up``."""
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    a = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = a - (a @ u) * u
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(u, x), u], axis=1)


def footprint_yaw(xy: np.ndarray) -> float:
    """Yaw (radians, in ``[0, pi/2)``) of the rectangle that best explains a
    footprint ``xy`` (n, 2) whose points lie on a box's vertical faces.

    The candidates are the directions of the edges of the points' convex hull
    (the minimum-area rectangle, ``cv2.minAreaRect``, is one of them: rotating
    calipers); for each, the points' bounding rectangle at that yaw is formed
    and the mean distance of the points to its nearest side is the cost
    (the "closeness" criterion of L-shape fitting); the cheapest wins. Where
    two faces are seen (an L-shaped footprint: a fridge's door and side), the
    minimum area cannot tell the L's legs from its hypotenuse -- a right
    triangle's two rectangles have the same area -- but only the legs put every
    point on a side. One vectorised pass over (hull edges x points)."""
    P = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    hull = cv2.convexHull(P.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    if len(hull) < 3:
        d = hull[-1] - hull[0] if len(hull) == 2 else np.array([1.0, 0.0])
        return float(np.mod(np.arctan2(d[1], d[0]), np.pi / 2))
    d = np.roll(hull, -1, axis=0) - hull
    d = d[np.linalg.norm(d, axis=1) > 1e-9]
    ang = np.unique(np.round(np.mod(np.arctan2(d[:, 1], d[:, 0]), np.pi / 2), 12))
    ca, sa = np.cos(ang), np.sin(ang)
    x = P[None, :, 0] * ca[:, None] + P[None, :, 1] * sa[:, None]  # (A, n) along e1
    y = -P[None, :, 0] * sa[:, None] + P[None, :, 1] * ca[:, None]  # along e2
    dx = np.minimum(x - x.min(axis=1, keepdims=True), x.max(axis=1, keepdims=True) - x)
    dy = np.minimum(y - y.min(axis=1, keepdims=True), y.max(axis=1, keepdims=True) - y)
    cost = np.minimum(dx, dy).mean(axis=1)
    return float(ang[int(np.argmin(cost))])


def fit_gravity_box(
    points: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0]), height_quantile: float = 0.0, min_extent: float = 0.02
) -> OrientedBox:
    """A gravity-aligned box around ``points`` (n, 3): its third axis is ``up``;
    the yaw is that of :func:`footprint_yaw` (the rectangle whose sides the
    points' footprint on the plane normal to ``up`` lies on), the two
    horizontal sides the footprint's span along it, the height spans the
    ``[q, 1 - q]`` quantiles of the points along ``up``. Sides are at least
    ``min_extent``."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ValueError(f"fit_gravity_box needs (n, 3) points with n >= 1, got shape {P.shape}")
    B = up_basis(up)
    local = P @ B  # columns: footprint x, footprint y, height
    origin = local.mean(axis=0)
    xy = local[:, :2] - origin[:2]
    a = footprint_yaw(xy)
    e1 = np.array([np.cos(a), np.sin(a)])
    e2 = np.array([-np.sin(a), np.cos(a)])
    s1, s2 = xy @ e1, xy @ e2
    m1, m2 = 0.5 * (s1.min() + s1.max()), 0.5 * (s2.min() + s2.max())
    w, h = s1.max() - s1.min(), s2.max() - s2.min()
    cx, cy = m1 * e1 + m2 * e2
    q = float(np.clip(height_quantile, 0.0, 0.49)) if len(P) >= 10 else 0.0
    zlo, zhi = (np.quantile(local[:, 2], [q, 1.0 - q]) if q > 0 else (local[:, 2].min(), local[:, 2].max()))
    centre_local = np.array([cx + origin[0], cy + origin[1], 0.5 * (zlo + zhi)])
    R = B @ np.array([[e1[0], e2[0], 0.0], [e1[1], e2[1], 0.0], [0.0, 0.0, 1.0]])
    extent = np.maximum(np.array([w, h, zhi - zlo], dtype=np.float64), min_extent)
    return OrientedBox(center=B @ centre_local, rotation=R, extent=extent)


def _image_spans(corners: np.ndarray, T_camera_world: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """(m, 2) pixel spans ``(u_max - u_min, v_max - v_min)`` of m boxes given by
    their corners ``(m, 8, 3)`` (world); None when a corner is behind the camera."""
    Pc = corners @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    z = Pc[..., 2]
    if np.any(z <= 1e-6):
        return None
    uv = np.stack([K[0, 0] * Pc[..., 0] / z, K[1, 1] * Pc[..., 1] / z], axis=-1)
    return uv.max(axis=1) - uv.min(axis=1)


def prompt_extent_floor(
    box: OrientedBox,
    box_2d: Sequence[int],
    depth: float,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    up: np.ndarray,
    max_scale: float = 8.0,
    steps: int = 64,
) -> OrientedBox:
    """Grow a gravity box fitted to a few surface points until its image covers
    the 2D prompt: the object's projection is the prompt, so a box that holds
    the object projects onto at least the prompt's width ``x1 - x0`` and height
    ``y1 - y0``. The box's 8 corners are projected (pinhole ``K``,
    ``T_world_camera``) for a geometric ladder of ``steps`` scales in
    ``[1, max_scale]`` (one vectorised projection) and the smallest scale whose
    projection is wide enough is taken, first for the footprint (both sides
    scaled, growing away from the camera along the horizontal viewing
    direction: the points lie on the near face), then for the height (about
    the centre). A box whose projection already covers the prompt -- points
    spread over the whole object, e.g. a long object seen in depth, whose
    perspective widens its prompt -- is left as it is. ``depth`` (the points'
    median camera depth) is kept for the interface; the projection needs none."""
    del depth
    x0, y0, x1, y1 = (float(v) for v in box_2d)
    need = np.array([x1 - x0, y1 - y0], dtype=np.float64)  # the prompt spans whole pixels: x0 - 1/2 .. x1 - 1/2
    Twc = np.asarray(T_world_camera, dtype=np.float64)
    Tcw = invert_pose(Twc)
    u = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    R, e = np.asarray(box.rotation, dtype=np.float64), np.asarray(box.extent, dtype=np.float64).copy()
    c = np.asarray(box.center, dtype=np.float64).copy()
    v_h = c - Twc[:3, 3]
    v_h = v_h - (v_h @ u) * u
    nv = float(np.linalg.norm(v_h))
    v_h = v_h / nv if nv > 1e-6 else np.zeros(3)
    scales = np.geomspace(1.0, max(float(max_scale), 1.0), max(int(steps), 2))
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)

    def corners(cs: np.ndarray, es: np.ndarray) -> np.ndarray:  # (m, 3), (m, 3) -> (m, 8, 3)
        return cs[:, None, :] + (signs[None] * (es[:, None, :] / 2.0)) @ R.T

    # footprint: both horizontal sides times s, the near face kept along the view
    es = np.repeat(e[None], len(scales), axis=0)
    es[:, :2] *= scales[:, None]
    grow = 0.5 * ((es[:, :2] - e[:2]) @ np.abs(R[:, :2].T @ v_h))
    cs = c[None] + grow[:, None] * v_h[None]
    spans = _image_spans(corners(cs, es), Tcw, K)
    if spans is None:
        return OrientedBox(center=c, rotation=R.copy(), extent=e)
    ok = np.flatnonzero(spans[:, 0] >= need[0])
    j = int(ok[0]) if len(ok) else len(scales) - 1
    c, e = cs[j].copy(), es[j].copy()
    if spans[j, 1] < need[1]:  # then the height, about the centre
        es = np.repeat(e[None], len(scales), axis=0)
        es[:, 2] *= scales
        spans = _image_spans(corners(np.repeat(c[None], len(scales), axis=0), es), Tcw, K)
        if spans is not None:
            ok = np.flatnonzero(spans[:, 1] >= need[1])
            e = es[int(ok[0]) if len(ok) else len(scales) - 1].copy()
    return OrientedBox(center=c, rotation=R.copy(), extent=e)


def amodal_depth_completion(
    box: OrientedBox,
    points: np.ndarray,
    camera_centre: np.ndarray,
    up: np.ndarray,
    sheet_ratio: float = 0.25,
    depth_ratio: float = 0.75,
    depth_min: float = 0.05,
    depth_max: float = 0.6,
) -> tuple[OrientedBox, bool]:
    """Amodal depth completion of a box whose points cover only the face towards the camera.

    A point set (sparse SLAM points, depth samples) only ever covers the
    *visible* surface. When an object is seen from one side (a cabinet's or a
    drawer's front, a fridge door), that surface is a near-planar vertical
    sheet facing the camera; the gravity box fitted to it
    (:func:`fit_gravity_box`) is as thin as the sheet and its centre sits on
    the visible face, half the hidden depth in front of the true centre. The
    paper's learned lifter (BoxerNet, Sec. 3.2) learns the hidden extent from
    data; this geometric lifter uses an explicit shape prior instead:

    - with ``v`` the horizontal direction from ``camera_centre`` to the box
      centre (on the plane normal to ``up``), the *depth axis* ``a_k`` is the
      footprint axis of ``box`` most aligned with ``v``; the *face* is spanned
      by the other footprint axis (width) and ``up`` (height);
    - the ``points`` (n, 3) are a camera-facing sheet when their standard
      deviation along ``a_k`` is below ``sheet_ratio`` times the smaller
      principal standard deviation of their face coordinates (width, height).
      For a uniformly covered rectangle that is "thinner than ``sheet_ratio``
      times its smaller side". An object seen on two faces or from above has a
      real depth spread; a lying object seen from above (a knife, a board) has
      no height; a stick across the view (a spoon in a hand) covers a line of
      the face, not an area: none of them is a sheet;
    - a sheet's box is given the prior depth ``D = clip(depth_ratio W,
      depth_min, depth_max)`` along ``a_k``, ``W`` the box's width, when that
      is deeper than the box: its face towards the camera stays where it is
      and the box grows *away* from the camera.

    Returns ``(box, completed)``.
    """
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    R = np.asarray(box.rotation, dtype=np.float64)
    c = np.asarray(box.center, dtype=np.float64)
    v = c - np.asarray(camera_centre, dtype=np.float64)
    v = v - (v @ u) * u
    nv = float(np.linalg.norm(v))
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if nv < 1e-6 or len(P) < 3:  # camera straight above, or too few points for a plane
        return box, False
    v /= nv
    along = R[:, :2].T @ v  # cosines of the two footprint axes with the view
    k = int(np.argmax(np.abs(along)))
    o = 1 - k
    q = (P - c) @ np.stack([R[:, k], R[:, o], u], axis=1)  # depth, width, height coordinates
    face_sd = float(np.sqrt(max(np.linalg.eigvalsh(np.cov(q[:, 1:].T))[0], 0.0)))
    if not float(np.std(q[:, 0])) < sheet_ratio * face_sd:
        return box, False
    e = np.asarray(box.extent, dtype=np.float64).copy()
    D = float(np.clip(depth_ratio * e[o], depth_min, depth_max))
    if D <= e[k]:
        return box, False
    away = np.sign(along[k]) * R[:, k]  # the depth axis, oriented away from the camera
    c = c + 0.5 * (D - e[k]) * away  # the near face stays
    e[k] = D
    return OrientedBox(center=c, rotation=R.copy(), extent=e), True


def lift_confidence(num_inliers: int, num_selected: int, coverage: float, n0: float = 8.0) -> float:
    """Confidence of a lifted box in [0, 1]:

    ``c = (1 - exp(-n / n0)) * (n / n_sel) * (1/2 + coverage / 2)``

    with ``n`` inlier points, ``n_sel`` points in the prompt before rejection and
    ``coverage`` in [0, 1] the spread of the inliers over the prompt. Strictly
    increasing in ``n`` for a fixed inlier ratio and coverage (more points, same
    spread: more confidence)."""
    if num_inliers <= 0 or num_selected <= 0:
        return 0.0
    ratio = min(1.0, num_inliers / num_selected)
    cov = float(np.clip(coverage, 0.0, 1.0))
    return float((1.0 - np.exp(-num_inliers / max(n0, 1e-9))) * ratio * (0.5 + 0.5 * cov))


def pixel_coverage(uv: np.ndarray, box_2d: Sequence[int]) -> float:
    """How much of the 2D box the points ``uv`` (n, 2) spread over: the product
    of their pixel standard deviations along u and v relative to those of a
    uniform fill of the box (``side / sqrt(12)``), clipped to [0, 1]."""
    if len(uv) < 2:
        return 0.0
    x0, y0, x1, y1 = (float(v) for v in box_2d)
    ref = np.array([max(x1 - x0, 1.0), max(y1 - y0, 1.0)]) / np.sqrt(12.0)
    s = np.std(np.asarray(uv, dtype=np.float64), axis=0) / ref
    return float(np.clip(np.sqrt(np.prod(np.minimum(s, 1.0))), 0.0, 1.0))


# --------------------------------------------------------------------------- lifters


class GeometricBoxLifter:
    """The offline lifter: prompt point selection, robust depth inliers, a
    gravity-aligned min-area-rectangle box, and a point-count/spread confidence."""

    def __init__(self, cfg: SparseConfig, up: np.ndarray = np.array([0.0, 0.0, 1.0])):
        self.cfg = cfg
        self.up = np.asarray(up, dtype=np.float64)

    def lift_one(
        self,
        uv: np.ndarray,
        z: np.ndarray,
        points_world: np.ndarray,
        box_2d: Sequence[int],
        mask_crop: np.ndarray | None,
        K: np.ndarray,
        T_world_camera: np.ndarray,
    ) -> LiftedBox | None:
        c = self.cfg
        idx = select_prompt_points(uv, z, box_2d, mask_crop, c.min_depth_m)
        if len(idx) < c.min_points:
            return None
        keep = depth_inliers(z[idx], c.outlier_method, c.outlier_k, c.depth_bin_m, c.min_sigma_m, c.depth_gap_m)
        inl = idx[keep]
        if len(inl) < c.min_points:
            return None
        P = np.asarray(points_world, dtype=np.float64)[inl]
        box = fit_gravity_box(P, self.up, c.height_quantile, c.min_extent_m)
        if c.prompt_extent:
            box = prompt_extent_floor(box, box_2d, float(np.median(z[inl])), K, T_world_camera, self.up)
        completed = False
        if c.amodal_completion and len(inl) >= c.amodal_min_points:
            box, completed = amodal_depth_completion(
                box, P, np.asarray(T_world_camera, dtype=np.float64)[:3, 3], self.up,
                c.amodal_sheet_ratio, c.amodal_depth_ratio, c.amodal_depth_min_m, c.amodal_depth_max_m,
            )
        conf = lift_confidence(len(inl), len(idx), pixel_coverage(uv[inl], box_2d), c.confidence_n0)
        if completed:
            conf *= c.amodal_confidence_scale
        return LiftedBox(box=box, confidence=conf, points=P, num_selected=len(idx))

    def lift(self, rgb, intrinsics, T_world_camera, points_world, boxes_2d, masks=None) -> list[LiftedBox | None]:
        P = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        K = intrinsics.K
        uv, z = project_points(P, T_world_camera, K)
        boxes_2d = np.asarray(boxes_2d).reshape(-1, 4)
        return [
            self.lift_one(uv, z, P, b, None if masks is None else masks[k], K, T_world_camera)
            for k, b in enumerate(boxes_2d)
        ]


class OnnxBoxLifter:
    """A BoxerNet-compatible exported model, run with onnxruntime (CPU).

    Inputs (by name; float32, batch 1):

    - ``image`` (1, 3, H, W): RGB in [0, 1];
    - ``intrinsics`` (1, 4): ``fx, fy, cx, cy`` of the pinhole image;
    - ``T_world_camera`` (1, 4, 4);
    - ``points_world`` (1, N, 3): sparse world points (N >= 1; a single NaN row when there are none);
    - ``boxes_2d`` (1, M, 4): prompts ``x0, y0, x1, y1`` in pixels.

    Outputs: ``boxes_3d`` (1, M, 7) ``cx, cy, cz, ex, ey, ez, yaw`` — world centre,
    full side lengths, yaw (radians) about the world up axis of a
    gravity-aligned box — and ``scores`` (1, M) confidences in [0, 1].
    Inputs a model does not declare are not fed.
    """

    INPUTS = ("image", "intrinsics", "T_world_camera", "points_world", "boxes_2d")

    def __init__(self, model_path: str | Path, up: np.ndarray = np.array([0.0, 0.0, 1.0])):
        p = Path(model_path).expanduser() if str(model_path) else None
        if p is None or not p.is_file():
            raise ConfigError(
                f"[sparse] lifter = \"onnx\" needs onnx_model = a local BoxerNet-compatible .onnx file; "
                f"{str(model_path)!r} does not exist (egograph never downloads models)"
            )
        import onnxruntime as ort

        try:
            self.session = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise ConfigError(f"{p}: cannot load the ONNX model ({type(e).__name__}: {e})") from None
        names = {i.name for i in self.session.get_inputs()}
        unknown = sorted(names - set(self.INPUTS))
        if unknown:
            raise ConfigError(f"{p}: model inputs {unknown} are not BoxerNet-compatible (expected a subset of {self.INPUTS})")
        outs = {o.name for o in self.session.get_outputs()}
        if not {"boxes_3d", "scores"} <= outs:
            raise ConfigError(f"{p}: model must output boxes_3d and scores, has {sorted(outs)}")
        self.inputs = names
        self.path = p
        self.up = np.asarray(up, dtype=np.float64)

    def lift(self, rgb, intrinsics, T_world_camera, points_world, boxes_2d, masks=None) -> list[LiftedBox | None]:
        boxes_2d = np.asarray(boxes_2d, dtype=np.float32).reshape(-1, 4)
        if len(boxes_2d) == 0:
            return []
        P = np.asarray(points_world, dtype=np.float32).reshape(-1, 3)
        if len(P) == 0:
            P = np.full((1, 3), np.nan, np.float32)
        feed_all = {
            "image": (np.asarray(rgb, np.float32).transpose(2, 0, 1)[None] / 255.0).astype(np.float32),
            "intrinsics": np.array([[intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy]], np.float32),
            "T_world_camera": np.asarray(T_world_camera, np.float32)[None],
            "points_world": P[None],
            "boxes_2d": boxes_2d[None],
        }
        out = self.session.run(["boxes_3d", "scores"], {k: v for k, v in feed_all.items() if k in self.inputs})
        b3, sc = np.asarray(out[0], np.float64), np.asarray(out[1], np.float64)
        if b3.shape != (1, len(boxes_2d), 7) or sc.shape != (1, len(boxes_2d)):
            raise InputError(
                f"model outputs have shapes {b3.shape} and {sc.shape}, expected (1, {len(boxes_2d)}, 7) and (1, {len(boxes_2d)})",
                self.path,
            )
        B = up_basis(self.up)
        res: list[LiftedBox | None] = []
        for row, s in zip(b3[0], sc[0]):
            if not np.all(np.isfinite(row)) or not np.isfinite(s) or np.any(row[3:6] <= 0):
                res.append(None)
                continue
            a = row[6]
            Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
            box = OrientedBox(center=row[:3].copy(), rotation=B @ Rz, extent=row[3:6].copy())
            res.append(LiftedBox(box=box, confidence=float(np.clip(s, 0.0, 1.0)), points=np.zeros((0, 3))))
        return res


def make_lifter(cfg: SparseConfig, up: np.ndarray) -> BoxLifter:
    if cfg.lifter == "geometric":
        return GeometricBoxLifter(cfg, up)
    return OnnxBoxLifter(cfg.onnx_model, up)
