"""The `tiny` synthetic preset: geometry, ground truth and file-level checks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from egograph.errors import ConfigError
from egograph.io.sequence import Sequence
from egograph.synth import PRESETS, generate


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "tiny"
    info = generate("tiny", seed=3, out=out, progress=False)
    assert info.num_frames == 60 and info.path == out
    return out


def _box_contains(box, P, tol):
    local = (P - box.center) @ box.rotation
    return np.all(np.abs(local) <= box.extent / 2 + tol, axis=1)


def test_intrinsics_are_the_90_degree_pinhole(tiny):
    s = Sequence(tiny)
    # hfov 90 deg at 160 px: fx = 80 / tan(45 deg) = 80, principal point at the image centre (79.5)
    assert s.intrinsics.width == 160 and s.intrinsics.height == 160
    assert s.intrinsics.fx == pytest.approx(80.0) and s.intrinsics.fy == pytest.approx(80.0)
    assert s.intrinsics.cx == pytest.approx(79.5) and s.intrinsics.cy == pytest.approx(79.5)


def test_object_counts_and_interaction(tiny):
    s = Sequence(tiny)
    gt = s.ground_truth()
    assert 10 <= len(gt.instances) <= 20
    assert sorted(gt.instances) == list(range(1, len(gt.instances) + 1))
    assert len(gt.interactions) >= 1
    dyn = {i for i, inst in gt.instances.items() if inst.motion_type == "dynamic"}
    assert dyn == {it.instance_id for it in gt.interactions}


def test_masks_back_project_inside_their_gt_boxes(tiny):
    s = Sequence(tiny)
    gt = s.ground_truth()
    Kinv = s.intrinsics.K_inv
    checked = 0
    for f in range(0, len(s), 3):
        depth, mask, T = s.read_depth(f), s.read_mask(f), s.poses[f]
        v, u = np.nonzero(mask > 0)
        rays = np.stack([u, v, np.ones_like(u)], 1) @ Kinv.T
        P = (rays * depth[v, u, None]) @ T[:3, :3].T + T[:3, 3]
        ids = mask[v, u]
        for iid in np.unique(ids):
            sel = ids == iid
            if sel.sum() < 15:
                continue
            inside = _box_contains(gt.frames[f].boxes[int(iid)], P[sel], tol=0.01)
            assert inside.mean() >= 0.95, (f, int(iid), inside.mean())
            checked += 1
    assert checked > 50


def test_static_boxes_never_move_and_held_box_moves_only_while_held(tiny):
    gt = Sequence(tiny).ground_truth()
    held = {it.instance_id: it for it in gt.interactions}
    for iid, inst in gt.instances.items():
        c = np.stack([fr.boxes[iid].center for fr in gt.frames])
        q = np.stack([fr.boxes[iid].rotation for fr in gt.frames])
        moved = np.any(np.diff(c, axis=0) != 0, axis=1) | np.any(np.diff(q, axis=0) != 0, axis=(1, 2))
        if iid not in held:
            assert not moved.any(), iid
            continue
        it = held[iid]
        step_frames = np.nonzero(moved)[0] + 1  # frame k differs from frame k-1
        assert step_frames.min() > it.start_frame and step_frames.max() <= it.end_frame
        # put down elsewhere, at rest on a surface (upright)
        assert np.linalg.norm(c[it.end_frame] - c[it.start_frame]) > 0.2
        assert abs(gt.frames[-1].boxes[iid].rotation[2, 2]) == pytest.approx(1.0)


def test_held_object_rides_with_the_head_and_the_hand_is_visible(tiny):
    s = Sequence(tiny)
    gt = s.ground_truth()
    it = gt.interactions[0]
    inner = range(it.start_frame + (it.end_frame - it.start_frame) // 4, it.end_frame - (it.end_frame - it.start_frame) // 4)
    hand_frames = 0
    for f in range(it.start_frame, it.end_frame + 1):
        hand_frames += int((s.read_hand_mask(f) > 0).any())
    assert hand_frames >= 0.8 * (it.end_frame - it.start_frame + 1)
    d = [np.linalg.norm(gt.frames[f].boxes[it.instance_id].center - s.poses[f][:3, 3]) for f in inner]
    assert max(d) < 0.9  # within arm's reach of the eye while carried


def test_hand_pixels_are_background_in_masks(tiny):
    s = Sequence(tiny)
    total = 0
    for f in range(len(s)):
        hand = s.read_hand_mask(f)
        assert set(np.unique(hand)) <= {0, 1}
        total += int((hand > 0).sum())
        assert not np.any(s.read_mask(f)[hand > 0]), f
        assert not np.any(s.read_mask(f, "masks_pred")[hand > 0]), f
    assert total > 0


def test_an_object_leaves_view_and_returns(tiny):
    gt = Sequence(tiny).ground_truth()
    vis = np.array([[fr.visible.get(i, 0) > 30 for i in sorted(gt.instances)] for fr in gt.frames])
    found = False
    for k in range(vis.shape[1]):
        idx = np.nonzero(vis[:, k])[0]
        if len(idx) and np.any(np.diff(idx) >= 10):
            found = True
    assert found


def test_visible_counts_equal_mask_pixels(tiny):
    s = Sequence(tiny)
    gt = s.ground_truth()
    for f in (0, 25, 59):
        counts = np.bincount(s.read_mask(f).ravel())
        expect = {i: int(c) for i, c in enumerate(counts) if i > 0 and c > 0}
        assert gt.frames[f].visible == expect


def test_pred_masks_ids_are_mapped_unique_and_unstable(tiny):
    s = Sequence(tiny)
    mapping = {int(k): v for k, v in json.loads((tiny / "gt" / "mask_id_map.json").read_text()).items()}
    per_gt: dict[int, set[int]] = {}
    for f in range(len(s)):
        pred, mask = s.read_mask(f, "masks_pred"), s.read_mask(f)
        for pid in np.unique(pred[pred > 0]):
            assert pid >= 40000 and int(pid) in mapping
            g = mapping[int(pid)]
            under = mask[(pred == pid) & (mask > 0)]  # GT ids under the predicted mask
            assert np.mean(under == g) >= 0.5, (f, int(pid))
            per_gt.setdefault(g, set()).add(int(pid))
    assert max(len(v) for v in per_gt.values()) > 3  # ids change over time


def test_sparse_points_lie_on_visible_surfaces(tiny):
    s = Sequence(tiny)
    f = 20
    P = s.read_points(f)
    assert 100 <= len(P) <= 300
    pc = (P - s.poses[f][:3, 3]) @ s.poses[f][:3, :3]
    K = s.intrinsics.K
    uv = pc @ K.T
    u, v = np.round(uv[:, 0] / uv[:, 2]).astype(int), np.round(uv[:, 1] / uv[:, 2]).astype(int)
    depth = s.read_depth(f)
    assert np.all(pc[:, 2] > 0)
    np.testing.assert_allclose(pc[:, 2], depth[v, u], atol=0.003)


def test_reads_back_and_validates(tiny):
    from egograph.io.validate import validate_sequence

    s = Sequence(tiny)
    fr = s.frame(10)
    assert fr.rgb.shape == (160, 160, 3) and fr.depth.dtype == np.float32
    assert validate_sequence(tiny) == []
    meta = json.loads((tiny / "meta.json").read_text())
    assert meta["synth"]["preset"] == "tiny" and meta["synth"]["seed"] == 3


def test_deterministic_bytes(tiny, tmp_path):
    again = tmp_path / "tiny"
    generate("tiny", seed=3, out=again, progress=False)
    a = sorted(p.relative_to(tiny) for p in tiny.rglob("*") if p.is_file())
    b = sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert a == b
    for rel in a:
        if rel.name == "meta.json":  # names the output folder
            continue
        assert (tiny / rel).read_bytes() == (again / rel).read_bytes(), rel


def test_unknown_preset_lists_the_valid_ones(tmp_path):
    with pytest.raises(ConfigError) as e:
        generate("castle", 0, tmp_path / "x", progress=False)
    for name in PRESETS:
        assert name in str(e.value)
    with pytest.raises(ConfigError):
        generate("tiny", 0, tmp_path / "y", progress=False, not_an_option=1)
