"""Unit checks of the synthetic generator's parts, with hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from egograph.synth.degrade import IdAllocator, PoseDegrader, degrade_depth, degrade_masks
from egograph.synth.script import blend_pose, camera_rotation
from egograph.synth.shapes import lathe


def test_camera_rotation_opencv_axes():
    R = camera_rotation(np.array(0.0), np.array(0.0))
    # looking along world +x with z up: right = -y, down = -z, forward = +x
    np.testing.assert_allclose(R, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12)
    R = camera_rotation(np.array(np.pi / 2), np.array(np.pi / 2))  # straight down, top of image towards +y
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [0, -1, 0], atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_blend_pose_halfway():
    A = np.eye(4)
    B = np.eye(4)
    B[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90 deg about z
    B[:3, 3] = [2, 0, 0]
    M = blend_pose(A, B, 0.5)
    c = np.cos(np.pi / 4)
    np.testing.assert_allclose(M[:3, :3], [[c, -c, 0], [c, c, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(M[:3, 3], [1, 0, 0])


def test_lathe_cylinder_is_closed_and_sized():
    m = lathe(np.array([[0.1, 0.0], [0.1, 0.3]]), [(1, 0, 0)], segments=12)
    lo, hi = m.aabb()
    np.testing.assert_allclose(lo, [-0.1, -0.1 * np.sin(np.radians(60)) * 2 / np.sqrt(3), 0.0], atol=1e-9)
    np.testing.assert_allclose(hi[[0, 2]], [0.1, 0.3])
    # 12 segments: 24 side triangles + 12 bottom + 12 top; every edge shared by two triangles
    assert m.num_triangles == 48
    e = np.sort(np.concatenate([m.triangles[:, [0, 1]], m.triangles[:, [1, 2]], m.triangles[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert np.all(counts == 2)


def test_depth_quantisation_and_edge_holes():
    rng = np.random.default_rng(0)
    z = np.full((20, 20), 1.0, np.float32)
    z[:, 10:] = 2.0  # a 1 m step between columns 9 and 10
    out = degrade_depth(z, rng, k=0.0, quant_m=0.01, edge_threshold=0.06, edge_hole_prob=1.0, dropout=0.0)
    assert np.all(out[:, 9] == 0) and np.all(out[:, 10] == 0)
    np.testing.assert_allclose(out[:, :9], 1.0, atol=1e-6)
    np.testing.assert_allclose(out[:, 11:], 2.0, atol=1e-6)
    # noise: sigma = k z^2 = 0.01 * 4 = 0.04 at 2 m
    big = np.full((200, 200), 2.0, np.float32)
    n = degrade_depth(big, rng, k=0.01, quant_m=0.0, edge_hole_prob=0.0, dropout=0.0)
    assert np.std(n - 2.0) == pytest.approx(0.04, rel=0.05)


def test_mask_split_fragment_gets_a_fresh_mapped_id():
    mask = np.zeros((40, 40), np.int32)
    mask[5:35, 5:35] = 7
    ids = IdAllocator(30000)
    out = degrade_masks(mask, np.random.default_rng(1), ids, p_drop=0, p_morph=0, p_split=1.0, p_merge=0)
    labels = set(np.unique(out)) - {0}
    assert labels == {7, 30000} and ids.mapping == {30000: 7}
    assert np.array_equal(out > 0, mask > 0)  # a split keeps every pixel
    assert 100 < (out == 30000).sum() < 800


def test_mask_merge_takes_the_larger_id_and_drop_removes():
    mask = np.zeros((30, 30), np.int32)
    mask[5:25, 5:15] = 1  # 200 px
    mask[5:15, 15:25] = 2  # 100 px, touching 1
    out = degrade_masks(mask, np.random.default_rng(0), IdAllocator(30000), p_drop=0, p_morph=0, p_split=0, p_merge=1.0)
    assert set(np.unique(out)) == {0, 1} and (out == 1).sum() == 300
    out = degrade_masks(mask, np.random.default_rng(0), IdAllocator(30000), p_drop=1.0)
    assert not out.any()


def _straight_walk(n=101, step=0.1):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n) * step
    return T


def test_pose_drift_is_about_one_percent_of_distance():
    errs = []
    for seed in range(5):
        d = PoseDegrader(np.random.default_rng(seed), drift_rate=0.01)
        out = [d(T) for T in _straight_walk()]
        errs.append(np.linalg.norm(out[-1][:3, 3] - np.array([10.0, 0, 0])) / 10.0)
    assert 0.002 < np.mean(errs) < 0.03
    assert np.allclose(out[0], np.eye(4))  # the first pose is clean


def test_pose_jitter_does_not_accumulate():
    d = PoseDegrader(np.random.default_rng(0), jitter_t=0.003, jitter_r=0.0)
    out = np.stack([d(T) for T in _straight_walk(400, 0.05)])
    err = out[:, :3, 3] - _straight_walk(400, 0.05)[:, :3, 3]
    assert np.std(err) == pytest.approx(0.003, rel=0.15)
    assert abs(err[-50:].mean()) < 0.002


def test_prefetch_keeps_order_reraises_and_stops_early():
    from egograph.synth.generate import _Prefetch

    assert list(_Prefetch(iter(range(50)), depth=2)) == list(range(50))

    def failing():
        yield 1
        raise ValueError("render failed at frame 1")

    p = _Prefetch(failing(), depth=2)
    it = iter(p)
    assert next(it) == 1
    with pytest.raises(ValueError, match="frame 1"):
        next(it)
    p.close()

    produced = []

    def endless():
        k = 0
        while True:
            produced.append(k)
            yield k
            k += 1

    p = _Prefetch(endless(), depth=2)
    it = iter(p)
    assert [next(it), next(it)] == [0, 1]
    p.close()  # the producer stops within the queue depth, the thread ends
    assert not p._thread.is_alive() and len(produced) <= 2 + 2 + 1
