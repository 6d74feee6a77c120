"""Symmetric Chamfer distance between bounded point samples (Eq. 4's Chamfer(i, j))."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

# Up to this many point pairs, Chamfer uses a dense distance matrix: at the
# default 256-point samples one ``cdist`` (~170 us a pair, measured on the
# demo's clouds) beats two ``cKDTree`` queries even with both trees cached
# (~310 us; ~180 us for one direction alone), so trees only pay for larger samples.
DENSE_MAX_PAIRS = 256 * 256


def subsample(points: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` points of ``points`` (N, 3), deterministically: ``n`` evenly
    strided rows (all rows when N <= n). Track and detection clouds are stored
    in voxel-key order, so the strided rows cover the whole cloud."""
    P = np.asarray(points, dtype=np.float64)
    if n <= 0 or len(P) <= n:
        return P
    idx = (np.arange(n, dtype=np.int64) * len(P)) // n
    return P[idx]


def chamfer_distance(
    P: np.ndarray,
    Q: np.ndarray,
    tree_p: cKDTree | None = None,
    tree_q: cKDTree | None = None,
) -> float:
    """Symmetric mean Chamfer distance in metres (Eq. 4's Chamfer(i, j)):

    ``Chamfer(P, Q) = 1/2 (1/|P| sum_{p in P} min_{q in Q} ||p - q|| + 1/|Q| sum_{q in Q} min_{p in P} ||q - p||)``

    (Euclidean, not squared, so that ``lambda_chamfer`` is "per metre").
    ``tree_p``/``tree_q`` are optional prebuilt ``cKDTree`` s of P/Q. Returns
    ``inf`` when either set is empty.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    if len(P) == 0 or len(Q) == 0:
        return float("inf")
    if len(P) * len(Q) <= DENSE_MAX_PAIRS:  # small samples: one dense distance matrix is faster than two KD queries
        D = cdist(P, Q)
        return 0.5 * (float(D.min(axis=1).mean()) + float(D.min(axis=0).mean()))
    tp = tree_p if tree_p is not None else cKDTree(P)
    tq = tree_q if tree_q is not None else cKDTree(Q)
    d_pq, _ = tq.query(P, k=1)
    d_qp, _ = tp.query(Q, k=1)
    return 0.5 * (float(np.mean(d_pq)) + float(np.mean(d_qp)))


def box_distance_mean(P: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Mean distance of the points ``P`` (N, 3) to the axis-aligned box ``[lo, hi]``
    (0 inside): a lower bound of ``1/|P| sum_p min_q ||p - q||`` for any set Q
    inside that box, in O(N) instead of O(N |Q|)."""
    d = np.maximum(np.maximum(lo - P, P - hi), 0.0)
    return float(np.sqrt(np.einsum("ij,ij->i", d, d)).mean())


def chamfer_lower_bound(P: np.ndarray, Q: np.ndarray, bounds_p: tuple, bounds_q: tuple) -> float:
    """A lower bound of :func:`chamfer_distance` (P, Q) from each set's
    axis-aligned bounds ``(lo, hi)``: each term's nearest distance is at least
    the distance to the other set's bounding box."""
    return 0.5 * (box_distance_mean(P, *bounds_q) + box_distance_mean(Q, *bounds_p))


def _padded(samples: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Samples (N_k, 3) stacked into (K, max N_k, 3), short rows padded with their
    first point, and a (K, max N_k) mask of the real rows."""
    m = max(len(x) for x in samples)
    out = np.empty((len(samples), m, 3))
    mask = np.zeros((len(samples), m), dtype=bool)
    for k, x in enumerate(samples):
        out[k, : len(x)] = x
        out[k, len(x):] = x[0]
        mask[k, : len(x)] = True
    return out, mask


def _box_distance_means(P: np.ndarray, mask: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Row-wise :func:`box_distance_mean` of padded samples ``P`` (L, M, 3) to boxes (L, 3)."""
    d = np.maximum(np.maximum(lo[:, None, :] - P, P - hi[:, None, :]), 0.0)
    dist = np.sqrt(np.einsum("lmi,lmi->lm", d, d)) * mask
    return dist.sum(axis=1) / mask.sum(axis=1)


def chamfer_lower_bounds(clouds_a: list["SampledCloud"], clouds_b: list["SampledCloud"], ia: np.ndarray,
                         ib: np.ndarray) -> np.ndarray:
    """:func:`chamfer_lower_bound` of the pairs ``(clouds_a[ia[k]], clouds_b[ib[k]])``,
    vectorised over the pairs (one pass over (pairs, samples) arrays, no Python loop per pair)."""
    ia, ib = np.asarray(ia, dtype=np.intp), np.asarray(ib, dtype=np.intp)
    if len(ia) == 0:
        return np.zeros(0)
    ua, inv_a = np.unique(ia, return_inverse=True)
    ub, inv_b = np.unique(ib, return_inverse=True)
    A, mask_a = _padded([clouds_a[k].points for k in ua])
    B, mask_b = _padded([clouds_b[k].points for k in ub])
    lo_a = np.array([clouds_a[k].bounds[0] for k in ua])
    hi_a = np.array([clouds_a[k].bounds[1] for k in ua])
    lo_b = np.array([clouds_b[k].bounds[0] for k in ub])
    hi_b = np.array([clouds_b[k].bounds[1] for k in ub])
    to_b = _box_distance_means(A[inv_a], mask_a[inv_a], lo_b[inv_b], hi_b[inv_b])
    to_a = _box_distance_means(B[inv_b], mask_b[inv_b], lo_a[inv_a], hi_a[inv_a])
    return 0.5 * (to_b + to_a)


def centroid_box_bounds(clouds_a: list["SampledCloud"], clouds_b: list["SampledCloud"], ia: np.ndarray,
                        ib: np.ndarray) -> np.ndarray:
    """A cheaper, weaker :func:`chamfer_lower_bounds` (of Eq. 4's Chamfer
    term): the distance to a box is a convex function, so a sample's mean
    distance to the other's box is at least its centroid's distance to it
    (Jensen's inequality); O(1) a pair once each sample's centroid is known,
    where the box bound is O(samples)."""
    ia, ib = np.asarray(ia, dtype=np.intp), np.asarray(ib, dtype=np.intp)
    if len(ia) == 0:
        return np.zeros(0)
    ua, inv_a = np.unique(ia, return_inverse=True)
    ub, inv_b = np.unique(ib, return_inverse=True)
    ca = np.array([clouds_a[k].centroid for k in ua])[inv_a]
    cb = np.array([clouds_b[k].centroid for k in ub])[inv_b]
    lo_a, hi_a = (np.array([clouds_a[k].bounds[i] for k in ua])[inv_a] for i in (0, 1))
    lo_b, hi_b = (np.array([clouds_b[k].bounds[i] for k in ub])[inv_b] for i in (0, 1))
    to_b = np.linalg.norm(np.maximum(np.maximum(lo_b - ca, ca - hi_b), 0.0), axis=1)
    to_a = np.linalg.norm(np.maximum(np.maximum(lo_a - cb, cb - hi_a), 0.0), axis=1)
    return 0.5 * (to_b + to_a)


class SampledCloud:
    """A point cloud's bounded sample (``chamfer_samples`` points) and its
    KD-tree, built once and reused for every pair the cloud takes part in."""

    __slots__ = ("points", "_tree", "_bounds", "_centroid")

    def __init__(self, points: np.ndarray, samples: int):
        self.points = subsample(points, samples)
        self._tree: cKDTree | None = None
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None
        self._centroid: np.ndarray | None = None

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The sample's axis-aligned bounds ``(lo, hi)`` (cached)."""
        if self._bounds is None:
            self._bounds = (self.points.min(axis=0), self.points.max(axis=0))
        return self._bounds

    @property
    def centroid(self) -> np.ndarray:
        """The sample's mean point (cached)."""
        if self._centroid is None:
            self._centroid = self.points.mean(axis=0)
        return self._centroid

    def chamfer_lower_bound(self, other: "SampledCloud") -> float:
        """:func:`chamfer_lower_bound` of the two samples."""
        return chamfer_lower_bound(self.points, other.points, self.bounds, other.bounds)

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree

    def chamfer(self, other: "SampledCloud") -> float:
        if len(self.points) * len(other.points) <= DENSE_MAX_PAIRS:
            return chamfer_distance(self.points, other.points)
        return chamfer_distance(self.points, other.points, self.tree, other.tree)
