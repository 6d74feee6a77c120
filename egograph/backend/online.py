"""``online``: iSAM2 over the object map with trusted (constant) cameras."""

from __future__ import annotations

import logging
from collections import Counter

import gtsam
import numpy as np

from egograph.backend.base import (OBJECT_KEYS, Faults, FinalEstimate, graph_summary, guarded_update, layer_stats,
                                   publish_estimates)
from egograph.backend.layer import Fold, LayerUpdate, ObjectLayer
from egograph.config import Config
from egograph.geometry import is_valid_pose
from egograph.observations import FrameResult, ObjectEstimate
from factors.records import FactorRecord, to_factor

log = logging.getLogger("egograph.backend")


def isam2_params(cfg) -> gtsam.ISAM2Params:
    p = gtsam.ISAM2Params()
    p.setRelinearizeThreshold(float(cfg.backend.relinearize_threshold))
    p.relinearizeSkip = 1
    # check for relinearisation only in the cliques the new factors touch:
    # objects are (mostly) independent, so a full check is O(map) per frame
    p.enablePartialRelinearizationCheck = True
    return p


class CameraTrack:
    """The input trajectory (and, where cameras are variables, its refinement),
    grown one frame at a time; invalid input poses fall back to the last good one."""

    def __init__(self) -> None:
        self._T = np.zeros((0, 4, 4))
        self.n = 0
        self.invalid: list[int] = []

    def set(self, frame: int, T: np.ndarray) -> np.ndarray:
        T = np.asarray(T, dtype=np.float64)
        if frame >= len(self._T):
            grow = max(frame + 1, 2 * len(self._T), 64)
            new = np.tile(np.eye(4), (grow, 1, 1))
            new[: len(self._T)] = self._T
            self._T = new
        self._T[frame] = T
        self.n = max(self.n, frame + 1)
        return T

    def add_input(self, frame: int, T: np.ndarray) -> tuple[np.ndarray, bool]:
        bad = is_valid_pose(np.asarray(T, dtype=np.float64), tol=1e-3)
        if bad is not None:
            log.warning("frame %d: input camera pose invalid (%s): using the previous one", frame, bad)
            self.invalid.append(frame)
            T = self._T[frame - 1] if 0 < frame <= len(self._T) else np.eye(4)
            return self.set(frame, T), False
        return self.set(frame, T), True

    def __getitem__(self, frame: int) -> np.ndarray:
        return self._T[frame]

    def array(self) -> np.ndarray:
        return self._T[: self.n].copy()

    def take(self, frames: np.ndarray) -> np.ndarray:
        """The poses of ``frames`` (n, 4, 4) (identity for frames never set)."""
        return self._T[np.asarray(frames, dtype=np.intp)]


class OnlineEstimator:
    """iSAM2 with constant cameras: each observation is a prior ``X̂_t ∘ Z`` on
    its object key, so only the keys that get new factors are re-eliminated.

    :meth:`update` returns the estimates of the objects observed this frame
    and of every object whose key got a factor (summaries, merges), each
    reported as its key's shape (:meth:`ObjectLayer.shaped`);
    :attr:`estimates` always holds the whole map. Covariances are iSAM2
    marginals of the keys with new factors (cached otherwise).

    With ``backend.online_bounded`` (the default) the graph stays the size of
    the map (:class:`ObjectLayer` ``bounded``): a landmark's combined prior
    replaces its previous one, and an object's retired past leaves iSAM2, both
    through ``ISAM2.update(..., removeFactorIndices)``; iSAM2 drops variables
    left without factors. :attr:`live` maps iSAM2's factor slots to the
    records they hold (what a rebuild after a fault re-adds).
    """

    mode = "online"

    def __init__(self, cfg: Config, keep_raw: bool = False) -> None:
        self.cfg = cfg
        self.keys = OBJECT_KEYS
        self.layer = ObjectLayer(cfg.backend, object_symbol="l", motion_symbol="o", camera_key=None, keep_raw=keep_raw,
                                 bounded=bool(cfg.backend.online_bounded) and not keep_raw)
        self.isam = gtsam.ISAM2(isam2_params(cfg))
        self.live: dict[int, FactorRecord] = {}  # iSAM2 factor index -> record, in insertion order
        self._slot: dict[int, int] = {}  # id(record) -> its index in iSAM2
        self._folds: dict[int, Fold] = {}  # id(new combined prior) -> its fold (this update)
        self.added: Counter = Counter()  # factors added over the run, per kind
        self.cams = CameraTrack()
        self.estimates: dict[int, ObjectEstimate] = {}
        self._cov: dict[int, np.ndarray] = {}
        self.faults = Faults()
        self.timing_frames = 0

    # -------------------------------------------------------------- frames
    def update(self, result: FrameResult) -> dict[int, ObjectEstimate]:
        t = int(result.frame_index)
        T_wc, ok = self.cams.add_input(t, result.T_world_camera)
        if not ok:
            result = _with_pose(result, T_wc)
        up = self.layer.add_frame(result, None, None, T_world_camera=T_wc)
        return self._commit(t, up)

    @property
    def records(self) -> list[FactorRecord]:
        """The factors the graph holds now, in the order they were added."""
        return list(self.live.values())

    def _commit(self, t: int, up: LayerUpdate) -> dict[int, ObjectEstimate]:
        if up.retired:
            self._remove_keys(t, up.retired)
        if up.records:
            self._folds = {id(f.new): f for f in up.folds}
            accepted, dropped = guarded_update(
                t, up.records, up.new_keys, lambda k: self.layer.poses[k], self._apply, self._rebuild,
                self.layer.kernel, self.faults, self.keys.track_of,
            )
            self._folds = {}
            self.added.update(r.kind for r in accepted)
            if dropped:
                ok = {id(r) for r in accepted}
                self.layer.reject([r for r in up.records if id(r) not in ok], up.folds)
            for j in dropped:
                if j is not None:
                    self.layer.rollback(j, self._exists)
            if dropped:
                self.layer.forget([k for k in up.new_keys if not self._exists(k)])
        return self._read(up)

    def _apply(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, pending: list[FactorRecord]) -> None:
        """One iSAM2 update with ``pending``'s factors, removing the priors they supersede."""
        folds = [self._folds[id(r)] for r in pending if id(r) in self._folds]
        old = [o for f in folds for o in (f.old, f.summary) if o is not None]
        remove = [self._slot[id(o)] for o in old if id(o) in self._slot]
        res = self.isam.update(graph, values, remove)
        for k in values.keys():
            if not np.all(np.isfinite(self.isam.calculateEstimatePose3(k).matrix())):
                raise RuntimeError(f"non-finite estimate near variable {k}")
        for i in remove:
            del self._slot[id(self.live.pop(i))]
        self._register(pending, res)

    def _register(self, recs: list[FactorRecord], res) -> None:
        for r, i in zip(recs, res.getNewFactorsIndices(), strict=True):
            self.live[int(i)] = r
            self._slot[id(r)] = int(i)

    def _remove_keys(self, t: int, keys: set[int]) -> None:
        """Take every factor on ``keys`` (retired by the layer) out of iSAM2."""
        idx = [i for i, r in self.live.items() if any(k in keys for k in r.keys)]
        for i in idx:
            del self._slot[id(self.live.pop(i))]
        for k in keys:
            self._cov.pop(k, None)
        self.layer.drop_keys(keys)
        if not idx:
            return
        try:
            self.isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), idx)
        except RuntimeError as e:
            msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            log.error("frame %d: removing %d retired factors failed (%s): rebuilding the graph", t, len(idx), msg)
            self.faults.solver.append((t, msg))
            self._rebuild()

    def _exists(self, key: int) -> bool:
        return bool(self.isam.valueExists(key))

    def _rebuild(self) -> None:
        """A fresh iSAM2 from the accepted factors, at the last good estimates."""
        self.isam = gtsam.ISAM2(isam2_params(self.cfg))
        recs = list(self.live.values())
        self.live, self._slot = {}, {}
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        keys = set()
        for rec in recs:
            graph.add(to_factor(rec, self.layer.kernel))
            keys.update(rec.keys)
        for k in sorted(keys):
            values.insert(k, gtsam.Pose3(self.layer.poses[k]))
        self.layer.inserted = set(keys)
        if graph.size():
            self._register(recs, self.isam.update(graph, values))

    def _read(self, up: LayerUpdate) -> dict[int, ObjectEstimate]:
        tracks = {self.layer.resolve(j) for j in up.observed_tracks}
        tracks.update(self.keys.track_of(k) for k in up.touched_keys)
        for kept, removed in up.merged:
            self.estimates.pop(removed, None)
        poses: dict[int, np.ndarray] = {}
        covs: dict[int, np.ndarray | None] = {}
        want_cov = self.cfg.backend.covariances
        for j in tracks:
            if j is None or j not in self.layer.tracks:
                continue
            j = self.layer.resolve(j)
            tr = self.layer.tracks[j]
            if not self._exists(tr.key):
                continue
            poses[tr.key] = self.isam.calculateEstimatePose3(tr.key).matrix()
            cov = self._cov.get(tr.key)
            if want_cov and (cov is None or tr.key in up.touched_keys):
                cov = self._marginal(tr.key)
            covs[j] = cov
        return publish_estimates(self.layer, poses, covs, self.camera_pose, self.estimates)

    def _marginal(self, key: int) -> np.ndarray | None:
        try:
            c = np.asarray(self.isam.marginalCovariance(key))
        except RuntimeError as e:
            log.warning("marginal covariance of %s failed: %s", gtsam.DefaultKeyFormatter(key), str(e).strip()[:80])
            return None
        self._cov[key] = c
        return c

    def camera_pose(self, frame_index: int) -> np.ndarray:
        return self.cams[frame_index].copy()

    # ----------------------------------------------------------------- end
    def flush(self) -> dict[int, ObjectEstimate]:
        up = self.layer.flush(None, None)
        return self._commit(max(self.cams.n - 1, 0), up)

    def finalize(self) -> FinalEstimate:
        self.flush()
        values = self.isam.calculateEstimate()
        objects: dict[int, ObjectEstimate] = {}
        poses = {}
        for j in self.layer.alive_tracks():
            tr = self.layer.tracks[j]
            if not values.exists(tr.key):
                continue
            T = values.atPose3(tr.key).matrix()
            poses[tr.key] = T
            cov = self._marginal(tr.key) if self.cfg.backend.covariances else None
            objects[j] = ObjectEstimate(j, *self.layer.shaped(tr.key, T, tr.extent, cov), tr.moving)
        self.layer.set_poses(poses)
        self.estimates = dict(objects)
        return FinalEstimate(objects=objects, cameras=self.cams.array(), per_frame=None, stats=self.stats())

    def stats(self) -> dict:
        s = graph_summary(self.records)  # the graph now
        s.update(
            factors_added=dict(self.added),
            mode=self.mode,
            **layer_stats(self.layer, self.faults, self.cams.invalid),
        )
        return s

    def graph(self) -> gtsam.NonlinearFactorGraph:
        """The factors iSAM2 holds (for export)."""
        return self.isam.getFactorsUnsafe()


def _with_pose(result: FrameResult, T: np.ndarray) -> FrameResult:
    from dataclasses import replace

    return replace(result, T_world_camera=T)
