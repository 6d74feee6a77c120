"""Summarising repeated observations of a still object into one factor."""

from __future__ import annotations

import numpy as np


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """The rotation closest to ``M`` in the Frobenius norm (SVD projection)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def summarise_poses(
    T: np.ndarray, sigma_t: np.ndarray, sigma_r: np.ndarray, weight: np.ndarray, huber_k: float | None = 1.345
) -> tuple[np.ndarray, float, float, float]:
    """One pose measurement equivalent to ``n`` pose measurements of one still object.

    ``T`` (n, 4, 4) are the world-frame measurements ``X̂_t ∘ Z_t``, with
    isotropic sigmas ``sigma_t`` (m), ``sigma_r`` (rad) and weights ``w``.
    The information of n Pose3 priors with isotropic blocks adds up, so to
    first order they equal one prior at the information-weighted mean with

        sigma_t' = (sum_i w_i / sigma_t,i^2)^(-1/2),  sigma_r' likewise.

    Translation: weighted mean; rotation: weighted chordal L2 mean
    (``argmin_R sum_i w_i ||R - R_i||_F^2``, the SVD projection of the
    weighted sum). With ``huber_k`` one IRLS step down-weights outliers: the
    whitened distance of each measurement to the median translation and the
    chordal mean rotation gets a Huber weight ``min(1, k / r)``.

    Returns ``(T_mean, sigma_t', sigma_r', n_eff)`` where ``n_eff`` is the sum
    of the final (Huber-scaled) weights.
    """
    T = np.asarray(T, dtype=np.float64)
    st = np.asarray(sigma_t, dtype=np.float64)
    sr = np.asarray(sigma_r, dtype=np.float64)
    w = np.asarray(weight, dtype=np.float64).copy()
    t = T[:, :3, 3]
    R = T[:, :3, :3]
    if huber_k is not None and len(T) > 2:
        R0 = project_to_so3(np.einsum("i,ijk->jk", w / sr**2, R))
        t0 = np.median(t, axis=0)
        # chordal distance ||R_i - R0||_F = 2 sqrt(2) sin(theta / 2) ~ sqrt(2) theta
        ang = np.linalg.norm(R - R0, axis=(1, 2)) / np.sqrt(2.0)
        r = np.sqrt((np.linalg.norm(t - t0, axis=1) / st) ** 2 + (ang / sr) ** 2)
        w = w * np.minimum(1.0, huber_k / np.maximum(r, 1e-12))
    wt = w / st**2
    wr = w / sr**2
    out = np.eye(4)
    out[:3, 3] = wt @ t / wt.sum()
    out[:3, :3] = project_to_so3(np.einsum("i,ijk->jk", wr, R))
    return out, float(wt.sum() ** -0.5), float(wr.sum() ** -0.5), float(w.sum())


def closest_axis_permutation(R_ref: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The signed axis permutation ``D`` (det +1, one of 24) with
    ``R ≈ R_ref D``: the relabelling between two estimates of one box
    (uses :func:`egograph.frontend.boxes.canonicalize_box`)."""
    from egograph.frontend.boxes import canonicalize_box
    from egograph.types import OrientedBox

    R = np.asarray(R, dtype=np.float64)
    Rc = canonicalize_box(OrientedBox(np.zeros(3), R, np.ones(3)), np.asarray(R_ref)).rotation  # R Q ≈ R_ref
    return np.round(Rc.T @ R)  # Q^T, exactly a signed permutation
