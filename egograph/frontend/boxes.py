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


def _trimmed_range(local: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
    """The ``q`` and ``1 - q`` quantiles of each column (numpy's default
    "linear" definition), by partial sorting (``np.partition``) instead of a
    full sort."""
    n = len(local)
    h_lo, h_hi = (n - 1) * q, (n - 1) * (1.0 - q)
    i_lo, i_hi = int(np.floor(h_lo)), int(np.floor(h_hi))
    kth = sorted({i_lo, min(i_lo + 1, n - 1), i_hi, min(i_hi + 1, n - 1)})
    part = np.partition(local, kth, axis=0)

    def at(h: float, i: int) -> np.ndarray:
        j = min(i + 1, n - 1)
        return part[i] + (h - i) * (part[j] - part[i])

    return at(h_lo, i_lo), at(h_hi, i_hi)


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
    return OrientedBox(center=center, rotation=R, extent=extent)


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
