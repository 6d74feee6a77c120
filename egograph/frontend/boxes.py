"""Oriented boxes from point clouds: ``BOX_PCA(P)`` (Sec. 3.1.3) and the
canonicalisation of a box's axes against a reference rotation."""

from __future__ import annotations

import itertools

import numpy as np

from egograph.types import OrientedBox

# The 24 proper rotations that permute and flip box axes (signed permutation matrices, det = +1).
_AXIS_PERMS = np.array(
    [
        P * np.array(s)[None, :]
        for perm in itertools.permutations(range(3))
        for s in itertools.product((1, -1), repeat=3)
        for P in [np.eye(3)[:, list(perm)]]
        if np.isclose(np.linalg.det(P * np.array(s)[None, :]), 1.0)
    ]
)


#: from this many points on, :func:`_trimmed_range` selects each tail before partitioning it
SELECT_MIN_POINTS = 2048


def _trimmed_range(local: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
    """The ``q`` and ``1 - q`` quantiles of each column (numpy's default
    "linear" definition), by partial sorting (``np.partition``) instead of a
    full sort; from :data:`SELECT_MIN_POINTS` rows on, only the column's tails
    are partitioned (:func:`_order_stats`: the same values, bit for bit)."""
    n = len(local)
    h_lo, h_hi = (n - 1) * q, (n - 1) * (1.0 - q)
    i_lo, i_hi = int(np.floor(h_lo)), int(np.floor(h_hi))
    j_lo, j_hi = min(i_lo + 1, n - 1), min(i_hi + 1, n - 1)
    if n >= SELECT_MIN_POINTS:
        v = np.stack([_order_stats(c, (i_lo, j_lo, i_hi, j_hi)) for c in np.ascontiguousarray(local.T)], axis=1)
        lo_i, lo_j, hi_i, hi_j = v
    else:
        part = np.partition(local, sorted({i_lo, j_lo, i_hi, j_hi}), axis=0)
        lo_i, lo_j, hi_i, hi_j = part[i_lo], part[j_lo], part[i_hi], part[j_hi]
    return lo_i + (h_lo - i_lo) * (lo_j - lo_i), hi_i + (h_hi - i_hi) * (hi_j - hi_i)


def _order_stats(x: np.ndarray, ranks: tuple[int, int, int, int]) -> np.ndarray:
    """``np.sort(x)[ranks]`` for two ranks near each end of a finite ``x``
    (``ranks = (lo, lo + 1, hi, hi + 1)`` or the same clipped to ``len(x) - 1``).

    Each tail is cut off at a value taken from an even sample of ``x``
    with a margin; when the cut holds enough values (every value beyond
    it is kept, so the tail's order statistics are the cut's), only those
    are partitioned, else the whole column is. Exact either way."""
    n = len(x)
    lo, lo1, hi, hi1 = ranks
    s = np.sort(x[:: max(n // 256, 1)])
    m = len(s)
    out = np.empty(4)
    k = min(int(1.5 * m * (lo1 + 1) / n) + 4, m - 1)  # 1.5 times the tail's share of the sample, plus 4
    sub = x[np.flatnonzero(x <= s[k])]
    if len(sub) <= lo1:  # the cut holds too few values: the whole column
        sub = x
    part = np.partition(sub, (lo, lo1))
    out[0], out[1] = part[lo], part[lo1]
    k = max(m - 1 - int(1.5 * m * (n - hi) / n) - 4, 0)
    sub = x[np.flatnonzero(x >= s[k])]
    skip = n - len(sub)  # values below the cut: the ranks within ``sub`` are that much lower
    if hi < skip:
        sub, skip = x, 0
    part = np.partition(sub, (hi - skip, hi1 - skip))
    out[2], out[3] = part[hi - skip], part[hi1 - skip]
    return out


def box_pca(
    points: np.ndarray,
    outlier_quantile: float = 0.02,
    min_extent: float = 0.005,
    weights: np.ndarray | None = None,
) -> OrientedBox:
    """``BOX_PCA(P)``: an oriented box fitted to ``points`` (N, 3) by PCA (Sec. 3.1.3).

    The axes are the eigenvectors of the covariance of P (a right-handed frame,
    largest variance first). The extent along each axis spans the
    ``[q, 1 - q]`` quantiles of the projected points (``q = outlier_quantile``),
    so a few outliers do not inflate the box; the centre is the middle of that
    span. Degenerate clouds are handled: a single point, or flat, thin or
    collinear clouds, get a valid frame and sides of at least ``min_extent``.
    ``weights`` (N,), e.g. ``1 / sigma(z)^2`` of the depth noise model: the
    mean and covariance of the PCA are weighted (the extent's quantiles are not).
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ValueError(f"box_pca needs (N, 3) points with N >= 1, got shape {P.shape}")
    finite = None if np.isfinite(P).all() else np.all(np.isfinite(P), axis=1)  # (no copy when all are finite)
    if finite is not None:
        P = P[finite]
    if len(P) == 0:
        raise ValueError("box_pca: no finite points")
    w = None
    if weights is not None:
        w = np.asarray(weights, dtype=np.float64).ravel()
        w = w if finite is None else w[finite]
        if not (np.all(np.isfinite(w)) and np.all(w >= 0) and w.sum() > 0):
            w = None
    return _fit(P, w, outlier_quantile, min_extent)[0]


def _fit(P: np.ndarray, w: np.ndarray | None, outlier_quantile: float,
         min_extent: float) -> tuple[OrientedBox, np.ndarray, np.ndarray]:
    """:func:`box_pca` of finite points ``P`` (N >= 1) with valid weights
    ``w`` (or None); also returns the (weighted) mean and ``P - mean``."""
    mean = P.mean(axis=0) if w is None else (w @ P) / w.sum()
    X = P - mean
    if len(P) < 3:
        R = np.eye(3)
    else:
        C = (X.T @ X) / (len(P) - 1) if w is None else (X.T * w) @ X / w.sum()
        w, V = np.linalg.eigh(C)  # ascending
        R = V[:, ::-1].copy()
        # deterministic signs: the largest |component| of each axis is positive
        flip = R[np.argmax(np.abs(R), axis=0), np.arange(3)] < 0
        R[:, flip] = -R[:, flip]
        a, b = R[:, 0], R[:, 1]
        R[:, 2] = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    local = X @ R
    q = float(np.clip(outlier_quantile, 0.0, 0.49)) if len(P) >= 20 else 0.0
    if q > 0:
        lo, hi = _trimmed_range(local, q)
    else:
        lo, hi = local.min(axis=0), local.max(axis=0)
    extent = np.maximum(hi - lo, min_extent)
    center = mean + R @ ((hi + lo) / 2.0)
    return OrientedBox(center=center, rotation=R, extent=extent), mean, X


def box_pca_sphere(points: np.ndarray, outlier_quantile: float = 0.02,
                   min_extent: float = 0.005) -> tuple[OrientedBox, np.ndarray, float]:
    """``BOX_PCA(P)`` (:func:`box_pca`, unweighted) and the sphere about P's
    mean that holds every point: ``(box, P.mean(axis=0), max_k |p_k - mean|)``,
    bit for bit what the three separate computations give, from one pass
    over P (a track's box, centroid and radius at each update, Eq. 5)."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0 or not np.isfinite(P).all():
        return (box_pca(P, outlier_quantile, min_extent), *bounding_sphere(P))
    box, mean, X = _fit(P, None, outlier_quantile, min_extent)
    S = X * X
    return box, mean, float(np.sqrt(np.max(S[:, 0] + S[:, 1] + S[:, 2])))  # = np.sum(S, axis=1), same order


def bounding_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """``(P.mean(axis=0), max_k |p_k - mean|)``: the sphere about the points'
    mean that holds every one of them."""
    P = np.asarray(points, dtype=np.float64)
    m = P.mean(axis=0)
    return m, float(np.sqrt(np.max(np.sum((P - m) ** 2, axis=1))))


def canonicalize_box(box: OrientedBox, R_ref: np.ndarray) -> OrientedBox:
    """The same box with its axes relabelled (one of the 24 signed axis
    permutations) so that its rotation is closest to ``R_ref``; the extent is
    permuted to match. The box as a set of points is unchanged."""
    R = np.asarray(box.rotation)
    cands = np.einsum("ij,kjl->kil", R, _AXIS_PERMS)  # R @ Q for each Q
    # closeness: trace(R_ref^T R Q) (= 1 + 2 cos(angle))
    scores = np.einsum("ij,kij->k", np.asarray(R_ref), cands)
    k = int(np.argmax(scores))
    Q = _AXIS_PERMS[k]
    extent = np.abs(Q.T) @ np.asarray(box.extent)
    return OrientedBox(center=np.asarray(box.center).copy(), rotation=cands[k], extent=extent)


def gravity_aligned_canonical(box: OrientedBox, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> OrientedBox:
    """Relabel the axes so that the third axis is the one closest to ``up``
    and points up (a reference for the first observation of a track)."""
    R = np.asarray(box.rotation)
    k = int(np.argmax(np.abs(R.T @ up)))
    z = R[:, k] * np.sign(R[:, k] @ up or 1.0)
    others = [i for i in range(3) if i != k]
    x = R[:, others[0]]
    ref = np.stack([x, np.cross(z, x), z], axis=1)
    return canonicalize_box(box, ref)
