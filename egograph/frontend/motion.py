"""Detecting moving objects (Sec. 3.1.1, Eq. 1-2).

An ``N x N`` grid of points is tracked in 2D over a window of ``Delta t``
frames; each tracked point is lifted to the WORLD frame at every frame of the
window (its depth and that frame's camera pose, Eq. 3), so the camera's own
motion cancels and only object motion remains. Per point (Eq. 1)::

    m_{n,t} = sum_i ||Delta p_{n,t,i}||,   d_{n,t} = mean_i Delta p_{n,t,i} / ||Delta p_{n,t,i}||

and per mask M_j (Eq. 2) the means of m and d over the points in the mask.
The mask is moving iff ``m >= tau_m`` and ``|d| >= tau_d``. Only points within
``max_point_depth_m`` (1 m) of the camera count. Which points belong to a mask,
and when (``motion.aggregate``): ``per_step`` (default) takes each displacement
from the points on the mask at both of its ends
(:func:`mask_motion_scores_per_step`), ``stepwise`` the points on the mask at
the scored frame (:func:`mask_motion_scores_stepwise`), ``points`` Eq. 1 per
point then Eq. 2 (:func:`point_motion_scores`, :func:`mask_motion_scores`).

Two windows (``motion.mode``):

* ``lookahead`` (the paper, offline): frame ``t`` is scored on frames
  ``t .. t+Dt`` (``Dt`` displacements); its score is ready when frame ``t+Dt``
  arrives.
* ``causal`` (online): frame ``t`` is scored on frames ``t-Dt .. t``, ready
  at once.

(Eq. 1 as printed sums ``Dt - 1`` displacements of a ``Dt``-point trajectory;
egograph uses ``Dt`` displacements so that the window matches the evaluation's
"moves within the next ``Dt`` frames".)

With an :class:`~egograph.frontend.pointtrack.IncrementalPointTracker` (LK)
the detector keeps persistent point chains on the grid: each frame advances
every live chain by one tracker step, drops duplicates in a grid cell and
re-seeds empty cells, so the cost per frame is one tracker call on at most
``N^2`` points, whatever ``Dt``. A window tracker (CoTracker3) is called once
per scored frame on a fresh grid.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from egograph.config import MotionConfig
from egograph.errors import ConfigError, InputError
from egograph.frontend.lifting import backproject, depth_edges
from egograph.frontend.mask_links import (cached_centroids, map_ids, reference_tables, relabel_to_reference,
                                          track_label)
from egograph.frontend.motion_scores import (  # re-exported: the Eq. 1-2 functions live there
    NO_MOTION,
    MotionScore,
    _per_step_scores,
    mask_motion_scores,
    mask_motion_scores_per_step,
    mask_motion_scores_stepwise,
    point_motion_scores,
    sample_depth,
)
from egograph.frontend.pointtrack import IncrementalPointTracker, PointTracker, make_point_tracker
from egograph.types import CameraIntrinsics, Frame

__all__ = [
    "MotionDetector", "MotionScore", "NO_MOTION", "mask_motion_scores", "mask_motion_scores_per_step",
    "mask_motion_scores_stepwise", "point_motion_scores", "sample_depth",
]


# --------------------------------------------------------------------------- detector


@dataclass
class _Rec:
    """One frame in the detector's window."""

    frame: Frame
    gray: np.ndarray
    depth: np.ndarray  # float32, NaN where invalid or on a depth edge
    owner_img: np.ndarray  # mask ids with hand pixels set to 0
    ids: np.ndarray  # (K,) int64 ascending chain ids alive at this frame (incremental mode)
    xy: np.ndarray  # (K, 2) float32
    P: np.ndarray  # (K, 3) world positions, NaN when no valid depth
    z: np.ndarray  # (K,) depth of each point in this frame, NaN when invalid
    own: np.ndarray  # (K,) mask id under each point in this frame (0 = none)
    # incremental mode: each chain's displacement from the previous frame, for aggregate = "per_step"
    step_ok: np.ndarray | None = None  # (K,) valid: tracked in both frames, on linked masks, near at one end
    step_prev_own: np.ndarray | None = None  # (K,) each chain's mask id in the previous frame (0 = none)
    step_len: np.ndarray | None = None  # (K,) metres
    step_unit: np.ndarray | None = None  # (K, 3)


def _relabelled(own: np.ndarray, keys: np.ndarray, vals: np.ndarray) -> np.ndarray:
    """``own`` with every id in ``keys`` (sorted) replaced by ``vals`` (non-zero; others unchanged)."""
    own = np.asarray(own, np.int64)
    mapped = map_ids(own, keys, vals)
    return np.where(mapped != 0, mapped, own)


_WINDOW_END = object()  # _advance_chains: the window's last record


def _chain_rows(prev_ids: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row of each chain ``ids`` in ``prev_ids`` (both sorted, ``prev_ids``
    non-empty) and whether it is there."""
    pos = np.clip(np.searchsorted(prev_ids, ids), 0, len(prev_ids) - 1)
    return pos, prev_ids[pos] == ids


def _gray(rgb: np.ndarray) -> np.ndarray:
    a = np.asarray(rgb)
    if a.ndim == 2:
        return a if a.dtype == np.uint8 else np.clip(a, 0, 255).astype(np.uint8)
    return cv2.cvtColor(a if a.dtype == np.uint8 else np.clip(a, 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)


class MotionDetector:
    """Streaming Eq. 1-2 scores per input mask id.

    ``push(frame)`` returns the frames whose scores are now ready, each with
    ``{mask id: MotionScore}`` for the masks of that frame that hold tracked
    points (masks without points are absent: treat as :data:`NO_MOTION`):
    in ``causal`` mode the pushed frame at once; in ``lookahead`` mode frame
    ``t - Dt`` when frame ``t`` arrives. ``flush()`` scores the frames still
    waiting at the end of the sequence (on shorter windows).
    """

    def __init__(
        self,
        cfg: MotionConfig,
        intrinsics: CameraIntrinsics,
        tracker: PointTracker | None = None,
    ):
        if cfg.mode not in ("causal", "lookahead"):
            raise ConfigError(f'motion.mode must be "causal" or "lookahead", got {cfg.mode!r}')
        if cfg.window < 2:
            raise ConfigError(f"motion.window must be >= 2, got {cfg.window}")
        if cfg.aggregate not in ("stepwise", "per_step", "points"):
            raise ConfigError(f'motion.aggregate must be "stepwise", "per_step" or "points", got {cfg.aggregate!r}')
        if cfg.grid_size < 1:
            raise ConfigError(f"motion.grid_size must be >= 1, got {cfg.grid_size}")
        if cfg.fill_missing not in ("mean", "interpolate"):
            raise ConfigError(f'motion.fill_missing must be "mean" or "interpolate", got {cfg.fill_missing!r}')
        if cfg.near_rule not in ("reference", "window"):
            raise ConfigError(f'motion.near_rule must be "reference" or "window", got {cfg.near_rule!r}')
        if cfg.depth_sampling not in ("bilinear", "nearest"):
            raise ConfigError(f'motion.depth_sampling must be "bilinear" or "nearest", got {cfg.depth_sampling!r}')
        self.cfg = cfg
        self.intrinsics = intrinsics
        self.K_inv = intrinsics.K_inv
        self.tracker = tracker if tracker is not None else make_point_tracker(cfg)
        self.incremental = isinstance(self.tracker, IncrementalPointTracker)
        self._recs: deque[_Rec] = deque()
        self._next_id = 0
        self._pending = 0  # lookahead: frames pushed but not scored yet
        N = cfg.grid_size
        W, H = intrinsics.width, intrinsics.height
        gx = (np.arange(N) + 0.5) * W / N - 0.5
        gy = (np.arange(N) + 0.5) * H / N - 0.5
        X, Y = np.meshgrid(gx, gy)  # row-major: cell = iy * N + ix
        self._grid = np.stack([X.ravel(), Y.ravel()], axis=1).astype(np.float32)
        # seed candidates per cell: an s x s sub-grid of the cell, nearest to its centre first
        S = max(int(cfg.seed_subgrid), 1)
        o = (np.arange(S) - (S - 1) / 2) / S
        ox, oy = np.meshgrid(o * W / N, o * H / N)
        order = np.argsort(np.hypot(ox, oy).ravel(), kind="stable")
        self._seed_offsets = np.stack([ox.ravel(), oy.ravel()], axis=1)[order].astype(np.float32)  # (S*S, 2)

    @property
    def scores_from_chains(self) -> bool:
        """Scores from the chains' displacements cached at push time alone
        (incremental tracker, ``per_step``): a pushed frame's images (grey,
        depth, mask) are never read again."""
        return self.incremental and self.cfg.aggregate == "per_step"

    # ---------------------------------------------------------------- helpers

    def _cells(self, xy: np.ndarray) -> np.ndarray:
        N, W, H = self.cfg.grid_size, self.intrinsics.width, self.intrinsics.height
        ix = np.clip(np.floor((xy[:, 0] + 0.5) * N / W), 0, N - 1).astype(np.int64)
        iy = np.clip(np.floor((xy[:, 1] + 0.5) * N / H), 0, N - 1).astype(np.int64)
        return iy * N + ix

    def _sample(self, rec: _Rec, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth (:func:`sample_depth`, ``motion.depth_sampling``), world
        position (Eq. 3) and owning mask id (nearest pixel) of ``xy``. A point
        on a hand or off every mask has no world position (a hand passing over
        a point drags it along: that is not object motion)."""
        H, W = rec.depth.shape
        c = np.clip(np.rint(xy[:, 0]).astype(np.int64), 0, W - 1)
        r = np.clip(np.rint(xy[:, 1]).astype(np.int64), 0, H - 1)
        if self.cfg.depth_sampling == "bilinear":
            d = sample_depth(rec.depth, xy)
        else:
            d = rec.depth[r, c].astype(np.float64)
        owner = rec.owner_img[r, c]
        d_lift = np.where(owner != 0, d, np.nan)
        P = backproject(xy[:, 0], xy[:, 1], d_lift, self.K_inv, rec.frame.T_world_camera)  # NaN depth -> NaN
        return d, P, owner

    def _eligible(self, d: np.ndarray, owner: np.ndarray) -> np.ndarray:
        lim = self.cfg.max_point_depth_m + self.cfg.seed_depth_margin_m
        with np.errstate(invalid="ignore"):
            return (owner != 0) & np.isfinite(d) & (d < lim)

    def _make_rec(self, frame: Frame, edges: np.ndarray | None) -> _Rec:
        if frame.mask is None or frame.depth is None:
            raise InputError("motion detection needs a mask and a depth image", None, frame.index)
        H, W = self.intrinsics.height, self.intrinsics.width
        if frame.mask.shape != (H, W) or frame.depth.shape != (H, W) or frame.rgb.shape[:2] != (H, W):
            raise InputError(
                f"image size {frame.rgb.shape[1]}x{frame.rgb.shape[0]} / mask {frame.mask.shape} / depth "
                f"{frame.depth.shape} differ from the intrinsics' {W}x{H}",
                None,
                frame.index,
            )
        depth = np.asarray(frame.depth, dtype=np.float32)
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(depth) & (depth > 0)
        if edges is None and self.cfg.depth_edge_threshold_m > 0:
            edges = depth_edges(depth, self.cfg.depth_edge_threshold_m, valid)
        if edges is not None:
            valid &= ~edges
        depth = np.where(valid, depth, np.float32(np.nan))
        owner = np.asarray(frame.mask)
        if frame.hand_mask is not None:
            owner = np.where(frame.hand_mask != 0, 0, owner)
        empty = np.zeros(0, np.int64)
        return _Rec(frame, _gray(frame.rgb), depth, owner, empty, np.zeros((0, 2), np.float32), np.zeros((0, 3)),
                    np.zeros(0), empty)

    def _seeds(self, rec: _Rec, centres: np.ndarray) -> np.ndarray:
        """One new point per free grid cell (``centres`` (F, 2)): the cell
        centre when it is eligible (on a mask, valid depth in range), else the
        first eligible point of the cell's ``seed_subgrid`` sub-grid (nearest
        to the centre first), so small and partly hidden masks get points."""
        J = len(self._seed_offsets)
        cand = (centres[:, None, :] + self._seed_offsets[None, :, :]).reshape(-1, 2)
        d, _, owner = self._sample(rec, cand)
        ok = self._eligible(d, owner).reshape(-1, J)
        first = np.argmax(ok, axis=1)
        has = ok[np.arange(len(ok)), first]
        return cand.reshape(-1, J, 2)[np.flatnonzero(has), first[has]]

    def _reproject(self, P: np.ndarray, xy: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
        """Where world points ``P`` appear in a camera at ``T_world_camera`` if
        they are static: the tracker's first guess, so a fast head turn does
        not throw 2D tracking off. Points without depth keep ``xy``."""
        T = np.linalg.inv(T_world_camera)
        Xc = P @ T[:3, :3].T + T[:3, 3]
        K = self.intrinsics
        with np.errstate(invalid="ignore", divide="ignore"):
            z = Xc[:, 2]
            uv = np.stack([K.fx * Xc[:, 0] / z + K.cx, K.fy * Xc[:, 1] / z + K.cy], axis=1)
            good = np.isfinite(uv).all(axis=1) & (z > 1e-6)
        return np.where(good[:, None], uv, xy).astype(np.float32)

    def _advance_chains(self, rec: _Rec, prev: Any = _WINDOW_END) -> None:
        """Incremental mode: move the chains of ``prev`` (the previous frame's
        record; by default the window's last) into ``rec``, drop duplicates
        per grid cell (the oldest chain wins), drop chains that left the
        working depth range, re-seed empty cells."""
        if prev is _WINDOW_END:
            prev = self._recs[-1] if self._recs else None
        ids = np.zeros(0, np.int64)
        xy = np.zeros((0, 2), np.float32)
        if prev is not None and len(prev.ids):
            guess = self._reproject(prev.P, prev.xy, rec.frame.T_world_camera)
            xy1, ok = self.tracker.step(prev.gray, rec.gray, prev.xy, guess)  # type: ignore[attr-defined]
            ids, xy = prev.ids[ok], np.asarray(xy1, np.float32)[ok]
            if len(ids):
                _, first = np.unique(self._cells(xy), return_index=True)  # ids ascending: first = oldest
                first.sort()
                ids, xy = ids[first], xy[first]
            if len(ids):
                d, _, _ = self._sample(rec, xy)
                with np.errstate(invalid="ignore"):
                    far = d >= self.cfg.max_point_depth_m + self.cfg.seed_depth_margin_m
                ids, xy = ids[~far], xy[~far]
        free = np.ones(len(self._grid), bool)
        free[self._cells(xy)] = False
        seeds = self._seeds(rec, self._grid[free])
        new_ids = np.arange(self._next_id, self._next_id + len(seeds), dtype=np.int64)
        self._next_id += len(seeds)
        rec.ids = np.concatenate([ids, new_ids])
        rec.xy = np.concatenate([xy, seeds]).astype(np.float32)
        rec.z, rec.P, rec.own = self._sample(rec, rec.xy)
        if self.cfg.aggregate == "per_step" and prev is not None:
            self._step_from(prev, rec)

    def _step_from(self, prev: _Rec, rec: _Rec) -> None:
        """Each chain's displacement from ``prev`` to ``rec`` (computed once,
        reused by the ``Dt`` windows that contain it): valid as in
        :func:`mask_motion_scores_per_step`."""
        K = len(rec.ids)
        rec.step_ok, rec.step_len, rec.step_unit = np.zeros(K, bool), np.zeros(K), np.zeros((K, 3))
        rec.step_prev_own = np.zeros(K, np.int64)
        if K == 0 or len(prev.ids) == 0:
            return
        pos, hit = _chain_rows(prev.ids, rec.ids)
        dp = rec.P - prev.P[pos]
        length = np.linalg.norm(dp, axis=1)
        lim = self.cfg.max_point_depth_m
        prev_own = np.where(hit, prev.own[pos], 0).astype(np.int64)
        with np.errstate(invalid="ignore"):  # "the same mask at both ends" is decided per window (_score)
            ok = (hit & np.isfinite(length) & (length <= self.cfg.max_step_m) & (rec.own != 0) & (prev_own != 0)
                  & ((rec.z < lim) | (prev.z[pos] < lim)))
        rec.step_prev_own = prev_own
        rec.step_ok, rec.step_len = ok, np.where(ok, length, 0.0)
        rec.step_unit = np.where(ok[:, None], dp, 0.0) / np.where(length > 0, length, 1.0)[:, None]

    def _trajectories(
        self, recs: list[_Rec], ref: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """World trajectories (L, K, 3) of the points of ``recs[ref]``, their
        depths (L, K) and mask ids (L, K) in every frame (NaN / 0 where lost
        or invalid) and their owning mask (K,) at the reference frame. With
        ``require_same_mask`` a point has no position in the frames where it is not on the mask
        it belongs to at the reference frame (it slipped onto another
        object or the background: not the motion of its mask)."""
        r = recs[ref]
        if self.incremental:
            q_ids, q_xy = r.ids, r.xy
            P = np.full((len(recs), len(q_ids), 3), np.nan)
            Z = np.full((len(recs), len(q_ids)), np.nan)
            O = np.zeros((len(recs), len(q_ids)), np.int64)
            for l, rec in enumerate(recs):
                if len(rec.ids) == 0 or len(q_ids) == 0:
                    continue
                pos = np.clip(np.searchsorted(rec.ids, q_ids), 0, len(rec.ids) - 1)
                hit = rec.ids[pos] == q_ids
                P[l, hit] = rec.P[pos[hit]]
                Z[l, hit] = rec.z[pos[hit]]
                O[l, hit] = rec.own[pos[hit]]
        else:
            d0, _, own0 = self._sample(r, self._grid)
            q_xy = self._grid[self._eligible(d0, own0)]
            P = np.full((len(recs), len(q_xy), 3), np.nan)
            Z = np.full((len(recs), len(q_xy)), np.nan)
            O = np.zeros((len(recs), len(q_xy)), np.int64)
            if len(q_xy):
                tracks, vis = self.tracker.track([x.gray for x in recs], q_xy, query_frame=ref)
                for l, rec in enumerate(recs):
                    zl, Pl, ol = self._sample(rec, np.asarray(tracks[l], np.float32))
                    P[l] = np.where(vis[l][:, None], Pl, np.nan)
                    Z[l] = np.where(vis[l], zl, np.nan)
                    O[l] = np.where(vis[l], ol, 0)
        d_ref, _, owner = self._sample(r, q_xy)
        Z[ref] = d_ref
        if self.cfg.require_same_mask:
            off = relabel_to_reference(O, ref, P, self.cfg.mask_link_max_m) != np.asarray(owner, np.int64)[None, :]
            P[off] = np.nan
            Z[off] = np.nan
        return P, Z, O, owner

    def _window_trajectories(self, recs: list[_Rec]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Incremental mode: world positions (L, K, 3), depths (L, K) and
        mask ids (L, K) of every chain alive somewhere in the window."""
        ids = np.unique(np.concatenate([r.ids for r in recs]))
        L, K = len(recs), len(ids)
        P = np.full((L, K, 3), np.nan)
        Z = np.full((L, K), np.nan)
        O = np.zeros((L, K), np.int64)
        for l, rec in enumerate(recs):
            if len(rec.ids):
                col = np.searchsorted(ids, rec.ids)  # every rec id is in ids
                P[l, col], Z[l, col], O[l, col] = rec.P, rec.z, rec.own
        return P, Z, O

    def _near(self, Z: np.ndarray, ref: int) -> np.ndarray:
        """The points (K,) that count: within ``max_point_depth_m`` of the
        camera at the scored frame (``near_rule = "reference"``), or at any
        frame of the window where they are tracked (``"window"``)."""
        lim = self.cfg.max_point_depth_m
        with np.errstate(invalid="ignore"):
            if self.cfg.near_rule == "window":
                return np.any(Z < lim, axis=0) & np.isfinite(Z[ref])
            return Z[ref] < lim

    def _score(self, recs: list[_Rec], ref: int) -> tuple[Frame, dict[int, MotionScore]]:
        cfg = self.cfg
        if cfg.aggregate == "per_step" and self.incremental:
            # every chain of the window, from the displacements cached at push time
            # each displacement's mask, in the scored frame's ids (mask_links: ids need not persist)
            cents = [cached_centroids(r) for r in recs] if cfg.mask_link_max_m > 0 else None
            to_ref = reference_tables([(r.ids, r.own, r.P) for r in recs], ref, cfg.mask_link_max_m, cents)
            parts = []
            for s, r in enumerate(recs[1:]):
                if r.step_ok is None:
                    continue
                m1, m0 = map_ids(r.own, *to_ref[s + 1]), map_ids(r.step_prev_own, *to_ref[s])
                ok = r.step_ok & (m1 != 0) & (m1 == m0)
                parts.append((np.full(int(ok.sum()), s), r.ids[ok], m1[ok], r.step_len[ok], r.step_unit[ok]))
            if not parts:
                return recs[ref].frame, {}
            step, point, mask, length, unit = (np.concatenate(c) for c in zip(*parts))
            scores = _per_step_scores(step, point, mask.astype(np.int64), length, unit, len(recs) - 1, cfg.window,
                                      cfg.tau_m, cfg.tau_d, cfg.min_valid_steps, cfg.min_points_per_mask,
                                      cfg.fill_missing)
            return recs[ref].frame, scores
        if cfg.aggregate == "per_step":  # window tracker: the scored frame's grid
            P, Z, O, _ = self._trajectories(recs, ref)
            with np.errstate(invalid="ignore"):
                near = Z < cfg.max_point_depth_m
            scores = mask_motion_scores_per_step(P, relabel_to_reference(O, ref, P, cfg.mask_link_max_m), cfg.window, cfg.tau_m, cfg.tau_d, near, cfg.min_valid_steps,
                                                 cfg.max_step_m, cfg.min_points_per_mask, cfg.fill_missing)
            return recs[ref].frame, scores
        P, Z, _, owner = self._trajectories(recs, ref)
        owner = np.where(self._near(Z, ref), owner, 0)
        if cfg.aggregate == "stepwise":
            scores = mask_motion_scores_stepwise(P, owner, cfg.window, cfg.tau_m, cfg.tau_d, cfg.min_valid_steps,
                                                 cfg.max_step_m, cfg.min_points_per_mask, cfg.fill_missing)
        else:
            m, d, valid = point_motion_scores(P, cfg.window, cfg.min_valid_steps, cfg.max_step_m)
            scores = mask_motion_scores(m, d, np.where(valid, owner, 0), cfg.tau_m, cfg.tau_d,
                                        cfg.min_points_per_mask)
        return recs[ref].frame, scores

    # ---------------------------------------------------------------- API

    def push(self, frame: Frame, edges: np.ndarray | None = None) -> list[tuple[Frame, dict[int, MotionScore]]]:
        """Add the next frame; ``edges`` may pass a precomputed depth-edge image."""
        prev = self._recs[-1] if self._recs else None
        return self.push_prepared(self.prepare(frame, edges, prev), None if prev is None else prev.frame.index)

    def prepare(self, frame: Frame, edges: np.ndarray | None = None, prev: _Rec | None = None) -> _Rec:
        """The part of :meth:`push` that does not depend on the tracker: the
        frame's record, and in incremental mode its point chains advanced
        from ``prev`` (the record prepared for the previous frame; the LK
        step, the re-seeding, the displacements). ``egograph run`` may call
        it in a worker process (:mod:`egograph.frontend.parallel`), ahead of
        the tracker: nothing it computes reads the tracker's labels
        (:meth:`relabel` only renames non-zero mask ids, and the one value
        that carries them, each chain's mask in the previous frame, is read
        again from the window in :meth:`push_prepared`)."""
        if prev is not None and frame.index <= prev.frame.index:
            raise InputError(
                f"frames must arrive in increasing order (got {frame.index} after {prev.frame.index})",
                None,
                frame.index,
            )
        rec = self._make_rec(frame, edges)
        if self.incremental:
            self._advance_chains(rec, prev)
        return rec

    def push_prepared(self, rec: _Rec, prev_index: int | None) -> list[tuple[Frame, dict[int, MotionScore]]]:
        """Add a record from :meth:`prepare` (prepared after the frame
        ``prev_index``, which must be the last one pushed) and score what is ready."""
        last = self._recs[-1].frame.index if self._recs else None
        if last != prev_index:
            raise RuntimeError(f"motion record of frame {rec.frame.index} was prepared after frame {prev_index}, "
                               f"but the window ends at frame {last}")
        if self._recs and rec.step_prev_own is not None and len(rec.ids) and len(self._recs[-1].ids):
            prev = self._recs[-1]  # its mask ids as the tracker has relabelled them by now
            pos, hit = _chain_rows(prev.ids, rec.ids)
            rec.step_prev_own = np.where(hit, prev.own[pos], 0).astype(np.int64)
        self._recs.append(rec)
        L = self.cfg.window + 1  # Dt displacements
        while len(self._recs) > L:
            self._recs.popleft()
        recs = list(self._recs)
        if self.cfg.mode == "causal":
            return [self._score(recs, len(recs) - 1)]
        self._pending += 1
        if len(recs) == L:
            self._pending -= 1
            return [self._score(recs, 0)]
        return []

    def relabel(self, frame_index: int, track_of_mask: dict[int, int]) -> None:
        """The tracker's answer for a frame still in the window: which track
        each of its masks was associated with. The frame's points then carry
        the tracks' ids (:func:`~egograph.frontend.mask_links.track_label`,
        persistent across frames whatever the input's mask ids), so the
        windows that contain it link its masks to the scored frame's by
        track, not by a chain of per-step links. Masks the tracker did not
        see keep their input ids."""
        for k, rec in enumerate(self._recs):
            if rec.frame.index != frame_index:
                continue
            keys = np.array(sorted(track_of_mask), dtype=np.int64)
            vals = np.array([track_label(track_of_mask[int(m)]) for m in keys], dtype=np.int64)
            rec.own = _relabelled(rec.own, keys, vals)
            if not self.scores_from_chains:  # else the image of a pushed frame is never read again
                rec.owner_img = _relabelled(rec.owner_img, keys, vals)
            if k + 1 < len(self._recs) and self._recs[k + 1].step_prev_own is not None:
                nxt = self._recs[k + 1]
                nxt.step_prev_own = _relabelled(nxt.step_prev_own, keys, vals)
            return

    def flush(self) -> list[tuple[Frame, dict[int, MotionScore]]]:
        """Score the frames still waiting (lookahead mode), on the shorter
        windows that remain; then reset the detector."""
        out = []
        recs = list(self._recs)
        if self.cfg.mode == "lookahead":
            for k in range(len(recs) - self._pending, len(recs)):
                out.append(self._score(recs[k:], 0))
        self.reset()
        return out

    def reset(self) -> None:
        self._recs.clear()
        self._pending = 0
