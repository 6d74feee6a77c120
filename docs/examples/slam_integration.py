"""Host egograph's object map inside your own GTSAM SLAM graph.

A toy visual-odometry front end owns the camera keys ``C(t)`` and adds its
own factors (a prior on the first camera, drifting odometry between
consecutive frames). egograph's :class:`~egograph.backend.ObjectLayer` adds
the object factors - observations ``Between(C(t), q(j), Z)``, random-walk
chains of moving objects, fusions - with the key symbol this SLAM system
chose (``q``). One ``gtsam.ISAM2`` solves cameras and objects together, so
re-observed objects pull the drifting odometry back.

    python docs/examples/slam_integration.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import gtsam
import numpy as np
from gtsam.symbol_shorthand import C

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from egograph.backend import ObjectLayer  # noqa: E402
from egograph.backend.synthetic import make_problem  # noqa: E402
from egograph.config import BackendConfig  # noqa: E402
from egograph.geometry import invert_pose  # noqa: E402
from factors.noise import TRAJECTORY_NOISE, pose_sigmas  # noqa: E402


def main() -> None:
    # tracker output (FrameResults) for a short synthetic walk; the reported
    # camera poses drift like open-loop visual odometry
    pb = make_problem(n_frames=240, n_static=20, n_moving=1, obs_per_frame=10, seed=3, period_s=8.0,
                      drift_yaw_per_s=0.02, drift_trans_per_s=0.05, move_frames=60)

    # --- the SLAM system's own graph -----------------------------------------
    isam = gtsam.ISAM2()
    vo = TRAJECTORY_NOISE["vo"]
    odo_noise = gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas(vo.odometry_sigma_t, vo.odometry_sigma_r))
    first_noise = gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas(1e-3, 1e-3))
    # --- egograph's objects, with this system's key symbol and camera keys ---
    layer = ObjectLayer(BackendConfig(slam_obs_every=2), object_symbol="q", camera_key=lambda frame: C(frame))

    T_est = None
    for r in pb.results:
        t = r.frame_index
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if t == 0:
            graph.add(gtsam.PriorFactorPose3(C(0), gtsam.Pose3(r.T_world_camera), first_noise))
            T_est = r.T_world_camera
        else:
            odo = invert_pose(pb.results[t - 1].T_world_camera) @ r.T_world_camera
            graph.add(gtsam.BetweenFactorPose3(C(t - 1), C(t), gtsam.Pose3(odo), odo_noise))
            T_est = isam.calculateEstimatePose3(C(t - 1)).matrix() @ odo
        values.insert(C(t), gtsam.Pose3(T_est))
        # egograph adds its factors (and new object keys) to the same update
        up = layer.add_frame(r, graph, values, T_world_camera=T_est)
        isam.update(graph, values)
        layer.set_poses({k: isam.calculateEstimatePose3(k).matrix() for k in up.touched_keys})

    est = isam.calculateEstimate()
    print(f"{'track':>5} {'kind':>8} {'estimate (m)':>26} {'error (cm)':>10}")
    for j in sorted(layer.alive_tracks()):
        k = layer.current_key(j)
        p = est.atPose3(k).translation()
        err = np.linalg.norm(p - pb.T_world_object_true[j][-1][:3, 3]) * 100
        kind = "moving" if layer.is_moving(j) else "static"
        print(f"{j:5d} {kind:>8} {np.array2string(p, precision=3):>26} {err:10.1f}")
    cams = np.array([est.atPose3(C(t)).matrix() for t in range(len(pb.results))])
    drifted = np.array([r.T_world_camera for r in pb.results])

    def rmse(A):
        return float(np.sqrt(np.mean(np.sum((A[:, :3, 3] - pb.T_world_camera_true[:, :3, 3]) ** 2, axis=1))))

    print(f"camera ATE: odometry {rmse(drifted):.3f} m -> with objects {rmse(cams):.3f} m")
    print(f"graph: {isam.getFactorsUnsafe().size()} factors, {est.size()} keys")


if __name__ == "__main__":
    main()
