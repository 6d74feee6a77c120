"""Re-identification of unmatched detections against the object map (issue 13).

A detection (or young track) that matched no live track may be an object the
map already holds, seen again after the camera estimate drifted.
:func:`hypotheses` tests every such *query* q against the landmarks l the
graph holds that are not matched in this frame, and groups the matches that
one rigid correction explains. Pure numpy/scipy: no graph, no tracker state.

**Gates**, per pair, vectorised over queries x landmarks:

1. position, a Mahalanobis gate
   ``d² = (p_q − p_l)ᵀ (Σ_q + Σ_l)⁻¹ (p_q − p_l) ≤ χ²₃(gate_prob)``, Σ_l the
   covariance of the landmark relative to its prediction from the current
   camera (joint marginal of camera and landmark: it holds the drift), Σ_q
   the observation's; ``gate_prob`` 0.99 → 11.34 (a true match is lost 1 %
   of the time);
2. extent: the sorted box sizes agree, ``min_k min(e_q,k, e_l,k) / max(·) ≥
   min_extent_ratio`` (0.5; sizes clamped below at ``extent_floor_m``, 5 cm,
   so that thin sides' noise does not decide): one view's box holds a
   fraction of the object, so the ratio is loose;
3. appearance: cosine similarity ``≥ min_similarity`` (0.6, the sparse
   tracker's ``merge_similarity``) when both have an embedding.

**Constellations.** All queries of a frame are placed with the same camera
estimate, so the true matches share ONE drift: ``p_l ≈ T p_q`` for one rigid
T. Each query keeps its ``max_candidates_per_query`` nearest candidates (d²).
A pair's residual after the correction has the covariance ``R Σ_q Rᵀ + ρ I``,
``ρ = s² + κ² (e_q² + e_l²)``: s = ``inlier_sigma_m`` the landmarks' accuracy
relative to each other (the common drift is gone), e the largest box sizes and
κ = ``centre_sigma_per_size`` (default 0: a box seen from one side has its
centre towards the seen surfaces, which the caller's Σ_q may already hold).

1. A rigid T preserves distances, so pairs a = (q, l), b = (q', l') can share a
   correction only when ``(|p_q − p_q'| − |p_l − p_l'|)² ≤ χ²₁(inlier_prob)
   (λmax(Σ_q) + λmax(Σ_q') + ρ_a + ρ_b)`` (a bound of the variance of the
   distance difference).
2. Hypothesise and verify (RANSAC-style, deterministic): each seed pair grows
   a greedy clique of that compatibility graph; T is fitted to it and verified
   on every candidate pair at once, inlier when ``r = T p_q − p_l`` has
   ``rᵀ (R Σ_q Rᵀ + ρ I)⁻¹ r ≤ χ²₃(inlier_prob)``; the inliers are assigned
   one-to-one (Hungarian: most matches, then lowest summed r-Mahalanobis) and
   T refitted, until the set is stable.

**Fit** of T, weights ``w = 1 / (tr Σ_q / 3 + ρ)``, a and b the centred query
and landmark points:

* ≥ ``full_rotation_min_pairs`` pairs off a line (√ of the 2nd eigenvalue of
  the weighted scatter of a ≥ ``min_spread_m``): Kabsch / Umeyama without
  scale, ``R = argmin Σ w |b − R a|²`` = ``V diag(1, 1, det(V Uᵀ)) Uᵀ`` from the
  SVD ``Σ w a bᵀ = U S Vᵀ``, ``t = p̄_l − R p̄_q``;
* else, given ``up_axis`` and a horizontal spread (RMS distance of a across
  up) ≥ ``min_spread_m / 2`` (two points ``min_spread_m`` apart): a yaw about
  up, ``θ = atan2(Σ w up·(a⊥ × b⊥), Σ w a⊥·b⊥)`` (⊥: the part across up);
* else a translation.

Its covariance (``Hypothesis.cov``, (ω, v) with ``T = T̂ Exp(ξ)``, GTSAM's
convention) is ``(Σ_k J_kᵀ W_k J_k + diag(σ_r⁻², 0))⁻¹``, ``J_k = R[−[p_q]x,
I]``, ``W_k = (R Σ_q Rᵀ + ρ I)⁻¹``, σ_r = ``rot_prior_sigma_rad`` bounding
the rotation a fit with few pairs cannot see.

**Support.** ``score = n + (1 − mean r-Mahalanobis / χ²₃(inlier_prob)) / 2``
(inliers first, then fit). A pair is *distinctive* when its query has no
look-alike: no second landmark passing the extent and appearance gates
within the wider gate ``χ²₃(lookalike_prob)`` (and, with
``lone_needs_appearance``, both have embeddings). The best hypothesis is
``supported`` when it has ≥ ``min_constellation`` pairs or only distinctive
ones, and beats every other such hypothesis it disagrees with by ≥
``rival_margin`` pairs; the others contradict it (one frame, one drift) and
are never supported. The returned hypotheses do not share queries or
landmarks, best first, each with its ``reason``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from egograph.backend.pcm import skew, check_covariances, grow_clique
from egograph.tracking.association import pack_embeddings, solve_gated_assignment


def _vec(x, n: int, what: str, label: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{label}: {what} must be a finite ({n},) vector, got shape {a.shape}")
    return a


def _emb(x, label: str) -> np.ndarray | None:
    if x is None:
        return None
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)) or not np.linalg.norm(a) > 0:
        raise ValueError(f"{label}: embedding must be a finite non-zero (D,) vector or None")
    return a


def _mat3(x, label: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (3, 3):
        raise ValueError(f"{label}: cov must be 3x3, got shape {a.shape}")
    return a


@dataclass(frozen=True)
class MapLandmark:
    """A landmark the graph holds that is not matched in this frame (world, current estimate)."""

    track_id: int
    position: np.ndarray  # (3,)
    cov: np.ndarray  # (3, 3): landmark − its prediction from the current camera (joint marginal)
    extent: np.ndarray  # (3,) box sizes, sorted descending
    embedding: np.ndarray | None  # (D,) unit-norm appearance, or None

    def __post_init__(self) -> None:
        label = f"landmark {self.track_id}"
        object.__setattr__(self, "position", _vec(self.position, 3, "position", label))
        object.__setattr__(self, "embedding", _emb(self.embedding, label))
        object.__setattr__(self, "cov", _mat3(self.cov, label))
        object.__setattr__(self, "extent", _vec(self.extent, 3, "extent", label))


@dataclass(frozen=True)
class Query:
    """A detection / young track that matched no live track this frame (world, current camera)."""

    index: int
    position: np.ndarray  # (3,)
    cov: np.ndarray  # (3, 3) its observation covariance in world
    extent: np.ndarray  # (3,)
    embedding: np.ndarray | None

    def __post_init__(self) -> None:
        label = f"query {self.index}"
        object.__setattr__(self, "position", _vec(self.position, 3, "position", label))
        object.__setattr__(self, "embedding", _emb(self.embedding, label))
        object.__setattr__(self, "cov", _mat3(self.cov, label))
        object.__setattr__(self, "extent", _vec(self.extent, 3, "extent", label))


@dataclass(frozen=True)
class ReidParams:
    """Named gates (module docstring for each)."""

    gate_prob: float = 0.99  # position gate chi2_3 quantile: 11.34
    lookalike_prob: float = 0.9999  # wider gate where look-alikes are looked for: 21.1
    min_similarity: float = 0.6  # cosine, when both have an embedding
    min_extent_ratio: float = 0.5  # per sorted axis, smaller / larger
    extent_floor_m: float = 0.05
    inlier_sigma_m: float = 0.05  # landmarks' accuracy relative to each other, after the correction
    centre_sigma_per_size: float = 0.0  # σ of a box centre per metre of its largest size (partial views)
    inlier_prob: float = 0.99  # chi2_3 (residual) and chi2_1 (distance) quantile for constellation inliers
    min_constellation: int = 3  # pairs under one correction that make look-alike matches evidence
    rival_margin: int = 1  # the best must have this many more pairs than a contradicting rival
    lone_needs_appearance: bool = True  # a match without embeddings on both sides is never distinctive
    up_axis: tuple[float, float, float] | None = None  # gravity up in world; None: 2-pair fits are translations
    gravity_aligned: bool = False  # with up_axis: corrections are yaw about it + translation only (4-DoF, VIO)
    min_spread_m: float = 0.1  # query points' spread needed to fit a rotation (full, or yaw)
    full_rotation_min_pairs: int = 3
    rot_prior_sigma_rad: float = 0.2  # bounds the rotation a few-pair fit cannot see (cov only)
    max_candidates_per_query: int = 8  # the nearest (d²) landmarks through the gates, per query
    max_seeds: int = 128
    refine_iterations: int = 4

    def __post_init__(self) -> None:
        for name in ("gate_prob", "lookalike_prob", "inlier_prob"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"ReidParams.{name} must be in (0, 1), got {getattr(self, name)!r}")
        for name in ("inlier_sigma_m", "rot_prior_sigma_rad", "extent_floor_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"ReidParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.centre_sigma_per_size >= 0.0:
            raise ValueError(f"ReidParams.centre_sigma_per_size must be >= 0, got {self.centre_sigma_per_size!r}")
        for name in ("min_constellation", "max_candidates_per_query", "max_seeds", "refine_iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"ReidParams.{name} must be >= 1, got {getattr(self, name)!r}")
        if self.up_axis is not None and not np.linalg.norm(np.asarray(self.up_axis, dtype=float)) > 0:
            raise ValueError(f"ReidParams.up_axis must be a non-zero vector or None, got {self.up_axis!r}")

    @cached_property
    def gate_chi2(self) -> float:
        return float(chi2.ppf(self.gate_prob, 3))

    @cached_property
    def lookalike_chi2(self) -> float:
        return float(chi2.ppf(self.lookalike_prob, 3))

    @cached_property
    def inlier_chi2(self) -> float:
        return float(chi2.ppf(self.inlier_prob, 3))

    @cached_property
    def distance_chi2(self) -> float:
        return float(chi2.ppf(self.inlier_prob, 1))


@dataclass(frozen=True)
class Hypothesis:
    """One consistent group of query -> landmark matches with one rigid correction."""

    pairs: tuple[tuple[int, int], ...]  # (query index, track_id)
    correction: np.ndarray  # 4x4 T, landmark_world ≈ T @ query_world
    residual_m: float  # RMS of |T p_q − p_l|
    score: float
    supported: bool  # False: e.g. a single look-alike with no constellation support
    cov: np.ndarray | None = None  # 6x6 of the correction, (ω, v), T = T̂ Exp(ξ)
    reason: str = ""


@dataclass
class _Data:
    Pq: np.ndarray
    Sq: np.ndarray
    Pl: np.ndarray
    qa: np.ndarray  # candidate pairs: query row, landmark row
    la: np.ndarray
    look: np.ndarray  # (pairs,) the query's look-alike count (compatible landmarks in the wide gate)
    distinct: np.ndarray  # (pairs,) bool
    W: np.ndarray  # (pairs, 3, 3): (Σ_q + ρ I)⁻¹
    iso: np.ndarray  # (pairs,) ρ = s² + κ² (e_q² + e_l²): the isotropic part of a pair's residual


def gate_matrix(queries: Sequence[Query], landmarks: Sequence[MapLandmark], params: ReidParams
                ) -> tuple[np.ndarray, np.ndarray]:
    """(Q, L) bool: extent and appearance gates passed, and (Q, L) position d², both
    evaluated only where the cheap bound ``|Δ|² ≤ χ²(lookalike_prob) (λmax(Σ_q) + λmax(Σ_l))``
    (necessary for the wide gate) holds; elsewhere False and inf."""
    Pq = np.stack([q.position for q in queries])
    Pl = np.stack([m.position for m in landmarks])
    Sq = check_covariances(np.stack([q.cov for q in queries]), [f"query {q.index}" for q in queries])
    Sl = check_covariances(np.stack([m.cov for m in landmarks]), [f"landmark {m.track_id}" for m in landmarks],
                           positive=False)
    Eq, hq = pack_embeddings([q.embedding for q in queries])
    El, hl = pack_embeddings([m.embedding for m in landmarks])
    if hq.any() and hl.any() and Eq.shape[1] != El.shape[1]:
        raise ValueError(f"query embeddings have {Eq.shape[1]} values, landmark embeddings {El.shape[1]}")
    e2 = np.maximum(np.sum(Pq**2, 1)[:, None] + np.sum(Pl**2, 1)[None] - 2.0 * Pq @ Pl.T, 0.0)
    bound = params.lookalike_chi2 * (np.linalg.eigvalsh(Sq)[:, -1][:, None] + np.linalg.eigvalsh(Sl)[:, -1][None])
    qi, li = np.nonzero(e2 <= bound * (1 + 1e-9) + 1e-12)
    eq = -np.sort(-np.maximum(np.stack([q.extent for q in queries]), params.extent_floor_m), axis=1)[qi]
    el = -np.sort(-np.maximum(np.stack([m.extent for m in landmarks]), params.extent_floor_m), axis=1)[li]
    good = np.min(np.minimum(eq, el) / np.maximum(eq, el), axis=1) >= params.min_extent_ratio
    both = hq[qi] & hl[li]
    if both.any():
        a, b = Eq[qi[both]], El[li[both]]
        sim = np.sum(a * b, axis=1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        good[both] &= sim >= params.min_similarity
    qi, li = qi[good], li[good]
    ok = np.zeros(e2.shape, dtype=bool)
    ok[qi, li] = True
    d2 = np.full(e2.shape, np.inf)
    if qi.size:
        d = Pl[li] - Pq[qi]
        d2[qi, li] = np.einsum("ni,ni->n", d, np.linalg.solve(Sq[qi] + Sl[li], d[..., None])[..., 0])
    return ok, d2


def fit_correction(Pq: np.ndarray, Pl: np.ndarray, w: np.ndarray, params: ReidParams) -> np.ndarray:
    """4x4 T minimising Σ w |T p_q − p_l|² (module docstring: full rotation, yaw, or translation)."""
    w = w / w.sum()
    cq, cl = w @ Pq, w @ Pl
    a, b = Pq - cq, Pl - cl
    R = np.eye(3)
    scatter = np.linalg.eigvalsh((a * w[:, None]).T @ a)
    full = not (params.gravity_aligned and params.up_axis is not None)  # VIO: roll and pitch do not drift
    if full and len(w) >= params.full_rotation_min_pairs and np.sqrt(max(scatter[1], 0.0)) >= params.min_spread_m:
        U, _, Vt = np.linalg.svd((a * w[:, None]).T @ b)  # H = Σ w a bᵀ = U S Vᵀ
        R = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    elif params.up_axis is not None and len(w) >= 2:
        up = np.asarray(params.up_axis, dtype=np.float64)
        up = up / np.linalg.norm(up)
        ah, bh = a - np.outer(a @ up, up), b - np.outer(b @ up, up)
        if np.sqrt(w @ np.sum(ah**2, axis=1)) >= params.min_spread_m / 2:
            th = np.arctan2(w @ (np.cross(ah, bh) @ up), w @ np.sum(ah * bh, axis=1))
            R = Rotation.from_rotvec(th * up).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cl - R @ cq
    return T


def _residual_d2(T: np.ndarray, data: _Data) -> np.ndarray:
    """``rᵀ (R Σ_q Rᵀ + ρ I)⁻¹ r`` for every pair, ``r = T p_q − p_l``; as ``R Σ Rᵀ + ρ I =
    R (Σ + ρ I) Rᵀ``, that is ``uᵀ W u`` with ``u = Rᵀ r = p_q − Rᵀ (p_l − t)``."""
    R = T[:3, :3]
    u = data.Pq[data.qa] - (data.Pl[data.la] - T[:3, 3]) @ R
    return np.einsum("ni,nij,nj->n", u, data.W, u)


def correction_cov(Pq: np.ndarray, W: np.ndarray, params: ReidParams) -> np.ndarray:
    """6x6 covariance of the fitted correction (module docstring), (ω, v), from the query
    points ``Pq`` (n, 3) and ``W = (Σ_q + ρ I)⁻¹`` (n, 3, 3): with ``J_k = R B_k``,
    ``B_k = [−[p_q]x, I]``, ``J_kᵀ (R (Σ_q + ρ I) Rᵀ)⁻¹ J_k = B_kᵀ W_k B_k`` (R cancels)."""
    B = np.concatenate([-skew(Pq), np.broadcast_to(np.eye(3), (len(Pq), 3, 3))], axis=2)
    info = np.einsum("nki,nkl,nlj->ij", B, W, B)
    info[:3, :3] += np.eye(3) / params.rot_prior_sigma_rad**2
    cov = np.linalg.inv(info)
    return 0.5 * (cov + cov.T)


def _refine(T: np.ndarray, data: _Data, n_q: int, n_l: int, params: ReidParams):
    """Inliers of T, assigned one-to-one, T refitted, until stable: (pair indices, T, r-d²) or None."""
    prev = None
    for _ in range(params.refine_iterations):
        r2 = _residual_d2(T, data)
        inl = np.flatnonzero(r2 <= params.inlier_chi2)
        if inl.size == 0:
            return None
        m, _ = solve_gated_assignment(np.stack([data.qa[inl], data.la[inl]], axis=1), r2[inl], n_q, n_l)
        pos = {(int(a), int(b)): int(k) for a, b, k in zip(data.qa[inl], data.la[inl], inl)}
        sel = np.sort([pos[(int(a), int(b))] for a, b in m])
        if prev is not None and np.array_equal(sel, prev):
            break
        prev = sel
        w = 1.0 / (np.trace(data.Sq[data.qa[sel]], axis1=1, axis2=2) / 3 + data.iso[sel])
        T = fit_correction(data.Pq[data.qa[sel]], data.Pl[data.la[sel]], w, params)
    r2 = _residual_d2(T, data)
    if np.any(r2[prev] > params.inlier_chi2):
        return None
    return prev, T, r2[prev]


def hypotheses(queries: Sequence[Query], landmarks: Sequence[MapLandmark], params: ReidParams
               ) -> list[Hypothesis]:
    """Query -> landmark match hypotheses, each with one rigid correction (module docstring).

    Raises ValueError naming the query / landmark with a bad position, extent or covariance."""
    if not queries or not landmarks:
        return []
    for what, ids in (("query index", [q.index for q in queries]),
                      ("landmark track_id", [m.track_id for m in landmarks])):
        if len(set(ids)) != len(ids):
            raise ValueError(f"each {what} must be unique, got {sorted(ids)}")
    ok, d2 = gate_matrix(queries, landmarks, params)
    look = np.sum(ok & (d2 <= params.lookalike_chi2), axis=1)
    gated = np.where(ok & (d2 <= params.gate_chi2), d2, np.inf)
    k = min(params.max_candidates_per_query, gated.shape[1])
    best = np.argsort(gated, axis=1, kind="stable")[:, :k]  # each query's k nearest candidates
    rows = np.repeat(np.arange(len(queries)), k)
    keep = np.isfinite(gated[rows, best.ravel()])
    qa, la = rows[keep], best.ravel()[keep]
    if qa.size == 0:
        return []
    has_q = np.array([q.embedding is not None for q in queries])
    has_l = np.array([m.embedding is not None for m in landmarks])
    distinct = look[qa] <= 1
    if params.lone_needs_appearance:
        distinct &= has_q[qa] & has_l[la]
    Sq = np.stack([q.cov for q in queries]).astype(float)
    size_q = np.array([np.max(q.extent) for q in queries])
    size_l = np.array([np.max(m.extent) for m in landmarks])
    iso = params.inlier_sigma_m**2 + params.centre_sigma_per_size**2 * (size_q[qa] ** 2 + size_l[la] ** 2)
    data = _Data(np.stack([q.position for q in queries]), Sq, np.stack([m.position for m in landmarks]),
                 qa, la, look[qa], distinct, np.linalg.inv(Sq[qa] + iso[:, None, None] * np.eye(3)), iso)
    # pair compatibility: a rigid correction preserves distances (uᵀ Σ u bounded by λmax: a loose
    # test, the verification below is exact)
    Xq, Xl, Sa = data.Pq[qa], data.Pl[la], data.Sq[qa]
    nq = np.sqrt(np.maximum(np.sum(Xq**2, 1)[:, None] + np.sum(Xq**2, 1)[None] - 2 * Xq @ Xq.T, 0.0))
    nl = np.sqrt(np.maximum(np.sum(Xl**2, 1)[:, None] + np.sum(Xl**2, 1)[None] - 2 * Xl @ Xl.T, 0.0))
    lam = np.linalg.eigvalsh(Sa)[:, -1]
    A = ((qa[:, None] != qa[None]) & (la[:, None] != la[None])
         & ((nq - nl) ** 2 <= params.distance_chi2 * (lam[:, None] + lam[None] + iso[:, None] + iso[None])))
    # hypothesise from seeds (best connected first), verify on all pairs
    order = np.lexsort((d2[qa, la], -A.sum(axis=1)))
    found: dict[tuple[int, ...], tuple] = {}
    covered = np.zeros(len(qa), dtype=bool)
    explained = np.zeros(len(queries), dtype=bool)
    for seed in order[: params.max_seeds]:
        if covered[seed]:
            continue
        covered[seed] = True
        g = grow_clique(A, int(seed))
        groups = [g, g[:1]]  # the seed's clique, and the seed alone if its clique left it out
        if explained[qa[seed]]:  # an alternative for an explained query: only what can be a rival
            if np.mean(covered[g]) >= 0.5 or (len(g) < params.min_constellation and not np.all(distinct[g])):
                groups = groups[1:]  # its clique would refine into a found hypothesis, or never count
            if not distinct[seed]:
                groups = groups[:-1]
        for group in groups:
            w = 1.0 / (np.trace(Sa[group], axis1=1, axis2=2) / 3 + iso[group])
            T = fit_correction(data.Pq[qa[group]], data.Pl[la[group]], w, params)
            out = _refine(T, data, len(queries), len(landmarks), params)
            if out is not None:
                covered[out[0]] = True
                explained[qa[out[0]]] = True
                found.setdefault(tuple(int(k) for k in out[0]), out)
            if out is not None and seed in out[0]:
                break
    return _select(list(found.values()), data, queries, landmarks, params)


def _select(cands: list, data: _Data, queries, landmarks, params: ReidParams) -> list[Hypothesis]:
    """Rank, drop hypotheses that agree with a better one, judge support, keep non-overlapping ones."""
    chi_in = params.inlier_chi2
    cands.sort(key=lambda c: -(len(c[0]) + 0.5 * (1 - float(np.mean(c[2])) / chi_in)))
    kept: list = []
    for c in cands:  # same correction as a better one (its pairs are mostly that one's inliers): redundant
        if not any(np.mean(_residual_d2(k[1], data)[c[0]] <= chi_in) >= 0.5 for k in kept):
            kept.append(c)
    own = [len(c[0]) >= params.min_constellation or bool(np.all(data.distinct[c[0]])) for c in kept]
    out: list[Hypothesis] = []
    used_q: set[int] = set()
    used_l: set[int] = set()
    for rank, (c, own_ok) in enumerate(zip(kept, own)):
        sel, T, r2 = c
        qs, ls = data.qa[sel], data.la[sel]
        if used_q & set(qs.tolist()) or used_l & set(ls.tolist()):
            continue
        used_q |= set(qs.tolist())
        used_l |= set(ls.tolist())
        n = len(sel)
        rivals = [len(k[0]) for k, o in zip(kept[1:], own[1:]) if o]
        if rank > 0:
            ok, why = False, f"contradicts a stronger hypothesis ({len(kept[0][0])} pairs): one frame has one drift"
        elif not own_ok:
            amb = [f"query {queries[q].index}: " + (f"{int(data.look[k])} look-alike landmarks in the gate"
                                                     if data.look[k] > 1 else "no appearance on both sides")
                   for q, k in zip(qs, sel) if not data.distinct[k]]
            ok, why = False, (f"{n} pair(s) < min_constellation {params.min_constellation}, not distinctive: "
                              + ", ".join(amb))
        elif rivals and n < max(rivals) + params.rival_margin:
            ok, why = False, f"ambiguous: a contradicting hypothesis has {max(rivals)} pairs against {n}"
        else:
            ok, why = True, f"{n} pair(s) under one correction"
        res = data.Pq[qs] @ T[:3, :3].T + T[:3, 3] - data.Pl[ls]
        order = np.argsort([queries[q].index for q in qs])  # pairs sorted by query index
        out.append(Hypothesis(
            pairs=tuple((int(queries[qs[k]].index), int(landmarks[ls[k]].track_id)) for k in order),
            correction=T, residual_m=float(np.sqrt(np.mean(np.sum(res**2, axis=1)))),
            score=float(n + 0.5 * (1 - np.mean(r2) / chi_in)), supported=ok,
            cov=correction_cov(data.Pq[qs], data.W[sel], params), reason=why))
    return out
