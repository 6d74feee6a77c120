"""The incremental voxel union of a static track update (Eq. 5,
egograph/tracking/voxels.py): bit for bit the downsampling of the whole
cloud; and the optional BOX_PCA cap of a track (tracker.box_max_points)."""

from __future__ import annotations

import numpy as np

from egograph.frontend.boxes import box_pca
from egograph.observations import Detection
from egograph.tracking.track import Track, box_sample
from egograph.tracking.voxels import downsample_union, grid_keys, voxel_downsample


def test_union_is_bit_identical_to_downsampling_everything():
    rng = np.random.default_rng(1)
    used = 0
    for trial in range(200):
        size = (0.01, 0.013, 0.03)[trial % 3]
        old = voxel_downsample(rng.uniform(-0.5, 0.5, (int(rng.integers(0, 2000)), 3)) * [1, 1, 0.2], size)
        new = rng.uniform(-0.5, 0.5, (int(rng.integers(0, 600)), 3)) * [1, 1, 0.2]
        if trial % 4 == 0 and len(old):
            new = np.concatenate([new, old[:40], -0.0 * old[:3]])  # old points again, exact zeros of both signs
        keys = grid_keys(old, size)
        if keys is None:
            continue
        used += 1
        want = voxel_downsample(np.concatenate([old, new]), size)
        got = downsample_union(old, keys, new, size)
        assert got.shape == want.shape and got.tobytes() == want.tobytes(), trial
    assert used > 150


def test_grid_keys_refuse_a_cloud_with_two_points_in_a_voxel():
    P = np.array([[0.001, 0.0, 0.0], [0.002, 0.0, 0.0]])
    assert grid_keys(P, 0.01) is None
    assert grid_keys(voxel_downsample(P, 0.01), 0.01) is not None


def _det(points):
    P = np.asarray(points, float)
    return Detection(mask_id=1, pixel_count=len(P), bbox_2d=(0, 0, 1, 1), points=P, box=box_pca(P))


def test_static_updates_give_the_same_track_through_the_union(monkeypatch):
    from egograph.tracking import voxels

    rng = np.random.default_rng(2)
    clouds = [rng.normal([0.5, 0.2, 0.8], [0.1, 0.05, 0.02], (400, 3)) for _ in range(6)]
    tracks = {}
    unions = []
    real = voxels.downsample_union
    monkeypatch.setattr(voxels, "downsample_union", lambda *a: unions.append(1) or real(*a))
    for floor in (0, 10**9):  # the union from the first static update on, or never
        monkeypatch.setattr(voxels, "UNION_MIN_POINTS", floor)
        t = Track(0, _det(clouds[0]), 0, voxel_size=0.01, max_points=20000)
        for i, c in enumerate(clouds[1:], 1):
            t.absorb(_det(c), i, 0.5, 10)
        tracks[floor] = t
    assert len(unions) == 5
    a, b = tracks[0], tracks[10**9]
    assert a.points.tobytes() == b.points.tobytes()
    assert np.array_equal(a.pca_box.center, b.pca_box.center) and np.array_equal(a.pca_box.extent, b.pca_box.extent)


def test_box_sample_caps_the_points_evenly():
    P = np.arange(30.0).reshape(10, 3)
    assert box_sample(P, 0) is P and box_sample(P, 10) is P
    assert np.array_equal(box_sample(P, 4), P[::3])  # ceil(10 / 4) = 3: 4 points
    assert len(box_sample(np.zeros((10001, 3)), 4096)) <= 4096
