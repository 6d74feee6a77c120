"""Fragments and merged masks of a per-frame segmenter (issue 15; ``docs/tracking.md``).

A per-frame segmenter splits one object into several masks and merges
touching objects into one. The paper's tracker (Eq. 4-6) sees every mask as
an object: a split's second fragment starts a track (and since both are seen
in one frame, the co-observation rule of merging keeps them apart forever);
a merged mask is absorbed into one track. Two rules, both pure functions of
the detections and the tracks, applied around Eq. 4's assignment:

* :func:`split_merged_detections` (before association): a detection whose
  points fall, exclusively, into the boxes of two or more tracks that are
  known to be distinct (seen in one frame as separate detections), each with
  at least ``split_min_share`` of its points, is split by those boxes (each
  part keeps the points inside that track's box only) or dropped for the frame
  (``split_merged = "drop"``).
* :func:`fragment_hosts` (after association): an unmatched detection whose
  points lie inside a track's box (grown by ``fragment_margin_m``) and on its
  cloud (within ``fragment_on_cloud_m`` of a track point), each for at least
  ``fragment_min_share`` of the points, and whose appearance matches
  (cosine similarity ``>= fragment_min_similarity``) updates that track
  instead of starting a new one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from egograph.frontend.boxes import box_pca
from egograph.observations import Detection
from egograph.tracking.track import Track
from egograph.types import OrientedBox


def inside_box(points: np.ndarray, box: OrientedBox, margin: float = 0.0) -> np.ndarray:
    """(N,) bool: the points inside ``box`` grown by ``margin`` on every side
    (column by column: ``np.all(..., axis=1)`` over rows of 3 is 2.5x slower)."""
    local = (np.asarray(points, dtype=np.float64) - np.asarray(box.center)) @ np.asarray(box.rotation)
    np.abs(local, out=local)
    h = np.asarray(box.extent, dtype=np.float64) / 2.0 + margin
    return (local[:, 0] <= h[0]) & (local[:, 1] <= h[1]) & (local[:, 2] <= h[2])


def _cosine(a: np.ndarray | None, b: np.ndarray | None) -> float | None:
    if a is None or b is None:
        return None
    a, b = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    n = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(a @ b / n) if n > 0 else 0.0


def _near_tracks(det: Detection, tracks: Sequence[Track], tree: cKDTree | None, radii: np.ndarray) -> list[int]:
    """Indices of the tracks whose bounding sphere meets the detection's."""
    if tree is None:
        return []
    r = float(np.linalg.norm(det.box.extent)) / 2.0
    hits = tree.query_ball_point(np.asarray(det.box.center), r=r + float(radii.max()))
    c = np.asarray(det.box.center)
    return sorted(k for k in hits if np.linalg.norm(tracks[k].box.center - c) <= r + radii[k])


def _index(tracks: Sequence[Track]) -> tuple[cKDTree | None, np.ndarray]:
    if not tracks:
        return None, np.zeros(0)
    return cKDTree(np.array([t.box.center for t in tracks])), np.array([t.bounding_radius for t in tracks])


def part_detection(det: Detection, keep: np.ndarray, outlier_quantile: float, min_extent: float) -> Detection:
    """The part of ``det`` made of the points ``keep``: its own ``BOX_PCA``,
    the pixel count in proportion, no embedding (the mask's embedding mixes
    both objects)."""
    P = np.asarray(det.points)[keep]
    share = float(keep.mean()) if len(keep) else 0.0
    return replace(det, points=P, box=box_pca(P, outlier_quantile, min_extent),
                   pixel_count=max(int(round(det.pixel_count * share)), 1), embedding=None)


def split_merged_detections(
    dets: Sequence[Detection],
    tracks: Sequence[Track],
    distinct,
    mode: str,
    min_share: float,
    margin: float,
    outlier_quantile: float,
    min_extent: float,
) -> tuple[list[Detection], int]:
    """Detections with merged masks split by the tracks' boxes (``mode =
    "split"``) or dropped (``"drop"``); ``"off"`` returns them unchanged.
    ``distinct(a, b)``: whether tracks ``a`` and ``b`` are known to be two
    objects. A point counts for a track only when it lies in that track's box
    and in no other candidate's. Returns (detections, number split or dropped)."""
    if mode == "off" or not tracks:
        return list(dets), 0
    tree, radii = _index(tracks)
    out: list[Detection] = []
    changed = 0
    for d in dets:
        near = _near_tracks(d, tracks, tree, radii)
        if len(near) < 2 or len(d.points) < 4:
            out.append(d)
            continue
        inside = np.stack([inside_box(d.points, tracks[k].box, margin) for k in near])  # (K, N)
        excl = inside & (inside.sum(axis=0) == 1)[None, :]
        share = excl.mean(axis=1)
        owners = [i for i in np.argsort(-share, kind="stable") if share[i] >= min_share]
        owners = [i for i in owners if any(distinct(tracks[near[i]], tracks[near[j]]) for j in owners if j != i)]
        if len(owners) < 2:
            out.append(d)
            continue
        changed += 1
        if mode == "split":
            out.extend(part_detection(d, excl[i], outlier_quantile, min_extent) for i in owners)
    return out, changed


def fragment_hosts(
    dets: Sequence[Detection],
    candidates: Sequence[int],
    tracks: Sequence[Track],
    min_share: float,
    margin: float,
    on_cloud_m: float,
    min_similarity: float,
) -> dict[int, int]:
    """``{detection index: track index}`` for the ``candidates`` (unmatched
    detections) that are fragments of a track: at least ``min_share`` of their
    points inside the track's box grown by ``margin`` and within
    ``on_cloud_m`` of the track's points, and an appearance similarity of at
    least ``min_similarity`` (a detection or track without an embedding is
    never a fragment). The best host: the largest on-cloud share, then the
    highest similarity."""
    out: dict[int, int] = {}
    if not tracks:
        return out
    tree, radii = _index(tracks)
    for j in candidates:
        d = dets[j]
        best: tuple[float, float, int] | None = None
        for k in _near_tracks(d, tracks, tree, radii):
            t = tracks[k]
            s = _cosine(t.embedding, d.embedding)
            if s is None or s < min_similarity:
                continue
            inb = inside_box(d.points, t.box, margin)
            if inb.mean() < min_share:
                continue
            dist, _ = cKDTree(t.points).query(np.asarray(d.points)[inb], distance_upper_bound=on_cloud_m)
            on = float(np.isfinite(dist).sum()) / len(d.points)
            if on < min_share:
                continue
            key = (on, s, -k)
            if best is None or key > best:
                best = key
        if best is not None:
            out[int(j)] = -best[2]
    return out


def combine(main: Detection, extra: Detection, outlier_quantile: float, min_extent: float) -> Detection:
    """One detection from a detection and a fragment of the same object: the
    union of the points (its ``BOX_PCA``), the main detection's mask id, pixel
    count and embedding (the tracker counts the fragment's pixels on its own
    mask id), moving when either is."""
    P = np.concatenate([np.asarray(main.points), np.asarray(extra.points)])
    return replace(main, points=P, box=box_pca(P, outlier_quantile, min_extent), moving=bool(main.moving or extra.moving))
