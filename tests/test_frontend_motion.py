"""Eq. 1-2 motion scores, the streaming MotionDetector and the point trackers."""

from __future__ import annotations

import numpy as np
import pytest

from egograph.config import MotionConfig
from egograph.errors import ConfigError
from egograph.frontend.motion import MotionDetector, mask_motion_scores, point_motion_scores
from egograph.frontend.pointtrack import CoTracker3Tracker, LKTracker, make_point_tracker

from test_frontend_scene import INTR, Plane, render, texture


def _line(step: np.ndarray, L: int = 11) -> np.ndarray:
    return np.cumsum(np.vstack([np.zeros(3), np.tile(step, (L - 1, 1))]), axis=0)


def test_point_scores_constant_velocity():
    P = _line(np.array([0.02, 0.0, 0.0]))[:, None, :]
    m, d, ok = point_motion_scores(P, steps=10)
    assert ok[0] and np.isclose(m[0], 10 * 0.02)
    np.testing.assert_allclose(d[0], [1.0, 0.0, 0.0])


def test_point_scores_back_and_forth():
    x = np.array([0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1], float) * 0.01  # 6 steps +x, 5 steps -x
    P = np.stack([x, np.zeros(12), np.zeros(12)], axis=1)[:, None, :]
    m, d, _ = point_motion_scores(P, steps=11)
    assert np.isclose(m[0], 0.11)
    np.testing.assert_allclose(d[0], [1 / 11, 0.0, 0.0])


def test_point_scores_missing_steps_and_slips():
    P = _line(np.array([0.0, 0.03, 0.04]))  # 0.05 m per step
    P_gap = P.copy()
    P_gap[5] = np.nan  # steps 4->5 and 5->6 invalid: 8 valid steps, mean scaled to 10
    P_slip = P.copy()
    P_slip[7:] += np.array([0.0, 0.0, 0.5])  # a 0.54 m jump at step 6->7 is a slip
    P_short = np.full_like(P, np.nan)
    P_short[:3] = P[:3]  # only 2 valid steps
    m, d, ok = point_motion_scores(np.stack([P_gap, P_slip, P_short], axis=1), steps=10,
                                   min_valid_steps=3, max_step=0.15)
    np.testing.assert_allclose(m[:2], [0.5, 0.5])
    np.testing.assert_allclose(d[:2], [[0.0, 0.6, 0.8]] * 2)
    assert list(ok) == [True, True, False] and m[2] == 0.0


def test_random_jitter_has_low_direction_score():
    rng = np.random.default_rng(3)
    P = np.cumsum(rng.normal(0.0, 0.02, (11, 400, 3)), axis=0)
    m, d, ok = point_motion_scores(P, steps=10)
    scores = mask_motion_scores(m, d, np.full(400, 4), tau_m=0.1, tau_d=0.1)
    s = scores[4]
    assert s.m > 0.2  # the points move a lot ...
    assert s.d_norm < 0.05  # ... in no consistent direction
    assert not s.moving and s.num_points == 400


def test_mask_scores_hand_computed():
    m = np.array([0.2, 0.4, 0.05, 0.3, 9.0])
    d = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.1, 0, 0], [0, 0, 0.05], [1, 0, 0]])
    owner = np.array([3, 3, 8, 8, 0])  # the last point is on no mask
    s = mask_motion_scores(m, d, owner, tau_m=0.1, tau_d=0.1)
    assert set(s) == {3, 8}
    assert np.isclose(s[3].m, 0.3) and np.isclose(s[3].d_norm, np.sqrt(0.5)) and s[3].moving
    assert np.isclose(s[8].m, 0.175) and np.isclose(s[8].d_norm, np.hypot(0.05, 0.025)) and not s[8].moving
    assert not mask_motion_scores(m, d, owner, 0.1, 0.1, min_points=3)[3].moving


# --------------------------------------------------------------------------- detector on rendered scenes

CFG = dict(grid_size=30, lk_win_size=11, lk_max_level=2)


def _planes(obj_velocity):
    return [
        Plane(1, 0.9, -1.0, 1.0, -1.0, 1.0, texture(1)),
        Plane(2, 0.6, -0.15, 0.15, -0.12, 0.12, texture(2), velocity=obj_velocity),
    ]


def _run(mode, obj_velocity, cam_velocity, n=14):
    md = MotionDetector(MotionConfig(mode=mode, **CFG), INTR)
    planes = _planes(obj_velocity)
    out, ready_at = [], []
    for t in range(n):
        got = md.push(render(planes, np.asarray(cam_velocity, float) * t, t))
        ready_at.append([f.index for f, _ in got])
        out += got
    tail = md.flush()
    return out + tail, ready_at, [f.index for f, _ in tail]


@pytest.mark.parametrize("mode", ["causal", "lookahead"])
def test_static_scene_with_moving_camera_scores_zero(mode):
    res, _, _ = _run(mode, (0.0, 0.0), (0.012, -0.006, 0.01))
    for frame, scores in res:
        for mid, s in scores.items():
            assert s.m < 0.02 and not s.moving, (frame.index, mid, s)
        # windows with at least min_valid_steps = 3 steps score the wall
        if (mode == "causal" and frame.index >= 3) or (mode == "lookahead" and frame.index <= 10):
            assert scores[1].num_points > 100


@pytest.mark.parametrize("mode", ["causal", "lookahead"])
def test_translating_object_scores_hand_computed_motion(mode):
    # the card moves 0.02 m per frame: m = 10 steps x 0.02 m = 0.2 m, d = (1, 0, 0); the camera moves too
    res, _, _ = _run(mode, (0.02, 0.0), (0.01, 0.005, 0.0))
    frames = range(10, 14) if mode == "causal" else range(0, 4)  # full windows
    for frame, scores in res:
        if frame.index not in frames:
            continue
        card, wall = scores[2], scores[1]
        assert card.moving and abs(card.m - 0.2) < 0.02 and card.d_norm > 0.9, (frame.index, card)
        assert not wall.moving and wall.m < 0.02


def test_ready_frames_per_mode():
    res, ready_at, tail = _run("causal", (0.0, 0.0), (0.0, 0.0, 0.0), n=5)
    assert ready_at == [[0], [1], [2], [3], [4]] and tail == []
    res, ready_at, tail = _run("lookahead", (0.0, 0.0), (0.0, 0.0, 0.0), n=12)
    assert ready_at == [[]] * 10 + [[0], [1]] and tail == list(range(2, 12))
    assert [f.index for f, _ in res] == list(range(12))


def test_lk_tracker_follows_a_known_shift():
    img = texture(5, 128)[..., 0]
    M = np.float32([[1, 0, 3.0], [0, 1, -2.0]])
    import cv2

    shifted = cv2.warpAffine(img, M, (128, 128), borderMode=cv2.BORDER_REFLECT)
    q = np.array([[40.0, 40.0], [64.0, 70.0], [90.0, 50.0]], np.float32)
    lk = LKTracker(15, 2, 0.5)
    tracks, vis = lk.track([img, shifted, img], q)
    assert vis.all()
    np.testing.assert_allclose(tracks[1], q + [3.0, -2.0], atol=0.05)
    np.testing.assert_allclose(tracks[2], q, atol=0.05)
    # queries in the last frame are tracked backwards
    tracks_b, vis_b = lk.track([img, shifted], q + [3.0, -2.0], query_frame=1)
    np.testing.assert_allclose(tracks_b[0], q, atol=0.05)
    # a point pushed out of the image is lost
    _, ok = lk.step(img, img, np.array([[200.0, 10.0]], np.float32))
    assert not ok[0]
    # dense flow and the LK + dense-flow fallback follow the same shift
    for name in ("dis", "lk+dis"):
        tr = make_point_tracker(MotionConfig(tracker=name))
        p1, ok = tr.step(img, shifted, q)
        assert ok.all(), name
        np.testing.assert_allclose(p1, q + [3.0, -2.0], atol=0.25)


def test_cotracker_checkpoint_errors(tmp_path):
    with pytest.raises(ConfigError, match="cotracker_checkpoint is empty"):
        CoTracker3Tracker("")
    with pytest.raises(ConfigError, match="does not exist"):
        CoTracker3Tracker(tmp_path / "nope.pth")
    with pytest.raises(ConfigError, match="cotracker_checkpoint is empty"):
        make_point_tracker(MotionConfig(tracker="cotracker3"))
    with pytest.raises(ConfigError, match='"lk", "dis", "lk\\+dis" or "cotracker3"'):
        make_point_tracker(MotionConfig(tracker="raft"))
    with pytest.raises(ConfigError, match="motion.mode"):
        MotionDetector(MotionConfig(mode="future"), INTR)


class _WindowLK:
    """A window-only tracker (like CoTracker3): the detector must call ``track``."""

    def __init__(self):
        self.lk = LKTracker(11, 2, 1.0)
        self.calls = 0

    def track(self, frames_gray, query_xy, query_frame=0):
        self.calls += 1
        return self.lk.track(frames_gray, query_xy, query_frame)


def test_window_tracker_path_matches_expected_motion():
    tr = _WindowLK()
    md = MotionDetector(MotionConfig(mode="lookahead", **CFG), INTR, tr)
    planes = _planes((0.02, 0.0))
    res = []
    for t in range(11):
        res += md.push(render(planes, np.zeros(3), t))
    (frame, scores), = res
    assert tr.calls == 1 and frame.index == 0
    assert scores[2].moving and abs(scores[2].m - 0.2) < 0.02


def test_stepwise_aggregate_equals_eq2_on_complete_tracks():
    from egograph.frontend.motion import mask_motion_scores_stepwise

    rng = np.random.default_rng(7)
    P = np.cumsum(rng.normal(0.0, 0.01, (11, 60, 3)) + [0.01, 0.0, 0.0], axis=0)
    owner = np.repeat([4, 9, 0], 20)
    a = mask_motion_scores_stepwise(P, owner, 10, 0.1, 0.1)
    m, d, _ = point_motion_scores(P, 10)
    b = mask_motion_scores(m, d, owner, 0.1, 0.1)
    assert set(a) == set(b) == {4, 9}
    for k in a:  # sum_i mean_n = mean_n sum_i when every point has every step
        assert np.isclose(a[k].m, b[k].m) and np.isclose(a[k].d_norm, b[k].d_norm)
        assert a[k].num_points == b[k].num_points == 20


def test_stepwise_aggregate_ignores_tracks_lost_when_motion_starts():
    from egograph.frontend.motion import mask_motion_scores_stepwise

    # an object still for 5 steps, then moving 0.04 m per step for 5 steps; one point is
    # tracked throughout, three are lost at the onset of motion (after step 5)
    x = np.array([0, 0, 0, 0, 0, 0, 0.04, 0.08, 0.12, 0.16, 0.20])
    P = np.zeros((11, 4, 3))
    P[:, :, 0] = x[:, None]
    P[6:, 1:] = np.nan
    s = mask_motion_scores_stepwise(P, np.full(4, 3), 10, 0.1, 0.1, min_valid_steps=2)[3]
    # per step: 5 x 0 (4 points each), then 5 x 0.04 (the one point left): m = 0.2, d = (0.5, 0, 0)
    assert np.isclose(s.m, 0.2) and np.isclose(s.d_norm, 0.5) and s.moving and s.num_points == 4
    # the per-point mean (Eq. 1 then Eq. 2) is pulled down by the lost tracks: (0.2 + 3 x 0) / 4
    m, d, ok = point_motion_scores(P, 10, min_valid_steps=2)
    assert np.isclose(mask_motion_scores(m, d, np.full(4, 3), 0.1, 0.1)[3].m, 0.05)
