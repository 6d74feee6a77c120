"""Duplicates that only show in hindsight, on the smoothed map (``offline``'s second pass).

After the batch of the keyframe pass, the graph holds every landmark in one
consistent frame. Two static landmarks closer than ``radius``, never seen at
the same time, with matching sorted extents and appearance are one object the
tracker did not recognise when the camera came back (:func:`hindsight_pairs`);
:func:`landmark_table` reads the landmarks of a keyframe estimator and
:func:`link` joins the pairs in its graph and returns the tracker's relabels.

Measured on ``apartment-vio`` s0 (1200 frames, ``offline``): of the 24 pairs
of tracks of one ground-truth object left at the end, 20 had overlapping time
spans (the other 4 were pairs of fragments), so this rule sees none of them;
in 15 one of the two was seen in at most 5 frames. Two rules for those were
measured and not kept (``benchmarks/RESULTS.md``): folding a landmark observed
at most 5 times into the better-observed one whose box holds it (5 of 11 folds
on six sequences joined different objects, 2 of 2 on a held-out kitchen-vio),
and folding two landmarks the map puts within a few centimetres (2 of 4)."""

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


@dataclass
class LandmarkTable:
    """The static landmarks of a keyframe estimator, as arrays on its current map."""

    tracks: list[int]
    pos: np.ndarray  # (N, 3)
    ext: np.ndarray  # (N, 3)
    emb: list  # unit embeddings or None
    spans: np.ndarray  # (N, 2) first, last frame seen


def landmark_table(est) -> LandmarkTable | None:
    """The static landmarks ``est`` (a ``KeyframeSlamEstimator``) holds in
    iSAM2, with its current estimates; None with fewer than two."""
    layer, seen = est.layer, est.closer.seen
    js = [j for j in layer.alive_tracks() if not layer.tracks[j].moving and j in seen
          and est.isam.valueExists(layer.tracks[j].key)]
    if len(js) < 2:
        return None
    pos = [est.isam.calculateEstimatePose3(layer.tracks[j].key).translation() for j in js]
    shape = [layer.shapes.get(layer.tracks[j].key) for j in js]
    emb = [seen[j].embedding for j in js]
    return LandmarkTable(
        tracks=js,
        pos=np.stack(pos),
        ext=np.stack([s.extent if s is not None else layer.tracks[j].extent for s, j in zip(shape, js)]),
        emb=[None if q is None else q / max(float(np.linalg.norm(q)), 1e-12) for q in emb],
        spans=np.array([[seen[j].first, seen[j].last] for j in js]),
    )


def link(est, table: LandmarkTable, pairs, sigmas: np.ndarray, t: int, up) -> list[tuple[int, int, np.ndarray]]:
    """Links each index pair ``(kept, folded)`` of ``pairs`` in ``est``'s layer
    (a robust ``loop`` Between of ``sigmas`` into ``up``); returns the tracker's
    relabels ``(kept track, folded track, T)``, ``T`` what the graph did between
    the two tracks' last sightings (``C_a^-1 C_b``)."""
    out = []
    for a, b in pairs:
        ja, jb = table.tracks[a], table.tracks[b]
        if est.layer.link(ja, jb, t, up, sigmas, kind="loop"):
            ca, cb = est._correction(np.array([table.spans[a, 1], table.spans[b, 1]]))
            out.append((ja, jb, invert_pose(ca) @ cb))
    return out
