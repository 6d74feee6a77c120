"""Track-detection association (Sec. 3.1.4, Eq. 4) with a spatial index and gating.

The matching cost of track i and detection j is Eq. 4:

    c_ij = lambda_iou (1 - IoU_3D(i, j)) + lambda_chamfer Chamfer(i, j) + lambda_feat (1 - s(i, j)),

``s`` the cosine similarity of the embeddings q_i, q_j. The cost is only
evaluated on candidate pairs, in three gates of increasing price, so that the
work per frame grows with the detections and their neighbourhoods, not with
tracks x detections:

1. a ``cKDTree`` over the track centres: a pair is a candidate only when
   ``||c_i - c_j|| < gate_center_m + r_i + r_j`` (r: half the box diagonal);
2. a lower bound of the Chamfer term
   (``||m_i - m_j|| - rho_i - rho_j``, m/rho the centre and radius of a ball
   around each point sample) and an upper bound of the IoU (the overlap of the
   boxes' world-axis-aligned bounds) give a lower bound of c_ij; where it is
   under ``max_cost`` the feature term is added, and where it still is, a
   tighter Chamfer bound (each sample's mean distance to the other sample's
   axis-aligned bounds, O(N), batched over the pairs) tightens it; the exact
   IoU (vectorised) is computed only where the bound is still under
   ``max_cost``, then the exact Chamfer distance (O(N^2)) only where the
   bound with the exact IoU is;
3. pairs with ``c_ij > max_cost`` never match (``max_cost_moving`` for
   tracks flagged moving: a held object can jump further than its size).

The assignment is Hungarian (``scipy.optimize.linear_sum_assignment``) on the
dense cost matrix restricted to the tracks and detections that take part in a
gated pair, with a prohibitive cost for the other entries (dropped after
solving): the result has the largest number of gated matches and, among those,
the lowest total cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from egograph.config import AssociationConfig
from egograph.tracking.chamfer import SampledCloud, centroid_box_bounds, chamfer_lower_bounds
from egograph.tracking.iou import box_arrays, iou_3d_batch
from egograph.types import OrientedBox


def matching_cost(
    iou: np.ndarray | float,
    chamfer: np.ndarray | float,
    similarity: np.ndarray | float,
    lambda_iou: float,
    lambda_chamfer: float,
    lambda_feat: float,
) -> np.ndarray:
    """Eq. 4: ``c_ij = lambda_iou (1 - IoU(i,j)) + lambda_chamfer Chamfer(i,j) + lambda_feat (1 - s(i,j))``."""
    return (
        lambda_iou * (1.0 - np.asarray(iou, dtype=np.float64))
        + lambda_chamfer * np.asarray(chamfer, dtype=np.float64)
        + lambda_feat * (1.0 - np.asarray(similarity, dtype=np.float64))
    )


def cosine_similarity(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cosine similarity ``s = q_i . q_j / (|q_i| |q_j|)`` of (K, D) arrays (0 for zero vectors)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    den = na * nb
    return np.where(den > 0, np.sum(a * b, axis=-1) / np.where(den > 0, den, 1.0), 0.0)


def pack_embeddings(embeddings: Sequence[np.ndarray | None]) -> tuple[np.ndarray, np.ndarray]:
    """Stack optional embeddings into (N, D) (zero rows where missing) and a (N,) presence mask."""
    dims = {int(np.asarray(q).size) for q in embeddings if q is not None}
    if len(dims) > 1:
        raise ValueError(f"embeddings have different sizes {sorted(dims)}")
    D = dims.pop() if dims else 1
    E = np.zeros((len(embeddings), D))
    has = np.zeros(len(embeddings), dtype=bool)
    for k, q in enumerate(embeddings):
        if q is not None:
            E[k] = np.asarray(q, dtype=np.float64).ravel()
            has[k] = True
    return E, has


def feature_similarity(
    E_t: np.ndarray, has_t: np.ndarray, E_d: np.ndarray, has_d: np.ndarray, ti: np.ndarray, dj: np.ndarray
) -> np.ndarray:
    """s(i, j) for index pairs; 1 (no feature term) where either side has no embedding."""
    s = np.ones(len(ti))
    both = has_t[ti] & has_d[dj]
    if np.any(both):
        s[both] = cosine_similarity(E_t[ti[both]], E_d[dj[both]])
    return s


@dataclass
class ObjectSet:
    """Boxes, bounded point samples and embeddings of N objects (tracks or detections)."""

    centers: np.ndarray  # (N, 3)
    rotations: np.ndarray  # (N, 3, 3)
    extents: np.ndarray  # (N, 3)
    clouds: list[SampledCloud]
    embeddings: np.ndarray  # (N, D); rows without an embedding are zero
    has_embedding: np.ndarray  # (N,) bool
    # a ball (centre, radius) around each cloud's sample, for the Chamfer lower bound;
    # computed from the samples when not given (any ball that holds the sample will do)
    cloud_centroids: np.ndarray | None = None
    cloud_radii: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.cloud_centroids is not None and self.cloud_radii is not None:
            return
        n = len(self.clouds)
        self.cloud_centroids = np.zeros((n, 3))
        self.cloud_radii = np.zeros(n)
        for k, c in enumerate(self.clouds):
            m = c.centroid  # cached on the cloud (the Chamfer centroid bound reads it too)
            self.cloud_centroids[k] = m
            self.cloud_radii[k] = np.sqrt(np.max(np.sum((c.points - m) ** 2, axis=1)))

    def __len__(self) -> int:
        return len(self.clouds)

    @property
    def radii(self) -> np.ndarray:
        """Half box diagonals (bounding-sphere radii of the boxes)."""
        return np.linalg.norm(self.extents, axis=1) / 2.0

    @staticmethod
    def build(
        boxes: Sequence[OrientedBox],
        clouds: Sequence[SampledCloud],
        embeddings: Sequence[np.ndarray | None],
        cloud_centroids: np.ndarray | None = None,
        cloud_radii: np.ndarray | None = None,
    ) -> "ObjectSet":
        c, R, e = box_arrays(boxes)
        E, has = pack_embeddings(embeddings)
        return ObjectSet(c, R, e, list(clouds), E, has, cloud_centroids, cloud_radii)


@dataclass
class AssociationResult:
    """Matches as (track index, detection index) into the two :class:`ObjectSet` s."""

    matches: np.ndarray  # (M, 2) int
    match_costs: np.ndarray  # (M,)
    unmatched_tracks: np.ndarray  # track indices
    unmatched_detections: np.ndarray  # detection indices
    num_candidates: int = 0  # pairs through the centre gate
    num_costed: int = 0  # pairs whose full cost (with Chamfer) was computed
    num_iou: int = 0  # pairs whose exact IoU was computed (the IoU upper bound let them through)
    num_iou_overlap: int = 0  # ... of which the boxes overlap (exact IoU > 0)
    num_chamfer_bounded: int = 0  # pairs the Chamfer box bounds dropped (no exact IoU or Chamfer needed)


def iou_upper_bound(tracks: ObjectSet, detections: ObjectSet, ti: np.ndarray, dj: np.ndarray) -> np.ndarray:
    """An upper bound of IoU_3D for index pairs: the overlap of the boxes'
    world-axis-aligned bounding boxes bounds their intersection, so
    ``min(|AABB_i n AABB_j|, |o_i|, |o_j|) / (|o_i| + |o_j| - that)`` >= IoU."""
    half_t = np.einsum("kij,kj->ki", np.abs(tracks.rotations[ti]), tracks.extents[ti] / 2.0)
    half_d = np.einsum("kij,kj->ki", np.abs(detections.rotations[dj]), detections.extents[dj] / 2.0)
    ct, cd = tracks.centers[ti], detections.centers[dj]
    over = np.minimum(ct + half_t, cd + half_d) - np.maximum(ct - half_t, cd - half_d)
    inter = np.prod(np.clip(over, 0.0, None), axis=1)
    vt = np.prod(tracks.extents[ti], axis=1)
    vd = np.prod(detections.extents[dj], axis=1)
    inter = np.minimum(inter, np.minimum(vt, vd))
    union = vt + vd - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def candidate_pairs(
    track_centers: np.ndarray,
    track_radii: np.ndarray,
    det_centers: np.ndarray,
    det_radii: np.ndarray,
    gate_center_m: float,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """(track, detection) index pairs with ``||c_i - c_j|| < gate_center_m + r_i + r_j``,
    found with a ``cKDTree`` over the track centres (``tree``, optional prebuilt).
    Sorted by (detection, track)."""
    nt, nd = len(track_centers), len(det_centers)
    if nt == 0 or nd == 0:
        return np.zeros((0, 2), dtype=np.intp)
    tree = tree if tree is not None else cKDTree(track_centers)
    r_max = float(np.max(track_radii))
    hits = tree.query_ball_point(det_centers, r=gate_center_m + det_radii + r_max)
    counts = np.fromiter((len(h) for h in hits), dtype=np.intp, count=nd)
    if counts.sum() == 0:
        return np.zeros((0, 2), dtype=np.intp)
    ti = np.concatenate([np.sort(np.asarray(h, dtype=np.intp)) for h in hits if len(h)])
    dj = np.repeat(np.arange(nd, dtype=np.intp), counts)
    d = np.linalg.norm(track_centers[ti] - det_centers[dj], axis=1)
    keep = d < gate_center_m + track_radii[ti] + det_radii[dj]
    return np.stack([ti[keep], dj[keep]], axis=1)


def solve_gated_assignment(
    pairs: np.ndarray, costs: np.ndarray, n_tracks: int, n_dets: int
) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian assignment restricted to the gated ``pairs`` (M, 2) with ``costs`` (M,).

    Only rows/columns that appear in a pair enter the (dense) matrix; entries
    that are not pairs get a prohibitive cost and are discarded after solving,
    so the result maximises the number of gated matches, then minimises their
    total cost. Returns (matches (K, 2), their costs (K,)).
    """
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.intp), np.zeros(0)
    rows, r_inv = np.unique(pairs[:, 0], return_inverse=True)
    cols, c_inv = np.unique(pairs[:, 1], return_inverse=True)
    big = 2.0 * (float(np.sum(np.abs(costs))) + 1.0)
    C = np.full((len(rows), len(cols)), big)
    C[r_inv, c_inv] = costs
    ri, ci = linear_sum_assignment(C)
    ok = C[ri, ci] < big
    matches = np.stack([rows[ri[ok]], cols[ci[ok]]], axis=1)
    order = np.argsort(matches[:, 1], kind="stable")
    return matches[order], C[ri[ok], ci[ok]][order]


def associate(
    tracks: ObjectSet,
    detections: ObjectSet,
    cfg: AssociationConfig,
    tree: cKDTree | None = None,
    moving: np.ndarray | None = None,
) -> AssociationResult:
    """Gate, cost (Eq. 4) and assign ``detections`` to ``tracks``.

    A missing embedding on either side drops the feature term for that pair
    (``s := 1``): no appearance evidence is neither a reward nor a penalty
    beyond the geometric terms. ``moving`` (N_tracks,) bool flags tracks
    whose held moving flag is on: their pairs are gated by
    ``cfg.max_cost_moving`` instead of ``cfg.max_cost`` (a carried object
    can move further than its own size between two frames, so IoU = 0 and
    the Chamfer term is the displacement).
    """
    nt, nd = len(tracks), len(detections)
    if nt == 0 or nd == 0:
        return AssociationResult(
            np.zeros((0, 2), dtype=np.intp), np.zeros(0), np.arange(nt), np.arange(nd)
        )
    pairs = candidate_pairs(
        tracks.centers, tracks.radii, detections.centers, detections.radii, cfg.gate_center_m, tree
    )
    num_candidates = len(pairs)
    ti, dj = pairs[:, 0], pairs[:, 1]
    limit = np.full(len(pairs), float(cfg.max_cost))
    if moving is not None:
        limit[np.asarray(moving, dtype=bool)[ti]] = float(cfg.max_cost_moving)
    # lower bound of the Chamfer term from the samples' bounding spheres
    gap = np.linalg.norm(tracks.cloud_centroids[ti] - detections.cloud_centroids[dj], axis=1)
    chamfer_lb = np.clip(gap - tracks.cloud_radii[ti] - detections.cloud_radii[dj], 0.0, None)
    # an upper bound of the IoU (world AABB overlap)
    iou = iou_upper_bound(tracks, detections, ti, dj)
    # the feature term (a dot product of long embeddings) only where the bounds with
    # its best value (s = 1) leave the pair a chance; elsewhere s stays 1 (the pair is out anyway)
    s = np.ones(len(pairs))
    lb = matching_cost(iou, chamfer_lb, s, cfg.lambda_iou, cfg.lambda_chamfer, cfg.lambda_feat)
    feat = np.flatnonzero(lb <= limit + 1e-9)
    s[feat] = feature_similarity(
        tracks.embeddings, tracks.has_embedding, detections.embeddings, detections.has_embedding, ti[feat], dj[feat]
    )
    lb = matching_cost(iou, chamfer_lb, s, cfg.lambda_iou, cfg.lambda_chamfer, cfg.lambda_feat)
    # tighter Chamfer bounds where the first passes: each sample's centroid's distance to the other's
    # AABB (O(1) a pair), then, where that passes too, each sample's mean distance to it (O(N), batched)
    near0 = np.flatnonzero(lb <= limit)
    cent_lb = centroid_box_bounds(tracks.clouds, detections.clouds, ti[near0], dj[near0])
    chamfer_lb[near0] = np.maximum(chamfer_lb[near0], cent_lb - 1e-9 * (1.0 + cent_lb))  # margin for rounding
    lb = matching_cost(iou, chamfer_lb, s, cfg.lambda_iou, cfg.lambda_chamfer, cfg.lambda_feat)
    near = near0[lb[near0] <= limit[near0]]
    box_lb = chamfer_lower_bounds(tracks.clouds, detections.clouds, ti[near], dj[near])
    chamfer_lb[near] = np.maximum(chamfer_lb[near], box_lb - 1e-9 * (1.0 + box_lb))
    lb = matching_cost(iou, chamfer_lb, s, cfg.lambda_iou, cfg.lambda_chamfer, cfg.lambda_feat)
    box_dropped = int(np.count_nonzero(lb[near0] > limit[near0]))
    # exact IoU only where the bounds can keep the cost under max_cost
    maybe = np.flatnonzero((lb <= limit) & (iou > 0))
    iou[maybe] = iou_3d_batch(
        tracks.centers[ti[maybe]], tracks.rotations[ti[maybe]], tracks.extents[ti[maybe]],
        detections.centers[dj[maybe]], detections.rotations[dj[maybe]], detections.extents[dj[maybe]],
    )
    lb = matching_cost(iou, chamfer_lb, s, cfg.lambda_iou, cfg.lambda_chamfer, cfg.lambda_feat)
    live = np.flatnonzero(lb <= limit)
    chamfer = np.full(len(pairs), np.inf)
    for k in live:
        chamfer[k] = tracks.clouds[ti[k]].chamfer(detections.clouds[dj[k]])
    cost = matching_cost(iou, chamfer, s, cfg.lambda_iou, cfg.lambda_chamfer, cfg.lambda_feat)
    gated = np.flatnonzero(np.isfinite(cost) & (cost <= limit))
    matches, mcost = solve_gated_assignment(pairs[gated], cost[gated], nt, nd)
    unmatched_t = np.setdiff1d(np.arange(nt), matches[:, 0])
    unmatched_d = np.setdiff1d(np.arange(nd), matches[:, 1])
    return AssociationResult(
        matches, mcost, unmatched_t, unmatched_d, num_candidates, len(live),
        num_iou=len(maybe), num_iou_overlap=int(np.count_nonzero(iou[maybe] > 0)),
        num_chamfer_bounded=box_dropped,
    )
