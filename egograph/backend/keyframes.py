"""Camera trust chosen from the input, and the keyframe pose graph of
``online-slam`` with loop closure.

What the input trajectory is worth decides how the graph treats it
(``[loops] pose_source``; ``auto`` reads ``meta.json``'s ``pose_source``,
missing = ``ground_truth``):

* ``ground_truth``: the cameras are trusted; ``online-slam``'s fixed-lag
  window gets tight camera priors (``trusted_prior_sigma_*``), so partial-view
  biased object observations cannot drag them;
* ``closed_loop`` (SLAM output): the ``closed_loop_preset`` sigmas;
* ``open_loop`` (VIO that drifts): :class:`KeyframeSlamEstimator`, a keyframe
  pose graph in iSAM2 with VIO odometry noise and object-level loop closure
  (:mod:`egograph.backend.loops`).

An explicit ``[backend] trajectory_preset`` always wins.

:class:`KeyframeSlamEstimator`. A keyframe K(i) is taken no sooner than
``keyframe_min_gap`` frames after the last one, then at ``keyframe_every``
frames, or after ``keyframe_distance_m`` / ``keyframe_angle_rad`` of input
motion, or when the objects in view changed (``keyframe_min_covisible_fraction``).
Only keyframes are graph variables. Keyframes are chained by odometry
``Between(K(i-1), K(i), X̂_{i-1}^-1 X̂_i)`` with the VIO noise of the frames
between them, ``sigma(n) = sqrt(2 j^2 + n q^2)`` (white jitter ``j``, random
walk ``q`` per sqrt(frame)); the first keyframe gets a tight prior (the
gauge), every other one a gravity prior only (``AttitudeFactorPose3``: the
input's up direction in the camera, ``vio_tilt_sigma_rad``; VIO observes roll
and pitch, not yaw or position). Every other frame's camera hangs off its keyframe by the
input's relative motion, ``X(t) = K(k) X̂_k^-1 X̂_t``; an observation at frame t
becomes ``Between(K(k), L(j), X̂_k^-1 X̂_t Z)`` with the odometry noise of the
``t - k`` frames added to its own. All keyframes stay in iSAM2 (none is
marginalised), so a loop closure - a Between between an old landmark and its
re-identified copy - moves every camera of the loop. Memory is bounded by
``keyframe_budget``: above it, old keyframes whose objects all have
``keyframe_cull_observers`` other observing keyframes are culled (their
odometry composed, their frames riding on their neighbours' correction).
With ``batch_updates`` a frame's factors wait for the next keyframe's one
iSAM2 update (or a loop closure's), and iSAM2 relinearizes every
``relinearize_skip`` updates (always in a closure's): one update re-eliminates
the dense top of the Bayes tree whether it carries one factor or forty.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import replace

import gtsam
import numpy as np

from egograph.backend.base import (OBJECT_KEYS, Faults, FinalEstimate, graph_summary, guarded_update, layer_stats,
                                   publish_estimates)
from egograph.backend.kfmemory import KeyframeMemory
from egograph.backend.layer import LayerUpdate, ObjectLayer
from egograph.backend.online import CameraTrack, _with_pose
from egograph.config import Config
from egograph.geometry import invert_pose
from egograph.observations import FrameResult, ObjectEstimate
from factors.noise import TRAJECTORY_NOISE, TrajectoryNoise, pose_sigmas, trajectory_noise
from factors.records import FactorRecord, to_factor

log = logging.getLogger("egograph.backend")

POSE_SOURCES = ("ground_truth", "closed_loop", "open_loop")


def resolve_pose_source(cfg: Config, meta: dict | None = None) -> str:
    """``[loops] pose_source``, with ``auto`` read from ``meta.json``'s
    ``pose_source`` (missing or unknown: ``ground_truth``)."""
    src = cfg.loops.pose_source
    if src == "auto":
        src = str((meta or {}).get("pose_source", "ground_truth"))
        if src not in POSE_SOURCES:
            log.warning("meta.json pose_source %r is not one of %s: treating the poses as ground truth",
                        src, ", ".join(POSE_SOURCES))
            src = "ground_truth"
    if src not in POSE_SOURCES:
        from egograph.errors import ConfigError

        raise ConfigError(f"[loops] pose_source must be auto or one of {', '.join(POSE_SOURCES)}, got {src!r}")
    return src


def with_input(cfg: Config, meta: dict | None) -> Config:
    """A copy of ``cfg`` with ``[loops] pose_source`` and ``up_axis`` resolved from ``meta``."""
    from egograph.sparse.config import up_axis_name

    out = copy.deepcopy(cfg)
    out.loops.pose_source = resolve_pose_source(cfg, meta)
    out.loops.up_axis = up_axis_name(cfg.loops.up_axis, meta)
    return out


def closure_enabled(cfg: Config) -> bool:
    """Keyframe graph + loop closure: ``[loops] closure`` (``auto``: on for open-loop input)."""
    c = cfg.loops.closure
    if c not in ("auto", "on", "off"):
        from egograph.errors import ConfigError

        raise ConfigError(f"[loops] closure must be auto, on or off, got {c!r}")
    return c == "on" or (c == "auto" and resolve_pose_source(cfg) == "open_loop")


def vio_sigmas(cfg: Config, n: int, distance_m: float = 0.0) -> np.ndarray:
    """Sigmas (rot, trans) of the odometry over ``n`` frames and ``distance_m``
    metres of open-loop VIO: ``sqrt(2 j^2 + n q^2 + (f d)^2)`` per block (white
    jitter ``j``, random walk ``q``, drift ``f`` per metre: ``drift_fraction``,
    ``drift_rad_per_m``)."""
    L = cfg.loops
    d = max(float(distance_m), 0.0)
    st = float(np.sqrt(2 * L.vio_jitter_t_m ** 2 + max(n, 1) * L.vio_walk_t_m ** 2 + (L.drift_fraction * d) ** 2))
    sr = float(np.sqrt(2 * L.vio_jitter_r_rad ** 2 + max(n, 1) * L.vio_walk_r_rad ** 2 + (L.drift_rad_per_m * d) ** 2))
    return pose_sigmas(st, sr)


def camera_noise(cfg: Config) -> TrajectoryNoise:
    """Per-frame camera sigmas of the fixed-lag ``online-slam`` window for the
    input's pose source (an explicit ``trajectory_preset`` wins)."""
    b = cfg.backend
    if b.trajectory_preset:
        return trajectory_noise(b)
    src = resolve_pose_source(cfg)
    L = cfg.loops
    if src == "ground_truth":
        return TrajectoryNoise(L.trusted_prior_sigma_t, L.trusted_prior_sigma_r, b.odometry_sigma_t,
                               b.odometry_sigma_r, "ground truth: trusted")
    if src == "closed_loop":
        if L.closed_loop_preset not in TRAJECTORY_NOISE:
            from egograph.errors import ConfigError

            raise ConfigError(f"[loops] closed_loop_preset {L.closed_loop_preset!r} is not one of "
                              f"{', '.join(sorted(TRAJECTORY_NOISE))}")
        return TRAJECTORY_NOISE[L.closed_loop_preset]
    s = vio_sigmas(cfg, 1)
    return TrajectoryNoise(L.vio_prior_sigma_t, L.vio_prior_sigma_r, float(s[3]), float(s[0]), "open-loop VIO")


def relinearize_thresholds(keys, rad: float, m: float) -> gtsam.ISAM2ThresholdMap:
    """iSAM2's relinearization threshold per key symbol of the keyframe graph
    (every variable is a Pose3, tangent ``[rotation, translation]``): a pose is
    relinearized when its update turns it by more than ``rad`` or moves it by
    more than ``m``. Rotations need the tight threshold (an error in a
    camera's linearisation point acts over the metres to its objects);
    translations do not, and on ``bench_backend.py``'s 3000 frames a 5 cm
    translation threshold instead of 1 cm halves the p95 of a frame (35 -> 18 ms)."""
    v = np.array([rad] * 3 + [m] * 3, dtype=np.float64)
    out = gtsam.ISAM2ThresholdMap()
    for c in dict.fromkeys(s for s in (keys.camera_symbol, keys.object_symbol, keys.motion_symbol) if s):
        out.insert((c, v))
    return out


def _angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


class KeyframeSlamEstimator(KeyframeMemory):
    """``online-slam`` on open-loop input: keyframe pose graph + landmarks in
    iSAM2, loop closure by re-identification (see the module docstring).

    :meth:`predict_pose` gives the camera the front end should lift frame t
    with (the input moved by the graph's latest correction, changing by at most
    ``max_correction_step_*`` per frame), so after a loop closure new
    detections land on the old tracks. :meth:`take_relabels` hands the tracker
    the re-identified tracks (``(kept, removed, T)``: fold ``removed`` into
    ``kept`` after moving its points by ``T``).
    """

    mode = "online-slam"
    rewrites_cameras = True  # the final (loop-closed) trajectory replaces the causal one in tracks.jsonl

    def __init__(self, cfg: Config, keep_raw: bool = False) -> None:
        from egograph.backend.loops import LoopCloser

        from egograph.sparse.config import resolve_up

        self.cfg = cfg
        self.keys = OBJECT_KEYS
        L = cfg.loops
        self.up = resolve_up(L.up_axis)  # "auto" here (no meta.json): +z
        bcfg = copy.deepcopy(cfg.backend)
        bcfg.slam_obs_every = max(int(L.keyframe_every), 1)  # about one factor per landmark per keyframe
        self.layer = ObjectLayer(bcfg, object_symbol="l", motion_symbol="o", camera_key=self._kf_key,
                                 keep_raw=keep_raw, bounded=not keep_raw)  # an object's past is retired
        self.isam = gtsam.ISAM2(self._isam_params())
        self.inputs = CameraTrack()  # the input (drifting) trajectory X̂_t
        self.trk = CameraTrack()  # the pose the tracker lifted frame t with (predict_pose)
        self.kf_of = np.zeros(0, dtype=np.int64)  # frame -> its keyframe's frame
        self.walked = np.zeros(0)  # frame -> input path length so far (m)
        self.kf_frames: list[int] = []
        self.kf_est: dict[int, np.ndarray] = {}  # keyframe frame -> K estimate
        self._raw: dict[int, np.ndarray] = {}  # frames predicted, not yet updated: their input pose
        self._C = np.eye(4)  # correction applied to the input for the front end
        self.records: list[FactorRecord] = []
        self._slot: dict[int, int] = {}  # id(record) -> its factor index in iSAM2
        self.estimates: dict[int, ObjectEstimate] = {}
        self.faults = Faults()
        self.counts: dict[str, int] = {}
        self.last_frame: int | None = None
        self.closer = LoopCloser(cfg)
        self._relabels: list[tuple[int, int, np.ndarray]] = []
        self._kf_seen: set[int] = set()  # tracks observed at the latest keyframe (covisibility)
        # [loops] batch_updates: the factors of the frames since the last keyframe, waiting for its update
        self._pend: list[FactorRecord] = []
        self._pend_init: dict[int, np.ndarray] = {}  # ... the initial values of their new keys
        self._pend_touched: set[int] = set()  # ... the object keys they touch
        self.init_memory(0 if keep_raw else int(L.keyframe_budget))  # offline keeps every keyframe for its batch

    # ----------------------------------------------------------- cameras
    def _kf_key(self, frame: int) -> int:
        return self.keys.camera(int(self.kf_of[frame]))

    def predict_pose(self, frame_index: int, T_input: np.ndarray) -> np.ndarray:
        """The camera the front end lifts frame ``frame_index`` with: the
        input moved by the graph's correction ``K X̂_K^-1`` of the latest
        keyframe, approached by at most ``max_correction_step_*`` per frame."""
        T_input = np.asarray(T_input, dtype=np.float64)
        self._raw[int(frame_index)] = T_input.copy()
        if not self.kf_frames or not self.cfg.loops.predict_cameras:
            return T_input.copy()
        k = self.kf_frames[-1]
        target = self.kf_est[k] @ invert_pose(self.inputs[k])
        self._C = _step_towards(self._C, target, self.cfg.loops.max_correction_step_m,
                                self.cfg.loops.max_correction_step_rad)
        return self._C @ T_input

    def camera_pose(self, frame_index: int) -> np.ndarray:
        t = int(frame_index)
        return self._kf_correction(int(self.kf_of[t])) @ self.inputs[t]

    def _cameras(self, frames: np.ndarray) -> np.ndarray:
        frames = np.asarray(frames, dtype=np.intp)
        ks = self.kf_of[frames]
        uk, inv = np.unique(ks, return_inverse=True)
        C = np.stack([self._kf_correction(int(k)) for k in uk]) if len(uk) else np.zeros((0, 4, 4))
        return np.einsum("nij,njk->nik", C[inv], self.inputs.take(frames))

    def _correction(self, frames: np.ndarray) -> np.ndarray:
        """``C_t = X(t) T_trk,t^-1``: what the graph did to the world the tracker lifted frame t in."""
        frames = np.asarray(frames, dtype=np.intp)
        return np.einsum("nij,njk->nik", self._cameras(frames), invert_pose(self.trk.take(frames)))

    def _is_keyframe(self, t: int, T: np.ndarray, seen: set[int]) -> bool:
        """A keyframe at frame ``t`` (input pose ``T``, tracks ``seen``)?
        Never within ``keyframe_min_gap`` frames of the last one; then at
        ``keyframe_every`` frames, or after ``keyframe_distance_m`` /
        ``keyframe_angle_rad`` of input motion, or when fewer than
        ``keyframe_min_covisible_fraction`` of the objects seen now were seen
        at the last keyframe (the view changed)."""
        if not self.kf_frames:
            return True
        L = self.cfg.loops
        k = self.kf_frames[-1]
        gap = t - k
        if gap < max(int(L.keyframe_min_gap), 1):
            return False
        if gap >= max(int(L.keyframe_every), 1):
            return True
        D = invert_pose(self.inputs[k]) @ T
        if float(np.linalg.norm(D[:3, 3])) >= L.keyframe_distance_m or _angle(D[:3, :3]) >= L.keyframe_angle_rad:
            return True
        return bool(seen) and len(seen & self._kf_seen) < L.keyframe_min_covisible_fraction * len(seen)

    # ------------------------------------------------------------ frames
    def update(self, result: FrameResult) -> dict[int, ObjectEstimate]:
        t = int(result.frame_index)
        T_trk = np.asarray(result.T_world_camera, dtype=np.float64)
        raw = self._raw.pop(t, T_trk)
        for f in [f for f in self._raw if f < t]:
            self._raw.pop(f)
        T_in, ok = self.inputs.add_input(t, raw)
        if not ok:
            result = _with_pose(result, T_in)
            T_trk = T_in
        self.trk.set(t, T_trk)
        if len(self.kf_of) <= t:
            n_new = max(t + 1, 2 * len(self.kf_of), 64)
            grow = np.zeros(n_new, dtype=np.int64)
            grow[: len(self.kf_of)] = self.kf_of
            self.kf_of = grow
            w = np.zeros(n_new)
            w[: len(self.walked)] = self.walked
            self.walked = w
        if self.last_frame is not None:
            p = self.last_frame
            self.walked[t] = self.walked[p] + float(np.linalg.norm(T_in[:3, 3] - self.inputs[p][:3, 3]))
        recs: list[FactorRecord] = []
        initial: dict[int, np.ndarray] = {}
        seen_now = {int(o.track_id) for o in result.observations}
        new_kf = self._is_keyframe(t, T_in, seen_now)
        if new_kf:
            self._kf_seen = seen_now
            K = self.keys.camera(t)
            if self.kf_frames:
                p = self.kf_frames[-1]
                odo = self._odometry(p, t)
                T0 = self.kf_est[p] @ odo.measurement
                recs.append(odo)
                if self.cfg.loops.vio_tilt_sigma_rad > 0:  # VIO observes roll and pitch, nothing else absolute
                    recs.append(FactorRecord("gravity", (K,), T_in, np.array([self.cfg.loops.vio_tilt_sigma_rad]),
                                             False, t, None, direction=self.up))
            else:
                T0 = T_in
                recs.append(FactorRecord("camera_prior", (K,), T_in, pose_sigmas(1e-3, 1e-3), False, t, None))
            self.kf_frames.append(t)
            self.kf_est[t] = T0
            initial[K] = T0
        k = self.kf_frames[-1]
        self.kf_of[t] = k
        rel = invert_pose(self.inputs[k]) @ T_in  # camera t in keyframe k (input motion)
        n = t - k
        seen = result
        if n > 0 and result.observations:
            s_odo = vio_sigmas(self.cfg, n, self.walked[t] - self.walked[k])
            obs = []
            for o in result.observations:
                Z = np.asarray(o.T_camera_object, dtype=np.float64)
                lever = float(np.linalg.norm(Z[:3, 3]))
                st = float(np.sqrt(o.sigma_t ** 2 + s_odo[3] ** 2 + (s_odo[0] * lever) ** 2))
                sr = float(np.hypot(o.sigma_r, s_odo[0]))
                obs.append(replace(o, T_camera_object=rel @ Z, sigma_t=st, sigma_r=sr))
            seen = replace(result, observations=obs)
        T_kf = self.kf_est[k]
        if not new_kf and seen.observations and any(o.moving for o in seen.observations):
            # a moving object's node tells nothing about the cameras: one per keyframe is enough, and
            # per-frame nodes would pile up in iSAM2 (variables are never removed)
            seen = replace(seen, observations=[o for o in seen.observations if not o.moving])
        up = self.layer.add_frame(seen, None, None, T_world_camera=T_kf)
        if up.retired:
            self._retire(t, up.retired)
        self.closer.observe(result, t)
        recs.extend(up.records)
        for k2 in up.new_keys:
            initial[k2] = self.layer.poses[k2]
        self._pend.extend(recs)
        self._pend_init.update(initial)
        self._pend_touched |= set(up.touched_keys)
        touched = set(up.touched_keys)
        if new_kf or not self.cfg.loops.batch_updates:
            touched = self.flush(t)
        self.last_frame = t
        if new_kf and self.layer.bounded:
            self._bound(t)
        loop = self._close_loops(t)
        self._relabels.extend(loop)
        if loop:  # a closure moves the whole map
            touched |= {self.layer.tracks[j].key for j in self.layer.alive_tracks()}
        return self._read(touched, up.merged)

    def _close_loops(self, t: int) -> list[tuple[int, int, np.ndarray]]:
        """Re-identification against the map once the frame is in the graph
        (or waits for its keyframe's update); accepted closures go in as one
        more update, with the factors still waiting."""
        lup = LayerUpdate()
        loop = self.closer.step(t, self, lup)
        if lup.records:
            self._pend.extend(lup.records)
            self._pend_touched |= set(lup.touched_keys)
            self.flush(t, closure=True)
        return loop

    def flush(self, t: int | None = None, closure: bool = False) -> set[int]:
        """The factors waiting since the last keyframe (``[loops]
        batch_updates``) into iSAM2 in one update at frame ``t`` (default the
        last one); returns the object keys they touched. A fault drops the
        responsible track's factors (:func:`guarded_update`). iSAM2 looks for
        variables to relinearize every ``relinearize_skip`` updates, and in a
        loop closure's update (``closure``: it moves the whole map) always."""
        t = self.last_frame if t is None else int(t)
        recs, init, touched = self._pend, self._pend_init, self._pend_touched
        self._pend, self._pend_init, self._pend_touched = [], {}, set()
        if t is None or not self.kf_frames:
            return touched
        X = self.keys.camera(self.kf_frames[-1])

        def apply(graph, values, pending):
            self._register(pending, self.isam.update(graph, values, force_relinearize=closure))
            if not np.all(np.isfinite(self.isam.calculateEstimatePose3(X).matrix())):
                raise RuntimeError(f"non-finite estimate near variable {X}")

        accepted, dropped = guarded_update(t, recs, list(init), lambda key: init.get(key, self.layer.poses.get(key)),
                                           apply, self._rebuild, self.layer.kernel, self.faults, self.keys.track_of)
        self._keep(accepted)
        if dropped:  # a rebuild reset the layer's record of what iSAM2 holds: the new keys that made it
            self.layer.inserted |= {key for key in init if self.keys.track_of(key) is not None
                                    and self.isam.valueExists(key)}
        for j in dropped:
            if j is not None:
                self.layer.rollback(j, lambda key: bool(self.isam.valueExists(key)))
        self._refresh_keyframes(all_of_them=closure or t == self.kf_frames[-1])
        return touched

    def _odometry(self, p: int, t: int) -> FactorRecord:
        """``Between(K(p), K(t), X̂_p^-1 X̂_t)`` with the VIO noise of the frames and distance between."""
        return FactorRecord("odometry", (self.keys.camera(p), self.keys.camera(t)),
                            invert_pose(self.inputs[p]) @ self.inputs[t],
                            vio_sigmas(self.cfg, t - p, self.walked[t] - self.walked[p]), False, t, None)

    def _register(self, recs: list[FactorRecord], res) -> None:
        for r, i in zip(recs, res.getNewFactorsIndices()):
            self._slot[id(r)] = int(i)

    def _retire(self, t: int, keys: set[int]) -> None:
        """The past of objects at rest (their moving chains, earlier
        landmarks, ``retire_after`` frames on) leaves iSAM2: every factor on
        those keys is removed, iSAM2 drops the variables left without factors."""
        if self._pend:  # factors still waiting for the keyframe's update on those keys go too
            self._pend = [r for r in self._pend if not any(k in keys for k in r.keys)]
            for k in keys:
                self._pend_init.pop(k, None)
                self._pend_touched.discard(k)
        gone = list({id(r): r for k in keys for r in self._by_key.get(k, {}).values()}.values())
        idx = self._forget(gone)
        self.layer.drop_keys(keys)
        if idx:
            try:
                self.isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), idx)
            except RuntimeError as e:
                log.error("frame %d: removing %d retired factors failed (%s): rebuilding", t, len(idx), str(e)[:80])
                self.faults.solver.append((t, str(e)[:80]))
                self._rebuild()

    def take_relabels(self) -> list[tuple[int, int, np.ndarray]]:
        out, self._relabels = self._relabels, []
        return out

    def _refresh_keyframes(self, all_of_them: bool) -> None:
        frames = self.kf_frames if all_of_them else self.kf_frames[-3:]
        if all_of_them and self._culled:
            self._culled_C = None
        for f in frames:
            X = self.keys.camera(f)
            if self.isam.valueExists(X):
                self.kf_est[f] = self.isam.calculateEstimatePose3(X).matrix()

    def set_keyframe_estimates(self, values: gtsam.Values) -> None:
        """Take the keyframes' poses from ``values`` (a batch solution)."""
        for f in self.kf_frames:
            X = self.keys.camera(f)
            if values.exists(X):
                self.kf_est[f] = values.atPose3(X).matrix()
        self._culled_C = None if self._culled else {}

    def _isam_params(self) -> gtsam.ISAM2Params:
        p = gtsam.ISAM2Params()
        p.setRelinearizeThreshold(relinearize_thresholds(self.keys, self.cfg.loops.relinearize_threshold_rad,
                                                         self.cfg.loops.relinearize_threshold_m))
        p.relinearizeSkip = max(int(self.cfg.loops.relinearize_skip), 1)
        return p

    def _rebuild(self) -> None:
        self.isam = gtsam.ISAM2(self._isam_params())
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        keys: set[int] = set()
        for r in self.records:
            graph.add(to_factor(r, self.layer.kernel))
            keys.update(r.keys)
        for key in keys:
            kind, a, _ = self.keys.decode(key)
            T = self.kf_est[a] if kind == "camera" else self.layer.poses[key]
            values.insert(key, gtsam.Pose3(T))
        self.layer.inserted = {key for key in keys if self.keys.track_of(key) is not None}
        self._slot = {}
        if graph.size():
            self._register(self.records, self.isam.update(graph, values))

    def _read(self, touched: set[int], merged) -> dict[int, ObjectEstimate]:
        for _, removed in merged:
            self.estimates.pop(removed, None)
        poses, covs = {}, {}
        for j in self.layer.alive_tracks():
            tr = self.layer.tracks[j]
            if tr.key not in touched:
                continue
            if self.isam.valueExists(tr.key):
                poses[tr.key] = self.isam.calculateEstimatePose3(tr.key).matrix()
            elif tr.key in self._pend_init:  # waiting for the keyframe's update: its initial value
                poses[tr.key] = self.layer.poses[tr.key]
            else:
                continue
            covs[j] = None
        return publish_estimates(self.layer, poses, covs, self.camera_pose, self.estimates, self._correction)

    def marginal(self, key: int) -> np.ndarray | None:
        try:
            return np.asarray(self.isam.marginalCovariance(key))
        except (RuntimeError, IndexError):
            return None

    # ----------------------------------------------------------------- end
    def finalize(self) -> FinalEstimate:
        self.flush()
        self._refresh_keyframes(all_of_them=True)
        objects = {}
        poses = {}
        for j in self.layer.alive_tracks():
            tr = self.layer.tracks[j]
            if not self.isam.valueExists(tr.key):
                continue
            T = self.isam.calculateEstimatePose3(tr.key).matrix()
            poses[tr.key] = T
            cov = self.marginal(tr.key) if self.cfg.backend.covariances else None
            B, ext, cov_b = self.layer.shaped(tr.key, T, tr.extent, cov, self._correction)
            objects[j] = ObjectEstimate(j, B, ext, cov_b, tr.moving)
        self.layer.set_poses(poses)
        self.estimates = dict(objects)
        return FinalEstimate(objects=objects, cameras=self.smoothed_cameras(), per_frame=None, stats=self.stats())

    def stats(self) -> dict:
        s = graph_summary(self.records)
        s.update(
            mode=self.mode,
            pose_source=resolve_pose_source(self.cfg),
            keyframes=len(self.kf_frames),
            keyframes_culled=len(self._culled),
            **layer_stats(self.layer, self.faults, self.inputs.invalid),
            loop_closures=self.closer.summary(),
        )
        return s

    def graph(self) -> gtsam.NonlinearFactorGraph:
        return self.isam.getFactorsUnsafe()


def _step_towards(C: np.ndarray, target: np.ndarray, max_t: float, max_r: float) -> np.ndarray:
    """``C`` moved towards ``target`` along the geodesic, by at most ``max_t``
    metres and ``max_r`` radians."""
    D = gtsam.Pose3(invert_pose(C) @ target)
    xi = gtsam.Pose3.Logmap(D)
    r, tr = float(np.linalg.norm(xi[:3])), float(np.linalg.norm(D.translation()))
    f = min(1.0, max_r / r if r > 1e-12 else 1.0, max_t / tr if tr > 1e-12 else 1.0)
    if f >= 1.0:
        return np.asarray(target, dtype=np.float64).copy()
    return C @ gtsam.Pose3.Expmap(f * xi).matrix()
