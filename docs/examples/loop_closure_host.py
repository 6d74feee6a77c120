"""A host SLAM system decides on egograph's object-level loop closures.

The host owns the camera keys ``C(t)``, a drifting odometry chain and its
``gtsam.ISAM2``; egograph's :class:`~egograph.backend.ObjectLayer` adds the
object factors (docs/examples/slam_integration.py). A
:class:`~egograph.backend.loops.LoopCloser` re-identifies young tracks
against the out-of-view landmarks every few frames and hands the host
candidates - the two object keys, the relative pose of the fusion and its
covariance - without touching the graph. The host accepts them (here: all
that PCM let through), egograph turns each into a robust ``Between`` and
the host's tracker keeps the old track id from then on.

    python docs/examples/loop_closure_host.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import gtsam
import numpy as np
from gtsam.symbol_shorthand import C

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from egograph.backend import ObjectLayer  # noqa: E402
from egograph.backend.layer import LayerUpdate  # noqa: E402
from egograph.backend.loops import LoopCloser  # noqa: E402
from egograph.backend.synthetic import make_problem, reappear_as_new_tracks  # noqa: E402
from egograph.config import Config  # noqa: E402
from egograph.geometry import invert_pose  # noqa: E402
from factors.noise import pose_sigmas  # noqa: E402
from factors.records import to_factor  # noqa: E402


def revisits(seed: int = 0):
    """Two laps of a circle with drifting reported poses; an object seen again
    after a long gap comes back under a new track id (a tracker on drifted
    poses); one appearance vector per object."""
    pb = make_problem(n_frames=900, n_static=24, n_moving=0, obs_per_frame=7, seed=seed, period_s=15.0,
                      sigma_t=0.03, sigma_r=0.03, drift_yaw_per_s=0.004, drift_trans_per_s=0.012)
    rng = np.random.default_rng(seed)
    emb = {j: v / np.linalg.norm(v) for j, v in ((j, rng.normal(size=16)) for j in range(24))}
    reappear_as_new_tracks(pb, gap_frames=150, embeddings=emb)
    return pb


def main(close_loops: bool = True) -> dict:
    pb = revisits()
    cfg = Config()
    isam = gtsam.ISAM2()
    s_odo = np.sqrt(2 * cfg.loops.vio_jitter_t_m ** 2 + cfg.loops.vio_walk_t_m ** 2)
    r_odo = np.sqrt(2 * cfg.loops.vio_jitter_r_rad ** 2 + cfg.loops.vio_walk_r_rad ** 2)
    odo_noise = gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas(s_odo, r_odo))
    first_noise = gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas(1e-3, 1e-3))
    layer = ObjectLayer(cfg.backend, object_symbol="q", camera_key=lambda frame: C(frame))
    closer = LoopCloser(cfg, pose_sigmas(s_odo, r_odo))
    alias: dict[int, int] = {}  # the host's tracker: re-identified id -> old id
    walked = np.zeros(len(pb.results))
    accepted = 0
    for r in pb.results:
        t = r.frame_index
        for o in r.observations:
            o.track_id = alias.get(o.track_id, o.track_id)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if t == 0:
            graph.add(gtsam.PriorFactorPose3(C(0), gtsam.Pose3(r.T_world_camera), first_noise))
            T_est = r.T_world_camera
        else:
            prev = pb.results[t - 1].T_world_camera
            odo = invert_pose(prev) @ r.T_world_camera
            walked[t] = walked[t - 1] + np.linalg.norm(odo[:3, 3])
            graph.add(gtsam.BetweenFactorPose3(C(t - 1), C(t), gtsam.Pose3(odo), odo_noise))
            T_est = isam.calculateEstimatePose3(C(t - 1)).matrix() @ odo
        values.insert(C(t), gtsam.Pose3(T_est))
        up = layer.add_frame(r, graph, values, T_world_camera=T_est)
        isam.update(graph, values)
        layer.set_poses({k: isam.calculateEstimatePose3(k).matrix() for k in up.touched_keys})
        closer.observe(r, t)
        if not close_loops or t % cfg.loops.reid_every:
            continue
        T_now = isam.calculateEstimatePose3(C(t)).matrix()
        cands = closer.candidates(t, layer, T_now, camera_cov=isam.marginalCovariance(C(t)),
                                  marginal=isam.marginalCovariance, walked=walked.__getitem__,
                                  input_to_graph=T_now @ invert_pose(r.T_world_camera))
        loop = LayerUpdate()
        for cand in cands:  # the host's decision: here, every candidate PCM let through
            if closer.accept(cand, layer, loop):
                new, old = cand.pairs[0]
                alias[new] = old
                accepted += 1
        if loop.records:
            g = gtsam.NonlinearFactorGraph()
            for rec in loop.records:
                g.add(to_factor(rec, layer.kernel))
            isam.update(g, gtsam.Values())
    cams = np.array([isam.calculateEstimatePose3(C(t)).matrix() for t in range(len(pb.results))])
    err = np.sqrt(np.mean(np.sum((cams[:, :3, 3] - pb.T_world_camera_true[:, :3, 3]) ** 2, axis=1)))
    drifted = np.array([r.T_world_camera for r in pb.results])
    err_in = np.sqrt(np.mean(np.sum((drifted[:, :3, 3] - pb.T_world_camera_true[:, :3, 3]) ** 2, axis=1)))
    print(f"camera error: reported {100 * err_in:.1f} cm, host graph {100 * err:.1f} cm, "
          f"{accepted} loop closures accepted, {closer.summary()['rejected']} rejected")
    return {"error_m": float(err), "input_error_m": float(err_in), "accepted": accepted}


if __name__ == "__main__":
    main()
