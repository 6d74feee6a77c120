"""Pairwise consistency maximisation (PCM) over object-level loop closures.

A loop closure here is a rigid *correction* ``C`` (4x4) that maps the drifted
world of the frame it was found in onto the map (``landmark ≈ C query``, see
:mod:`egograph.backend.reid`), with the 6x6 covariance of ``C`` in its tangent
space: ``C = Ĉ Exp(δ)``, ``δ = (ω, v) ~ N(0, Σ)``, rotation first (GTSAM's
``Pose3`` convention, the order of its marginals).

Two closures i, j found at frames ``f_i``, ``f_j`` are **pairwise consistent**
when they describe the same drift up to what the odometry can add between
their frames (the idea of Mangelson et al., ICRA 2018, as used in
Kimera-RPGO's PCM)::

    D_ij = C_i⁻¹ C_j,   ξ_ij = Log(D_ij)                      (SE(3) log map)
    Σ_ij = Ad(D_ij⁻¹) Σ_i Ad(D_ij⁻¹)ᵀ + Σ_j + |f_i − f_j| Ad(P) diag(σ²) Ad(P)ᵀ
    χ²_ij = ξ_ijᵀ Σ_ij⁻¹ ξ_ij  ≤  chi2_threshold

``Ad`` the SE(3) adjoint (``[[R, 0], [[t]x R, R]]`` in (ω, v) order), from
``Exp(−δ_i) D̂ = D̂ Exp(−Ad(D̂⁻¹) δ_i)``; σ (6,) the odometry's random-walk
sigmas per frame (the drift between the two frames is a right increment of
the correction, ``C_j = C_i Exp(η)``, ``η ~ N(0, |f_i − f_j| diag(σ²))``,
expressed about the pivot ``P`` = translation to the mean of the two
closures' ``pivot`` points, e.g. the camera positions: a yaw drift turns the
world about the camera, not about the world origin; no pivot = the origin).
Far-apart closures are therefore more tolerant of each other. A natural
threshold is the 6-dof χ² quantile, :data:`PCM_CHI2_99` =
``chi2.ppf(0.99, 6)`` = 16.81: a consistent pair fails it 1 % of the time.

The accepted set is the **maximum clique** of the consistency graph (every
accepted pair is consistent), exact up to ``exact_limit`` closures (a
maximum-weight clique by branch and bound with a colouring bound, node weights
= a large constant + the node's degree, so that among cliques of equal size
the one whose members agree with more closures wins), above that the largest
greedy clique grown from the best-connected seeds. A clique of one closure among several is no evidence: then
nothing is accepted. Every rejected closure gets a reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

PCM_CHI2_99 = float(chi2.ppf(0.99, 6))  # 16.81: a consistent pair of closures fails it 1 % of the time


def check_covariances(S: np.ndarray, labels: Sequence[str], positive: bool = True) -> np.ndarray:
    """``S`` (N, k, k) as float, or ValueError naming the first bad one (``labels[i]``):
    not finite, not symmetric, or not positive definite (``positive``; else semi-definite)."""
    S = np.asarray(S, dtype=np.float64)
    if S.size == 0:
        return S
    scale = np.maximum(1.0, np.max(np.abs(S), axis=(1, 2)))
    bad = ~np.all(np.isfinite(S), axis=(1, 2))
    if np.any(bad):
        raise ValueError(f"{labels[int(np.argmax(bad))]}: covariance is not finite")
    asym = np.max(np.abs(S - np.swapaxes(S, 1, 2)), axis=(1, 2)) > 1e-9 * scale
    if np.any(asym):
        raise ValueError(f"{labels[int(np.argmax(asym))]}: covariance is not symmetric")
    low = np.linalg.eigvalsh(S)[:, 0]
    bad = low <= 1e-15 * scale if positive else low < -1e-9 * scale
    if np.any(bad):
        k = int(np.argmax(bad))
        kind = "positive definite" if positive else "positive semi-definite"
        raise ValueError(f"{labels[k]}: degenerate covariance (smallest eigenvalue {low[k]:.3g}), "
                         f"it must be {kind}")
    return S


def check_rigid(T: np.ndarray, label: str) -> np.ndarray:
    """A 4x4 rigid transform as float, or ValueError naming ``label``."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{label}: correction must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if (np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0
            or np.max(np.abs(T[3] - [0, 0, 0, 1])) > 1e-9):
        raise ValueError(f"{label}: correction is not a rigid transform")
    return T


@dataclass(frozen=True)
class Closure:
    """A loop-closure hypothesis as PCM sees it: ``correction`` maps the drifted
    world of ``frame`` onto the map, ``cov`` (6x6, (ω, v)) its tangent-space
    covariance; ``pivot`` (3,) optional: where the odometry drift at ``frame``
    turns the world (the camera position), None = the world origin."""

    id: int
    frame: int
    correction: np.ndarray
    cov: np.ndarray
    pivot: np.ndarray | None = None

    def __post_init__(self) -> None:
        label = f"closure {self.id}"
        object.__setattr__(self, "correction", check_rigid(self.correction, label))
        cov = np.asarray(self.cov, dtype=np.float64)
        if cov.shape != (6, 6):
            raise ValueError(f"{label}: cov must be 6x6, got shape {cov.shape}")
        object.__setattr__(self, "cov", check_covariances(cov[None], [label])[0])
        if self.pivot is not None:
            p = np.asarray(self.pivot, dtype=np.float64)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise ValueError(f"{label}: pivot must be a finite (3,) point")
            object.__setattr__(self, "pivot", p)


def skew(v: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 3, 3) cross-product matrices."""
    W = np.zeros(v.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2], W[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return W - np.swapaxes(W, -1, -2)


def se3_log(T: np.ndarray) -> np.ndarray:
    """SE(3) log map of (N, 4, 4) transforms: (N, 6) = (ω, v), GTSAM's ``Pose3.Logmap``:
    ω = the rotation vector, v = V(ω)⁻¹ t with
    V⁻¹ = I − W/2 + (1/θ²)(1 − θ sin θ / (2 (1 − cos θ))) W², W = [ω]x, θ = |ω|."""
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    w = Rotation.from_matrix(T[:, :3, :3]).as_rotvec()
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0 + th**2 / 720.0,
                 (1.0 - ths * np.sin(ths) / (2.0 * (1.0 - np.cos(ths)))) / ths**2)
    W = skew(w)
    Vinv = np.eye(3) - 0.5 * W + c[:, None, None] * (W @ W)
    return np.concatenate([w, np.einsum("nij,nj->ni", Vinv, T[:, :3, 3])], axis=1)


def adjoint(T: np.ndarray) -> np.ndarray:
    """(N, 4, 4) -> (N, 6, 6) adjoint maps in (ω, v) order: ``[[R, 0], [[t]x R, R]]``
    (``Exp(Ad_T ξ) = T Exp(ξ) T⁻¹``)."""
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    R, t = T[:, :3, :3], T[:, :3, 3]
    A = np.zeros((len(T), 6, 6))
    A[:, :3, :3] = R
    A[:, 3:, 3:] = R
    A[:, 3:, :3] = skew(t) @ R
    return A


def _inverse(T: np.ndarray) -> np.ndarray:
    Ti = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Ti[..., :3, :3] = Rt
    Ti[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    Ti[..., 3, 3] = 1.0
    return Ti


def _check_sigma(odometry_sigma_per_frame: np.ndarray) -> np.ndarray:
    sigma = np.asarray(odometry_sigma_per_frame, dtype=np.float64)
    if sigma.shape != (6,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
        raise ValueError(f"odometry_sigma_per_frame must be 6 finite sigmas >= 0 (ω, v), got {sigma!r}")
    return sigma


def _chi2_pairs(closures: Sequence[Closure], sigma: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """χ²_ij (module docstring) for the index pairs (i, j), vectorised; each pair is taken
    earlier closure (frame, then id) first, so that the value does not depend on the order."""
    if len(i) == 0:
        return np.zeros(0)
    C = np.stack([c.correction for c in closures])
    S = np.stack([c.cov for c in closures])
    F = np.array([c.frame for c in closures], dtype=np.float64)
    ids = np.array([c.id for c in closures])
    piv = np.stack([np.zeros(3) if c.pivot is None else c.pivot for c in closures])
    swap = (F[i] > F[j]) | ((F[i] == F[j]) & (ids[i] > ids[j]))
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    D = _inverse(C[i]) @ C[j]
    xi = se3_log(D)
    A = adjoint(_inverse(D))
    P = np.tile(np.eye(4), (len(i), 1, 1))
    P[:, :3, 3] = 0.5 * (piv[i] + piv[j])
    AP = adjoint(P)
    odo = np.abs(F[i] - F[j])[:, None, None] * (AP * sigma**2) @ np.swapaxes(AP, 1, 2)
    cov = A @ S[i] @ np.swapaxes(A, 1, 2) + S[j] + odo
    return np.einsum("ni,ni->n", xi, np.linalg.solve(cov, xi[..., None])[..., 0])


def pairwise_chi2(closures: Sequence[Closure], odometry_sigma_per_frame: np.ndarray,
                  known: np.ndarray | None = None) -> np.ndarray:
    """(N, N) symmetric matrix of the PCM statistic χ²_ij (module docstring), 0 on the diagonal.
    ``known`` (K, K): the matrix of the first K closures from an earlier call; only
    pairs with a later closure are computed."""
    sigma = _check_sigma(odometry_sigma_per_frame)
    n = len(closures)
    M = np.zeros((n, n))
    k0 = 0 if known is None else len(known)
    if known is not None:
        if k0 > n or np.shape(known) != (k0, k0):
            raise ValueError(f"known must be a square matrix of at most {n} closures, got shape {np.shape(known)}")
        M[:k0, :k0] = known
    i, j = np.triu_indices(n, 1)
    i, j = i[j >= k0], j[j >= k0]
    M[i, j] = M[j, i] = _chi2_pairs(closures, sigma, i, j)
    return M


class Chi2Cache:
    """χ²_ij by closure id pair, for a caller that runs :func:`consistent_set` again and
    again over a changing set: each pair is computed once (closures are immutable, so
    an id stands for one closure; :meth:`forget` the ids that are gone)."""

    def __init__(self, odometry_sigma_per_frame: np.ndarray) -> None:
        self.sigma = _check_sigma(odometry_sigma_per_frame)
        self._chi2: dict[tuple[int, int], float] = {}

    def matrix(self, closures: Sequence[Closure]) -> np.ndarray:
        """The :func:`pairwise_chi2` matrix of ``closures``, computing only pairs not seen before."""
        n = len(closures)
        ids = [int(c.id) for c in closures]
        i, j = np.triu_indices(n, 1)
        keys = [(min(ids[a], ids[b]), max(ids[a], ids[b])) for a, b in zip(i.tolist(), j.tolist())]
        todo = np.array([k not in self._chi2 for k in keys], dtype=bool)
        if todo.any():
            new = _chi2_pairs(closures, self.sigma, i[todo], j[todo])
            self._chi2.update(zip((k for k, t in zip(keys, todo) if t), new.tolist()))
        M = np.zeros((n, n))
        M[i, j] = M[j, i] = [self._chi2[k] for k in keys]
        return M

    def forget(self, ids) -> None:
        """Drop every pair with one of ``ids``."""
        gone = {int(k) for k in ids}
        self._chi2 = {k: v for k, v in self._chi2.items() if k[0] not in gone and k[1] not in gone}


def grow_clique(A: np.ndarray, seed: int) -> np.ndarray:
    """A maximal clique of the boolean adjacency ``A`` grown greedily from ``seed``: add
    the candidate with most neighbours among the candidates (counts kept up to date, O(n²))."""
    mask = A[seed].copy()
    counts = A[:, mask].sum(axis=1)
    members = [int(seed)]
    while mask.any():
        cand = np.flatnonzero(mask)
        k = int(cand[np.argmax(counts[cand])])
        members.append(k)
        keep = mask & A[k]
        counts -= A[:, mask & ~keep].sum(axis=1)
        mask = keep
    return np.asarray(members)


def _greedy_clique(A: np.ndarray, seeds: int = 16) -> list[int]:
    """The largest of the greedy cliques grown from the ``seeds`` best-connected nodes."""
    order = np.argsort(-A.sum(axis=1), kind="stable")[:seeds]
    return max((grow_clique(A, int(s)).tolist() for s in order), key=len)


def _exact_clique(A: np.ndarray, w: Sequence[int]) -> list[int]:
    """Maximum-weight clique of ``A`` by branch and bound on bitsets: the candidates are
    coloured greedily (no two neighbours share a colour, so a clique takes at most one
    node per colour) and a branch is cut when the clique's weight plus the colours'
    largest weights cannot beat the best found."""
    n = len(A)
    order = np.argsort(-A.sum(axis=1), kind="stable")  # bit b = node order[b]: best connected first
    nbr = [sum(1 << int(b) for b in np.flatnonzero(A[order[a]][order])) for a in range(n)]
    wt = [int(w[order[a]]) for a in range(n)]
    best = [0, 0]  # bits, weight

    def coloured(P: int) -> list[tuple[int, int]]:
        """The nodes of P by colour class, each with the summed top weights up to its class."""
        out, total = [], 0
        while P:
            Q, top, cls = P, 0, []
            while Q:
                v = (Q & -Q).bit_length() - 1
                Q &= ~nbr[v] & ~(1 << v)
                P &= ~(1 << v)
                top = max(top, wt[v])
                cls.append(v)
            total += top
            out.extend((v, total) for v in cls)
        return out

    def expand(C: int, Cw: int, P: int) -> None:
        for v, bound in reversed(coloured(P)):
            if Cw + bound <= best[1]:
                return
            sub = P & nbr[v]
            if sub:
                expand(C | (1 << v), Cw + wt[v], sub)
            elif Cw + wt[v] > best[1]:
                best[0], best[1] = C | (1 << v), Cw + wt[v]
            P &= ~(1 << v)

    expand(0, 0, (1 << n) - 1)
    return sorted(int(order[b]) for b in range(n) if best[0] >> b & 1)


def max_clique(A: np.ndarray, exact_limit: int = 60) -> list[int]:
    """Indices of a maximum clique of the boolean adjacency ``A`` (exact up to
    ``exact_limit`` nodes, greedy above); ties go to the clique of higher summed degree."""
    n = len(A)
    if n == 0:
        return []
    if n > exact_limit:
        return sorted(_greedy_clique(A))
    deg = A.sum(axis=1)
    return _exact_clique(A, [n * n + 1 + int(d) for d in deg])


def consistent_set(
    closures: Sequence[Closure],
    odometry_sigma_per_frame: np.ndarray,
    chi2_threshold: float,
    exact_limit: int = 60,
    chi2_matrix: np.ndarray | None = None,
) -> tuple[list[int], dict[int, str]]:
    """PCM: the ids of the largest set of mutually consistent closures, and a
    reason for each rejected id (module docstring for the test).

    ``chi2_threshold``: e.g. :data:`PCM_CHI2_99`. ``chi2_matrix``: the
    :func:`pairwise_chi2` of these closures, when the caller keeps it (an
    incremental caller extends it with ``known=``, or asks a :class:`Chi2Cache`). Raises ValueError on
    repeated ids, bad sigmas or a bad threshold (degenerate covariances and
    non-rigid corrections already fail when the :class:`Closure` is built)."""
    ids = [int(c.id) for c in closures]
    if len(set(ids)) != len(ids):
        raise ValueError(f"closure ids must be unique, got {ids}")
    thr = float(chi2_threshold)
    if not np.isfinite(thr) or thr <= 0:
        raise ValueError(f"chi2_threshold must be > 0, got {chi2_threshold!r}")
    n = len(closures)
    _check_sigma(odometry_sigma_per_frame)
    M = pairwise_chi2(closures, odometry_sigma_per_frame) if chi2_matrix is None else np.asarray(chi2_matrix, float)
    if M.shape != (n, n):
        raise ValueError(f"chi2_matrix must be {n}x{n}, got shape {M.shape}")
    if n == 0:
        return [], {}
    A = M <= thr
    np.fill_diagonal(A, False)
    clique = max_clique(A, exact_limit) if n > 1 else [0]
    if n > 1 and len(clique) < 2:
        clique = []
    inside = np.zeros(n, dtype=bool)
    inside[clique] = True
    rejected: dict[int, str] = {}
    for k in np.flatnonzero(~inside):
        others = np.delete(M[k], k)
        if not A[k].any():
            rejected[ids[k]] = (f"alone: no consistent partner among {n - 1} closures "
                                f"(min chi2 {others.min():.1f} > {thr:.1f})")
            continue
        bad = np.flatnonzero(inside & ~A[k])  # not empty: the clique is maximal
        worst = bad[np.argmax(M[k, bad])]
        rejected[ids[k]] = (f"inconsistent with {bad.size} of {len(clique)} accepted closures: "
                            f"max chi2 {M[k, worst]:.1f} > {thr:.1f} (closure {ids[worst]})")
    return [ids[k] for k in clique], rejected
