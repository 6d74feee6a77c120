"""Moving-object precision / recall and camera ATE / RPE on hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest

from egograph.eval.motion import MotionScores, gt_moving, motion_scores
from egograph.eval.trajectory import trajectory_errors
from egograph.eval.testing import gt_tables, run_tracks


def step_centres() -> np.ndarray:
    """15 frames, 2 objects. A sits at x = 0 up to frame 10 and at x = 0.15
    from frame 11 on; B never moves."""
    c = np.zeros((15, 2, 3))
    c[11:, 0, 0] = 0.15
    c[:, 1, 0] = 2.0
    return c


def test_gt_moving_looks_ahead_ten_frames():
    """A moves at t when some t + k, 0 < k <= 10, is >= 0.10 m from c(t):
    frame 11 is within reach from t = 1 .. 10; at t = 0 it is 11 frames
    ahead, and from t = 11 on A is still. B never moves."""
    m = gt_moving(step_centres(), window=10, min_displacement_m=0.10)
    np.testing.assert_array_equal(np.flatnonzero(m[:, 0]), np.arange(1, 11))
    assert not m[:, 1].any()


def test_gt_moving_threshold_and_missing_boxes():
    c = np.zeros((3, 1, 3))
    c[1, 0, 0] = 0.1  # exactly the threshold counts
    c[2, 0] = np.nan  # no box: never a motion
    np.testing.assert_array_equal(gt_moving(c, window=1)[:, 0], [True, False, False])


def test_motion_precision_recall():
    """GT: A moves at frames 1..10, B never. Track 1 (A) exists at frames
    0..12 flagged moving at 5..12; track 2 (B) at every frame, moving at
    0..1, but B is hidden at frame 0; track 3 has no GT and always moves.
    Pairs (object visible and tracked): A at 0..12, B at 1..14.
    A: TP 5..10 = 6, FP 11, 12 = 2, FN 1..4 = 4, TN frame 0 = 1.
    B: FP frame 1 = 1, TN 2..14 = 13.
    P = 6 / 9 = 66.67 %, R = 6 / 10 = 60 %."""
    gt = gt_tables(step_centres(), np.array([[1, 0]] + [[1, 1]] * 14))
    frames = []
    for t in range(15):
        objs = []
        if t <= 12:
            objs.append((1, [0, 0, 0], 0, True))
        objs.append((2, [2, 0, 0], 1, True))
        objs.append((3, [9, 9, 9], -1, True))
        frames.append(objs)
    moving = [(i == 1 and 5 <= t <= 12) or (i == 2 and t <= 1) or i == 3 for t, f in enumerate(frames) for (i, *_r) in f]
    run = run_tracks(frames, moving=moving)
    s = motion_scores(run, run.mask_ids, gt, gt_moving(gt.centers))
    assert (s.tp, s.fp, s.fn, s.tn) == (6, 3, 4, 14)
    assert s.precision == pytest.approx(200 / 3) and s.recall == pytest.approx(60.0)


def test_motion_scores_undefined_without_positives():
    s = MotionScores(tp=0, fp=0, fn=0, tn=5)
    assert np.isnan(s.precision) and np.isnan(s.recall)


def poses(xs, ys, zs) -> np.ndarray:
    T = np.tile(np.eye(4), (len(xs), 1, 1))
    T[:, 0, 3] = xs
    T[:, 1, 3] = ys
    T[:, 2, 3] = zs
    return T


def test_ate_rpe_against_reference():
    """Reference: 5 poses 1 m apart along x, zig-zagging 1 m in z (not
    collinear, so SE(3) alignment is defined). Run: the same shifted 0.1 m
    in y -> ATE 0.1 m, RPE 0 (relative motion exact). Input: y alternating
    +0.2, -0.2 -> ATE 0.2 m; every step is off by 0.4 m in y -> RPE 0.4 m.
    With SE(3) alignment the run's constant shift disappears (ATE 0)."""
    x = np.arange(5.0)
    z = np.array([0.0, 1, 0, 1, 0])
    ref = poses(x, np.zeros(5), z)
    est = poses(x, np.full(5, 0.1), z)
    inp = poses(x, 0.2 * np.array([1, -1, 1, -1, 1]), z)
    st = np.arange(5) * 100_000_000
    s = trajectory_errors(st, est, ref, inp)
    assert s.ate_rmse == pytest.approx(0.1)
    assert s.rpe_rmse == pytest.approx(0.0, abs=1e-12)
    assert s.input_ate_rmse == pytest.approx(0.2)
    assert s.input_rpe_rmse == pytest.approx(0.4)
    assert trajectory_errors(st, est, ref, inp, align=True).ate_rmse == pytest.approx(0.0, abs=1e-9)
