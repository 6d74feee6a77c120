"""A static object observed with noise from many camera poses converges to
its true pose; the summarised factors carry the same information."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from egograph.backend import make_estimator
from egograph.backend.summary import closest_axis_permutation, summarise_poses
from egograph.backend.synthetic import camera_loop, perturb
from egograph.config import Config
from egograph.geometry import invert_pose, make_pose
from egograph.observations import FrameResult, Observation

SIG_T, SIG_R = 0.02, 0.02


def one_object_results(n=200, seed=0, T_wo=None):
    rng = np.random.default_rng(seed)
    cams = camera_loop(n, 30.0, period_s=n / 30.0)
    if T_wo is None:
        T_wo = make_pose(Rotation.from_euler("z", 0.7).as_matrix(), np.array([1.5, -0.5, 1.0]))
    out = []
    for t in range(n):
        Z = perturb(invert_pose(cams[t]) @ T_wo, SIG_T, SIG_R, rng)
        obs = Observation(7, t, int(t * 1e9 / 30), Z, np.array([0.3, 0.2, 0.1]), SIG_T, SIG_R, False, 400)
        out.append(FrameResult(t, int(t * 1e9 / 30), cams[t], [], [obs], []))
    return out, T_wo


def rot_angle(R):
    return float(np.linalg.norm(Rotation.from_matrix(R).as_rotvec()))


@pytest.mark.parametrize("mode", ["online", "online-slam", "offline"])
def test_static_object_converges(mode):
    results, T_wo = one_object_results()
    est = make_estimator(mode, Config())
    for r in results:
        est.update(r)
    fin = est.finalize()
    T = fin.objects[7].T_world_object
    # 200 observations with 2 cm per axis: the mean is good to ~0.25 cm per axis
    assert np.linalg.norm(T[:3, 3] - T_wo[:3, 3]) < 0.01
    assert rot_angle(T[:3, :3].T @ T_wo[:3, :3]) < 0.01
    assert fin.objects[7].covariance is not None
    assert fin.objects[7].covariance.shape == (6, 6)


def test_summaries_match_per_observation_factors():
    results, _ = one_object_results(n=120, seed=3)
    finals = []
    for k in (1, 10):
        cfg = Config()
        cfg.backend.static_obs_every = k
        cfg.backend.robust_kernel = "none"
        est = make_estimator("online", cfg)
        for r in results:
            est.update(r)
        finals.append(est.finalize())
        if k == 10:
            # 1, 1, 2, 4, 8, then every 10: far fewer factors than observations
            assert est.stats()["factors"]["object_prior"] < 25
    a, b = finals[0].objects[7], finals[1].objects[7]
    assert np.linalg.norm(a.T_world_object[:3, 3] - b.T_world_object[:3, 3]) < 1e-3
    # the summed information: translation variance sigma^2 / n in both
    np.testing.assert_allclose(np.diag(a.covariance)[3:], SIG_T**2 / 120, rtol=0.05)
    np.testing.assert_allclose(np.diag(b.covariance)[3:], SIG_T**2 / 120, rtol=0.05)


def test_summarise_poses_hand_computed():
    T = np.tile(np.eye(4), (2, 1, 1))
    T[1, :3, 3] = [1.0, 0.0, 0.0]
    T[1, :3, :3] = Rotation.from_euler("z", 0.2).as_matrix()
    mean, st, sr, n = summarise_poses(T, np.array([1.0, 2.0]), np.array([0.1, 0.1]), np.ones(2), None)
    # weights 1 and 1/4 on translation -> 0.25 / 1.25 = 0.2
    np.testing.assert_allclose(mean[:3, 3], [0.2, 0, 0], atol=1e-12)
    assert st == pytest.approx((1 + 0.25) ** -0.5)
    assert sr == pytest.approx(0.1 / np.sqrt(2))
    # equal rotation weights: the chordal mean of 0 and 0.2 rad about z is 0.1 rad
    assert rot_angle(mean[:3, :3]) == pytest.approx(0.1, abs=1e-9)
    assert n == 2


def test_summarise_poses_downweights_outlier():
    T = np.tile(np.eye(4), (5, 1, 1))
    T[4, :3, 3] = [5.0, 0, 0]  # 500 sigma away
    mean, *_ = summarise_poses(T, np.full(5, 0.01), np.full(5, 0.01), np.ones(5), 1.345)
    # whitened distance to the median: r = 5 / 0.01 = 500, Huber weight k / r
    w = 1.345 / 500
    np.testing.assert_allclose(mean[:3, 3], [5 * w / (4 + w), 0, 0], atol=1e-12)  # 3.4 mm, not 1 m


def test_closest_axis_permutation():
    R = Rotation.from_euler("z", 0.3).as_matrix()
    Q = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 degrees about z
    D = closest_axis_permutation(R, R @ Q @ Rotation.from_euler("x", 0.05).as_matrix())
    np.testing.assert_array_equal(D, Q)
