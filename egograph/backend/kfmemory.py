"""Bounded memory of the keyframe pose graph
(:class:`~egograph.backend.keyframes.KeyframeSlamEstimator`): the records
indexed by key, keyframe culling under ``keyframe_budget``, the layer's
per-landmark observation frames summed per keyframe, and the cameras of every
frame from the keyframes' corrections (culled ones included; interpolated for
the final trajectory).

A keyframe is **redundant** (ORB-SLAM's keyframe culling, on objects) when it
holds only odometry, its prior and observations, and every object it observes
has ``keyframe_cull_observers`` other keyframes observing it. While the graph
holds more than ``keyframe_budget`` keyframes, the old redundant ones (older
than ``keyframe_cull_age_frames``, seeing what the newest keyframe sees: a
revisit is what makes them redundant) are culled: their factors leave iSAM2,
their two odometry factors become one, and their correction is kept as the
one interpolated between their neighbours times what they had of their own,
so a later loop closure moves their frames with the neighbours.
"""

from __future__ import annotations

import logging

import gtsam
import numpy as np

from egograph.geometry import invert_pose
from factors.records import FactorRecord, to_factor

log = logging.getLogger("egograph.backend")


class KeyframeMemory:
    """Mixin of :class:`~egograph.backend.keyframes.KeyframeSlamEstimator`
    (it provides ``kf_frames``, ``kf_est``, ``kf_of``, ``inputs``, ``walked``,
    ``records``, ``counts``, ``isam``, ``layer``, ``keys``, ``cfg``,
    ``faults``, ``_slot``, ``_register``, ``_rebuild``, ``_odometry``)."""

    def init_memory(self, budget: int) -> None:
        self.budget = budget  # 0: never cull
        self._by_key: dict[int, dict[int, FactorRecord]] = {}  # key -> {id(record): record} of self.records
        # culled keyframes, in cull order: (f, p, n, s, R): f's correction is the one interpolated
        # between its neighbours p, n at fraction s (distance walked), times R (what f had on its own)
        self._culled: list[tuple[int, int, int, float, np.ndarray]] = []
        self._culled_C: dict[int, np.ndarray] | None = {}  # their corrections now (None: to recompute)
        self._collapsed_to = 0  # the layer's observation frames before this are summed per keyframe

    # ------------------------------------------------------------ cameras
    def _kf_correction(self, k: int) -> np.ndarray:
        """``C_k = K(k) X̂_k^-1`` of keyframe ``k`` (a culled one: interpolated
        between its neighbours, times what it had on its own when culled)."""
        if k in self.kf_est:
            return self.kf_est[k] @ invert_pose(self.inputs[k])
        if self._culled_C is None:
            C: dict[int, np.ndarray] = {}

            def get(f: int) -> np.ndarray:
                return C[f] if f in C else self.kf_est[f] @ invert_pose(self.inputs[f])

            for f, p, n, s, R in reversed(self._culled):  # p, n were culled later than f, or never
                C[f] = _interp(get(p), get(n), s) @ R
            self._culled_C = C
        return self._culled_C[k]

    def smoothed_cameras(self) -> np.ndarray:
        """Every frame's camera for the final trajectory: the input moved by
        the correction ``C = K X̂^-1`` interpolated between the keyframe before
        and the one after, by the distance walked (the drift of open-loop VIO
        grows with it; by frames where the camera stood still), on SE(3):
        ``C_k Exp(s Log(C_k^-1 C_n))``. Frames after the last keyframe keep its
        correction. (Observations and boxes use the keyframe's own
        correction: that is what their factors say.)"""
        n = self.inputs.n
        if not n or not self.kf_frames:
            return np.zeros((0, 4, 4))
        kfs = np.unique(self.kf_of[:n])  # every keyframe ever taken, culled ones included
        C = np.stack([self._kf_correction(int(k)) for k in kfs])
        frames = np.arange(n)
        i = np.searchsorted(kfs, self.kf_of[:n], side="left")
        out = np.einsum("nij,njk->nik", C[i], self.inputs.take(frames))
        for a in range(len(kfs) - 1):
            f0, f1 = int(kfs[a]), int(kfs[a + 1])
            if f1 - f0 < 2:
                continue
            xi = gtsam.Pose3.Logmap(gtsam.Pose3(invert_pose(C[a]) @ C[a + 1]))
            if float(np.abs(xi).max()) < 1e-12:
                continue
            ts = np.arange(f0 + 1, f1)
            for t, st in zip(ts, self._fraction(f0, ts, f1)):
                out[t] = C[a] @ gtsam.Pose3.Expmap(float(st) * xi).matrix() @ self.inputs[int(t)]
        return out

    def _fraction(self, f0: int, ts, f1: int) -> np.ndarray:
        """Where frames ``ts`` lie between ``f0`` and ``f1``: by the distance
        walked (by frames where the camera stood still)."""
        ts = np.asarray(ts, dtype=np.intp)
        d = self.walked[f1] - self.walked[f0]
        return (self.walked[ts] - self.walked[f0]) / d if d > 1e-9 else (ts - f0) / max(f1 - f0, 1)

    # --------------------------------------------------------------- records
    def _keep(self, recs: list[FactorRecord]) -> None:
        """``recs`` are in iSAM2: hold them, count them, index them by key."""
        self.records.extend(recs)
        for r in recs:
            self.counts[r.kind] = self.counts.get(r.kind, 0) + 1
            for key in r.keys:
                self._by_key.setdefault(key, {})[id(r)] = r

    def _forget(self, recs: list[FactorRecord]) -> list[int]:
        """``recs`` leave: drop them from the records and the index; their iSAM2 slots."""
        ids = {id(r) for r in recs}
        self.records = [r for r in self.records if id(r) not in ids]
        for r in recs:
            for key in r.keys:
                d = self._by_key.get(key)
                if d is not None:
                    d.pop(id(r), None)
                    if not d:
                        del self._by_key[key]
        return [self._slot.pop(id(r)) for r in recs if id(r) in self._slot]

    # --------------------------------------------------------------- culling
    def _bound(self, t: int) -> None:
        """At a new keyframe: cull the old keyframes that became redundant and
        sum the layer's per-frame observation lists per keyframe."""
        if self.budget and len(self.kf_frames) > self.budget:
            for f in self._cull_candidates(t):
                if len(self.kf_frames) <= self.budget:
                    break
                if self._redundant(f):
                    self._cull(t, f)
        self._collapse_obs_frames(self.kf_frames[-1])

    def _cull_candidates(self, t: int) -> list[int]:
        """Old keyframes observing what the keyframe just completed observed
        (a revisit is what makes an old keyframe redundant)."""
        if len(self.kf_frames) < 2:
            return []
        L = self.cfg.loops
        first, last, age = self.kf_frames[0], self.kf_frames[-2], int(L.keyframe_cull_age_frames)
        out = set()
        for r in self._by_key.get(self.keys.camera(self.kf_frames[-2]), {}).values():
            if r.kind != "object_obs":
                continue
            for r2 in self._by_key.get(r.keys[1], {}).values():
                if r2.kind == "object_obs":
                    f = self.keys.decode(r2.keys[0])[1]
                    if first < f < last and t - f >= age and f in self.kf_est:
                        out.add(int(f))
        return sorted(out)

    def _redundant(self, f: int) -> bool:
        """Keyframe ``f`` holds only odometry, its prior (gravity) and observations, and
        every object it observes has ``keyframe_cull_observers`` other
        keyframes observing it (ORB-SLAM's keyframe culling, on objects)."""
        K = self.keys.camera(f)
        need = max(int(self.cfg.loops.keyframe_cull_observers), 1)
        for r in self._by_key.get(K, {}).values():
            if r.kind in ("odometry", "camera_prior", "gravity"):
                continue
            if r.kind != "object_obs" or r.keys[0] != K:
                return False
            others = {r2.keys[0] for r2 in self._by_key.get(r.keys[1], {}).values() if r2.kind == "object_obs"}
            if len(others - {K}) < need:
                return False
        return True

    def _cull(self, t: int, f: int) -> None:
        """Keyframe ``f`` leaves the graph: its factors are removed, its two
        odometry factors become one ``Between(K(p), K(n), X̂_p^-1 X̂_n)`` with
        the VIO noise of the frames between, and its frames keep the
        correction interpolated between ``K(p)`` and ``K(n)`` times what ``f``
        had of its own (:meth:`_kf_correction`)."""
        i = self.kf_frames.index(f)
        p, n = self.kf_frames[i - 1], self.kf_frames[i + 1]
        idx = self._forget(list(self._by_key.get(self.keys.camera(f), {}).values()))
        odo = self._odometry(p, n)
        s = float(self._fraction(p, [f], n)[0])
        R = invert_pose(_interp(self._kf_correction(p), self._kf_correction(n), s)) @ self._kf_correction(f)
        del self.kf_frames[i]
        self.kf_est.pop(f)
        self._culled.append((f, p, n, s, R))
        self._culled_C = None
        g = gtsam.NonlinearFactorGraph()
        g.add(to_factor(odo, self.layer.kernel))
        try:
            self._register([odo], self.isam.update(g, gtsam.Values(), idx))
            self._keep([odo])
        except RuntimeError as e:
            log.error("frame %d: culling keyframe %d failed (%s): rebuilding", t, f, str(e)[:80])
            self.faults.solver.append((t, str(e)[:80]))
            self._keep([odo])
            self._rebuild()

    def _collapse_obs_frames(self, before: int) -> None:
        """The layer's per-landmark observation frames ``< before`` summed per
        keyframe: one entry (the keyframe's frame, the summed weight) per
        keyframe. The box-centre shift of :meth:`ObjectLayer.shaped` then
        uses the keyframe's correction for its frames; they differ from it by
        the change of the front end's correction within the keyframe
        (``max_correction_step_*`` per frame; none with ``predict_cameras``
        off). Keeps those lists as long as the keyframes that saw the object.
        Only the entries added since the last call (the lists' tails) are
        looked at."""
        since, self._collapsed_to = self._collapsed_to, before
        for frames, weights in self.layer.obs_frames.values():
            i = len(frames)
            while i > 0 and frames[i - 1] >= since:
                i -= 1
            old = [(int(f), float(w)) for f, w in zip(frames[i:], weights[i:]) if f < before]
            if not old or (len(old) == 1 and int(self.kf_of[old[0][0]]) == old[0][0]):
                continue
            groups: dict[int, float] = {}
            for f, w in old:
                g = int(self.kf_of[f])
                groups[g] = groups.get(g, 0.0) + w
            new = [(f, w) for f, w in zip(frames[i:], weights[i:]) if f >= before]
            del frames[i:]
            del weights[i:]
            for g in sorted(groups):
                frames.append(g)
                weights.append(groups[g])
            for f, w in new:
                frames.append(f)
                weights.append(w)


def _interp(A: np.ndarray, B: np.ndarray, s: float) -> np.ndarray:
    """``A Exp(s Log(A^-1 B))``: the pose a fraction ``s`` of the way from ``A`` to ``B``."""
    xi = gtsam.Pose3.Logmap(gtsam.Pose3(invert_pose(A) @ B))
    return A @ gtsam.Pose3.Expmap(float(s) * xi).matrix()
