"""Duplicates that only show in hindsight, on the smoothed map (``offline``'s second pass).

After the batch of the keyframe pass, the graph holds every landmark in one
consistent frame. Three kinds of pairs ``(a, b)`` are one object seen twice
(``a`` kept, ``b`` folded into it):

* **revisits** (:func:`hindsight_pairs`): closer than ``radius``, never seen at
  the same time, matching sorted extents and appearance: an object the
  tracker did not recognise when the camera came back;
* **co-located** (:func:`fold_pairs`): centres within ``max(floor, min(κ
  min(e_a, e_b), cap))`` (``e`` the largest box side, κ =
  ``colocated_per_size``, cap = ``colocated_max_m``) and appearance cosine
  ``>= colocated_min_similarity``, seen at the same time or not. Two solid
  objects side by side cannot have their centres within a third of the
  smaller one's size; one can stand inside the other's box (a vase on a
  shelf), which is what the appearance gate and the cap keep apart (on
  ``apartment-vio`` s0 a 1.6 m and a 0.25 m object 2 cm apart had cosine 0.73,
  two pieces of furniture 35 cm apart 0.80); so this is one object tracked twice: under drift the
  two tracks' clouds were lifted with different camera estimates and the
  tracker's voxel overlap no longer saw them as one;
* **fragments** (:func:`fold_pairs`): ``b`` was observed at most
  ``fragment_max_observations`` times, its centre lies inside ``a``'s box (in
  ``a``'s frame), it is no larger than ``a``, and their appearance cosine is
  ``>= fragment_min_similarity``: a partial mask of ``a`` (a piece of a table
  behind an occluder) the tracker could not place against ``a``'s cloud.

Measured on ``apartment-vio`` s0 (1200 frames, ``offline``): of 24 pairs of
tracks of one ground-truth object left at the end, none was a revisit by the
first rule (their time spans overlap, or one is a fragment whose extents
differ); 7 were co-located within 5 cm and 9 were fragments seen in one frame
(``benchmarks/RESULTS.md``). Pure numpy; the caller links the pairs in the graph.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def hindsight_pairs(pos: np.ndarray, ext: np.ndarray, emb: list, spans: np.ndarray, radius: float,
                    min_sim: float, min_ratio: float) -> list[tuple[int, int]]:
    """Index pairs ``(a, b)`` (``a`` older) of landmarks that are one object
    seen twice: closer than ``radius``, time spans ``(first, last)`` disjoint,
    sorted extents within ``min_ratio`` per axis, embeddings (both present)
    with cosine ``>= min_sim``. Greedy by distance, each landmark once."""
    if len(pos) < 2:
        return []
    pairs = np.array(sorted(cKDTree(pos).query_pairs(radius)), dtype=np.intp).reshape(-1, 2)
    if not len(pairs):
        return []
    a, b = pairs[:, 0], pairs[:, 1]
    disjoint = (spans[a, 1] < spans[b, 0]) | (spans[b, 1] < spans[a, 0])
    e = np.maximum(np.sort(ext, axis=1), 0.05)
    ratio = (np.minimum(e[a], e[b]) / np.maximum(e[a], e[b])).min(axis=1)
    sim = cosines(emb, a, b)
    ok = disjoint & (ratio >= min_ratio) & (sim >= min_sim)
    d = np.linalg.norm(pos[a] - pos[b], axis=1)
    used: set[int] = set()
    out = []
    for k in np.flatnonzero(ok)[np.argsort(d[ok], kind="stable")]:
        i, j = int(a[k]), int(b[k])
        if i in used or j in used:
            continue
        used.update((i, j))
        out.append((i, j) if spans[i, 0] <= spans[j, 0] else (j, i))
    return out


def cosines(emb: list, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cosine similarity of the unit embeddings ``emb[a_k]``, ``emb[b_k]``; -1
    where either is missing."""
    return np.array([float(emb[i] @ emb[j]) if emb[i] is not None and emb[j] is not None else -1.0
                     for i, j in zip(a, b)], dtype=np.float64)


def fold_pairs(
    pos: np.ndarray,
    rot: np.ndarray,
    ext: np.ndarray,
    emb: list,
    n_obs: np.ndarray,
    colocated_per_size: float,
    colocated_floor_m: float,
    colocated_max_m: float,
    colocated_min_similarity: float,
    fragment_max_observations: int,
    fragment_min_similarity: float,
) -> list[tuple[int, int, str]]:
    """``(kept, folded, kind)`` index triples of co-located landmarks and
    fragments (module docstring); ``pos`` (N, 3), ``rot`` (N, 3, 3) and ``ext``
    (N, 3) the landmarks' boxes on the smoothed map, ``emb`` unit embeddings
    (or None), ``n_obs`` their observation counts. The kept one has more
    observations (the lower index on ties); nearest pairs first, a folded
    landmark is never kept, each is folded once."""
    n = len(pos)
    if n < 2:
        return []
    emax = np.max(ext, axis=1)
    reach = max(float(colocated_floor_m), float(colocated_per_size) * float(emax.max()), float(emax.max()) / 2)
    pairs = np.array(sorted(cKDTree(pos).query_pairs(reach * np.sqrt(3))), dtype=np.intp).reshape(-1, 2)
    if not len(pairs):
        return []
    # kept = more observations (lower index on ties)
    swap = n_obs[pairs[:, 1]] > n_obs[pairs[:, 0]]
    a = np.where(swap, pairs[:, 1], pairs[:, 0])
    b = np.where(swap, pairs[:, 0], pairs[:, 1])
    d = np.linalg.norm(pos[a] - pos[b], axis=1)
    sim = cosines(emb, a, b)
    near = np.maximum(colocated_floor_m, np.minimum(colocated_per_size * np.minimum(emax[a], emax[b]),
                                                    colocated_max_m))
    co = (d <= near) & (sim >= colocated_min_similarity)
    local = np.abs(np.einsum("kji,kj->ki", rot[a], pos[b] - pos[a]))  # b's centre in a's box frame
    inside = np.all(local <= ext[a] / 2, axis=1)
    frag = ((n_obs[b] <= fragment_max_observations) & (n_obs[b] < n_obs[a]) & inside & (emax[b] <= emax[a])
            & (sim >= fragment_min_similarity))
    ok = co | frag
    folded: set[int] = set()
    kept: set[int] = set()
    out = []
    for k in np.flatnonzero(ok)[np.argsort(d[ok], kind="stable")]:
        i, j = int(a[k]), int(b[k])
        if i in folded or j in folded or j in kept:
            continue
        folded.add(j)
        kept.add(i)
        out.append((i, j, "co-located" if co[k] else "fragment"))
    return out
