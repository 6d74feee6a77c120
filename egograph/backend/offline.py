"""``offline``: the online pass for the tracker, then one batch
Levenberg-Marquardt over the whole sequence at :meth:`finalize`.

The batch graph has one factor per observation (not the online summaries),
the moving chains and links, and - with ``optimize_cameras_offline`` - every
camera X(t) with its input prior and odometry. Fusions are re-pointed: a
removed static landmark's factors are rewritten onto the kept one (with the
box-axis relabelling ``D``, ``T_removed = T_kept D``), so one key carries
both histories. Per-frame estimates are re-derived from the smoothed graph
(moving objects follow their smoothed nodes).
"""

from __future__ import annotations

import bisect
import logging
from collections.abc import Sequence

import gtsam
import numpy as np

from egograph.backend.base import OBJECT_KEYS, FinalEstimate, graph_summary
from egograph.backend.layer import ObjectLayer, raw_records
from egograph.backend.online import OnlineEstimator
from egograph.backend.slam import OnlineSlamEstimator
from egograph.config import Config
from egograph.geometry import invert_pose
from egograph.observations import FrameResult, ObjectEstimate
from factors.noise import pose_sigmas, trajectory_noise
from factors.records import FactorRecord, NoiseCache, to_factor

log = logging.getLogger("egograph.backend")


def repoint(records: list[FactorRecord], alias: dict[int, tuple[int, np.ndarray]]) -> list[FactorRecord]:
    """Rewrite records that touch an aliased key ``r -> (k, D)`` (meaning
    ``T_r = T_k D``) onto ``k``: a prior ``M`` becomes ``M D^-1``,
    ``Between(a, r, Z)`` becomes ``Between(a, k, Z D^-1)`` and
    ``Between(r, b, Z)`` becomes ``Between(k, b, D Z)``. Sigmas are isotropic
    per block, so they are unchanged by the rotation ``D``. Factors whose two
    keys collapse onto one (the fusion itself) are dropped."""
    out = []
    for rec in records:
        if not any(k in alias for k in rec.keys):
            out.append(rec)
            continue
        M = np.asarray(rec.measurement)
        if len(rec.keys) == 1:
            k, D = alias[rec.keys[0]]
            out.append(rec.replaced((k,), M @ invert_pose(D)))
            continue
        a, b = rec.keys
        if a in alias:
            a, Da = alias[a]
            M = Da @ M
        if b in alias:
            b, Db = alias[b]
            M = M @ invert_pose(Db)
        if a == b:
            continue
        out.append(rec.replaced((a, b), M))
    return out


def merge_aliases(layer: ObjectLayer) -> dict[int, tuple[int, np.ndarray]]:
    """``removed key -> (kept key, D)`` for every static-static fusion,
    resolved transitively (a kept landmark that is later removed itself)."""
    alias: dict[int, tuple[int, np.ndarray]] = {}
    for m in layer.merges:
        kinds = (layer.keys.decode(m.kept_key)[0], layer.keys.decode(m.removed_key)[0])
        if kinds == ("landmark", "landmark"):
            alias[m.removed_key] = (m.kept_key, m.D)

    def resolve(k: int, D: np.ndarray, depth: int = 0) -> tuple[int, np.ndarray]:
        if k in alias and depth < 100:
            k2, D2 = alias[k]
            return resolve(k2, D2 @ D, depth + 1)
        return k, D

    return {r: resolve(k, D) for r, (k, D) in alias.items()}


class PerFrameEstimates(Sequence):
    """``per_frame[t]``: ``{track_id: ObjectEstimate}`` at frame t, built on
    access from the smoothed values (a static segment's estimate object is
    shared by all its frames). Every track that exists at t is present,
    merged-away tracks up to their last frame, with the fused estimate."""

    def __init__(self, n: int, tracks: dict[int, tuple[list[int], list[ObjectEstimate], int, int]]) -> None:
        self.n = n
        self.tracks = tracks  # j -> (frames of history entries, estimates, first frame, last frame or -1)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, t):  # type: ignore[override]
        if isinstance(t, slice):
            return [self[i] for i in range(*t.indices(self.n))]
        if t < 0:
            t += self.n
        if not 0 <= t < self.n:
            raise IndexError(t)
        out = {}
        for j, (frames, ests, first, last) in self.tracks.items():
            if t < first or (last >= 0 and t > last):
                continue
            i = max(bisect.bisect_right(frames, t) - 1, 0)
            out[j] = ests[i]
        return out



def per_frame_estimates(layer: ObjectLayer, poses: dict[int, np.ndarray], covs: dict | None, n: int,
                        alias: dict | None = None, correction=None) -> PerFrameEstimates:
    """Every track's estimate at every frame it has a key for, from the solved
    key poses ``poses`` and marginals ``covs`` (of ``alias``-resolved keys;
    none for moving nodes), shaped by the layer (``correction``: the input's
    camera correction, where the cameras were refined)."""
    alias = alias or {}
    covs = covs or {}
    tracks = {}
    for j, tr in layer.tracks.items():
        frames, ests = [], []
        ext = layer.extent(j)
        for f, k, mv in tr.history:
            if k not in poses:
                continue
            frames.append(f)
            kk = alias.get(k, (k, None))[0]
            T, e, c = layer.shaped(k, poses[k], ext, covs.get(kk) if not mv else None, correction)
            ests.append(ObjectEstimate(j, T, e, c, mv))
        if frames:
            last = tr.last_frame if tr.merged_into is not None else -1
            tracks[j] = (frames, ests, min(tr.first_frame, frames[0]), last)
    return PerFrameEstimates(n, tracks)


class OfflineEstimator:
    """Smoothed reconstruction. During the pass it is the online estimator
    (``online``, or ``online-slam`` when ``trusted_poses`` is false);
    :meth:`finalize` solves the whole sequence in one batch."""

    mode = "offline"

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.keys = OBJECT_KEYS
        if cfg.backend.trusted_poses:
            self.live: OnlineEstimator | OnlineSlamEstimator = OnlineEstimator(cfg, keep_raw=True)
        else:
            self.live = OnlineSlamEstimator(cfg, keep_raw=True)
        self._inputs: list[np.ndarray] = []
        self.batch_stats: dict = {}
        self.batch_records: list[FactorRecord] = []

    def update(self, result: FrameResult) -> dict[int, ObjectEstimate]:
        out = self.live.update(result)
        t = int(result.frame_index)
        while len(self._inputs) <= t:
            self._inputs.append(np.eye(4))
        inputs = self.live.cams if isinstance(self.live, OnlineEstimator) else self.live.inputs
        self._inputs[t] = inputs[t].copy()
        return out

    def camera_pose(self, frame_index: int) -> np.ndarray:
        return self.live.camera_pose(frame_index)

    @property
    def layer(self) -> ObjectLayer:
        return self.live.layer

    def build_batch(self) -> tuple[list[FactorRecord], dict[int, np.ndarray], bool]:
        """The batch problem: records (re-pointed) and initial values."""
        layer = self.live.layer
        live_cams = self.live.cams.array()
        opt_cams = bool(self.cfg.backend.optimize_cameras_offline)
        recs = raw_records(layer, self.keys.camera if opt_cams else None, cameras=None if opt_cams else live_cams)
        bad = {(f, j) for f, j, _ in self.live.faults.dropped_factors}
        if bad:  # observations the solver rejected online stay out of the batch
            recs = [r for r in recs if (r.frame, r.track) not in bad]
        recs += layer.structure
        initial: dict[int, np.ndarray] = {}
        if opt_cams:
            n = trajectory_noise(self.cfg.backend)
            sp, so = pose_sigmas(n.prior_sigma_t, n.prior_sigma_r), pose_sigmas(n.odometry_sigma_t, n.odometry_sigma_r)
            frames = sorted({r[0] for r in layer.raw} | set(range(len(self._inputs))))
            for i, t in enumerate(frames):
                X = self.keys.camera(t)
                recs.append(FactorRecord("camera_prior", (X,), self._inputs[t], sp, False, t))
                if i > 0:
                    p = frames[i - 1]
                    recs.append(FactorRecord("odometry", (self.keys.camera(p), X),
                                             invert_pose(self._inputs[p]) @ self._inputs[t], so, False, t))
                initial[X] = live_cams[t]
        alias = merge_aliases(layer)
        recs = repoint(recs, alias)
        for r in recs:
            for k in r.keys:
                if k not in initial:
                    initial[k] = layer.poses[k]
        return recs, initial, opt_cams

    def finalize(self) -> FinalEstimate:
        live_final = self.live.finalize()
        recs, initial, opt_cams = self.build_batch()
        self.batch_records = recs
        layer = self.live.layer
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        cache = NoiseCache(layer.kernel)
        for r in recs:
            graph.add(to_factor(r, layer.kernel, cache))
        for k, T in initial.items():
            values.insert(k, gtsam.Pose3(T))
        params = gtsam.LevenbergMarquardtParams()
        # the online pass is a good start: a few iterations reach 1e-4 relative error
        params.setMaxIterations(30)
        params.setRelativeErrorTol(float(self.cfg.backend.offline_relative_tol))
        try:
            opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
            result = opt.optimize()
            self.batch_stats = {"iterations": int(opt.iterations()), "error_before": float(graph.error(values)),
                                "error_after": float(graph.error(result))}
        except RuntimeError as e:
            msg = str(e).strip().splitlines()[0] if str(e).strip() else "RuntimeError"
            log.error("offline batch: GTSAM fault, keeping the online estimates: %s", msg)
            self.live.faults.solver.append((-1, msg))
            correction = None
            if not isinstance(self.live, OnlineEstimator):
                cams = live_final.cameras
                correction = (cams @ invert_pose(np.stack(self._inputs[: len(cams)]))).__getitem__
            live_final.per_frame = self._per_frame({k: T for k, T in layer.poses.items()}, None, correction=correction)
            return live_final
        alias = merge_aliases(layer)
        marg = None
        if self.cfg.backend.covariances:
            try:
                marg = gtsam.Marginals(graph, result)
            except RuntimeError as e:
                log.warning("offline batch: marginals failed: %s", str(e).strip()[:100])
        poses = {}
        for k in result.keys():
            if self.keys.track_of(k) is not None:
                poses[k] = result.atPose3(k).matrix()
        for r, (k, D) in alias.items():
            if k in poses:
                poses[r] = poses[k] @ D
        layer.set_poses(poses)
        cameras = live_final.cameras.copy()
        if opt_cams:
            for t in range(len(cameras)):
                X = self.keys.camera(t)
                if result.exists(X):
                    cameras[t] = result.atPose3(X).matrix()
        objects = {}
        covs: dict[int, np.ndarray | None] = {}
        # the batch's world is the input's only with trusted, unrefined cameras
        correction = None
        if opt_cams or not isinstance(self.live, OnlineEstimator):
            C_all = cameras @ invert_pose(np.stack(self._inputs[: len(cameras)]))
            correction = C_all.__getitem__
        for j in layer.alive_tracks():
            tr = layer.tracks[j]
            k = alias.get(tr.key, (tr.key, None))[0]
            if k not in poses:
                continue
            cov = None
            if marg is not None:
                try:
                    cov = np.asarray(marg.marginalCovariance(k))
                except RuntimeError:
                    cov = None
            covs[k] = cov
            T, ext, cov = layer.shaped(tr.key, poses[tr.key], tr.extent, cov, correction)
            objects[j] = ObjectEstimate(j, T, ext, cov, tr.moving)
        per_frame = self._per_frame(poses, covs, alias, correction)
        return FinalEstimate(objects=objects, cameras=cameras, per_frame=per_frame, stats=self.stats())

    def _per_frame(self, poses: dict[int, np.ndarray], covs, alias=None, correction=None) -> PerFrameEstimates:
        return per_frame_estimates(self.live.layer, poses, covs, self.live.cams.n, alias, correction)

    def stats(self) -> dict:
        return offline_stats(self.live, self.mode, self.batch_records, self.batch_stats)


def offline_stats(live, mode: str, batch_records: list[FactorRecord], batch_stats: dict) -> dict:
    """``stats()`` of an offline estimator: its live pass's, with ``mode``,
    ``live_mode`` and, once the batch ran, ``batch``: the batch graph's
    factor / key counts and the solver's figures (``batch_stats``)."""
    s = dict(live.stats())
    s["mode"] = mode
    s["live_mode"] = live.mode
    if batch_records:
        s["batch"] = graph_summary(batch_records) | batch_stats
    return s
