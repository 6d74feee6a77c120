"""The EgoTrack3D 3D tracker (Sec. 3.1.4): associate (Eq. 4), update (Eq. 5), merge (Eq. 6).

One ``step`` per frame::

    tracker = Tracker(cfg)
    for frame, detections in frontend.process(frames):
        result = tracker.step(frame, detections)        # FrameResult
        estimates = backend.update(result)              # optional
        tracker.apply_estimates(estimates)              # boxes become the graph's

Determinism: detections are put in a canonical order that depends only on
their content (pixel count, box centre, 2D box), never on their input mask
ids, so relabelling the mask ids gives the same tracks (ids 1, 2, ... in
creation order). Mask ids are only counted (``mask_id_counts``).
"""

from __future__ import annotations

import time

import numpy as np

from egograph.config import Config
from egograph.errors import InputError
from egograph.frontend.boxes import canonicalize_box, gravity_aligned_canonical
from egograph.geometry import invert_pose, transform_points
from egograph.observations import (
    Detection,
    FrameResult,
    Merge,
    ObjectEstimate,
    Observation,
    TrackState,
    TrackSummary,
)
from egograph.tracking.association import AssociationResult, ObjectSet, associate, candidate_pairs
from egograph.tracking.chamfer import SampledCloud
from egograph.tracking.fragments import combine, fragment_hosts, split_merged_detections
from egograph.tracking.merging import co_observed, fuse_young_tracks, merge_tracks
from egograph.tracking.track import Track
from egograph.tracking.voxels import max_coordinate
from egograph.types import Frame, OrientedBox

try:  # the front end's noise model (egograph/frontend/noise.py) when present
    from egograph.frontend.noise import observation_noise as _frontend_noise
except ImportError:  # pragma: no cover - depends on the front end's presence
    _frontend_noise = None


def fallback_observation_noise(num_points: int, extent: np.ndarray, depth: float) -> tuple[float, float]:
    """``(sigma_t, sigma_r)`` when the front end provides no noise model: the
    centre of a partial view is off by a tenth of the largest side plus
    depth noise ``0.01 z^2 / sqrt(n)``; the rotation by the angle that
    ``sigma_t`` subtends at the box's half length. Clipped to [5 mm, 0.5 m] and
    [0.01, pi/2] rad."""
    e = float(np.max(np.abs(extent)))
    z = depth if np.isfinite(depth) and depth > 0 else 1.0
    st = float(np.clip(np.hypot(0.01 * z * z / np.sqrt(max(num_points, 1)), 0.1 * e), 0.005, 0.5))
    sr = float(np.clip(np.arctan(st / max(e / 2, 1e-6)), 0.01, np.pi / 2))
    return st, sr


def observation_noise(
    num_points: int, extent: np.ndarray, depth: float, point_depths: np.ndarray | None = None,
    noise_k: float | None = None,
) -> tuple[float, float]:
    """The 1-sigma noise of one box observation (the front end's model, with
    the points' camera depths and ``lifting.depth_noise_k`` when given; else
    :func:`fallback_observation_noise`)."""
    if _frontend_noise is not None:
        return _frontend_noise(num_points, extent, depth, point_depths, noise_k)
    return fallback_observation_noise(num_points, extent, depth)


def _detection_key(det: Detection) -> tuple:
    c = np.asarray(det.box.center, dtype=np.float64)
    P = np.asarray(det.points, dtype=np.float64)
    return (
        -int(det.pixel_count), *np.round(c, 9).tolist(), *(int(v) for v in det.bbox_2d), len(P),
        *np.round(P.sum(axis=0), 6).tolist(),
    )


def _check_detection(det: Detection, k: int, frame_index: int, max_abs: float | None = None) -> None:
    where = f"detection {k} (mask id {det.mask_id})"
    P = np.asarray(det.points)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise InputError(f"{where}: points must be (N, 3) with N >= 1, got shape {P.shape}", frame=frame_index)
    if not np.all(np.isfinite(P)):
        raise InputError(f"{where}: points contain non-finite values", frame=frame_index)
    if max_abs is not None and float(np.abs(P).max()) >= max_abs:
        raise InputError(
            f"{where}: points lie {float(np.abs(P).max()):.3g} m from the world origin, beyond the "
            f"voxel grid's +-{max_abs:.3g} m (are the poses in metres?)",
            frame=frame_index,
        )
    b = det.box
    c, R, e = (np.asarray(x, dtype=np.float64) for x in (b.center, b.rotation, b.extent))
    if c.shape != (3,) or R.shape != (3, 3) or e.shape != (3,):
        raise InputError(f"{where}: box has wrong shapes {c.shape}, {R.shape}, {e.shape}", frame=frame_index)
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(R)) and np.all(np.isfinite(e))):
        raise InputError(f"{where}: box has non-finite values", frame=frame_index)
    if np.any(e <= 0):
        raise InputError(f"{where}: box extent must be positive, got {e.tolist()}", frame=frame_index)
    if det.embedding is not None:
        q = np.asarray(det.embedding, dtype=np.float64)
        if q.size == 0 or not np.all(np.isfinite(q)):
            raise InputError(f"{where}: embedding is empty or non-finite", frame=frame_index)


class Tracker:
    """EgoTrack3D-Dense's tracker over :class:`~egograph.observations.Detection` s.

    ``tracks`` maps track id -> :class:`~egograph.tracking.track.Track`;
    objects out of view are kept forever.
    """

    name = "egotrack3d"
    #: the clock of ``FrameResult.timings_ms`` (benchmarks on a shared machine may use ``time.process_time``)
    clock = staticmethod(time.perf_counter)

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.tracks: dict[int, Track] = {}
        self.merges: list[Merge] = []
        self._next_id = 1
        self._steps = 0
        #: input mask id -> track id of the last frame's detections (the motion detector's persistent labels)
        self.last_assignment: dict[int, int] = {}
        self._last_frame = -1
        self._alias: dict[int, int] = {}  # removed id -> kept id
        #: diagnostics: the mask id counts each merged-away track had when it was removed
        self.merged_away: dict[int, dict[int, int]] = {}
        self._embedding_dim: int | None = None
        self._frame = -1  # the frame being stepped
        #: track id -> sum of 1 / sigma_t^2 over its observations (the centre information of the noise model)
        self._obs_info: dict[int, float] = {}
        self._fusion_streak: dict[tuple[int, int], int] = {}  # (young, older) -> consecutive pose-consistent checks
        self._chi2: float | None = None
        #: ids of the tracks that left the map unconfirmed (:meth:`_drop_unconfirmed`), in order
        self.unconfirmed: list[int] = []
        #: frames a track must be seen in to stay in the map; 1 (every track stays, the paper's tracker)
        #: unless :class:`~egograph.mapper.ObjectMapper` sets ``[tracker] confirm_hits`` (graph modes on
        #: open-loop input)
        self.confirm_hits = 1

    # ------------------------------------------------------------------ helpers
    @property
    def _hold(self) -> int:
        return int(self.cfg.tracker.moving_hold_frames)

    def resolve(self, track_id: int) -> int:
        """The id a (possibly merged-away) track id lives on as."""
        while track_id in self._alias:
            track_id = self._alias[track_id]
        return track_id

    #: the track class this tracker makes (the OSNOM baseline makes its own)
    track_class = Track

    def _max_moving_extent(self) -> float:
        return self.cfg.tracker.max_moving_extent_m

    def _new_track(self, det: Detection, frame_index: int) -> Track:
        t = self.track_class(
            self._next_id,
            det,
            frame_index,
            voxel_size=self.cfg.lifting.voxel_size_m,
            max_points=self.cfg.tracker.max_points_per_track,
            outlier_quantile=self.cfg.lifting.outlier_quantile,
            min_extent=self.cfg.lifting.min_extent_m,
            max_moving_extent=self._max_moving_extent(),
            box_points=self.cfg.tracker.box_max_points,
        )
        self._next_id += 1
        return t

    def _update_track(self, track: Track, det: Detection, frame_index: int) -> None:
        track.absorb(det, frame_index, self.cfg.appearance.alpha, self._hold)

    def _associate(self, ids: list[int], dets: list[Detection]) -> AssociationResult:
        """Eq. 4 association. The centre gate runs over every track (a
        ``cKDTree``); only the tracks it lets through are packed for costing."""
        ac = self.cfg.association
        n = ac.chamfer_samples
        dsets = ObjectSet.build(
            [d.box for d in dets], [self._detection_cloud(d, n) for d in dets], [d.embedding for d in dets]
        )
        nt, nd = len(ids), len(dets)
        nothing = AssociationResult(np.zeros((0, 2), dtype=np.intp), np.zeros(0), np.arange(nt), np.arange(nd))
        if nt == 0 or nd == 0:
            return nothing
        tracks = [self.tracks[i] for i in ids]
        centers = np.array([t.box.center for t in tracks])
        radii = np.array([t.bounding_radius for t in tracks])
        pairs = candidate_pairs(centers, radii, dsets.centers, dsets.radii, ac.gate_center_m)
        sub = np.unique(pairs[:, 0])
        if len(sub) == 0:
            return nothing
        st = [tracks[k] for k in sub]
        r = associate(self._track_set(st, n), dsets, ac, moving=self._moving_gate(st))
        matches = r.matches.copy()
        matches[:, 0] = sub[matches[:, 0]]
        return AssociationResult(
            matches, r.match_costs, np.setdiff1d(np.arange(nt), matches[:, 0]), r.unmatched_detections,
            r.num_candidates, r.num_costed,
        )

    def _detection_cloud(self, det: Detection, n: int) -> SampledCloud:
        """The cloud a detection is compared with in Eq. 4's Chamfer term."""
        return SampledCloud(det.points, n)

    def _track_set(self, tracks: list[Track], n: int) -> ObjectSet:
        """The candidate tracks packed for costing (with their cloud bounds for pruning)."""
        return ObjectSet.build(
            [t.box for t in tracks], [t.cloud(n) for t in tracks], [t.embedding for t in tracks],
            cloud_centroids=np.array([t.centroid for t in tracks]), cloud_radii=np.array([t.radius for t in tracks]),
        )

    def _moving_gate(self, tracks: list[Track]) -> np.ndarray | None:
        """Which candidate tracks get the looser gate of held-moving tracks."""
        return np.array([t.is_moving(self._frame, self._hold) for t in tracks], dtype=bool)

    def _merge(self, dirty: set[int], frame_index: int) -> list[Merge]:
        tc = self.cfg.tracker
        before = dict(self.tracks)  # references only: the removed tracks' counts for ``merged_away``
        inf = float("inf")
        merges = merge_tracks(self.tracks, dirty, tc.merge_voxel_size_m, tc.merge_tau, frame_index,
                              coseen_containment=tc.merge_coseen_containment if self._segmenter_rules else inf,
                              coseen_similarity=tc.merge_coseen_min_similarity if self._segmenter_rules else inf,
                              coseen_max_share=tc.merge_coseen_max_share,
                              coseen_absent_frames=tc.merge_coseen_absent_frames or None,
                              coseen_fragment_max_seen=tc.merge_coseen_fragment_max_seen)
        if tc.fusion_mahalanobis and self._segmenter_rules:
            live = {i for i in dirty if i in self.tracks} | {m.kept_id for m in merges}
            merges += fuse_young_tracks(self.tracks, live, frame_index, self._centre_covariance,
                                        tc.fusion_young_max_seen, self._chi2_threshold, tc.fusion_extent_ratio,
                                        tc.fusion_min_similarity, lambda t: not t.is_moving(self._frame, self._hold),
                                        self._fusion_streak, tc.fusion_min_checks)
        for m in merges:
            self.merged_away[m.removed_id] = dict(before[m.removed_id].mask_id_counts)
            self._fold_info(m)
        return merges

    def _fold_info(self, m: Merge) -> None:
        self._obs_info[m.kept_id] = self._obs_info.get(m.kept_id, 0.0) + self._obs_info.pop(m.removed_id, 0.0)

    @property
    def _chi2_threshold(self) -> float:
        if self._chi2 is None:  # chi2_3's quantile as scipy.stats.chi2.ppf computes it, without its 0.4 s import
            from scipy.special import gammaincinv

            self._chi2 = float(2.0 * gammaincinv(1.5, self.cfg.tracker.fusion_chi2_prob))
        return self._chi2

    def _centre_covariance(self, track: Track) -> np.ndarray:
        """The 3x3 covariance of a track's box centre: the graph's marginal when
        a back end gave a fresh one, else ``sigma^2 I`` with ``sigma^-2`` the summed
        ``sigma_t^-2`` of its observations (the noise model), floored at
        ``tracker.fusion_sigma_floor_m``."""
        c = track.covariance
        if c is not None:
            return np.asarray(c, dtype=np.float64)
        info = self._obs_info.get(track.track_id, 0.0)
        var = 1.0 / info if info > 0 else 0.25  # no observation yet: the noise model's 0.5 m ceiling
        return max(var, self.cfg.tracker.fusion_sigma_floor_m ** 2) * np.eye(3)

    #: the depth noise ``sigma(z) = k z^2`` of the detections' points, for ``Observation.sigma_t``
    #: (``lifting.depth_noise_k``; the sparse tracker's SLAM points have none of their own)
    @property
    def _depth_noise_k(self) -> float | None:
        return float(self.cfg.lifting.depth_noise_k)

    @property
    def _merging(self) -> bool:
        return bool(self.cfg.tracker.merge)

    def _observation(self, track: Track, det: Detection, frame: Frame, first: bool) -> Observation:
        """The detection's box in the camera frame, its axes canonicalised against
        the track's current rotation (the first one: gravity aligned)."""
        box = gravity_aligned_canonical(det.box) if first else canonicalize_box(det.box, track.R_ref)
        T_camera_world = invert_pose(frame.T_world_camera)
        z = transform_points(T_camera_world, det.points)[:, 2]
        st, sr = observation_noise(len(det.points), box.extent, float(np.median(z)), z, self._depth_noise_k)
        return Observation(
            track_id=track.track_id,
            frame_index=int(frame.index),
            timestamp_ns=int(frame.timestamp_ns),
            T_camera_object=T_camera_world @ box.pose,
            extent=np.asarray(box.extent, dtype=np.float64).copy(),
            sigma_t=float(st),
            sigma_r=float(sr),
            moving=track.movable(det),
            num_points=int(len(det.points)),
            weight=float(det.confidence),
            embedding=track.embedding,
        )

    def _check(self, frame: Frame, detections: list[Detection]) -> None:
        T = np.asarray(frame.T_world_camera, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError(f"camera pose must be a finite 4x4 matrix, got shape {T.shape}", frame=frame.index)
        reach = max_coordinate(min(self.cfg.lifting.voxel_size_m, self.cfg.tracker.merge_voxel_size_m))
        for k, d in enumerate(detections):
            _check_detection(d, k, frame.index, reach)
            if d.embedding is not None:
                dim = int(np.asarray(d.embedding).size)
                if self._embedding_dim is None:
                    self._embedding_dim = dim
                elif dim != self._embedding_dim:
                    raise InputError(
                        f"detection {k} (mask id {d.mask_id}): embedding has {dim} values, "
                        f"earlier ones had {self._embedding_dim}",
                        frame=frame.index,
                    )

    # ------------------------------------------------------------------ API
    def step(self, frame: Frame, detections: list[Detection]) -> FrameResult:
        """Track one frame: associate (Eq. 4), update (Eq. 5), start new tracks,
        merge (Eq. 6). Returns the frame's :class:`FrameResult`."""
        self._check(frame, detections)
        fi = int(frame.index)
        self._frame = fi
        dets = sorted(detections, key=_detection_key)
        timings: dict[str, float] = {}

        t0 = self.clock()
        ids = sorted(self.tracks)
        dets = self._split_merged(ids, dets)
        assoc = self._associate(ids, dets)
        t1 = self.clock()
        timings["association"] = (t1 - t0) * 1e3

        observations: list[Observation] = []
        dirty: set[int] = set()
        updates, unmatched, assigned = self._with_fragments(ids, dets, assoc)
        for tid, det, frags in updates:
            track = self.tracks[tid]
            observations.append(self._observation(track, det, frame, first=False))
            self._update_track(track, det, fi)
            for f in frags:  # the fragments' own mask ids and pixels (the combined detection carries the main one's)
                track._count_mask(f)
            dirty.add(track.track_id)
        for dj in unmatched:
            track = self._new_track(dets[dj], fi)
            self.tracks[track.track_id] = track
            observations.append(self._observation(track, dets[dj], frame, first=True))
            assigned.append((dets[dj], track.track_id))
            dirty.add(track.track_id)
        for ob in observations:
            self._obs_info[ob.track_id] = self._obs_info.get(ob.track_id, 0.0) + ob.sigma_t ** -2
        t2 = self.clock()
        timings["update"] = (t2 - t1) * 1e3

        merges: list[Merge] = []
        if self._merging and self._steps % max(int(self.cfg.tracker.merge_every), 1) == 0:
            merges = self._merge(dirty, fi)
            for m in merges:
                self._alias[m.removed_id] = m.kept_id
            self.merges.extend(merges)
            if merges:
                observations = self._remap_observations(observations, frame)
        timings["merging"] = (self.clock() - t2) * 1e3
        dropped = self._drop_unconfirmed(fi)

        self._steps += 1
        self._last_frame = fi
        self.last_assignment = {int(d.mask_id): self.resolve(tid) for d, tid in assigned}
        return FrameResult(
            frame_index=fi,
            timestamp_ns=int(frame.timestamp_ns),
            T_world_camera=np.asarray(frame.T_world_camera, dtype=np.float64).copy(),
            tracks=self.states(fi),
            observations=observations,
            merges=merges,
            num_detections=len(detections),
            timings_ms=timings,
            dropped=dropped,
        )

    def _drop_unconfirmed(self, frame_index: int) -> list[int]:
        """Track confirmation: a track seen in fewer than :attr:`confirm_hits`
        frames leaves the map once ``confirm_window_frames`` have passed since
        its last sighting. Under drift a detection the association failed on
        once (a partial view, a camera the graph's correction moved) starts a
        track that never sees another: on eight 1200-frame drift sequences 47
        of the 49 tracks seen in one frame were a second track of an object
        already in the map. The back end keeps its landmark but no longer
        publishes it (``FrameResult.dropped``). Returns the ids dropped this frame."""
        h = int(getattr(self, "confirm_hits", 1))  # (a tracker restored from an older checkpoint has none)
        if h <= 1:
            return []
        last = frame_index - int(self.cfg.tracker.confirm_window_frames)
        gone = [i for i, t in self.tracks.items()
                if t.last_seen < last and len(t.seen_frames) < h]
        for i in gone:
            del self.tracks[i]
            self._obs_info.pop(i, None)
        if gone:
            self.unconfirmed = getattr(self, "unconfirmed", []) + gone
        return gone

    # ------------------------------------------------- per-frame segmenters (fragments.py)
    @property
    def _segmenter_rules(self) -> bool:
        """Whether the split / fragment / pose-fusion rules apply: the dense
        tracker's (the OSNOM baseline keeps its own behaviour; the sparse
        tracker sets its own, ``sparse.split_merged`` / ``sparse.fragment_absorb``)."""
        return self.name == "egotrack3d"

    @property
    def _split_mode(self) -> str:
        """``tracker.split_merged`` for this tracker ("off" where the rules do not apply)."""
        return self.cfg.tracker.split_merged if self._segmenter_rules else "off"

    @property
    def _fragment_rules(self) -> bool:
        """Whether unmatched fragments of a track update it (``tracker.fragment_absorb``)."""
        return bool(self.cfg.tracker.fragment_absorb) and self._segmenter_rules

    def _combine(self, main: Detection, extra: Detection) -> Detection:
        """One detection from a detection and a fragment of its object (:func:`~egograph.tracking.fragments.combine`)."""
        lc = self.cfg.lifting
        return combine(main, extra, lc.outlier_quantile, lc.min_extent_m)

    def _split_merged(self, ids: list[int], dets: list[Detection]) -> list[Detection]:
        """Masks over two distinct tracks split by their boxes or dropped
        (``tracker.split_merged``, :func:`~egograph.tracking.fragments.split_merged_detections`)."""
        tc, lc = self.cfg.tracker, self.cfg.lifting
        mode = self._split_mode
        if mode == "off" or not ids or not dets:
            return dets
        out, changed = split_merged_detections(
            dets, [self.tracks[i] for i in ids], co_observed, mode, tc.split_min_share,
            tc.split_margin_m, lc.outlier_quantile, lc.min_extent_m,
        )
        return sorted(out, key=_detection_key) if changed else dets

    def _with_fragments(self, ids: list[int], dets: list[Detection], assoc: AssociationResult):
        """The frame's track updates ``[(track id, detection, fragments)]``
        with the unmatched fragments of a track folded into its detection
        (``tracker.fragment_absorb``, :func:`~egograph.tracking.fragments.fragment_hosts`),
        the detections left to start tracks, and ``[(detection, track id)]``
        for every detection used."""
        tc = self.cfg.tracker
        hosts: dict[int, int] = {}
        if self._fragment_rules and len(assoc.unmatched_detections) and ids:
            hosts = fragment_hosts(dets, [int(j) for j in assoc.unmatched_detections], [self.tracks[i] for i in ids],
                                   tc.fragment_min_share, tc.fragment_margin_m, tc.fragment_on_cloud_m,
                                   tc.fragment_min_similarity)
        frags: dict[int, list[int]] = {}
        for j, k in sorted(hosts.items()):
            frags.setdefault(ids[k], []).append(j)
        updates = []
        assigned: list[tuple[Detection, int]] = []
        matched = {ids[ti]: int(dj) for ti, dj in assoc.matches}
        for tid in list(matched) + [t for t in sorted(frags) if t not in matched]:
            js = frags.get(tid, [])
            main = matched.get(tid, js[0] if js else -1)
            extra = [j for j in js if j != main]
            det = dets[main]
            for j in extra:
                det = self._combine(det, dets[j])
            updates.append((tid, det, [dets[j] for j in extra]))
            assigned += [(dets[j], tid) for j in [main, *extra]]
        unmatched = [int(j) for j in assoc.unmatched_detections if int(j) not in hosts]
        return updates, unmatched, assigned

    def _remap_observations(self, observations: list[Observation], frame: Frame) -> list[Observation]:
        """Observations of tracks merged away this frame go to the kept track,
        their axes re-canonicalised against the kept track's rotation."""
        out = []
        for ob in observations:
            kept = self.resolve(ob.track_id)
            if kept == ob.track_id:
                out.append(ob)
                continue
            T_world_object = frame.T_world_camera @ ob.T_camera_object
            box = canonicalize_box(OrientedBox.from_pose(T_world_object, ob.extent), self.tracks[kept].R_ref)
            ob.track_id = kept
            ob.T_camera_object = invert_pose(frame.T_world_camera) @ box.pose
            ob.extent = np.asarray(box.extent, dtype=np.float64).copy()
            out.append(ob)
        return out

    def relabel(self, removed_id: int, kept_id: int, T_correction: np.ndarray, frame_index: int) -> Merge | None:
        """A loop closure re-identified track ``removed_id`` as the older
        ``kept_id`` (the back end's ``take_relabels``): its points are moved
        onto the map by ``T_correction`` (``map ≈ T @ drifted``) and folded
        into ``kept_id``, which keeps its id; later references to
        ``removed_id`` resolve to ``kept_id``. Returns the merge (``None`` when
        either track is gone or they are the same)."""
        removed, kept = self.resolve(int(removed_id)), self.resolve(int(kept_id))
        if removed == kept or removed not in self.tracks or kept not in self.tracks:
            return None
        other = self.tracks.pop(removed)
        other.points = transform_points(np.asarray(T_correction, dtype=np.float64), other.points)
        m = Merge(kept_id=kept, removed_id=removed, frame_index=int(frame_index), overlap=0.0)
        self.merged_away[removed] = dict(other.mask_id_counts)
        self.tracks[kept].absorb_track(other, m)
        self._fold_info(m)
        self._alias[removed] = kept
        self.merges.append(m)
        return m

    def apply_estimates(self, estimates: dict[int, ObjectEstimate]) -> None:
        """Adopt the back end's estimates: each track's box (and centre
        covariance) becomes the graph's until its points next change; the next
        association uses it. Estimates of merged-away ids are ignored."""
        for tid, est in (estimates or {}).items():
            t = self.tracks.get(int(tid))
            if t is not None:
                t.apply_estimate(est, self._last_frame)

    def states(self, frame_index: int) -> list[TrackState]:
        """Every track's state (sorted by id) as of ``frame_index``."""
        h = self.cfg.tracker.score_half_evidence
        return [self.tracks[i].state(frame_index, self._hold, h) for i in sorted(self.tracks)]

    def summaries(self) -> list[TrackSummary]:
        h = self.cfg.tracker.score_half_evidence
        return [self.tracks[i].summary(self._hold, h) for i in sorted(self.tracks)]
