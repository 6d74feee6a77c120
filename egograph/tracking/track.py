"""The state of one 3D track, T_i = {P_i, o_i, q_i} (Sec. 3.1.4), and its update (Eq. 5)."""

from __future__ import annotations

import numpy as np

from egograph.frontend.boxes import (box_pca, box_pca_sphere, bounding_sphere, canonicalize_box,
                                     gravity_aligned_canonical)
from egograph.observations import Detection, Merge, ObjectEstimate, TrackState, TrackSummary
from egograph.tracking.chamfer import SampledCloud
from egograph.tracking.frameset import FrameSet
from egograph.tracking.voxels import bounded_downsample, voxel_keys
from egograph.types import OrientedBox


def blend_embedding(q_old: np.ndarray | None, q_new: np.ndarray | None, alpha: float) -> np.ndarray | None:
    """Eq. 5: ``q^t = alpha q_i^{t-1} + (1 - alpha) q_j^t``, re-normalised to unit
    length (cosine similarity is scale free; unit vectors keep the blend's
    weights meaningful over many updates). A missing side keeps the other."""
    if q_new is None:
        return None if q_old is None else q_old
    q_new = np.asarray(q_new, dtype=np.float64).ravel()
    if q_old is None:
        q = q_new
    else:
        q = alpha * q_old + (1.0 - alpha) * q_new
    n = float(np.linalg.norm(q))
    return q / n if n > 0 else q


def track_score(evidence: float, half: float) -> float:
    """The track's confidence for ranking (AP): ``E / (E + E_half)`` with ``E`` the
    sum of its detections' confidences (1 each in the dense variant, the lifter's in
    the sparse one) and ``E_half`` (``tracker.score_half_evidence``) the evidence
    that scores 0.5. Monotone in the evidence, never 1: with ``E_half = 5`` a track
    seen once at confidence 1 scores 1/6, one seen in 45 frames 0.9."""
    e = max(float(evidence), 0.0)
    return e / (e + max(float(half), 1e-12))


def box_sample(points: np.ndarray, cap: int) -> np.ndarray:
    """The points BOX_PCA reads of a track's P_i: all of them up to ``cap``
    (``tracker.box_max_points``; 0 = no cap), else every k-th with
    ``k = ceil(n / cap)``. P_i is in voxel-key order (x, then y, then z), so
    the stride samples the whole cloud evenly; the PCA axes and the trimmed
    quantiles of a cloud of tens of thousands of voxels barely move, and a
    big track's box costs O(cap) instead of O(n) at every absorb."""
    n = len(points)
    if cap <= 0 or n <= cap:
        return points
    return points[:: -(-n // cap)]


def update_points(P_old: np.ndarray, P_new: np.ndarray, static: bool) -> np.ndarray:
    """Eq. 5: ``P_i^t = P_i^{t-1} u P_j^t`` if the detection is static, else ``P_j^t``
    (before re-downsampling)."""
    return np.concatenate([P_old, P_new], axis=0) if static else np.asarray(P_new, dtype=np.float64)


class Track:
    """One object of the map.

    ``points`` P_i are world points on a voxel grid of side ``voxel_size``
    (starting at ``lifting.voxel_size_m``, coarsened when the cloud exceeds
    ``max_points_per_track``). ``pca_box`` is ``BOX_PCA(P_i)`` with its axes
    canonicalised against the track's reference rotation; ``box`` is the graph's
    estimate when the back end has produced one since the last point update,
    else ``pca_box``.
    """

    def __init__(
        self,
        track_id: int,
        detection: Detection,
        frame_index: int,
        voxel_size: float,
        max_points: int,
        outlier_quantile: float = 0.02,
        min_extent: float = 0.005,
        max_moving_extent: float = float("inf"),
        box_points: int = 0,
    ):
        self.track_id = int(track_id)
        self.box_points = int(box_points)  # BOX_PCA over at most this many of P_i (an even stride; 0 = all)
        self.max_moving_extent = float(max_moving_extent)
        self.voxel_size = float(voxel_size)
        self.max_points = int(max_points)
        self.outlier_quantile = float(outlier_quantile)
        self.min_extent = float(min_extent)
        self.first_seen = int(frame_index)
        self.last_seen = int(frame_index)
        self.seen_frames = FrameSet([int(frame_index)])  # intervals: a long run's tracker stays small
        self.num_updates = 1
        self.evidence = float(detection.confidence)  # sum of the detections' confidences (track_score)
        self.embedding: np.ndarray | None = blend_embedding(None, detection.embedding, 1.0)
        self.mask_id_counts: dict[int, int] = {}
        self._count_mask(detection)
        self.merges: list[Merge] = []
        self.moving_frames: list[int] = []  # frames of moving detections, increasing
        self.estimate: ObjectEstimate | None = None
        self._estimate_box: OrientedBox | None = None
        self._estimate_stamp = -1
        self._pca_stamp = int(frame_index)
        self.R_ref: np.ndarray = gravity_aligned_canonical(detection.box).rotation
        self._set_points(np.asarray(detection.points, dtype=np.float64), frame_index)
        if self.movable(detection):
            self.moving_frames.append(int(frame_index))

    # ------------------------------------------------------------------ geometry
    def _set_points(self, points: np.ndarray, frame_index: int, base: int | None = None) -> None:
        """P_i = ``points`` downsampled, and the box; ``base``: the first
        ``base`` of ``points`` are the current P_i (a static update, Eq. 5),
        already on the voxel grid (:func:`~egograph.tracking.voxels.bounded_downsample`)."""
        P, size = bounded_downsample(points, self.voxel_size, self.max_points, base)
        self.points = P
        self.voxel_size = size
        S = box_sample(P, getattr(self, "box_points", 0))
        if S is P:  # the box, the centroid and the radius from one pass (bit for bit the same)
            box, m, self.radius = box_pca_sphere(P, self.outlier_quantile, self.min_extent)
        else:
            box = box_pca(S, self.outlier_quantile, self.min_extent)
            m, self.radius = bounding_sphere(P)
        self.centroid = m
        self.pca_box = canonicalize_box(box, self.R_ref)
        self.R_ref = self.pca_box.rotation
        self._pca_stamp = int(frame_index)
        self._cloud: SampledCloud | None = None
        self._cloud_n = -1
        self._voxels: tuple[float, np.ndarray] | None = None

    @property
    def has_fresh_estimate(self) -> bool:
        return self.estimate is not None and self._estimate_stamp >= self._pca_stamp

    @property
    def box(self) -> OrientedBox:
        return self._estimate_box if self.has_fresh_estimate else self.pca_box  # type: ignore[return-value]

    @property
    def bounding_radius(self) -> float:
        """Half the diagonal of :attr:`box`."""
        return float(np.linalg.norm(self.box.extent)) / 2.0

    @property
    def covariance(self) -> np.ndarray | None:
        return self.estimate.position_covariance if self.has_fresh_estimate else None  # type: ignore[union-attr]

    def cloud(self, samples: int) -> SampledCloud:
        """The bounded sample of P_i for Chamfer (cached until the points change)."""
        if self._cloud is None or self._cloud_n != samples:
            self._cloud = SampledCloud(self.points, samples)
            self._cloud_n = samples
        return self._cloud

    def voxels(self, size: float) -> np.ndarray:
        """``V(P_i)`` at ``size`` (cached until the points change)."""
        if self._voxels is None or self._voxels[0] != size:
            self._voxels = (size, voxel_keys(self.points, size))
        return self._voxels[1]

    # ------------------------------------------------------------------ updates
    def _count_mask(self, det: Detection) -> None:
        self.mask_id_counts[int(det.mask_id)] = self.mask_id_counts.get(int(det.mask_id), 0) + int(det.pixel_count)

    def movable(self, det: Detection) -> bool:
        """Whether ``det``'s moving flag counts for this track: it is flagged
        moving and neither the track's box nor the detection's is longer than
        ``max_moving_extent`` (hand-held objects are hand-sized; point
        tracking near the camera flags furniture too, and a furniture track in
        moving mode would replace its accumulated cloud by one partial view)."""
        if not det.moving:
            return False
        longest = max(float(np.max(self.pca_box.extent)), float(np.max(det.box.extent)))
        return longest <= self.max_moving_extent

    def is_moving(self, frame_index: int, hold: int) -> bool:
        """Moving from a moving detection until ``hold`` frames after the last one."""
        return bool(self.moving_frames) and 0 <= frame_index - self.moving_frames[-1] <= hold

    def absorb(self, det: Detection, frame_index: int, alpha: float, hold: int) -> None:
        """Eq. 5 with detection j: points (union when static, replaced when
        moving), ``o_i = BOX_PCA(P_i)``, the embedding blend with ``alpha``.

        "Static" is the track's held moving flag after this detection (a track
        stays moving ``hold`` frames after its last moving detection), so one
        missed motion detection while an object is carried does not smear its
        old and new positions into one cloud.
        """
        if self.movable(det):
            self.moving_frames.append(int(frame_index))
        static = not self.is_moving(frame_index, hold)
        self._record_update(update_points(self.points, det.points, static), det, frame_index, alpha,
                            base=len(self.points) if static else None)

    def _record_update(self, P: np.ndarray, det: Detection, frame_index: int, alpha: float,
                       base: int | None = None) -> None:
        """Bookkeeping of one matched detection: the new point set P_i^t, the
        blended embedding (Eq. 5, right), last/seen frames and mask counts."""
        if base is None:  # (a subclass's _set_points may take no base)
            self._set_points(P, frame_index)
        else:
            self._set_points(P, frame_index, base)
        self.embedding = blend_embedding(self.embedding, det.embedding, alpha)
        self.last_seen = max(self.last_seen, int(frame_index))
        self.seen_frames.add(int(frame_index))
        self.num_updates += 1
        self.evidence += float(det.confidence)
        self._count_mask(det)

    def absorb_track(self, other: "Track", merge: Merge) -> None:
        """Fuse ``other`` into this track (Eq. 6 fired): union of points,
        mask counts, seen frames, moving frames and merge histories; the
        embedding is the update-count weighted mean of both."""
        self._set_points(np.concatenate([self.points, other.points]), merge.frame_index)
        if self.embedding is not None and other.embedding is not None:
            q = self.num_updates * self.embedding + other.num_updates * other.embedding
            n = float(np.linalg.norm(q))
            self.embedding = q / n if n > 0 else q
        elif self.embedding is None:
            self.embedding = other.embedding
        for k, v in other.mask_id_counts.items():
            self.mask_id_counts[k] = self.mask_id_counts.get(k, 0) + v
        self.first_seen = min(self.first_seen, other.first_seen)
        self.last_seen = max(self.last_seen, other.last_seen)
        self.seen_frames |= other.seen_frames
        self.moving_frames = sorted(set(self.moving_frames) | set(other.moving_frames))
        self.num_updates += other.num_updates
        self.evidence += other.evidence
        self.merges.append(merge)
        self.merges.extend(other.merges)

    def apply_estimate(self, est: ObjectEstimate, stamp: int) -> None:
        """Adopt the back end's estimate as the track's box (until the next point update)."""
        self.estimate = est
        self._estimate_box = est.box
        self._estimate_stamp = int(stamp)
        self.R_ref = np.asarray(est.T_world_object, dtype=np.float64)[:3, :3].copy()

    # ------------------------------------------------------------------ outputs
    def moving_intervals(self, hold: int) -> list[tuple[int, int]]:
        """Inclusive intervals of moving detections, runs joined when the gap is at most ``hold`` frames."""
        out: list[list[int]] = []
        for f in self.moving_frames:
            if out and f - out[-1][1] <= hold:
                out[-1][1] = f
            else:
                out.append([f, f])
        return [(a, b) for a, b in out]

    def score(self, half: float) -> float:
        return track_score(self.evidence, half)

    def state(self, frame_index: int, hold: int, score_half: float | None = None) -> TrackState:
        return TrackState(
            track_id=self.track_id,
            box=self.box,
            moving=self.is_moving(frame_index, hold),
            num_points=len(self.points),
            first_seen=self.first_seen,
            last_seen=self.last_seen,
            visible=frame_index in self.seen_frames,
            mask_id_counts=dict(self.mask_id_counts),
            covariance=self.covariance,
            confidence=None if score_half is None else self.score(score_half),
        )

    def summary(self, hold: int, score_half: float | None = None) -> TrackSummary:
        return TrackSummary(
            track_id=self.track_id,
            box=self.box,
            num_points=len(self.points),
            first_seen=self.first_seen,
            last_seen=self.last_seen,
            moving_intervals=self.moving_intervals(hold),
            merges=list(self.merges),
            mask_id_counts=dict(self.mask_id_counts),
            points=self.points.copy(),
            covariance=self.covariance,
            confidence=None if score_half is None else self.score(score_half),
        )
