"""A moving object's chain tracks a known trajectory; when it stops it becomes
a new static landmark linked to the chain (one identity, one history)."""

import numpy as np
import pytest

from egograph.backend import make_estimator
from egograph.backend.synthetic import camera_loop, perturb
from egograph.config import Config
from egograph.geometry import invert_pose, make_pose
from egograph.observations import FrameResult, Observation

FPS = 30.0
SIG = 0.02


def carried_object(seed=0):
    """Still for frames 0-39, carried 1 m along x at 1 m/s (frames 40-69),
    still again from frame 70 to 119."""
    rng = np.random.default_rng(seed)
    n = 120
    cams = camera_loop(n, FPS, period_s=40.0)
    truth = np.zeros((n, 3))
    for t in range(n):
        s = np.clip((t - 40) / 30.0, 0, 1)
        truth[t] = [1.0 + s, 0.5, 0.8]
    results, raw = [], []
    for t in range(n):
        T_wo = make_pose(np.eye(3), truth[t])
        Z = perturb(invert_pose(cams[t]) @ T_wo, SIG, SIG, rng)
        raw.append((cams[t] @ Z)[:3, 3])
        moving = 40 <= t <= 70
        obs = Observation(3, t, int(t * 1e9 / FPS), Z, np.array([0.1, 0.1, 0.2]), SIG, SIG, moving, 300)
        results.append(FrameResult(t, int(t * 1e9 / FPS), cams[t], [], [obs], []))
    return results, truth, np.array(raw)


@pytest.mark.parametrize("bounded", [False, True])
def test_online_chain_follows_motion_and_new_landmark_after_stop(bounded):
    results, truth, raw = carried_object()
    cfg = Config()
    cfg.backend.online_bounded = bounded
    est = make_estimator("online", cfg)
    online = {}
    history = {}
    for r in results:
        out = est.update(r)
        online[r.frame_index] = out[3]
        if r.frame_index == 90:  # at rest since frame 71, not yet retired (retire_after = 30)
            history = list(est.layer.tracks[3].history)
    # while carried the estimate is the current node O(3, t), within a few sigma
    for t in range(42, 70):
        assert online[t].moving
        assert np.linalg.norm(online[t].T_world_object[:3, 3] - truth[t]) < 0.08
    fin = est.finalize()
    assert not fin.objects[3].moving
    assert np.linalg.norm(fin.objects[3].T_world_object[:3, 3] - truth[-1]) < 0.01
    tr = est.layer.tracks[3]
    kinds = [est.keys.decode(k)[0] for _, k, _ in history]
    assert kinds[0] == "landmark" and kinds[-1] == "landmark" and kinds.count("landmark") == 2
    assert kinds.count("moving") == 31  # one node per carried frame (40..70)
    assert est.keys.decode(tr.key) == ("landmark", 3, 1)  # a NEW landmark, segment 1
    added = est.stats()["factors_added"]
    assert added["link"] == 2 and added["motion"] == 30
    now = est.stats()["factors"]
    if bounded:
        # 30 frames after the stop the past left the graph: landmark 0, the chain and its links;
        # what stays is the present landmark with its priors (the window of robust summaries and
        # the combined prior the older ones were folded into)
        assert [k for _, k, _ in tr.history] == [tr.key]
        assert set(now) == {"object_prior"} and now["object_prior"] <= cfg.backend.online_prior_window + 1
        assert est.stats()["num_keys"] == 1
        assert not any(est.isam.valueExists(k) for _, k, _ in history[:-1])
        assert set(est.layer.poses) == {tr.key}
    else:
        assert [k for _, k, _ in tr.history] == [k for _, k, _ in history]
        assert now["link"] == 2 and now["motion"] == 30


def test_offline_smoothed_trajectory_beats_raw_observations():
    results, truth, raw = carried_object(seed=1)
    est = make_estimator("offline", Config())
    for r in results:
        est.update(r)
    fin = est.finalize()
    assert len(fin.per_frame) == 120
    smoothed = np.array([fin.per_frame[t][3].T_world_object[:3, 3] for t in range(120)])
    err_s = np.linalg.norm(smoothed - truth, axis=1)
    err_raw = np.linalg.norm(raw - truth, axis=1)
    # moving part: smoothing reduces the error; static parts: a single landmark each
    assert np.sqrt(np.mean(err_s[40:71] ** 2)) < np.sqrt(np.mean(err_raw[40:71] ** 2))
    assert np.abs(err_s[:40]).max() < 0.015 and np.abs(err_s[75:]).max() < 0.015
    # the static frames before the motion share one estimate (one landmark)
    assert fin.per_frame[0][3] is fin.per_frame[39][3]
