"""``ObjectLayer`` inside a caller-owned GTSAM graph gives the same object
estimates as egograph's own estimators (same factors)."""

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import C

from egograph.backend import ObjectLayer, make_estimator
from egograph.backend.online import isam2_params
from egograph.backend.synthetic import make_problem, split_track
from egograph.config import Config
from egograph.geometry import invert_pose
from factors.keys import KeyScheme
from factors.noise import pose_sigmas
from factors.records import to_factor


def test_layer_in_caller_isam2_matches_online_estimator():
    pb = make_problem(n_frames=150, n_static=12, n_moving=2, obs_per_frame=8, seed=4, period_s=5.0, move_frames=40,
                      outlier_rate=0.05)
    split_track(pb, 2, 40)
    cfg = Config()
    cfg.backend.online_bounded = False  # every factor the layer emits stays, as in the caller's graph
    est = make_estimator("online", cfg)
    for r in pb.results:
        est.update(r)
    ours = est.finalize().objects

    isam = gtsam.ISAM2(isam2_params(cfg))  # the caller's solver
    everything = gtsam.NonlinearFactorGraph()
    layer = ObjectLayer(cfg.backend, object_symbol="q", motion_symbol=None, camera_key=None)
    for r in pb.results + [None]:
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        up = layer.add_frame(r, g, v) if r is not None else layer.flush(g, v)
        isam.update(g, v)
        everything.push_back(g)
        layer.set_poses({k: isam.calculateEstimatePose3(k).matrix() for k in up.touched_keys})

    assert set(layer.alive_tracks()) == set(ours) and 40 not in ours
    # the same factors: both graphs have the same error at corresponding values
    ours_graph = gtsam.NonlinearFactorGraph()
    for rec in est.records:
        ours_graph.add(to_factor(rec, est.layer.kernel))
    assert ours_graph.size() == everything.size()
    mine, theirs = gtsam.Values(), gtsam.Values()
    rng = np.random.default_rng(0)
    for j, tr in est.layer.tracks.items():
        for (f1, k1, m1), (f2, k2, m2) in zip(tr.history, layer.tracks[j].history, strict=True):
            assert (f1, m1) == (f2, m2)
            T = gtsam.Pose3(est.layer.poses[k1]).retract(rng.normal(0, 0.05, 6))
            mine.insert(k1, T)
            theirs.insert(k2, T)
    assert ours_graph.error(mine) > 1.0
    assert everything.error(theirs) == pytest.approx(ours_graph.error(mine), rel=1e-12)
    for j, e in ours.items():
        k = layer.current_key(j)
        assert chr(gtsam.Symbol(k).chr()) == "q"
        # iSAM2's relinearisation points depend on the variable ordering (key
        # names), so the incremental estimates agree to well under a centimetre
        np.testing.assert_allclose(isam.calculateEstimatePose3(k).matrix(), e.T_world_object, atol=5e-3)
        np.testing.assert_allclose(layer.extent(j), e.extent)


def test_layer_in_caller_vo_graph_matches_offline_batch():
    """A caller's visual-odometry graph (camera keys C(t), its own priors and
    odometry) hosting the object factors, solved by the caller's LM, equals
    egograph's offline batch with camera refinement."""
    pb = make_problem(n_frames=90, n_static=8, n_moving=1, obs_per_frame=6, seed=5, period_s=3.0, move_frames=30,
                      drift_yaw_per_s=0.02, drift_trans_per_s=0.05)
    cfg = Config()
    cfg.backend.optimize_cameras_offline = True
    cfg.backend.slam_obs_every = 1
    cfg.backend.offline_relative_tol = 1e-6
    est = make_estimator("offline", cfg)
    for r in pb.results:
        est.update(r)
    ours = est.finalize()

    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    sp = gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas(cfg.backend.camera_prior_sigma_t, cfg.backend.camera_prior_sigma_r))
    so = gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas(cfg.backend.odometry_sigma_t, cfg.backend.odometry_sigma_r))
    layer = ObjectLayer(cfg.backend, object_symbol="p", motion_symbol="m", camera_key=lambda f: C(f))
    for r in pb.results:
        t = r.frame_index
        graph.add(gtsam.PriorFactorPose3(C(t), gtsam.Pose3(r.T_world_camera), sp))
        if t:
            odo = invert_pose(pb.results[t - 1].T_world_camera) @ r.T_world_camera
            graph.add(gtsam.BetweenFactorPose3(C(t - 1), C(t), gtsam.Pose3(odo), so))
        values.insert(C(t), gtsam.Pose3(r.T_world_camera))
        layer.add_frame(r, graph, values)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(50)
    params.setRelativeErrorTol(1e-6)
    sol = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    for j, e in ours.objects.items():
        np.testing.assert_allclose(sol.atPose3(layer.current_key(j)).matrix(), e.T_world_object, atol=1e-4)
    for t in (0, 45, 89):
        np.testing.assert_allclose(sol.atPose3(C(t)).matrix(), ours.cameras[t], atol=1e-4)


def test_key_scheme_round_trip():
    ks = KeyScheme(object_symbol="o", motion_symbol=None, camera_symbol="x")
    assert ks.decode(ks.landmark(12, 3)) == ("landmark", 12, 3)
    assert ks.decode(ks.moving(12, 4567)) == ("moving", 12, 4567)
    assert ks.decode(ks.camera(99)) == ("camera", 99, 0)
    assert ks.landmark(12, 0) != ks.moving(12, 0)
    ks2 = KeyScheme()
    assert chr(gtsam.Symbol(ks2.moving(1, 2)).chr()) == "o" and chr(gtsam.Symbol(ks2.landmark(1, 2)).chr()) == "l"
