"""Baseline 1: OSNOM-style Lift-Match-Keep (Plizzari et al., 2025; paper Sec. 4 and App. A).

Each object is one 3D point (the lifted mask centre: the median of the
detection's world points) plus an appearance embedding. Detections are matched
to objects with the Hungarian algorithm on

    c_ij = lambda_dist ||x_i - x_j|| + lambda_feat (1 - s(i, j)),

pairs farther apart than ``osnom_gate_m`` or costlier than ``osnom_max_cost``
never match; a matched object takes the detection's point, box and points
(compact locations, no accumulation) and blends its embedding with ``alpha``;
objects are kept forever and never merged. ``OsnomTracker`` has the
:class:`~egograph.tracking.tracker.Tracker` interface, so the pipeline can
swap it in (``pipeline.tracker = "osnom"``); its box is the latest detection's.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from egograph.frontend.boxes import canonicalize_box
from egograph.observations import Detection, Merge
from egograph.tracking.association import (
    AssociationResult,
    feature_similarity,
    pack_embeddings,
    solve_gated_assignment,
)
from egograph.tracking.track import Track, blend_embedding
from egograph.tracking.tracker import Tracker


def lifted_centre(points: np.ndarray) -> np.ndarray:
    """The object's single 3D point: the per-axis median of its lifted points."""
    return np.median(np.asarray(points, dtype=np.float64), axis=0)


def osnom_cost(dist: np.ndarray, similarity: np.ndarray, lambda_dist: float, lambda_feat: float) -> np.ndarray:
    """``c_ij = lambda_dist ||x_i - x_j|| + lambda_feat (1 - s(i, j))``."""
    return lambda_dist * np.asarray(dist, dtype=np.float64) + lambda_feat * (1.0 - np.asarray(similarity, dtype=np.float64))


class OsnomTrack(Track):
    """A Lift-Match-Keep object: the latest detection's point, box and points."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        det: Detection = args[1] if len(args) > 1 else kwargs["detection"]
        self._adopt(det)

    def _adopt(self, det: Detection) -> None:
        self.location = lifted_centre(det.points)
        self.pca_box = canonicalize_box(det.box, self.R_ref)
        self.R_ref = self.pca_box.rotation

    def absorb(self, det: Detection, frame_index: int, alpha: float, hold: int) -> None:
        if det.moving:
            self.moving_frames.append(int(frame_index))
        self._set_points(np.asarray(det.points, dtype=np.float64), frame_index)
        self._adopt(det)
        self.embedding = blend_embedding(self.embedding, det.embedding, alpha)
        self.last_seen = max(self.last_seen, int(frame_index))
        self.seen_frames.add(int(frame_index))
        self.num_updates += 1
        self.evidence += float(det.confidence)
        self._count_mask(det)


class OsnomTracker(Tracker):
    """OSNOM-style baseline with the :class:`Tracker` interface (no merging)."""

    name = "osnom"

    @property
    def _merging(self) -> bool:
        return False

    def _merge(self, dirty: set[int], frame_index: int) -> list[Merge]:
        return []

    track_class = OsnomTrack

    def _max_moving_extent(self) -> float:
        return float("inf")  # OSNOM keeps the front end's raw moving flags

    def _associate(self, ids: list[int], dets: list[Detection]) -> AssociationResult:
        tc = self.cfg.tracker
        nt, nd = len(ids), len(dets)
        if nt == 0 or nd == 0:
            return AssociationResult(np.zeros((0, 2), dtype=np.intp), np.zeros(0), np.arange(nt), np.arange(nd))
        x_t = np.array([self.tracks[i].location for i in ids])  # type: ignore[attr-defined]
        x_d = np.array([lifted_centre(d.points) for d in dets])
        hits = cKDTree(x_t).query_ball_point(x_d, r=tc.osnom_gate_m)
        counts = np.array([len(h) for h in hits], dtype=np.intp)
        if counts.sum() == 0:
            return AssociationResult(np.zeros((0, 2), dtype=np.intp), np.zeros(0), np.arange(nt), np.arange(nd))
        ti = np.concatenate([np.sort(np.asarray(h, dtype=np.intp)) for h in hits if len(h)])
        dj = np.repeat(np.arange(nd), counts)
        dist = np.linalg.norm(x_t[ti] - x_d[dj], axis=1)
        E_t, has_t = pack_embeddings([self.tracks[i].embedding for i in ids])
        E_d, has_d = pack_embeddings([d.embedding for d in dets])
        s = feature_similarity(E_t, has_t, E_d, has_d, ti, dj)
        cost = osnom_cost(dist, s, tc.osnom_lambda_dist, tc.osnom_lambda_feat)
        ok = (dist <= tc.osnom_gate_m) & (cost <= tc.osnom_max_cost)
        pairs = np.stack([ti[ok], dj[ok]], axis=1)
        matches, mcost = solve_gated_assignment(pairs, cost[ok], nt, nd)
        return AssociationResult(
            matches,
            mcost,
            np.setdiff1d(np.arange(nt), matches[:, 0]),
            np.setdiff1d(np.arange(nd), matches[:, 1]),
            num_candidates=int(counts.sum()),
            num_costed=int(counts.sum()),
        )
