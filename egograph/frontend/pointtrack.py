"""2D point trackers for motion detection (Sec. 3.1.1).

Interface (:class:`PointTracker`): ``track(frames_gray, query_xy, query_frame=0)
-> (tracks (T, N, 2), visible (T, N))`` -- the CoTracker3-style window call:
``N`` query points given in frame ``query_frame`` of a window of ``T`` grey
frames, their positions in every frame, and whether each is still tracked.

Trackers that can also advance points one frame at a time implement
:class:`IncrementalPointTracker` (``step``); :class:`~egograph.frontend.motion.MotionDetector`
then keeps persistent point chains and costs one tracker step per frame,
instead of re-tracking its whole window.

* :class:`LKTracker` (default): OpenCV pyramidal Lucas-Kanade frame to frame,
  with a forward-backward consistency check.
* :class:`CoTracker3Tracker`: an adapter for a local CoTracker3 checkpoint
  (optional; needs torch). The paper's tracker.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from egograph.errors import ConfigError


@runtime_checkable
class PointTracker(Protocol):
    def track(
        self, frames_gray: list[np.ndarray], query_xy: np.ndarray, query_frame: int = 0
    ) -> tuple[np.ndarray, np.ndarray]: ...


@runtime_checkable
class IncrementalPointTracker(PointTracker, Protocol):
    def step(
        self, prev_gray: np.ndarray, next_gray: np.ndarray, xy: np.ndarray, init_xy: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]: ...


def _as_gray_u8(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY)
    if a.dtype != np.uint8:
        a = np.clip(a, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


class LKTracker:
    """Pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``) with a
    forward-backward check: a point is kept when tracking it forward then back
    returns within ``fb_threshold_px`` of where it started, and it stays inside
    the image."""

    def __init__(self, win_size: int = 21, max_level: int = 3, fb_threshold_px: float = 1.0,
                 min_eig_threshold: float = 1e-4, zero_motion: str = "failed", compete_ratio: float = 0.8):
        if win_size < 3 or max_level < 0:
            raise ConfigError(f"motion.lk_win_size must be >= 3 and lk_max_level >= 0, got {win_size}, {max_level}")
        if zero_motion not in ("failed", "compete", "off"):
            raise ConfigError(f'motion.lk_zero_motion must be "failed", "compete" or "off", got {zero_motion!r}')
        self.win = (int(win_size), int(win_size))
        self.max_level = int(max_level)
        self.fb_threshold_px = float(fb_threshold_px)
        self.min_eig_threshold = float(min_eig_threshold)
        self.zero_motion = zero_motion
        self.compete_ratio = float(compete_ratio)
        self._criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
        self.fb_subset = True  # False: the backward pass over every point (the same answer; for tests)

    def _lk(self, a: np.ndarray, b: np.ndarray, p: np.ndarray, init: np.ndarray | None = None):
        flags = 0
        guess = None
        if init is not None:
            guess = np.ascontiguousarray(init.reshape(-1, 1, 2), np.float32)
            flags = cv2.OPTFLOW_USE_INITIAL_FLOW
        q, st, err = cv2.calcOpticalFlowPyrLK(
            a, b, np.ascontiguousarray(p.reshape(-1, 1, 2), np.float32), guess, winSize=self.win,
            maxLevel=self.max_level, criteria=self._criteria, flags=flags, minEigThreshold=self.min_eig_threshold,
        )
        return q.reshape(-1, 2), st.reshape(-1).astype(bool), err.reshape(-1)

    def step(
        self, prev_gray: np.ndarray, next_gray: np.ndarray, xy: np.ndarray, init_xy: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance points ``xy`` (K, 2) from ``prev_gray`` to ``next_gray``:
        ``(xy_next (K, 2) float32, ok (K,) bool)``. ``init_xy`` (K, 2) is an
        optional first guess of the new positions (e.g. the points reprojected
        with the new camera pose), which lets LK follow fast camera rotations.
        Zero motion (``zero_motion``), what an object carried along with a
        turning head does in the image, is tried as well: ``"failed"`` for the
        points that fail from the guess, ``"compete"`` for every point (the
        zero-motion answer wins where the guess failed or where its LK
        residual is below ``compete_ratio`` times the guess's), ``"off"``."""
        p0 = np.ascontiguousarray(np.asarray(xy, dtype=np.float32).reshape(-1, 2))
        if len(p0) == 0:
            return p0.copy(), np.zeros(0, bool)
        a, b = _as_gray_u8(prev_gray), _as_gray_u8(next_gray)
        if init_xy is None:
            return self._fb(a, b, p0, None)[:2]
        init = np.asarray(init_xy, np.float32).reshape(-1, 2)
        init = np.where(np.isfinite(init), init, p0)
        p1, ok, err = self._fb(a, b, p0, init)
        if self.zero_motion == "compete":
            p1z, okz, errz = self._fb(a, b, p0, None)
            use = okz & (~ok | (errz < self.compete_ratio * err))
            p1[use] = p1z[use]
            ok |= use
        elif self.zero_motion == "failed":
            retry = np.flatnonzero(~ok)
            if len(retry):  # e.g. an object carried along with a turning head: the static guess is wrong
                p1r, okr, _ = self._fb(a, b, p0[retry], None)
                p1[retry[okr]] = p1r[okr]
                ok[retry[okr]] = True
        return p1, ok

    def _fb(self, a: np.ndarray, b: np.ndarray, p0: np.ndarray, init: np.ndarray | None):
        p1, st1, err = self._lk(a, b, p0, init)
        h, w = b.shape[:2]
        inside = (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
        ok = st1 & inside & np.all(np.isfinite(p1), axis=1)
        # The backward pass runs only on the points the forward pass kept (often ~10 % of them on
        # flat synthetic textures): LK tracks each point on its own (the same bits for a point
        # whatever the others), so this is the check over every point, minus the work whose
        # answer could not change ``ok``. It starts from the reverse of the guessed motion, never
        # from the answer.
        sub = np.flatnonzero(ok) if self.fb_subset else np.arange(len(p0))
        if len(sub):
            back = None if init is None else p1[sub] - (init[sub] - p0[sub])
            p0b, st2, _ = self._lk(b, a, p1[sub], back)
            fb = np.linalg.norm(p0b - p0[sub], axis=1)
            ok_sub = ok[sub] & st2 & (fb <= self.fb_threshold_px)
            ok = np.zeros(len(p0), bool)
            ok[sub] = ok_sub
        return p1, ok, err

    def track(
        self, frames_gray: list[np.ndarray], query_xy: np.ndarray, query_frame: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Chain :meth:`step` from ``query_frame`` forward to the last frame
        and backward to the first. A point lost once stays lost (its position
        is frozen at its last tracked value, ``visible`` False)."""
        T = len(frames_gray)
        q = np.asarray(query_xy, dtype=np.float32).reshape(-1, 2)
        if not 0 <= query_frame < T:
            raise ValueError(f"query_frame {query_frame} outside a window of {T} frames")
        tracks = np.zeros((T, len(q), 2), np.float32)
        vis = np.zeros((T, len(q)), bool)
        tracks[query_frame] = q
        vis[query_frame] = True
        for direction in (1, -1):
            xy, alive = q.copy(), np.ones(len(q), bool)
            t = query_frame
            while 0 <= t + direction < T and alive.any():
                nxt = t + direction
                idx = np.flatnonzero(alive)
                p1, ok = self.step(frames_gray[t], frames_gray[nxt], xy[idx])
                xy[idx[ok]] = p1[ok]
                alive[idx[~ok]] = False
                tracks[nxt] = xy
                vis[nxt] = alive
                t = nxt
            while 0 <= t + direction < T:  # everything lost: freeze
                t += direction
                tracks[t] = xy
        return tracks, vis


class DISFlowTracker:
    """Points moved by dense DIS optical flow (``cv2.DISOpticalFlow``) between
    consecutive frames, with a forward-backward check on the backward flow.

    Cost per step is two dense flows, whatever the number of points. Dense
    variational flow also fills in weakly textured surfaces (flat-shaded
    objects) where Lucas-Kanade has nothing to lock on to.
    """

    PRESETS = {"ultrafast": 0, "fast": 1, "medium": 2}

    def __init__(self, preset: str = "fast", fb_threshold_px: float = 1.0):
        if preset not in self.PRESETS:
            raise ConfigError(f"DIS preset must be one of {sorted(self.PRESETS)}, got {preset!r}")
        self.dis = cv2.DISOpticalFlow_create(self.PRESETS[preset])
        self.fb_threshold_px = float(fb_threshold_px)

    @staticmethod
    def _sample(flow: np.ndarray, xy: np.ndarray) -> np.ndarray:
        mx = np.ascontiguousarray(xy[:, 0].reshape(-1, 1), np.float32)
        my = np.ascontiguousarray(xy[:, 1].reshape(-1, 1), np.float32)
        return cv2.remap(flow, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 2)

    def step(
        self, prev_gray: np.ndarray, next_gray: np.ndarray, xy: np.ndarray, init_xy: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        p0 = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
        if len(p0) == 0:
            return p0.copy(), np.zeros(0, bool)
        a, b = _as_gray_u8(prev_gray), _as_gray_u8(next_gray)
        fwd = self.dis.calc(a, b, None)
        bwd = self.dis.calc(b, a, None)
        p1 = p0 + self._sample(fwd, p0)
        back = p1 + self._sample(bwd, p1)
        h, w = b.shape[:2]
        inside = (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
        ok = inside & (np.linalg.norm(back - p0, axis=1) <= self.fb_threshold_px) & np.all(np.isfinite(p1), axis=1)
        return p1, ok

    track = LKTracker.track


class HybridTracker:
    """LK first; the points LK loses are moved by dense DIS flow instead (dense
    flow carries weakly textured surfaces that LK cannot lock on to). The
    dense flow is only computed on frames where LK lost points."""

    def __init__(self, lk: LKTracker, dis: DISFlowTracker):
        self.lk, self.dis = lk, dis

    def step(
        self, prev_gray: np.ndarray, next_gray: np.ndarray, xy: np.ndarray, init_xy: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        p1, ok = self.lk.step(prev_gray, next_gray, xy, init_xy)
        lost = np.flatnonzero(~ok)
        if len(lost):
            p1d, okd = self.dis.step(prev_gray, next_gray, np.asarray(xy, np.float32).reshape(-1, 2)[lost])
            p1[lost[okd]] = p1d[okd]
            ok[lost[okd]] = True
        return p1, ok

    track = LKTracker.track


class CoTracker3Tracker:
    """CoTracker3 (the paper's point tracker) from a local checkpoint.

    ``checkpoint`` is a local file (nothing is downloaded): either a
    TorchScript export of the model (``torch.jit.load``), or a state dict for
    the ``cotracker`` package's ``CoTrackerPredictor`` when that package is
    installed. Both are called as ``model(video (1, T, 3, H, W) float in
    [0, 255], queries=(1, N, 3) [t, x, y])`` and return ``(tracks (1, T, N, 2),
    visibility (1, T, N))``. Needs torch.
    """

    def __init__(self, checkpoint: str | Path, device: str = "cpu"):
        path = str(checkpoint or "").strip()
        if not path:
            raise ConfigError(
                'motion.cotracker_checkpoint is empty: motion.tracker = "cotracker3" needs the path of a '
                'local CoTracker3 checkpoint (no downloads at run time), or use motion.tracker = "lk"'
            )
        p = Path(path).expanduser()
        if not p.is_file():
            raise ConfigError(f"motion.cotracker_checkpoint: {p} does not exist (CoTracker3 checkpoint file)")
        try:
            import torch
        except ImportError:
            raise ConfigError(
                "motion.tracker = \"cotracker3\" needs torch: pip install torch==2.13.0"
            ) from None
        self._torch = torch
        self.device = device
        try:
            self.model = torch.jit.load(str(p), map_location=device)
        except Exception:
            try:
                from cotracker.predictor import CoTrackerPredictor  # type: ignore[import-not-found]
            except ImportError:
                raise ConfigError(
                    f"motion.cotracker_checkpoint: {p} is not a TorchScript model and the cotracker "
                    "package is not installed to load it as a state dict"
                ) from None
            self.model = CoTrackerPredictor(checkpoint=str(p)).to(device)
        self.model.eval()

    def track(
        self, frames_gray: list[np.ndarray], query_xy: np.ndarray, query_frame: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        torch = self._torch
        g = np.stack([_as_gray_u8(f) for f in frames_gray]).astype(np.float32)
        video = torch.from_numpy(np.repeat(g[:, None], 3, axis=1))[None].to(self.device)
        q = np.asarray(query_xy, dtype=np.float32).reshape(-1, 2)
        queries = np.concatenate([np.full((len(q), 1), float(query_frame), np.float32), q], axis=1)
        with torch.no_grad():
            tracks, vis = self.model(video, queries=torch.from_numpy(queries)[None].to(self.device))
        return tracks[0].cpu().numpy().astype(np.float32), vis[0].cpu().numpy().astype(bool)


def make_point_tracker(cfg) -> PointTracker:
    """The tracker named by ``cfg.tracker`` (a :class:`~egograph.config.MotionConfig`)."""

    def lk() -> LKTracker:
        return LKTracker(cfg.lk_win_size, cfg.lk_max_level, cfg.fb_threshold_px, cfg.lk_min_eig_threshold,
                         cfg.lk_zero_motion)

    if cfg.tracker == "lk":
        return lk()
    if cfg.tracker == "dis":
        return DISFlowTracker("fast", cfg.fb_threshold_px)
    if cfg.tracker == "lk+dis":
        return HybridTracker(lk(), DISFlowTracker("fast", cfg.fb_threshold_px))
    if cfg.tracker == "cotracker3":
        return CoTracker3Tracker(cfg.cotracker_checkpoint)
    raise ConfigError(f'motion.tracker must be "lk", "dis", "lk+dis" or "cotracker3", got {cfg.tracker!r}')
