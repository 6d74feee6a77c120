"""Sparse box lifting: prompt point selection, outlier rejection, yaw from the
footprint, confidence, the lifter end to end, ONNX adapter errors, config."""

from __future__ import annotations

import numpy as np
import pytest

from egograph.config import load_config
from egograph.errors import ConfigError
from egograph.sparse.config import SparseConfig, resolve_up, sparse_config
from egograph.sparse.lifting import (
    GeometricBoxLifter,
    OnnxBoxLifter,
    amodal_depth_completion,
    depth_inliers,
    fit_gravity_box,
    footprint_yaw,
    lift_confidence,
    project_points,
    prompt_extent_floor,
    select_prompt_points,
)
from egograph.sparse.segment import mask_prompts, near_border
from egograph.types import CameraIntrinsics, OrientedBox

K = CameraIntrinsics(fx=100.0, fy=100.0, cx=50.0, cy=40.0, width=100, height=80)


def test_project_points_hand_computed():
    # camera at the origin looking along +z (identity pose): u = fx X / Z + cx
    uv, z = project_points(np.array([[0.2, -0.1, 2.0], [0.0, 0.0, -1.0]]), np.eye(4), K.K)
    assert np.allclose(uv[0], [100 * 0.1 + 50, 100 * -0.05 + 40])
    assert np.allclose(z, [2.0, -1.0])
    # a camera 1 m to the right (x) of the origin sees the origin 1 m to its left
    T = np.eye(4)
    T[0, 3] = 1.0
    uv, z = project_points(np.array([[0.0, 0.0, 2.0]]), T, K.K)
    assert np.allclose(uv[0], [50 - 100 * 0.5, 40])


def test_select_prompt_points_by_box_and_mask():
    uv = np.array([[10.2, 10.4], [14.6, 12.0], [20.0, 20.0], [12.0, 11.0], [12.0, 11.0]])
    z = np.array([1.0, 1.0, 1.0, 1.0, -1.0])
    box = (10, 10, 15, 13)  # x 10..14, y 10..12
    # point 1 rounds to pixel 15 -> outside; point 2 is outside; point 4 is behind the camera
    assert select_prompt_points(uv, z, box).tolist() == [0, 3]
    crop = np.ones((3, 5), bool)
    crop[1, 2] = False  # pixel (12, 11) is not on the mask
    assert select_prompt_points(uv, z, box, crop).tolist() == [0]


def test_depth_inliers_mad_and_mode():
    rng = np.random.default_rng(0)
    obj = 1.5 + 0.005 * rng.standard_normal(20)
    z = np.concatenate([obj, [0.4, 3.0]])
    keep = depth_inliers(z, "mad", k=3.0, min_sigma=0.01)
    assert keep[:20].all() and not keep[20:].any()
    # background leaking through the mask edge: 8 points at 4 m vs 12 on the object;
    # the median lies on the object here, but with more leak the mode still picks the nearest dense cluster
    z2 = np.concatenate([1.5 + 0.005 * rng.standard_normal(12), 4.0 + 0.005 * rng.standard_normal(12)])
    keep2 = depth_inliers(z2, "mode", k=3.0, bin_m=0.05, min_sigma=0.01)
    assert keep2[:12].all() and not keep2[12:].any()  # ties: the nearer surface wins
    with pytest.raises(ValueError):
        depth_inliers(z, "nope")


def test_yaw_from_footprint_of_rotated_box():
    # points on the surface of a 0.4 x 0.2 x 0.3 box yawed by 30 deg, centred at (1, 2, 0.15), z up
    yaw = np.deg2rad(30.0)
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    rng = np.random.default_rng(1)
    local = rng.uniform(-0.5, 0.5, (400, 3))
    face = rng.integers(0, 3, 400)
    local[np.arange(400), face] = np.sign(local[np.arange(400), face]) * 0.5  # on the faces
    local[:8] = np.array([[sx, sy, sz] for sx in (-.5, .5) for sy in (-.5, .5) for sz in (-.5, .5)])
    P = (local * [0.4, 0.2, 0.3]) @ R.T + [1.0, 2.0, 0.15]
    box = fit_gravity_box(P, np.array([0, 0, 1.0]), min_extent=0.001)
    assert np.allclose(box.center, [1.0, 2.0, 0.15], atol=1e-6)
    assert np.allclose(box.rotation[:, 2], [0, 0, 1])
    assert np.isclose(np.linalg.det(box.rotation), 1.0)
    # the long side (0.4) is along the 30 deg direction (mod 180 deg)
    k = int(np.argmax(box.extent[:2]))
    a = box.rotation[:2, k]
    assert np.isclose(abs(a @ [np.cos(yaw), np.sin(yaw)]), 1.0, atol=1e-6)
    assert np.allclose(sorted(box.extent), [0.2, 0.3, 0.4], atol=1e-6)
    # y up (ADT): the third axis is +y
    boxy = fit_gravity_box(P[:, [0, 2, 1]] * [1, 1, -1], np.array([0, 1.0, 0]))
    assert np.allclose(boxy.rotation[:, 2], [0, 1, 0])


def test_confidence_monotone_in_points():
    c = [lift_confidence(n, n, 0.6, n0=8.0) for n in range(1, 60)]
    assert np.all(np.diff(c) > 0)
    assert 0.0 < c[0] < c[-1] <= 1.0
    assert lift_confidence(0, 5, 1.0) == 0.0
    # hand value: n = 8 = n0, ratio 1/2, coverage 1 -> (1 - e^-1) * 0.5 * 1
    assert np.isclose(lift_confidence(8, 16, 1.0, 8.0), (1 - np.exp(-1)) * 0.5)
    assert lift_confidence(8, 16, 0.0, 8.0) < lift_confidence(8, 16, 1.0, 8.0)


def _scene(n_obj=200, n_bg=60, seed=0):
    """A 0.3 x 0.2 x 0.25 box yawed 20 deg standing at (0, 0, 2) in front of a
    camera at the origin (OpenCV axes; world = camera frame, so "up" is -y),
    its visible faces sampled, plus background points at 4 m."""
    rng = np.random.default_rng(seed)
    yaw = np.deg2rad(20.0)
    up = np.array([0, -1.0, 0])
    c = np.array([0.0, 0.0, 2.0])
    # box axes: a1, a2 horizontal (x-z plane), a3 = up
    a1 = np.array([np.cos(yaw), 0, np.sin(yaw)])
    a2 = np.cross(up, a1)
    e = np.array([0.3, 0.2, 0.25])
    local = rng.uniform(-0.5, 0.5, (n_obj, 3))
    local[:, 1] = -0.5 * np.sign(a2[2]) if a2[2] != 0 else -0.5  # the face towards the camera
    P = c + (local * e) @ np.stack([a1, a2, up], 1).T
    bg = np.c_[rng.uniform(-0.2, 0.2, n_bg), rng.uniform(-0.2, 0.2, n_bg), np.full(n_bg, 4.0)]
    return np.vstack([P, bg]), c, e, up


def test_geometric_lifter_on_a_known_box():
    P, c, e, up = _scene()
    uv, z = project_points(P, np.eye(4), K.K)
    obj = uv[:200]
    x0, y0 = np.floor(obj.min(0)).astype(int)
    x1, y1 = np.ceil(obj.max(0)).astype(int) + 1
    sc = SparseConfig(prompt_extent=False, min_extent_m=0.001)
    lifter = GeometricBoxLifter(sc, up)
    (lb,) = lifter.lift(np.zeros((80, 100, 3), np.uint8), K, np.eye(4), P, np.array([[x0, y0, x1, y1]]))
    assert lb is not None
    # every object point kept, the background behind it rejected
    assert len(lb.points) == 200 and lb.num_selected > 200
    assert np.allclose(lb.box.rotation[:, 2], up)
    # one visible face only (a camera-facing sheet): completed to the prior depth 0.75 x 0.3 m = 0.225 m
    # (truth 0.2 m), so the centre is ~1 cm off instead of half the hidden depth (10 cm) without completion
    assert np.linalg.norm(lb.box.center - c) < 0.03
    (flat,) = GeometricBoxLifter(SparseConfig(prompt_extent=False, min_extent_m=0.001, amodal_completion=False), up).lift(
        None, K, np.eye(4), P, np.array([[x0, y0, x1, y1]]))
    assert np.linalg.norm(flat.box.center - c) > 0.08
    assert lb.confidence > 0.5
    # fewer points in the prompt: lower confidence
    (lb2,) = lifter.lift(None, K, np.eye(4), np.vstack([P[:12], P[200:]]), np.array([[x0, y0, x1, y1]]))
    assert lb2 is not None and lb2.confidence < lb.confidence
    # fewer than min_points: no box
    (none,) = GeometricBoxLifter(SparseConfig(min_points=5), up).lift(None, K, np.eye(4), P[:3], np.array([[x0, y0, x1, y1]]))
    assert none is None


def _yaw_z(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _look_at(cam: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_world_camera of an OpenCV camera at ``cam`` looking at ``target``, world z up."""
    zc = (target - cam) / np.linalg.norm(target - cam)
    xc = np.cross(zc, [0.0, 0.0, 1.0])
    xc /= np.linalg.norm(xc)
    T = np.eye(4)
    T[:3, :3] = np.stack([xc, np.cross(zc, xc), zc], axis=1)
    T[:3, 3] = cam
    return T


def _box_faces(e, R, c, faces, n, rng, noise=0.003):
    """``n`` points on each named face (``"-y"``, ``"+x"``, ``"+z"`` ...) of the box (e, R, c), with noise."""
    out = []
    for f in faces:
        ax, sgn = "xyz".index(f[1]), (1.0 if f[0] == "+" else -1.0)
        loc = rng.uniform(-0.5, 0.5, (n, 3))
        loc[:, ax] = 0.5 * sgn
        out.append((loc * e) @ R.T + c)
    P = np.vstack(out)
    return P + noise * rng.standard_normal(P.shape)


KA = CameraIntrinsics(fx=400.0, fy=400.0, cx=319.5, cy=239.5, width=640, height=480)


def _sheet_scene(faces, seed=0):
    """A 1 m (x) x 0.5 m (y) x 0.8 m (z) box yawed 25 deg on the floor 3 m away, a camera at 1.5 m
    height looking at it from its -y side (pitched down ~15 deg); points on ``faces``."""
    rng = np.random.default_rng(seed)
    e, R = np.array([1.0, 0.5, 0.8]), _yaw_z(np.deg2rad(25.0))
    c = np.array([0.0, 0.0, 0.4])
    cam = c - 3.0 * R[:, 1] + np.array([0.4, 0.0, 1.1])
    T = _look_at(cam, c)
    P = _box_faces(e, R, c, faces, 300, rng)
    uv, z = project_points(P, T, KA.K)
    assert np.all(z > 0) and np.all((uv >= 0) & (uv < [640, 480]))
    b2d = np.array([[*np.floor(uv.min(0)).astype(int), *(np.floor(uv.max(0) + 0.5).astype(int) + 1)]])
    return P, T, b2d, c, e, R


def test_amodal_completion_of_a_one_face_sheet():
    # only the face towards the camera (1 x 0.8 m) is covered: the box is completed backwards to the prior
    # depth min(0.75 x 1 m, 0.6 m) = 0.6 m (truth 0.5 m), so its centre is 5 cm behind the true one
    P, T, b2d, c, e, R = _sheet_scene(["-y"])
    sc = SparseConfig()
    (lb,) = GeometricBoxLifter(sc, np.array([0, 0, 1.0])).lift(None, KA, T, P, b2d)
    (raw,) = GeometricBoxLifter(SparseConfig(amodal_completion=False), np.array([0, 0, 1.0])).lift(None, KA, T, P, b2d)
    assert np.linalg.norm(raw.box.center - c) > 0.2  # without: on the visible face, half the 0.5 m depth off
    err = lb.box.center - c
    assert np.linalg.norm(err) < 0.06
    assert abs(err @ R[:, 1] - 0.05) < 0.015  # the 5 cm are along the depth, behind (+- the sheet's noise)
    assert abs(err @ R[:, 0]) < 0.01 and abs(err[2]) < 0.01
    k = int(np.argmax(np.abs(lb.box.rotation[:, :2].T @ R[:, 1])))
    assert np.isclose(lb.box.extent[k], sc.amodal_depth_max_m)
    # the visible face stays where the points are: the near face is the sheet's plane
    near = (lb.box.center - c) @ R[:, 1] - lb.box.extent[k] / 2
    assert abs(near - (-0.25)) < 0.015
    assert np.isclose(lb.confidence, sc.amodal_confidence_scale * raw.confidence)
    # the same sheet with a 0.3 m wide face gets 0.75 x 0.3 m = 0.225 m (ratio of the visible width)
    Rb = np.asarray(raw.box.rotation)
    narrow = OrientedBox(center=raw.box.center, rotation=Rb, extent=np.where(np.arange(3) == k, 0.01, [0.3, 0.3, 0.8]))
    pts = narrow.center + (np.random.default_rng(2).uniform(-0.5, 0.5, (200, 3)) * narrow.extent) @ Rb.T
    done, ok = amodal_depth_completion(narrow, pts, T[:3, 3], np.array([0, 0, 1.0]))
    assert ok and np.isclose(done.extent[k], 0.225)


def test_amodal_completion_leaves_observed_boxes_alone():
    up = np.array([0, 0, 1.0])
    # front and side faces (and top) seen: the footprint has its depth, nothing is completed
    for faces in (["-y", "+x"], ["-y", "+z"], ["-y", "+x", "+z"]):
        P, T, b2d, c, e, R = _sheet_scene(faces)
        (lb,) = GeometricBoxLifter(SparseConfig(), up).lift(None, KA, T, P, b2d)
        (raw,) = GeometricBoxLifter(SparseConfig(amodal_completion=False), up).lift(None, KA, T, P, b2d)
        assert np.allclose(lb.box.center, raw.box.center) and np.allclose(lb.box.extent, raw.box.extent)
        assert lb.confidence == raw.confidence
        assert np.linalg.norm(lb.box.center - c) < 0.05
    rng = np.random.default_rng(3)
    cam = np.array([0.0, -2.0, 1.5])
    # a board lying flat (0.4 x 0.3 x 0.02) seen from above: no height, not a sheet
    board = np.c_[rng.uniform(-0.2, 0.2, 200), rng.uniform(-0.15, 0.15, 200), rng.uniform(0.9, 0.92, 200)]
    b = fit_gravity_box(board, up)
    assert amodal_depth_completion(b, board, cam, up)[1] is False
    # a stick across the view (diagonal in the image plane): it covers a line of the face, not an area
    t = rng.uniform(-0.5, 0.5, 200)
    stick = np.c_[0.3 * t, 0.002 * rng.standard_normal(200), 1.0 + 0.3 * t]
    assert amodal_depth_completion(fit_gravity_box(stick, up), stick, cam, up)[1] is False
    # the flat sheet itself is completed
    sheet = np.c_[rng.uniform(-0.5, 0.5, 200), 0.002 * rng.standard_normal(200), rng.uniform(0.6, 1.4, 200)]
    assert amodal_depth_completion(fit_gravity_box(sheet, up), sheet, cam, up)[1] is True


def test_footprint_yaw_of_an_l_shaped_footprint():
    # a fridge seen on two faces: the L's legs (0.7 m and 0.74 m), yawed 40 deg; the minimum-area
    # rectangle has a twin of equal area along the hypotenuse, the closeness criterion does not
    rng = np.random.default_rng(4)
    a = np.deg2rad(40.0)
    e1, e2 = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    leg1 = rng.uniform(0, 0.7, 150)[:, None] * e1
    leg2 = rng.uniform(0, 0.74, 150)[:, None] * e2
    xy = np.vstack([leg1, leg2]) + 0.004 * rng.standard_normal((300, 2)) + [1.0, -2.0]
    yaw = footprint_yaw(xy)
    assert abs(np.rad2deg(yaw) - 40.0) < 1.0
    P = np.c_[xy, rng.uniform(0.0, 1.5, 300)]
    box = fit_gravity_box(P, np.array([0, 0, 1.0]))
    assert np.allclose(sorted(box.extent[:2]), [0.7, 0.74], atol=0.02)


def test_depth_inliers_cluster_keeps_a_slanted_surface():
    # a surface seen at a slant spans 2.2 .. 2.65 m of depth; the background behind the mask edge is at 3.5 m
    rng = np.random.default_rng(5)
    surf = np.sort(rng.uniform(2.2, 2.65, 80))
    z = np.concatenate([surf, 3.5 + 0.01 * rng.standard_normal(15)])
    mode = depth_inliers(z, "mode")
    clus = depth_inliers(z, "cluster", gap_m=0.1)
    assert not mode[80:].any() and not clus[80:].any()
    assert clus[:80].all() and mode[:80].sum() < 70  # the band alone cuts the surface
    assert np.all(clus | ~mode)  # a superset of the mode band
    # a gap wider than gap_m splits: a second surface 0.3 m behind is dropped
    z2 = np.concatenate([2.0 + 0.01 * rng.standard_normal(30), 2.3 + 0.01 * rng.standard_normal(10)])
    k2 = depth_inliers(z2, "cluster", gap_m=0.1)
    assert k2[:30].all() and not k2[30:].any()


def test_prompt_extent_floor_grows_to_cover_the_prompt_only():
    up = np.array([0, 0, 1.0])
    P, T, b2d, c, e, R = _sheet_scene(["-y"])
    # points on the middle third of the face only: the box grows until it projects onto the whole prompt
    face = (P - c) @ R
    mid = P[np.abs(face[:, 0]) < 1 / 6]
    b = fit_gravity_box(mid, up)
    g = prompt_extent_floor(b, b2d[0], 3.0, KA.K, T, up)
    uv, _ = project_points(g.corners(), T, KA.K)
    width = b2d[0, 2] - b2d[0, 0]  # whole pixels: x0 - 1/2 .. x1 - 1/2
    assert width <= np.ptp(uv[:, 0]) <= 1.05 * width  # the ladder's step is 8^(1/63) = 1.034
    assert g.extent[2] >= b.extent[2]
    # a box whose points cover the whole face projects onto the prompt already: unchanged
    full = fit_gravity_box(P, up)
    same = prompt_extent_floor(full, b2d[0], 3.0, KA.K, T, up)
    assert np.allclose(same.extent, full.extent) and np.allclose(same.center, full.center)


def test_prompts_from_masks_and_border():
    lab = np.zeros((80, 100), np.int32)
    lab[10:20, 30:45] = 7  # 150 px
    lab[0:5, 0:5] = 3  # 25 px at the corner
    lab[60:62, 50:51] = 9  # 2 px
    pr = mask_prompts(lab, min_area_px=10)
    assert pr.ids.tolist() == [3, 7]
    assert pr.boxes.tolist() == [[0, 0, 5, 5], [30, 10, 45, 20]]
    assert pr.pixel_counts.tolist() == [25, 150]
    assert near_border(pr.boxes, 100, 80, 4).tolist() == [True, False]
    assert pr.crops(lab)[1].all()


def test_sparse_config_and_errors(tmp_path):
    cfg = load_config("configs/sparse.toml")
    sc = sparse_config(cfg)
    assert cfg.pipeline.variant == "sparse" and cfg.pipeline.mask_dir == "masks_pred"
    assert sc.anchoring and sc.dynamics and sc.lifter == "geometric"
    with pytest.raises(ConfigError, match="unknown key"):
        sparse_config({"anchorng": True})
    with pytest.raises(ConfigError, match="lifter"):
        sparse_config({"lifter": "boxer"})
    with pytest.raises(ConfigError, match="true or false"):
        sparse_config({"anchoring": 1})
    assert np.allclose(resolve_up("auto", {"adt": {}}), [0, 1, 0])
    assert np.allclose(resolve_up("auto", {}), [0, 0, 1])
    with pytest.raises(ConfigError, match="onnx_model"):
        OnnxBoxLifter("")
    with pytest.raises(ConfigError, match="does not exist"):
        OnnxBoxLifter(tmp_path / "missing.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="cannot load"):
        OnnxBoxLifter(bad)


def test_onnx_lifter_runs_a_boxernet_compatible_model(tmp_path):
    """A tiny hand-built model with the documented tensors: boxes_3d = boxes_2d W + b
    (centre (x0/100, y0/100, 2), extent (0.1, 0.2, 0.3), yaw 0.5), scores 0.8."""
    import onnx
    from onnx import TensorProto, helper

    W = np.zeros((4, 7), np.float32)
    W[0, 0] = W[1, 1] = 0.01
    b = np.array([0, 0, 2.0, 0.1, 0.2, 0.3, 0.5], np.float32)
    nodes = [
        helper.make_node("MatMul", ["boxes_2d", "W"], ["m"]),
        helper.make_node("Add", ["m", "b"], ["boxes_3d"]),
        helper.make_node("MatMul", ["boxes_2d", "w0"], ["s0"]),
        helper.make_node("Add", ["s0", "c"], ["s1"]),
        helper.make_node("Squeeze", ["s1", "ax"], ["scores"]),
    ]
    inits = [
        helper.make_tensor("W", TensorProto.FLOAT, W.shape, W.ravel()),
        helper.make_tensor("b", TensorProto.FLOAT, b.shape, b),
        helper.make_tensor("w0", TensorProto.FLOAT, (4, 1), np.zeros(4, np.float32)),
        helper.make_tensor("c", TensorProto.FLOAT, (1,), [0.8]),
        helper.make_tensor("ax", TensorProto.INT64, (1,), [2]),
    ]
    g = helper.make_graph(
        nodes, "boxer_stub",
        [helper.make_tensor_value_info("boxes_2d", TensorProto.FLOAT, [1, "M", 4])],
        [helper.make_tensor_value_info("boxes_3d", TensorProto.FLOAT, [1, "M", 7]),
         helper.make_tensor_value_info("scores", TensorProto.FLOAT, [1, "M"])],
        inits,
    )
    path = tmp_path / "boxer.onnx"
    onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)]), path)
    lifter = OnnxBoxLifter(path, up=np.array([0, 0, 1.0]))
    out = lifter.lift(np.zeros((80, 100, 3), np.uint8), K, np.eye(4), np.zeros((0, 3)), np.array([[10, 20, 30, 40], [50, 60, 70, 79]]))
    assert len(out) == 2
    assert np.allclose(out[0].box.center, [0.1, 0.2, 2.0], atol=1e-6)
    assert np.allclose(out[1].box.center, [0.5, 0.6, 2.0], atol=1e-6)
    assert np.allclose(out[0].box.extent, [0.1, 0.2, 0.3], atol=1e-6)
    assert np.isclose(out[0].confidence, 0.8)
    R = out[0].box.rotation
    assert np.allclose(R[:, 2], [0, 0, 1]) and np.isclose(np.arctan2(R[1, 0], R[0, 0]), 0.5, atol=1e-6)
