"""online-slam: a drifted trajectory with repeated landmark observations
comes out closer to the truth, in a bounded window."""

import numpy as np
from evo.core import metrics
from evo.core.trajectory import PosePath3D

from egograph.backend import make_estimator
from egograph.backend.synthetic import make_problem
from egograph.config import Config


def ape_rmse(T_est, T_ref):
    """evo's APE (translation part, no alignment: both live in the world frame
    anchored by the first camera prior)."""
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((PosePath3D(poses_se3=list(T_ref)), PosePath3D(poses_se3=list(T_est))))
    return ape.get_statistic(metrics.StatisticsType.rmse)


def test_online_slam_reduces_ate_of_drifted_trajectory():
    pb = make_problem(n_frames=360, n_static=30, n_moving=1, obs_per_frame=15, seed=7, period_s=6.0,
                      drift_yaw_per_s=0.02, drift_trans_per_s=0.06)
    cfg = Config()
    cfg.backend.trajectory_preset = "vo"
    cfg.backend.lag_frames = 30
    est = make_estimator("online-slam", cfg)
    window = []
    for r in pb.results:
        est.update(r)
        window.append(est.stats()["window_factors"])
    fin = est.finalize()
    drifted = np.array([r.T_world_camera for r in pb.results])
    ate_in = ape_rmse(drifted, pb.T_world_camera_true)
    ate_out = ape_rmse(fin.cameras, pb.T_world_camera_true)
    assert ate_in > 0.1
    assert ate_out < 0.5 * ate_in
    # the window is bounded: as many factors after 360 frames as after 120
    assert max(window[240:]) < 1.5 * max(window[60:120])
    assert est.stats()["marginalised_keys"] > 300
    # the map is mapped with the refined cameras: its error is of the order of the refined ATE
    err = [np.linalg.norm(e.T_world_object[:3, 3] - pb.T_world_object_true[j][-1][:3, 3])
           for j, e in fin.objects.items() if j not in pb.moving_ids]
    assert np.sqrt(np.mean(np.square(err))) < 1.5 * ate_out + 0.02
