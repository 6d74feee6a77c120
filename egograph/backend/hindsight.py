"""Duplicates that only show in hindsight, on the smoothed map (``offline``'s second pass).

After the batch of the keyframe pass, the graph holds every landmark in one
consistent frame. Two kinds of pairs ``(a, b)`` are one object seen twice
(``a`` kept, ``b`` folded into it):

* **revisits** (:func:`hindsight_pairs`): closer than ``radius``, never seen at
  the same time, matching sorted extents and appearance: an object the
  tracker did not recognise when the camera came back;
* **fragments** (:func:`fragment_pairs`): ``b`` was observed at most
  ``fragment_max_observations`` times, its centre lies inside ``a``'s box (in
  ``a``'s frame), it is no larger than ``a``, and their appearance cosine is
  ``>= fragment_min_similarity``: a partial mask of ``a`` (a piece of a table
  behind an occluder) the tracker could not place against ``a``'s cloud.

Measured on ``apartment-vio`` s0 (1200 frames, ``offline``): of the 24 pairs
of tracks of one ground-truth object left at the end, 20 had overlapping time
spans and the other 4 were pairs of fragments (no revisit passed the first
rule); in 15 one of the two was seen in at most 5 frames. A third rule, two
landmarks the smoothed map puts within a few centimetres (one object tracked
twice), was measured and not kept: on ``apartment-vio`` s0 and ``kitchen-vio``
s1 two of its four folds joined different objects, and run online every 50
frames seven of ten and seven of eight (``benchmarks/RESULTS.md``). The pair
rules are pure numpy; :func:`landmark_table` and :func:`link` read and write a
keyframe estimator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from egograph.geometry import invert_pose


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


def fragment_pairs(
    pos: np.ndarray,
    rot: np.ndarray,
    ext: np.ndarray,
    emb: list,
    n_obs: np.ndarray,
    max_observations: int,
    min_similarity: float,
) -> list[tuple[int, int]]:
    """``(kept, fragment)`` index pairs (module docstring): ``pos`` (N, 3),
    ``rot`` (N, 3, 3) and ``ext`` (N, 3) the landmarks' boxes on the smoothed
    map, ``emb`` unit embeddings (or None), ``n_obs`` their observation counts.
    A fragment was observed at most ``max_observations`` times and less often
    than the kept one, its centre lies inside the kept box (in that box's
    frame), its largest side is no larger, and the cosine of their embeddings is
    ``>= min_similarity``. Nearest first; a fragment is folded once, never kept."""
    n = len(pos)
    if n < 2:
        return []
    emax = np.max(ext, axis=1)
    pairs = np.array(sorted(cKDTree(pos).query_pairs(float(np.linalg.norm(ext, axis=1).max()) / 2)),
                     dtype=np.intp).reshape(-1, 2)
    if not len(pairs):
        return []
    swap = n_obs[pairs[:, 1]] > n_obs[pairs[:, 0]]  # kept = more observations
    a = np.where(swap, pairs[:, 1], pairs[:, 0])
    b = np.where(swap, pairs[:, 0], pairs[:, 1])
    d = np.linalg.norm(pos[a] - pos[b], axis=1)
    local = np.abs(np.einsum("kji,kj->ki", rot[a], pos[b] - pos[a]))  # b's centre in a's box frame
    ok = ((n_obs[b] <= max_observations) & (n_obs[b] < n_obs[a]) & np.all(local <= ext[a] / 2, axis=1)
          & (emax[b] <= emax[a]) & (cosines(emb, a, b) >= min_similarity))
    folded: set[int] = set()
    kept: set[int] = set()
    out = []
    for k in np.flatnonzero(ok)[np.argsort(d[ok], kind="stable")]:
        i, j = int(a[k]), int(b[k])
        if i in folded or j in folded or j in kept:
            continue
        folded.add(j)
        kept.add(i)
        out.append((i, j))
    return out


@dataclass
class LandmarkTable:
    """The static landmarks of a keyframe estimator, as arrays on its current map."""

    tracks: list[int]
    pos: np.ndarray  # (N, 3)
    rot: np.ndarray  # (N, 3, 3)
    ext: np.ndarray  # (N, 3)
    emb: list  # unit embeddings or None
    n_obs: np.ndarray  # (N,)
    spans: np.ndarray  # (N, 2) first, last frame seen


def landmark_table(est) -> LandmarkTable | None:
    """The static landmarks ``est`` (a ``KeyframeSlamEstimator``) holds in
    iSAM2, with its current estimates; None with fewer than two."""
    layer, seen = est.layer, est.closer.seen
    js = [j for j in layer.alive_tracks() if not layer.tracks[j].moving and j in seen
          and est.isam.valueExists(layer.tracks[j].key)]
    if len(js) < 2:
        return None
    poses = [est.isam.calculateEstimatePose3(layer.tracks[j].key) for j in js]
    shape = [layer.shapes.get(layer.tracks[j].key) for j in js]
    emb = [seen[j].embedding for j in js]
    return LandmarkTable(
        tracks=js,
        pos=np.stack([p.translation() for p in poses]),
        rot=np.stack([p.rotation().matrix() for p in poses]),
        ext=np.stack([s.extent if s is not None else layer.tracks[j].extent for s, j in zip(shape, js)]),
        emb=[None if q is None else q / max(float(np.linalg.norm(q)), 1e-12) for q in emb],
        n_obs=np.array([seen[j].n for j in js]),
        spans=np.array([[seen[j].first, seen[j].last] for j in js]),
    )


def folds(table: LandmarkTable, L, exclude: set[int] = frozenset()) -> list[tuple[int, int, np.ndarray]]:
    """:func:`fragment_pairs` of ``table`` with the ``[loops] second_pass_*``
    settings ``L``, as ``(kept, fragment, sigmas)`` index triples for the link:
    ``sigma_t`` a quarter (``second_pass_fragment_sigma_per_size``) of the kept
    box's largest side, as a part's centre is anywhere in it. Landmarks in
    ``exclude`` (indices) take no part."""
    out = []
    for a, b in fragment_pairs(table.pos, table.rot, table.ext, table.emb, table.n_obs,
                               L.second_pass_fragment_max_observations, L.second_pass_fragment_min_similarity):
        if a in exclude or b in exclude:
            continue
        st = max(L.loop_sigma_t, L.second_pass_fragment_sigma_per_size * float(table.ext[a].max()))
        out.append((a, b, np.array([L.loop_sigma_r] * 3 + [st] * 3)))
    return out


def link(est, table: LandmarkTable, found, t: int, up) -> list[tuple[int, int, np.ndarray]]:
    """Links each ``(kept, folded, sigmas)`` of ``found`` in ``est``'s layer
    (a robust ``loop`` Between into ``up``); returns the tracker's relabels
    ``(kept track, folded track, T)``, ``T`` what the graph did between the two
    tracks' last sightings (``C_a^-1 C_b``)."""
    out = []
    for a, b, sig in found:
        ja, jb = table.tracks[a], table.tracks[b]
        if est.layer.link(ja, jb, t, up, sig, kind="loop"):
            ca, cb = est._correction(np.array([table.spans[a, 1], table.spans[b, 1]]))
            out.append((ja, jb, invert_pose(ca) @ cb))
    return out
