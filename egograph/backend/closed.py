"""``offline`` on open-loop input: the keyframe pass with loop closure
(:class:`~egograph.backend.keyframes.KeyframeSlamEstimator`), then at
:meth:`finalize`

1. a second association pass over the whole map with the smoothed
   trajectory: two static landmarks within ``second_pass_radius_m``, never
   seen at the same time, with matching sorted extents
   (``second_pass_extent_ratio``) and appearance
   (``second_pass_min_similarity``) are a duplicate that only shows in
   hindsight: they get a loop factor (:meth:`ObjectLayer.link`) and the
   tracker is told to fold them (``take_relabels``;
   :mod:`egograph.backend.hindsight`);
2. one batch solve of every factor with ``gtsam.GncLMOptimizer`` and the
   truncated-least-squares loss (``offline_gnc``): the loop closures are the
   only factors GNC may reject (every other factor is a known inlier); a
   closure whose final GNC weight is below 0.5 is counted as rejected in
   hindsight (``stats()["loop_closures"]["rejected_offline"]``).

Per-frame estimates are re-derived from the smoothed graph like ``offline``'s
(:class:`~egograph.backend.offline.PerFrameEstimates`) and the cameras are
the smoothed keyframes with the input's relative motion in between.
"""

from __future__ import annotations

import logging
import time

import gtsam
import numpy as np

from egograph.backend.base import FinalEstimate
from egograph.backend.hindsight import hindsight_pairs, landmark_table, link
from egograph.backend.keyframes import KeyframeSlamEstimator
from egograph.backend.layer import LayerUpdate
from egograph.backend.offline import offline_stats, per_frame_estimates
from egograph.config import Config
from egograph.observations import FrameResult, ObjectEstimate
from factors.records import FactorRecord, NoiseCache, to_factor

log = logging.getLogger("egograph.backend")


class LoopClosedOfflineEstimator:
    """``offline`` with the keyframe graph and loop closure (module docstring)."""

    mode = "offline"

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.live = KeyframeSlamEstimator(cfg, keep_raw=True)  # the whole history (no retirement) for the batch
        self.keys = self.live.keys
        self.batch_stats: dict = {}
        self.batch_records: list[FactorRecord] = []
        self.hindsight: list[tuple[int, int]] = []
        self._relabels: list[tuple[int, int, np.ndarray]] = []

    @property
    def layer(self):
        return self.live.layer

    def update(self, result: FrameResult) -> dict[int, ObjectEstimate]:
        return self.live.update(result)

    def predict_pose(self, frame_index: int, T_input: np.ndarray) -> np.ndarray:
        return self.live.predict_pose(frame_index, T_input)

    def camera_pose(self, frame_index: int) -> np.ndarray:
        return self.live.camera_pose(frame_index)

    def take_relabels(self) -> list[tuple[int, int, np.ndarray]]:
        out = self.live.take_relabels() + self._relabels
        self._relabels = []
        return out

    # ----------------------------------------------------------------- end
    def _second_pass(self, t: int) -> list[FactorRecord]:
        L, live = self.cfg.loops, self.live
        table = landmark_table(live)
        if table is None:
            return []
        pairs = hindsight_pairs(table.pos, table.ext, table.emb, table.spans, L.second_pass_radius_m,
                                L.second_pass_min_similarity, L.second_pass_extent_ratio)
        up = LayerUpdate()
        made = link(live, table, pairs, np.array([L.loop_sigma_r] * 3 + [L.loop_sigma_t] * 3), t, up)
        self.hindsight += [(a, b) for a, b, _ in made]
        self._relabels += made
        if made:
            log.info("offline second pass: %d duplicates fused in hindsight", len(made))
        return up.records

    def finalize(self) -> FinalEstimate:
        live, layer = self.live, self.live.layer
        live.flush()  # the factors still waiting for a keyframe's update
        live._refresh_keyframes(all_of_them=True)
        t_end = max(live.inputs.n - 1, 0)
        recs = list(live.records)
        if self.cfg.loops.second_pass:
            for _ in range(3):  # an object seen three times fuses in two passes
                more = self._second_pass(t_end)
                recs += more
                if not more:
                    break
        self.batch_records = recs
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        cache = NoiseCache(layer.kernel)
        loops, keys = [], set()
        for i, r in enumerate(recs):
            if r.kind == "loop":
                loops.append(i)
                r = FactorRecord(r.kind, r.keys, r.measurement, r.sigmas, False, r.frame, r.track)  # GNC weighs it
            graph.add(to_factor(r, layer.kernel, cache))
            keys.update(r.keys)
        est = live.isam.calculateEstimate()  # the warm start: the keyframe pass's estimate
        for k in keys:
            values.insert(k, est.atPose3(k) if est.exists(k) else gtsam.Pose3(layer.poses[k]))
        t0 = time.perf_counter()
        try:
            result = self._solve(graph, values, loops)
        except RuntimeError as e:
            msg = str(e).strip().splitlines()[0] if str(e).strip() else "RuntimeError"
            log.error("offline batch: GTSAM fault, keeping the online estimates: %s", msg)
            live.faults.solver.append((-1, msg))
            live_final = live.finalize()
            live_final.stats = self.stats()
            return live_final
        self.batch_stats["solve_s"] = round(time.perf_counter() - t0, 3)
        live.set_keyframe_estimates(result)
        poses = {k: result.atPose3(k).matrix() for k in result.keys() if self.keys.track_of(k) is not None}
        layer.set_poses(poses)
        n = live.inputs.n
        C_all = live._correction(np.arange(n)) if n else np.zeros((0, 4, 4))  # every frame's correction, once

        def correction(frames: np.ndarray) -> np.ndarray:
            return C_all[np.asarray(frames, dtype=np.intp)]

        t0 = time.perf_counter()
        marg = None
        if self.cfg.backend.covariances:  # one Marginals of the batch solution, one query per object
            try:
                marg = gtsam.Marginals(graph, result)
            except RuntimeError as e:
                log.warning("offline batch: marginals failed: %s", str(e).strip()[:100])
        objects, covs = {}, {}
        for j in layer.alive_tracks():
            tr = layer.tracks[j]
            if tr.key not in poses:
                continue
            cov = None
            if marg is not None:
                try:
                    cov = np.asarray(marg.marginalCovariance(tr.key))
                except RuntimeError:
                    cov = None
            covs[tr.key] = cov
            T, ext, c = layer.shaped(tr.key, poses[tr.key], tr.extent, cov, correction)
            objects[j] = ObjectEstimate(j, T, ext, c, tr.moving)
        live.estimates = dict(objects)
        self.batch_stats["covariances_s"] = round(time.perf_counter() - t0, 3)  # and the boxes
        per_frame = per_frame_estimates(layer, poses, covs, n, correction=correction)
        return FinalEstimate(objects=objects, cameras=live.smoothed_cameras(), per_frame=per_frame, stats=self.stats())

    def _solve(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, loops: list[int]) -> gtsam.Values:
        """Levenberg-Marquardt from the keyframe pass's estimate; with loop
        factors and ``offline_gnc``, GNC with TLS where the loops are the only
        factors it may reject. GNC runs only when a loop factor's cost at the
        LM solution is above its TLS inlier threshold (chi2, 6 dof, 99 %): with
        every loop an inlier there, GNC would keep them all and end at that
        solution."""
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(30)
        lm.setRelativeErrorTol(float(self.cfg.backend.offline_relative_tol))
        err0 = float(graph.error(values))
        opt = gtsam.LevenbergMarquardtOptimizer(graph, values, lm)
        result = opt.optimize()
        self.batch_stats = {"solver": "lm", "iterations": int(opt.iterations()), "error_before": err0,
                            "error_after": float(graph.error(result))}
        if not (self.cfg.loops.offline_gnc and loops):
            return result
        p = gtsam.GncLMParams(lm)
        p.setLossType(gtsam.GncLossType.TLS)
        loop_set = set(loops)
        p.setKnownInliers([i for i in range(graph.size()) if i not in loop_set])
        gnc = gtsam.GncLMOptimizer(graph, result, p)
        barc = np.asarray(gnc.getInlierCostThresholds())
        cost = np.array([graph.at(i).error(result) for i in loops])
        self.batch_stats.update(solver="gnc-tls", loops=len(loops), loops_rejected=0)
        if np.all(cost <= barc[loops]):
            self.batch_stats["gnc"] = "skipped: every loop factor an inlier at the LM solution"
            return result
        result = gnc.optimize()
        w = np.asarray(gnc.getWeights())
        out = [i for i in loops if w[i] < 0.5]
        self.batch_stats.update(gnc="ran", error_after=float(graph.error(result)), loops_rejected=len(out))
        if out:
            log.info("offline GNC: %d of %d loop factors rejected in hindsight", len(out), len(loops))
        return result

    def stats(self) -> dict:
        s = offline_stats(self.live, self.mode, self.batch_records, self.batch_stats)
        lc = dict(s.get("loop_closures", {}))
        lc["rejected_offline"] = int(self.batch_stats.get("loops_rejected", 0))
        lc["hindsight_fusions"] = len(self.hindsight)
        lc["hindsight_pairs"] = [[int(a), int(b)] for a, b in self.hindsight]
        s["loop_closures"] = lc
        s["fused_in_hindsight"] = {int(b): int(self.live.closer.seen[b].last) + 1 for _, b in self.hindsight
                                   if b in self.live.closer.seen}
        return s
