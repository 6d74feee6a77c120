"""Which mask of one frame continues which mask of the next, from tracked points.

Eq. 1-2 (Sec. 3.1.1) score a mask ``M_j`` of the scored frame from the
displacements of the grid points on it; they never need the input's mask ids
to persist from frame to frame. A per-frame segmenter (SAM, Mask2Former, a
detector) gives arbitrary ids in every frame, so "the same mask at both ends
of a displacement" (``motion.aggregate = "per_step"``) cannot be an equality
of ids. It is decided here from the points themselves: the point tracker
carries each grid point from frame ``i-1`` to frame ``i``; a point on mask
``a`` at ``i-1`` and on mask ``b`` at ``i`` is one vote for ``a -> b``. Two
masks are linked when each is the other's most voted partner (mutual
majority: a few points that slip from an object onto its neighbour do not
link the two). Links are one-to-one; walking from the scored frame through
the window, each frame's masks get the scored frame's ids
(:func:`reference_tables`).

With ids that do persist (ground-truth masks) a mask links to itself except
where most of its points came from another mask, so the scores are those of
the id-equality rule up to such rare steps.
"""

from __future__ import annotations

import numpy as np

def track_label(track_id: int) -> int:
    """The label a tracked point carries once the tracker has associated its
    mask with track ``track_id``: negative, so it never collides with an
    input mask id (those are >= 1), and the same in every frame."""
    return -(int(track_id) + 1)


#: An empty link table.
NO_LINKS = (np.zeros(0, np.int64), np.zeros(0, np.int64))


def _unique(a: np.ndarray, index: bool = False, inverse: bool = False, counts: bool = False):
    """``np.unique`` of a 1-D integer array, with the same outputs (first
    index, inverse, counts) bit for bit, without its per-call overhead
    (the windows here hold a few hundred points on a handful of masks)."""
    a = np.asarray(a).ravel()
    order = np.argsort(a, kind="stable") if (index or inverse) else None
    srt = np.sort(a) if order is None else a[order]
    flag = np.empty(len(srt), bool)
    flag[:1] = True
    np.not_equal(srt[1:], srt[:-1], out=flag[1:])
    out = [srt[flag]]
    if index:
        out.append(order[flag])
    if inverse:
        inv = np.empty(len(a), np.intp)
        inv[order] = np.cumsum(flag) - 1
        out.append(inv)
    if counts:
        out.append(np.diff(np.append(np.flatnonzero(flag), len(srt))))
    return out[0] if len(out) == 1 else tuple(out)


def _isin(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.isin(a, b)`` for small 1-D integer arrays."""
    a = np.asarray(a)
    if len(b) == 0 or len(a) == 0:
        return np.zeros(a.shape, bool)
    b = np.sort(b)
    return b[np.minimum(np.searchsorted(b, a), len(b) - 1)] == a


def link_masks(prev_own: np.ndarray, next_own: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mutual-majority links between two labellings of the same K points.

    ``prev_own`` and ``next_own`` (K,) are the labels of the same K tracked
    points in two frames (mask ids, or reference labels carried by the
    points; 0 = none, or the point is not tracked there). Returns ``(next_ids, prev_ids)``, sorted by
    ``next_ids``, one-to-one: ``next_ids[k]`` continues ``prev_ids[k]``.
    A tie for the most votes links nothing (ids' values never decide).
    """
    a = np.asarray(prev_own, np.int64).ravel()
    b = np.asarray(next_own, np.int64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"owner arrays differ in length: {a.shape} vs {b.shape}")
    on = (a != 0) & (b != 0)
    if not on.any():
        return NO_LINKS
    pairs, votes = _pair_votes(a[on], b[on])
    best_for_b = _argmax_per_group(pairs[:, 1], votes)
    best_for_a = _argmax_per_group(pairs[:, 0], votes)
    keep = best_for_b & best_for_a
    order = np.argsort(pairs[keep, 1], kind="stable")
    return pairs[keep, 1][order], pairs[keep, 0][order]


def _pair_votes(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct pairs ``(a[k], b[k])`` (P, 2), in lexicographic order, and
    how often each occurs: ``np.unique(..., axis=0, return_counts=True)``,
    with each column numbered first so that the pairs are one int64 key each
    (3-8x faster than ``unique`` over rows)."""
    ua, ia = _unique(a, inverse=True)
    ub, ib = _unique(b, inverse=True)
    keys, votes = _unique(ia.astype(np.int64) * len(ub) + ib, counts=True)
    return np.stack([ua[keys // len(ub)], ub[keys % len(ub)]], axis=1), votes


def _argmax_per_group(group: np.ndarray, votes: np.ndarray) -> np.ndarray:
    """True at the row with the most votes within each value of ``group``,
    where that maximum is unique: a tie links nothing (deciding it by the
    ids' values would make the result depend on how the input numbers its
    masks)."""
    order = np.lexsort((-votes, group))
    g, v = group[order], votes[order]
    first = np.ones(len(order), bool)
    first[1:] = g[1:] != g[:-1]
    second_same = np.zeros(len(order), bool)  # the group's runner-up has as many votes
    second_same[:-1] = (g[1:] == g[:-1]) & (v[1:] == v[:-1])
    out = np.zeros(len(group), bool)
    out[order[first & ~second_same]] = True
    return out


def map_ids(ids: np.ndarray, keys: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values[k]`` for each id equal to ``keys[k]`` (``keys`` sorted), 0 where none."""
    ids = np.asarray(ids, np.int64)
    if len(keys) == 0:
        return np.zeros(ids.shape, np.int64)
    pos = np.minimum(np.searchsorted(keys, ids), len(keys) - 1)
    return np.where((keys[pos] == ids) & (ids != 0), values[pos], 0)


def reference_tables(
    frames: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]], ref: int, link_max_m: float = 0.0,
    centroids: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per frame ``j`` of a window, the table ``(ids_j, ids_ref)`` (sorted by
    ``ids_j``) that carries frame ``j``'s mask ids into frame ``ref``'s.

    ``frames[j] = (chain_ids, owners, positions)``: the ids (sorted
    ascending) of the point chains alive at frame ``j``, the mask id under
    each (0 = none) and their world positions (K, 3) (NaN without depth;
    ``None`` to link by votes only). Walking away from ``ref`` one frame at
    a time, every chain carries the reference label of the last mask it was
    on; a mask of frame ``j`` takes the label its chains vote for
    (:func:`link_masks`, mutual majority), so a mask that drops out for a
    frame or two is picked up again by the chains that survive the gap.
    Where no chain survives a step (a fast head turn re-seeds the whole
    grid), a mask still unlinked takes the label of the neighbouring frame's
    mask whose points' world centroid is nearest, when the two are mutual
    nearest and within ``link_max_m`` (:func:`link_by_centroids`; 0 = off).
    A mask with no label has no entry. ``centroids``: each frame's
    :func:`mask_centroids`, when the caller keeps them (a frame is in
    ``window + 1`` windows; they depend on the frame alone).
    """
    L = len(frames)
    if L == 0:
        return []
    if not 0 <= ref < L:
        raise ValueError(f"reference frame {ref} outside a window of {L} frames")
    ids_ref, own_ref = (np.asarray(a, np.int64) for a in frames[ref][:2])
    labels = _unique(own_ref[own_ref != 0])
    tables: list[tuple[np.ndarray, np.ndarray]] = [NO_LINKS] * L
    tables[ref] = (labels, labels)
    geometric = link_max_m > 0 and all(f[2] is not None for f in frames)
    if not geometric:
        centroids = []
    elif centroids is None:
        centroids = [mask_centroids(f[1], f[2]) for f in frames]
    elif len(centroids) != L:
        raise ValueError(f"{len(centroids)} centroid tables for a window of {L} frames")
    for order in (range(ref - 1, -1, -1), range(ref + 1, L)):
        on = own_ref != 0
        carry_ids, carry_lab = ids_ref[on], own_ref[on]
        known = _learn_persistent(NO_LINKS, tables[ref])  # track label -> reference id
        near = ref
        for j in order:
            ids_j, own_j = (np.asarray(a, np.int64) for a in frames[j][:2])
            lab = map_ids(ids_j, carry_ids, carry_lab)
            table = _with_persistent(link_masks(lab, own_j), own_j, known)
            if geometric:
                table = _add_geometric_links(table, centroids[j], centroids[near], tables[near], link_max_m)
            tables[j] = table
            known = _learn_persistent(known, table)
            lab_j = map_ids(own_j, *table)
            new = lab_j != 0
            carry_ids, first = _unique(np.concatenate([ids_j[new], carry_ids]), index=True)
            carry_lab = np.concatenate([lab_j[new], carry_lab])[first]
            near = j
    return tables


def _with_persistent(table, own_j: np.ndarray, known) -> tuple[np.ndarray, np.ndarray]:
    """Frame j's links with its track labels (:func:`track_label`) mapped as
    they were in a frame nearer the reference (the tracker says they are the
    same object); vote links keep the masks and reference ids left over."""
    labels = _unique(own_j[own_j < 0])
    ref_ids = map_ids(labels, *known)
    have = ref_ids != 0
    if not have.any():
        return table
    p_keys, p_vals = labels[have], ref_ids[have]
    keep = ~_isin(table[0], p_keys) & ~_isin(table[1], p_vals)
    return _table(np.concatenate([p_keys, table[0][keep]]), np.concatenate([p_vals, table[1][keep]]))


def _table(keys: np.ndarray, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A link table ``(keys, values)`` sorted by key, as :func:`map_ids` reads it."""
    order = np.argsort(keys, kind="stable")
    return keys[order], vals[order]


def _learn_persistent(known, table) -> tuple[np.ndarray, np.ndarray]:
    """``known`` plus the track labels of ``table`` not in it yet (sorted by label)."""
    neg = table[0] < 0
    keys = np.concatenate([known[0], table[0][neg]])
    vals = np.concatenate([known[1], table[1][neg]])
    keys, first = _unique(keys, index=True)
    return keys, vals[first]


def mask_centroids(owners: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ids (M,), world centroids (M, 3)) of the points of each mask (finite positions only)."""
    own = np.asarray(owners, np.int64)
    P = np.asarray(positions, np.float64)
    ok = (own != 0) & np.isfinite(P).all(axis=1)
    if not ok.any():
        return np.zeros(0, np.int64), np.zeros((0, 3))
    ids, inv = _unique(own[ok], inverse=True)
    n = np.bincount(inv, minlength=len(ids)).astype(np.float64)
    C = np.stack([np.bincount(inv, weights=P[ok, c], minlength=len(ids)) for c in range(3)], axis=1) / n[:, None]
    return ids, C


def cached_centroids(rec) -> tuple[np.ndarray, np.ndarray]:
    """``mask_centroids(rec.own, rec.P)`` of a window's record, kept on it
    (not a dataclass field: older checkpoints lack it) while ``rec.own`` is
    the array they came from (the tracker's relabelling replaces it)."""
    own, cents = rec.__dict__.get("_centroids", (None, None))
    if own is not rec.own:
        cents = mask_centroids(rec.own, rec.P)
        rec.__dict__["_centroids"] = (rec.own, cents)
    return cents


def link_by_centroids(ids_a: np.ndarray, C_a: np.ndarray, ids_b: np.ndarray, C_b: np.ndarray,
                      max_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``(a_ids, b_ids)``: the masks of two frames whose world centroids are
    mutual nearest neighbours within ``max_m`` metres (one-to-one)."""
    if len(ids_a) == 0 or len(ids_b) == 0:
        return NO_LINKS
    D = np.linalg.norm(C_a[:, None, :] - C_b[None, :, :], axis=2)
    ia = np.argmin(D, axis=1)
    ib = np.argmin(D, axis=0)
    mutual = (ib[ia] == np.arange(len(ids_a))) & (D[np.arange(len(ids_a)), ia] <= max_m)
    return ids_a[mutual], ids_b[ia[mutual]]


def _add_geometric_links(table, centroids_j, centroids_near, table_near, max_m: float):
    """``table`` (frame j's vote links) plus centroid links of frame j's
    unlinked masks to the still unclaimed labelled masks of the neighbour
    (``centroids_*``: :func:`mask_centroids` of the two frames)."""
    (ids_j, C_j), (ids_n, C_n) = centroids_j, centroids_near
    free_j = ~_isin(ids_j, table[0])
    lab_n = map_ids(ids_n, *table_near)
    free_n = (lab_n != 0) & ~_isin(lab_n, table[1])
    a, b = link_by_centroids(ids_j[free_j], C_j[free_j], ids_n[free_n], C_n[free_n], max_m)
    if len(a) == 0:
        return table
    return _table(np.concatenate([table[0], a]), np.concatenate([table[1], map_ids(b, *table_near)]))


def relabel_to_reference(owners: np.ndarray, ref: int, positions: np.ndarray | None = None,
                         link_max_m: float = 0.0) -> np.ndarray:
    """Owners (L, K) of K tracked points over a window (0 where a point is
    off every mask or not tracked), rewritten in the mask ids of frame
    ``ref`` (:func:`reference_tables`, with world ``positions`` (L, K, 3)
    for the centroid links; 0 where a mask has no label)."""
    O = np.asarray(owners, np.int64)
    if O.ndim != 2:
        raise ValueError(f"owners must be (L, K), got {O.shape}")
    cols = np.arange(O.shape[1], dtype=np.int64)
    P = None if positions is None else np.asarray(positions, np.float64)
    tables = reference_tables([(cols, O[j], None if P is None else P[j]) for j in range(len(O))], ref, link_max_m)
    out = np.stack([map_ids(O[j], *tables[j]) for j in range(len(O))]) if len(O) else O.copy()
    if len(O):
        out[ref] = O[ref]
    return out
