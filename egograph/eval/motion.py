"""Moving-object detection precision / recall (paper Sec. 5.1: "objects whose
3D box centres move by at least 0.10 m over the next Δt = 10 frames")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egograph.eval.data import GTArrays, RunTracks


def gt_moving(centers: np.ndarray, window: int = 10, min_displacement_m: float = 0.10) -> np.ndarray:
    """(N, G) bool: object g moves at frame t when
    ``max_{0 < k <= window, t + k < N} ||c_g(t + k) - c_g(t)|| >= min_displacement_m``.

    ``centers`` is (N, G, 3) with NaN where an object has no box (such
    frames never count as motion). Near the end of the sequence only the
    frames that exist are looked at.
    """
    c = np.asarray(centers, dtype=np.float64)
    N = c.shape[0]
    moved = np.zeros(c.shape[:2], dtype=bool)
    for k in range(1, min(int(window), N - 1) + 1):
        d = np.linalg.norm(c[k:] - c[:-k], axis=-1)
        moved[:-k] |= d >= min_displacement_m  # NaN compares False
    return moved


@dataclass(frozen=True)
class MotionScores:
    tp: int
    fp: int
    fn: int
    tn: int

    @property
    def precision(self) -> float:
        """Percent; NaN when nothing was predicted moving."""
        n = self.tp + self.fp
        return 100.0 * self.tp / n if n else float("nan")

    @property
    def recall(self) -> float:
        """Percent; NaN when nothing moved."""
        n = self.tp + self.fn
        return 100.0 * self.tp / n if n else float("nan")


def motion_scores(run: RunTracks, track_gt: np.ndarray, gt: GTArrays, moving_gt: np.ndarray) -> MotionScores:
    """Precision / recall of the tracks' ``moving`` flags against ``moving_gt``
    (N, G), over the (GT object, processed frame) pairs where the object is
    visible and has a track (a track whose GT counterpart it is). When
    several tracks stand for one object, the prediction is "any of the
    visible ones moves" (or of all of them when none is visible)."""
    F, G = run.num_frames, len(gt.ids)
    pos = run.row_frame
    ok = track_gt >= 0
    key = pos[ok] * G + track_gt[ok]
    vis, mov = run.visible[ok], run.moving[ok]
    has = np.zeros(F * G, dtype=bool)
    has_vis = np.zeros(F * G, dtype=bool)
    mov_any = np.zeros(F * G, dtype=bool)
    mov_vis = np.zeros(F * G, dtype=bool)
    has[key] = True
    has_vis[key[vis]] = True
    mov_any[key[mov]] = True
    mov_vis[key[vis & mov]] = True
    pred = np.where(has_vis, mov_vis, mov_any).reshape(F, G)
    pairs = has.reshape(F, G) & gt.visible[run.frames]
    truth = np.asarray(moving_gt, dtype=bool)[run.frames]
    p, t = pred[pairs], truth[pairs]
    return MotionScores(
        tp=int(np.count_nonzero(p & t)),
        fp=int(np.count_nonzero(p & ~t)),
        fn=int(np.count_nonzero(~p & t)),
        tn=int(np.count_nonzero(~p & ~t)),
    )
