"""The box an estimator reports is the tracker's box (BOX_PCA of the
accumulated points), carried by the graph: partial-view detections give the
graph its pose information but not the object's shape.

Regression for the graph modes' lower AP/F1 than the heuristic tracker: the
estimate used to be the mean of single-frame detection boxes with their mean
extent, i.e. a box of the *seen part* of the object.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from egograph.backend import make_estimator
from egograph.backend.layer import ObjectLayer
from egograph.backend.synthetic import camera_loop
from egograph.config import Config
from egograph.geometry import invert_pose, make_pose
from egograph.observations import FrameResult, Observation, TrackState
from egograph.types import OrientedBox

FULL_EXTENT = np.array([0.8, 0.4, 0.6])
T_WO = make_pose(Rotation.from_euler("z", 0.3).as_matrix(), np.array([1.5, -0.5, 1.0]))


def partial_view_results(n=40, tracker_box=None, track_id=3):
    """A still box seen from an eighth of a camera loop. Each detection is the half of the
    box facing the camera: centre moved a quarter of the depth towards it,
    depth extent halved (exactly, no noise). The tracker's state carries the
    full box (what BOX_PCA of the union of the views gives)."""
    cams = camera_loop(n, 30.0, period_s=8 * n / 30.0)
    box = tracker_box or OrientedBox.from_pose(T_WO, FULL_EXTENT)
    out = []
    for t in range(n):
        T_co = invert_pose(cams[t]) @ T_WO
        # the object axis closest to the viewing direction is the depth axis
        depth_axis = int(np.argmax(np.abs(T_co[:3, :3].T @ np.array([0.0, 0.0, 1.0]))))
        e = FULL_EXTENT.copy()
        shift = np.zeros(3)
        shift[depth_axis] = -np.sign(T_co[2, depth_axis]) * e[depth_axis] / 4  # towards the camera
        e[depth_axis] /= 2
        Z = T_co @ make_pose(np.eye(3), shift)
        obs = Observation(track_id, t, int(t * 1e9 / 30), Z, e, 0.02, 0.05, False, 500)
        state = TrackState(track_id, box, False, 500, 0, t, True)
        out.append(FrameResult(t, int(t * 1e9 / 30), cams[t], [state], [obs], []))
    return out


@pytest.mark.parametrize("mode", ["online", "offline"])
def test_estimate_is_the_trackers_box_with_trusted_cameras(mode):
    est = make_estimator(mode, Config())
    for r in partial_view_results():
        est.update(r)
    e = est.finalize().objects[3]
    # the graph's own pose is the mean of half-boxes: its centre is off the
    # object's, and the mean extent is smaller on two axes
    key = est.layer.current_key(3)
    assert np.linalg.norm(est.layer.poses[key][:3, 3] - T_WO[:3, 3]) > 0.02
    assert np.all(est.layer.extent(3) <= FULL_EXTENT + 1e-9) and np.any(est.layer.extent(3) < FULL_EXTENT - 0.05)
    # the reported box is the tracker's full box
    np.testing.assert_allclose(e.T_world_object, T_WO, atol=1e-9)
    np.testing.assert_allclose(e.extent, FULL_EXTENT, atol=1e-12)


def test_online_update_returns_the_trackers_box_every_frame():
    est = make_estimator("online", Config())
    for r in partial_view_results(n=12):
        out = est.update(r)
        np.testing.assert_allclose(out[3].T_world_object, T_WO, atol=1e-9)
        np.testing.assert_allclose(out[3].extent, FULL_EXTENT, atol=1e-12)


def test_tracker_box_relabelled_to_the_landmark_axes():
    """The same box with its axes relabelled (rotated 90 deg about z, x and y
    extents swapped): the estimate keeps the landmark's labels, so the
    tracker's next observations are canonicalised consistently."""
    Rz = Rotation.from_euler("z", np.pi / 2).as_matrix()
    other = OrientedBox(T_WO[:3, 3].copy(), T_WO[:3, :3] @ Rz, FULL_EXTENT[[1, 0, 2]])
    est = make_estimator("online", Config())
    for r in partial_view_results(tracker_box=other):
        est.update(r)
    e = est.finalize().objects[3]
    np.testing.assert_allclose(e.T_world_object, T_WO, atol=1e-9)
    np.testing.assert_allclose(e.extent, FULL_EXTENT, atol=1e-12)


def test_landmark_box_follows_the_mean_camera_correction():
    """Cameras refined: the box centre moves by the information-weighted mean
    of the corrections C_t = X(t) X̂_t^-1 of the frames that saw it. Two
    observations with equal sigmas, corrected by +0.1 m and +0.3 m in x: the
    box moves 0.2 m in x, its rotation and extent stay the tracker's. Without
    a correction (trusted cameras): o whatever the key's estimate."""
    layer = ObjectLayer(Config().backend, object_symbol="l", motion_symbol="o", camera_key=None)
    results = partial_view_results(n=2)
    for r in results:
        layer.add_frame(r, None, None)
    key = layer.current_key(3)
    layer.resolve_shapes(lambda f: results[f].T_world_camera)
    assert list(layer.obs_frames[key][0]) == [0, 1]
    corr = {0: make_pose(np.eye(3), np.array([0.1, 0.0, 0.0])), 1: make_pose(np.eye(3), np.array([0.3, 0.0, 0.0]))}
    T, ext, _ = layer.shaped(key, layer.poses[key], FULL_EXTENT, None, lambda fr: np.stack([corr[int(f)] for f in fr]))
    np.testing.assert_allclose(T[:3, 3], T_WO[:3, 3] + [0.2, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], T_WO[:3, :3], atol=1e-12)
    np.testing.assert_allclose(ext, FULL_EXTENT, atol=1e-12)
    # a rotation correction about the world origin moves the centre c to R c
    Rz = make_pose(Rotation.from_euler("z", 0.1).as_matrix(), np.zeros(3))
    T, _, _ = layer.shaped(key, layer.poses[key], FULL_EXTENT, None, lambda fr: np.stack([Rz] * len(fr)))
    np.testing.assert_allclose(T[:3, 3], Rz[:3, :3] @ T_WO[:3, 3], atol=1e-12)
    T2, _, _ = layer.shaped(key, make_pose(np.eye(3), np.ones(3)) @ layer.poses[key], FULL_EXTENT)
    np.testing.assert_allclose(T2, T_WO, atol=1e-12)


def test_moving_node_carries_its_box():
    """A moving node's box is rigidly attached to the node: moving the node's
    estimate by C moves the box by C."""
    layer = ObjectLayer(Config().backend, object_symbol="l", motion_symbol="o", camera_key=None)
    r = partial_view_results(n=1)[0]
    r.observations[0].moving = True
    r.tracks[0].moving = True
    up = layer.add_frame(r, None, None)
    (key,) = up.new_keys
    assert layer.keys.decode(key)[0] == "moving"
    layer.resolve_shapes(lambda f: r.T_world_camera)
    C = make_pose(Rotation.from_euler("x", 0.2).as_matrix(), np.array([0.0, 0.3, 0.0]))
    T, _, _ = layer.shaped(key, C @ layer.poses[key], FULL_EXTENT)
    np.testing.assert_allclose(T, C @ T_WO, atol=1e-12)


def test_shape_covariance_carried_with_the_adjoint():
    """Key covariance diag(s_r^2 I, s_t^2 I); box offset d = 1 m along the key's
    x axis: the box centre's covariance gains the lever arm, [d]x s_r^2 [d]x^T =
    s_r^2 diag(0, 1, 1) in the key frame."""
    layer = ObjectLayer(Config().backend, object_symbol="l", camera_key=None)
    r = partial_view_results(n=1)[0]
    T_key = T_WO @ make_pose(np.eye(3), np.array([-1.0, 0.0, 0.0]))  # the box is 1 m along the key's +x
    key = layer.keys.landmark(3, 0)
    layer.add_frame(r, None, None)
    layer.set_poses({key: T_key})
    layer.resolve_shapes(lambda f: r.T_world_camera)
    s_r, s_t = 0.1, 0.02
    cov = np.diag([s_r**2] * 3 + [s_t**2] * 3)
    _, _, c = layer.shaped(key, T_key, FULL_EXTENT, cov)
    np.testing.assert_allclose(c[3:, 3:], np.diag([s_t**2, s_t**2 + s_r**2, s_t**2 + s_r**2]), atol=1e-12)
    np.testing.assert_allclose(c[:3, :3], np.diag([s_r**2] * 3), atol=1e-12)


def test_no_tracker_state_keeps_the_graph_box():
    """Results without track states (a caller that only sends observations):
    the graph's pose and the mean observed extent, as before."""
    results = partial_view_results(n=20)
    for r in results:
        r.tracks = []
    est = make_estimator("online", Config())
    for r in results:
        est.update(r)
    e = est.finalize().objects[3]
    key = est.layer.current_key(3)
    np.testing.assert_allclose(e.T_world_object, est.layer.poses[key], atol=1e-12)
    np.testing.assert_allclose(e.extent, est.layer.extent(3), atol=1e-12)
