"""Object-level loop closure: re-identification hypotheses -> factors, and the
bookkeeping of accepted / rejected closures.

Every ``reid_every`` frames :class:`LoopCloser` tests the young tracks seen
now (queries: first seen within ``query_age_frames``, static, not yet linked)
against the landmarks out of view (static, unseen for ``min_absence_frames``)
with :func:`egograph.backend.reid.hypotheses`. A landmark's position gate is
the joint uncertainty of the current camera and the landmark,
``Σ_L + R [-[z]x  I] Σ_X [-[z]x  I]^T R^T`` (``z`` the landmark in the camera,
``Σ_X`` the keyframe's marginal in its own frame, first order in the camera's
rotation and translation; the correlation of the two is left out, which
widens the gate). Hypotheses with ``supported = False`` (one look-alike, no
constellation) are rejected. The rest, with the closures accepted earlier,
go through PCM (:func:`egograph.backend.pcm.consistent_set`); a new closure is
accepted when it is in the consistent set and is evidence on its own (two or
more objects under one correction) or agrees with ``single_pair_support``
(2) other closures of the set; a lone single-object hypothesis waits for the
next try. An accepted
closure becomes, per matched pair, a robust ``Between(L(old), L(new), D)``
(:meth:`ObjectLayer.link`, kind ``loop``), and the tracker is told to fold
the new track into the old one (``(kept, removed, T)``). Every rejection is
logged with its reason.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from egograph.config import Config

log = logging.getLogger("egograph.backend")


@dataclass
class ClosureEvent:
    frame: int
    pairs: tuple[tuple[int, int], ...]  # (new track, old track)
    accepted: bool
    reason: str = ""


@dataclass
class _Seen:
    first: int
    last: int
    sigma_t: float
    embedding: np.ndarray | None = None
    n: int = 1  # observations
    moved: bool = False  # ever observed moving: its fragments along a carry are no evidence of place


def skew(v: np.ndarray) -> np.ndarray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def predicted_cov(T_wc: np.ndarray, cov_cam: np.ndarray | None, p_world: np.ndarray,
                  cov_landmark: np.ndarray | None) -> np.ndarray:
    """World covariance (3x3) of ``landmark - its position predicted from the
    camera``: ``R_L Σ_L,tt R_L^T`` (given in world) plus the camera's 6x6
    marginal (rotation, translation; its own frame) pushed through
    ``p = T_wc z``: ``R [-[z]x  I] Σ_X [-[z]x  I]^T R^T``."""
    R = T_wc[:3, :3]
    z = R.T @ (np.asarray(p_world) - T_wc[:3, 3])
    S = np.zeros((3, 3)) if cov_landmark is None else np.asarray(cov_landmark, dtype=np.float64)
    if cov_cam is not None:
        J = np.hstack([-skew(z), np.eye(3)])
        S = S + R @ J @ np.asarray(cov_cam) @ J.T @ R.T
    return 0.5 * (S + S.T)


class LoopCloser:
    """Turns re-identification hypotheses into loop-closure factors (see the
    module docstring); counts accepted / rejected closures."""

    def __init__(self, cfg: Config, odometry_sigma_per_frame: np.ndarray | None = None) -> None:
        self.cfg = cfg
        self.L = cfg.loops
        # PCM's clock is the distance walked, in decimetres (``walked``; frames where it is not given):
        # the drift between two closures d metres apart is taken as a random walk reaching
        # (drift_fraction, drift_rad_per_m) x d at d = pcm_reference_m
        k = np.sqrt(0.1 * self.L.pcm_reference_m)
        self.odo = np.array([self.L.drift_rad_per_m * k] * 3 + [self.L.drift_fraction * k] * 3)
        if odometry_sigma_per_frame is not None:
            self.odo = np.maximum(self.odo, np.asarray(odometry_sigma_per_frame, dtype=np.float64))
        self.seen: dict[int, _Seen] = {}
        self.linked: set[int] = set()
        self.closures: list = []  # accepted pcm.Closure
        self.events: list[ClosureEvent] = []
        self._pending: dict[frozenset, object] = {}
        self._next_id = 0
        self._lm_cov: dict[int, np.ndarray] = {}
        self._offered: dict[tuple[int, int], object] = {}  # candidates handed to a host, by pair
        self.reid_ms = 0.0
        self.tries = 0
        from egograph.backend.reid import ReidParams
        from egograph.sparse.config import resolve_up

        # open-loop VIO drifts in yaw and position only: 4-DoF corrections about the world's up
        # (the 4-DoF pose graph of VINS-Mono's loop closure), never a tilt fitted to a few noisy boxes
        self.params = ReidParams(min_similarity=float(self.L.reid_min_similarity),
                                 min_extent_ratio=float(self.L.reid_min_extent_ratio),
                                 up_axis=tuple(float(x) for x in resolve_up(self.L.up_axis)),
                                 gravity_aligned=bool(self.L.reid_yaw_only))

    # ---------------------------------------------------------- bookkeeping
    def observe(self, result, t: int) -> None:
        """Remember when each track was seen, its observation noise and appearance."""
        for o in result.observations:
            j = int(o.track_id)
            s = self.seen.get(j)
            emb = getattr(o, "embedding", None)
            if s is None:
                self.seen[j] = _Seen(t, t, float(o.sigma_t), None if emb is None else np.asarray(emb, dtype=np.float64),
                                     1, bool(o.moving))
            else:
                s.last, s.sigma_t, s.n = t, float(o.sigma_t), s.n + 1
                s.moved = s.moved or bool(o.moving)
                if emb is not None:
                    s.embedding = np.asarray(emb, dtype=np.float64)
            self._lm_cov.pop(j, None)

    def summary(self) -> dict:
        acc = [e for e in self.events if e.accepted]
        rej = [e for e in self.events if not e.accepted]
        return {
            "accepted": len(acc),
            "rejected": len(rej),
            "accepted_pairs": [[e.frame, a, b, i] for i, e in enumerate(acc) for a, b in e.pairs],  # frame, new, old, closure
            "rejected_reasons": _count(e.reason for e in rej),
            "tries": self.tries,
            "reid_ms_total": round(self.reid_ms, 3),
        }

    # ---------------------------------------------------------------- step
    def step(self, t: int, est, up) -> list[tuple[int, int, np.ndarray]]:
        """One re-identification try at frame ``t`` (every ``reid_every``
        frames) for egograph's keyframe estimator ``est``: the accepted
        closures' factors go into ``up.records``; returns the tracker's
        relabels ``(old track, new track, T)``."""
        if t % max(int(self.L.reid_every), 1) != 0:
            return []
        import time

        t0 = time.perf_counter()
        try:
            T_wc = est.camera_pose(t)
            G = T_wc @ np.linalg.inv(est.inputs[t])  # the graph's world from the input's at t
            K = est.keys.camera(int(est.kf_of[t]))
            found = self.find(t, est.layer, T_wc, lambda: est.marginal(K), est.marginal,
                              lambda f: float(est.walked[f]), G)
            return self.link(t, found, est.layer, up)
        finally:
            self.reid_ms += (time.perf_counter() - t0) * 1e3

    def candidates(self, t: int, layer, T_world_camera: np.ndarray, camera_cov: np.ndarray | None = None,
                   marginal=None, walked=None, input_to_graph: np.ndarray | None = None) -> list["ClosureCandidate"]:
        """For a host SLAM system: the closures PCM accepts at frame ``t``, as
        :class:`ClosureCandidate` s (object keys, relative pose, covariance);
        nothing is added to any graph. ``camera_cov``: the 6x6 marginal of the
        current camera (rotation, translation; its own frame), ``marginal(key)``
        an object key's (``None``: 5 cm), ``walked(frame)`` the path length at
        a frame (``None``: no drift term), ``input_to_graph`` the host graph's
        current correction of the input trajectory at ``t``, ``X(t) X̂_t^-1``
        (``None``: identity; PCM compares closures in the input's world). Accept one with
        :meth:`accept` (or add your own factor and call ``layer.link``)."""
        from egograph.backend.summary import closest_axis_permutation

        found = self.find(t, layer, np.asarray(T_world_camera, dtype=np.float64), camera_cov,
                          marginal or (lambda k: None), walked, input_to_graph)
        out = []
        for c, pairs, h in found:
            for a, b in pairs:
                ka, kb = layer.tracks[b].key, layer.tracks[a].key  # old, new
                D = np.eye(4)
                D[:3, :3] = closest_axis_permutation(layer.poses[ka][:3, :3], layer.poses[kb][:3, :3])
                cov = np.diag([self.L.loop_sigma_r ** 2] * 3 + [self.L.loop_sigma_t ** 2] * 3)
                out.append(ClosureCandidate(ka, kb, D, cov, t, float(h.score), ((a, b),), np.asarray(h.correction)))
                self._offered[(a, b)] = c
        return out

    def accept(self, cand: "ClosureCandidate", layer, up) -> bool:
        """The host took ``cand``: fuse its tracks in ``layer`` (the factor goes into ``up.records``)."""
        c = self._offered.pop(cand.pairs[0], None)
        if c is not None and any(x.id == c.id for x in self.closures):
            c = None  # another pair of the same closure was accepted already
        return bool(self.link(cand.frame, [(c, cand.pairs, None)], layer, up, correction=cand.correction))

    def find(self, t: int, layer, T_wc: np.ndarray, cov_cam, marginal, walked,
             input_to_graph: np.ndarray | None = None) -> list:
        """Queries and out-of-view landmarks of ``layer`` at frame ``t``,
        re-identification hypotheses and PCM: the accepted ``(closure, pairs,
        hypothesis)`` (pairs ``(new track, old track)``). A hypothesis'
        correction maps the graph's current world onto the map; PCM gets it
        composed with ``input_to_graph`` (``X(t) X̂_t^-1``), the correction of
        the input (drifting) world at t, so closures found before and after
        an accepted one (which moved the graph) are compared in one frame.
        ``cov_cam``: the camera's 6x6 marginal, or a function returning it
        (called only when there are both queries and candidates: a marginal
        of the keyframe graph costs tens of milliseconds)."""
        from egograph.backend import reid

        L = self.L
        queries, qtrack = [], []
        for j in layer.alive_tracks():
            s, tr = self.seen.get(j), layer.tracks[j]
            if (s is None or tr.moving or s.moved or j in self.linked or s.first < t - L.query_age_frames
                    or s.n < L.min_query_observations or s.last < t - max(int(L.reid_every), 1)
                    or tr.key not in layer.poses):
                continue
            T = layer.poses[tr.key]
            queries.append(reid.Query(index=len(queries), position=T[:3, 3].copy(),
                                      cov=np.eye(3) * max(s.sigma_t, 1e-3) ** 2, extent=_extent(layer, j),
                                      embedding=s.embedding))
            qtrack.append(j)
        if not queries:
            return []
        cands = []
        for j in layer.alive_tracks():
            s, tr = self.seen.get(j), layer.tracks[j]
            if (s is None or tr.moving or s.moved or s.last > t - L.min_absence_frames
                    or s.first >= t - L.query_age_frames or s.n < L.min_landmark_observations
                    or tr.key not in layer.poses):
                continue
            cands.append(j)
        if not cands:
            return []
        pos = np.stack([layer.poses[layer.tracks[j].key][:3, 3] for j in cands])
        near = np.argsort(np.linalg.norm(pos - T_wc[:3, 3], axis=1))[: int(L.max_landmarks)]
        self.tries += 1
        if callable(cov_cam):
            cov_cam = cov_cam()
        lms = []
        for i in near:
            j = cands[int(i)]
            key = layer.tracks[j].key
            cl = self._lm_cov.get(j)
            if cl is None:
                m = marginal(key)
                R = layer.poses[key][:3, :3]
                cl = R @ m[3:, 3:] @ R.T if m is not None else np.eye(3) * 0.05 ** 2
                self._lm_cov[j] = cl
            # the drift since the landmark was last seen bounds what the graph's (random-walk) marginal misses
            d = float(walked(t) - walked(self.seen[j].last)) if walked is not None else 0.0
            lever = float(np.linalg.norm(pos[int(i)] - T_wc[:3, 3]))
            extra = (L.drift_fraction * d) ** 2 + (L.drift_rad_per_m * d * lever) ** 2
            lms.append(reid.MapLandmark(track_id=j, position=pos[int(i)].copy(),
                                        cov=predicted_cov(T_wc, cov_cam, pos[int(i)], cl) + extra * np.eye(3),
                                        extent=_extent(layer, j), embedding=self.seen[j].embedding))
        hyps = reid.hypotheses(queries, lms, self.params)
        clock = int(round(10.0 * walked(t))) if walked is not None else t
        return self._decide(t, hyps, qtrack, T_wc, layer, input_to_graph, clock)

    def _decide(self, t, hyps, qtrack, T_wc, layer, input_to_graph: np.ndarray | None = None,
                clock: int | None = None) -> list:
        """PCM over the accepted closures and the pending hypotheses: the new
        closures to accept ``(closure, pairs, hypothesis)``; rejections logged."""
        from egograph.backend import pcm

        new = {}
        for h in hyps:
            pairs = tuple((qtrack[q], int(j)) for q, j in h.pairs)
            if not h.supported:
                self._reject(t, pairs, "a single look-alike with no constellation support")
                continue
            G = np.eye(4) if input_to_graph is None else np.asarray(input_to_graph, dtype=np.float64)
            C = np.asarray(h.correction, dtype=np.float64) @ G
            C[:3, :3] = _orthonormal(C[:3, :3])
            pivot = (np.linalg.inv(G) @ np.append(T_wc[:3, 3], 1.0))[:3]  # the camera in the input's world
            c = pcm.Closure(id=self._next_id, frame=t if clock is None else clock, correction=C,
                            cov=_closure_cov(h, layer, pairs) if h.cov is None else h.cov, pivot=pivot)
            self._next_id += 1
            key = frozenset(pairs)
            self._pending[key] = (c, pairs, h)
            new[c.id] = key
        # pending hypotheses whose young track aged out are dropped
        self._pending = {k: v for k, v in self._pending.items()
                         if all(a not in self.linked and self.seen[a].first >= t - self.L.query_age_frames for a, _ in v[1])}
        if not self._pending:
            return []
        pend = list(self._pending.values())
        accepted, rejected = pcm.consistent_set(list(self.closures) + [p[0] for p in pend], self.odo,
                                                float(self.L.pcm_chi2))
        acc = set(accepted)
        out, used_new, used_old = [], set(), set()
        for c, pairs, h in pend:
            k = frozenset(pairs)
            if c.id in rejected:
                if c.id in new:  # rejected now: logged once, dropped
                    self._reject(t, pairs, rejected[c.id])
                self._pending.pop(k, None)
                continue
            if c.id not in acc:
                continue
            others = len(acc - {c.id})
            if not ((len(pairs) >= 2 and others >= 1) or len(pairs) >= int(self.L.lone_closure_min_pairs)
                    or others >= int(self.L.single_pair_support)):
                continue  # not enough evidence yet: wait for more
            self._pending.pop(k, None)
            if any(a in used_new or a in self.linked or b in used_old for a, b in pairs):
                continue
            used_new.update(a for a, _ in pairs)
            used_old.update(b for _, b in pairs)
            out.append((c, pairs, h))
        return out

    def link(self, t: int, found: list, layer, up, correction: np.ndarray | None = None
             ) -> list[tuple[int, int, np.ndarray]]:
        """Fuse the accepted closures' tracks in ``layer`` (robust ``loop``
        Betweens into ``up.records``); returns the relabels ``(old, new, T)``."""
        s = np.array([self.L.loop_sigma_r] * 3 + [self.L.loop_sigma_t] * 3)
        out = []
        for c, pairs, h in found:
            T = h.correction if h is not None and correction is None else correction
            made = []
            for a, b in pairs:
                if a in self.linked or not layer.link(b, a, t, up, s):
                    continue
                made.append((a, b))
                self.linked.add(a)
                out.append((b, a, T))
                up.touched_keys.update((layer.tracks[b].key, layer.tracks[a].key))
            if made:
                if c is not None:
                    self.closures.append(c)
                self.events.append(ClosureEvent(t, tuple(made), True))
                log.info("frame %d: loop closure accepted: %s%s", t, ", ".join(f"track {a} -> {b}" for a, b in made),
                         f" (residual {float(h.residual_m):.3f} m)" if h is not None else "")
        return out

    def _reject(self, t: int, pairs, reason: str) -> None:
        self.events.append(ClosureEvent(t, tuple(pairs), False, reason))
        log.info("frame %d: loop closure rejected (%s): %s", t,
                 ", ".join(f"track {a} -> {b}" for a, b in pairs), reason)


def _orthonormal(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def _extent(layer, j: int) -> np.ndarray:
    sh = layer.shapes.get(layer.tracks[j].key)
    e = sh.extent if sh is not None else layer.tracks[j].extent
    return np.sort(np.asarray(e, dtype=np.float64))[::-1].copy()


def _closure_cov(h, layer, pairs) -> np.ndarray:
    """Tangent covariance (rotation, translation) of a hypothesis' correction:
    translation from its residual and the number of pairs, rotation from the
    spread of the matched objects (one object: 0.1 rad)."""
    n = max(len(pairs), 1)
    st = max(float(h.residual_m), 0.02) / np.sqrt(n) + 0.02
    if n >= 2:
        P = np.stack([layer.poses[layer.tracks[b].key][:3, 3] for _, b in pairs])
        spread = float(np.max(np.linalg.norm(P - P.mean(axis=0), axis=1)))
        sr = float(np.clip(st / max(spread, 0.1), 0.005, 0.2))
    else:
        sr = 0.1
    return np.diag([sr ** 2] * 3 + [st ** 2] * 3)


def _count(reasons) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in reasons:
        out[r] = out.get(r, 0) + 1
    return out


@dataclass
class ClosureCandidate:
    """A loop-closure candidate for a host SLAM system: the two object keys,
    the measured relative pose ``T_old_new`` (the ``D`` of the fusion) and its
    6x6 covariance (rotation, translation)."""

    old_key: int
    new_key: int
    relative_pose: np.ndarray
    covariance: np.ndarray
    frame: int
    score: float = 0.0
    pairs: tuple = field(default_factory=tuple)  # ((new track, old track),)
    correction: np.ndarray | None = None  # 4x4, map ≈ correction @ drifted world
