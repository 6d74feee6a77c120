"""``ObjectLayer``: egograph's object factors, added to any GTSAM graph.

The layer owns the per-track bookkeeping of the object map (static segments,
moving chains, fusions, extents) and turns each :class:`FrameResult` into
built-in GTSAM factors and initial values. It never optimises: the caller's
solver does (egograph's own estimators, or a SLAM system's
``gtsam.ISAM2`` / ``NonlinearFactorGraph``). Keys follow :mod:`factors.keys`
with caller-chosen symbols, camera keys come from the caller's
``camera_key(frame)`` (or, with ``camera_key=None``, cameras are trusted
constants and each observation becomes a prior ``X̂_t ∘ Z`` on the object).

Per track j (paper/issue notation):

* static: one landmark L(j) per static segment; observations
  ``Between(X(t), L(j), Z)`` (or the prior ``X̂_t ∘ Z``), robust noise scaled
  by the front end's ``sigma_t``/``sigma_r``;
* moving: one node O(j,t) per observed frame while ``moving``, chained by a
  random walk ``Between(O(j,t'), O(j,t), I)`` with ``sigma sqrt(dt)``; the
  first node is linked to the landmark before the motion, and when it stops
  a NEW landmark L(j, s+1) is linked to the last node;
* merge (``Merge(kept, removed)``): a tight ``Between(kept, removed, D)``,
  ``D`` the box-axis relabelling between their estimates.

Repeated observations of a still static object carry little new
information: with trusted cameras they are summarised (``static_obs_every``,
:func:`~egograph.backend.summary.summarise_poses`: one prior with the
summed information, emitted after 1, 1, 2, 4, ... then every k observations);
with camera variables every ``slam_obs_every``-th observation gets a factor.

Shapes. A single frame's detection box is BOX_PCA of a partial view: its
centre lies towards the seen surfaces and its extent is a fraction of the
object's, so a pose averaged from detections, with averaged extents, is a
poor box (median 3D IoU 0.17 against GT on synthetic ``apartment`` where the
tracker's BOX_PCA of the accumulated points P_i gets 0.29). The layer
therefore keeps, per graph key, the *shape* of the tracker's box o_i: its
pose relative to the key and its extent, taken from the ``TrackState`` of a
track observed in the frame (lifted with the input camera X̂_t, moved into
the graph's world with the camera's estimate X(t)). The box an estimator
reports is ``T_key ∘ offset`` (:meth:`ObjectLayer.shaped`): with trusted
cameras that is o_i exactly when it is taken; afterwards it moves rigidly
with the graph's estimate of the key (drift correction, smoothing, fusion).
A key with no shape (no ``tracks`` in the results) reports the key's pose
with the weighted mean of the observed extents.
"""

from __future__ import annotations

import logging
from array import array
from dataclasses import dataclass, field
from typing import Callable

import gtsam
import numpy as np

from egograph.config import BackendConfig
from egograph.geometry import invert_pose, is_valid_pose
from egograph.observations import FrameResult, Observation
from egograph.backend.summary import closest_axis_permutation, summarise_poses
from egograph.backend.validate import frame_problems as _frame_problems
from factors.keys import KeyScheme
from factors.noise import pose_sigmas, random_walk_sigmas, robust_kernel
from factors.records import FactorRecord, to_factor

log = logging.getLogger("egograph.backend")

_OBS_KINDS = ("object_prior", "object_obs")


@dataclass
class _Track:
    track_id: int
    moving: bool
    key: int  # current key: L(j, segment) or O(j, t)
    segment: int = 0
    last_frame: int = -1
    last_ns: int = 0
    n_graph: int = 0  # observations of the current static segment already in the graph
    n_seen: int = 0  # observations of the current static segment seen
    buffer: list = field(default_factory=list)  # pending (frame, T_world, sigma_t, sigma_r, weight)
    extent_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))
    extent_w: float = 0.0
    history: list = field(default_factory=list)  # (frame, key, moving) in time order
    first_frame: int = 0
    merged_into: int | None = None
    dropped: bool = False  # left the tracker's map unconfirmed (FrameResult.dropped): no longer published
    pending_shape: tuple | None = None  # (frame, T_world_box, extent, X̂_t): the tracker's box of this frame
    # bounded layers, the current static segment's priors in the graph: its latest robust summaries
    # and ``base``, the combined (non-robust) prior the older ones were folded into
    window: list = field(default_factory=list)
    base: FactorRecord | None = None

    @property
    def extent(self) -> np.ndarray:
        return self.extent_sum / max(self.extent_w, 1e-12)


@dataclass
class LayerUpdate:
    """What one :meth:`ObjectLayer.add_frame` call added."""

    records: list[FactorRecord] = field(default_factory=list)  # in the order they were added to the graph
    new_keys: list[int] = field(default_factory=list)  # keys whose initial value went into ``values``
    touched_keys: set[int] = field(default_factory=set)  # object keys with new factors
    observed_tracks: set[int] = field(default_factory=set)
    merged: list[tuple[int, int]] = field(default_factory=list)  # (kept, removed)
    dropped: list[tuple[int, int, str]] = field(default_factory=list)  # (frame, track, reason)
    # bounded layers: the combined priors that supersede older ones (remove those from the solver in the
    # same update), and the keys retired this frame (remove all their factors)
    folds: list["Fold"] = field(default_factory=list)
    retired: set[int] = field(default_factory=set)


@dataclass
class Fold:
    """A static segment's oldest robust summary folded into its combined prior:
    ``new`` replaces both ``old`` (``None`` for the first fold) and ``summary``."""

    new: FactorRecord
    old: FactorRecord | None
    summary: FactorRecord


@dataclass
class Shape:
    """The tracker's box of one graph key (:meth:`ObjectLayer.resolve_shapes`)."""

    frame: int  # the frame it was taken at
    T_input_box: np.ndarray  # o in the tracker's (input) world, axes labelled like the key
    extent: np.ndarray  # full side lengths, in those labels
    offset: np.ndarray  # T_key^-1 X(t) X̂_t^-1 o at the time it was taken


@dataclass
class MergeRecord:
    frame: int
    kept: int
    removed: int
    kept_key: int
    removed_key: int
    D: np.ndarray  # T_kept_removed (pure rotation)


class ObjectLayer:
    """Egograph's object factors inside a caller-owned GTSAM graph.

    >>> layer = ObjectLayer(cfg.backend, object_symbol="o", camera_key=lambda f: X(f))
    >>> graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    >>> layer.add_frame(result, graph, values)  # then isam.update(graph, values)

    ``camera_key=None``: trusted cameras (observations become priors on the
    object keys). ``motion_symbol=None``: moving nodes share ``object_symbol``.
    Feed the solver's estimates back with :meth:`set_poses` (the layer uses
    them to initialise new nodes and to relabel box axes at merges).

    ``bounded=True`` (egograph's ``online`` and ``online-slam`` estimators)
    keeps the graph and the layer the size of the map, whatever the sequence
    length:

    * (trusted cameras, where observations are summarised) each static segment has at most ``cfg.online_prior_window`` robust
      summary priors plus ONE combined prior: when a summary leaves the
      window it is folded into the combined prior (information-weighted, the
      first-order sum of :func:`summarise_poses`, with the Huber weight the
      summary has at the current estimate), which *replaces* both
      (``LayerUpdate.folds``: the caller removes them in the same update,
      iSAM2's ``removeFactorIndices``). The window keeps the robust kernel
      working on recent evidence (an early outlier is folded with the weight
      the majority gives it, not the full one);
    * ``cfg.retire_after`` frames after an object comes to rest, its past
      (earlier landmarks, the moving chain, tracks fused into them) is
      retired (``LayerUpdate.retired``: the caller removes every factor on
      those keys, then calls :meth:`drop_keys` once its solver no longer
      holds them, e.g. when they leave a fixed-lag window). Their last estimates were
      published when they were current; what stays is the object's present
      landmark with its own prior, which the weak random-walk links to the
      past barely constrained.
    """

    def __init__(
        self,
        cfg: BackendConfig | None = None,
        object_symbol: str = "o",
        motion_symbol: str | None = None,
        camera_key: Callable[[int], int] | None = None,
        keep_raw: bool = False,
        summarise: bool | None = None,
        bounded: bool = False,
    ) -> None:
        self.cfg = cfg or BackendConfig()
        self.keys = KeyScheme(object_symbol=object_symbol, motion_symbol=motion_symbol)
        self.camera_key = camera_key
        self.kernel = robust_kernel(self.cfg.robust_kernel, self.cfg.robust_k)
        # summaries are priors in the world frame: only with trusted cameras
        self.summarise = camera_key is None and summarise is not False
        self.every = max(1, int(self.cfg.static_obs_every if self.summarise else self.cfg.slam_obs_every))
        self.keep_raw = keep_raw
        self.bounded = bool(bounded)
        self.folding = self.bounded and self.summarise  # summaries fold into one combined prior
        self.window = max(1, int(self.cfg.online_prior_window))
        self.retire_after = max(0, int(self.cfg.retire_after)) if self.bounded else 0
        self._retire_due: list[tuple[int, int]] = []  # (frame, track): look at the track's past then
        self.tracks: dict[int, _Track] = {}
        self.poses: dict[int, np.ndarray] = {}  # last known pose of every key the layer created
        self.inserted: set[int] = set()  # keys whose initial value the solver has
        self.structure: list[FactorRecord] = []  # motion / link / fusion records, all of them
        self.raw: list[tuple] = []  # keep_raw: (frame, track, key, Z, T_world_camera, sigma_t, sigma_r, weight)
        self.merges: list[MergeRecord] = []
        self.dropped: list[tuple[int, int, str]] = []
        self.n_observations = 0
        self.shapes: dict[int, Shape] = {}  # graph key -> the tracker's box (resolve_shapes)
        # per static key, the frames of its observations and their translation information
        # w / sigma_t^2: where cameras are refined, its box moves with their mean correction
        self.obs_frames: dict[int, tuple[array, array]] = {}
        # ... and what :meth:`fold_obs_frames` summed of them once their cameras were final:
        # (sum w, sum w R_t, sum w t_t) of C_t = [R_t | t_t]
        self.obs_folded: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}

    # ------------------------------------------------------------------ API
    def add_frame(
        self,
        result: FrameResult,
        graph: gtsam.NonlinearFactorGraph | None,
        values: gtsam.Values | None,
        T_world_camera: np.ndarray | None = None,
    ) -> LayerUpdate:
        """Add the factors and new initial values of one frame's observations
        and merges to ``graph`` / ``values``. ``T_world_camera``: the camera
        pose to initialise new object nodes with (default the input pose)."""
        up = LayerUpdate()
        t = int(result.frame_index)
        T_wc = np.asarray(result.T_world_camera if T_world_camera is None else T_world_camera, dtype=np.float64)
        bad = is_valid_pose(T_wc, tol=1e-3)
        if bad is not None:
            for obs in result.observations:
                self._drop(up, t, obs.track_id, f"camera pose invalid ({bad})")
            return up
        problems = _frame_problems(result.observations, t)
        for obs, pb in zip(result.observations, problems):
            reason = pb or self._merged_away(obs)
            if reason is not None:
                self._drop(up, t, getattr(obs, "track_id", -1), reason)
                continue
            self.n_observations += 1
            self._observe(obs, t, int(result.timestamp_ns), T_wc, up)
            if not obs.moving and not (self.bounded and self.camera_key is None):  # only refined cameras read them
                self._add_obs_frame(self.tracks[int(obs.track_id)].key, obs, t)
        for m in result.merges:
            self._merge(int(m.kept_id), int(m.removed_id), t, up)
        for j in getattr(result, "dropped", None) or ():
            if int(j) in self.tracks:
                self.tracks[int(j)].dropped = True
        self._take_shapes(result, t, up.observed_tracks | {k for k, _ in up.merged})
        if self._retire_due:
            self._retire(t, up)
        self._emit(up, graph, values)
        return up

    def flush(self, graph: gtsam.NonlinearFactorGraph | None, values: gtsam.Values | None, frame: int | None = None) -> LayerUpdate:
        """Emit every pending summary (end of a run)."""
        up = LayerUpdate()
        for tr in self.tracks.values():
            if tr.buffer and tr.merged_into is None:
                self._flush_track(tr, up, tr.last_frame if frame is None else frame)
        self._emit(up, graph, values)
        return up

    def set_poses(self, poses: dict[int, np.ndarray]) -> None:
        """Feed solver estimates back (key -> 4x4)."""
        for k, T in poses.items():
            if k in self.poses:
                self.poses[k] = T

    def forget(self, keys) -> None:
        """The solver no longer holds ``keys`` (marginalised or dropped): the
        next factor on one of them re-inserts its initial value."""
        for k in keys:
            self.inserted.discard(k)

    def rollback(self, track_id: int, exists: Callable[[int], bool]) -> None:
        """Undo a track's state back to its last key the solver holds (after
        the solver rejected its factors); a track with no such key is removed."""
        tr = self.tracks.get(track_id)
        if tr is None:
            return
        tr.buffer.clear()
        while tr.history and not exists(tr.history[-1][1]):
            _, k, _ = tr.history.pop()
            self.inserted.discard(k)
        if not tr.history:
            del self.tracks[track_id]
            return
        f, k, mv = tr.history[-1]
        tr.key, tr.moving, tr.last_frame = k, mv, f
        kind, _, sub = self.keys.decode(k)
        if kind == "landmark":
            tr.segment = sub

    def drop_keys(self, keys) -> None:
        """Forget the bookkeeping of retired ``keys`` (the solver no longer holds them)."""
        for k in keys:
            self.poses.pop(k, None)
            self.shapes.pop(k, None)
            self.obs_frames.pop(k, None)
            self.obs_folded.pop(k, None)
            self.inserted.discard(k)

    def fold_obs_frames(self, before: int, correction: Callable[[np.ndarray], np.ndarray]) -> None:
        """Sum the observation frames ``< before`` of every static key into
        ``(Σ w, Σ w R_t, Σ w t_t)`` of their corrections ``C_t``: exact for the
        box-centre shift of :meth:`shaped` (linear in ``C_t``) once those
        cameras are final (left a fixed-lag window), and it keeps the per-key
        lists as short as the window."""
        for k, (frames, weights) in self.obs_frames.items():
            if not frames or frames[0] >= before:
                continue
            f = np.frombuffer(frames, dtype=np.int64)
            n = int(np.searchsorted(f, before)) if np.all(np.diff(f) >= 0) else None
            old = np.flatnonzero(f < before) if n is None else np.arange(n)
            w = np.frombuffer(weights, dtype=np.float64)[old]
            C = np.asarray(correction(f[old].astype(np.intp)), dtype=np.float64)
            W, SR, St = self.obs_folded.get(k, (0.0, np.zeros((3, 3)), np.zeros(3)))
            self.obs_folded[k] = (W + float(w.sum()), SR + np.einsum("n,nij->ij", w, C[:, :3, :3]),
                                  St + w @ C[:, :3, 3])
            keep = np.ones(len(f), dtype=bool)
            keep[old] = False
            self.obs_frames[k] = (array("q", f[keep].tolist()), array("d", np.frombuffer(weights)[keep].tolist()))

    def reject(self, rejected: list[FactorRecord], folds: list[Fold]) -> None:
        """The solver rejected ``rejected`` (a fault): undo their folds and take
        them out of the segments' windows (bounded layers)."""
        ids = {id(r) for r in rejected}
        if not ids:
            return
        for f in reversed(folds):
            tr = self.tracks.get(int(f.new.track)) if f.new.track is not None else None
            if id(f.new) in ids and tr is not None and tr.base is f.new:
                tr.base = f.old
                tr.window.insert(0, f.summary)
        for j in {r.track for r in rejected}:
            tr = self.tracks.get(int(j)) if j is not None else None
            if tr is not None:
                tr.window = [r for r in tr.window if id(r) not in ids]

    def resolve_shapes(self, camera_pose: Callable[[int], np.ndarray]) -> list[int]:
        """Attach the shapes taken this frame to their keys, once the solver's
        estimates are in :attr:`poses` (call after :meth:`set_poses`).
        ``camera_pose(frame)``: the camera's estimate X(t) (the input pose
        where cameras are trusted). The tracker's box ``o`` is relabelled to
        the axis permutation closest to the key's rotation (so the estimate
        the tracker adopts keeps the key's axis labels and its next
        observations are canonicalised consistently) and stored as it is (the
        tracker's world) with its offset from the key in the graph's world,
        ``T_key^-1 X(t) X̂_t^-1 o``. Returns the tracks whose shape changed."""
        from egograph.frontend.boxes import canonicalize_box
        from egograph.types import OrientedBox

        done = []
        for j, tr in self.tracks.items():
            if tr.pending_shape is None:
                continue
            f, T_ib, ext, T_in = tr.pending_shape
            tr.pending_shape = None
            T_key = self.poses.get(tr.key)
            if tr.merged_into is not None or T_key is None:
                continue
            B = np.asarray(camera_pose(f), dtype=np.float64) @ invert_pose(T_in) @ T_ib
            box = canonicalize_box(OrientedBox(B[:3, 3], B[:3, :3], ext), T_key[:3, :3])
            Q = B[:3, :3].T @ box.rotation  # the relabelling (a signed permutation), applied to o too
            T_ib = T_ib.copy()
            T_ib[:3, :3] = T_ib[:3, :3] @ Q
            B[:3, :3] = box.rotation
            self.shapes[tr.key] = Shape(f, T_ib, np.asarray(box.extent, dtype=np.float64), invert_pose(T_key) @ B)
            done.append(j)
        return done

    def shaped(self, key: int, T_key: np.ndarray, extent: np.ndarray, covariance: np.ndarray | None = None,
               correction: Callable[[np.ndarray], np.ndarray] | None = None,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(T_world_box, extent, covariance)`` of graph key ``key`` at the
        estimate ``T_key``.

        * static landmark with a shape: the tracker's box ``o``. Where cameras
          are variables, ``correction(frames)`` gives ``C_t = X(t) X̂_t^-1``
          (n, 4, 4) and the box centre c moves by the information-weighted
          mean correction of the frames that observed it,
          ``δ = Σ w_t (C_t c - c) / Σ w_t`` (``w_t = w / sigma_t^2``): the
          cloud was lifted with all of those cameras, not only the last;
        * a moving node with a shape: the box rigidly attached to the node,
          ``T_key ∘ offset``;
        * no shape: ``(T_key, extent, covariance)`` unchanged.

        The 6x6 covariance (rotation, translation) is carried into the box
        frame with the adjoint, ``Ad(T_key_box^-1) Σ Ad(T_key_box^-1)^T``."""
        sh = self.shapes.get(key)
        if sh is None:
            return T_key, extent, covariance
        T_key = np.asarray(T_key, dtype=np.float64)
        if self.keys.decode(key)[0] == "landmark":
            B = sh.T_input_box.copy()
            fw = self.obs_frames.get(key)
            folded = self.obs_folded.get(key)
            if correction is not None and ((fw is not None and fw[0]) or folded is not None):
                c = B[:3, 3]
                W, SR, St = folded if folded is not None else (0.0, np.zeros((3, 3)), np.zeros(3))
                shift = SR @ c + St - W * c  # Σ w (C_t c - c) of the folded frames
                if fw is not None and fw[0]:
                    C = np.asarray(correction(np.asarray(fw[0], dtype=np.intp)), dtype=np.float64)
                    w = np.asarray(fw[1], dtype=np.float64)
                    moved = np.einsum("nij,j->ni", C[:, :3, :3], c) + C[:, :3, 3]
                    shift = shift + w @ (moved - c)
                    W = W + float(w.sum())
                B[:3, 3] = c + shift / W
            off = invert_pose(T_key) @ B
        else:
            off = sh.offset
            B = T_key @ off
        if covariance is not None:
            A = gtsam.Pose3(invert_pose(off)).AdjointMap()
            covariance = A @ np.asarray(covariance) @ A.T
        return B, sh.extent.copy(), covariance

    # ------------------------------------------------------------- queries
    def alive_tracks(self) -> list[int]:
        """The tracks the map still holds: neither merged away nor dropped unconfirmed."""
        return [j for j, tr in self.tracks.items() if tr.merged_into is None and not tr.dropped]

    def current_key(self, track_id: int) -> int:
        return self.tracks[self.resolve(track_id)].key

    def resolve(self, track_id: int) -> int:
        """The track a (possibly merged) track id lives on as."""
        seen = 0
        while track_id in self.tracks and self.tracks[track_id].merged_into is not None and seen < 1000:
            track_id = self.tracks[track_id].merged_into  # type: ignore[assignment]
            seen += 1
        return track_id

    def extent(self, track_id: int) -> np.ndarray:
        return self.tracks[self.resolve(track_id)].extent.copy()

    def is_moving(self, track_id: int) -> bool:
        return self.tracks[self.resolve(track_id)].moving

    def object_keys(self) -> set[int]:
        return set(self.poses)

    # ------------------------------------------------------------ internals
    def _take_shapes(self, result: FrameResult, t: int, ids: set[int]) -> None:
        """The tracker's box of every track observed in this frame (its
        ``TrackState.box``, BOX_PCA of the accumulated points: a tracker
        adopts the back end's estimate only until the track's points next
        change), in the tracker's world (that of the input camera ``X̂_t``).
        ``ids``: the tracks observed or fused this frame."""
        states = [s for s in (result.tracks or ()) if s.visible and s.track_id in ids and s.track_id in self.tracks
                  and self.tracks[s.track_id].merged_into is None]
        if not states:
            return
        T_in = np.asarray(result.T_world_camera, dtype=np.float64)
        poses = np.stack([s.box.pose for s in states])
        ext = np.stack([np.asarray(s.box.extent, dtype=np.float64) for s in states])
        ok = np.isfinite(poses).all(axis=(1, 2)) & np.isfinite(ext).all(axis=1) & (ext > 0).all(axis=1)
        for s, T, e, good in zip(states, poses, ext, ok):
            if good:
                self.tracks[s.track_id].pending_shape = (t, T, e, T_in)

    def _add_obs_frame(self, key: int, obs: Observation, t: int) -> None:
        """Record frame ``t`` and the translation information of a static observation of ``key``."""
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            w = float(np.float64(obs.weight) / np.float64(obs.sigma_t) ** 2)
        if not np.isfinite(w) or w <= 0:
            return
        frames, weights = self.obs_frames.setdefault(key, (array("q"), array("d")))
        frames.append(t)
        weights.append(w)

    def _merged_away(self, obs: Observation) -> str | None:
        tr = self.tracks.get(int(obs.track_id))
        if tr is not None and tr.merged_into is not None:
            return f"track {obs.track_id} was merged into {tr.merged_into}"
        return None

    def _drop(self, up: LayerUpdate, t: int, j: int, reason: str) -> None:
        log.warning("frame %d, track %s: observation dropped: %s", t, j, reason)
        up.dropped.append((t, j, reason))
        self.dropped.append((t, j, reason))

    def _new_key(self, key: int, T: np.ndarray, up: LayerUpdate) -> None:
        self.poses[key] = T

    def _obs_record(self, key: int, obs: Observation, t: int, T_wc: np.ndarray, T_wo: np.ndarray,
                    sigma_t: float | None = None, sigma_r: float | None = None, weight: float | None = None,
                    n: int = 1) -> FactorRecord:
        st = obs.sigma_t if sigma_t is None else sigma_t
        sr = obs.sigma_r if sigma_r is None else sigma_r
        w = obs.weight if weight is None else weight
        s = pose_sigmas(st, sr, w)
        if self.camera_key is None:
            return FactorRecord("object_prior", (key,), T_wo, s, True, t, obs.track_id, weight=n)
        Z = np.asarray(obs.T_camera_object, dtype=np.float64)
        return FactorRecord("object_obs", (self.camera_key(t), key), Z, s, True, t, obs.track_id, weight=n)

    def _observe(self, obs: Observation, t: int, t_ns: int, T_wc: np.ndarray, up: LayerUpdate) -> None:
        j = int(obs.track_id)
        Z = np.asarray(obs.T_camera_object, dtype=np.float64)
        T_wo = T_wc @ Z
        up.observed_tracks.add(j)
        tr = self.tracks.get(j)
        ew = float(obs.weight) * max(int(obs.num_points), 1)
        if tr is None:
            key = self.keys.moving(j, t) if obs.moving else self.keys.landmark(j, 0)
            tr = _Track(j, bool(obs.moving), key, first_frame=t, last_frame=t, last_ns=t_ns)
            self.tracks[j] = tr
            tr.history.append((t, key, tr.moving))
            self._new_key(key, T_wo, up)
            rec = self._obs_record(key, obs, t, T_wc, T_wo)
            up.records.append(rec)
            if not tr.moving:
                tr.n_graph = tr.n_seen = 1
                tr.window = [rec]
        elif not obs.moving and not tr.moving:
            tr.n_seen += 1
            if self.summarise:
                tr.buffer.append((t, T_wo, float(obs.sigma_t), float(obs.sigma_r), float(obs.weight), obs))
                if len(tr.buffer) >= min(self.every, max(1, tr.n_graph)):
                    self._flush_track(tr, up, t)
            elif tr.n_seen <= 3 or tr.n_seen % self.every == 0:
                up.records.append(self._obs_record(tr.key, obs, t, T_wc, T_wo))
                tr.n_graph += 1
        elif obs.moving:
            dt = max(t_ns - tr.last_ns, 0) * 1e-9
            if tr.moving and tr.last_frame == t:  # a second observation of this node
                up.records.append(self._obs_record(tr.key, obs, t, T_wc, T_wo))
            else:
                if not tr.moving and tr.buffer:
                    self._flush_track(tr, up, t)
                prev = tr.key
                key = self.keys.moving(j, t)
                self._new_key(key, T_wo, up)
                kind = "motion" if tr.moving else "link"
                rw = random_walk_sigmas(self.cfg.motion_sigma_t, self.cfg.motion_sigma_r, dt)
                rec = FactorRecord(kind, (prev, key), np.eye(4), rw, False, t, j)
                up.records.append(rec)
                self.structure.append(rec)
                up.records.append(self._obs_record(key, obs, t, T_wc, T_wo))
                tr.key, tr.moving, tr.window, tr.base = key, True, [], None
                tr.history.append((t, key, True))
        else:  # it stopped: a new static landmark, linked to the last moving node
            dt = max(t_ns - tr.last_ns, 0) * 1e-9
            prev = tr.key
            tr.segment += 1
            key = self.keys.landmark(j, tr.segment)
            self._new_key(key, T_wo, up)
            rw = random_walk_sigmas(self.cfg.motion_sigma_t, self.cfg.motion_sigma_r, dt)
            rec = FactorRecord("link", (prev, key), np.eye(4), rw, False, t, j)
            up.records.append(rec)
            self.structure.append(rec)
            rec = self._obs_record(key, obs, t, T_wc, T_wo)
            up.records.append(rec)
            tr.key, tr.moving, tr.window, tr.base = key, False, [rec], None
            tr.n_graph = tr.n_seen = 1
            tr.history.append((t, key, False))
            if self.retire_after:
                self._retire_due.append((t + self.retire_after, j))
        tr.last_frame, tr.last_ns = t, t_ns
        if self.keep_raw:
            self.raw.append((t, j, tr.key, Z, T_wc, float(obs.sigma_t), float(obs.sigma_r), float(obs.weight)))
        tr.extent_sum += ew * np.asarray(obs.extent, dtype=np.float64)
        tr.extent_w += ew

    def _flush_track(self, tr: _Track, up: LayerUpdate, t: int) -> None:
        buf, tr.buffer = tr.buffer, []
        if not buf:
            return
        if len(buf) == 1:
            f, T_wo, st, sr, w, obs = buf[0]
            rec = self._obs_record(tr.key, obs, f, None, T_wo)
        else:
            T = np.stack([b[1] for b in buf])
            k = self.cfg.robust_k if self.kernel is not None else None
            T_mean, st, sr, n_eff = summarise_poses(
                T, np.array([b[2] for b in buf]), np.array([b[3] for b in buf]), np.array([b[4] for b in buf]), k
            )
            rec = FactorRecord("object_prior", (tr.key,), T_mean, pose_sigmas(st, sr), True, buf[-1][0],
                               tr.track_id, weight=len(buf))
        up.records.append(rec)
        tr.n_graph += len(buf)
        if self.folding:
            tr.window.append(rec)
            while len(tr.window) > self.window:
                self._fold(tr, tr.window.pop(0), up)

    def _fold(self, tr: _Track, summary: FactorRecord, up: LayerUpdate) -> None:
        """Fold ``summary`` into the segment's combined prior, with the Huber
        weight it has at the current estimate of the key."""
        w = 1.0
        T_est = self.poses.get(tr.key)
        if self.kernel is not None and T_est is not None:
            w = huber_weight(T_est, summary, self.cfg.robust_k)
        new = fuse_priors(tr.base, summary, w)
        up.folds.append(Fold(new, tr.base, summary))
        up.records.append(new)
        tr.base = new

    def _past_keys(self, j: int, include_last: bool) -> set[int]:
        """The keys of track ``j``'s history (all, or all but its present
        key) and of the tracks fused into one of them."""
        tr = self.tracks.get(j)
        if tr is None:
            return set()
        keys = {k for _, k, _ in (tr.history if include_last else tr.history[:-1])}
        for m in self.merges:
            if m.kept == j and m.kept_key in keys:
                keys |= self._past_keys(m.removed, include_last=True)
        return keys

    def _retire(self, t: int, up: LayerUpdate) -> None:
        """Retire the past of the tracks at rest for ``retire_after`` frames
        (bounded layers, see the class docstring): their keys go to
        ``up.retired`` and out of the layer's bookkeeping."""
        due = sorted({j for f, j in self._retire_due if f <= t})
        self._retire_due = [(f, j) for f, j in self._retire_due if f > t]
        keys: set[int] = set()
        for j in due:
            tr = self.tracks.get(j)
            if tr is None or (tr.moving and tr.merged_into is None):
                continue  # gone, or moving again: its next stop schedules it anew
            if tr.merged_into is None and tr.history and tr.history[-1][0] > t - self.retire_after:
                continue  # it moved and stopped again since: that stop has its own date (and its link is pending)
            keys |= self._past_keys(j, include_last=False)
        if not keys:
            return
        for tr in self.tracks.values():
            if any(k in keys for _, k, _ in tr.history):
                tr.history = [h for h in tr.history if h[1] not in keys]
        self.structure = [r for r in self.structure if not any(k in keys for k in r.keys)]
        up.retired |= keys  # the caller drops them from its solver, then calls drop_keys
        log.debug("frame %d: retired %d keys of tracks %s", t, len(keys), due)

    def link(self, kept: int, removed: int, t: int, up: LayerUpdate, sigmas: np.ndarray, kind: str = "loop") -> bool:
        """A loop closure: track ``removed`` (a re-identified copy) is fused
        into ``kept`` with a robust ``Between(kept, removed, D)`` of ``sigmas``
        (its observation frames stay its own: the tracker moves its points onto
        the map). Returns whether the link was made."""
        n = len(self.merges)
        self._merge(kept, removed, t, up, kind=kind, sigmas=np.asarray(sigmas, dtype=np.float64), robust=True)
        return len(self.merges) > n

    def _merge(self, kept: int, removed: int, t: int, up: LayerUpdate, kind: str = "fusion",
               sigmas: np.ndarray | None = None, robust: bool = False) -> None:
        kept, removed = self.resolve(kept), self.resolve(removed)
        if kept == removed:
            return
        if kept in self.tracks and removed not in self.tracks:
            # a track born and fused in the same frame: the tracker handed its
            # observation to the kept track, so there is nothing to fuse
            log.debug("frame %d: merge %d <- %d: track %d never reached the graph", t, kept, removed, removed)
            return
        if kept not in self.tracks:
            log.warning("frame %d: merge %d <- %d ignored: track %d has no observation", t, kept, removed, kept)
            self.dropped.append((t, kept, "merge of an unknown track"))
            return
        tk, tr = self.tracks[kept], self.tracks[removed]
        for x in (tk, tr):
            if x.buffer:
                self._flush_track(x, up, t)
        Tk, Tr = self.poses[tk.key], self.poses[tr.key]
        D = np.eye(4)
        D[:3, :3] = closest_axis_permutation(Tk[:3, :3], Tr[:3, :3])
        s = np.full(6, float(self.cfg.fusion_sigma)) if sigmas is None else sigmas
        rec = FactorRecord(kind, (tk.key, tr.key), D, s, robust, t, kept)
        up.records.append(rec)
        self.structure.append(rec)
        self.merges.append(MergeRecord(t, kept, removed, tk.key, tr.key, D))
        # extents: the removed track's, relabelled into the kept frame
        tk.extent_sum += np.abs(D[:3, :3]) @ tr.extent_sum
        tk.extent_w += tr.extent_w
        fw = self.obs_frames.get(tr.key) if kind == "fusion" else None
        if fw is not None and not tk.moving:  # the kept landmark's points now include the removed one's
            kf, kw = self.obs_frames.setdefault(tk.key, (array("q"), array("d")))
            kf.extend(fw[0])
            kw.extend(fw[1])
            fo = self.obs_folded.get(tr.key)
            if fo is not None:
                W, SR, St = self.obs_folded.get(tk.key, (0.0, np.zeros((3, 3)), np.zeros(3)))
                self.obs_folded[tk.key] = (W + fo[0], SR + fo[1], St + fo[2])
        tk.n_graph += tr.n_graph
        tk.first_frame = min(tk.first_frame, tr.first_frame)
        tr.merged_into = kept
        up.merged.append((kept, removed))
        up.touched_keys.update((tk.key, tr.key))

    def _emit(self, up: LayerUpdate, graph: gtsam.NonlinearFactorGraph | None, values: gtsam.Values | None) -> None:
        """Factors into ``graph``, new initial values into ``values`` (both
        ``None``: only ``up.records`` / ``up.new_keys``, for a caller that
        builds the factors itself)."""
        for rec in up.records:
            for k in rec.keys:
                if k in self.poses and k not in self.inserted:
                    if values is not None:
                        values.insert(k, gtsam.Pose3(self.poses[k]))
                    self.inserted.add(k)
                    up.new_keys.append(k)
                if k in self.poses:
                    up.touched_keys.add(k)
            if graph is not None:
                graph.add(to_factor(rec, self.kernel))


def huber_weight(T: np.ndarray, rec: FactorRecord, k: float) -> float:
    """The Huber weight ``min(1, k / r)`` of the isotropic Pose3 prior ``rec``
    at the pose ``T``, ``r`` its whitened distance (chordal angle / sigma_r,
    translation / sigma_t)."""
    s = np.asarray(rec.sigmas, dtype=np.float64)
    M = np.asarray(rec.measurement, dtype=np.float64)
    ang = np.linalg.norm(T[:3, :3] - M[:3, :3]) / np.sqrt(2.0)  # chordal ~ angle
    r = float(np.hypot(np.linalg.norm(T[:3, 3] - M[:3, 3]) / s[3], ang / s[0]))
    return min(1.0, k / max(r, 1e-12))


def fuse_priors(base: FactorRecord | None, summary: FactorRecord, w: float = 1.0) -> FactorRecord:
    """One prior with the information of the isotropic Pose3 priors ``base``
    and ``summary`` (``w`` scales the summary's): the information-weighted
    mean pose of :func:`summarise_poses` with ``sigma' = (sigma_b^-2 +
    w sigma_s^-2)^-1/2`` for translation and rotation; ``weight`` counts the
    observations of both. The result is NOT robust: a kernel on a prior that
    holds hundreds of observations would scale all of them down together as
    soon as anything else (a fusion) pulled the estimate by a few of its
    tiny sigmas; outliers are handled by ``w`` when a summary is folded."""
    recs = [summary] if base is None else [base, summary]
    ws = np.array([w] if base is None else [1.0, w])
    s = np.stack([np.asarray(r.sigmas, dtype=np.float64) for r in recs])
    T, st, sr, _ = summarise_poses(np.stack([r.measurement for r in recs]), s[:, 3], s[:, 0], ws, None)
    return FactorRecord("object_prior", summary.keys, T, pose_sigmas(st, sr), False, summary.frame, summary.track,
                        weight=sum(r.weight for r in recs))


def raw_records(layer: ObjectLayer, camera_key: Callable[[int], int] | None, cameras: np.ndarray | None = None,
                ) -> list[FactorRecord]:
    """Per-observation records of a ``keep_raw`` layer (the offline batch):
    priors ``T_world_camera ∘ Z`` (``cameras`` overrides the input poses,
    e.g. with refined ones) or ``Between(camera_key(t), key, Z)``."""
    if not layer.raw:
        return []
    frames = np.array([r[0] for r in layer.raw])
    Z = np.stack([r[3] for r in layer.raw])
    sig = np.array([[r[5], r[6], r[7]] for r in layer.raw])
    s = np.repeat(sig[:, [1, 0]] / np.sqrt(sig[:, 2:3]), 3, axis=1)  # [r r r t t t] / sqrt(w)
    if camera_key is None:
        Twc = np.stack([r[4] for r in layer.raw]) if cameras is None else np.asarray(cameras)[frames]
        M = np.einsum("nij,njk->nik", Twc, Z)
        return [FactorRecord("object_prior", (r[2],), M[i], s[i], True, r[0], r[1]) for i, r in enumerate(layer.raw)]
    return [FactorRecord("object_obs", (camera_key(r[0]), r[2]), Z[i], s[i], True, r[0], r[1])
            for i, r in enumerate(layer.raw)]


__all__ = ["ObjectLayer", "LayerUpdate", "MergeRecord", "Shape", "Fold", "fuse_priors", "huber_weight", "raw_records"]
