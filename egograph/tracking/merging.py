"""Track merging (Sec. 3.1.4, Eq. 6).

Tracks i, j are merged when their occupied voxels V(P) overlap:

    (|V(P_i)| + |V(P_j)| - |V(P_i u P_j)|) / (|V(P_i)| + |V(P_j)|) > tau.

Since voxel occupancy of a union is the union of occupancies, the numerator is
``|V(P_i) n V(P_j)|``, so the ratio lies in [0, 1/2] (1/2 for identical voxel
sets). Candidate pairs come from a voxel -> tracks map: the voxel keys of the
tracks in play are hashed together (``np.unique``) into a sparse track x voxel
incidence matrix A, and ``A A^T`` holds exactly the shared-voxel counts of the
pairs that share at least one voxel; pairs sharing none are never visited.

Only tracks whose points changed this frame ("dirty") can create a new merge,
so each merging step looks at the dirty tracks and the tracks near them (a
``cKDTree`` over the point-cloud centroids), never at all pairs.

Choice (documented in ``docs/tracking.md``): two tracks that were ever seen in
the same frame as separate detections are distinct objects and never merge,
even when their voxels overlap (e.g. a cup standing in a bowl, a book on a
shelf board). The kept track is the older one (the smaller id).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from egograph.observations import Merge
from egograph.tracking.track import Track


def merge_ratio(n_i: np.ndarray | int, n_j: np.ndarray | int, n_union: np.ndarray | int) -> np.ndarray:
    """Eq. 6's left side: ``(|V(P_i)| + |V(P_j)| - |V(P_i u P_j)|) / (|V(P_i)| + |V(P_j)|)`` (0 for empty sets)."""
    n_i, n_j, n_union = (np.asarray(x, dtype=np.float64) for x in (n_i, n_j, n_union))
    den = n_i + n_j
    return np.where(den > 0, (den - n_union) / np.where(den > 0, den, 1.0), 0.0)


def shared_voxel_counts(voxel_sets: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For sets of unique voxel keys, the pairs (i < j) that share voxels, their
    shared counts ``|V_i n V_j|`` and the set sizes ``|V_i|``.

    Returns (pairs (M, 2), intersections (M,), sizes (N,)).
    """
    sizes = np.array([len(v) for v in voxel_sets], dtype=np.int64)
    if len(voxel_sets) < 2 or sizes.sum() == 0:
        return np.zeros((0, 2), dtype=np.intp), np.zeros(0, dtype=np.int64), sizes
    keys = np.concatenate(voxel_sets)
    owner = np.repeat(np.arange(len(voxel_sets)), sizes)
    _, col = np.unique(keys, return_inverse=True)  # the voxel -> column hash
    A = sp.csr_matrix((np.ones(len(keys), dtype=np.int64), (owner, col)), shape=(len(voxel_sets), col.max() + 1))
    C = sp.triu(A @ A.T, k=1).tocoo()
    order = np.lexsort((C.col, C.row))
    pairs = np.stack([C.row[order], C.col[order]], axis=1).astype(np.intp)
    return pairs, C.data[order].astype(np.int64), sizes


def merge_candidates(
    voxel_sets: Sequence[np.ndarray], tau: float, involve: np.ndarray | None = None
) -> list[tuple[int, int, float]]:
    """Pairs (i, j, ratio) over Eq. 6's threshold ``tau``, highest ratio first
    (ties by index). ``involve`` (N,) bool: keep only pairs with at least one
    flagged member."""
    pairs, inter, sizes = shared_voxel_counts(voxel_sets)
    if len(pairs) == 0:
        return []
    ni, nj = sizes[pairs[:, 0]], sizes[pairs[:, 1]]
    ratio = merge_ratio(ni, nj, ni + nj - inter)
    keep = ratio > tau
    if involve is not None:
        keep &= involve[pairs[:, 0]] | involve[pairs[:, 1]]
    idx = np.flatnonzero(keep)
    idx = idx[np.lexsort((pairs[idx, 1], pairs[idx, 0], -ratio[idx]))]
    return [(int(pairs[k, 0]), int(pairs[k, 1]), float(ratio[k])) for k in idx]


def co_observed(a: Track, b: Track) -> bool:
    """Both tracks were seen in one frame (as separate detections, since one
    detection updates one track)."""
    small, big = (a, b) if len(a.seen_frames) <= len(b.seen_frames) else (b, a)
    return not small.seen_frames.isdisjoint(big.seen_frames)


def embedding_similarity(a: Track, b: Track) -> float | None:
    """Cosine similarity of the two tracks' embeddings (``None`` if one has none)."""
    if a.embedding is None or b.embedding is None:
        return None
    qa, qb = np.asarray(a.embedding, dtype=np.float64), np.asarray(b.embedding, dtype=np.float64)
    n = float(np.linalg.norm(qa) * np.linalg.norm(qb))
    return float(qa @ qb / n) if n > 0 else 0.0


def co_seen_share(a: Track, b: Track) -> float:
    """The share of the less-seen track's frames in which both were seen."""
    small, big = (a, b) if len(a.seen_frames) <= len(b.seen_frames) else (b, a)
    n = len(small.seen_frames)
    return sum(1 for f in small.seen_frames if f in big.seen_frames) / n if n else 0.0


def seen_since(track: Track, frame: int) -> int:
    """How many frames after ``frame`` the track was seen in."""
    iv = track.seen_frames.intervals()
    if len(iv) == 0:
        return 0
    lo = np.maximum(iv[:, 0], frame + 1)
    return int(np.maximum(iv[:, 1] - lo + 1, 0).sum())


def split_duplicate(
    a: Track, b: Track, containment: float, min_containment: float, min_similarity: float, max_co_seen: float = 1.0,
    absent_frames: int | None = None,
    fragment_max_seen: int = 5,
) -> bool:
    """Co-observed tracks that are still one object (the two fragments of a
    split mask that each grew a track): the smaller's voxels lie in the
    larger's for at least ``min_containment`` of them
    (``containment = |V_a n V_b| / min(|V_a|, |V_b|)``), their appearance
    matches (cosine similarity ``>= min_similarity``), and either they were
    seen together in at most ``max_co_seen`` of the less-seen one's frames (a
    split is a passing event; a bowl on a table is seen with it every time)
    or the less-seen one, seen in at most ``fragment_max_seen`` frames, has
    not been seen in the last ``absent_frames`` frames the other was seen in
    (a fragment track whose masks the whole object's mask has taken over
    since; an object seen more often is real, and may simply be out of view
    while a big neighbour is in it)."""
    if containment < min_containment:
        return False
    s = embedding_similarity(a, b)
    if s is None or s < min_similarity:
        return False
    if co_seen_share(a, b) <= max_co_seen:
        return True
    small, big = (a, b) if len(a.seen_frames) <= len(b.seen_frames) else (b, a)
    return (absent_frames is not None and len(small.seen_frames) <= fragment_max_seen
            and seen_since(big, small.last_seen) >= absent_frames)


def merge_tracks(
    tracks: dict[int, Track],
    dirty: set[int],
    voxel_size: float,
    tau: float,
    frame_index: int,
    max_passes: int = 8,
    coseen_containment: float = float("inf"),
    coseen_similarity: float = float("inf"),
    coseen_max_share: float = 1.0,
    coseen_absent_frames: int | None = None,
    coseen_fragment_max_seen: int = 5,
) -> list[Merge]:
    """Apply Eq. 6 around the ``dirty`` tracks, in place: each pass merges the
    best non-conflicting pairs (a track takes part in one merge per pass), the
    next pass re-checks the kept tracks. Removed tracks are deleted from
    ``tracks``; returns the merges in the order performed. Co-observed tracks
    never merge unless :func:`split_duplicate` (``coseen_containment``,
    ``coseen_similarity``; the defaults never fire)."""
    merges: list[Merge] = []
    dirty = {i for i in dirty if i in tracks}
    for _ in range(max_passes):
        if not dirty or len(tracks) < 2:
            break
        ids = sorted(tracks)
        cent = np.array([tracks[i].centroid for i in ids])
        rad = np.array([tracks[i].radius for i in ids])
        tree = cKDTree(cent)
        pos = {tid: k for k, tid in enumerate(ids)}
        d_idx = np.array([pos[i] for i in sorted(dirty)])
        reach = rad[d_idx] + rad.max() + 2.0 * voxel_size
        near = tree.query_ball_point(cent[d_idx], r=reach)
        local = sorted({ids[k] for hits in near for k in hits} | dirty)
        if len(local) < 2:
            break
        vox = [tracks[i].voxels(voxel_size) for i in local]
        involve = np.array([i in dirty for i in local])
        cands = merge_candidates(vox, tau, involve)
        used: set[int] = set()
        new_dirty: set[int] = set()
        sizes = np.array([len(v) for v in vox], dtype=np.float64)
        for a, b, ratio in cands:
            ia, ib = local[a], local[b]
            if ia in used or ib in used:
                continue
            if co_observed(tracks[ia], tracks[ib]):
                contain = ratio * (sizes[a] + sizes[b]) / max(min(sizes[a], sizes[b]), 1.0)
                if not split_duplicate(tracks[ia], tracks[ib], contain, coseen_containment, coseen_similarity,
                                       coseen_max_share, coseen_absent_frames, coseen_fragment_max_seen):
                    continue
            kept, removed = min(ia, ib), max(ia, ib)
            m = Merge(kept_id=kept, removed_id=removed, frame_index=int(frame_index), overlap=ratio)
            tracks[kept].absorb_track(tracks[removed], m)
            del tracks[removed]
            used.update((ia, ib))
            new_dirty.add(kept)
            merges.append(m)
        dirty = new_dirty
    return merges


def duplicate_count(track_mask_counts: Mapping[int, Mapping[int, int]]) -> int:
    """Objects (input mask ids) that are the dominant mask id of two or more
    tracks: the duplicates Eq. 6 is meant to remove (an evaluation helper)."""
    dominant: dict[int, int] = {}
    for counts in track_mask_counts.values():
        if counts:
            m = max(sorted(counts), key=lambda k: counts[k])
            dominant[m] = dominant.get(m, 0) + 1
    return sum(1 for n in dominant.values() if n >= 2)


def mahalanobis_sq(d: np.ndarray, cov: np.ndarray) -> float:
    """``d^T cov^-1 d`` (``inf`` for a singular ``cov``)."""
    try:
        return float(d @ np.linalg.solve(cov, d))
    except np.linalg.LinAlgError:
        return float("inf")


def extent_agreement(a: np.ndarray, b: np.ndarray) -> float:
    """The largest ratio between matching sorted sides of two boxes (1 for equal
    extents; the side order makes it independent of the boxes' axis order)."""
    ea = np.sort(np.abs(np.asarray(a, dtype=np.float64)))
    eb = np.sort(np.abs(np.asarray(b, dtype=np.float64)))
    ea, eb = np.maximum(ea, 1e-6), np.maximum(eb, 1e-6)
    return float(np.max(np.maximum(ea / eb, eb / ea)))


def fuse_young_tracks(
    tracks: dict[int, Track],
    dirty: set[int],
    frame_index: int,
    covariance,
    young_max_seen: int,
    chi2_threshold: float,
    extent_ratio: float,
    min_similarity: float,
    still,
    streak: dict[tuple[int, int], int] | None = None,
    min_checks: int = 1,
    protected=None,
) -> list[Merge]:
    """Fusion by pose consistency (issue 15; beside Eq. 6's voxel overlap), in
    place: a young track ``y`` (seen in at most ``young_max_seen`` frames, in
    ``dirty``) is fused into an older track ``l`` (smaller id) when, with
    ``d = c_y - c_l`` the box centres and ``Σ`` their 3x3 centre covariances
    (``covariance(track)``: the graph's marginal or the observation noise
    model's),

        d^T (Σ_y + Σ_l)^-1 d <= chi2_threshold  (a chi-square quantile, 3 dof),

    their sorted sides agree within a factor ``extent_ratio``
    (:func:`extent_agreement`), their appearance cosine similarity is at least
    ``min_similarity`` (both need an embedding), both are ``still(track)``
    (not moving), and they were never seen in one frame (:func:`co_observed`).
    With ``streak`` (a dict kept between calls) the pair must pass in
    ``min_checks`` consecutive checks of ``y``; ``protected(y, l)`` (ids) shields
    a pair (the sparse tracker's distinct anchors). The best landmark: the smallest
    ``d^T (Σ_y + Σ_l)^-1 d``. A track takes part in one fusion per call; the
    older track is kept. Returns the merges (``overlap``: 0, not a voxel ratio)."""
    young = sorted(i for i in dirty if i in tracks and len(tracks[i].seen_frames) <= young_max_seen)
    if not young or len(tracks) < 2:
        return []
    ids = sorted(tracks)
    cent = np.array([tracks[i].box.center for i in ids])
    tree = cKDTree(cent)
    S = np.array([covariance(tracks[i]) for i in ids], dtype=np.float64).reshape(len(ids), 3, 3)
    lam = np.linalg.eigvalsh(S)[:, -1]  # each track's largest centre variance (one batched call)
    covs = dict(zip(ids, S))
    lam_of = dict(zip(ids, lam))
    lam_max = float(lam.max())
    merges: list[Merge] = []
    used: set[int] = set()
    seen_pairs: set[tuple[int, int]] = set()
    for y in young:
        if y in used or y not in tracks:
            continue
        ty = tracks[y]
        if not still(ty) or ty.embedding is None:
            continue
        cy = np.asarray(ty.box.center, dtype=np.float64)
        r = float(np.sqrt(chi2_threshold * (float(lam_of[y]) + lam_max)))  # no pair beyond r can pass
        best: tuple[float, int] | None = None
        for k in tree.query_ball_point(cy, r=r):
            l = ids[k]
            if l >= y or l in used or l not in tracks:
                continue
            tl = tracks[l]
            if tl.embedding is None or not still(tl) or co_observed(ty, tl):
                continue
            if protected is not None and protected(y, l):
                continue
            m2 = mahalanobis_sq(cy - np.asarray(tl.box.center, dtype=np.float64), covs[y] + covs[l])
            if m2 > chi2_threshold or extent_agreement(ty.box.extent, tl.box.extent) > extent_ratio:
                continue
            s = embedding_similarity(ty, tl)
            if s is None or s < min_similarity:
                continue
            if streak is not None:
                streak[(y, l)] = streak.get((y, l), 0) + 1
                seen_pairs.add((y, l))
                if streak[(y, l)] < min_checks:
                    continue
            if best is None or (m2, l) < best:
                best = (m2, l)
        if best is None:
            continue
        l = best[1]
        m = Merge(kept_id=l, removed_id=y, frame_index=int(frame_index), overlap=0.0)
        tracks[l].absorb_track(tracks[y], m)
        del tracks[y]
        used.update((l, y))
        merges.append(m)
    if streak is not None:  # a pair that failed this check of its young track starts over
        checked = set(young)
        stale = [k for k in streak if (k[0] in checked and k not in seen_pairs) or k[0] not in tracks
                 or k[1] not in tracks or len(tracks[k[0]].seen_frames) > young_max_seen]
        for key in stale:
            del streak[key]
    return merges
