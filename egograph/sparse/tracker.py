"""The EgoTrack3D-Sparse tracker (Sec. 3.2).

On top of the dense tracker (:class:`~egograph.tracking.tracker.Tracker`):

- **hard association**: a detection carrying a dynamic-mask anchor id whose
  anchor is bound to a live track is assigned to that track before the
  geometric assignment; the rest go through Eq. 4 (Hungarian);
- **Eq. 4 on boxes**: the Chamfer term is taken on the boxes' corners and
  centres (``chamfer_on = "corners"``), which sparse points cannot give
  stably, or on the selected points;
- **confidence-weighted box interpolation** (:func:`interpolate_box`): a
  static track's box is the running confidence-weighted mean of its
  detections' boxes (centre, extent, yaw about gravity); a dynamic track takes
  the current prediction. In the graph modes the same confidences weight the
  factors (``Observation.weight``);
- **duplicate merging** by 3D box IoU (or containment of the smaller box in
  the larger) and appearance similarity (:func:`merge_duplicates`), never
  between tracks bound to distinct active dynamic-mask anchors, nor between
  tracks seen as separate detections of one frame (with ``sparse.merge_coseen``,
  off by default, unless they pass ``tracker.merge_coseen_*`` on box containment);
  then the pose-consistency fusion of young tracks (``tracker.fusion_*``);
- **per-frame segmenters** (issue 15, :mod:`egograph.tracking.fragments`): an
  unmatched fragment of a track updates it (``sparse.fragment_absorb``: its
  points in the track's box and on its points, its appearance alike; the
  track's box is fused from the main detection's lifted box, the fragment
  adds points and its sighting), and a mask whose points fall into two
  distinct tracks' boxes is dropped for the frame (``sparse.split_merged``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from egograph.config import Config
from egograph.frontend.boxes import canonicalize_box, gravity_aligned_canonical
from egograph.observations import Detection, Merge
from egograph.sparse.config import resolve_up, sparse_config
from egograph.sparse.lifting import up_basis
from egograph.tracking.association import AssociationResult, ObjectSet, cosine_similarity
from egograph.tracking.chamfer import SampledCloud
from egograph.tracking.iou import iou_3d_batch
from egograph.tracking.merging import co_observed, fuse_young_tracks, split_duplicate
from egograph.tracking.track import Track
from egograph.tracking.voxels import bounded_downsample
from egograph.tracking.tracker import Tracker
from egograph.types import OrientedBox


def _yaw(R: np.ndarray, B: np.ndarray) -> float:
    a = B.T @ R[:, 0]
    return float(np.arctan2(a[1], a[0]))


def interpolate_box(a: OrientedBox, w_a: float, b: OrientedBox, w_b: float, up: np.ndarray) -> OrientedBox:
    """Confidence-weighted interpolation of two gravity-aligned boxes, ``b``
    already canonicalised against ``a``'s axes: with ``s = w_b / (w_a + w_b)``,

    ``c = (1 - s) c_a + s c_b``,  ``e = (1 - s) e_a + s e_b``,
    ``yaw = yaw_a + s wrap(yaw_b - yaw_a)``  (about ``up``).
    """
    s = float(w_b) / max(float(w_a) + float(w_b), 1e-12)
    B = up_basis(up)
    ya, yb = _yaw(np.asarray(a.rotation), B), _yaw(np.asarray(b.rotation), B)
    d = (yb - ya + np.pi) % (2 * np.pi) - np.pi
    y = ya + s * d
    Rz = np.array([[np.cos(y), -np.sin(y), 0.0], [np.sin(y), np.cos(y), 0.0], [0.0, 0.0, 1.0]])
    return OrientedBox(
        center=(1 - s) * np.asarray(a.center) + s * np.asarray(b.center),
        rotation=B @ Rz,
        extent=(1 - s) * np.asarray(a.extent) + s * np.asarray(b.extent),
    )


def box_cloud(box: OrientedBox) -> np.ndarray:
    """(9, 3): the eight corners and the centre (the Chamfer "cloud" of a box)."""
    return np.vstack([box.corners(), np.asarray(box.center)[None]])


class SparseTrack(Track):
    """A track whose box is the fused (confidence-weighted) box of its
    detections, not BOX_PCA of its points; ``points`` are the selected sparse
    points (for the PLY output)."""

    def __init__(self, track_id: int, detection: Detection, frame_index: int, *, voxel_size: float,
                 max_points: int, up: np.ndarray, max_weight: float, chamfer_on: str = "corners"):
        self.up = np.asarray(up, dtype=np.float64)
        self.max_weight = float(max_weight)
        self.chamfer_on = chamfer_on
        self.fused = gravity_aligned_canonical(detection.box, self.up)
        self.fused_weight = max(float(detection.confidence), 1e-6)
        self.anchor_ids: set[int] = set()
        super().__init__(track_id, detection, frame_index, voxel_size, max_points, 0.0, 0.005)
        self.R_ref = self.fused.rotation

    def _set_points(self, points: np.ndarray, frame_index: int) -> None:
        P, size = bounded_downsample(np.asarray(points, dtype=np.float64), self.voxel_size, self.max_points)
        self.points, self.voxel_size = P, size
        self.pca_box = self.fused
        self.R_ref = self.fused.rotation
        self._pca_stamp = int(frame_index)
        self._cloud = None
        self._cloud_n = -1
        self._voxels = None
        self.centroid = np.asarray(self.fused.center, dtype=np.float64)
        self.radius = float(np.linalg.norm(self.fused.extent)) / 2.0

    def cloud(self, samples: int) -> SampledCloud:
        if self.chamfer_on == "points":
            return super().cloud(samples)
        return SampledCloud(box_cloud(self.box), samples)  # 9 points: cheaper than keeping it fresh

    def absorb(self, det: Detection, frame_index: int, alpha: float, hold: int) -> None:
        """Static: ``o_i <- interpolate(o_i, W_i, o_j, c_j)``, ``W_i <- min(W_i + c_j, W_max)``,
        points united; dynamic (held moving flag): ``o_i <- o_j``, ``W_i <- c_j``,
        points replaced (Eq. 5's case split on boxes)."""
        if det.moving:
            self.moving_frames.append(int(frame_index))
        static = not self.is_moving(frame_index, hold)
        box = canonicalize_box(det.box, self.R_ref)
        w = max(float(det.confidence), 1e-6)
        if static:
            self.fused = interpolate_box(self.fused, self.fused_weight, box, w, self.up)
            self.fused_weight = min(self.fused_weight + w, self.max_weight)
            P = np.concatenate([self.points, det.points], axis=0)
        else:
            self.fused = interpolate_box(box, 1.0, box, 0.0, self.up)  # the prediction, gravity aligned
            self.fused_weight = w
            P = np.asarray(det.points, dtype=np.float64)
        self._record_update(P, det, frame_index, alpha)

    def absorb_track(self, other: "Track", merge: Merge) -> None:
        if isinstance(other, SparseTrack):
            ob = canonicalize_box(other.fused, self.R_ref)
            self.fused = interpolate_box(self.fused, self.fused_weight, ob, other.fused_weight, self.up)
            self.fused_weight = min(self.fused_weight + other.fused_weight, self.max_weight)
            self.anchor_ids |= other.anchor_ids
        super().absorb_track(other, merge)


def box_containment(iou: np.ndarray, vol_a: np.ndarray, vol_b: np.ndarray) -> np.ndarray:
    """``|A n B| / min(|A|, |B|)`` of boxes from their IoU and volumes:
    ``|A n B| = IoU (|A| + |B|) / (1 + IoU)``."""
    inter = iou * (vol_a + vol_b) / (1.0 + iou)
    return inter / np.maximum(np.minimum(vol_a, vol_b), 1e-12)


def merge_duplicates(
    tracks: dict[int, Track],
    dirty: set[int],
    iou_threshold: float,
    similarity_threshold: float,
    frame_index: int,
    protected=None,
    containment_threshold: float = float("inf"),
    coseen=None,
) -> list[Merge]:
    """Merge duplicate tracks around the ``dirty`` ones, in place: pairs whose 3D
    box IoU exceeds ``iou_threshold`` or whose smaller box lies in the larger
    for at least ``containment_threshold`` of its volume (:func:`box_containment`),
    whose appearance cosine similarity exceeds ``similarity_threshold`` (when
    both have embeddings), that were never separate detections of one frame
    and that ``protected(a, b)`` does not shield. A co-observed pair merges
    only when ``coseen(a, b, containment)`` says it is one object (the two
    fragments of a split mask, :func:`~egograph.tracking.merging.split_duplicate`).
    Best IoU first; a track takes part in one merge per call; the older track
    (smaller id) is kept."""
    dirty = {i for i in dirty if i in tracks}
    if not dirty or len(tracks) < 2:
        return []
    ids = sorted(tracks)
    boxes = [tracks[i].box for i in ids]
    C = np.array([b.center for b in boxes])
    Rr = np.array([b.rotation for b in boxes])
    E = np.array([b.extent for b in boxes])
    rad = np.linalg.norm(E, axis=1) / 2.0
    tree = cKDTree(C)
    pos = {t: k for k, t in enumerate(ids)}
    pairs = set()
    for t in sorted(dirty):
        k = pos[t]
        for m in tree.query_ball_point(C[k], r=rad[k] + rad.max()):
            if m != k and np.linalg.norm(C[k] - C[m]) < rad[k] + rad[m]:
                pairs.add((min(k, m), max(k, m)))
    if not pairs:
        return []
    P = np.array(sorted(pairs), dtype=np.intp)
    iou = iou_3d_batch(C[P[:, 0]], Rr[P[:, 0]], E[P[:, 0]], C[P[:, 1]], Rr[P[:, 1]], E[P[:, 1]])
    vol = np.prod(E, axis=1)
    contain = box_containment(iou, vol[P[:, 0]], vol[P[:, 1]])
    merges: list[Merge] = []
    used: set[int] = set()
    for q in np.argsort(-iou, kind="stable"):
        if iou[q] <= 0.0:
            break
        ia, ib = ids[P[q, 0]], ids[P[q, 1]]
        if ia in used or ib in used:
            continue
        a, b = tracks[ia], tracks[ib]
        if protected is not None and protected(ia, ib):
            continue
        if co_observed(a, b):
            if coseen is None or not coseen(a, b, float(contain[q])):
                continue
        else:
            if iou[q] <= iou_threshold and contain[q] < containment_threshold:
                continue
            if a.embedding is not None and b.embedding is not None:
                if float(cosine_similarity(a.embedding[None], b.embedding[None]).ravel()[0]) <= similarity_threshold:
                    continue
        m = Merge(kept_id=ia, removed_id=ib, frame_index=int(frame_index), overlap=float(iou[q]))
        a.absorb_track(b, m)
        del tracks[ib]
        used.update((ia, ib))
        merges.append(m)
    return merges


class SparseTracker(Tracker):
    """The sparse variant's tracker (module docstring). ``meta`` resolves ``up_axis = "auto"``."""

    name = "egotrack3d-sparse"

    def __init__(self, cfg: Config, meta: dict | None = None):
        super().__init__(cfg)
        self.sc = sparse_config(cfg)
        self.up = resolve_up(self.sc.up_axis, meta)
        self.anchor_track: dict[int, int] = {}  # anchor id -> track id
        self.anchor_seen: dict[int, int] = {}  # anchor id -> last frame a detection carried it
        self._frame = -1
        self.num_hard = 0  # hard associations made so far
        self.num_dropped = 0  # detections left out: second parts of an anchored identity, unbound carried boxes

    def _new_track(self, det: Detection, frame_index: int) -> Track:
        t = SparseTrack(self._next_id, det, frame_index, voxel_size=self.cfg.lifting.voxel_size_m,
                        max_points=self.cfg.tracker.max_points_per_track, up=self.up,
                        max_weight=self.sc.max_fused_weight, chamfer_on=self.sc.chamfer_on)
        self._next_id += 1
        self._bind(t, det, frame_index)
        return t

    def _update_track(self, track: Track, det: Detection, frame_index: int) -> None:
        super()._update_track(track, det, frame_index)
        self._bind(track, det, frame_index)

    def _bind(self, track: Track, det: Detection, frame_index: int) -> None:
        a = int(getattr(det, "anchor_id", -1))
        if a >= 0:
            self.anchor_track[a] = track.track_id
            self.anchor_seen[a] = int(frame_index)
            if isinstance(track, SparseTrack):
                track.anchor_ids.add(a)

    def active_anchors(self, track_id: int) -> set[int]:
        """Anchors bound to ``track_id`` that a detection carried within the last ``anchor_frames`` frames."""
        K = self.sc.anchor_frames
        return {a for a, t in self.anchor_track.items()
                if self.resolve(t) == track_id and self._frame - self.anchor_seen.get(a, -10**9) <= K}

    def protected(self, a: int, b: int) -> bool:
        """Distinct dynamic-mask identities: both tracks hold active anchors, and not the same."""
        A, B = self.active_anchors(a), self.active_anchors(b)
        return bool(A) and bool(B) and A.isdisjoint(B)

    def _geometric(self, ids: list[int], dets: list[Detection]) -> AssociationResult:
        """Eq. 4 on the sparse boxes: the dense tracker's gated assignment with
        box-corner (or selected-point) clouds, no cloud bounds, no moving gate."""
        return Tracker._associate(self, ids, dets)

    def _detection_cloud(self, det: Detection, n: int) -> SampledCloud:
        return SampledCloud(box_cloud(det.box) if self.sc.chamfer_on == "corners" else det.points, n)

    def _track_set(self, tracks, n: int) -> ObjectSet:
        return ObjectSet.build([t.box for t in tracks], [t.cloud(n) for t in tracks], [t.embedding for t in tracks])

    def _moving_gate(self, tracks) -> None:
        return None

    def hard_pairs(self, ids: list[int], dets: list[Detection]) -> tuple[list[tuple[int, int]], set[int]]:
        """(track index, detection index) pairs fixed by anchors, one per track and
        detection, and the detections left out of the geometric assignment: with
        ``anchor_drop_split_parts``, a second detection of an identity that already has
        its detection this frame (a split mask: a part of the anchored object, which
        would otherwise start a duplicate track that can never merge back, being
        co-observed; off by default, measured worse), and a carried box
        (``SparseDetection.carried``) whose anchor is bound to no live track. A lifted
        detection is preferred over a carried one, then the larger mask."""
        pos = {t: k for k, t in enumerate(ids)}
        out, used, drop = [], set(), set()
        order = sorted(range(len(dets)), key=lambda j: (bool(getattr(dets[j], "carried", False)), -dets[j].pixel_count, j))
        for j in order:
            d = dets[j]
            a = int(getattr(d, "anchor_id", -1))
            carried = bool(getattr(d, "carried", False))
            t = self.resolve(self.anchor_track[a]) if a >= 0 and a in self.anchor_track else None
            if t is None or t not in pos:
                if carried:
                    drop.add(j)
                continue
            if t in used:
                if self.sc.anchor_drop_split_parts:
                    drop.add(j)
                continue
            out.append((pos[t], j))
            used.add(t)
        return out, drop

    def _associate(self, ids: list[int], dets: list[Detection]) -> AssociationResult:
        """Hard association by anchors first, then Eq. 4 on what is left."""
        hard, drop = self.hard_pairs(ids, dets) if self.sc.anchoring else ([], set())
        self.num_hard += len(hard)
        self.num_dropped += len(drop)
        ht = {i for i, _ in hard}
        hd = {j for _, j in hard} | drop
        rest_t = [k for k in range(len(ids)) if k not in ht]
        rest_d = [j for j in range(len(dets)) if j not in hd]
        r = self._geometric([ids[k] for k in rest_t], [dets[j] for j in rest_d])
        geo = [(rest_t[a], rest_d[b]) for a, b in r.matches]
        matches = np.array(sorted(hard + geo, key=lambda p: p[1]), dtype=np.intp).reshape(-1, 2)
        costs = np.zeros(len(matches))
        mt = set(matches[:, 0].tolist())
        md = set(matches[:, 1].tolist()) | drop
        return AssociationResult(
            matches, costs, np.array([k for k in range(len(ids)) if k not in mt], dtype=np.intp),
            np.array([j for j in range(len(dets)) if j not in md], dtype=np.intp), r.num_candidates, r.num_costed,
        )

    def _merge(self, dirty: set[int], frame_index: int) -> list[Merge]:
        """Duplicates by box IoU / containment (:func:`merge_duplicates`), then the
        pose-consistency fusion of young tracks (``tracker.fusion_*``,
        :func:`~egograph.tracking.merging.fuse_young_tracks`)."""
        protected = self.protected if self.sc.anchoring else None
        merges = merge_duplicates(self.tracks, dirty, self.sc.merge_iou, self.sc.merge_similarity, frame_index,
                                  protected, containment_threshold=self.sc.merge_containment,
                                  coseen=self._split_duplicate if self.sc.merge_coseen else None)
        tc = self.cfg.tracker
        if tc.fusion_mahalanobis:
            live = {i for i in dirty if i in self.tracks} | {m.kept_id for m in merges}
            merges += fuse_young_tracks(self.tracks, live, frame_index, self._centre_covariance,
                                        tc.fusion_young_max_seen, self._chi2_threshold, tc.fusion_extent_ratio,
                                        tc.fusion_min_similarity, lambda t: not t.is_moving(self._frame, self._hold),
                                        self._fusion_streak, tc.fusion_min_checks, protected)
        for m in merges:
            self._fold_info(m)
        return merges

    def _split_duplicate(self, a: Track, b: Track, containment: float) -> bool:
        """Co-observed tracks that are one object (``tracker.merge_coseen_*``, with the
        boxes' containment in place of the voxels')."""
        tc = self.cfg.tracker
        return split_duplicate(a, b, containment, tc.merge_coseen_containment, tc.merge_coseen_min_similarity,
                               tc.merge_coseen_max_share, tc.merge_coseen_absent_frames or None,
                               tc.merge_coseen_fragment_max_seen)

    @property
    def _depth_noise_k(self) -> float | None:
        """None: sparse SLAM points have no depth-camera noise (the noise model's median-depth term)."""
        return None

    # ------------------------------------------------- per-frame segmenters (fragments.py)
    @property
    def _segmenter_rules(self) -> bool:
        return True

    @property
    def _split_mode(self) -> str:
        return self.sc.split_merged

    @property
    def _fragment_rules(self) -> bool:
        return bool(self.sc.fragment_absorb)

    def _combine(self, main: Detection, extra: Detection) -> Detection:
        """A detection and a fragment of its object: the main detection's lifted box
        (a fragment's box is a part's), the points united, moving when either is."""
        P = np.concatenate([np.asarray(main.points), np.asarray(extra.points)])
        return replace(main, points=P, moving=bool(main.moving or extra.moving))

    def step(self, frame, detections):
        self._frame = int(frame.index)
        return super().step(frame, detections)
